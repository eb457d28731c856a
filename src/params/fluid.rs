//! The fluid: density, viscosity, conductivity (with its regions), heat capacity and expansion,
//! given directly or through the Rayleigh and Prandtl numbers, with the dimensionless groups
//! that follow; and the initial and reference temperatures.

use super::Validator;
use crate::case::{Case, CaseError, Fluid as Given};
use crate::math::Vector;
use serde::Serialize;

/// Largest Rayleigh number a case may ask for.
pub const RAYLEIGH_MAX: f64 = 1e10;
/// Prandtl numbers a case may ask for.
pub const PRANDTL_RANGE: (f64, f64) = (1e-3, 1e4);

/// A rectangle of its own conductivity.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ConductivityRegion {
    /// Lower-left corner (m).
    pub lo: Vector,
    /// Upper-right corner (m).
    pub hi: Vector,
    /// Conductivity (W/(m K)).
    pub k: f64,
}

/// The fluid of a case.
pub(super) struct Fluid {
    /// Reference density (kg/m^3).
    pub rho0: f64,
    /// Length scale of Ra and Nu (m).
    pub length: f64,
    /// Gravity magnitude (m/s^2), along -y.
    pub gravity: f64,
    /// Heat capacity (J/(kg K)).
    pub cp: f64,
    /// Dynamic viscosity (Pa s).
    pub mu: f64,
    /// Thermal conductivity (W/(m K)), outside every region.
    pub k: f64,
    /// Expansion coefficient (1/K).
    pub beta: f64,
    /// Conductivity regions, in case order.
    pub regions: Vec<ConductivityRegion>,
    /// Kinematic viscosity (m^2/s).
    pub nu: f64,
    /// Thermal diffusivity (m^2/s).
    pub alpha: f64,
    /// Largest thermal diffusivity, regions included (m^2/s).
    pub alpha_max: f64,
    /// Rayleigh number.
    pub rayleigh: f64,
    /// Prandtl number.
    pub prandtl: f64,
}

/// What the transport properties follow from.
struct Base {
    /// Reference density (kg/m^3).
    rho0: f64,
    /// Length scale (m).
    length: f64,
    /// Gravity magnitude (m/s^2).
    gravity: f64,
    /// Heat capacity (J/(kg K)).
    cp: f64,
    /// Wall temperature difference (K).
    delta_t: f64,
}

/// The fluid of `case` in a box of width `width` (the default length scale), with heat
/// transport if `thermal`, between walls `delta_t` apart in temperature (K).
pub(super) fn derive(
    case: &Case,
    width: f64,
    thermal: bool,
    delta_t: f64,
    chk: &Validator,
) -> Result<Fluid, CaseError> {
    let f = &case.fluid;
    let rho0 = chk.positive("fluid.density", f.density)?;
    let length = match f.length_scale {
        Some(l) => chk.positive("fluid.length_scale", l)?,
        None => width,
    };
    let gravity = case.flow.as_ref().map(|fl| fl.gravity).unwrap_or(0.0);
    if !(gravity >= 0.0 && gravity.is_finite()) {
        return Err(chk.err(
            "flow.gravity",
            gravity.to_string(),
            "must be a non-negative magnitude (it points along -y)".into(),
        ));
    }
    let cp = if thermal {
        chk.required("fluid.heat_capacity", f.heat_capacity, "[thermal] needs fluid.heat_capacity")?
    } else {
        1.0
    };
    let base = Base { rho0, length, gravity, cp, delta_t };
    let (mu, k, beta) = match (f.rayleigh, f.prandtl) {
        (Some(ra), Some(pr)) => from_groups(f, ra, pr, &base, chk)?,
        (None, None) => direct(f, thermal, chk)?,
        (Some(_), None) | (None, Some(_)) => {
            return Err(chk.err(
                "fluid.prandtl",
                String::new(),
                "rayleigh and prandtl go together".into(),
            ));
        }
    };
    let regions = regions(case, thermal, chk)?;
    let nu = mu / rho0;
    let alpha = k / (rho0 * cp);
    let alpha_max = regions.iter().map(|g| g.k / (rho0 * cp)).fold(alpha, f64::max);
    let rayleigh = if nu > 0.0 && alpha > 0.0 {
        gravity * beta * delta_t * length.powi(3) / (nu * alpha)
    } else {
        0.0
    };
    let prandtl = if alpha > 0.0 { nu / alpha } else { 0.0 };
    Ok(Fluid {
        rho0,
        length,
        gravity,
        cp,
        mu,
        k,
        beta,
        regions,
        nu,
        alpha,
        alpha_max,
        rayleigh,
        prandtl,
    })
}

/// (mu, k, beta) from Ra = g beta dT L^3 / (nu a) and Pr = nu / a, with one of the viscosity
/// and the expansion.
fn from_groups(
    f: &Given,
    ra: f64,
    pr: f64,
    b: &Base,
    chk: &Validator,
) -> Result<(f64, f64, f64), CaseError> {
    let Base { rho0, length, gravity, cp, delta_t } = *b;
    let ra = chk.positive("fluid.rayleigh", ra)?;
    let pr = chk.positive("fluid.prandtl", pr)?;
    if ra > RAYLEIGH_MAX {
        return Err(chk.err("fluid.rayleigh", ra.to_string(), format!("must be at most {RAYLEIGH_MAX:e}: beyond, the flow is turbulent and 2-D laminar SPH cannot resolve it")));
    }
    if !(PRANDTL_RANGE.0..=PRANDTL_RANGE.1).contains(&pr) {
        return Err(chk.err(
            "fluid.prandtl",
            pr.to_string(),
            format!(
                "must lie in [{:e}, {:e}] (liquid metals to oils)",
                PRANDTL_RANGE.0, PRANDTL_RANGE.1
            ),
        ));
    }
    if f.conductivity.is_some() {
        return Err(chk.err(
            "fluid.conductivity",
            String::new(),
            "give conductivity or rayleigh/prandtl, not both".into(),
        ));
    }
    if delta_t <= 0.0 || gravity <= 0.0 {
        return Err(chk.err(
            "fluid.rayleigh",
            ra.to_string(),
            "Ra and Pr need two isothermal walls of different temperature and flow.gravity > 0"
                .into(),
        ));
    }
    // Ra = g beta dT L^3 / (nu a), Pr = nu / a.
    let (nu, beta) = match (f.viscosity, f.expansion) {
        (Some(m), None) => {
            let nu = chk.positive("fluid.viscosity", m)? / rho0;
            (nu, ra * nu * (nu / pr) / (gravity * delta_t * length.powi(3)))
        }
        (None, Some(b)) => {
            let b = chk.positive("fluid.expansion", b)?;
            ((gravity * b * delta_t * length.powi(3) * pr / ra).sqrt(), b)
        }
        _ => {
            return Err(chk.err(
                "fluid.viscosity",
                String::new(),
                "with rayleigh and prandtl give exactly one of viscosity or expansion".into(),
            ))
        }
    };
    Ok((nu * rho0, rho0 * cp * nu / pr, beta))
}

/// (mu, k, beta) as given. Without fluid.viscosity the flow is inviscid: the scene has no
/// viscous stage.
fn direct(f: &Given, thermal: bool, chk: &Validator) -> Result<(f64, f64, f64), CaseError> {
    let mu = match f.viscosity {
        Some(m) => chk.positive("fluid.viscosity", m)?,
        None => 0.0,
    };
    let k = if thermal {
        chk.required(
            "fluid.conductivity",
            f.conductivity,
            "[thermal] needs fluid.conductivity (or rayleigh and prandtl)",
        )?
    } else {
        0.0
    };
    let beta = match f.expansion {
        Some(b) => chk.positive("fluid.expansion", b)?,
        None => 0.0,
    };
    Ok((mu, k, beta))
}

/// The `[[regions]]` of `case`, which need heat transport (`thermal`).
fn regions(
    case: &Case,
    thermal: bool,
    chk: &Validator,
) -> Result<Vec<ConductivityRegion>, CaseError> {
    let mut regions = Vec::new();
    for (n, g) in case.regions.iter().enumerate() {
        let key = |f: &str| format!("regions[{n}].{f}");
        if !thermal {
            return Err(chk.err(
                &key("conductivity"),
                g.conductivity.to_string(),
                "conductivity regions need a [thermal] section".into(),
            ));
        }
        let kr = chk.positive(&key("conductivity"), g.conductivity)?;
        let mut lo = Vector::repeat(f64::NEG_INFINITY);
        let mut hi = Vector::repeat(f64::INFINITY);
        for (d, range) in [g.x, g.y].iter().enumerate() {
            if let Some([a, b]) = *range {
                // Also a NaN bound: not less.
                if a.partial_cmp(&b) != Some(std::cmp::Ordering::Less) {
                    return Err(chk.err(
                        &key(["x", "y"][d]),
                        format!("[{a}, {b}]"),
                        "must be [min, max] with min < max (m)".into(),
                    ));
                }
                (lo[d], hi[d]) = (a, b);
            }
        }
        regions.push(ConductivityRegion { lo, hi, k: kr });
    }
    Ok(regions)
}

/// The initial and reference temperatures (K); both 0 without heat transport.
pub(super) struct Temperatures {
    /// Initial temperature.
    pub initial: f64,
    /// Reference temperature T0: thermal.reference_temperature, by default the initial one.
    pub reference: f64,
}

impl Temperatures {
    /// The temperatures of `case`'s `[thermal]` section.
    pub fn derive(case: &Case, chk: &Validator) -> Result<Self, CaseError> {
        let Some(t) = &case.thermal else { return Ok(Self { initial: 0.0, reference: 0.0 }) };
        if !t.initial_temperature.is_finite() {
            return Err(chk.err(
                "thermal.initial_temperature",
                t.initial_temperature.to_string(),
                "must be finite".into(),
            ));
        }
        Ok(Self {
            initial: t.initial_temperature,
            reference: t.reference_temperature.unwrap_or(t.initial_temperature),
        })
    }
}
