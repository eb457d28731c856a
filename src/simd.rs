//! The neighbour search's candidate filter in two forms that give bitwise the same lists: a
//! scalar loop for any CPU, and an AVX-512 one (eight candidates per instruction, kept
//! candidates packed by a compress) chosen at run time where the CPU has it, so that one binary
//! serves a workstation and a cluster's compute nodes alike.

use crate::math::{Vector, DIM};

/// Extra entries the output buffers of `keep_within_support` need past the candidates:
/// the wide form writes whole vectors.
pub const SLACK: usize = 8;

/// Whether this CPU runs the AVX-512 form (checked once, then cached by the standard library).
#[inline]
pub fn wide() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512vl") && is_x86_feature_detected!("popcnt")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Of the candidates `idx` at coordinates `coords` (one slice per dimension), write those
/// with |x_i - x_j|^2 < r2 to the front of `list`, and their squared distances to the same
/// places of `d2`, in candidate order; return how many. `list` and `d2` hold at least
/// `idx.len() + SLACK` entries. `WIDE` takes the AVX-512 form.
///
/// # Safety
/// `WIDE` only where `wide()` holds.
#[inline(always)]
pub unsafe fn keep_within_support<const WIDE: bool>(xi: &Vector, r2: f64, idx: &[u32], coords: [&[f64]; DIM], list: &mut [u32], d2: &mut [f64]) -> usize {
    assert!(coords.iter().all(|c| c.len() == idx.len()) && list.len() >= idx.len() + SLACK && d2.len() >= idx.len() + SLACK);
    #[cfg(target_arch = "x86_64")]
    if WIDE {
        // SAFETY: the caller's `WIDE` vouches for the CPU; the lengths are checked above.
        return keep_within_support_avx512(xi, r2, idx, coords, list, d2);
    }
    keep_within_support_scalar(xi, r2, idx, coords, list, d2)
}

/// The scalar form: every candidate is written, and kept by advancing the count only when it
/// lies inside, so there is no branch on the distance (which a random lattice makes
/// unpredictable).
#[inline(always)]
fn keep_within_support_scalar(xi: &Vector, r2: f64, idx: &[u32], coords: [&[f64]; DIM], list: &mut [u32], d2: &mut [f64]) -> usize {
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

/// The AVX-512 form: eight candidates at a time, the same operations in the same order as
/// the scalar form (so the same squared distances), kept lanes packed to the front with a
/// compress and stored as whole vectors (hence `SLACK`).
///
/// # Safety
/// The CPU must have AVX-512 F and VL and POPCNT; `coords` as long as `idx`, `list` and `d2` at least
/// `idx.len() + SLACK` long.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,popcnt")]
#[inline]
unsafe fn keep_within_support_avx512(xi: &Vector, r2: f64, idx: &[u32], coords: [&[f64]; DIM], list: &mut [u32], d2: &mut [f64]) -> usize {
    use std::arch::x86_64::*;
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
        _mm256_storeu_si256(list.as_mut_ptr().add(kept) as *mut __m256i, _mm256_maskz_compress_epi32(inside, j));
        kept += inside.count_ones() as usize;
        k += 8;
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both forms keep the same candidates with bitwise the same squared distances, for every
    /// tail length (the wide form's masked last vector), with candidates exactly on the support
    /// radius among them (offsets on a grid of 1/8, exact in binary), which the comparison must
    /// leave out.
    #[test]
    fn wide_and_scalar_filters_agree() {
        if !wide() {
            eprintln!("no AVX-512 on this CPU: only the scalar form runs");
            return;
        }
        let xi = Vector::new(0.5, -0.25);
        let r2 = 0.0625;
        for n in 0..40usize {
            let idx: Vec<u32> = (0..n as u32).map(|k| 1000 + 7 * k).collect();
            // Offsets of -3/8 ..= 3/8: scattered along x, row by row along y.
            let offset = |k: usize, d: usize| (if d == 0 { (k * 2654435761) % 7 } else { (k / 7) % 7 }) as f64 / 8.0 - 0.375;
            let coords: [Vec<f64>; DIM] = std::array::from_fn(|d| (0..n).map(|k| xi[d] + offset(k, d)).collect());
            let c: [&[f64]; DIM] = std::array::from_fn(|d| coords[d].as_slice());
            let (mut la, mut da) = (vec![0u32; n + SLACK], vec![0.0; n + SLACK]);
            let (mut lb, mut db) = (la.clone(), da.clone());
            let ka = keep_within_support_scalar(&xi, r2, &idx, c, &mut la, &mut da);
            // SAFETY: `wide()` holds, and the lengths are those `keep_within_support` checks.
            let kb = unsafe { keep_within_support_avx512(&xi, r2, &idx, c, &mut lb, &mut db) };
            assert_eq!(ka, kb, "{n} candidates");
            let on_radius = (0..n).filter(|&k| (0..DIM).map(|d| offset(k, d).powi(2)).sum::<f64>() == r2).count();
            assert!(n < 20 || (ka > 0 && ka < n && on_radius > 0), "the test lattice should keep some, drop some, and touch the radius");
            assert_eq!(la[..ka], lb[..kb], "{n} candidates");
            assert!(da[..ka].iter().zip(&db[..kb]).all(|(a, b)| a.to_bits() == b.to_bits()), "{n} candidates");
        }
    }
}
