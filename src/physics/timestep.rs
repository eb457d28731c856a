//! Time-step limits (docs/method.md): acoustic 0.25 h/(c0 + |v|max), viscous 0.125 h^2/nu,
//! thermal 0.125 h^2/a, force 0.25 sqrt(h/|a|max). The caller takes the global minimum.

use crate::math::Vector;
use crate::particles::{Particles, FLUID};

/// Largest speed and acceleration among the owned fluid particles: the largest squared norm,
/// then one square root, which is the largest norm exactly (the root is correctly rounded and
/// monotonic), without a root per particle. A NaN is passed over, as `f64::max` does (the
/// guards catch it).
pub fn local_maxima(p: &Particles) -> (f64, f64) {
    let n = p.n_owned;
    let largest = |field: &Option<Vec<Vector>>| {
        field.as_ref().map_or(0.0, |f| {
            let squares = p.kind[..n].iter().zip(&f[..n]).map(|(&kind, x)| {
                if kind == FLUID {
                    x.norm_squared()
                } else {
                    0.0
                }
            });
            squares.fold(0.0f64, |m, s| if s > m { s } else { m }).sqrt()
        })
    };
    (largest(&p.vel), largest(&p.acc))
}

/// The four limits (s) given the global maxima: (acoustic, viscous, thermal, force).
pub fn limits(h: f64, c0: f64, nu: f64, alpha: f64, v_max: f64, a_max: f64) -> [f64; 4] {
    let inf = f64::INFINITY;
    [
        if c0 > 0.0 { 0.25 * h / (c0 + v_max) } else { inf },
        if nu > 0.0 { 0.125 * h * h / nu } else { inf },
        if alpha > 0.0 { 0.125 * h * h / alpha } else { inf },
        if a_max > 0.0 { 0.25 * (h / a_max).sqrt() } else { inf },
    ]
}
