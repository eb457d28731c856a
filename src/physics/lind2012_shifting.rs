//! Particle shifting (Lind, Xu, Stansby & Rogers, J. Comput. Phys. 231 (2012)) with a step
//! proportional to the distance the fastest particle moves, as in Skillen et al. (2013) and the
//! delta+-SPH of Sun et al. (2017): particles drift by an extra delta r_i = -A h |v|max dt grad C_i,
//! with the concentration gradient grad C_i = sum_j (1/n_j) (1 + 0.2 (W_ij/W(dx))^4) grad_i W_ij,
//! which points towards crowded regions and vanishes on a regular lattice. This keeps the
//! particle distribution regular in shearing flow, where disorder otherwise adds noise to every
//! sum; the global |v|max (rather than each particle's speed) also closes gaps in slow regions.

use crate::math::Vector;
use crate::neighbours::Neighbours;
use crate::particles::{Particles, FLUID};

/// Set the shifting direction -A h grad C of every owned fluid particle (dimensionless: the
/// drift adds it times |v|max dt); `w_dx` is the kernel value at one particle spacing.
pub fn shifting_direction(p: &mut Particles, nb: &Neighbours, a: f64, h: f64, w_dx: f64) {
    let shift = p.shift.as_mut().expect("shift field");
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let mut grad_c = Vector::zeros();
        for (j, w, f) in nb.pairs_of(i) {
            let tensile = 1.0 + 0.2 * (w / w_dx).powi(4);
            grad_c += (p.pos[i] - p.pos[j]) * (f * tensile / p.n[j]);
        }
        shift[i] = grad_c * (-a * h);
    }
}
