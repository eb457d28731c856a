//! Momentum equation terms in number-density form (Hu & Adams 2006; eqs. 11, 12, 16). The pair
//! terms are summed in `physics::pair_terms`; each adds to the acceleration of the owned fluid
//! particles.

use crate::exact_sum::ExactSum;
use crate::math::Vector;
use crate::particles::{Field, Particles, FLUID};
use crate::physics::pair_terms::{PairAt, PairTerm, Record};
use crate::physics::{eta2, BodyForce, Hydrostatic};

/// Pressure force a_i = -(1/m) sum_j (p_i/n_i^2 + p_j/n_j^2) grad_i W_ij (eq. 11); with a
/// hydrostatic split, of p' = p - p_h(y) instead of p.
#[derive(Debug, Clone, Copy)]
pub struct PressureForce {
    /// Particle mass (kg per unit depth).
    pub mass: f64,
    /// Hydrostatic split, if the case makes one.
    pub split: Option<Hydrostatic>,
}

impl PressureForce {
    /// q = p/n^2 (p'/n^2 with the split) of a particle with pressure `p`, number density `n`
    /// at height `y`: once per particle, not once per pair.
    #[inline]
    pub fn p_over_n2(&self, p: f64, n: f64, y: f64) -> f64 {
        self.split.map_or(p, |s| p - s.pressure(y)) / (n * n)
    }

    /// Pair (i, j)'s part of m a_i: -(q_i + q_j) F_ij r_ij.
    #[inline(always)]
    pub fn pair(r: Vector, f: f64, q_i: f64, q_j: f64) -> Vector {
        -((r * f) * (q_i + q_j))
    }
}

/// Viscous force a_i = (1/m) sum_j mu_ij/(n_i n_j) (r_ij . grad_i W_ij)/(|r_ij|^2 + eta^2) v_ij
/// with mu_ij = 2 mu for one fluid (Morris, Fox & Zhu 1997; eq. 12). Wall particles carry the
/// mirrored no-slip velocity.
#[derive(Debug, Clone, Copy)]
pub struct ViscousForce {
    /// Particle mass (kg per unit depth).
    pub mass: f64,
    /// mu_ij = 2 mu (Pa s), with the lattice Laplacian scale.
    pub mu_ij: f64,
}

impl ViscousForce {
    /// The force of dynamic viscosity `mu` (Pa s).
    pub fn new(mass: f64, mu: f64) -> Self {
        Self { mass, mu_ij: 2.0 * mu }
    }

    /// Pair (i, j)'s part of m a_i, from the pair's `laplacian_factor`, 1/(n_i n_j) =
    /// `inv_nn` and v_ij = `v_ij`.
    #[inline(always)]
    pub fn pair(&self, lap: f64, inv_nn: f64, v_ij: Vector) -> Vector {
        v_ij * (self.mu_ij * lap * inv_nn)
    }
}

/// Artificial viscosity of Monaghan (1992): a_i = -sum_j m Pi_ij grad_i W_ij with
/// Pi_ij = -alpha c0 h mu_ij / rho_ij, mu_ij = v_ij . r_ij/(|r_ij|^2 + eta^2), for approaching
/// pairs only (v_ij . r_ij < 0), and rho_ij = m (n_i + n_j)/2 the mean of the pair's densities,
/// so that m / rho_ij = 2/(n_i + n_j) and the term does not depend on the unit of mass. It damps
/// the sound waves and particle-scale noise an inviscid weakly compressible fluid otherwise
/// keeps; pairwise antisymmetric, so momentum is conserved.
#[derive(Debug, Clone, Copy)]
pub struct ArtificialViscosity {
    /// alpha c0 h (m^2/s).
    pub coef: f64,
    /// eta^2 (m^2).
    pub e2: f64,
}

impl ArtificialViscosity {
    /// Strength `alpha` at sound speed `c0` (m/s) and smoothing length `h` (m).
    pub fn new(alpha: f64, c0: f64, h: f64) -> Self {
        Self { coef: alpha * c0 * h, e2: eta2(h) }
    }

    /// Pair (i, j)'s part of a_i, for an approaching pair; `None` for a receding one.
    #[inline(always)]
    pub fn pair(
        &self,
        r: Vector,
        d2: f64,
        f: f64,
        n_i: f64,
        n_j: f64,
        v_ij: Vector,
    ) -> Option<Vector> {
        let vr = v_ij.dot(&r);
        (vr < 0.0).then(|| {
            let n_ij = 0.5 * (n_i + n_j);
            let mu = vr / (d2 + self.e2);
            r * (f * self.coef * mu / n_ij)
        })
    }
}

/// Add `a` to i's sum and its negative to j's, where each is summed: the antisymmetric terms.
#[inline(always)]
fn add_antisymmetric(a: Vector, sum_i: Option<&mut Vector>, sum_j: Option<&mut Vector>) {
    if let Some(s) = sum_i {
        *s += a;
    }
    if let Some(s) = sum_j {
        *s -= a;
    }
}

/// Sums m a_i; its records carry q = p/n^2.
impl PairTerm for PressureForce {
    const EFFECT: &'static str = "pressure_force";
    type Sum = Vector;
    fn reads(&self) -> &'static [Field] {
        &[Field::Pressure]
    }
    fn writes(&self) -> &'static [Field] {
        &[Field::Acceleration]
    }
    #[inline(always)]
    fn record(&self, p: &Particles, j: usize, rec: &mut Record) {
        rec.q = self.p_over_n2(p.p.as_ref().expect("pressure field")[j], p.n[j], p.pos[j].y);
    }
    #[inline(always)]
    fn add<const INTERIOR: bool>(
        &self,
        pair: &PairAt,
        sum_i: Option<&mut Vector>,
        sum_j: Option<&mut Vector>,
        _: &mut [ExactSum],
    ) {
        add_antisymmetric(Self::pair(pair.r, pair.f, pair.me.q, pair.other.q), sum_i, sum_j);
    }
    #[inline(always)]
    fn apply(&self, i: usize, m_a: Vector, p: &mut Particles) {
        p.acc.as_mut().expect("acceleration field")[i] += m_a / self.mass;
    }
}

/// Sums m a_i.
impl PairTerm for ViscousForce {
    const EFFECT: &'static str = "viscous_force";
    const LAPLACIAN: bool = true;
    type Sum = Vector;
    fn reads(&self) -> &'static [Field] {
        &[Field::Velocity]
    }
    fn writes(&self) -> &'static [Field] {
        &[Field::Acceleration]
    }
    #[inline(always)]
    fn add<const INTERIOR: bool>(
        &self,
        pair: &PairAt,
        sum_i: Option<&mut Vector>,
        sum_j: Option<&mut Vector>,
        _: &mut [ExactSum],
    ) {
        let v_ij = pair.me.v - pair.other.v;
        add_antisymmetric(self.pair(pair.lap, pair.inv_nn, v_ij), sum_i, sum_j);
    }
    #[inline(always)]
    fn apply(&self, i: usize, m_a: Vector, p: &mut Particles) {
        p.acc.as_mut().expect("acceleration field")[i] += m_a / self.mass;
    }
}

/// Sums a_i.
impl PairTerm for ArtificialViscosity {
    const EFFECT: &'static str = "artificial_viscosity";
    type Sum = Vector;
    fn reads(&self) -> &'static [Field] {
        &[Field::Velocity]
    }
    fn writes(&self) -> &'static [Field] {
        &[Field::Acceleration]
    }
    #[inline(always)]
    fn add<const INTERIOR: bool>(
        &self,
        pair: &PairAt,
        sum_i: Option<&mut Vector>,
        sum_j: Option<&mut Vector>,
        _: &mut [ExactSum],
    ) {
        let (me, other) = (pair.me, pair.other);
        if let Some(a) = self.pair(pair.r, pair.d2, pair.f, me.n, other.n, me.v - other.v) {
            add_antisymmetric(a, sum_i, sum_j);
        }
    }
    #[inline(always)]
    fn apply(&self, i: usize, a: Vector, p: &mut Particles) {
        p.acc.as_mut().expect("acceleration field")[i] += a;
    }
}

/// Body force: gravity, or Boussinesq buoyancy -beta (T - T0) g (eq. 16); with a hydrostatic
/// split, gravity less the hydrostatic pressure gradient, g (1 - rho_h(y)/rho).
pub fn body_force(p: &mut Particles, body: &BodyForce, mass: f64, split: Option<&Hydrostatic>) {
    let acc = p.acc.as_mut().expect("acceleration field");
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let t = p.temp.as_ref().map_or(0.0, |t| t[i]);
        let carried = split.map_or(0.0, |s| s.density(p.pos[i].y) / (mass * p.n[i]));
        acc[i] += body.at(t) * (1.0 - carried);
    }
}
