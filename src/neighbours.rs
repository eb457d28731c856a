//! Cell-list neighbour search with a decomposition-independent order: candidates come from the
//! 3^d cells around a particle, visited in a fixed offset order, and inside a cell in global-id
//! order. Cells are indexed in global coordinates, so every rank that holds a particle's
//! neighbourhood lists the same neighbours in the same order, and sums are bitwise identical for
//! any number of ranks.

use crate::kernel::Kernel;
use crate::math::{Vector, DIM};

/// Neighbour lists of the owned particles, in compressed-row form, with the kernel value
/// W(r_ij) and F_ij = (dW/dr)/r_ij of every pair (grad_i W_ij = F_ij r_ij), computed once per
/// step since positions are fixed between drifts.
#[derive(Debug, Clone, Default)]
pub struct Neighbours {
    start: Vec<usize>,
    list: Vec<u32>,
    w: Vec<f64>,
    f: Vec<f64>,
}

impl Neighbours {
    /// Neighbours (indices into the particle arrays, self included) of owned particle `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.list[self.start[i]..self.start[i + 1]]
    }

    /// Pair entries of owned particle `i`: (neighbour index, W_ij, F_ij); the self pair has r_ij = 0, so every F_ij r_ij term vanishes.
    #[inline]
    pub fn pairs_of(&self, i: usize) -> impl Iterator<Item = (usize, f64, f64)> + '_ {
        let r = self.start[i]..self.start[i + 1];
        self.list[r.clone()].iter().zip(&self.w[r.clone()]).zip(&self.f[r]).map(|((&j, &w), &f)| (j as usize, w, f))
    }

    /// Number of listed pairs (self pairs included).
    pub fn pairs(&self) -> usize {
        self.list.len()
    }

    /// Lists for the first `n_owned` of `pos`, candidates from all of `pos` within the kernel
    /// support; `origin` fixes the global cell grid (cells of edge the support radius).
    pub fn build<K: Kernel>(kernel: &K, pos: &[Vector], gid: &[u64], n_owned: usize, origin: Vector) -> Self {
        let radius = kernel.support();
        let cell_of = |x: &Vector| -> [i64; DIM] {
            std::array::from_fn(|d| ((x[d] - origin[d]) / radius).floor() as i64)
        };
        let cells: Vec<[i64; DIM]> = pos.iter().map(cell_of).collect();
        let (mut lo, mut hi) = ([i64::MAX; DIM], [i64::MIN; DIM]);
        for c in &cells {
            for d in 0..DIM {
                lo[d] = lo[d].min(c[d]);
                hi[d] = hi[d].max(c[d]);
            }
        }
        if pos.is_empty() {
            return Self { start: vec![0; n_owned + 1], ..Default::default() };
        }
        let extent: [usize; DIM] = std::array::from_fn(|d| (hi[d] - lo[d] + 1) as usize);
        let linear = |c: &[i64; DIM]| -> usize {
            let mut idx = 0usize;
            for d in (0..DIM).rev() {
                idx = idx * extent[d] + (c[d] - lo[d]) as usize;
            }
            idx
        };
        let ncells: usize = extent.iter().product();
        // Counting sort by cell, then by global id inside each cell.
        let mut cell_start = vec![0usize; ncells + 1];
        let lin: Vec<usize> = cells.iter().map(linear).collect();
        for &l in &lin {
            cell_start[l + 1] += 1;
        }
        for k in 0..ncells {
            cell_start[k + 1] += cell_start[k];
        }
        let mut fill = cell_start.clone();
        let mut sorted = vec![0u32; pos.len()];
        for (i, &l) in lin.iter().enumerate() {
            sorted[fill[l]] = i as u32;
            fill[l] += 1;
        }
        for k in 0..ncells {
            sorted[cell_start[k]..cell_start[k + 1]].sort_unstable_by_key(|&j| gid[j as usize]);
        }

        let offsets = stencil();
        let r2 = radius * radius;
        let mut start = Vec::with_capacity(n_owned + 1);
        let mut list = Vec::with_capacity(n_owned * 32);
        let mut w = Vec::with_capacity(n_owned * 32);
        let mut f = Vec::with_capacity(n_owned * 32);
        start.push(0);
        for i in 0..n_owned {
            let ci = cells[i];
            for off in &offsets {
                let c: [i64; DIM] = std::array::from_fn(|d| ci[d] + off[d]);
                if (0..DIM).any(|d| c[d] < lo[d] || c[d] > hi[d]) {
                    continue;
                }
                let l = linear(&c);
                for &j in &sorted[cell_start[l]..cell_start[l + 1]] {
                    let d2 = (pos[i] - pos[j as usize]).norm_squared();
                    if d2 < r2 {
                        let (wk, fk) = kernel.w_and_f(d2.sqrt());
                        list.push(j);
                        w.push(wk);
                        f.push(fk);
                    }
                }
            }
            start.push(list.len());
        }
        Self { start, list, w, f }
    }
}

/// The 3^d cell offsets in a fixed order (last dimension slowest).
fn stencil() -> Vec<[i64; DIM]> {
    let mut out = vec![[0i64; DIM]];
    for d in 0..DIM {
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
