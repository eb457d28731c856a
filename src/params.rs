//! Parameters derived from a case: spacing, smoothing length, fluid properties in both forms
//! (physical and dimensionless), sound speed, particle mass and the time-step limits.

use crate::case::{Buoyancy, Case, CaseError, WallThermal};
use crate::kernel::{Kernel, KernelKind};
use crate::math::Vector;
use crate::physics::adami2012_walls::WallModel;
use crate::physics::density::RestState;
use crate::physics::{BodyForce, EquationOfState, Hydrostatic};
use serde::Serialize;

pub use crate::walls::{Side, WallGroup};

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

/// Everything the solver needs, derived once from the case.
#[derive(Debug, Clone, Serialize)]
pub struct Params {
    /// Case title.
    pub title: String,
    /// Box width (m).
    pub width: f64,
    /// Box height (m).
    pub height: f64,
    /// Periodic along y with period `height`.
    pub periodic_y: bool,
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
    /// Wall groups, in kind order (kind = 1 + index).
    pub walls: Vec<WallGroup>,
    /// Reference density (kg/m^3).
    pub rho0: f64,
    /// Particle mass per unit depth (kg/m^(3-d)): rho0 / n of the full lattice.
    pub mass: f64,
    /// Number density of the full lattice (1/m^d).
    pub n0: f64,
    /// Scale of the Laplacian sums (viscosity, conduction) that makes them exact for a
    /// quadratic field on the initial lattice: 1 / (-sum_j V_j x_j^2 F_j r_j^2/(r_j^2 + eta^2)).
    pub laplacian_scale: f64,
    /// Dynamic viscosity (Pa s), with flow.
    pub mu: f64,
    /// Thermal conductivity (W/(m K)), with heat: the fluid's, outside every region.
    pub k: f64,
    /// Conductivity regions, in case order (later ones win).
    pub regions: Vec<ConductivityRegion>,
    /// Largest thermal diffusivity, regions included (m^2/s): the thermal time-step limit.
    pub alpha_max: f64,
    /// Heat capacity (J/(kg K)), with heat.
    pub cp: f64,
    /// Expansion coefficient (1/K).
    pub beta: f64,
    /// Kinematic viscosity (m^2/s).
    pub nu: f64,
    /// Thermal diffusivity (m^2/s).
    pub alpha: f64,
    /// Length scale of Ra and Nu (m).
    pub length: f64,
    /// Wall temperature difference (K).
    pub delta_t: f64,
    /// Gravity magnitude (m/s^2).
    pub gravity: f64,
    /// Rayleigh number.
    pub rayleigh: f64,
    /// Prandtl number.
    pub prandtl: f64,
    /// Velocity scale (m/s): the larger of the buoyancy scale sqrt(g beta dT L) and the fastest
    /// wall speed.
    pub velocity_scale: f64,
    /// Fastest wall speed (m/s).
    pub wall_speed: f64,
    /// Sound speed c0 (m/s), with flow.
    pub c0: f64,
    /// Initial temperature (K), with heat.
    pub t_init: f64,
    /// Reference temperature T0 (K).
    pub t_ref: f64,
    /// Equation of state, with flow.
    pub eos: Option<EquationOfState>,
    /// Body force, with flow.
    pub body: BodyForce,
    /// The fluid at rest at T0 where gravity acts on the equation of state (box not periodic).
    pub rest: Option<Hydrostatic>,
    /// Split the hydrostatic pressure of `rest` off the pressure (flow.subtract_hydrostatic).
    pub subtract_hydrostatic: bool,
    /// Particle shifting coefficient A (0: off).
    pub shifting: f64,
    /// Fixed time step (s), if the case sets one.
    pub time_step: Option<f64>,
    /// Floor of the time step (s).
    pub min_time_step: f64,
    /// Steps between checkpoints (0: none but the final one).
    pub checkpoint_steps: u64,
    /// Checkpoints kept.
    pub keep_checkpoints: usize,
    /// Steps between load checks (0: never re-cut the strips).
    pub rebalance_steps: u64,
    /// Artificial viscosity coefficient alpha (0: off).
    pub artificial_viscosity: f64,
    /// Heat transport on.
    pub thermal: bool,
    /// Adiabatic walls by mirror pairs in the conduction sum.
    pub mirror_adiabatic: bool,
    /// Momentum equation on.
    pub flow: bool,
    /// End time (s).
    pub end_time: f64,
    /// Step limit.
    pub max_steps: Option<u64>,
    /// Time between snapshots (s).
    pub output_interval: f64,
    /// Steady-state window (s).
    pub steady_window: f64,
    /// Steady tolerance: largest relative change between windows.
    pub steady_tolerance: f64,
    /// Hot/cold Nu balance tolerance.
    pub balance_tolerance: f64,
    /// Stop at steady state.
    pub stop_at_steady: bool,
}

impl Params {
    /// Conductivity of a particle starting at `r` (W/(m K)).
    pub fn conductivity_at(&self, r: &Vector) -> f64 {
        let inside = |g: &&ConductivityRegion| {
            (0..crate::math::DIM).all(|d| r[d] >= g.lo[d] && r[d] <= g.hi[d])
        };
        self.regions.iter().rev().find(inside).map_or(self.k, |g| g.k)
    }

    /// Origin of the global cell grid: below-left of every wall particle.
    pub fn origin(&self) -> Vector {
        let t = (self.wall_layers as f64 + 1.0) * self.dx;
        Vector::new(-t, -t)
    }

    /// Above-right of every wall particle: with `origin`, the box no particle may leave.
    pub fn far_corner(&self) -> Vector {
        let t = (self.wall_layers as f64 + 1.0) * self.dx;
        Vector::new(self.width + t, self.height + t)
    }

    /// The hydrostatic state the pressure force and gravity split off, if the case asks for it.
    pub fn hydrostatic_split(&self) -> Option<Hydrostatic> {
        self.rest.filter(|_| self.subtract_hydrostatic)
    }

    /// The fluid at rest the summation's wall particles stand for.
    pub fn rest_state(&self) -> RestState {
        RestState {
            rho0: self.rho0,
            t_ref: self.t_ref,
            hydrostatic: self.rest,
            eos: self.eos,
            wall_temperatures: self.walls.iter().map(|w| w.temperature).collect(),
        }
    }

    /// What the wall condition reads: wall groups, equation of state, body force and lattice.
    pub fn wall_model(&self) -> WallModel {
        WallModel {
            groups: self.walls.clone(),
            eos: self.eos,
            body: self.body,
            mass: self.mass,
            n0: self.n0,
            h: self.h,
        }
    }

    /// Names of the active physical effects (grouped by physics; the pipeline's order is in
    /// `pipeline::build`).
    pub fn effects(&self) -> Vec<String> {
        // Every scene sums the number density: the pair terms, conduction among them, divide
        // by it.
        let mut e = vec!["summation number density".to_string()];
        if self.flow {
            if let Some(eos) = &self.eos {
                e.push(
                    match eos {
                        EquationOfState::Linear { .. } => "linear equation of state",
                        EquationOfState::Modified { .. } => "modified thermal equation of state",
                        EquationOfState::ThermalExpansion { .. } => {
                            "thermal-expansion equation of state"
                        }
                    }
                    .into(),
                );
            }
            e.push("pressure force".into());
            if self.mu > 0.0 {
                e.push("viscous force".into());
            }
            if self.artificial_viscosity > 0.0 {
                e.push("artificial viscosity".into());
            }
            match self.body {
                BodyForce::Gravity { .. } if self.subtract_hydrostatic => {
                    e.push("gravity with the hydrostatic pressure split off".into())
                }
                BodyForce::Gravity { .. } => e.push("gravity".into()),
                BodyForce::Boussinesq { .. } => e.push("Boussinesq buoyancy".into()),
                BodyForce::None => {}
            }
        }
        if self.shifting > 0.0 {
            e.push("particle shifting".into());
        }
        if !self.walls.is_empty() {
            e.push("Adami 2012 walls".into());
        }
        if self.thermal {
            e.push("heat conduction".into());
            if self.mirror_adiabatic {
                e.push("mirrored adiabatic walls".into());
            }
        }
        e
    }
}

/// Largest Rayleigh number a case may ask for.
pub const RAYLEIGH_MAX: f64 = 1e10;
/// Prandtl numbers a case may ask for.
pub const PRANDTL_RANGE: (f64, f64) = (1e-3, 1e4);

/// The keys of `--set key=value` overrides.
pub fn set_keys(sets: &[String]) -> Vec<String> {
    sets.iter().filter_map(|s| s.split_once('=').map(|(k, _)| k.trim().to_string())).collect()
}

/// The one way from a case file's text and its `--set key=value` overrides to the case and its
/// parameters, used by the program and by every test: parsed with the overrides applied, then
/// derived and validated, an error naming the key, the value and the line (none for a key
/// given with `--set`).
pub fn load(text: &str, sets: &[String]) -> Result<(Case, Params), CaseError> {
    let case = crate::case::parse(text, sets)?;
    let prm = derive(&case, text, &set_keys(sets))?;
    Ok((case, prm))
}

/// Derive and validate. `text` is the file as written (for line numbers); `overridden` the keys
/// given with `--set`.
pub fn derive(case: &Case, text: &str, overridden: &[String]) -> Result<Params, CaseError> {
    let err = |key: &str, value: String, message: String| CaseError {
        key: key.into(),
        line: if overridden.iter().any(|o| o == key) {
            None
        } else {
            crate::case::line_of(text, key)
        },
        value,
        message: if overridden.iter().any(|o| o == key) {
            format!("{message} (set with --set)")
        } else {
            message
        },
    };
    let positive = |key: &str, v: f64| -> Result<f64, CaseError> {
        if v > 0.0 && v.is_finite() {
            Ok(v)
        } else {
            Err(err(key, v.to_string(), "must be a positive number".into()))
        }
    };
    let required = |key: &str, v: Option<f64>, why: &str| -> Result<f64, CaseError> {
        match v {
            Some(x) => positive(key, x),
            None => Err(CaseError {
                key: key.into(),
                value: String::new(),
                line: None,
                message: format!("missing: {why}"),
            }),
        }
    };

    let width = positive("geometry.width", case.geometry.width)?;
    let height = positive("geometry.height", case.geometry.height)?;
    let r = &case.resolution;
    if r.nx < 2 {
        return Err(err("resolution.nx", r.nx.to_string(), "needs at least 2 particles".into()));
    }
    let dx = width / r.nx as f64;
    let ny = match r.ny {
        Some(n) => n,
        None => {
            let f = height / dx;
            if (f - f.round()).abs() > 1e-9 * f {
                return Err(err(
                    "resolution.nx",
                    r.nx.to_string(),
                    format!("height/dx = {f} is not a whole number; give resolution.ny"),
                ));
            }
            f.round() as usize
        }
    };
    if ((height / ny as f64) - dx).abs() > 1e-9 * dx {
        return Err(err(
            "resolution.ny",
            ny.to_string(),
            format!("spacing height/ny must equal width/nx = {dx}"),
        ));
    }
    let h_factor = positive("resolution.h_factor", r.h_factor)?;
    if !(0.8..=3.0).contains(&h_factor) {
        return Err(err(
            "resolution.h_factor",
            h_factor.to_string(),
            "must lie in [0.8, 3] (h/dx)".into(),
        ));
    }
    let h = h_factor * dx;
    let support = crate::with_kernel!(r.kernel, h, k => k.support());
    if width.min(height) < support {
        return Err(err(
            "resolution.nx",
            r.nx.to_string(),
            format!("the domain ({width} m x {height} m) is smaller than the kernel support {support:.4} m at this resolution"),
        ));
    }
    let min_layers = (support / dx).ceil() as usize;
    let wall_layers = r.wall_layers.unwrap_or(min_layers);
    if wall_layers < min_layers {
        return Err(err(
            "resolution.wall_layers",
            wall_layers.to_string(),
            format!("needs at least {min_layers} layers to fill the kernel support"),
        ));
    }
    let (n0, laplacian_scale) = crate::with_kernel!(r.kernel, h, k => lattice_moments(&k, dx));

    let thermal = case.thermal.is_some();
    let flow = case.flow.is_some();
    if !thermal && !flow {
        return Err(CaseError {
            key: "flow".into(),
            value: String::new(),
            line: None,
            message: "the case names no effect: give [thermal], [flow] or both".into(),
        });
    }

    // Walls.
    let mut walls = Vec::new();
    let sides = [&case.walls.left, &case.walls.right, &case.walls.bottom, &case.walls.top];
    for (&side, w) in Side::ALL.iter().zip(sides) {
        let Some(w) = w else { continue };
        let key = format!("walls.{side}.temperature");
        let temperature = match (w.thermal, w.temperature) {
            (WallThermal::Isothermal, Some(t)) if t.is_finite() => Some(t),
            (WallThermal::Isothermal, Some(t)) => {
                return Err(err(&key, t.to_string(), "must be finite".into()))
            }
            (WallThermal::Isothermal, None) => {
                return Err(err(
                    &format!("walls.{side}"),
                    String::new(),
                    "an isothermal wall needs `temperature`".into(),
                ))
            }
            (WallThermal::Adiabatic, Some(t)) => {
                return Err(err(
                    &key,
                    t.to_string(),
                    "an adiabatic wall takes no temperature".into(),
                ))
            }
            (WallThermal::Adiabatic, None) => None,
        };
        if temperature.is_some() && !thermal {
            return Err(err(
                &key,
                String::new(),
                "an isothermal wall needs a [thermal] section".into(),
            ));
        }
        // The unit normal into the fluid, and the surface at 0 or at the box's extent.
        let mut normal = Vector::zeros();
        normal[side.axis()] = if side.is_high() { -1.0 } else { 1.0 };
        let offset = if side.is_high() { -[width, height][side.axis()] } else { 0.0 };
        let velocity = match &w.velocity {
            None => Vector::zeros(),
            Some(v) => {
                let key = format!("walls.{side}.velocity");
                let shown = format!("{v:?}");
                if v.len() != crate::math::DIM || !v.iter().all(|c| c.is_finite()) {
                    return Err(err(
                        &key,
                        shown,
                        format!("must be {} finite components (m/s)", crate::math::DIM),
                    ));
                }
                let v = Vector::from_column_slice(v);
                if v.dot(&normal) != 0.0 {
                    return Err(err(
                        &key,
                        shown,
                        "must be tangential to the wall (the wall particles do not move)".into(),
                    ));
                }
                if !flow && v != Vector::zeros() {
                    return Err(err(&key, shown, "a moving wall needs a [flow] section".into()));
                }
                v
            }
        };
        walls.push(WallGroup { side, temperature, normal, offset, velocity });
    }
    let periodic_y = case.geometry.periodic_y;
    if periodic_y {
        if let Some(side) =
            [Side::Bottom, Side::Top].into_iter().find(|s| walls.iter().any(|w| w.side == *s))
        {
            return Err(err(
                &format!("walls.{side}"),
                String::new(),
                "a box periodic in y (geometry.periodic_y) has no bottom or top wall".into(),
            ));
        }
        if height < 2.0 * support {
            return Err(err(
                "geometry.height",
                height.to_string(),
                format!(
                    "a periodic height must be at least twice the kernel support, {} m",
                    2.0 * support
                ),
            ));
        }
    }
    let wall_t: Vec<f64> = walls.iter().filter_map(|w| w.temperature).collect();
    let delta_t = if wall_t.len() >= 2 {
        wall_t.iter().cloned().fold(f64::MIN, f64::max)
            - wall_t.iter().cloned().fold(f64::MAX, f64::min)
    } else {
        0.0
    };

    // Fluid.
    let f = &case.fluid;
    let rho0 = positive("fluid.density", f.density)?;
    let length = match f.length_scale {
        Some(l) => positive("fluid.length_scale", l)?,
        None => width,
    };
    let gravity = case.flow.as_ref().map(|fl| fl.gravity).unwrap_or(0.0);
    if !(gravity >= 0.0 && gravity.is_finite()) {
        return Err(err(
            "flow.gravity",
            gravity.to_string(),
            "must be a non-negative magnitude (it points along -y)".into(),
        ));
    }
    let cp = if thermal {
        required("fluid.heat_capacity", f.heat_capacity, "[thermal] needs fluid.heat_capacity")?
    } else {
        1.0
    };
    let (mu, k, beta);
    match (f.rayleigh, f.prandtl) {
        (Some(ra), Some(pr)) => {
            let ra = positive("fluid.rayleigh", ra)?;
            let pr = positive("fluid.prandtl", pr)?;
            if ra > RAYLEIGH_MAX {
                return Err(err("fluid.rayleigh", ra.to_string(), format!("must be at most {RAYLEIGH_MAX:e}: beyond, the flow is turbulent and 2-D laminar SPH cannot resolve it")));
            }
            if !(PRANDTL_RANGE.0..=PRANDTL_RANGE.1).contains(&pr) {
                return Err(err(
                    "fluid.prandtl",
                    pr.to_string(),
                    format!(
                        "must lie in [{:e}, {:e}] (liquid metals to oils)",
                        PRANDTL_RANGE.0, PRANDTL_RANGE.1
                    ),
                ));
            }
            if f.conductivity.is_some() {
                return Err(err(
                    "fluid.conductivity",
                    String::new(),
                    "give conductivity or rayleigh/prandtl, not both".into(),
                ));
            }
            if delta_t <= 0.0 || gravity <= 0.0 {
                return Err(err(
                    "fluid.rayleigh",
                    ra.to_string(),
                    "Ra and Pr need two isothermal walls of different temperature and flow.gravity > 0".into(),
                ));
            }
            // Ra = g beta dT L^3 / (nu a), Pr = nu / a.
            let (nu, b) = match (f.viscosity, f.expansion) {
                (Some(m), None) => {
                    let nu = positive("fluid.viscosity", m)? / rho0;
                    (nu, ra * nu * (nu / pr) / (gravity * delta_t * length.powi(3)))
                }
                (None, Some(b)) => {
                    let b = positive("fluid.expansion", b)?;
                    ((gravity * b * delta_t * length.powi(3) * pr / ra).sqrt(), b)
                }
                _ => {
                    return Err(err(
                        "fluid.viscosity",
                        String::new(),
                        "with rayleigh and prandtl give exactly one of viscosity or expansion"
                            .into(),
                    ))
                }
            };
            mu = nu * rho0;
            beta = b;
            k = rho0 * cp * nu / pr;
        }
        (None, None) => {
            // Without fluid.viscosity the flow is inviscid: the scene has no viscous stage.
            mu = match f.viscosity {
                Some(m) => positive("fluid.viscosity", m)?,
                None => 0.0,
            };
            k = if thermal {
                required(
                    "fluid.conductivity",
                    f.conductivity,
                    "[thermal] needs fluid.conductivity (or rayleigh and prandtl)",
                )?
            } else {
                0.0
            };
            beta = match f.expansion {
                Some(b) => positive("fluid.expansion", b)?,
                None => 0.0,
            };
        }
        (Some(_), None) | (None, Some(_)) => {
            return Err(err(
                "fluid.prandtl",
                String::new(),
                "rayleigh and prandtl go together".into(),
            ));
        }
    }
    let mut regions = Vec::new();
    for (n, g) in case.regions.iter().enumerate() {
        let key = |f: &str| format!("regions[{n}].{f}");
        if !thermal {
            return Err(err(
                &key("conductivity"),
                g.conductivity.to_string(),
                "conductivity regions need a [thermal] section".into(),
            ));
        }
        let kr = positive(&key("conductivity"), g.conductivity)?;
        let mut lo = Vector::repeat(f64::NEG_INFINITY);
        let mut hi = Vector::repeat(f64::INFINITY);
        for (d, range) in [g.x, g.y].iter().enumerate() {
            if let Some([a, b]) = *range {
                // Also a NaN bound: not less.
                if a.partial_cmp(&b) != Some(std::cmp::Ordering::Less) {
                    return Err(err(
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
    let nu = mu / rho0;
    let alpha = k / (rho0 * cp);
    let alpha_max = regions.iter().map(|g| g.k / (rho0 * cp)).fold(alpha, f64::max);
    let rayleigh = if nu > 0.0 && alpha > 0.0 {
        gravity * beta * delta_t * length.powi(3) / (nu * alpha)
    } else {
        0.0
    };
    let prandtl = if alpha > 0.0 { nu / alpha } else { 0.0 };
    let buoyancy_scale = (gravity * beta * delta_t * length).sqrt();
    let wall_speed = walls.iter().map(|w| w.velocity.norm()).fold(0.0, f64::max);
    let velocity_scale = buoyancy_scale.max(wall_speed);

    let (t_init, t_ref) = match &case.thermal {
        Some(t) => {
            if !t.initial_temperature.is_finite() {
                return Err(err(
                    "thermal.initial_temperature",
                    t.initial_temperature.to_string(),
                    "must be finite".into(),
                ));
            }
            (t.initial_temperature, t.reference_temperature.unwrap_or(t.initial_temperature))
        }
        None => (0.0, 0.0),
    };

    // Flow: sound speed, equation of state, body force.
    let (mut c0, mut eos, mut body, mut shifting, mut rest, mut artificial_viscosity) =
        (0.0, None, BodyForce::None, 0.0, None, 0.0);
    if let Some(fl) = &case.flow {
        let g = Vector::new(0.0, -gravity);
        let gravity_applied = fl.buoyancy != Buoyancy::Boussinesq && gravity > 0.0;
        c0 = match fl.sound_speed {
            Some(c) => positive("flow.sound_speed", c)?,
            None => {
                // Buoyant flow peaks near 0.3 sqrt(g beta dT L); a lid drives at its own speed.
                let mut c = 10.0 * (0.3 * buoyancy_scale).max(wall_speed);
                // Gravity on the equation of state compresses the fluid by g H/c0^2 over the
                // height: at most 0.01 where the SPH sums carry the hydrostatic load, at most 0.2
                // where it is split off (a larger c0 there only amplifies the density noise of
                // the sums; see docs/method.md, hydrostatic split).
                if gravity_applied {
                    let compression = if fl.subtract_hydrostatic { 0.2 } else { 0.01 };
                    c = c.max((gravity * height / compression).sqrt());
                }
                if c <= 0.0 {
                    return Err(err(
                        "flow.sound_speed",
                        String::new(),
                        "no velocity scale to derive it from: give flow.sound_speed".into(),
                    ));
                }
                c
            }
        };
        let pb = fl.background_pressure;
        if !(0.0..=10.0).contains(&pb) {
            return Err(err(
                "flow.background_pressure",
                pb.to_string(),
                "is a fraction of rho0 c0^2 in [0, 10]".into(),
            ));
        }
        let pb = pb * rho0 * c0 * c0;
        let rho_eos = match fl.eos_density {
            Some(r) => positive("flow.eos_density", r)?,
            None => rho0,
        };
        artificial_viscosity = fl.artificial_viscosity;
        if !(0.0..=1.0).contains(&artificial_viscosity) {
            return Err(err(
                "flow.artificial_viscosity",
                artificial_viscosity.to_string(),
                "must lie in [0, 1] (0 is off)".into(),
            ));
        }
        shifting = fl.shifting;
        if !(0.0..=10.0).contains(&shifting) {
            return Err(err(
                "flow.shifting",
                shifting.to_string(),
                "must lie in [0, 10] (0 is off)".into(),
            ));
        }
        match fl.buoyancy {
            Buoyancy::Boussinesq => {
                if !thermal || beta <= 0.0 {
                    return Err(err(
                        "flow.buoyancy",
                        "\"boussinesq\"".into(),
                        "needs [thermal] and a thermal expansion coefficient".into(),
                    ));
                }
                if fl.eos_beta.is_some() {
                    return Err(err(
                        "flow.eos_beta",
                        String::new(),
                        "belongs to buoyancy = \"modified_eos\"".into(),
                    ));
                }
                eos = Some(EquationOfState::Linear { rho0: rho_eos, c0, pb });
                body = BodyForce::Boussinesq { g, beta, t0: t_ref };
            }
            Buoyancy::ModifiedEos => {
                if !thermal {
                    return Err(err(
                        "flow.buoyancy",
                        "\"modified_eos\"".into(),
                        "needs [thermal]".into(),
                    ));
                }
                let b = required(
                    "flow.eos_beta",
                    fl.eos_beta,
                    "buoyancy = \"modified_eos\" needs flow.eos_beta (1/K)",
                )?;
                for t in wall_t.iter().copied().chain([t_init]) {
                    if 1.0 + b * (t - t_ref) <= 0.0 {
                        return Err(err(
                            "flow.eos_beta",
                            b.to_string(),
                            format!(
                                "1 + beta_eos (T - T0) must stay positive; it is {} at T = {t} K",
                                1.0 + b * (t - t_ref)
                            ),
                        ));
                    }
                }
                eos = Some(EquationOfState::Modified { rho0: rho_eos, c0, pb, beta: b, t0: t_ref });
                body = if gravity > 0.0 { BodyForce::Gravity { g } } else { BodyForce::None };
            }
            Buoyancy::ThermalExpansion => {
                if !thermal || beta <= 0.0 || gravity <= 0.0 {
                    return Err(err(
                        "flow.buoyancy",
                        "\"thermal_expansion\"".into(),
                        "needs [thermal], a thermal expansion coefficient and flow.gravity > 0"
                            .into(),
                    ));
                }
                if fl.eos_beta.is_some() {
                    return Err(err(
                        "flow.eos_beta",
                        String::new(),
                        "belongs to buoyancy = \"modified_eos\"".into(),
                    ));
                }
                for t in wall_t.iter().copied().chain([t_init]) {
                    if beta * (t - t_ref) >= 1.0 {
                        return Err(err(
                            "fluid.expansion",
                            beta.to_string(),
                            format!("the reference density rho0 (1 - beta (T - T0)) must stay positive; it is not at T = {t} K"),
                        ));
                    }
                }
                eos = Some(EquationOfState::ThermalExpansion {
                    rho0: rho_eos,
                    c0,
                    pb,
                    beta,
                    t0: t_ref,
                });
                body = BodyForce::Gravity { g };
            }
            Buoyancy::None => {
                eos = Some(EquationOfState::Linear { rho0: rho_eos, c0, pb });
                body = if gravity > 0.0 { BodyForce::Gravity { g } } else { BodyForce::None };
            }
        }
        if matches!(body, BodyForce::Gravity { .. }) && !periodic_y {
            rest = Some(Hydrostatic::new(gravity, c0, rho0, rho_eos, height));
        }
        if fl.subtract_hydrostatic && rest.is_none() {
            return Err(err(
                "flow.subtract_hydrostatic",
                "true".into(),
                "needs gravity on the equation of state (flow.gravity > 0, buoyancy not \"boussinesq\") in a box with a bottom and a top".into(),
            ));
        }
    }

    let run = &case.run;
    let t_diff = if alpha > 0.0 { length * length / alpha } else { f64::INFINITY };
    let end_time = match run.end_time {
        Some(t) => positive("run.end_time", t)?,
        None if t_diff.is_finite() => 2.0 * t_diff,
        None if velocity_scale > 0.0 => 100.0 * length / velocity_scale,
        None => {
            return Err(err(
                "run.end_time",
                String::new(),
                "missing: no time scale to derive a default from".into(),
            ))
        }
    };
    let output_interval = match run.output_interval {
        Some(t) => positive("run.output_interval", t)?,
        None => end_time / 20.0,
    };
    let steady_window = match run.steady_window {
        Some(t) => positive("run.steady_window", t)?,
        None => (0.1 * t_diff).min(end_time / 10.0),
    };
    let steady_tolerance = positive("run.steady_tolerance", run.steady_tolerance)?;
    let balance_tolerance = positive("run.balance_tolerance", run.balance_tolerance)?;
    let at_rest = {
        let (c, n, a) = (
            if flow { c0 } else { 0.0 },
            if flow { mu / rho0 } else { 0.0 },
            if thermal { alpha_max } else { 0.0 },
        );
        crate::physics::timestep::limits(h, c, n, a, 0.0, 0.0)
            .into_iter()
            .fold(f64::INFINITY, f64::min)
    };
    let time_step = match run.time_step {
        Some(t) if positive("run.time_step", t)? > at_rest => {
            return Err(err("run.time_step", t.to_string(), format!("exceeds the stability limit at rest, {at_rest:.4e} s (acoustic, viscous and thermal)")));
        }
        t => t,
    };
    let min_time_step = match run.min_time_step {
        Some(t) => positive("run.min_time_step", t)?,
        None => 1e-3 * at_rest,
    };
    if run.keep_checkpoints == 0 {
        return Err(err(
            "run.keep_checkpoints",
            "0".into(),
            "must be at least 1: the newest checkpoint is the restart point".into(),
        ));
    }

    Ok(Params {
        title: case.title.clone(),
        width,
        height,
        periodic_y,
        nx: r.nx,
        ny,
        dx,
        h,
        support,
        kernel: r.kernel,
        wall_layers,
        walls,
        rho0,
        mass: rho0 / n0,
        n0,
        laplacian_scale,
        mu,
        k,
        regions,
        alpha_max,
        cp,
        beta,
        nu,
        alpha,
        length,
        delta_t,
        gravity,
        rayleigh,
        prandtl,
        velocity_scale,
        wall_speed,
        c0,
        t_init,
        t_ref,
        eos,
        body,
        rest,
        artificial_viscosity,
        subtract_hydrostatic: case.flow.as_ref().is_some_and(|f| f.subtract_hydrostatic),
        shifting,
        thermal,
        mirror_adiabatic: case
            .thermal
            .as_ref()
            .is_some_and(|t| t.adiabatic_walls == crate::case::AdiabaticWalls::Mirror),
        flow,
        end_time,
        max_steps: run.max_steps,
        output_interval,
        steady_window,
        steady_tolerance,
        balance_tolerance,
        stop_at_steady: run.stop_at_steady,
        time_step,
        min_time_step,
        checkpoint_steps: run.checkpoint_steps,
        keep_checkpoints: run.keep_checkpoints as usize,
        rebalance_steps: run.rebalance_steps,
    })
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
