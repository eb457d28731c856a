//! Cell-list neighbour search with a decomposition-independent order: candidates come from the
//! 3^d cells around a particle, visited in a fixed offset order, and inside a cell in global-id
//! order. Cells are indexed in global coordinates, so every rank that holds a particle's
//! neighbourhood lists the same neighbours in the same order, and sums are bitwise identical for
//! any number of ranks.

use crate::math::{Vector, DIM};

/// Neighbour lists of the owned particles, in compressed-row form.
#[derive(Debug, Clone, Default)]
pub struct Neighbours {
    start: Vec<usize>,
    list: Vec<u32>,
}

impl Neighbours {
    /// Neighbours (indices into the particle arrays, self included) of owned particle `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.list[self.start[i]..self.start[i + 1]]
    }

    /// Number of listed pairs (self pairs included).
    pub fn pairs(&self) -> usize {
        self.list.len()
    }

    /// Lists for the first `n_owned` of `pos`, candidates from all of `pos`, cutoff `radius`;
    /// `origin` fixes the global cell grid (cells of edge `radius`).
    pub fn build(pos: &[Vector], gid: &[u64], n_owned: usize, radius: f64, origin: Vector) -> Self {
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
            return Self { start: vec![0; n_owned + 1], list: Vec::new() };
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
                    if (pos[i] - pos[j as usize]).norm_squared() < r2 {
                        list.push(j);
                    }
                }
            }
            start.push(list.len());
        }
        Self { start, list }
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
        let radius = 0.26;
        let n_owned = 700;
        let nb = Neighbours::build(&pos, &gid, n_owned, radius, Vector::new(-1.0, -1.0));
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
        let a = Neighbours::build(&pos, &gid, 400, 0.25, Vector::zeros());
        let perm: Vec<usize> = (0..400).rev().collect();
        let pos_r: Vec<Vector> = perm.iter().map(|&k| pos[k]).collect();
        let gid_r: Vec<u64> = perm.iter().map(|&k| gid[k]).collect();
        let b = Neighbours::build(&pos_r, &gid_r, 400, 0.25, Vector::zeros());
        for i in 0..400 {
            let ga: Vec<u64> = a.of(i).iter().map(|&j| gid[j as usize]).collect();
            let gb: Vec<u64> = b.of(399 - i).iter().map(|&j| gid_r[j as usize]).collect();
            assert_eq!(ga, gb);
        }
    }
}
