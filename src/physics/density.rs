//! Summation number density n_i = sum_j W_ij, self term included (Hu & Adams 2006; eq. 7).

use crate::kernel::Kernel;
use crate::neighbours::Neighbours;
use crate::particles::{Particles, FLUID};

/// Number density of every owned fluid particle from all its neighbours (fluid and wall).
pub fn summation_number_density<K: Kernel>(kernel: &K, p: &mut Particles, nb: &Neighbours) {
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let mut n = 0.0;
        for &j in nb.of(i) {
            n += kernel.w((p.pos[i] - p.pos[j as usize]).norm());
        }
        p.n[i] = n;
    }
}
