//! The flow: sound speed, background pressure, equation of state and body force of the
//! buoyancy model, the hydrostatic rest state, shifting and artificial viscosity.

use super::fluid::{Fluid, Temperatures};
use super::Validator;
use crate::case::{Buoyancy, CaseError, Flow as Given};
use crate::math::Vector;
use crate::physics::{BodyForce, EquationOfState, Hydrostatic};
use crate::walls::WallGroup;

/// The flow of a case.
pub(super) struct Flow {
    /// Sound speed c0 (m/s).
    pub c0: f64,
    /// Equation of state.
    pub eos: Option<EquationOfState>,
    /// Body force.
    pub body: BodyForce,
    /// Particle shifting coefficient A (0: off).
    pub shifting: f64,
    /// The fluid at rest at T0 where gravity acts on the equation of state (box not periodic).
    pub rest: Option<Hydrostatic>,
    /// Artificial viscosity coefficient alpha (0: off).
    pub artificial_viscosity: f64,
}

impl Flow {
    /// No flow: the particles stay put.
    pub const NONE: Self = Self {
        c0: 0.0,
        eos: None,
        body: BodyForce::None,
        shifting: 0.0,
        rest: None,
        artificial_viscosity: 0.0,
    };
}

/// What the flow follows from besides its own section.
pub(super) struct Scene<'a> {
    /// Box height (m).
    pub height: f64,
    /// Periodic along y.
    pub periodic_y: bool,
    /// Heat transport on.
    pub thermal: bool,
    /// The fluid.
    pub fluid: &'a Fluid,
    /// The wall groups.
    pub walls: &'a [WallGroup],
    /// Initial and reference temperatures.
    pub temperatures: &'a Temperatures,
    /// sqrt(g beta dT L) (m/s).
    pub buoyancy_scale: f64,
    /// Fastest wall speed (m/s).
    pub wall_speed: f64,
}

/// The acoustic part of every equation of state.
#[derive(Debug, Clone, Copy)]
struct Acoustic {
    /// Reference density of the equation of state (kg/m^3).
    rho0: f64,
    /// Sound speed (m/s).
    c0: f64,
    /// Background pressure (Pa).
    pb: f64,
}

/// The flow of section `fl` in scene `s`.
pub(super) fn derive(fl: &Given, s: &Scene, chk: &Validator) -> Result<Flow, CaseError> {
    let rho0 = s.fluid.rho0;
    let c0 = sound_speed(fl, s, chk)?;
    let pb = fl.background_pressure;
    if !(0.0..=10.0).contains(&pb) {
        return Err(chk.err(
            "flow.background_pressure",
            pb.to_string(),
            "is a fraction of rho0 c0^2 in [0, 10]".into(),
        ));
    }
    let pb = pb * rho0 * c0 * c0;
    let rho_eos = match fl.eos_density {
        Some(r) => chk.positive("flow.eos_density", r)?,
        None => rho0,
    };
    let artificial_viscosity = fl.artificial_viscosity;
    if !(0.0..=1.0).contains(&artificial_viscosity) {
        return Err(chk.err(
            "flow.artificial_viscosity",
            artificial_viscosity.to_string(),
            "must lie in [0, 1] (0 is off)".into(),
        ));
    }
    let shifting = fl.shifting;
    if !(0.0..=10.0).contains(&shifting) {
        return Err(chk.err(
            "flow.shifting",
            shifting.to_string(),
            "must lie in [0, 10] (0 is off)".into(),
        ));
    }
    let (eos, body) = buoyancy(fl, s, Acoustic { rho0: rho_eos, c0, pb }, chk)?;
    let gravity = s.fluid.gravity;
    let rest = (matches!(body, BodyForce::Gravity { .. }) && !s.periodic_y)
        .then(|| Hydrostatic::new(gravity, c0, rho0, rho_eos, s.height));
    if fl.subtract_hydrostatic && rest.is_none() {
        return Err(chk.err(
            "flow.subtract_hydrostatic",
            "true".into(),
            "needs gravity on the equation of state (flow.gravity > 0, buoyancy not \"boussinesq\") in a box with a bottom and a top".into(),
        ));
    }
    Ok(Flow { c0, eos: Some(eos), body, shifting, rest, artificial_viscosity })
}

/// flow.sound_speed, or by default ten times the fastest expected flow, raised to keep the
/// compression under gravity small.
fn sound_speed(fl: &Given, s: &Scene, chk: &Validator) -> Result<f64, CaseError> {
    if let Some(c) = fl.sound_speed {
        return chk.positive("flow.sound_speed", c);
    }
    let gravity = s.fluid.gravity;
    let gravity_applied = fl.buoyancy != Buoyancy::Boussinesq && gravity > 0.0;
    // Buoyant flow peaks near 0.3 sqrt(g beta dT L); a lid drives at its own speed.
    let mut c = 10.0 * (0.3 * s.buoyancy_scale).max(s.wall_speed);
    // Gravity on the equation of state compresses the fluid by g H/c0^2 over the height: at
    // most 0.01 where the SPH sums carry the hydrostatic load, at most 0.2 where it is split
    // off (a larger c0 there only amplifies the density noise of the sums; see
    // docs/method.md, hydrostatic split).
    if gravity_applied {
        let compression = if fl.subtract_hydrostatic { 0.2 } else { 0.01 };
        c = c.max((gravity * s.height / compression).sqrt());
    }
    if c <= 0.0 {
        return Err(chk.err(
            "flow.sound_speed",
            String::new(),
            "no velocity scale to derive it from: give flow.sound_speed".into(),
        ));
    }
    Ok(c)
}

/// The equation of state and the body force of the buoyancy model.
fn buoyancy(
    fl: &Given,
    s: &Scene,
    a: Acoustic,
    chk: &Validator,
) -> Result<(EquationOfState, BodyForce), CaseError> {
    let (gravity, beta) = (s.fluid.gravity, s.fluid.beta);
    let g = Vector::new(0.0, -gravity);
    let Acoustic { rho0, c0, pb } = a;
    let t0 = s.temperatures.reference;
    let gravity_or_none = if gravity > 0.0 { BodyForce::Gravity { g } } else { BodyForce::None };
    match fl.buoyancy {
        Buoyancy::Boussinesq => {
            if !s.thermal || beta <= 0.0 {
                return Err(chk.err(
                    "flow.buoyancy",
                    "\"boussinesq\"".into(),
                    "needs [thermal] and a thermal expansion coefficient".into(),
                ));
            }
            no_eos_beta(fl, chk)?;
            Ok((EquationOfState::Linear { rho0, c0, pb }, BodyForce::Boussinesq { g, beta, t0 }))
        }
        Buoyancy::ModifiedEos => {
            let beta = modified_eos_beta(fl, s, chk)?;
            Ok((EquationOfState::Modified { rho0, c0, pb, beta, t0 }, gravity_or_none))
        }
        Buoyancy::ThermalExpansion => {
            thermal_expansion_check(fl, s, chk)?;
            Ok((
                EquationOfState::ThermalExpansion { rho0, c0, pb, beta, t0 },
                BodyForce::Gravity { g },
            ))
        }
        Buoyancy::None => Ok((EquationOfState::Linear { rho0, c0, pb }, gravity_or_none)),
    }
}

/// flow.eos_beta belongs to the modified equation of state alone.
fn no_eos_beta(fl: &Given, chk: &Validator) -> Result<(), CaseError> {
    if fl.eos_beta.is_some() {
        return Err(chk.err(
            "flow.eos_beta",
            String::new(),
            "belongs to buoyancy = \"modified_eos\"".into(),
        ));
    }
    Ok(())
}

/// The temperatures the fluid and the walls start at and keep (K): the isothermal walls' and
/// the initial one.
fn temperatures<'a>(s: &'a Scene) -> impl Iterator<Item = f64> + 'a {
    super::walls::temperatures(s.walls).chain([s.temperatures.initial])
}

/// beta_eos of the modified equation of state (1/K), which keeps 1 + beta_eos (T - T0)
/// positive at every wall and the initial temperature.
fn modified_eos_beta(fl: &Given, s: &Scene, chk: &Validator) -> Result<f64, CaseError> {
    if !s.thermal {
        return Err(chk.err("flow.buoyancy", "\"modified_eos\"".into(), "needs [thermal]".into()));
    }
    let b = chk.required(
        "flow.eos_beta",
        fl.eos_beta,
        "buoyancy = \"modified_eos\" needs flow.eos_beta (1/K)",
    )?;
    let t_ref = s.temperatures.reference;
    for t in temperatures(s) {
        if 1.0 + b * (t - t_ref) <= 0.0 {
            return Err(chk.err(
                "flow.eos_beta",
                b.to_string(),
                format!(
                    "1 + beta_eos (T - T0) must stay positive; it is {} at T = {t} K",
                    1.0 + b * (t - t_ref)
                ),
            ));
        }
    }
    Ok(b)
}

/// The thermal-expansion equation of state needs heat, an expansion coefficient and gravity,
/// and a reference density rho0 (1 - beta (T - T0)) positive at every wall and the initial
/// temperature.
fn thermal_expansion_check(fl: &Given, s: &Scene, chk: &Validator) -> Result<(), CaseError> {
    let beta = s.fluid.beta;
    if !s.thermal || beta <= 0.0 || s.fluid.gravity <= 0.0 {
        return Err(chk.err(
            "flow.buoyancy",
            "\"thermal_expansion\"".into(),
            "needs [thermal], a thermal expansion coefficient and flow.gravity > 0".into(),
        ));
    }
    no_eos_beta(fl, chk)?;
    let t_ref = s.temperatures.reference;
    for t in temperatures(s) {
        if beta * (t - t_ref) >= 1.0 {
            return Err(chk.err(
                "fluid.expansion",
                beta.to_string(),
                format!("the reference density rho0 (1 - beta (T - T0)) must stay positive; it is not at T = {t} K"),
            ));
        }
    }
    Ok(())
}
