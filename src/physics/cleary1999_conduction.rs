//! Heat conduction of Cleary & Monaghan, J. Comput. Phys. 148 (1999), in number-density form
//! (eq. 14): dU_i/dt = (1/m) sum_j k_ij/(n_i n_j) (T_i - T_j)(r_ij . grad_i W_ij)/(|r_ij|^2 + eta^2),
//! k_ij = 4 k_i k_j/(k_i + k_j) (= 2k for one material; with a `conductivity` field, the
//! harmonic form makes the flux continuous across a jump). Pairwise antisymmetric: heat is
//! conserved to round-off. Adiabatic wall particles carry the conduction-weighted fluid
//! temperature (see `adami2012_walls`), so their net exchange is zero; the part of the sum from
//! isothermal wall particles is the wall heat flow behind Nu. The sum runs in
//! `physics::pair_terms`.
//!
//! With `mirror` adiabatic walls, adiabatic wall particles take no part; instead every fluid
//! pair (i, j) near such a wall also interacts through the mirror image of j across the wall
//! surface, at distance |r_i - r_j'| = |r_j - r_i'|. That is the exact zero-flux mirror
//! condition for any temperature field (the average of the fluid next to the wall is biased by
//! the curvature of T along it, an O(1) error in the first rows' conduction), and each mirror
//! pair is antisymmetric, so heat is still conserved to round-off.

use crate::exact_sum::ExactSum;
use crate::math::Vector;
use crate::particles::{Field, Kind, Particles, FLUID};
use crate::physics::pair_terms::{PairAt, PairTerm};
use crate::physics::{eta2, laplacian_factor};
use crate::walls::WallGroup;

/// What a neighbour of a fluid particle is to conduction.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Partner {
    /// Fluid, or an adiabatic wall particle in the sum.
    Inside,
    /// A particle of isothermal wall group `g`: its part of the sum is also heat from that wall.
    Isothermal(usize),
    /// An adiabatic wall particle left out for the mirror pairs.
    Mirrored,
}

/// Conduction of a case: conductivity, scale and walls.
#[derive(Debug, Clone)]
pub struct Conduction {
    /// Particle mass (kg per unit depth).
    pub mass: f64,
    /// k_ij where the particles carry no conductivity: 2 k times the lattice Laplacian scale.
    k_ij: f64,
    /// The lattice Laplacian scale, for k_ij from a conductivity field.
    scale: f64,
    /// eta^2 (m^2).
    e2: f64,
    /// Kernel support (m).
    support: f64,
    /// Each kind's part in the sum, indexed by particle kind.
    partner: Vec<Partner>,
    /// Adiabatic walls whose mirror images take the place of their particles.
    mirrors: Vec<WallGroup>,
}

impl Conduction {
    /// Particle mass `mass`, conductivity `k` where the particles carry none (W/(m K)),
    /// lattice Laplacian scale `scale`, smoothing length `h` and support (m); `mirror` selects
    /// mirror pairs instead of wall particles at adiabatic walls.
    pub fn new(
        mass: f64,
        k: f64,
        scale: f64,
        h: f64,
        support: f64,
        walls: &[WallGroup],
        mirror: bool,
    ) -> Self {
        let partner = std::iter::once(Partner::Inside)
            .chain(walls.iter().enumerate().map(|(g, w)| match w.temperature {
                Some(_) => Partner::Isothermal(g),
                None if mirror => Partner::Mirrored,
                None => Partner::Inside,
            }))
            .collect();
        let mirrors: Vec<WallGroup> = if mirror {
            walls.iter().filter(|w| w.temperature.is_none()).cloned().collect()
        } else {
            Vec::new()
        };
        // One bit each in `mirrors_near`; a box has four walls.
        debug_assert!(mirrors.len() <= 8, "at most 8 mirrored walls");
        Self { mass, k_ij: 2.0 * scale * k, scale, e2: eta2(h), support, partner, mirrors }
    }

    /// k_ij of a pair with conductivities `c` (W/(m K)), or the case's when the particles
    /// carry none.
    #[inline(always)]
    pub fn k_ij(&self, c: Option<&[f64]>, i: usize, j: usize) -> f64 {
        match c {
            // c_i c_j as one product, so that k_ij and k_ji are the same number and each pair's
            // exchange is exactly antisymmetric.
            Some(c) => 4.0 * self.scale * (c[i] * c[j]) / (c[i] + c[j]),
            None => self.k_ij,
        }
    }

    /// Pair (i, j)'s part of m dU_i/dt, k_ij (T_i - T_j) `lap`/(n_i n_j), from k_ij,
    /// T_i - T_j = `t_ij`, the pair's `laplacian_factor` and 1/(n_i n_j) = `inv_nn`; pair
    /// (j, i)'s is exactly its negative.
    #[inline(always)]
    pub fn pair(k_ij: f64, t_ij: f64, lap: f64, inv_nn: f64) -> f64 {
        k_ij * t_ij * lap * inv_nn
    }

    /// Add one end's part of m dU/dt to its sum `q` (`End`), by the other end's kind:
    /// - a wall particle of a mirrored adiabatic wall: nothing (the mirror terms stand for it);
    /// - an isothermal wall particle: `pair`'s term, also added to `wall_heat` of its group;
    /// - a fluid particle: `pair`'s term, then the mirror terms through its images across the
    ///   mirrored walls near this end;
    /// - any other: `pair`'s term.
    #[inline(always)]
    fn add_end(&self, pair: &PairAt, end: End, k_ij: f64, q: &mut f64, wall_heat: &mut [ExactSum]) {
        let partner = self.partner[end.kind_other as usize];
        if partner == Partner::Mirrored {
            return;
        }
        let term = Self::pair(k_ij, end.t, pair.lap, pair.inv_nn);
        *q += term;
        match partner {
            Partner::Isothermal(g) => wall_heat[g].add(term),
            _ if end.near != 0 && end.kind_other == FLUID => {
                self.add_mirror_pairs(pair, &end, k_ij, q)
            }
            _ => {}
        }
    }

    /// The mirrored walls within the support of a particle at `x`, as a bit mask (bit g for the
    /// g-th of `mirrors`, of which there are at most 8): once per particle, so that a pair far
    /// from them costs one test.
    pub fn mirrors_near(&self, x: &Vector) -> u8 {
        self.mirrors
            .iter()
            .enumerate()
            .filter(|(_, w)| w.distance(x) < self.support)
            .fold(0, |m, (g, _)| m | 1 << g)
    }

    /// The mirror part of fluid pair `end` in m dU/dt: the other end through its image across
    /// each mirrored wall near this end whose image lies within the support, added to `q` wall
    /// by wall.
    #[inline(always)]
    fn add_mirror_pairs(&self, pair: &PairAt, end: &End, k_ij: f64, q: &mut f64) {
        for (g, wall) in self.mirrors.iter().enumerate() {
            if end.near & 1 << g == 0 {
                continue;
            }
            let image = end.x_other - wall.normal * (2.0 * wall.distance(end.x_other));
            let d2 = (end.x - image).norm_squared();
            if d2 >= self.support * self.support {
                continue;
            }
            let f = (pair.inputs.kernel_f)(d2.sqrt());
            *q += Self::pair(k_ij, end.t, laplacian_factor(d2, f, self.e2), pair.inv_nn);
        }
    }
}

/// One end of a pair as conduction adds to it: the mirrored walls near it, its position and
/// the other end's, the other end's kind, and T at this end less T at the other.
struct End<'a> {
    near: u8,
    x: &'a Vector,
    x_other: &'a Vector,
    kind_other: Kind,
    t: f64,
}

/// Sums m dU_i/dt; in a row that is not interior, each end by `Conduction::add_end`.
impl PairTerm for Conduction {
    const EFFECT: &'static str = "heat_conduction";
    const LAPLACIAN: bool = true;
    type Sum = f64;
    fn reads(&self) -> &'static [Field] {
        &[Field::Temperature, Field::Conductivity]
    }
    fn writes(&self) -> &'static [Field] {
        &[Field::EnergyRate]
    }
    #[inline(always)]
    fn mirrors_near(&self, x: &Vector) -> u8 {
        Conduction::mirrors_near(self, x)
    }
    #[inline(always)]
    fn add<const INTERIOR: bool>(
        &self,
        pair: &PairAt,
        sum_i: Option<&mut f64>,
        sum_j: Option<&mut f64>,
        wall_heat: &mut [ExactSum],
    ) {
        let (inputs, me, other) = (pair.inputs, pair.me, pair.other);
        let (k_ij, t_ij) = (self.k_ij(inputs.cond, pair.i, pair.j), me.t - other.t);
        if INTERIOR {
            // Both fluid, away from mirrored walls: no wall heat, no mirror pairs.
            let heat = Self::pair(k_ij, t_ij, pair.lap, pair.inv_nn);
            *sum_i.expect("an interior pair sums i") += heat;
            *sum_j.expect("an interior pair sums j") -= heat;
            return;
        }
        if let Some(q) = sum_i {
            let near = inputs.mirror_mask[pair.i];
            let kind_other = inputs.kind[pair.j];
            let end = End { near, x: &me.x, x_other: &other.x, kind_other, t: t_ij };
            self.add_end(pair, end, k_ij, q, wall_heat);
        }
        if let Some(q) = sum_j {
            let near = inputs.mirror_mask[pair.j];
            let kind_other = inputs.kind[pair.i];
            let end = End { near, x: &other.x, x_other: &me.x, kind_other, t: -t_ij };
            self.add_end(pair, end, k_ij, q, wall_heat);
        }
    }
    #[inline(always)]
    fn apply(&self, i: usize, m_du: f64, p: &mut Particles) {
        p.energy_rate.as_mut().expect("energy rate field")[i] += m_du / self.mass;
    }
}
