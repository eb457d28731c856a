//! Time-step limits (docs/PHYSICS.md): acoustic 0.25 h/(c0 + |v|max), viscous 0.125 h^2/nu,
//! thermal 0.125 h^2/a, force 0.25 sqrt(h/|a|max). The caller takes the global minimum.

use crate::particles::{Particles, FLUID};

/// Largest speed and acceleration among the owned fluid particles.
pub fn local_maxima(p: &Particles) -> (f64, f64) {
    let (mut v, mut a) = (0.0f64, 0.0f64);
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        if let Some(vel) = &p.vel {
            v = v.max(vel[i].norm());
        }
        if let Some(acc) = &p.acc {
            a = a.max(acc[i].norm());
        }
    }
    (v, a)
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
