//! Particle shifting (Lind, Xu, Stansby & Rogers, J. Comput. Phys. 231 (2012)) with a step
//! proportional to the distance the fastest particle moves, as in Skillen et al. (2013) and the
//! delta+-SPH of Sun et al. (2017): particles drift by an extra delta r_i = -A h |v|max dt grad C_i,
//! with the concentration gradient grad C_i = sum_j (1/n_j) (1 + 0.2 (W_ij/W(dx))^4) grad_i W_ij,
//! which points towards crowded regions and vanishes on a regular lattice. This keeps the
//! particle distribution regular in shearing flow, where disorder otherwise adds noise to every
//! sum; the global |v|max (rather than each particle's speed) also closes gaps in slow regions.

use crate::exact_sum::ExactSum;
use crate::math::Vector;
use crate::particles::{Field, Particles};
use crate::physics::pair_terms::{PairAt, PairTerm};

/// The shifting direction -A h grad C of a fluid particle (dimensionless: the drift adds it
/// times |v|max dt), summed in `physics::pair_terms`.
#[derive(Debug, Clone, Copy)]
pub struct Shifting {
    /// Strength A (1).
    pub a: f64,
    /// Smoothing length h (m).
    pub h: f64,
    /// 1/W(dx), the inverse kernel value at one particle spacing (m^d).
    pub inv_w_dx: f64,
}

impl Shifting {
    /// The pair weight F_ij (1 + 0.2 (W_ij/W(dx))^4), the same for (i, j) and (j, i).
    #[inline(always)]
    pub fn weight(&self, w: f64, f: f64) -> f64 {
        f * (1.0 + 0.2 * (w * self.inv_w_dx).powi(4))
    }

    /// Pair (i, j)'s part of grad C_i, (1/n_j) `weight` r_ij, from 1/n_j = `inv_n_j`.
    #[inline(always)]
    pub fn pair(r: Vector, weight: f64, inv_n_j: f64) -> Vector {
        r * (weight * inv_n_j)
    }

    /// The shifting direction -A h grad C from the summed grad C.
    #[inline]
    pub fn direction(&self, grad_c: Vector) -> Vector {
        grad_c * (-self.a * self.h)
    }
}

/// Sums grad C_i; j's part is its own (not the negative of i's), from -r_ij and 1/n_i.
impl PairTerm for Shifting {
    const EFFECT: &'static str = "particle_shifting";
    type Sum = Vector;
    fn reads(&self) -> &'static [Field] {
        &[]
    }
    fn writes(&self) -> &'static [Field] {
        &[Field::Shift]
    }
    #[inline(always)]
    fn add<const INTERIOR: bool>(
        &self,
        pair: &PairAt,
        sum_i: Option<&mut Vector>,
        sum_j: Option<&mut Vector>,
        _: &mut [ExactSum],
    ) {
        let weight = self.weight(pair.w, pair.f);
        if let Some(s) = sum_i {
            *s += Self::pair(pair.r, weight, pair.other.inv_n);
        }
        if let Some(s) = sum_j {
            *s += Self::pair(-pair.r, weight, pair.me.inv_n);
        }
    }
    #[inline(always)]
    fn apply(&self, i: usize, grad_c: Vector, p: &mut Particles) {
        p.shift.as_mut().expect("shift field")[i] = self.direction(grad_c);
    }
}
