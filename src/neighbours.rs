//! Cell-list neighbour search with a decomposition-independent order: candidates come from the
//! 3^d cells around a particle, visited in a fixed offset order, and inside a cell in global-id
//! order. Cells are indexed in global coordinates, so every rank that holds a particle's
//! neighbourhood lists the same neighbours in the same order, and sums are bitwise identical for
//! any number of ranks.

use crate::kernel::Kernel;
use crate::math::{Vector, DIM};
use crate::simd;

/// Neighbour lists of the owned particles, in compressed-row form, with the kernel value
/// W(r_ij) and F_ij = (dW/dr)/r_ij of every pair (grad_i W_ij = F_ij r_ij), computed once per
/// step since positions are fixed between drifts. Rebuilding reuses every buffer; `list` and
/// `w` are longer than the pairs (`start` marks where they end).
#[derive(Debug, Clone, Default)]
pub struct Neighbours {
    start: Vec<u32>,
    list: Vec<u32>,
    w: Vec<f64>,
    f: Vec<f64>,
    /// Scratch: linear cell index of each particle, cell starts, fill cursors, particles by
    /// cell.
    linear: Vec<u32>,
    cell_start: Vec<usize>,
    fill: Vec<usize>,
    sorted: Vec<u32>,
    /// Coordinates in `sorted` order, one array per dimension, so a stencil row's candidates
    /// are contiguous in memory and load as whole vectors.
    sorted_coords: [Vec<f64>; DIM],
}

impl Neighbours {
    /// Neighbours (indices into the particle arrays, self included) of owned particle `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.list[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// Pair entries of owned particle `i`: (neighbour index, W_ij, F_ij); the self pair has r_ij = 0, so every F_ij r_ij term vanishes.
    #[inline]
    pub fn pairs_of(&self, i: usize) -> impl Iterator<Item = (usize, f64, f64)> + '_ {
        let r = self.start[i] as usize..self.start[i + 1] as usize;
        self.list[r.clone()].iter().zip(&self.w[r.clone()]).zip(&self.f[r]).map(|((&j, &w), &f)| (j as usize, w, f))
    }

    /// Lists for the first `n_owned` of `pos`, candidates from all of `pos` within the kernel
    /// support; `origin` fixes the global cell grid (cells of edge the support radius).
    pub fn build<K: Kernel>(kernel: &K, pos: &[Vector], gid: &[u64], n_owned: usize, origin: Vector) -> Self {
        let mut nb = Self::default();
        nb.rebuild(kernel, pos, gid, n_owned, origin);
        nb
    }

    /// Whether the lists have been built.
    pub fn is_built(&self) -> bool {
        !self.start.is_empty()
    }

    /// `build` into the existing buffers; on a CPU with AVX-512 its wide form, which gives
    /// bitwise the same lists and kernel values.
    pub fn rebuild<K: Kernel>(&mut self, kernel: &K, pos: &[Vector], gid: &[u64], n_owned: usize, origin: Vector) {
        #[cfg(target_arch = "x86_64")]
        if simd::wide() {
            // SAFETY: `wide()` checked that the CPU has the features.
            return unsafe { self.rebuild_avx512(kernel, pos, gid, n_owned, origin) };
        }
        self.rebuild_with::<K, false>(kernel, pos, gid, n_owned, origin)
    }

    /// `rebuild_with` compiled for AVX-512: the wide candidate filter, and wider vectors in the
    /// kernel pass (Rust does not contract a * b + c into a fused multiply-add, so the values
    /// are bitwise those of the scalar build).
    ///
    /// # Safety
    /// The CPU must have what `simd::wide()` checks.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,popcnt")]
    unsafe fn rebuild_avx512<K: Kernel>(&mut self, kernel: &K, pos: &[Vector], gid: &[u64], n_owned: usize, origin: Vector) {
        self.rebuild_with::<K, true>(kernel, pos, gid, n_owned, origin)
    }

    /// The search itself, with the wide candidate filter if `WIDE` (which `rebuild` sets only
    /// where `simd::wide()` holds).
    #[inline(always)]
    fn rebuild_with<K: Kernel, const WIDE: bool>(&mut self, kernel: &K, pos: &[Vector], gid: &[u64], n_owned: usize, origin: Vector) {
        let radius = kernel.support();
        self.start.clear();
        if pos.is_empty() {
            self.start.resize(n_owned + 1, 0);
            return;
        }
        // Cells are recomputed where needed rather than stored: it is cheaper than their memory.
        let cell = |x: &Vector| cell_of(x, &origin, radius);
        let (mut lo, mut hi) = ([i64::MAX; DIM], [i64::MIN; DIM]);
        for c in pos.iter().map(cell) {
            for d in 0..DIM {
                lo[d] = lo[d].min(c[d]);
                hi[d] = hi[d].max(c[d]);
            }
        }
        let extent: [usize; DIM] = std::array::from_fn(|d| (hi[d] - lo[d] + 1) as usize);
        // x varies fastest, so the cells of one stencil row are contiguous.
        let linear = |c: &[i64; DIM]| -> usize {
            let mut idx = 0usize;
            for d in (0..DIM).rev() {
                idx = idx * extent[d] + (c[d] - lo[d]) as usize;
            }
            idx
        };
        let ncells: usize = extent.iter().product();
        // Counting sort by cell, then by global id inside each cell.
        self.linear.clear();
        self.linear.extend(pos.iter().map(|x| linear(&cell(x)) as u32));
        self.cell_start.clear();
        self.cell_start.resize(ncells + 1, 0);
        for &l in &self.linear {
            self.cell_start[l as usize + 1] += 1;
        }
        for k in 0..ncells {
            self.cell_start[k + 1] += self.cell_start[k];
        }
        self.sorted.clear();
        self.sorted.resize(pos.len(), 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.cell_start);
        for (i, &l) in self.linear.iter().enumerate() {
            let l = l as usize;
            self.sorted[self.fill[l]] = i as u32;
            self.fill[l] += 1;
        }
        for k in 0..ncells {
            self.sorted[self.cell_start[k]..self.cell_start[k + 1]].sort_unstable_by_key(|&j| gid[j as usize]);
        }

        for (d, c) in self.sorted_coords.iter_mut().enumerate() {
            c.clear();
            c.extend(self.sorted.iter().map(|&j| pos[j as usize][d]));
        }

        let rows = stencil_rows();
        let r2 = radius * radius;
        // The buffers grow ahead of `len` by at least a row of candidates (and the filter's
        // slack), and by 1/32 at a time, so that they stay close to the pair count.
        let mut len = 0;
        self.start.push(0);
        for i in 0..n_owned {
            let ci = cell(&pos[i]);
            for off in &rows {
                // The row of cells x - 1 ..= x + 1 at this offset in the other dimensions.
                let mut first: [i64; DIM] = std::array::from_fn(|d| ci[d] + off[d]);
                if (1..DIM).any(|d| first[d] < lo[d] || first[d] > hi[d]) {
                    continue;
                }
                let mut last = first;
                first[0] = (ci[0] - 1).max(lo[0]);
                last[0] = (ci[0] + 1).min(hi[0]);
                let range = self.cell_start[linear(&first)]..self.cell_start[linear(&last) + 1];
                if len + range.len() + simd::SLACK > self.list.len() {
                    let grown = (self.list.len() + self.list.len() / 32).max(len + range.len() + simd::SLACK);
                    self.list.resize(grown, 0);
                    self.w.resize(grown, 0.0);
                }
                let coords: [&[f64]; DIM] = std::array::from_fn(|d| &self.sorted_coords[d][range.clone()]);
                // The squared distances go where W_ij replaces them below.
                // SAFETY: `WIDE` as `rebuild` chose it.
                len += unsafe { simd::keep_within_support::<WIDE>(&pos[i], r2, &self.sorted[range], coords, &mut self.list[len..], &mut self.w[len..]) };
            }
            self.start.push(u32::try_from(len).expect("fewer than 2^32 pairs on a rank"));
        }
        // Kernel values of every pair from its squared distance, in one pass without branches,
        // which the compiler vectorises.
        self.f.resize(len, 0.0);
        for (w, f) in self.w[..len].iter_mut().zip(self.f.iter_mut()) {
            (*w, *f) = kernel.w_and_f(w.sqrt());
        }
    }
}

/// A storage order for `pos` that follows the neighbour search: by cell of the grid `build`
/// uses (edge `radius`, fixed by `origin`; last dimension slowest, x fastest), then by global
/// id. Particles stored in it visit their neighbours' data nearly in memory order, and the
/// search's own sort becomes a pass over sorted input. Results do not depend on storage order.
pub fn cell_order(pos: &[Vector], gid: &[u64], origin: Vector, radius: f64) -> Vec<usize> {
    let key = |k: usize| -> ([i64; DIM], u64) {
        let mut c = cell_of(&pos[k], &origin, radius);
        // Last dimension first, as in the linear cell index.
        c.reverse();
        (c, gid[k])
    };
    let mut keyed: Vec<(([i64; DIM], u64), usize)> = (0..pos.len()).map(|k| (key(k), k)).collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, k)| k).collect()
}

/// The cell of `x` in the global grid of cells of edge `radius` from `origin`.
#[inline]
fn cell_of(x: &Vector, origin: &Vector, radius: f64) -> [i64; DIM] {
    std::array::from_fn(|d| floor((x[d] - origin[d]) / radius))
}

/// floor(v) as an integer, exactly, for |v| < 2^63, without the library call `f64::floor` is
/// on x86-64 targets before SSE4.1: truncate towards zero, then step down below zero.
#[inline]
fn floor(v: f64) -> i64 {
    let t = v as i64;
    t - ((t as f64) > v) as i64
}

/// The 3^(d-1) offsets in the dimensions after x, in a fixed order (last dimension slowest);
/// with x -1, 0, 1 inside each row this is the 3^d stencil in linear cell order.
fn stencil_rows() -> Vec<[i64; DIM]> {
    let mut out = vec![[0i64; DIM]];
    for d in 1..DIM {
        out = out
            .into_iter()
            .flat_map(|o| (-1..=1).map(move |s| {
                let mut c = o;
                c[d] = s;
                c
            }))
            .collect();
    }
    out.sort_by(|a, b| a.iter().rev().cmp(b.iter().rev()));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::WendlandC2;

    #[test]
    fn cell_list_equals_brute_force() {
        // A jittered lattice with some duplicated-looking spacing.
        let mut pos = Vec::new();
        let mut gid = Vec::new();
        for k in 0..900u64 {
            let (i, j) = ((k % 30) as f64, (k / 30) as f64);
            let jitter = ((k * 2654435761) % 1000) as f64 / 1000.0 - 0.5;
            pos.push(Vector::new(0.1 * i + 0.03 * jitter, 0.1 * j - 0.02 * jitter));
            gid.push(1000 - k);
        }
        let kernel = WendlandC2::new(0.13);
        let radius = kernel.support();
        let n_owned = 700;
        let nb = Neighbours::build(&kernel, &pos, &gid, n_owned, Vector::new(-1.0, -1.0));
        for i in 0..n_owned {
            let mut got: Vec<u32> = nb.of(i).to_vec();
            let mut want: Vec<u32> = (0..pos.len() as u32)
                .filter(|&j| (pos[i] - pos[j as usize]).norm() < radius)
                .collect();
            got.sort();
            want.sort();
            assert_eq!(got, want, "particle {i}");
        }
    }

    #[test]
    fn integer_floor_is_floor() {
        for v in [-2.5, -2.0, -1e-300, -0.0, 0.0, 1e-300, 0.999_999_999_999_999_9, 1.0, 3.5, -7.000_000_000_000_001, 1e15 + 0.5] {
            assert_eq!(floor(v), v.floor() as i64, "floor({v})");
        }
    }

    #[test]
    fn order_does_not_depend_on_storage_order() {
        let pos: Vec<Vector> = (0..400).map(|k| Vector::new((k % 20) as f64 * 0.1, (k / 20) as f64 * 0.1)).collect();
        let gid: Vec<u64> = (0..400).collect();
        let k = WendlandC2::new(0.125);
        let a = Neighbours::build(&k, &pos, &gid, 400, Vector::zeros());
        let perm: Vec<usize> = (0..400).rev().collect();
        let pos_r: Vec<Vector> = perm.iter().map(|&k| pos[k]).collect();
        let gid_r: Vec<u64> = perm.iter().map(|&k| gid[k]).collect();
        let b = Neighbours::build(&k, &pos_r, &gid_r, 400, Vector::zeros());
        for i in 0..400 {
            let ga: Vec<u64> = a.of(i).iter().map(|&j| gid[j as usize]).collect();
            let gb: Vec<u64> = b.of(399 - i).iter().map(|&j| gid_r[j as usize]).collect();
            assert_eq!(ga, gb);
        }
    }
}
