//! Heat conduction of Cleary & Monaghan, J. Comput. Phys. 148 (1999), in number-density form
//! (eq. 14): dU_i/dt = (1/m) sum_j k_ij/(n_i n_j) (T_i - T_j)(r_ij . grad_i W_ij)/(|r_ij|^2 + eta^2),
//! k_ij = 4 k_i k_j/(k_i + k_j) (= 2k for one material; with a `conductivity` field, the
//! harmonic form makes the flux continuous across a jump). Pairwise antisymmetric: heat is
//! conserved to round-off. Adiabatic wall particles carry the conduction-weighted fluid
//! temperature (see `adami2012_walls`), so their net exchange is zero; the part of the sum from
//! isothermal wall particles is the wall heat flow behind Nu.
//!
//! With `mirror` adiabatic walls, adiabatic wall particles take no part; instead every fluid
//! pair (i, j) near such a wall also interacts through the mirror image of j across the wall
//! surface, at distance |r_i - r_j'| = |r_j - r_i'|. That is the exact zero-flux mirror
//! condition for any temperature field (the average of the fluid next to the wall is biased by
//! the curvature of T along it, an O(1) error in the first rows' conduction), and each mirror
//! pair is antisymmetric, so heat is still conserved to round-off.

use crate::exact_sum::ExactSum;
use crate::kernel::Kernel;
use crate::neighbours::Neighbours;
use crate::params::WallGroup;
use crate::particles::{Particles, FLUID};
use crate::physics::eta2;

/// Add conduction to dU/dt of the owned fluid particles; add the heat flow rate per unit depth
/// (W/m^(3-d)) from each wall group into the fluid to `wall_heat[group]`. `k` is the
/// conductivity where the particles carry none; `scale` the lattice Laplacian scale; `mirror`
/// selects mirror pairs instead of wall particles at adiabatic walls.
#[allow(clippy::too_many_arguments)]
pub fn heat_conduction<K: Kernel>(
    kernel: &K,
    p: &mut Particles,
    nb: &Neighbours,
    mass: f64,
    k: f64,
    scale: f64,
    walls: &[WallGroup],
    mirror: bool,
    wall_heat: &mut [ExactSum],
) {
    let temp = p.temp.as_ref().expect("temperature field");
    let rate = p.energy_rate.as_mut().expect("energy rate field");
    let cond = p.conductivity.as_deref();
    let e2 = eta2(kernel.h());
    let support = kernel.support();
    let mirrors: Vec<&WallGroup> = if mirror { walls.iter().filter(|w| w.temperature.is_none()).collect() } else { Vec::new() };
    let k_of = |i: usize, j: usize| match cond {
        Some(c) => 4.0 * scale * c[i] * c[j] / (c[i] + c[j]),
        None => 2.0 * scale * k,
    };
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let mut q = 0.0;
        for (j, _, f) in nb.pairs_of(i) {
            let kind = p.kind[j];
            let group = (kind != FLUID).then(|| (kind - 1) as usize);
            if mirror && group.is_some_and(|g| walls[g].temperature.is_none()) {
                continue;
            }
            let d2 = (p.pos[i] - p.pos[j]).norm_squared();
            let term = k_of(i, j) * (temp[i] - temp[j]) * d2 * f / ((d2 + e2) * p.n[i] * p.n[j]);
            q += term;
            if let Some(g) = group.filter(|&g| walls[g].temperature.is_some()) {
                wall_heat[g].add(term);
            }
        }
        for wall in &mirrors {
            if wall.distance(&p.pos[i]) >= support {
                continue;
            }
            for (j, _, _) in nb.pairs_of(i) {
                if p.kind[j] != FLUID || j == i {
                    continue;
                }
                let image = p.pos[j] - wall.normal * (2.0 * wall.distance(&p.pos[j]));
                let d2 = (p.pos[i] - image).norm_squared();
                if d2 >= support * support {
                    continue;
                }
                let f = kernel.w_and_f(d2.sqrt()).1;
                q += k_of(i, j) * (temp[i] - temp[j]) * d2 * f / ((d2 + e2) * p.n[i] * p.n[j]);
            }
        }
        rate[i] += q / mass;
    }
}
