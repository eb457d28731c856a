//! Summation number density n_i = sum_j W_ij, self term included (Hu & Adams 2006; eq. 7).
//! A wall particle sits on the lattice of volume 1/n0 and stands for fluid at rest at its place
//! and temperature, of density rho_rest (`RestState::density`): it counts as rho_rest/rho0
//! particles. Without gravity on the equation of state and without thermal expansion that is
//! exactly one; otherwise fluid next to a wall sees the wall hydrostatically compressed near the
//! bottom and thermally expanded at a hot wall, as the fluid itself is, instead of at the
//! lattice density.

use crate::neighbours::{Neighbours, Pair};
use crate::particles::{Particles, FLUID};
use crate::physics::{EquationOfState, Hydrostatic};

/// The fluid at rest the wall particles stand for: what the summation needs of a case.
#[derive(Debug, Clone)]
pub struct RestState {
    /// Reference density rho0 (kg/m^3).
    pub rho0: f64,
    /// Reference temperature T0 (K): that of a wall particle without a temperature field.
    pub t_ref: f64,
    /// The fluid at rest at T0 where gravity acts on the equation of state.
    pub hydrostatic: Option<Hydrostatic>,
    /// Equation of state, with flow: the thermal-expansion one lowers the rest density.
    pub eos: Option<EquationOfState>,
    /// Fixed temperature of each wall group, in kind order (kind = 1 + index); `None` for
    /// adiabatic walls.
    pub wall_temperatures: Vec<Option<f64>>,
}

impl RestState {
    /// Density (kg/m^3) of the fluid at rest at height `y` and temperature `t`: the hydrostatic
    /// state at T0 (rho0 without one), less rho0_eos beta (t - T0) for the thermal-expansion
    /// equation of state.
    pub fn density(&self, y: f64, t: f64) -> f64 {
        let at_t0 = self.hydrostatic.map_or(self.rho0, |s| s.density(y));
        match self.eos {
            Some(EquationOfState::ThermalExpansion { rho0, beta, t0, .. }) => {
                at_t0 - rho0 * beta * (t - t0)
            }
            _ => at_t0,
        }
    }

    /// Whether the rest density depends on temperature (the thermal-expansion equation of
    /// state): then the summation reads the adiabatic walls' temperatures.
    pub fn expands(&self) -> bool {
        matches!(self.eos, Some(EquationOfState::ThermalExpansion { .. }))
    }
}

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
    rest: &RestState,
    scratch: &mut DensityScratch,
) {
    // Each wall particle's weight once, not once per pair.
    scratch.weights.clear();
    scratch.weights.extend((0..p.len()).map(|j| match p.kind[j] {
        FLUID => 1.0,
        k => {
            let fixed = rest.wall_temperatures[(k - 1) as usize];
            let t = fixed.or(p.temp.as_ref().map(|t| t[j])).unwrap_or(rest.t_ref);
            rest.density(p.pos[j].y, t) / rest.rho0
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
