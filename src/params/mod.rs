//! Parameters derived from a case: spacing, smoothing length, fluid properties in both forms
//! (physical and dimensionless), sound speed, particle mass and the time-step limits.
//! Subject by subject: `resolution` (box and lattice), `walls`, `fluid` (with the temperatures),
//! `flow` and `run`; `derive` takes them in that order, the order the keys are checked in.

mod flow;
mod fluid;
mod resolution;
mod run;
mod walls;

use crate::case::{Case, CaseError};
use crate::kernel::KernelKind;
use crate::math::Vector;
use crate::physics::adami2012_walls::WallModel;
use crate::physics::density::RestState;
use crate::physics::{BodyForce, EquationOfState, Hydrostatic};
use serde::Serialize;

pub use crate::walls::{Side, WallGroup};
pub use fluid::{ConductivityRegion, PRANDTL_RANGE, RAYLEIGH_MAX};
pub use resolution::lattice_moments;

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
    /// Neighbour-list skin (m): candidates within `support + skin` are kept across steps
    /// (`resolution.neighbour_skin` dx; 0 searches every step).
    pub neighbour_skin: f64,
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

/// The errors of a case's keys: `text` is the file as written (for line numbers), `overridden`
/// the keys given with `--set`.
struct Validator<'a> {
    text: &'a str,
    overridden: &'a [String],
}

impl Validator<'_> {
    /// An error of `key`, at its line in the file or noted as given with `--set`.
    fn err(&self, key: &str, value: String, message: String) -> CaseError {
        let overridden = self.overridden.iter().any(|o| o == key);
        CaseError {
            key: key.into(),
            line: if overridden { None } else { crate::case::line_of(self.text, key) },
            value,
            message: if overridden { format!("{message} (set with --set)") } else { message },
        }
    }

    /// `v` if it is a positive number.
    fn positive(&self, key: &str, v: f64) -> Result<f64, CaseError> {
        if v > 0.0 && v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(key, v.to_string(), "must be a positive number".into()))
        }
    }

    /// `v`, which must be given (`why` says what needs it) and positive.
    fn required(&self, key: &str, v: Option<f64>, why: &str) -> Result<f64, CaseError> {
        match v {
            Some(x) => self.positive(key, x),
            None => Err(CaseError {
                key: key.into(),
                value: String::new(),
                line: None,
                message: format!("missing: {why}"),
            }),
        }
    }
}

/// The parameters subject by subject, before `assemble` lays them out in `Params`.
struct Parts {
    resolution: resolution::Resolution,
    walls: Vec<WallGroup>,
    delta_t: f64,
    fluid: fluid::Fluid,
    temperatures: fluid::Temperatures,
    scales: Scales,
    flow: flow::Flow,
    run: run::Run,
    effects: Effects,
}

/// The physics a case names.
#[derive(Debug, Clone, Copy)]
struct Effects {
    /// Heat transport: a `[thermal]` section.
    thermal: bool,
    /// Fluid motion: a `[flow]` section.
    flow: bool,
}

impl Effects {
    /// The sections given; an error if there is neither.
    fn of(case: &Case) -> Result<Self, CaseError> {
        let effects = Self { thermal: case.thermal.is_some(), flow: case.flow.is_some() };
        if !effects.thermal && !effects.flow {
            return Err(CaseError {
                key: "flow".into(),
                value: String::new(),
                line: None,
                message: "the case names no effect: give [thermal], [flow] or both".into(),
            });
        }
        Ok(effects)
    }
}

/// The velocity scales (m/s).
#[derive(Debug, Clone, Copy)]
pub(super) struct Scales {
    /// sqrt(g beta dT L).
    buoyancy: f64,
    /// Fastest wall speed.
    wall_speed: f64,
    /// The larger of the two.
    velocity: f64,
}

impl Scales {
    /// The fastest flow expected (m/s), as the default sound speed takes it: buoyant flow peaks
    /// near 0.3 sqrt(g beta dT L), a lid drives at its own speed.
    pub(super) fn expected_flow(&self) -> f64 {
        (0.3 * self.buoyancy).max(self.wall_speed)
    }

    /// The larger of the buoyancy velocity and the fastest wall speed (m/s).
    pub(super) fn velocity(&self) -> f64 {
        self.velocity
    }
}

impl Scales {
    /// The scales of `fluid` between walls `delta_t` apart in temperature (K).
    fn new(fluid: &fluid::Fluid, delta_t: f64, walls: &[WallGroup]) -> Self {
        let buoyancy = (fluid.gravity * fluid.beta * delta_t * fluid.length).sqrt();
        let wall_speed = walls.iter().map(|w| w.velocity.norm()).fold(0.0, f64::max);
        Self { buoyancy, wall_speed, velocity: buoyancy.max(wall_speed) }
    }
}

/// Derive and validate. `text` is the file as written (for line numbers); `overridden` the keys
/// given with `--set`. The keys are checked in the order of the subjects: resolution, walls,
/// fluid, temperatures, flow, run.
pub fn derive(case: &Case, text: &str, overridden: &[String]) -> Result<Params, CaseError> {
    let chk = Validator { text, overridden };
    let resolution = resolution::derive(case, &chk)?;
    let effects = Effects::of(case)?;
    let walls = walls::derive(case, &resolution, effects, &chk)?;
    walls::check_periodic(case, &walls, &resolution, &chk)?;
    let delta_t = walls::temperature_difference(&walls);
    let fluid = fluid::derive(case, resolution.width, effects.thermal, delta_t, &chk)?;
    let temperatures = fluid::Temperatures::derive(case, &chk)?;
    let scales = Scales::new(&fluid, delta_t, &walls);
    let flow = match &case.flow {
        Some(fl) => {
            let scene = flow::Scene {
                height: resolution.height,
                periodic_y: case.geometry.periodic_y,
                thermal: effects.thermal,
                fluid: &fluid,
                walls: &walls,
                temperatures: &temperatures,
                buoyancy_scale: scales.buoyancy,
                wall_speed: scales.wall_speed,
            };
            flow::derive(fl, &scene, &chk)?
        }
        None => flow::Flow::NONE,
    };
    let run = run::derive(&case.run, &resolution, &fluid, &flow, effects, &scales, &chk)?;
    let parts =
        Parts { resolution, walls, delta_t, fluid, temperatures, scales, flow, run, effects };
    Ok(assemble(case, parts))
}

/// `Params` from its parts.
fn assemble(case: &Case, parts: Parts) -> Params {
    let Parts {
        resolution: r,
        walls,
        delta_t,
        fluid: f,
        temperatures: t,
        scales,
        flow,
        run,
        effects,
    } = parts;
    let c = &case.run;
    Params {
        title: case.title.clone(),
        width: r.width,
        height: r.height,
        periodic_y: case.geometry.periodic_y,
        nx: r.nx,
        ny: r.ny,
        dx: r.dx,
        h: r.h,
        support: r.support,
        kernel: r.kernel,
        wall_layers: r.wall_layers,
        neighbour_skin: r.skin,
        walls,
        rho0: f.rho0,
        mass: f.rho0 / r.n0,
        n0: r.n0,
        laplacian_scale: r.laplacian_scale,
        mu: f.mu,
        k: f.k,
        regions: f.regions,
        alpha_max: f.alpha_max,
        cp: f.cp,
        beta: f.beta,
        nu: f.nu,
        alpha: f.alpha,
        length: f.length,
        delta_t,
        gravity: f.gravity,
        rayleigh: f.rayleigh,
        prandtl: f.prandtl,
        velocity_scale: scales.velocity,
        wall_speed: scales.wall_speed,
        c0: flow.c0,
        t_init: t.initial,
        t_ref: t.reference,
        eos: flow.eos,
        body: flow.body,
        rest: flow.rest,
        artificial_viscosity: flow.artificial_viscosity,
        subtract_hydrostatic: case.flow.as_ref().is_some_and(|f| f.subtract_hydrostatic),
        shifting: flow.shifting,
        thermal: effects.thermal,
        mirror_adiabatic: case
            .thermal
            .as_ref()
            .is_some_and(|t| t.adiabatic_walls == crate::case::AdiabaticWalls::Mirror),
        flow: effects.flow,
        end_time: run.end_time,
        max_steps: c.max_steps,
        output_interval: run.output_interval,
        steady_window: run.steady_window,
        steady_tolerance: run.steady_tolerance,
        balance_tolerance: run.balance_tolerance,
        stop_at_steady: c.stop_at_steady,
        time_step: run.time_step,
        min_time_step: run.min_time_step,
        checkpoint_steps: c.checkpoint_steps,
        keep_checkpoints: c.keep_checkpoints as usize,
        rebalance_steps: c.rebalance_steps,
    }
}
