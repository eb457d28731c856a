//! SPH smoothing kernels behind one trait, so that the loops that evaluate them (the neighbour
//! search's kernel pass, the centre-line sampling of the benchmark) are monomorphised per kernel
//! (static dispatch), and the kernel is chosen by the case (`resolution.kernel`). The stages
//! read the values the search stored; only conduction's mirror pairs evaluate the kernel, through
//! a pointer.

use crate::math::{pi, DIM};
use serde::{Deserialize, Serialize};

/// A radially symmetric smoothing kernel W(r, h) with compact support `support_factor() * h`.
pub trait Kernel: Copy + Send + Sync + 'static {
    /// Kernel for smoothing length `h` (m).
    fn new(h: f64) -> Self;
    /// Support radius in units of h.
    fn support_factor() -> f64;
    /// Smoothing length h (m).
    fn h(&self) -> f64;
    /// Support radius (m): W = 0 beyond it.
    fn support(&self) -> f64 {
        Self::support_factor() * self.h()
    }
    /// W(r) in 1/m^DIM.
    fn w(&self, r: f64) -> f64;
    /// dW/dr in 1/m^(DIM+1); non-positive.
    fn dw_dr(&self, r: f64) -> f64;
    /// W(r) and F(r) = (dW/dr)/r together (F in 1/m^(DIM+2), finite at r = 0), for the pair
    /// lists: grad_i W_ij = F_ij r_ij.
    fn w_and_f(&self, r: f64) -> (f64, f64);
}

/// Kernels a case can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KernelKind {
    /// Wendland (1995) C2, support 2h.
    WendlandC2,
    /// Monaghan & Lattanzio (1985) cubic B-spline, support 2h.
    CubicSpline,
    /// Wendland (1995) C4, support 2h.
    WendlandC4,
    /// Morris (1997) quintic B-spline, support 3h.
    QuinticSpline,
}

/// Evaluate `$body` with `$k` bound to the kernel of kind `$kind` and smoothing length `$h`
/// (static dispatch: `$body` is monomorphised per kernel).
#[macro_export]
macro_rules! with_kernel {
    ($kind:expr, $h:expr, $k:ident => $body:expr) => {
        match $kind {
            $crate::kernel::KernelKind::WendlandC2 => {
                let $k = <$crate::kernel::WendlandC2 as $crate::kernel::Kernel>::new($h);
                $body
            }
            $crate::kernel::KernelKind::CubicSpline => {
                let $k = <$crate::kernel::CubicSpline as $crate::kernel::Kernel>::new($h);
                $body
            }
            $crate::kernel::KernelKind::WendlandC4 => {
                let $k = <$crate::kernel::WendlandC4 as $crate::kernel::Kernel>::new($h);
                $body
            }
            $crate::kernel::KernelKind::QuinticSpline => {
                let $k = <$crate::kernel::QuinticSpline as $crate::kernel::Kernel>::new($h);
                $body
            }
        }
    };
}

/// Wendland C2: W = sigma/h^d (1 - q/2)^4 (2q + 1), q = r/h < 2;
/// sigma = 7/(4 pi) in 2-D, 21/(16 pi) in 3-D (Dehnen & Aly 2012, Table 1 rescaled to support 2h).
#[derive(Debug, Clone, Copy)]
pub struct WendlandC2 {
    h: f64,
    inv_h: f64,
    norm: f64,
}

/// sigma/h^d with the dimension's constant sigma.
fn normalisation(sigma_2d: f64, sigma_3d: f64, h: f64) -> f64 {
    let sigma = match DIM {
        2 => sigma_2d,
        3 => sigma_3d,
        _ => unreachable!("kernels are defined here for 2-D and 3-D"),
    };
    sigma / h.powi(DIM as i32)
}

impl Kernel for WendlandC2 {
    fn new(h: f64) -> Self {
        Self { h, inv_h: 1.0 / h, norm: normalisation(7.0 / (4.0 * pi()), 21.0 / (16.0 * pi()), h) }
    }
    fn support_factor() -> f64 {
        2.0
    }
    fn h(&self) -> f64 {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: f64) -> f64 {
        let q = r / self.h;
        if q >= 2.0 {
            return 0.0;
        }
        let t = 1.0 - 0.5 * q;
        self.norm * t * t * t * t * (2.0 * q + 1.0)
    }
    #[inline(always)]
    fn dw_dr(&self, r: f64) -> f64 {
        let q = r / self.h;
        if q >= 2.0 {
            return 0.0;
        }
        let t = 1.0 - 0.5 * q;
        -5.0 * q * t * t * t * self.norm / self.h
    }
    #[inline(always)]
    fn w_and_f(&self, r: f64) -> (f64, f64) {
        let q = r * self.inv_h;
        if q >= 2.0 {
            return (0.0, 0.0);
        }
        let t = 1.0 - 0.5 * q;
        let t3 = t * t * t;
        // (dW/dr)/r = -5 q t^3 norm/(h r) = -5 t^3 norm/h^2.
        (self.norm * t3 * t * (2.0 * q + 1.0), -5.0 * t3 * self.norm * self.inv_h * self.inv_h)
    }
}

/// Cubic B-spline: W = sigma/h^d {1 - 3/2 q^2 + 3/4 q^3 (q < 1); 1/4 (2 - q)^3 (1 <= q < 2)};
/// sigma = 10/(7 pi) in 2-D, 1/pi in 3-D (Monaghan 1992).
#[derive(Debug, Clone, Copy)]
pub struct CubicSpline {
    h: f64,
    inv_h: f64,
    norm: f64,
}

impl Kernel for CubicSpline {
    fn new(h: f64) -> Self {
        Self { h, inv_h: 1.0 / h, norm: normalisation(10.0 / (7.0 * pi()), 1.0 / pi(), h) }
    }
    fn support_factor() -> f64 {
        2.0
    }
    fn h(&self) -> f64 {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: f64) -> f64 {
        let q = r / self.h;
        if q < 1.0 {
            self.norm * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
        } else if q < 2.0 {
            let t = 2.0 - q;
            self.norm * 0.25 * t * t * t
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn dw_dr(&self, r: f64) -> f64 {
        let q = r / self.h;
        let dq = if q < 1.0 {
            -3.0 * q + 2.25 * q * q
        } else if q < 2.0 {
            let t = 2.0 - q;
            -0.75 * t * t
        } else {
            0.0
        };
        self.norm * dq / self.h
    }
    #[inline(always)]
    fn w_and_f(&self, r: f64) -> (f64, f64) {
        let q = r * self.inv_h;
        let c = self.norm * self.inv_h * self.inv_h;
        if q < 1.0 {
            // (dW/dr)/r = norm (-3 q + 9/4 q^2)/(h r) = norm (-3 + 9/4 q)/h^2.
            (self.norm * (1.0 - 1.5 * q * q + 0.75 * q * q * q), c * (-3.0 + 2.25 * q))
        } else if q < 2.0 {
            let t = 2.0 - q;
            (self.norm * 0.25 * t * t * t, -0.75 * t * t * c / q)
        } else {
            (0.0, 0.0)
        }
    }
}

/// Wendland C4: W = sigma/h^d (1 - q/2)^6 (35/12 q^2 + 3 q + 1), q = r/h < 2;
/// sigma = 9/(4 pi) in 2-D, 495/(256 pi) in 3-D (Dehnen & Aly 2012, Table 1 rescaled to support 2h).
#[derive(Debug, Clone, Copy)]
pub struct WendlandC4 {
    h: f64,
    inv_h: f64,
    norm: f64,
}

impl Kernel for WendlandC4 {
    fn new(h: f64) -> Self {
        Self {
            h,
            inv_h: 1.0 / h,
            norm: normalisation(9.0 / (4.0 * pi()), 495.0 / (256.0 * pi()), h),
        }
    }
    fn support_factor() -> f64 {
        2.0
    }
    fn h(&self) -> f64 {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: f64) -> f64 {
        self.w_and_f(r).0
    }
    #[inline(always)]
    fn dw_dr(&self, r: f64) -> f64 {
        r * self.w_and_f(r).1
    }
    #[inline(always)]
    fn w_and_f(&self, r: f64) -> (f64, f64) {
        let q = r * self.inv_h;
        if q >= 2.0 {
            return (0.0, 0.0);
        }
        let t = 1.0 - 0.5 * q;
        let t5 = t * t * t * t * t;
        // dW/dr = -(14/3) norm q t^5 (5 q/2 + 1)/h, so (dW/dr)/r = -(14/3) norm t^5 (5 q/2 + 1)/h^2.
        (
            self.norm * t5 * t * ((35.0 / 12.0) * q * q + 3.0 * q + 1.0),
            -(14.0 / 3.0) * self.norm * t5 * (2.5 * q + 1.0) * self.inv_h * self.inv_h,
        )
    }
}

/// Quintic B-spline: W = sigma/h^d [(3 - q)^5 - 6 (2 - q)^5 + 15 (1 - q)^5], each bracket only
/// while positive, q = r/h < 3; sigma = 7/(478 pi) in 2-D, 1/(120 pi) in 3-D (Morris et al. 1997).
#[derive(Debug, Clone, Copy)]
pub struct QuinticSpline {
    h: f64,
    inv_h: f64,
    norm: f64,
}

impl QuinticSpline {
    /// The bracket of W and the bracket of dW/dq, in units of sigma/h^d. Each term is
    /// (centre - q)_+^5, so a term past its centre adds zero; written without branches, so
    /// loops over pairs vectorise.
    #[inline(always)]
    fn shape(q: f64) -> (f64, f64) {
        let (mut w, mut dw) = (0.0, 0.0);
        for (centre, weight) in [(3.0, 1.0), (2.0, -6.0), (1.0, 15.0)] {
            let t: f64 = (centre - q).max(0.0);
            let t4 = t * t * t * t;
            w += weight * t4 * t;
            dw -= 5.0 * weight * t4;
        }
        (w, dw)
    }
}

impl Kernel for QuinticSpline {
    fn new(h: f64) -> Self {
        Self {
            h,
            inv_h: 1.0 / h,
            norm: normalisation(7.0 / (478.0 * pi()), 1.0 / (120.0 * pi()), h),
        }
    }
    fn support_factor() -> f64 {
        3.0
    }
    fn h(&self) -> f64 {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: f64) -> f64 {
        self.norm * Self::shape(r * self.inv_h).0
    }
    #[inline(always)]
    fn dw_dr(&self, r: f64) -> f64 {
        self.norm * Self::shape(r * self.inv_h).1 * self.inv_h
    }
    #[inline(always)]
    fn w_and_f(&self, r: f64) -> (f64, f64) {
        let q = r * self.inv_h;
        let (w, dw) = Self::shape(q);
        // (dW/dr)/r tends to W''(0) = -120 sigma/h^(d+2) as r -> 0.
        let f = if q > 1e-6 { dw / q } else { -120.0 };
        (self.norm * w, self.norm * f * self.inv_h * self.inv_h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vector;

    /// Sums over a fine lattice approximate the integrals: int W = 1, int r_x dW/dx = -1
    /// (first moment of the gradient), int grad W = 0.
    fn moments<K: Kernel>() {
        let name = std::any::type_name::<K>();
        let h = 1.0;
        let k = K::new(h);
        let dx = 0.01;
        let n = (k.support() / dx).ceil() as i64 + 1;
        let (mut zeroth, mut grad_moment, mut grad) = (0.0, 0.0, Vector::zeros());
        for i in -n..=n {
            for j in -n..=n {
                let r = Vector::new(i as f64 * dx + 0.3 * dx, j as f64 * dx + 0.1 * dx);
                let d = r.norm();
                let vol = dx * dx;
                zeroth += k.w(d) * vol;
                if d > 0.0 {
                    let g = r * (k.dw_dr(d) / d);
                    grad_moment += r.x * g.x * vol;
                    grad += g * vol;
                }
            }
        }
        assert!((zeroth - 1.0).abs() < 1e-6, "{name}: normalisation {zeroth}");
        assert!((grad_moment + 1.0).abs() < 1e-4, "{name}: gradient moment {grad_moment}");
        assert!(grad.norm() < 1e-6, "{name}: gradient sum {}", grad.norm());
    }

    #[test]
    fn lattice_moments_of_every_kernel() {
        moments::<WendlandC2>();
        moments::<CubicSpline>();
        moments::<WendlandC4>();
        moments::<QuinticSpline>();
    }

    /// dW/dr agrees with a centred finite difference of W.
    fn derivative<K: Kernel>() {
        let name = std::any::type_name::<K>();
        let k = K::new(0.7);
        for i in 1..(k.support() * 100.0) as usize {
            let r = i as f64 * 0.01;
            let fd = (k.w(r + 1e-6) - k.w(r - 1e-6)) / 2e-6;
            assert!(
                (fd - k.dw_dr(r)).abs() < 1e-5 * (1.0 + fd.abs()),
                "{name}: r={r}: {fd} vs {}",
                k.dw_dr(r)
            );
        }
    }

    /// The fused evaluation agrees with W and (dW/dr)/r.
    fn fused<K: Kernel>() {
        let name = std::any::type_name::<K>();
        let k = K::new(0.7);
        for i in 1..(k.support() * 110.0) as usize {
            let r = i as f64 * 0.01;
            let (w, f) = k.w_and_f(r);
            assert!((w - k.w(r)).abs() <= 1e-12 * k.w(0.0), "{name}: W at r={r}");
            assert!((f - k.dw_dr(r) / r).abs() <= 1e-12 * (1.0 + f.abs()), "{name}: F at r={r}");
        }
    }

    #[test]
    fn fused_evaluation_matches() {
        fused::<WendlandC2>();
        fused::<CubicSpline>();
        fused::<WendlandC4>();
        fused::<QuinticSpline>();
    }

    #[test]
    fn derivative_of_every_kernel() {
        derivative::<WendlandC2>();
        derivative::<CubicSpline>();
        derivative::<WendlandC4>();
        derivative::<QuinticSpline>();
    }
}
