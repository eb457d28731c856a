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
use crate::physics::{eta2, laplacian_factor};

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
/// evaluations), those of artificial viscosity apart, and only where it is on.
#[derive(Debug, Clone, Default)]
pub struct PairScratch {
    gathered: Vec<Gathered>,
    mirror_mask: Vec<u8>,
    interior: Vec<bool>,
    sums: Vec<Sums>,
    a_av: Vec<Vector>,
}

/// What a row's pass reads besides the sums.
struct PairInputs<'a> {
    gathered: &'a [Gathered],
    mirror_mask: &'a [u8],
    interior: &'a [bool],
    kind: &'a [Kind],
    cond: Option<&'a [f64]>,
    n_owned: usize,
    /// eta^2 of the second-derivative sums (m^2).
    e2: f64,
}

/// The terms of a case, one bit each (`PairTerms::present`). A bit set is the const parameter
/// of the passes over the rows (`PairTerms::rows`), compiled once for each set, so that a term
/// the case does not call for costs no test in a pair, and one it calls for no test of whether
/// it is there.
const SHIFTING: u8 = 1;
const PRESSURE: u8 = 2;
const VISCOUS: u8 = 4;
const ARTIFICIAL_VISCOSITY: u8 = 8;
const CONDUCTION: u8 = 16;

/// Pair (i, j)'s parts of the terms (`PairTerms::parts`).
struct Parts {
    /// i's part of shifting, pressure and viscosity (its heat stays zero: that is the
    /// conduction of the rows).
    of_i: Sums,
    /// j's part of shifting.
    grad_c_j: Vector,
    /// i's part of the artificial viscosity, for an approaching pair.
    a_av: Option<Vector>,
    /// The second-derivative sums' pair factor (`physics::laplacian_factor`) and 1/(n_i n_j).
    lap: f64,
    inv_nn: f64,
}

/// Call `$body` with `$t` the const of the term set `$terms` (one arm per set of the five bits).
macro_rules! with_term_set {
    ($terms:expr, $t:ident => $body:expr) => {
        with_term_set!(@arms $terms, $t, $body; 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28 29 30 31)
    };
    (@arms $terms:expr, $t:ident, $body:expr; $($n:literal)*) => {
        match $terms {
            $($n => {
                const $t: u8 = $n;
                $body
            })*
            _ => unreachable!("five term bits"),
        }
    };
}

/// A particle's sum of each term over its pairs (or one pair's part of them) but artificial
/// viscosity: grad C of shifting, m a of the pressure and viscous forces, m dU/dt of
/// conduction. The sum of artificial viscosity, a, is kept apart (`PairScratch::a_av`), so that
/// the cases without it, most of them, hold no place for it.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    grad_c: Vector,
    a_p: Vector,
    a_v: Vector,
    heat: f64,
}

impl Sums {
    /// Add pair (i, j)'s parts `part` to i's sums (conduction apart).
    #[inline(always)]
    fn add(&mut self, part: &Sums) {
        self.grad_c += part.grad_c;
        self.a_p += part.a_p;
        self.a_v += part.a_v;
    }

    /// Add pair (j, i)'s parts to j's sums from pair (i, j)'s: the negatives of the
    /// antisymmetric terms, and j's own shifting part `part.grad_c`.
    #[inline(always)]
    fn add_as_partner(&mut self, part: &Sums) {
        self.grad_c += part.grad_c;
        self.a_p -= part.a_p;
        self.a_v -= part.a_v;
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

    /// The terms present, as bits.
    fn present(&self) -> u8 {
        [
            (self.shifting.is_some(), SHIFTING),
            (self.pressure.is_some(), PRESSURE),
            (self.viscous.is_some(), VISCOUS),
            (self.artificial_viscosity.is_some(), ARTIFICIAL_VISCOSITY),
            (self.conduction.is_some(), CONDUCTION),
        ]
        .into_iter()
        .filter_map(|(on, bit)| on.then_some(bit))
        .fold(0, |set, bit| set | bit)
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
        if self.pressure.is_some() || self.viscous.is_some() || self.artificial_viscosity.is_some()
        {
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
    pub fn evaluate<K: Kernel>(
        &self,
        kernel: &K,
        p: &mut Particles,
        nb: &Neighbours,
        wall_heat: &mut [ExactSum],
        scratch: &mut PairScratch,
    ) {
        self.gather(p, scratch);
        let PairScratch { gathered, mirror_mask, interior, sums, a_av } = scratch;
        // The sums are zero between evaluations (the last one took them), so only new places
        // need zeros.
        sums.resize(p.n_owned, Sums::default());
        a_av.resize(
            if self.artificial_viscosity.is_some() { p.n_owned } else { 0 },
            Vector::zeros(),
        );
        let Particles { n_owned, kind, acc, energy_rate, shift, conductivity, .. } = p;
        let view = PairInputs {
            gathered,
            mirror_mask,
            interior,
            kind,
            cond: conductivity.as_deref(),
            n_owned: *n_owned,
            e2: eta2(kernel.h()),
        };
        self.sum_rows(&|r| kernel.w_and_f(r).1, nb, &view, sums, a_av, wall_heat);
        let kind = view.kind;
        for i in (0..*n_owned).filter(|&i| kind[i] == FLUID) {
            let s = std::mem::take(&mut sums[i]);
            let a_av = if self.artificial_viscosity.is_some() {
                std::mem::take(&mut a_av[i])
            } else {
                Vector::zeros()
            };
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
                    acc[i] += a_av;
                }
            }
            if let Some(c) = &self.conduction {
                energy_rate.as_mut().expect("energy rate field")[i] += s.heat / c.mass;
            }
        }
    }

    /// Add every row's terms to the sums, row after row in the global order, in runs of interior
    /// rows and of the others, each in the pass compiled for the terms present; return how many
    /// rows the interior pass took. `kernel_f`: the kernel's F(r) (for conduction's mirror
    /// pairs); `a_av`: the sums of artificial viscosity (empty without it).
    fn sum_rows(
        &self,
        kernel_f: &dyn Fn(f64) -> f64,
        nb: &Neighbours,
        view: &PairInputs,
        sums: &mut [Sums],
        a_av: &mut [Vector],
        wall_heat: &mut [ExactSum],
    ) -> usize {
        let (rows, terms) = (nb.order().len(), self.present());
        let (mut row, mut interior) = (0, 0);
        while row < rows {
            let end = with_term_set!(terms, T => self.rows::<T, true>(kernel_f, nb, row, view, sums, a_av, wall_heat));
            interior += end - row;
            row = with_term_set!(terms, T => self.rows::<T, false>(kernel_f, nb, end, view, sums, a_av, wall_heat));
        }
        interior
    }

    /// Pair (i, j)'s parts of the terms for which `on` is true, from i's and j's records and
    /// the pair's kernel values.
    #[inline(always)]
    fn parts(
        &self,
        on: impl Fn(u8) -> bool,
        me: &Gathered,
        other: &Gathered,
        w: f64,
        f: f64,
        e2: f64,
    ) -> Parts {
        let r = me.x - other.x;
        // The same number as the neighbour search's squared distance: the same positions (they
        // do not move between the search and the pair terms), and the squares of the same
        // differences summed in the same order (`simd::Filter`; a test there checks it).
        let d2 = r.norm_squared();
        let (lap, inv_nn) = if on(VISCOUS | CONDUCTION) {
            (laplacian_factor(d2, f, e2), me.inv_n * other.inv_n)
        } else {
            (0.0, 0.0)
        };
        let mut of_i = Sums::default();
        let mut grad_c_j = Vector::zeros();
        if on(SHIFTING) {
            let s = self.shifting.expect("shifting is on");
            let weight = s.weight(w, f);
            of_i.grad_c = Shifting::pair(r, weight, other.inv_n);
            grad_c_j = Shifting::pair(-r, weight, me.inv_n);
        }
        if on(PRESSURE) {
            of_i.a_p = PressureForce::pair(r, f, me.q, other.q);
        }
        if on(VISCOUS) {
            of_i.a_v = self.viscous.expect("viscosity is on").pair(lap, inv_nn, me.v - other.v);
        }
        let a_av = if on(ARTIFICIAL_VISCOSITY) {
            self.artificial_viscosity.expect("artificial viscosity is on").pair(
                r,
                d2,
                f,
                me.n,
                other.n,
                me.v - other.v,
            )
        } else {
            None
        };
        Parts { of_i, grad_c_j, a_av, lap, inv_nn }
    }

    /// Add the terms `TERMS` (`present`) of the rows from `first` on that are interior
    /// (`INTERIOR`) or not, up to the first row of the other kind, to the sums of their particles
    /// and partners; return that row (or the row count). An interior row is an owned fluid
    /// particle's with owned fluid partners, none near a mirrored wall: most rows are, and their
    /// pass has no test of either end. Each pass is compiled for each term set and instruction
    /// set (not for each kernel: `kernel_f`, used only by the mirror pairs of conduction, is
    /// called through a pointer).
    #[allow(clippy::too_many_arguments)]
    fn rows<const TERMS: u8, const INTERIOR: bool>(
        &self,
        kernel_f: &dyn Fn(f64) -> f64,
        nb: &Neighbours,
        first: usize,
        v: &PairInputs,
        sums: &mut [Sums],
        a_av: &mut [Vector],
        wall_heat: &mut [ExactSum],
    ) -> usize {
        // SAFETY: `isa()` takes only a set the CPU has.
        #[cfg(target_arch = "x86_64")]
        match crate::simd::isa() {
            crate::simd::Isa::Avx512 => {
                return unsafe {
                    self.rows_avx512::<TERMS, INTERIOR>(
                        kernel_f, nb, first, v, sums, a_av, wall_heat,
                    )
                }
            }
            crate::simd::Isa::Avx2 => {
                return unsafe {
                    self.rows_avx2::<TERMS, INTERIOR>(kernel_f, nb, first, v, sums, a_av, wall_heat)
                }
            }
            crate::simd::Isa::Scalar => {}
        }
        self.rows_with::<TERMS, INTERIOR>(kernel_f, nb, first, v, sums, a_av, wall_heat)
    }

    /// `rows_with` compiled for AVX-512, whose 32 vector registers hold the sums that otherwise
    /// go to memory every pair; bitwise the same results (no contraction into fused
    /// multiply-adds).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and VL and POPCNT.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,popcnt")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn rows_avx512<const TERMS: u8, const INTERIOR: bool>(
        &self,
        kernel_f: &dyn Fn(f64) -> f64,
        nb: &Neighbours,
        first: usize,
        v: &PairInputs,
        sums: &mut [Sums],
        a_av: &mut [Vector],
        wall_heat: &mut [ExactSum],
    ) -> usize {
        self.rows_with::<TERMS, INTERIOR>(kernel_f, nb, first, v, sums, a_av, wall_heat)
    }

    /// `rows_with` compiled for AVX2 (three-operand instructions, 256-bit vectors); bitwise the
    /// same results.
    ///
    /// # Safety
    /// The CPU must have AVX2 and POPCNT.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,popcnt")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn rows_avx2<const TERMS: u8, const INTERIOR: bool>(
        &self,
        kernel_f: &dyn Fn(f64) -> f64,
        nb: &Neighbours,
        first: usize,
        v: &PairInputs,
        sums: &mut [Sums],
        a_av: &mut [Vector],
        wall_heat: &mut [ExactSum],
    ) -> usize {
        self.rows_with::<TERMS, INTERIOR>(kernel_f, nb, first, v, sums, a_av, wall_heat)
    }

    /// The pass of `rows` itself.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn rows_with<const TERMS: u8, const INTERIOR: bool>(
        &self,
        kernel_f: &dyn Fn(f64) -> f64,
        nb: &Neighbours,
        first: usize,
        v: &PairInputs,
        sums: &mut [Sums],
        a_av: &mut [Vector],
        wall_heat: &mut [ExactSum],
    ) -> usize {
        // What makes the unchecked indexing of the interior rows sound: one sum per owned
        // particle (of artificial viscosity too, where it is on), and a record for every
        // particle (`gather`).
        assert!(
            sums.len() == v.n_owned && v.n_owned <= v.gathered.len(),
            "sums for the owned particles, records for all"
        );
        assert!(
            TERMS & ARTIFICIAL_VISCOSITY == 0 || a_av.len() == v.n_owned,
            "sums of artificial viscosity for the owned particles"
        );
        // A term missing from `TERMS` would be left out without a word.
        debug_assert_eq!(TERMS, self.present(), "the pass for the terms present");
        for (row, &i) in nb.order().iter().enumerate().skip(first) {
            let i = i as usize;
            if (v.interior[i]
                && nb.partners(row).iter().fold(true, |all, &j| all & v.interior[j as usize]))
                != INTERIOR
            {
                return row;
            }
            self.row::<TERMS, INTERIOR>(kernel_f, i, nb.row(row), v, sums, a_av, wall_heat);
        }
        nb.order().len()
    }

    /// Add the terms `TERMS` of particle i's row `pairs` to i's sums (if i is an owned fluid
    /// particle) and to each partner's (if it is one), artificial viscosity to `a_av`, with the
    /// wall heat and the mirror pairs of conduction (`kernel_f`: the kernel's F(r)).
    /// `INTERIOR`: i and every partner are owned fluid particles away from mirrored walls, so
    /// neither end needs a test and a partner's index needs no bounds check.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn row<const TERMS: u8, const INTERIOR: bool>(
        &self,
        kernel_f: &dyn Fn(f64) -> f64,
        i: usize,
        pairs: impl Iterator<Item = Pair>,
        v: &PairInputs,
        sums: &mut [Sums],
        a_av: &mut [Vector],
        wall_heat: &mut [ExactSum],
    ) {
        let on = |bits: u8| TERMS & bits != 0;
        let conduction = self.conduction.as_ref().filter(|_| on(CONDUCTION));
        let is_target = |i: usize| INTERIOR || (i < v.n_owned && v.kind[i] == FLUID);
        let i_target = is_target(i);
        let me = &v.gathered[i];
        // i's sums so far (from the rows before) in registers while its row adds to them in
        // order; no other pair of the row touches them.
        let mut mine = if i_target { sums[i] } else { Sums::default() };
        let mut mine_av =
            if i_target && on(ARTIFICIAL_VISCOSITY) { a_av[i] } else { Vector::zeros() };
        for Pair { j, w, f } in pairs {
            let j_target = is_target(j);
            if !i_target && !j_target {
                continue;
            }
            let other = partner::<INTERIOR, _>(v.gathered, j);
            let parts = self.parts(on, me, other, w, f, v.e2);
            if i_target {
                mine.add(&parts.of_i);
            }
            if j_target {
                partner_mut::<INTERIOR, _>(sums, j)
                    .add_as_partner(&Sums { grad_c: parts.grad_c_j, ..parts.of_i });
            }
            if let Some(a) = parts.a_av {
                if i_target {
                    mine_av += a;
                }
                if j_target {
                    *partner_mut::<INTERIOR, _>(a_av, j) -= a;
                }
            }
            if let Some(c) = conduction {
                let (k_ij, t_ij) = (c.k_ij(v.cond, i, j), me.t - other.t);
                if INTERIOR {
                    // Both fluid, away from mirrored walls: no wall heat, no mirror pairs.
                    let heat = Conduction::pair(k_ij, t_ij, parts.lap, parts.inv_nn);
                    mine.heat += heat;
                    partner_mut::<INTERIOR, _>(sums, j).heat -= heat;
                } else {
                    if i_target {
                        c.add_pair(
                            kernel_f,
                            &mut mine.heat,
                            wall_heat,
                            v.kind[j],
                            v.mirror_mask[i],
                            &me.x,
                            &other.x,
                            k_ij,
                            t_ij,
                            parts.lap,
                            parts.inv_nn,
                        );
                    }
                    if j_target {
                        c.add_pair(
                            kernel_f,
                            &mut sums[j].heat,
                            wall_heat,
                            v.kind[i],
                            v.mirror_mask[j],
                            &other.x,
                            &me.x,
                            k_ij,
                            -t_ij,
                            parts.lap,
                            parts.inv_nn,
                        );
                    }
                }
            }
        }
        if i_target {
            sums[i] = mine;
            if on(ARTIFICIAL_VISCOSITY) {
                a_av[i] = mine_av;
            }
        }
    }

    /// The fields the terms read of every particle (halo included), one record each, the
    /// mirrored walls near each, and which are owned fluid particles away from them, into
    /// `scratch`.
    fn gather(&self, p: &Particles, scratch: &mut PairScratch) {
        scratch.mirror_mask.clear();
        scratch.mirror_mask.extend(
            p.pos.iter().map(|x| self.conduction.as_ref().map_or(0, |c| c.mirrors_near(x))),
        );
        scratch.interior.clear();
        scratch.interior.extend(
            (0..p.len())
                .map(|j| j < p.n_owned && p.kind[j] == FLUID && scratch.mirror_mask[j] == 0),
        );
        let out = &mut scratch.gathered;
        out.clear();
        out.extend((0..p.len()).map(|j| Gathered {
            x: p.pos[j],
            v: p.vel.as_ref().map_or(Vector::zeros(), |v| v[j]),
            n: p.n[j],
            // 1/n once per particle, so that no pair term divides by n.
            inv_n: 1.0 / p.n[j],
            q: self.pressure.map_or(0.0, |pf| {
                pf.p_over_n2(p.p.as_ref().expect("pressure field")[j], p.n[j], p.pos[j].y)
            }),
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

/// Partner j's entry of `entries`, without a bounds check in an interior row (`UNCHECKED`).
/// SAFETY of the unchecked form: an interior row's partners are owned particles (`gather`
/// marks only those below `n_owned` interior), and `PairTerms::rows_with` asserts that the sums
/// (those of artificial viscosity too, where it is on) hold `n_owned` entries and the records
/// at least that many.
#[inline(always)]
fn partner<const UNCHECKED: bool, T>(entries: &[T], j: usize) -> &T {
    debug_assert!(j < entries.len());
    if UNCHECKED {
        unsafe { entries.get_unchecked(j) }
    } else {
        &entries[j]
    }
}

/// `partner`, to write.
#[inline(always)]
fn partner_mut<const UNCHECKED: bool, T>(entries: &mut [T], j: usize) -> &mut T {
    debug_assert!(j < entries.len());
    if UNCHECKED {
        unsafe { entries.get_unchecked_mut(j) }
    } else {
        &mut entries[j]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::SerialDomain;
    use crate::kernel::WendlandC2;
    use crate::solver::Solver;

    /// Every term on: shifting, pressure, viscosity, artificial viscosity and conduction with a
    /// conductivity field, isothermal walls left and right, mirrored adiabatic walls below and
    /// above.
    const EVERY_TERM: &str = r#"
        [geometry]
        width = 1.0
        height = 1.0
        [resolution]
        nx = 20
        kernel = "wendland_c2"
        [fluid]
        density = 1.0
        viscosity = 0.01
        conductivity = 0.01
        heat_capacity = 1.0
        expansion = 1.0
        [[regions]]
        x = [0.5, 2.0]
        conductivity = 0.03
        [walls.left]
        thermal = "isothermal"
        temperature = 1.0
        [walls.right]
        thermal = "isothermal"
        temperature = 0.0
        [walls.bottom]
        [walls.top]
        [thermal]
        initial_temperature = 0.5
        adiabatic_walls = "mirror"
        [flow]
        gravity = 1.0
        buoyancy = "boussinesq"
        sound_speed = 5.0
        shifting = 1.0
        artificial_viscosity = 0.1
        [run]
        end_time = 1.0
    "#;

    fn noise(k: u64) -> f64 {
        let x = k.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// `sum_rows`, which takes runs of interior rows through their own pass and the other rows
    /// through the general one, each compiled for the instruction set the CPU has, sums bitwise
    /// what the general row (compiled for the baseline) sums over every row, for each of the 32
    /// sets of the five terms, on jittered particles with random velocities and temperatures.
    #[test]
    fn sum_rows_sums_what_the_general_row_sums_for_every_term_set() {
        let (_, prm) = crate::params::load(EVERY_TERM, &[]).expect("case is valid");
        let mut p = crate::setup::initial_particles(&prm);
        for i in 0..p.len() {
            if p.kind[i] == FLUID {
                p.pos[i] +=
                    Vector::new(noise(3 * i as u64), noise(3 * i as u64 + 1)) * (0.2 * prm.dx);
                p.vel.as_mut().expect("velocity")[i] =
                    Vector::new(noise(5 * i as u64), noise(5 * i as u64 + 1));
                p.temp.as_mut().expect("temperature")[i] = 0.5 + 0.5 * noise(7 * i as u64);
            }
        }
        // The solver sets the densities, pressures and wall states the pair terms read.
        let s = Solver::new(prm.clone(), p, SerialDomain).expect("solver");
        let (p, kernel) = (&s.p, WendlandC2::new(prm.h));
        let nb = Neighbours::build(&kernel, &p.pos, &p.gid, &p.kind, p.n_owned, prm.origin());
        let every = PairTerms {
            shifting: Some(Shifting {
                a: prm.shifting,
                h: prm.h,
                inv_w_dx: 1.0 / kernel.w(prm.dx),
            }),
            pressure: Some(PressureForce { mass: prm.mass, split: prm.hydrostatic_split() }),
            viscous: Some(ViscousForce::new(prm.mass, prm.mu * prm.laplacian_scale)),
            artificial_viscosity: Some(ArtificialViscosity::new(
                prm.artificial_viscosity,
                prm.c0,
                prm.h,
            )),
            conduction: Some(Conduction::new(
                prm.mass,
                prm.k,
                prm.laplacian_scale,
                prm.h,
                prm.support,
                &prm.walls,
                prm.mirror_adiabatic,
            )),
        };
        assert!(p.conductivity.is_some(), "a conductivity field");
        let bits = |sums: &[Sums], a_av: &[Vector]| -> Vec<u64> {
            let sums = sums.iter().flat_map(|s| {
                [s.grad_c, s.a_p, s.a_v].into_iter().flat_map(|v| [v.x, v.y]).chain([s.heat])
            });
            sums.chain(a_av.iter().flat_map(|a| [a.x, a.y])).map(f64::to_bits).collect()
        };
        for set in 0..32u8 {
            let on = |bit: u8| set & bit != 0;
            let terms = PairTerms {
                shifting: every.shifting.filter(|_| on(SHIFTING)),
                pressure: every.pressure.filter(|_| on(PRESSURE)),
                viscous: every.viscous.filter(|_| on(VISCOUS)),
                artificial_viscosity: every
                    .artificial_viscosity
                    .filter(|_| on(ARTIFICIAL_VISCOSITY)),
                conduction: every.conduction.clone().filter(|_| on(CONDUCTION)),
            };
            assert_eq!(terms.present(), set);
            let mut scratch = PairScratch::default();
            terms.gather(p, &mut scratch);
            let view = PairInputs {
                gathered: &scratch.gathered,
                mirror_mask: &scratch.mirror_mask,
                interior: &scratch.interior,
                kind: &p.kind,
                cond: p.conductivity.as_deref(),
                n_owned: p.n_owned,
                e2: eta2(prm.h),
            };
            let groups = prm.walls.len();
            let av_len = if on(ARTIFICIAL_VISCOSITY) { p.n_owned } else { 0 };
            let (mut sums, mut a_av, mut heat) = (
                vec![Sums::default(); p.n_owned],
                vec![Vector::zeros(); av_len],
                vec![ExactSum::new(1.0); groups],
            );
            let kernel_f = |r: f64| kernel.w_and_f(r).1;
            let taken = terms.sum_rows(&kernel_f, &nb, &view, &mut sums, &mut a_av, &mut heat);
            let (mut want, mut want_av, mut want_heat) = (
                vec![Sums::default(); p.n_owned],
                vec![Vector::zeros(); av_len],
                vec![ExactSum::new(1.0); groups],
            );
            for (row, &i) in nb.order().iter().enumerate() {
                with_term_set!(set, T => terms.row::<T, false>(&kernel_f, i as usize, nb.row(row), &view, &mut want, &mut want_av, &mut want_heat));
            }
            assert!(
                bits(&sums, &a_av) == bits(&want, &want_av),
                "term set {set:05b}: the sums differ"
            );
            assert!(
                heat.iter().zip(&want_heat).all(|(a, b)| a.raw() == b.raw()),
                "term set {set:05b}: the wall heat differs"
            );
            // Each term present sums something, and each term absent nothing.
            let sum_of = |term: fn(&Sums) -> [f64; 2]| sums.iter().any(|s| term(s) != [0.0; 2]);
            type TermSum = (u8, fn(&Sums) -> [f64; 2]);
            let fields: [TermSum; 4] = [
                (SHIFTING, |s| [s.grad_c.x, s.grad_c.y]),
                (PRESSURE, |s| [s.a_p.x, s.a_p.y]),
                (VISCOUS, |s| [s.a_v.x, s.a_v.y]),
                (CONDUCTION, |s| [s.heat, 0.0]),
            ];
            for (bit, term) in fields {
                assert_eq!(sum_of(term), on(bit), "term set {set:05b}, term {bit:05b}");
            }
            assert_eq!(
                a_av.iter().any(|a| *a != Vector::zeros()),
                on(ARTIFICIAL_VISCOSITY),
                "term set {set:05b}, artificial viscosity"
            );
            // The interior pass took part, and so did the general one.
            let rows = nb.order().len();
            assert!(
                taken > rows / 4 && taken < rows,
                "term set {set:05b}: the interior pass took {taken} of {rows} rows"
            );
        }
    }
}
