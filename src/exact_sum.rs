//! Order-independent sums for diagnostics: each term is rounded once to a fixed-point integer
//! (resolution `scale * 2^-80`), and integers add associatively, so a sum over particles gives
//! the same bits on any number of ranks and in any order.

/// Fixed-point accumulator. Terms must stay below `scale * 2^46` in magnitude. A term beyond
/// that (or not finite), or a sum that leaves the range, makes the sum lost: its value is then
/// NaN, also after it is joined with other sums, never a saturated or wrapped number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExactSum {
    scale: f64,
    acc: i128,
}

const FRACTION_BITS: i32 = 80;

/// The accumulator of a lost sum; no sum in range reaches it (terms stay below 2^126 in the
/// accumulator's units, and the sum is checked).
const LOST: i128 = i128::MIN;

/// The largest term magnitude in the accumulator's units, 2^126.
const TERM_LIMIT: f64 = (1u128 << 126) as f64;

impl ExactSum {
    /// An empty sum whose terms are of order `scale` (any positive number; it sets resolution).
    pub fn new(scale: f64) -> Self {
        assert!(scale > 0.0 && scale.is_finite(), "ExactSum scale must be positive and finite");
        Self { scale, acc: 0 }
    }

    /// Add one term.
    #[inline]
    pub fn add(&mut self, x: f64) {
        let q = x / self.scale * 2f64.powi(FRACTION_BITS);
        // Also a NaN: not below the limit.
        if q.abs() < TERM_LIMIT {
            self.add_raw(round_to_i128(q));
        } else {
            self.acc = LOST;
        }
    }

    /// The accumulated integer, for reduction across ranks.
    pub fn raw(&self) -> i128 {
        self.acc
    }

    /// Add an integer accumulated elsewhere with the same scale (lost if either sum is).
    pub fn add_raw(&mut self, raw: i128) {
        self.acc = match self.acc.checked_add(raw) {
            Some(sum) if self.acc != LOST && raw != LOST => sum,
            _ => LOST,
        };
    }

    /// The sum as f64; NaN for a lost sum.
    pub fn value(&self) -> f64 {
        if self.acc == LOST {
            return f64::NAN;
        }
        self.acc as f64 * 2f64.powi(-FRACTION_BITS) * self.scale
    }

    /// Start again from zero.
    pub fn clear(&mut self) {
        self.acc = 0;
    }
}

/// `q.round() as i128` (halves away from zero; NaN to 0, saturating past the range), formed
/// from the bits of q: on x86-64 without SSE4.1 both of those are library calls, and a sum over
/// every particle each step adds one term per particle.
#[inline]
fn round_to_i128(q: f64) -> i128 {
    let bits = q.to_bits();
    let fraction = bits & ((1u64 << 52) - 1);
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let negative = bits >> 63 == 1;
    // |q| = m 2^e with the 53-bit significand m (subnormals round to 0 below).
    let (m, e) = (fraction | 1u64 << 52, biased - 1075);
    let magnitude: i128 = match e {
        _ if biased == 0x7ff && fraction != 0 => return 0,
        // |q| >= 2^127: out of range, as the cast saturates.
        75.. => return if negative { i128::MIN } else { i128::MAX },
        0.. => (m as i128) << e,
        // Add half of the last kept place, then drop the places below it.
        -53..=-1 => ((m + (1u64 << (-e - 1))) >> -e) as i128,
        _ => 0,
    };
    if negative {
        -magnitude
    } else {
        magnitude
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_from_the_bits_is_the_standard_rounding() {
        let mut values = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4503599627370495.5,
            4503599627370497.0,
            9007199254740993.0,
            1e-310,
            f64::MIN_POSITIVE,
            2f64.powi(126),
            -2f64.powi(126),
            2f64.powi(127),
            -2f64.powi(127),
            2f64.powi(128),
            2f64.powi(127).next_down(),
            -2f64.powi(127).next_down(),
            -1e-310,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MAX,
        ];
        // Every exponent of the range with scattered significands, and their halves.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for e in -60..=130 {
            for _ in 0..200 {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let m = 1.0 + (state >> 12) as f64 / 2f64.powi(52);
                let v = m * 2f64.powi(e);
                values.extend([v, -v, v.trunc() + 0.5, -(v.trunc() + 0.5)]);
            }
        }
        for q in values {
            assert_eq!(round_to_i128(q), q.round() as i128, "{q:e}");
        }
    }

    #[test]
    fn order_does_not_change_the_bits() {
        let xs: Vec<f64> = (0..1000).map(|i| ((i * 7919) % 1013) as f64 * 1.37e-3 - 0.6).collect();
        let mut a = ExactSum::new(1.0);
        let mut b = ExactSum::new(1.0);
        xs.iter().for_each(|&x| a.add(x));
        xs.iter().rev().for_each(|&x| b.add(x));
        assert_eq!(a.raw(), b.raw());
        let plain: f64 = xs.iter().sum();
        assert!((a.value() - plain).abs() < 1e-12);
    }

    /// A term beyond the range, a sum that leaves it, and a join with a lost sum each give NaN.
    #[test]
    fn a_sum_out_of_range_is_lost_not_wrapped() {
        let mut big = ExactSum::new(1e-300);
        big.add(1.0);
        assert!(big.value().is_nan(), "a term 1e300 times the scale: {}", big.value());
        let mut many = ExactSum::new(1.0);
        for _ in 0..3 {
            many.add(2f64.powi(45));
        }
        assert_eq!(many.value(), 3.0 * 2f64.powi(45), "in range");
        let mut over = ExactSum::new(1.0);
        (0..3).for_each(|_| over.add(2f64.powi(46).next_down()));
        over.add(-1.0);
        assert!(over.value().is_nan(), "the sum left the range: {}", over.value());
        let mut joined = ExactSum::new(1.0);
        joined.add(1.0);
        joined.add_raw(big.raw());
        assert!(joined.value().is_nan(), "joined with a lost sum: {}", joined.value());
        let mut nan = ExactSum::new(1.0);
        nan.add(f64::NAN);
        assert!(nan.value().is_nan());
    }

    /// Terms of order `scale` (here not 1), split between two partial sums as between two
    /// ranks and joined through `raw` and `add_raw`, give the bits of one sum over them all,
    /// and its value is the plain sum to the resolution.
    #[test]
    fn partial_sums_join_to_the_whole_at_any_scale() {
        let scale = 3.7e5;
        let xs: Vec<f64> =
            (0..1000).map(|i| (((i * 7919) % 1013) as f64 / 1013.0 - 0.4) * scale).collect();
        let (mut whole, mut first, mut second) =
            (ExactSum::new(scale), ExactSum::new(scale), ExactSum::new(scale));
        xs.iter().for_each(|&x| whole.add(x));
        xs[..400].iter().for_each(|&x| first.add(x));
        xs[400..].iter().for_each(|&x| second.add(x));
        first.add_raw(second.raw());
        assert_eq!(first, whole);
        let plain: f64 = xs.iter().sum();
        assert!((whole.value() - plain).abs() < 1e-9 * scale, "{} against {plain}", whole.value());
    }
}
