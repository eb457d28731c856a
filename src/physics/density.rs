//! Summation number density n_i = sum_j W_ij, self term included (Hu & Adams 2006; eq. 7).
//! A wall particle sits on the lattice of volume 1/n0 and stands for fluid at rest at its place
//! and temperature, of density rho_rest (Params::rest_density): it counts as rho_rest/rho0
//! particles. Without gravity on the equation of state and without thermal expansion that is
//! exactly one; otherwise fluid next to a wall sees the wall hydrostatically compressed near the
//! bottom and thermally expanded at a hot wall, as the fluid itself is, instead of at the
//! lattice density.

use crate::neighbours::{Neighbours, Pair};
use crate::params::Params;
use crate::particles::{Particles, FLUID};

/// Scratch space of the summation, kept by the caller so that its memory is reused.
#[derive(Debug, Clone, Default)]
pub struct DensityScratch {
    /// What each particle counts as: 1 for fluid, rho_rest/rho0 for a wall particle.
    weights: Vec<f64>,
    /// Every particle's sum, halo and wall particles' too.
    sums: Vec<f64>,
}

/// Number density of every owned fluid particle from all its neighbours (fluid and wall), each
/// pair visited once and added to both particles, self term first in a particle's own row.
pub fn summation_number_density(
    p: &mut Particles,
    nb: &Neighbours,
    prm: &Params,
    scratch: &mut DensityScratch,
) {
    // Each wall particle's weight once, not once per pair.
    scratch.weights.clear();
    scratch.weights.extend((0..p.len()).map(|j| match p.kind[j] {
        FLUID => 1.0,
        k => {
            let group = &prm.walls[(k - 1) as usize];
            let t = group.temperature.or(p.temp.as_ref().map(|t| t[j])).unwrap_or(prm.t_ref);
            prm.rest_density(p.pos[j].y, t) / prm.rho0
        }
    }));
    // Every particle's sum is formed, halo and wall particles' too, so that a pair needs no
    // test of its ends; only the owned fluid particles' are kept.
    scratch.sums.clear();
    scratch.sums.resize(p.len(), 0.0);
    add_pairs(nb, &scratch.weights, &mut scratch.sums);
    for i in (0..p.n_owned).filter(|&i| p.kind[i] == FLUID) {
        p.n[i] = scratch.sums[i];
    }
}

/// The pair sums. The weights and the sums are arguments of a function of their own, so that
/// the compiler knows they do not overlap: otherwise it reloads the weights after every store to
/// the sums, which took the sums 1.2-1.3 times as long.
#[inline(never)]
fn add_pairs(nb: &Neighbours, weight: &[f64], sums: &mut [f64]) {
    for (row, &i) in nb.order().iter().enumerate() {
        let i = i as usize;
        // i's sum so far (from the rows before) in a register while its row adds to it in order.
        let mut ni = sums[i] + nb.w_self();
        for Pair { j, w, .. } in nb.row(row) {
            // A fluid neighbour's weight is exactly one, so w * 1 adds w itself.
            ni += w * weight[j];
            sums[j] += w * weight[i];
        }
        sums[i] = ni;
    }
}
