//! Periodicity along y, orthogonal to the strips along x: every rank appends shifted images of
//! the particles it holds (owned and halo) that lie within the kernel support of y = 0 or
//! y = height, after the halo, and keeps them current when halo fields are refreshed. An image
//! keeps its source's global id, so neighbour order stays independent of the rank count.

use crate::domain::Domain;
use crate::exact_sum::ExactSum;
use crate::math::Vector;
use crate::particles::{Field, Particles};

/// A decomposition with optional periodic images along y.
pub struct PeriodicY<D: Domain> {
    /// The decomposition underneath.
    pub inner: D,
    /// Period (the box height, m), or `None` when y is not periodic.
    period: Option<f64>,
    /// Image band width (m): the kernel support, or the halo's (`set_halo_width`).
    width: f64,
    /// Source index of each image; images occupy the last `src.len()` slots.
    src: Vec<usize>,
    /// The shift along y of each image.
    shifts: Vec<f64>,
}

impl<D: Domain> PeriodicY<D> {
    /// Wrap `inner`; images within `width` of the ends when `period` is given.
    pub fn new(inner: D, period: Option<f64>, width: f64) -> Self {
        Self { inner, period, width, src: Vec::new(), shifts: Vec::new() }
    }

    /// Map a position back into [0, period).
    pub fn wrap(&self, r: &mut Vector) {
        if let Some(h) = self.period {
            r.y = r.y.rem_euclid(h);
        }
    }

    /// Images of the held particles near the ends, with the `fields` the halo carries.
    fn add_images(&mut self, p: &mut Particles, fields: &[Field]) {
        self.src.clear();
        self.shifts.clear();
        let Some(h) = self.period else { return };
        for i in 0..p.len() {
            let y = p.pos[i].y;
            for shift in [h, -h] {
                if (shift > 0.0 && y < self.width) || (shift < 0.0 && y >= h - self.width) {
                    self.src.push(i);
                    self.shifts.push(shift);
                }
            }
        }
        let buf = self.image_records(p, fields);
        p.push_packed(&buf, fields);
    }

    /// The images' records of `fields` from their sources, positions shifted.
    fn image_records(&self, p: &Particles, fields: &[Field]) -> Vec<f64> {
        let mut buf = p.records(&self.src, fields);
        // Where y lies in a record: after the fields before the position, and x.
        let Some(at) = fields.iter().position(|f| *f == Field::Position) else { return buf };
        let y_offset = p.width(&fields[..at]) + 1;
        for (record, shift) in buf.chunks_exact_mut(p.width(fields)).zip(&self.shifts) {
            record[y_offset] += shift;
        }
        buf
    }
}

impl<D: Domain> Domain for PeriodicY<D> {
    fn rank(&self) -> usize {
        self.inner.rank()
    }
    fn size(&self) -> usize {
        self.inner.size()
    }
    fn exchange(&mut self, p: &mut Particles, halo: &[Field]) -> anyhow::Result<()> {
        self.inner.exchange(p, halo)?;
        self.add_images(p, halo);
        Ok(())
    }
    fn refresh_halo(&mut self, p: &mut Particles, fields: &[Field]) {
        self.inner.refresh_halo(p, fields);
        if self.src.is_empty() {
            return;
        }
        let first = p.len() - self.src.len();
        p.set_packed(first, fields, &self.image_records(p, fields));
    }
    fn set_halo_width(&mut self, width: f64) {
        self.width = width;
        self.inner.set_halo_width(width);
    }
    fn narrowest_strip(&self) -> f64 {
        self.inner.narrowest_strip()
    }
    fn max_all(&self, xs: &mut [f64]) {
        self.inner.max_all(xs)
    }
    fn sum_exact(&self, sums: &mut [ExactSum]) {
        self.inner.sum_exact(sums)
    }
    fn sum_count(&self, x: u64) -> u64 {
        self.inner.sum_count(x)
    }
    fn gather_root(&self, words: &[f64]) -> Vec<f64> {
        self.inner.gather_root(words)
    }
    fn halo_words(&self) -> u64 {
        self.inner.halo_words()
    }
    fn imbalance(&self, n_owned: usize) -> f64 {
        self.inner.imbalance(n_owned)
    }
    fn rebalance(&mut self, p: &mut Particles) -> bool {
        self.src.clear();
        self.shifts.clear();
        self.inner.rebalance(p)
    }
}
