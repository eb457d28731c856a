//! Order-independent sums for diagnostics: each term is rounded once to a fixed-point integer
//! (resolution `scale * 2^-80`), and integers add associatively, so a sum over particles gives
//! the same bits on any number of ranks and in any order.

/// Fixed-point accumulator. Terms must stay below `scale * 2^46` in magnitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExactSum {
    scale: f64,
    acc: i128,
}

const FRACTION_BITS: i32 = 80;

impl ExactSum {
    /// An empty sum whose terms are of order `scale` (any positive number; it sets resolution).
    pub fn new(scale: f64) -> Self {
        assert!(scale > 0.0 && scale.is_finite(), "ExactSum scale must be positive and finite");
        Self { scale, acc: 0 }
    }

    /// Add one term.
    #[inline]
    pub fn add(&mut self, x: f64) {
        let q = (x / self.scale * 2f64.powi(FRACTION_BITS)).round();
        self.acc = self.acc.wrapping_add(q as i128);
    }

    /// The accumulated integer, for reduction across ranks.
    pub fn raw(&self) -> i128 {
        self.acc
    }

    /// Add an integer accumulated elsewhere with the same scale.
    pub fn add_raw(&mut self, raw: i128) {
        self.acc = self.acc.wrapping_add(raw);
    }

    /// The sum as f64.
    pub fn value(&self) -> f64 {
        self.acc as f64 * 2f64.powi(-FRACTION_BITS) * self.scale
    }

    /// Start again from zero.
    pub fn clear(&mut self) {
        self.acc = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
