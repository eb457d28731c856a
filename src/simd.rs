//! The instruction sets the hot loops are compiled for, and the neighbour search's candidate
//! filter in a form for each: a scalar loop for any CPU, an AVX2 one (four candidates per
//! instruction, kept candidates packed by a permutation from a table) and an AVX-512 one
//! (eight per instruction, packed by a compress). The best the CPU has is chosen at run time,
//! so that one binary serves a workstation and a cluster's compute nodes alike; every form
//! gives bitwise the same lists.

use crate::math::{Vector, DIM};

/// Extra entries the output buffers of `Filter::keep` need past the candidates: the vector
/// forms write whole vectors.
pub const SLACK: usize = 8;

/// An instruction set the hot loops are compiled for, from the least to the most capable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// x86-64's baseline (SSE2), or any other architecture.
    Scalar,
    /// AVX2 with POPCNT.
    Avx2,
    /// AVX-512 F and VL with POPCNT.
    Avx512,
}

impl Isa {
    /// The name `THERMOSPH_SIMD` takes.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    /// The most capable set this CPU has.
    pub fn detected() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            let popcnt = is_x86_feature_detected!("popcnt");
            if popcnt && is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512vl")
            {
                return Isa::Avx512;
            }
            if popcnt && is_x86_feature_detected!("avx2") {
                return Isa::Avx2;
            }
        }
        Isa::Scalar
    }

    /// Every set, from the least to the most capable.
    pub const ALL: [Isa; 3] = [Isa::Scalar, Isa::Avx2, Isa::Avx512];

    /// The set named by `THERMOSPH_SIMD` (`scalar`, `avx2` or `avx512`), which may take a less
    /// capable set than the CPU has (to compare the forms), else the detected one. Each set
    /// holds the features of the ones before it.
    pub fn from_env() -> anyhow::Result<Isa> {
        let detected = Isa::detected();
        let name = match std::env::var(SIMD_ENV) {
            Ok(name) => name,
            Err(std::env::VarError::NotPresent) => return Ok(detected),
            Err(e) => anyhow::bail!("{SIMD_ENV}: {e}"),
        };
        let Some(&isa) = Isa::ALL.iter().find(|i| i.name() == name) else {
            let names: Vec<&str> = Isa::ALL.iter().map(|i| i.name()).collect();
            anyhow::bail!("{SIMD_ENV} = {name:?} is not one of {names:?}");
        };
        anyhow::ensure!(
            isa <= detected,
            "{SIMD_ENV} = {name:?} asks for more than this CPU has (it has {:?})",
            detected.name()
        );
        Ok(isa)
    }
}

/// The environment variable that picks the instruction set.
pub const SIMD_ENV: &str = "THERMOSPH_SIMD";

static CHOSEN: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();

/// Choose the instruction set once, by `Isa::from_env`. The program calls it at start-up, so
/// that a bad `THERMOSPH_SIMD` stops it with a message before any work.
pub fn init() -> anyhow::Result<Isa> {
    let isa = Isa::from_env()?;
    Ok(*CHOSEN.get_or_init(|| isa))
}

/// The chosen instruction set. Where `init` was not called (a library user), `Isa::from_env`
/// chooses it here, and a bad `THERMOSPH_SIMD` panics.
pub fn isa() -> Isa {
    *CHOSEN.get_or_init(|| Isa::from_env().unwrap_or_else(|e| panic!("{e:#}")))
}

/// The candidate filter of one instruction set.
pub trait Filter {
    /// Of the candidates `idx` at coordinates `coords` (one slice per dimension), write those
    /// with |x_i - x_j|^2 < r2 to the front of `list`, and their squared distances to the
    /// same places of `d2`, in candidate order; return how many. `list` and `d2` hold at
    /// least `idx.len() + SLACK` entries.
    ///
    /// # Safety
    /// The CPU must have the filter's instruction set.
    unsafe fn keep(
        xi: &Vector,
        r2: f64,
        idx: &[u32],
        coords: [&[f64]; DIM],
        list: &mut [u32],
        d2: &mut [f64],
    ) -> usize;
}

/// The scalar form: every candidate is written, and kept by advancing the count only when it
/// lies inside, so there is no branch on the distance (which a random lattice makes
/// unpredictable).
pub struct Scalar;

impl Filter for Scalar {
    #[inline(always)]
    unsafe fn keep(
        xi: &Vector,
        r2: f64,
        idx: &[u32],
        coords: [&[f64]; DIM],
        list: &mut [u32],
        d2: &mut [f64],
    ) -> usize {
        check_lengths(idx, coords, list, d2);
        let mut kept = 0;
        for (k, &j) in idx.iter().enumerate() {
            let mut s = 0.0;
            for d in 0..DIM {
                let e = xi[d] - coords[d][k];
                s += e * e;
            }
            list[kept] = j;
            d2[kept] = s;
            kept += (s < r2) as usize;
        }
        kept
    }
}

/// What every form relies on: one coordinate per candidate in each dimension, and `SLACK`
/// more output entries than candidates.
#[inline(always)]
fn check_lengths(idx: &[u32], coords: [&[f64]; DIM], list: &[u32], d2: &[f64]) {
    assert!(
        coords.iter().all(|c| c.len() == idx.len())
            && list.len() >= idx.len() + SLACK
            && d2.len() >= idx.len() + SLACK
    );
}

/// The AVX2 form: four candidates at a time, the same operations in the same order as the
/// scalar form (so the same squared distances). The last vector loads only the candidates
/// left. The kept lanes' bits index a table of permutations that pack them to the front,
/// which are stored as whole vectors (hence `SLACK`).
#[cfg(target_arch = "x86_64")]
pub struct Avx2;

/// For each 4-bit mask of kept lanes, the 32-bit lanes that pack them to the front: of the
/// squared distances (two 32-bit lanes per f64) and of the indices.
#[cfg(target_arch = "x86_64")]
static PACK: [([i32; 8], [i32; 8]); 16] = {
    let mut t = [([0; 8], [0; 8]); 16];
    let mut mask = 0;
    while mask < 16 {
        let (mut kept, mut lane) = (0, 0);
        while lane < 4 {
            if mask & (1 << lane) != 0 {
                t[mask].0[2 * kept] = 2 * lane;
                t[mask].0[2 * kept + 1] = 2 * lane + 1;
                t[mask].1[kept] = lane;
                kept += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    t
};

#[cfg(target_arch = "x86_64")]
impl Filter for Avx2 {
    #[target_feature(enable = "avx2,popcnt")]
    #[inline]
    unsafe fn keep(
        xi: &Vector,
        r2: f64,
        idx: &[u32],
        coords: [&[f64]; DIM],
        list: &mut [u32],
        d2: &mut [f64],
    ) -> usize {
        use std::arch::x86_64::*;
        check_lengths(idx, coords, list, d2);
        let r2v = _mm256_set1_pd(r2);
        let (lanes_64, lanes_32) = (_mm256_setr_epi64x(0, 1, 2, 3), _mm_setr_epi32(0, 1, 2, 3));
        let mut kept = 0;
        let mut k = 0;
        while k < idx.len() {
            // All ones in the lanes that hold a candidate, of 64 bits (coordinates) and of 32 (indices).
            let left = (idx.len() - k).min(4);
            let lanes = _mm256_cmpgt_epi64(_mm256_set1_epi64x(left as i64), lanes_64);
            let mut s = _mm256_setzero_pd();
            for d in 0..DIM {
                let x = _mm256_maskload_pd(coords[d].as_ptr().add(k), lanes);
                let e = _mm256_sub_pd(_mm256_set1_pd(xi[d]), x);
                s = _mm256_add_pd(s, _mm256_mul_pd(e, e));
            }
            let inside =
                _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(s, r2v), _mm256_castsi256_pd(lanes));
            let mask = _mm256_movemask_pd(inside) as usize;
            let (pack_d2, pack_j) = &PACK[mask];
            let j = _mm_maskload_epi32(
                idx.as_ptr().add(k) as *const i32,
                _mm_cmpgt_epi32(_mm_set1_epi32(left as i32), lanes_32),
            );
            let packed_s = _mm256_permutevar8x32_epi32(
                _mm256_castpd_si256(s),
                _mm256_loadu_si256(pack_d2.as_ptr() as *const __m256i),
            );
            _mm256_storeu_si256(d2.as_mut_ptr().add(kept) as *mut __m256i, packed_s);
            let packed_j = _mm256_permutevar8x32_epi32(
                _mm256_castsi128_si256(j),
                _mm256_loadu_si256(pack_j.as_ptr() as *const __m256i),
            );
            _mm_storeu_si128(
                list.as_mut_ptr().add(kept) as *mut __m128i,
                _mm256_castsi256_si128(packed_j),
            );
            kept += mask.count_ones() as usize;
            k += 4;
        }
        kept
    }
}

/// The AVX-512 form: eight candidates at a time, the same operations in the same order as
/// the scalar form (so the same squared distances), kept lanes packed to the front with a
/// compress and stored as whole vectors (hence `SLACK`).
#[cfg(target_arch = "x86_64")]
pub struct Avx512;

#[cfg(target_arch = "x86_64")]
impl Filter for Avx512 {
    #[target_feature(enable = "avx512f,avx512vl,popcnt")]
    #[inline]
    unsafe fn keep(
        xi: &Vector,
        r2: f64,
        idx: &[u32],
        coords: [&[f64]; DIM],
        list: &mut [u32],
        d2: &mut [f64],
    ) -> usize {
        use std::arch::x86_64::*;
        check_lengths(idx, coords, list, d2);
        let r2v = _mm512_set1_pd(r2);
        let mut kept = 0;
        let mut k = 0;
        while k < idx.len() {
            let left = idx.len() - k;
            let lanes: __mmask8 = if left >= 8 { 0xff } else { (1u8 << left) - 1 };
            let mut s = _mm512_setzero_pd();
            for d in 0..DIM {
                let x = _mm512_maskz_loadu_pd(lanes, coords[d].as_ptr().add(k));
                let e = _mm512_sub_pd(_mm512_set1_pd(xi[d]), x);
                s = _mm512_add_pd(s, _mm512_mul_pd(e, e));
            }
            let inside = _mm512_mask_cmp_pd_mask::<_CMP_LT_OQ>(lanes, s, r2v);
            let j = _mm256_maskz_loadu_epi32(lanes, idx.as_ptr().add(k) as *const i32);
            _mm512_storeu_pd(d2.as_mut_ptr().add(kept), _mm512_maskz_compress_pd(inside, s));
            _mm256_storeu_si256(
                list.as_mut_ptr().add(kept) as *mut __m256i,
                _mm256_maskz_compress_epi32(inside, j),
            );
            kept += inside.count_ones() as usize;
            k += 8;
        }
        kept
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// Of the candidates `idx` at `coords`, what `F` keeps: the indices and the bits of the
    /// squared distances.
    fn kept<F: Filter>(
        xi: &Vector,
        r2: f64,
        idx: &[u32],
        coords: [&[f64]; DIM],
    ) -> (Vec<u32>, Vec<u64>) {
        let n = idx.len();
        let (mut list, mut d2) = (vec![0u32; n + SLACK], vec![0.0; n + SLACK]);
        // SAFETY: the caller checked the CPU; the lengths are those `check_lengths` checks.
        let k = unsafe { F::keep(xi, r2, idx, coords, &mut list, &mut d2) };
        (list[..k].to_vec(), d2[..k].iter().map(|d| d.to_bits()).collect())
    }

    /// `kept` in the form of instruction set `isa`.
    fn kept_in(
        isa: Isa,
        xi: &Vector,
        r2: f64,
        idx: &[u32],
        coords: [&[f64]; DIM],
    ) -> (Vec<u32>, Vec<u64>) {
        match isa {
            Isa::Scalar => kept::<Scalar>(xi, r2, idx, coords),
            Isa::Avx2 => kept::<Avx2>(xi, r2, idx, coords),
            Isa::Avx512 => kept::<Avx512>(xi, r2, idx, coords),
        }
    }

    /// The vector forms this CPU runs. Each one it lacks is a check `test` cannot make here,
    /// recorded as skipped (`crate::testing`), so that a missing form never passes unseen.
    fn vector_forms(test: &str) -> Vec<Isa> {
        let (forms, lacking): (Vec<Isa>, Vec<Isa>) =
            [Isa::Avx2, Isa::Avx512].into_iter().partition(|&f| f <= Isa::detected());
        for f in lacking {
            crate::testing::skipped(test, &format!("this CPU lacks {}", f.name()));
        }
        forms
    }

    /// The squared distances every form keeps are bitwise those the pair terms form from the
    /// same positions, (x_i - x_j).norm_squared(), which they use for the Laplacian factor.
    #[test]
    fn kept_squared_distances_are_those_of_the_pair_terms() {
        let xi = Vector::new(0.2961734012345679, -2.7390625117);
        let n = 37;
        let idx: Vec<u32> = (0..n as u32).collect();
        let at = |k: usize| {
            xi + Vector::new(
                (k as f64 * 0.7548776662466927).fract() - 0.5,
                (k as f64 * 0.5698402909980532).fract() - 0.5,
            ) * 0.3
        };
        let coords: [Vec<f64>; DIM] = std::array::from_fn(|d| (0..n).map(|k| at(k)[d]).collect());
        let c: [&[f64]; DIM] = std::array::from_fn(|d| coords[d].as_slice());
        let want = |list: &[u32]| -> Vec<u64> {
            list.iter().map(|&k| (xi - at(k as usize)).norm_squared().to_bits()).collect()
        };
        for isa in std::iter::once(Isa::Scalar)
            .chain(vector_forms("kept_squared_distances_are_those_of_the_pair_terms"))
        {
            let (list, d2) = kept_in(isa, &xi, 1.0, &idx, c);
            assert_eq!(list.len(), n, "{}: every candidate is inside", isa.name());
            assert_eq!(d2, want(&list), "{}", isa.name());
        }
    }

    /// Every form this CPU has keeps the same candidates as the scalar one, with bitwise the
    /// same squared distances: for every pattern of inside and outside of up to 12 candidates
    /// (every kept-lane mask at every position, every tail length), with candidates exactly on
    /// the support radius (which the comparison must leave out) and at NaN among the outside
    /// ones. The particle sits at the origin, so a lane past the end, which loads zeros, would
    /// be inside if it were not masked.
    #[test]
    fn vector_and_scalar_filters_agree() {
        let forms = vector_forms("vector_and_scalar_filters_agree");
        let (xi, r2) = (Vector::zeros(), 1.0);
        for n in 0..=12usize {
            let idx: Vec<u32> = (0..n as u32).map(|k| 1000 + 7 * k).collect();
            for pattern in 0u32..1 << n {
                let at = |k: usize| -> [f64; DIM] {
                    match (pattern >> k & 1, k % 3) {
                        (1, _) => [0.5, k as f64 / 16.0 - 0.5],
                        (_, 0) => [1.0, 0.0],
                        (_, 1) => [0.75, -0.75],
                        _ => [f64::NAN, 0.0],
                    }
                };
                let coords: [Vec<f64>; DIM] =
                    std::array::from_fn(|d| (0..n).map(|k| at(k)[d]).collect());
                let c: [&[f64]; DIM] = std::array::from_fn(|d| coords[d].as_slice());
                let scalar = kept::<Scalar>(&xi, r2, &idx, c);
                assert_eq!(
                    scalar.0.len(),
                    pattern.count_ones() as usize,
                    "the scalar form keeps the inside ones"
                );
                for &isa in &forms {
                    assert_eq!(
                        kept_in(isa, &xi, r2, &idx, c),
                        scalar,
                        "{}, {n} candidates, pattern {pattern:b}",
                        isa.name()
                    );
                }
            }
        }
    }
}
