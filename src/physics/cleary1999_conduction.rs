//! Heat conduction of Cleary & Monaghan, J. Comput. Phys. 148 (1999), in number-density form
//! (eq. 14): dU_i/dt = (1/m) sum_j k_ij/(n_i n_j) (T_i - T_j)(r_ij . grad_i W_ij)/(|r_ij|^2 + eta^2),
//! k_ij = 4 k_i k_j/(k_i + k_j) (= 2k for one material; with a `conductivity` field, the
//! harmonic form makes the flux continuous across a jump). Pairwise antisymmetric: heat is
//! conserved to round-off. Adiabatic wall particles carry the conduction-weighted fluid
//! temperature (see `adami2012_walls`), so their net exchange is zero; the part of the sum from
//! isothermal wall particles is the wall heat flow behind Nu.

use crate::exact_sum::ExactSum;
use crate::neighbours::Neighbours;
use crate::params::WallGroup;
use crate::particles::{Particles, FLUID};
use crate::physics::eta2;

/// Add conduction to dU/dt of the owned fluid particles; add the heat flow rate per unit depth
/// (W/m^(3-d)) from each wall group into the fluid to `wall_heat[group]`. `k` is the
/// conductivity where the particles carry none; `scale` the lattice Laplacian scale.
pub fn heat_conduction(
    p: &mut Particles,
    nb: &Neighbours,
    mass: f64,
    k: f64,
    scale: f64,
    h: f64,
    walls: &[WallGroup],
    wall_heat: &mut [ExactSum],
) {
    let temp = p.temp.as_ref().expect("temperature field");
    let rate = p.energy_rate.as_mut().expect("energy rate field");
    let cond = p.conductivity.as_deref();
    let e2 = eta2(h);
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let mut q = 0.0;
        for (j, _, f) in nb.pairs_of(i) {
            let kind = p.kind[j];
            let d2 = (p.pos[i] - p.pos[j]).norm_squared();
            let k_ij = match cond {
                Some(c) => 4.0 * scale * c[i] * c[j] / (c[i] + c[j]),
                None => 2.0 * scale * k,
            };
            let term = k_ij * (temp[i] - temp[j]) * d2 * f / ((d2 + e2) * p.n[i] * p.n[j]);
            q += term;
            if kind != FLUID && walls[(kind - 1) as usize].temperature.is_some() {
                wall_heat[(kind - 1) as usize].add(term);
            }
        }
        rate[i] += q / mass;
    }
}
