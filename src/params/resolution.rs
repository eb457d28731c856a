//! The lattice: box, spacing, smoothing length, kernel support, wall layers and the lattice's
//! moments.

use super::Validator;
use crate::case::{Case, CaseError, Resolution as Given};
use crate::kernel::{Kernel, KernelKind};

/// The lattice of a case.
pub(super) struct Resolution {
    /// Box width (m).
    pub width: f64,
    /// Box height (m).
    pub height: f64,
    /// Fluid particles along x.
    pub nx: usize,
    /// Fluid particles along y.
    pub ny: usize,
    /// Particle spacing (m).
    pub dx: f64,
    /// Smoothing length (m).
    pub h: f64,
    /// Kernel support radius (m).
    pub support: f64,
    /// Kernel.
    pub kernel: KernelKind,
    /// Wall layers.
    pub wall_layers: usize,
    /// Neighbour-list skin (m).
    pub skin: f64,
    /// Number density of the full lattice (1/m^d).
    pub n0: f64,
    /// Scale of the Laplacian sums (see `lattice_moments`).
    pub laplacian_scale: f64,
}

/// The box and the lattice of `case`.
pub(super) fn derive(case: &Case, chk: &Validator) -> Result<Resolution, CaseError> {
    let width = chk.positive("geometry.width", case.geometry.width)?;
    let height = chk.positive("geometry.height", case.geometry.height)?;
    let r = &case.resolution;
    if r.nx < 2 {
        return Err(chk.err(
            "resolution.nx",
            r.nx.to_string(),
            "needs at least 2 particles".into(),
        ));
    }
    let dx = width / r.nx as f64;
    let ny = rows(r, height, dx, chk)?;
    let (h, support) = smoothing(r, width, height, dx, chk)?;
    let wall_layers = wall_layers(r, support, dx, chk)?;
    let skin = neighbour_skin(r, chk)? * dx;
    let (n0, laplacian_scale) = crate::with_kernel!(r.kernel, h, k => lattice_moments(&k, dx));
    Ok(Resolution {
        width,
        height,
        nx: r.nx,
        ny,
        dx,
        h,
        support,
        kernel: r.kernel,
        wall_layers,
        skin,
        n0,
        laplacian_scale,
    })
}

/// Fluid rows: resolution.ny, or height/dx when it is whole; the spacing must be square.
fn rows(r: &Given, height: f64, dx: f64, chk: &Validator) -> Result<usize, CaseError> {
    let ny = match r.ny {
        Some(n) => n,
        None => {
            let f = height / dx;
            if (f - f.round()).abs() > 1e-9 * f {
                return Err(chk.err(
                    "resolution.nx",
                    r.nx.to_string(),
                    format!("height/dx = {f} is not a whole number; give resolution.ny"),
                ));
            }
            f.round() as usize
        }
    };
    if ((height / ny as f64) - dx).abs() > 1e-9 * dx {
        return Err(chk.err(
            "resolution.ny",
            ny.to_string(),
            format!("spacing height/ny must equal width/nx = {dx}"),
        ));
    }
    Ok(ny)
}

/// The smoothing length h = h_factor dx and the kernel support (m), which the box must hold.
fn smoothing(
    r: &Given,
    width: f64,
    height: f64,
    dx: f64,
    chk: &Validator,
) -> Result<(f64, f64), CaseError> {
    let h_factor = chk.positive("resolution.h_factor", r.h_factor)?;
    if !(0.8..=3.0).contains(&h_factor) {
        return Err(chk.err(
            "resolution.h_factor",
            h_factor.to_string(),
            "must lie in [0.8, 3] (h/dx)".into(),
        ));
    }
    let h = h_factor * dx;
    let support = crate::with_kernel!(r.kernel, h, k => k.support());
    if width.min(height) < support {
        return Err(chk.err(
            "resolution.nx",
            r.nx.to_string(),
            format!("the domain ({width} m x {height} m) is smaller than the kernel support {support:.4} m at this resolution"),
        ));
    }
    Ok((h, support))
}

/// Wall layers: resolution.wall_layers, at least (and by default) enough to fill the support.
fn wall_layers(r: &Given, support: f64, dx: f64, chk: &Validator) -> Result<usize, CaseError> {
    let min_layers = (support / dx).ceil() as usize;
    let wall_layers = r.wall_layers.unwrap_or(min_layers);
    if wall_layers < min_layers {
        return Err(chk.err(
            "resolution.wall_layers",
            wall_layers.to_string(),
            format!("needs at least {min_layers} layers to fill the kernel support"),
        ));
    }
    Ok(wall_layers)
}

/// The neighbour-list skin over the spacing, resolution.neighbour_skin, in [0, 1].
fn neighbour_skin(r: &Given, chk: &Validator) -> Result<f64, CaseError> {
    let skin = r.neighbour_skin;
    if !(0.0..=1.0).contains(&skin) {
        return Err(chk.err(
            "resolution.neighbour_skin",
            skin.to_string(),
            "must lie in [0, 1] (skin/dx)".into(),
        ));
    }
    Ok(skin)
}

/// On an infinite square lattice of spacing dx: the number density n0 = sum_j W (self
/// included), and the Laplacian scale 1/(-M) with M = sum_j (1/n0) x_j^2 F_j r_j^2/(r_j^2 + eta^2),
/// F = (dW/dr)/r. In the continuum M = -1 and the Brookshaw/Morris sums are exact for quadratic
/// fields; on the lattice M falls short (about 0.95 for Wendland C2 at h = 1.3 dx), which would
/// make conductivity and viscosity act a few percent too weak.
pub fn lattice_moments<K: Kernel>(k: &K, dx: f64) -> (f64, f64) {
    let m = (k.support() / dx).ceil() as i64;
    let e2 = crate::physics::eta2(k.h());
    let (mut n0, mut moment) = (0.0, 0.0);
    for i in -m..=m {
        for j in -m..=m {
            let r = ((i * i + j * j) as f64).sqrt() * dx;
            n0 += k.w(r);
            if r > 0.0 {
                let x = i as f64 * dx;
                moment += x * x * k.dw_dr(r) / r * r * r / (r * r + e2);
            }
        }
    }
    (n0, -n0 / moment)
}
