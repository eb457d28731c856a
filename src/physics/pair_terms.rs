//! Every pair term a case calls for, summed in one pass over the pairs: each pair's
//! separation, distance and kernel values and both particles' fields are loaded once for all
//! of them, and each term but shifting is computed once for both particles of the pair. The
//! pressure, viscous, artificial-viscosity and conduction terms are antisymmetric,
//! term_ji = -term_ij, and exactly so in floating point (they are products of r_ij, v_ij or
//! T_i - T_j with factors formed the same way from either end), so j takes the negative of i's.
//! Each term keeps its own sum per particle, filled in the global order of the partners (see
//! `neighbours`), so the result is that of summing the terms one after another over each
//! particle's neighbour list.
//!
//! A pair term is one type implementing [`PairTerm`] in its own physics file (its pair
//! formula, what it reads and writes, how its sum is applied) and one line of the
//! [`pair_terms!`](crate::pair_terms) registration in `pipeline`, which makes the set of terms
//! ([`TermSet`]) the pass below is compiled for.

use crate::exact_sum::ExactSum;
use crate::kernel::Kernel;
use crate::math::Vector;
use crate::neighbours::{Neighbours, Pair};
use crate::particles::{Field, Kind, Particles, FLUID};
use crate::physics::{eta2, laplacian_factor};

/// One pair term: its part of a pair, summed per particle, and what the sum does.
pub trait PairTerm {
    /// The effect's name (`check`, the profile).
    const EFFECT: &'static str;
    /// Whether it takes the pair's second-derivative factors (`PairAt::lap`, `PairAt::inv_nn`),
    /// computed once for all the terms that do.
    const LAPLACIAN: bool = false;
    /// What it sums per particle.
    type Sum: SumValue;
    /// Fields of neighbours it reads besides position and number density.
    fn reads(&self) -> &'static [Field];
    /// Fields it writes on owned fluid particles.
    fn writes(&self) -> &'static [Field];
    /// Fill what it alone reads of particle `j` into `rec` (once per particle, not per pair).
    fn record(&self, _p: &Particles, _j: usize, _rec: &mut Record) {}
    /// The mirrored walls within the support of a particle at `x`, one bit each; rows with a
    /// particle near one take the general pass.
    fn mirrors_near(&self, _x: &Vector) -> u8 {
        0
    }
    /// Add pair (i, j)'s part to i's sum `sum_i` and pair (j, i)'s to j's `sum_j`, each where
    /// that particle is an owned fluid one (`Some`), and any heat from a wall to `wall_heat`.
    /// `INTERIOR`: both are, and neither is near a mirrored wall.
    fn add<const INTERIOR: bool>(
        &self,
        pair: &PairAt,
        sum_i: Option<&mut Self::Sum>,
        sum_j: Option<&mut Self::Sum>,
        wall_heat: &mut [ExactSum],
    );
    /// Apply owned fluid particle i's summed `sum` to the field it writes.
    fn apply(&self, i: usize, sum: Self::Sum, p: &mut Particles);
}

/// A per-particle sum: a vector or a number.
pub trait SumValue: Copy + Default + std::ops::AddAssign + std::ops::SubAssign {
    /// Append the bits of its components to `out` (for bitwise comparisons).
    fn push_bits(&self, out: &mut Vec<u64>);
}

impl SumValue for f64 {
    fn push_bits(&self, out: &mut Vec<u64>) {
        out.push(self.to_bits());
    }
}

impl SumValue for Vector {
    fn push_bits(&self, out: &mut Vec<u64>) {
        out.extend(self.iter().map(|c| c.to_bits()));
    }
}

/// The registered terms (made by [`pair_terms!`](crate::pair_terms)): each present or not,
/// one bit each in `present`, with a struct of every term's sum, `Sums`.
pub trait TermSet {
    /// One particle's sum of each term.
    type Sums: Copy + Default;
    /// How many terms are registered (bits 0 to `COUNT - 1`).
    const COUNT: usize;
    /// The bits of the terms that take the second-derivative factors.
    const LAPLACIAN: u8;
    /// The terms present, one bit each in registration order.
    fn present(&self) -> u8;
    /// Each term present, by name, reads and writes, in registration order.
    fn each(&self) -> Vec<&dyn TermInfo>;
    /// `PairTerm::record` of every term present.
    fn record(&self, p: &Particles, j: usize, rec: &mut Record);
    /// `PairTerm::mirrors_near` of every term present, joined.
    fn mirrors_near(&self, x: &Vector) -> u8;
    /// `PairTerm::add` of the terms `TERMS`.
    ///
    /// # Safety
    /// `TERMS` must be `present()`: a term of `TERMS` is taken without a test that it is there.
    unsafe fn add<const TERMS: u8, const INTERIOR: bool>(
        &self,
        pair: &PairAt,
        sum_i: Option<&mut Self::Sums>,
        sum_j: Option<&mut Self::Sums>,
        wall_heat: &mut [ExactSum],
    );
    /// `PairTerm::apply` of every term present, in registration order.
    fn apply(&self, i: usize, sums: Self::Sums, p: &mut Particles);
    /// Append the bits of every term's sum in `sums` to `out`.
    fn push_bits(sums: &Self::Sums, out: &mut Vec<u64>);
    /// Whether the sum of term `bit` is nonzero in `sums`.
    fn sums_any(sums: &Self::Sums, bit: u8) -> bool;

    /// Names of the terms present, in the order their sums are applied.
    fn effects(&self) -> Vec<&'static str> {
        self.each().iter().map(|t| t.effect()).collect()
    }

    /// Fields of neighbours the terms read: number density (every pair's 1/n), and each
    /// term's.
    fn reads(&self) -> Vec<Field> {
        union(
            std::iter::once(&[Field::NumberDensity][..])
                .chain(self.each().iter().map(|t| t.reads())),
        )
    }

    /// Fields the terms write on owned particles.
    fn writes(&self) -> Vec<Field> {
        union(self.each().iter().map(|t| t.writes()))
    }

    /// Sum every term over the pairs of each owned fluid particle and apply the sums (set the
    /// shifting direction, add the forces to the acceleration and the heating to dU/dt), and
    /// add each isothermal wall group's heat flow into the fluid to `wall_heat`.
    fn evaluate<K: Kernel>(
        &self,
        kernel: &K,
        p: &mut Particles,
        nb: &Neighbours,
        wall_heat: &mut [ExactSum],
        scratch: &mut PairScratch<Self::Sums>,
    ) where
        Self: Sized,
    {
        gather(self, p, scratch);
        // The sums are zero between evaluations (the last one took them), so only new places
        // need zeros.
        scratch.sums.resize(p.n_owned, Self::Sums::default());
        let PairScratch { gathered, mirror_mask, interior, sums } = scratch;
        let inputs = PairInputs {
            gathered,
            mirror_mask,
            interior,
            kind: &p.kind,
            cond: p.conductivity.as_deref(),
            n_owned: p.n_owned,
            e2: eta2(kernel.h()),
            kernel_f: &|r| kernel.w_and_f(r).1,
        };
        sum_rows(self, nb, &inputs, &mut Accumulators { sums, wall_heat });
        for (i, sum) in sums.iter_mut().enumerate() {
            if p.kind[i] == FLUID {
                self.apply(i, std::mem::take(sum), p);
            }
        }
    }

    /// The terms of `set` (bits of `present`) alone.
    fn subset(&self, set: u8) -> Self;
}

/// A term's name, reads and writes, whatever its type.
pub trait TermInfo {
    /// `PairTerm::EFFECT`.
    fn effect(&self) -> &'static str;
    /// `PairTerm::reads`.
    fn reads(&self) -> &'static [Field];
    /// `PairTerm::writes`.
    fn writes(&self) -> &'static [Field];
}

impl<T: PairTerm> TermInfo for T {
    fn effect(&self) -> &'static str {
        T::EFFECT
    }
    fn reads(&self) -> &'static [Field] {
        PairTerm::reads(self)
    }
    fn writes(&self) -> &'static [Field] {
        PairTerm::writes(self)
    }
}

/// The fields of `lists`, each once, in the order first met.
fn union<'a>(lists: impl Iterator<Item = &'a [Field]>) -> Vec<Field> {
    let mut out: Vec<Field> = Vec::new();
    for f in lists.flatten() {
        if !out.contains(f) {
            out.push(*f);
        }
    }
    out
}

/// Register the pair terms, in the order their sums are applied: `name: Type = |prm| term`,
/// where `term` is the `Option<Type>` a case's `Params` `prm` calls for. Makes `PairTerms` (a
/// field `Option<Type>` for each), `PairSums` (one particle's sum of each), their [`TermSet`]
/// and `PairTerms::from_case`, from the case's type `case: Type;` given first.
#[macro_export]
macro_rules! pair_terms {
    (case: $case:ty; $( $(#[$doc:meta])* $name:ident: $ty:ty = |$prm:ident| $build:expr; )*) => {
        /// The pair terms of a case; a term the case does not call for is `None`.
        #[derive(Debug, Clone, Default)]
        pub struct PairTerms {
            $( $(#[$doc])* pub $name: Option<$ty>, )*
        }

        /// One particle's sum of each pair term.
        #[derive(Debug, Clone, Copy, Default)]
        pub struct PairSums {
            $( $name: <$ty as $crate::physics::pair_terms::PairTerm>::Sum, )*
        }

        /// Each term's bit is `1 << TermIndex::name`.
        #[allow(non_camel_case_types)]
        #[repr(u8)]
        enum TermIndex {
            $( $name, )*
        }

        impl PairTerms {
            /// The terms the case `prm` calls for.
            pub fn from_case(prm: &$case) -> Self {
                Self { $( $name: { let $prm = prm; $build }, )* }
            }
        }

        impl $crate::physics::pair_terms::TermSet for PairTerms {
            type Sums = PairSums;
            const COUNT: usize = [$( stringify!($name), )*].len();
            const LAPLACIAN: u8 = 0 $( | if <$ty as $crate::physics::pair_terms::PairTerm>::LAPLACIAN {
                1 << TermIndex::$name as u8
            } else {
                0
            } )*;

            fn present(&self) -> u8 {
                0 $( | if self.$name.is_some() { 1 << TermIndex::$name as u8 } else { 0 } )*
            }

            fn each(&self) -> Vec<&dyn $crate::physics::pair_terms::TermInfo> {
                let mut out: Vec<&dyn $crate::physics::pair_terms::TermInfo> = Vec::new();
                $( if let Some(t) = &self.$name { out.push(t); } )*
                out
            }

            #[inline(always)]
            fn record(
                &self,
                p: &$crate::particles::Particles,
                j: usize,
                rec: &mut $crate::physics::pair_terms::Record,
            ) {
                $( if let Some(t) = &self.$name {
                    $crate::physics::pair_terms::PairTerm::record(t, p, j, rec);
                } )*
            }

            #[inline(always)]
            fn mirrors_near(&self, x: &$crate::math::Vector) -> u8 {
                0 $( | self.$name.as_ref().map_or(0, |t| {
                    $crate::physics::pair_terms::PairTerm::mirrors_near(t, x)
                }) )*
            }

            #[inline(always)]
            unsafe fn add<const TERMS: u8, const INTERIOR: bool>(
                &self,
                pair: &$crate::physics::pair_terms::PairAt,
                mut sum_i: Option<&mut PairSums>,
                mut sum_j: Option<&mut PairSums>,
                wall_heat: &mut [$crate::exact_sum::ExactSum],
            ) {
                $( if TERMS & (1 << TermIndex::$name as u8) != 0 {
                    // SAFETY: the caller's `TERMS` is `present()`, of which this term is one.
                    let t = unsafe { self.$name.as_ref().unwrap_unchecked() };
                    $crate::physics::pair_terms::PairTerm::add::<INTERIOR>(
                        t,
                        pair,
                        sum_i.as_deref_mut().map(|s| &mut s.$name),
                        sum_j.as_deref_mut().map(|s| &mut s.$name),
                        wall_heat,
                    );
                } )*
            }

            #[inline(always)]
            fn apply(&self, i: usize, sums: PairSums, p: &mut $crate::particles::Particles) {
                $( if let Some(t) = &self.$name {
                    $crate::physics::pair_terms::PairTerm::apply(t, i, sums.$name, p);
                } )*
            }

            fn push_bits(sums: &PairSums, out: &mut Vec<u64>) {
                $( $crate::physics::pair_terms::SumValue::push_bits(&sums.$name, out); )*
            }

            fn sums_any(sums: &PairSums, bit: u8) -> bool {
                let mut bits = Vec::new();
                $( if bit == 1 << TermIndex::$name as u8 {
                    $crate::physics::pair_terms::SumValue::push_bits(&sums.$name, &mut bits);
                } )*
                bits.iter().any(|&b| f64::from_bits(b) != 0.0)
            }

            fn subset(&self, set: u8) -> Self {
                Self { $( $name: self.$name.clone().filter(|_| set & (1 << TermIndex::$name as u8) != 0), )* }
            }
        }
    };
}

/// Scratch space of `TermSet::evaluate`, kept between evaluations so that its memory is
/// reused rather than allocated every step: the gathered records, each particle's mirrored
/// walls within the support (`PairTerm::mirrors_near`; zero without them), whether it is an
/// owned fluid particle away from them, and the sums `S` of the owned particles (all zero
/// between evaluations).
#[derive(Debug, Clone)]
pub struct PairScratch<S> {
    gathered: Vec<Record>,
    mirror_mask: Vec<u8>,
    interior: Vec<bool>,
    sums: Vec<S>,
}

impl<S> Default for PairScratch<S> {
    fn default() -> Self {
        Self {
            gathered: Vec::new(),
            mirror_mask: Vec::new(),
            interior: Vec::new(),
            sums: Vec::new(),
        }
    }
}

/// What a row's pass reads besides the sums.
pub struct PairInputs<'a> {
    gathered: &'a [Record],
    /// Each particle's mirrored walls within the support (`PairTerm::mirrors_near`).
    pub mirror_mask: &'a [u8],
    interior: &'a [bool],
    /// Each particle's kind.
    pub kind: &'a [Kind],
    /// Each particle's conductivity (W/(m K)), where the particles carry one.
    pub cond: Option<&'a [f64]>,
    n_owned: usize,
    /// eta^2 of the second-derivative sums (m^2).
    e2: f64,
    /// The kernel's F(r) = (dW/dr)/r, for pairs beyond the neighbour lists (conduction's
    /// mirror images), called through a pointer: the passes are compiled for each term set and
    /// instruction set, not for each kernel.
    pub kernel_f: &'a dyn Fn(f64) -> f64,
}

/// What a row's pass adds to: the sums of the owned particles and the wall heat.
struct Accumulators<'a, S> {
    sums: &'a mut [S],
    wall_heat: &'a mut [ExactSum],
}

/// Pair (i, j) as every term sees it.
pub struct PairAt<'a> {
    /// r_ij = x_i - x_j (m).
    pub r: Vector,
    /// |r_ij|^2 (m^2).
    pub d2: f64,
    /// W_ij (1/m^d).
    pub w: f64,
    /// F_ij = (dW/dr)/r at |r_ij| (1/m^(d+2)).
    pub f: f64,
    /// The second-derivative sums' pair factor (`physics::laplacian_factor`); zero unless a
    /// term takes it (`PairTerm::LAPLACIAN`).
    pub lap: f64,
    /// 1/(n_i n_j) (m^2d); zero unless a term takes it.
    pub inv_nn: f64,
    /// i's record.
    pub me: &'a Record,
    /// j's record.
    pub other: &'a Record,
    /// i's index.
    pub i: usize,
    /// j's index.
    pub j: usize,
    /// The row's inputs (kinds, mirrored walls, conductivities, the kernel).
    pub inputs: &'a PairInputs<'a>,
}

/// Call `$body` with `$t` the const of the term set `$terms` (one arm per set of five bits).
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

/// The most terms `with_term_set!` has arms for.
const MOST_TERMS: usize = 5;

/// Add every row's terms to the sums, row after row in the global order, in runs of interior
/// rows and of the others, each in the pass compiled for the terms present; return how many
/// rows the interior pass took.
fn sum_rows<S: TermSet>(
    terms: &S,
    nb: &Neighbours,
    inputs: &PairInputs,
    acc: &mut Accumulators<S::Sums>,
) -> usize {
    const { assert!(S::COUNT <= MOST_TERMS, "more terms than with_term_set! has bits") };
    let (rows, set) = (nb.order().len(), terms.present());
    let (mut row, mut interior) = (0, 0);
    while row < rows {
        let end = with_term_set!(set, T => rows_of::<S, T, true>(terms, nb, row, inputs, acc));
        interior += end - row;
        row = with_term_set!(set, T => rows_of::<S, T, false>(terms, nb, end, inputs, acc));
    }
    interior
}

/// Add the terms `TERMS` (`present`) of the rows from `first` on that are interior
/// (`INTERIOR`) or not, up to the first row of the other kind, to the sums of their particles
/// and partners; return that row (or the row count). An interior row is an owned fluid
/// particle's with owned fluid partners, none near a mirrored wall: most rows are, and their
/// pass has no test of either end. Each pass is compiled for each term set and instruction
/// set.
fn rows_of<S: TermSet, const TERMS: u8, const INTERIOR: bool>(
    terms: &S,
    nb: &Neighbours,
    first: usize,
    inputs: &PairInputs,
    acc: &mut Accumulators<S::Sums>,
) -> usize {
    // SAFETY: `isa()` takes only a set the CPU has.
    #[cfg(target_arch = "x86_64")]
    match crate::simd::isa() {
        crate::simd::Isa::Avx512 => {
            return unsafe { rows_avx512::<S, TERMS, INTERIOR>(terms, nb, first, inputs, acc) }
        }
        crate::simd::Isa::Avx2 => {
            return unsafe { rows_avx2::<S, TERMS, INTERIOR>(terms, nb, first, inputs, acc) }
        }
        crate::simd::Isa::Scalar => {}
    }
    rows_with::<S, TERMS, INTERIOR>(terms, nb, first, inputs, acc)
}

/// `rows_with` compiled for AVX-512, whose 32 vector registers hold the sums that otherwise
/// go to memory every pair; bitwise the same results (no contraction into fused
/// multiply-adds).
///
/// # Safety
/// The CPU must have AVX-512 F and VL and POPCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,popcnt")]
unsafe fn rows_avx512<S: TermSet, const TERMS: u8, const INTERIOR: bool>(
    terms: &S,
    nb: &Neighbours,
    first: usize,
    inputs: &PairInputs,
    acc: &mut Accumulators<S::Sums>,
) -> usize {
    rows_with::<S, TERMS, INTERIOR>(terms, nb, first, inputs, acc)
}

/// `rows_with` compiled for AVX2 (three-operand instructions, 256-bit vectors); bitwise the
/// same results.
///
/// # Safety
/// The CPU must have AVX2 and POPCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn rows_avx2<S: TermSet, const TERMS: u8, const INTERIOR: bool>(
    terms: &S,
    nb: &Neighbours,
    first: usize,
    inputs: &PairInputs,
    acc: &mut Accumulators<S::Sums>,
) -> usize {
    rows_with::<S, TERMS, INTERIOR>(terms, nb, first, inputs, acc)
}

/// The pass of `rows_of` itself.
#[inline(always)]
fn rows_with<S: TermSet, const TERMS: u8, const INTERIOR: bool>(
    terms: &S,
    nb: &Neighbours,
    first: usize,
    inputs: &PairInputs,
    acc: &mut Accumulators<S::Sums>,
) -> usize {
    // What makes the unchecked indexing of the interior rows sound: one sum per owned
    // particle, and a record for every particle (`gather`).
    assert!(
        acc.sums.len() == inputs.n_owned && inputs.n_owned <= inputs.gathered.len(),
        "sums for the owned particles, records for all"
    );
    // A term missing from `TERMS` would be left out without a word, and one of `TERMS` that
    // is not there would be read (`TermSet::add`).
    assert_eq!(TERMS, terms.present(), "the pass for the terms present");
    for (row, &i) in nb.order().iter().enumerate().skip(first) {
        let i = i as usize;
        if (inputs.interior[i]
            && nb.partners(row).iter().fold(true, |all, &j| all & inputs.interior[j as usize]))
            != INTERIOR
        {
            return row;
        }
        // SAFETY: `TERMS` is `present()` (asserted above).
        unsafe { row_of::<S, TERMS, INTERIOR>(terms, i, nb.row(row), inputs, acc) };
    }
    nb.order().len()
}

/// Add the terms `TERMS` of particle i's row `pairs` to i's sums (if i is an owned fluid
/// particle) and to each partner's (if it is one). `INTERIOR`: i and every partner are owned
/// fluid particles away from mirrored walls, so neither end needs a test and a partner's index
/// needs no bounds check.
///
/// # Safety
/// `TERMS` must be `terms.present()` (`TermSet::add`).
#[inline(always)]
unsafe fn row_of<S: TermSet, const TERMS: u8, const INTERIOR: bool>(
    terms: &S,
    i: usize,
    pairs: impl Iterator<Item = Pair>,
    inputs: &PairInputs,
    acc: &mut Accumulators<S::Sums>,
) {
    let is_target = |i: usize| INTERIOR || (i < inputs.n_owned && inputs.kind[i] == FLUID);
    let i_target = is_target(i);
    let me = &inputs.gathered[i];
    // i's sums so far (from the rows before) in registers while its row adds to them in
    // order; no other pair of the row touches them.
    let mut mine = if i_target { acc.sums[i] } else { S::Sums::default() };
    for Pair { j, w, f } in pairs {
        let j_target = is_target(j);
        if !i_target && !j_target {
            continue;
        }
        let other = partner::<INTERIOR, _>(inputs.gathered, j);
        let r = me.x - other.x;
        // The same number as the neighbour search's squared distance: the same positions (they
        // do not move between the search and the pair terms), and the squares of the same
        // differences summed in the same order (`simd::Filter`; a test there checks it).
        let d2 = r.norm_squared();
        let (lap, inv_nn) = if TERMS & S::LAPLACIAN != 0 {
            (laplacian_factor(d2, f, inputs.e2), me.inv_n * other.inv_n)
        } else {
            (0.0, 0.0)
        };
        let pair = PairAt { r, d2, w, f, lap, inv_nn, me, other, i, j, inputs };
        let sum_j = if j_target { Some(partner_mut::<INTERIOR, _>(acc.sums, j)) } else { None };
        let sum_i = if i_target { Some(&mut mine) } else { None };
        // SAFETY: the caller's `TERMS` is `present()`.
        unsafe { terms.add::<TERMS, INTERIOR>(&pair, sum_i, sum_j, acc.wall_heat) };
    }
    if i_target {
        acc.sums[i] = mine;
    }
}

/// The fields the terms read of every particle (halo included), one record each, the
/// mirrored walls near each, and which are owned fluid particles away from them, into
/// `scratch`.
fn gather<S: TermSet>(terms: &S, p: &Particles, scratch: &mut PairScratch<S::Sums>) {
    scratch.mirror_mask.clear();
    scratch.mirror_mask.extend(p.pos.iter().map(|x| terms.mirrors_near(x)));
    scratch.interior.clear();
    scratch.interior.extend(
        (0..p.len()).map(|j| j < p.n_owned && p.kind[j] == FLUID && scratch.mirror_mask[j] == 0),
    );
    let out = &mut scratch.gathered;
    out.clear();
    out.extend((0..p.len()).map(|j| {
        let mut rec = Record {
            x: p.pos[j],
            v: p.vel.as_ref().map_or(Vector::zeros(), |v| v[j]),
            n: p.n[j],
            // 1/n once per particle, so that no pair term divides by n.
            inv_n: 1.0 / p.n[j],
            q: 0.0,
            t: p.temp.as_ref().map_or(0.0, |t| t[j]),
        };
        terms.record(p, j, &mut rec);
        rec
    }));
}

/// What the pair terms read of a particle, in one cache line, so that a pair loads one record
/// of its neighbour rather than a value from each field.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
pub struct Record {
    /// Position (m).
    pub x: Vector,
    /// Velocity (m/s); zero without flow.
    pub v: Vector,
    /// Number density n (1/m^d).
    pub n: f64,
    /// 1/n (m^d).
    pub inv_n: f64,
    /// p/n^2 of the pressure force (or p'/n^2 with a hydrostatic split); zero without it.
    pub q: f64,
    /// Temperature (K); zero without heat.
    pub t: f64,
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
    use crate::pipeline::{PairSums, PairTerms};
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
    /// what the general row (compiled for the baseline) sums over every row, for each set of
    /// the registered terms, on jittered particles with random velocities and temperatures.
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
        let every = PairTerms::from_case(&prm);
        let all_sets = 1u8 << PairTerms::COUNT;
        assert_eq!(every.present(), all_sets - 1, "the case calls for every term");
        assert!(p.conductivity.is_some(), "a conductivity field");
        let bits = |sums: &[PairSums]| -> Vec<u64> {
            let mut out = Vec::new();
            sums.iter().for_each(|s| PairTerms::push_bits(s, &mut out));
            out
        };
        for set in 0..all_sets {
            let terms = every.subset(set);
            assert_eq!(terms.present(), set);
            let mut scratch = PairScratch::default();
            gather(&terms, p, &mut scratch);
            let kernel_f = |r: f64| kernel.w_and_f(r).1;
            let view = PairInputs {
                gathered: &scratch.gathered,
                mirror_mask: &scratch.mirror_mask,
                interior: &scratch.interior,
                kind: &p.kind,
                cond: p.conductivity.as_deref(),
                n_owned: p.n_owned,
                e2: eta2(prm.h),
                kernel_f: &kernel_f,
            };
            let groups = prm.walls.len();
            let (mut sums, mut heat) =
                (vec![PairSums::default(); p.n_owned], vec![ExactSum::new(1.0); groups]);
            let taken = sum_rows(
                &terms,
                &nb,
                &view,
                &mut Accumulators { sums: &mut sums, wall_heat: &mut heat },
            );
            let (mut want, mut want_heat) =
                (vec![PairSums::default(); p.n_owned], vec![ExactSum::new(1.0); groups]);
            let mut general = Accumulators { sums: &mut want, wall_heat: &mut want_heat };
            for (row, &i) in nb.order().iter().enumerate() {
                // SAFETY: `set` is `terms.present()` (asserted above).
                with_term_set!(set, T => unsafe { row_of::<PairTerms, T, false>(&terms, i as usize, nb.row(row), &view, &mut general) });
            }
            assert!(bits(&sums) == bits(&want), "term set {set:05b}: the sums differ");
            assert!(
                heat.iter().zip(&want_heat).all(|(a, b)| a.raw() == b.raw()),
                "term set {set:05b}: the wall heat differs"
            );
            // Each term present sums something, and each term absent nothing.
            for bit in (0..PairTerms::COUNT).map(|k| 1u8 << k) {
                assert_eq!(
                    sums.iter().any(|s| PairTerms::sums_any(s, bit)),
                    set & bit != 0,
                    "term set {set:05b}, term {bit:05b}"
                );
            }
            // The interior pass took part, and so did the general one.
            let rows = nb.order().len();
            assert!(
                taken > rows / 4 && taken < rows,
                "term set {set:05b}: the interior pass took {taken} of {rows} rows"
            );
        }
    }
}
