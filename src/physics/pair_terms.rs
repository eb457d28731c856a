//! Every pair term a case calls for, summed in one pass over the pairs: each pair's
//! separation, distance and kernel values and both particles' fields are loaded once for all
//! of them, and each term but shifting is computed once for both particles of the pair. The
//! pressure, viscous, artificial-viscosity and conduction terms are antisymmetric,
//! term_ji = -term_ij, and exactly so in floating point (they are products of r_ij, v_ij or
//! T_i - T_j with factors formed the same way from either end), so j takes the negative of i's. Each term keeps its
//! own sum per particle, filled in the global order of the partners (see `neighbours`), so the
//! result is that of summing the terms one after another over each particle's neighbour list.

use crate::exact_sum::ExactSum;
use crate::kernel::Kernel;
use crate::math::Vector;
use crate::neighbours::{Neighbours, Pair};
use crate::particles::{Field, Kind, Particles, FLUID};
use crate::physics::cleary1999_conduction::Conduction;
use crate::physics::lind2012_shifting::Shifting;
use crate::physics::momentum::{ArtificialViscosity, PressureForce, ViscousForce};

/// The pair terms of a case; a term the case does not call for is `None`.
#[derive(Debug, Clone, Default)]
pub struct PairTerms {
    /// Particle shifting direction (writes `Shift`).
    pub shifting: Option<Shifting>,
    /// Pressure force (adds to `Acceleration`).
    pub pressure: Option<PressureForce>,
    /// Viscous force (adds to `Acceleration`).
    pub viscous: Option<ViscousForce>,
    /// Artificial viscosity (adds to `Acceleration`).
    pub artificial_viscosity: Option<ArtificialViscosity>,
    /// Heat conduction (adds to `EnergyRate`).
    pub conduction: Option<Conduction>,
}

/// Scratch space of `PairTerms::evaluate`, kept between evaluations so that its memory is
/// reused rather than allocated every step: the gathered records, each particle's mirrored
/// walls within the support (`Conduction::mirrors_near`; zero without them), whether it is an
/// owned fluid particle away from them, and the sums of the owned particles (all zero between
/// evaluations).
#[derive(Debug, Clone, Default)]
pub struct PairScratch {
    gathered: Vec<Gathered>,
    mirror_mask: Vec<u8>,
    interior: Vec<bool>,
    sums: Vec<Sums>,
}

/// What a row's pass reads besides the sums.
struct PairInputs<'a> {
    gathered: &'a [Gathered],
    mirror_mask: &'a [u8],
    kind: &'a [Kind],
    cond: Option<&'a [f64]>,
    n_owned: usize,
}

/// A particle's sum of each term over its pairs (or one pair's part of them): grad C of
/// shifting, m a of the pressure and viscous forces, a of artificial viscosity, m dU/dt of
/// conduction.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    grad_c: Vector,
    a_p: Vector,
    a_v: Vector,
    a_av: Vector,
    heat: f64,
}

impl Sums {
    /// Add pair (i, j)'s parts `part` to i's sums, with the artificial viscosity `a_av` of an
    /// approaching pair (conduction apart).
    #[inline(always)]
    fn add(&mut self, part: &Sums, a_av: Option<Vector>) {
        self.grad_c += part.grad_c;
        self.a_p += part.a_p;
        self.a_v += part.a_v;
        if let Some(a) = a_av {
            self.a_av += a;
        }
    }

    /// Add pair (j, i)'s parts to j's sums from pair (i, j)'s: the negatives of the
    /// antisymmetric terms, and j's own shifting part `part.grad_c`.
    #[inline(always)]
    fn add_as_partner(&mut self, part: &Sums, a_av: Option<Vector>) {
        self.grad_c += part.grad_c;
        self.a_p -= part.a_p;
        self.a_v -= part.a_v;
        if let Some(a) = a_av {
            self.a_av -= a;
        }
    }
}

impl PairTerms {
    /// Names of the terms present, in the order their sums are applied.
    pub fn effects(&self) -> Vec<&'static str> {
        [
            (self.shifting.is_some(), "particle_shifting"),
            (self.pressure.is_some(), "pressure_force"),
            (self.viscous.is_some(), "viscous_force"),
            (self.artificial_viscosity.is_some(), "artificial_viscosity"),
            (self.conduction.is_some(), "heat_conduction"),
        ]
        .into_iter()
        .filter_map(|(on, name)| on.then_some(name))
        .collect()
    }

    /// Fields of neighbours the terms read.
    pub fn reads(&self) -> Vec<Field> {
        let mut f = vec![Field::NumberDensity];
        if self.pressure.is_some() {
            f.push(Field::Pressure);
        }
        if self.viscous.is_some() || self.artificial_viscosity.is_some() {
            f.push(Field::Velocity);
        }
        if self.conduction.is_some() {
            f.extend([Field::Temperature, Field::Conductivity]);
        }
        f
    }

    /// Fields the terms write on owned particles.
    pub fn writes(&self) -> Vec<Field> {
        let mut f = Vec::new();
        if self.shifting.is_some() {
            f.push(Field::Shift);
        }
        if self.pressure.is_some() || self.viscous.is_some() || self.artificial_viscosity.is_some() {
            f.push(Field::Acceleration);
        }
        if self.conduction.is_some() {
            f.push(Field::EnergyRate);
        }
        f
    }

    /// Sum every term over the pairs of each owned fluid particle: set the shifting
    /// direction, add the forces to the acceleration and the heating to dU/dt, and add each
    /// isothermal wall group's heat flow into the fluid to `wall_heat`.
    pub fn evaluate<K: Kernel>(&self, kernel: &K, p: &mut Particles, nb: &Neighbours, wall_heat: &mut [ExactSum], scratch: &mut PairScratch) {
        // SAFETY: `isa()` takes only a set the CPU has.
        #[cfg(target_arch = "x86_64")]
        match crate::simd::isa() {
            crate::simd::Isa::Avx512 => return unsafe { self.evaluate_avx512(kernel, p, nb, wall_heat, scratch) },
            crate::simd::Isa::Avx2 => return unsafe { self.evaluate_avx2(kernel, p, nb, wall_heat, scratch) },
            crate::simd::Isa::Scalar => {}
        }
        self.evaluate_with(kernel, p, nb, wall_heat, scratch)
    }

    /// `evaluate_with` compiled for AVX-512, whose 32 vector registers hold the sums that
    /// otherwise go to memory every pair; bitwise the same results (no contraction into fused
    /// multiply-adds).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and VL and POPCNT.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,popcnt")]
    unsafe fn evaluate_avx512<K: Kernel>(&self, kernel: &K, p: &mut Particles, nb: &Neighbours, wall_heat: &mut [ExactSum], scratch: &mut PairScratch) {
        self.evaluate_with(kernel, p, nb, wall_heat, scratch)
    }

    /// `evaluate_with` compiled for AVX2 (three-operand instructions, 256-bit vectors);
    /// bitwise the same results.
    ///
    /// # Safety
    /// The CPU must have AVX2 and POPCNT.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,popcnt")]
    unsafe fn evaluate_avx2<K: Kernel>(&self, kernel: &K, p: &mut Particles, nb: &Neighbours, wall_heat: &mut [ExactSum], scratch: &mut PairScratch) {
        self.evaluate_with(kernel, p, nb, wall_heat, scratch)
    }

    /// The sums themselves.
    #[inline(always)]
    fn evaluate_with<K: Kernel>(&self, kernel: &K, p: &mut Particles, nb: &Neighbours, wall_heat: &mut [ExactSum], scratch: &mut PairScratch) {
        self.gather(p, scratch);
        let PairScratch { gathered, mirror_mask, interior, sums } = scratch;
        // The sums are zero between evaluations (the last one took them), so only new places
        // need zeros.
        sums.resize(p.n_owned, Sums::default());
        let Particles { n_owned, kind, acc, energy_rate, shift, conductivity, .. } = p;
        let view = PairInputs { gathered, mirror_mask, kind, cond: conductivity.as_deref(), n_owned: *n_owned };
        for (row, &i) in nb.order().iter().enumerate() {
            let i = i as usize;
            // Most rows are interior: an owned fluid particle with owned fluid partners, none
            // near a mirrored wall. Their pass has no test of either end.
            let row_interior = interior[i] && nb.partners(row).iter().fold(true, |all, &j| all & interior[j as usize]);
            if row_interior {
                self.row::<K, true>(kernel, i, nb.row(row), &view, sums, wall_heat);
            } else {
                self.row::<K, false>(kernel, i, nb.row(row), &view, sums, wall_heat);
            }
        }
        let kind = view.kind;
        for i in (0..*n_owned).filter(|&i| kind[i] == FLUID) {
            let s = std::mem::take(&mut sums[i]);
            if let Some(sh) = &self.shifting {
                shift.as_mut().expect("shift field")[i] = sh.direction(s.grad_c);
            }
            if let Some(acc) = acc {
                if let Some(pf) = &self.pressure {
                    acc[i] += s.a_p / pf.mass;
                }
                if let Some(v) = &self.viscous {
                    acc[i] += s.a_v / v.mass;
                }
                if self.artificial_viscosity.is_some() {
                    acc[i] += s.a_av;
                }
            }
            if let Some(c) = &self.conduction {
                energy_rate.as_mut().expect("energy rate field")[i] += s.heat / c.mass;
            }
        }
    }

    /// Add the terms of particle i's row `pairs` to i's sums (if i is an owned fluid
    /// particle) and to each partner's (if it is one). `INTERIOR`: i and every partner are
    /// owned fluid particles away from mirrored walls, so neither end needs a test.
    #[inline(always)]
    fn row<K: Kernel, const INTERIOR: bool>(&self, kernel: &K, i: usize, pairs: impl Iterator<Item = Pair>, v: &PairInputs, sums: &mut [Sums], wall_heat: &mut [ExactSum]) {
        let second_derivatives = self.viscous.is_some() || self.conduction.is_some();
        let is_target = |i: usize| INTERIOR || (i < v.n_owned && v.kind[i] == FLUID);
        let i_target = is_target(i);
        let me = &v.gathered[i];
        // i's sums so far (from the rows before) in registers while its row adds to them in
        // order; no other pair of the row touches them.
        let mut mine = if i_target { sums[i] } else { Sums::default() };
        for Pair { j, w, f, lap } in pairs {
            let j_target = is_target(j);
            if !i_target && !j_target {
                continue;
            }
            let other = &v.gathered[j];
            let r = me.x - other.x;
            let inv_nn = if second_derivatives { me.inv_n * other.inv_n } else { 0.0 };
            // i's part of each antisymmetric term; j's part of shifting.
            let mut part = Sums::default();
            let mut grad_c_j = Vector::zeros();
            if let Some(s) = &self.shifting {
                let weight = s.weight(w, f);
                part.grad_c = Shifting::pair(r, weight, other.inv_n);
                grad_c_j = Shifting::pair(-r, weight, me.inv_n);
            }
            if self.pressure.is_some() {
                part.a_p = PressureForce::pair(r, f, me.q, other.q);
            }
            if let Some(visc) = &self.viscous {
                part.a_v = visc.pair(lap, inv_nn, me.v - other.v);
            }
            let a_av = self.artificial_viscosity.as_ref().and_then(|av| av.pair(r, r.norm_squared(), f, me.n, other.n, me.v - other.v));
            if i_target {
                mine.add(&part, a_av);
            }
            if j_target {
                part.grad_c = grad_c_j;
                sums[j].add_as_partner(&part, a_av);
            }
            if let Some(c) = &self.conduction {
                let (k_ij, t_ij) = (c.k_ij(v.cond, i, j), me.t - other.t);
                if INTERIOR {
                    // Both fluid, away from mirrored walls: no wall heat, no mirror pairs.
                    let heat = Conduction::pair(k_ij, t_ij, lap, inv_nn);
                    mine.heat += heat;
                    sums[j].heat -= heat;
                } else {
                    if i_target {
                        c.add_pair(kernel, &mut mine.heat, wall_heat, v.kind[j], v.mirror_mask[i], &me.x, &other.x, k_ij, t_ij, lap, inv_nn);
                    }
                    if j_target {
                        c.add_pair(kernel, &mut sums[j].heat, wall_heat, v.kind[i], v.mirror_mask[j], &other.x, &me.x, k_ij, -t_ij, lap, inv_nn);
                    }
                }
            }
        }
        if i_target {
            sums[i] = mine;
        }
    }

    /// The fields the terms read of every particle (halo included), one record each, the
    /// mirrored walls near each, and which are owned fluid particles away from them, into
    /// `scratch`.
    fn gather(&self, p: &Particles, scratch: &mut PairScratch) {
        scratch.mirror_mask.clear();
        scratch.mirror_mask.extend(p.pos.iter().map(|x| self.conduction.as_ref().map_or(0, |c| c.mirrors_near(x))));
        scratch.interior.clear();
        scratch.interior.extend((0..p.len()).map(|j| j < p.n_owned && p.kind[j] == FLUID && scratch.mirror_mask[j] == 0));
        let out = &mut scratch.gathered;
        out.clear();
        out.extend((0..p.len()).map(|j| Gathered {
            x: p.pos[j],
            v: p.vel.as_ref().map_or(Vector::zeros(), |v| v[j]),
            n: p.n[j],
            // 1/n once per particle, so that no pair term divides by n.
            inv_n: 1.0 / p.n[j],
            q: self.pressure.map_or(0.0, |pf| pf.p_over_n2(p.p.as_ref().expect("pressure field")[j], p.n[j], p.pos[j].y)),
            t: p.temp.as_ref().map_or(0.0, |t| t[j]),
        }));
    }
}

/// What the pair terms read of a particle, in one cache line, so that a pair loads one record
/// of its neighbour rather than a value from each field.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct Gathered {
    /// Position (m).
    x: Vector,
    /// Velocity (m/s); zero without flow.
    v: Vector,
    /// Number density n (1/m^d).
    n: f64,
    /// 1/n (m^d).
    inv_n: f64,
    /// p/n^2 of the pressure force (or p'/n^2 with a hydrostatic split); zero without it.
    q: f64,
    /// Temperature (K); zero without heat.
    t: f64,
}
