//! Summation number density n_i = sum_j W_ij, self term included (Hu & Adams 2006; eq. 7).

use crate::neighbours::Neighbours;
use crate::particles::{Particles, FLUID};

/// Number density of every owned fluid particle from all its neighbours (fluid and wall).
pub fn summation_number_density(p: &mut Particles, nb: &Neighbours) {
    for i in 0..p.n_owned {
        if p.kind[i] == FLUID {
            p.n[i] = nb.pairs_of(i).map(|(_, w, _)| w).sum();
        }
    }
}
