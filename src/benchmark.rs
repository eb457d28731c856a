//! The differentially heated cavity benchmark of de Vahl Davis, Int. J. Numer. Meth. Fluids 3
//! (1983), Pr = 0.71, and the centre-line velocity maxima measured from particles by Shepard
//! interpolation, in its units (velocity a/L, position L).

use crate::kernel::Kernel;
use crate::math::Vector;
use serde::Serialize;

/// One row of de Vahl Davis's table.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Reference {
    /// Rayleigh number.
    pub rayleigh: f64,
    /// Mean Nusselt number.
    pub nu: f64,
    /// Maximum horizontal velocity on x = 1/2 (a/L).
    pub u_max: f64,
    /// Its height (L).
    pub y_u_max: f64,
    /// Maximum vertical velocity on y = 1/2 (a/L).
    pub v_max: f64,
    /// Its position (L).
    pub x_v_max: f64,
}

/// de Vahl Davis (1983), Table (benchmark solution), Pr = 0.71.
pub const DE_VAHL_DAVIS: [Reference; 4] = [
    Reference { rayleigh: 1e3, nu: 1.118, u_max: 3.649, y_u_max: 0.813, v_max: 3.697, x_v_max: 0.178 },
    Reference { rayleigh: 1e4, nu: 2.243, u_max: 16.178, y_u_max: 0.823, v_max: 19.617, x_v_max: 0.119 },
    Reference { rayleigh: 1e5, nu: 4.519, u_max: 34.73, y_u_max: 0.855, v_max: 68.59, x_v_max: 0.066 },
    Reference { rayleigh: 1e6, nu: 8.800, u_max: 64.63, y_u_max: 0.850, v_max: 219.36, x_v_max: 0.0379 },
];

/// The reference row for `ra` at Pr = 0.71 (both within 0.5%), if there is one.
pub fn reference_for(ra: f64, pr: f64) -> Option<Reference> {
    if (pr / 0.71 - 1.0).abs() > 5e-3 {
        return None;
    }
    DE_VAHL_DAVIS.iter().copied().find(|r| (ra / r.rayleigh - 1.0).abs() < 5e-3)
}

/// Centre-line maxima: (u_max, y_u_max, v_max, x_v_max), positions and velocities as given.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct CentreLineMaxima {
    /// Maximum u on x = width/2.
    pub u_max: f64,
    /// Its y.
    pub y_u_max: f64,
    /// Maximum v on y = height/2.
    pub v_max: f64,
    /// Its x.
    pub x_v_max: f64,
}

/// Shepard interpolation sum_j v_j W / sum_j W of fluid velocities along the two centre lines,
/// sampled at `samples` points, maxima refined by a parabola through the best three.
pub fn centre_line_maxima<K: Kernel>(kernel: &K, pos: &[Vector], vel: &[Vector], width: f64, height: f64, samples: usize) -> CentreLineMaxima {
    // Only particles within the support of a centre line contribute.
    let near = |axis: usize, at: f64| -> Vec<(Vector, Vector)> {
        pos.iter().zip(vel).filter(|(x, _)| (x[axis] - at).abs() < kernel.support()).map(|(x, v)| (*x, *v)).collect()
    };
    let (vertical, horizontal) = (near(0, 0.5 * width), near(1, 0.5 * height));
    let interp = |line: &[(Vector, Vector)], at: Vector, comp: usize| -> f64 {
        let (mut s, mut w) = (0.0, 0.0);
        for (x, v) in line {
            let wk = kernel.w((at - x).norm());
            s += v[comp] * wk;
            w += wk;
        }
        if w > 0.0 { s / w } else { 0.0 }
    };
    let maximum = |len: f64, f: &dyn Fn(f64) -> f64| -> (f64, f64) {
        let xs: Vec<f64> = (0..samples).map(|k| len * (k as f64 + 0.5) / samples as f64).collect();
        let ys: Vec<f64> = xs.iter().map(|&x| f(x)).collect();
        let k = (0..samples).max_by(|&a, &b| ys[a].total_cmp(&ys[b])).unwrap_or(0);
        if k == 0 || k + 1 == samples {
            return (ys[k], xs[k]);
        }
        let (a, b, c) = (ys[k - 1], ys[k], ys[k + 1]);
        let denom = a - 2.0 * b + c;
        let shift = if denom != 0.0 { 0.5 * (a - c) / denom } else { 0.0 };
        let step = len / samples as f64;
        (b - 0.25 * (a - c) * shift, xs[k] + shift * step)
    };
    let (u_max, y_u_max) = maximum(height, &|y| interp(&vertical, Vector::new(0.5 * width, y), 0));
    let (v_max, x_v_max) = maximum(width, &|x| interp(&horizontal, Vector::new(x, 0.5 * height), 1));
    CentreLineMaxima { u_max, y_u_max, v_max, x_v_max }
}
