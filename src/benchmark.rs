//! Benchmarks measured from particles by Shepard interpolation along the centre lines: the
//! differentially heated cavity of de Vahl Davis, Int. J. Numer. Meth. Fluids 3 (1983),
//! Pr = 0.71 (velocity a/L, position L), and the lid-driven cavity of Ghia, Ghia & Shin (1982).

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
    Reference {
        rayleigh: 1e3,
        nu: 1.118,
        u_max: 3.649,
        y_u_max: 0.813,
        v_max: 3.697,
        x_v_max: 0.178,
    },
    Reference {
        rayleigh: 1e4,
        nu: 2.243,
        u_max: 16.178,
        y_u_max: 0.823,
        v_max: 19.617,
        x_v_max: 0.119,
    },
    Reference {
        rayleigh: 1e5,
        nu: 4.519,
        u_max: 34.73,
        y_u_max: 0.855,
        v_max: 68.59,
        x_v_max: 0.066,
    },
    Reference {
        rayleigh: 1e6,
        nu: 8.800,
        u_max: 64.63,
        y_u_max: 0.850,
        v_max: 219.36,
        x_v_max: 0.0379,
    },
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

/// Fluid particles near the two centre lines x = width/2 and y = height/2, and Shepard
/// interpolation sum_j v_j W / sum_j W of their velocities along them.
pub struct CentreLines<'a, K: Kernel> {
    kernel: &'a K,
    width: f64,
    height: f64,
    vertical: Vec<(Vector, Vector)>,
    horizontal: Vec<(Vector, Vector)>,
}

/// Whether `x` lies within `support` of the vertical centre line x = width/2 and of the
/// horizontal one y = height/2 of a cavity: only such particles enter `CentreLines`.
pub fn near_centre_lines(x: &Vector, width: f64, height: f64, support: f64) -> [bool; 2] {
    [(x[0] - 0.5 * width).abs() < support, (x[1] - 0.5 * height).abs() < support]
}

impl<'a, K: Kernel> CentreLines<'a, K> {
    /// Keep the particles (positions `pos`, velocities `vel`) within the support of a line.
    pub fn new(kernel: &'a K, pos: &[Vector], vel: &[Vector], width: f64, height: f64) -> Self {
        let near = |line: usize| -> Vec<(Vector, Vector)> {
            pos.iter()
                .zip(vel)
                .filter(|(x, _)| near_centre_lines(x, width, height, kernel.support())[line])
                .map(|(x, v)| (*x, *v))
                .collect()
        };
        Self { kernel, width, height, vertical: near(0), horizontal: near(1) }
    }

    fn interp(&self, line: &[(Vector, Vector)], at: Vector, comp: usize) -> f64 {
        let (mut s, mut w) = (0.0, 0.0);
        for (x, v) in line {
            let wk = self.kernel.w((at - x).norm());
            s += v[comp] * wk;
            w += wk;
        }
        if w > 0.0 {
            s / w
        } else {
            0.0
        }
    }

    /// u at height `y` on the vertical centre line.
    pub fn u_at(&self, y: f64) -> f64 {
        self.interp(&self.vertical, Vector::new(0.5 * self.width, y), 0)
    }

    /// v at `x` on the horizontal centre line.
    pub fn v_at(&self, x: f64) -> f64 {
        self.interp(&self.horizontal, Vector::new(x, 0.5 * self.height), 1)
    }
}

/// Maxima of u on x = width/2 and v on y = height/2 from `samples` points per line, refined by
/// a parabola through the best three.
pub fn centre_line_maxima<K: Kernel>(
    kernel: &K,
    pos: &[Vector],
    vel: &[Vector],
    width: f64,
    height: f64,
    samples: usize,
) -> CentreLineMaxima {
    let lines = CentreLines::new(kernel, pos, vel, width, height);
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
    let (u_max, y_u_max) = maximum(height, &|y| lines.u_at(y));
    let (v_max, x_v_max) = maximum(width, &|x| lines.v_at(x));
    CentreLineMaxima { u_max, y_u_max, v_max, x_v_max }
}

/// Ghia, Ghia & Shin, J. Comput. Phys. 48 (1982), Table I, Re = 100: (y, u) on the vertical
/// centre line of the lid-driven cavity, in units of the cavity size and the lid speed.
pub const GHIA_RE100_U: [(f64, f64); 17] = [
    (1.0, 1.0),
    (0.9766, 0.84123),
    (0.9688, 0.78871),
    (0.9609, 0.73722),
    (0.9531, 0.68717),
    (0.8516, 0.23151),
    (0.7344, 0.00332),
    (0.6172, -0.13641),
    (0.5, -0.20581),
    (0.4531, -0.2109),
    (0.2813, -0.15662),
    (0.1719, -0.1015),
    (0.1016, -0.06434),
    (0.0703, -0.04775),
    (0.0625, -0.04192),
    (0.0547, -0.03717),
    (0.0, 0.0),
];

/// Ghia, Ghia & Shin (1982), Table II, Re = 100: (x, v) on the horizontal centre line.
pub const GHIA_RE100_V: [(f64, f64); 17] = [
    (1.0, 0.0),
    (0.9688, -0.05906),
    (0.9609, -0.07391),
    (0.9531, -0.08864),
    (0.9453, -0.10313),
    (0.9063, -0.16914),
    (0.8594, -0.22445),
    (0.8047, -0.24533),
    (0.5, 0.05454),
    (0.2344, 0.17527),
    (0.2266, 0.17507),
    (0.1563, 0.16077),
    (0.0938, 0.12317),
    (0.0781, 0.1089),
    (0.0703, 0.10091),
    (0.0625, 0.09233),
    (0.0, 0.0),
];

/// Lid-driven cavity at Re = 100 against Ghia et al.: root-mean-square differences of the
/// centre-line velocities over Ghia's interior points, in units of the lid speed.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct LidDrivenErrors {
    /// Reynolds number U L/nu of the run.
    pub reynolds: f64,
    /// RMS error of u/U on x = 1/2.
    pub l2_u: f64,
    /// RMS error of v/U on y = 1/2.
    pub l2_v: f64,
}

/// The centre-line velocities at Ghia's interior points of a square cavity of size `size`, in
/// units of the lid speed `lid`: u/U at Ghia's y on x = size/2, and v/U at Ghia's x on
/// y = size/2. Averaging these over time gives the mean profiles of a flow that fluctuates.
pub fn ghia_profiles<K: Kernel>(
    kernel: &K,
    pos: &[Vector],
    vel: &[Vector],
    size: f64,
    lid: f64,
) -> (Vec<f64>, Vec<f64>) {
    let lines = CentreLines::new(kernel, pos, vel, size, size);
    let sample = |table: &[(f64, f64)], f: &dyn Fn(f64) -> f64| -> Vec<f64> {
        ghia_interior(table).map(|(s, _)| f(s * size) / lid).collect()
    };
    (sample(&GHIA_RE100_U, &|y| lines.u_at(y)), sample(&GHIA_RE100_V, &|x| lines.v_at(x)))
}

/// Ghia's points strictly inside the cavity (the walls' values are boundary conditions).
fn ghia_interior(table: &[(f64, f64)]) -> impl Iterator<Item = &(f64, f64)> {
    table.iter().filter(|(s, _)| *s > 0.0 && *s < 1.0)
}

/// RMS differences of `ghia_profiles` (u, v) from Ghia's Re = 100 table.
pub fn ghia_errors(u: &[f64], v: &[f64]) -> (f64, f64) {
    let rms = |table: &[(f64, f64)], got: &[f64]| -> f64 {
        let want: Vec<f64> = ghia_interior(table).map(|(_, w)| *w).collect();
        (got.iter().zip(&want).map(|(g, w)| (g - w).powi(2)).sum::<f64>() / want.len() as f64)
            .sqrt()
    };
    (rms(&GHIA_RE100_U, u), rms(&GHIA_RE100_V, v))
}

/// Compare a square lid-driven cavity of size `size`, lid speed `lid` and Reynolds number `re`
/// with Ghia's Re = 100 table; `None` unless Re is 100 within 0.5%.
pub fn lid_driven_errors<K: Kernel>(
    kernel: &K,
    pos: &[Vector],
    vel: &[Vector],
    size: f64,
    lid: f64,
    re: f64,
) -> Option<LidDrivenErrors> {
    if (re / 100.0 - 1.0).abs() > 5e-3 {
        return None;
    }
    let (u, v) = ghia_profiles(kernel, pos, vel, size, lid);
    let (l2_u, l2_v) = ghia_errors(&u, &v);
    Some(LidDrivenErrors { reynolds: re, l2_u, l2_v })
}
