//! Kick-drift-kick time integration (velocity Verlet, as in Adami et al. 2012) around the
//! pipeline, the global time-step limit, and the wall-heat and kinetic-energy diagnostics
//! behind the steady-state test and the Nusselt numbers.

use crate::domain::Domain;
use crate::exact_sum::ExactSum;
use crate::guards::{self, GuardStop};
use crate::math::{Vector, DIM};
use crate::neighbours::{Held, Neighbours};
use crate::params::Params;
use crate::particles::{Particles, FLUID};
use crate::periodic::PeriodicY;
use crate::physics::timestep;
use crate::pipeline::{Pipeline, StepReport};
use std::time::{Duration, Instant};

/// Window-averaged observables.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WindowAverage {
    /// Window end time (s).
    pub time: f64,
    /// Nu of the hot wall (heat in).
    pub nu_hot: f64,
    /// Nu of the cold wall (heat out).
    pub nu_cold: f64,
    /// Kinetic energy per unit depth (J/m^(3-d)).
    pub kinetic_energy: f64,
    /// The estimated relative error left in this window's values against the steady ones
    /// (`steady_error`); none for the first two windows.
    #[serde(default)]
    pub error_estimate: Option<SteadyError>,
}

/// Relative errors left in a window's values against the steady ones, as the steady test
/// estimates them from the last three windows (`steady_error`).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SteadyError {
    /// Of the hot wall's Nu.
    pub nu_hot: f64,
    /// Of the cold wall's Nu.
    pub nu_cold: f64,
    /// Of the kinetic energy's square root (the rms speed); 0 where the particles never move.
    pub kinetic_energy: f64,
}

/// Relative change from `b` to `a`.
fn relative_change(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

/// The relative error left in `x[2]`, the last of three consecutive window averages, against
/// the steady value: the tail of the changes d1 = x1 - x0, d2 = x2 - x1 as a geometric series
/// (Aitken's extrapolation, d2^2 / |d2 - d1|: d2 r/(1-r) for a ratio r = d2/d1 in (0, 1),
/// unbounded for changes that do not shrink), plus the scatter of window averages about a
/// steady mean that the two changes show, sqrt((d1^2 + d2^2)/4) (each change of averages with
/// independent scatter s has mean square 2 s^2).
pub fn steady_error(x: [f64; 3]) -> f64 {
    let (d1, d2) = (x[1] - x[0], x[2] - x[1]);
    let tail = if d2 == 0.0 {
        0.0
    } else if d2 == d1 {
        f64::INFINITY
    } else {
        d2 * d2 / (d2 - d1).abs()
    };
    let scatter = (0.25 * (d1 * d1 + d2 * d2)).sqrt();
    (tail + scatter) / x[2].abs().max(1e-300)
}

/// Centre-line velocity maxima sampled within the steady test's windows (by the driver), each
/// [u_max, y_u_max, v_max, x_v_max] in m/s and m as rank 0 found them (zeros on the others).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VelocitySamples {
    /// Of the open window.
    pub open: Vec<[f64; 4]>,
    /// Of the last completed window.
    pub last: Vec<[f64; 4]>,
}

/// What a restart needs besides the particles, the same on every rank: the clock, the next
/// step's size, the steady-state test's open window and the energy budget as exact global
/// sums (as decimal integers: JSON numbers cannot hold them), so the run continues bitwise on
/// any rank count.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolverState {
    /// Simulated time (s).
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Next time step (s).
    pub dt: f64,
    /// Largest fluid speed at the last time-step evaluation (m/s).
    pub v_max: f64,
    /// Start of the open window (s).
    pub window_start: f64,
    /// Raw exact sums, per wall group where so marked: the open window's wall heat (per group)
    /// and kinetic energy, the heat through each wall since the start, and the last
    /// evaluation's heat flow through each wall.
    pub sums: Vec<String>,
    /// Thermal energy of the fluid at the start (J per unit depth).
    pub thermal_energy_start: f64,
    /// Completed windows.
    pub windows: Vec<WindowAverage>,
    /// The centre-line samples of the open and the last completed window.
    #[serde(default)]
    pub velocity_samples: VelocitySamples,
}

/// The energy budget of a run with heat: what came in through the walls against what the
/// fluid gained.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EnergyBudget {
    /// Heat into the fluid through each wall group since the start (J per unit depth),
    /// integrated with the kicks' trapezoid rule.
    pub heat_through_walls: Vec<f64>,
    /// Change of the fluid's thermal energy sum m U (J per unit depth).
    pub thermal_energy_change: f64,
    /// (change - heat in) / (sum of the heat through the walls taken positive).
    pub relative_residual: f64,
}

/// The simulation state on one rank.
pub struct Solver<D: Domain> {
    /// Parameters.
    pub prm: Params,
    /// Particles of this rank.
    pub p: Particles,
    /// The decomposition, with periodic images along y where the case asks for them.
    pub domain: PeriodicY<D>,
    /// The physics.
    pub pipeline: Pipeline,
    nb: Neighbours,
    /// The fields a rebuilt halo carries.
    halo_fields: Vec<crate::particles::Field>,
    /// Simulated time (s).
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Next time step (s).
    pub dt: f64,
    /// Largest fluid speed at the last time-step evaluation, all ranks (m/s).
    v_max: f64,
    report: StepReport,
    /// Integrals over the current window: wall heat (per group) dt, kinetic energy dt.
    window_heat: Vec<ExactSum>,
    window_ke: ExactSum,
    window_start: f64,
    /// Completed windows.
    pub windows: Vec<WindowAverage>,
    /// Centre-line samples of the open and the last completed window (taken by the driver).
    pub velocity_samples: VelocitySamples,
    /// Heat through each wall group since the start (trapezoid over the steps), this rank.
    heat_through: Vec<ExactSum>,
    /// Global thermal energy of the fluid at the start.
    thermal_energy_start: f64,
    /// Time in halo exchange and migration.
    pub t_exchange: Duration,
    /// Time in neighbour search.
    pub t_neighbours: Duration,
    /// Time in the kicks and drift.
    pub t_integrate: Duration,
    /// Largest load imbalance seen at a load check of this run segment ((max/mean) - 1 of the
    /// owned particles), before any re-cut.
    pub max_imbalance: f64,
    /// Times the strips were re-cut in this run segment.
    pub rebalances: u64,
    /// Builds of the neighbour lists (with the halo and migration) in this run segment.
    pub neighbour_rebuilds: u64,
    /// The lists kept across steps (`Skin`).
    skin: Skin,
}

/// Neighbour lists kept across steps: the skin of the last build and what tells when to build
/// anew.
#[derive(Debug, Clone, Default)]
struct Skin {
    /// The skin of the last build (m); 0 builds every step.
    width: f64,
    /// The owned particles' positions at the last build.
    at_build: Vec<Vector>,
    /// A particle moved half the skin since the last build, or the halo was dropped.
    due: bool,
    /// The step from which the next build puts the particles in cell order.
    next_cell_order: u64,
}

/// Steps between re-sorting the owned particles into cell order (storage order only: results
/// do not depend on it).
const CELL_ORDER_STEPS: u64 = 10;

/// Re-cut the strips when the fullest rank holds more than this fraction above the mean.
pub const REBALANCE_ABOVE: f64 = 0.02;

/// The temperature scale of the exact sums of heat and thermal energy (K): the wall
/// temperature difference, or where there is none (one isothermal wall, or two at the same
/// temperature) the largest magnitude of the initial, reference and wall temperatures, and 1 K
/// in a scene at 0 K throughout. Never zero, so the sums' resolution follows the scene's heat.
fn temperature_scale(prm: &Params) -> f64 {
    if prm.delta_t > 0.0 {
        return prm.delta_t;
    }
    let walls = prm.walls.iter().filter_map(|w| w.temperature);
    let largest = walls.chain([prm.t_init, prm.t_ref]).map(f64::abs).fold(0.0, f64::max);
    if largest > 0.0 {
        largest
    } else {
        1.0
    }
}

/// A guard's flag in a max-reduction: 1 where it tripped, else 0.
fn tripped(cause: &Option<String>) -> f64 {
    if cause.is_some() {
        1.0
    } else {
        0.0
    }
}

impl<D: Domain> Solver<D> {
    /// Set up from this rank's particles, computing the initial rates and time step.
    pub fn new(prm: Params, p: Particles, domain: D) -> anyhow::Result<Self> {
        let domain = PeriodicY::new(domain, prm.periodic_y.then_some(prm.height), prm.support);
        let mut s = Self::blank(prm, p, domain);
        s.compute_rates()?;
        let (v, a) = timestep::local_maxima(&s.p);
        let mut maxima = [v, a];
        s.domain.max_all(&mut maxima);
        (s.dt, s.v_max) = s.time_step(maxima)?;
        s.thermal_energy_start = s.thermal_energy();
        Ok(s)
    }

    /// The state at time zero before any rate is computed.
    fn blank(prm: Params, p: Particles, domain: PeriodicY<D>) -> Self {
        let pipeline = Pipeline::new(&prm);
        let halo_fields = pipeline.halo_fields(&p);
        let groups = prm.walls.len();
        let heat_scale = (prm.k * temperature_scale(&prm)).max(1e-300);
        // The flow's velocity scale, or the sound speed where the case gives none (a channel
        // driven by a body force without buoyancy), so that the sum keeps its resolution.
        let speed = [prm.velocity_scale, prm.c0].into_iter().find(|&v| v > 0.0).unwrap_or(1.0);
        let ke_scale = (prm.rho0 * prm.width * prm.height * speed.powi(2)).max(1e-300);
        Self {
            window_heat: vec![ExactSum::new(heat_scale); groups],
            window_ke: ExactSum::new(ke_scale),
            report: StepReport { wall_heat: vec![ExactSum::new(heat_scale); groups] },
            prm,
            p,
            domain,
            pipeline,
            nb: Neighbours::default(),
            halo_fields,
            time: 0.0,
            step: 0,
            dt: 0.0,
            v_max: 0.0,
            window_start: 0.0,
            windows: Vec::new(),
            velocity_samples: VelocitySamples::default(),
            heat_through: vec![ExactSum::new(heat_scale); groups],
            thermal_energy_start: 0.0,
            t_exchange: Duration::ZERO,
            t_neighbours: Duration::ZERO,
            t_integrate: Duration::ZERO,
            max_imbalance: 0.0,
            rebalances: 0,
            neighbour_rebuilds: 0,
            skin: Skin::default(),
        }
    }

    /// Continue from a restart: the owned particles with every field as written (rates
    /// included), and the state. The window sums go to rank 0, so the global sums are as
    /// they were; no rate is recomputed, so the next step is the one the interrupted run took.
    pub fn resume(
        prm: Params,
        p: Particles,
        domain: D,
        state: &SolverState,
    ) -> anyhow::Result<Self> {
        let domain = PeriodicY::new(domain, prm.periodic_y.then_some(prm.height), prm.support);
        let mut s = Self::blank(prm, p, domain);
        let rank0 = s.domain.rank() == 0;
        let mut sums = s.sums_mut();
        anyhow::ensure!(
            state.sums.len() == sums.len(),
            "the restart holds {} sums, this case needs {}",
            state.sums.len(),
            sums.len()
        );
        for (sum, raw) in sums.iter_mut().zip(&state.sums) {
            let raw: i128 = raw.parse().map_err(|e| anyhow::anyhow!("sum {raw:?}: {e}"))?;
            if rank0 {
                sum.add_raw(raw);
            }
        }
        s.thermal_energy_start = state.thermal_energy_start;
        (s.time, s.step, s.dt, s.v_max) = (state.time, state.step, state.dt, state.v_max);
        s.window_start = state.window_start;
        s.windows = state.windows.clone();
        s.skin.next_cell_order = s.step.next_multiple_of(CELL_ORDER_STEPS);
        s.velocity_samples = state.velocity_samples.clone();
        Ok(s)
    }

    /// The accumulators a restart carries, in `SolverState::sums` order.
    fn sums_mut(&mut self) -> Vec<&mut ExactSum> {
        let mut v: Vec<&mut ExactSum> = self.window_heat.iter_mut().collect();
        v.push(&mut self.window_ke);
        v.extend(self.heat_through.iter_mut());
        v.extend(self.report.wall_heat.iter_mut());
        v
    }

    /// Start of the open window (s).
    pub fn window_start(&self) -> f64 {
        self.window_start
    }

    /// The state a restart needs (collective: the sums are reduced over all ranks).
    pub fn state(&self) -> SolverState {
        let mut sums: Vec<ExactSum> = self.window_heat.clone();
        sums.push(self.window_ke);
        sums.extend(self.heat_through.iter().copied());
        sums.extend(self.report.wall_heat.iter().copied());
        self.domain.sum_exact(&mut sums);
        SolverState {
            time: self.time,
            step: self.step,
            dt: self.dt,
            v_max: self.v_max,
            window_start: self.window_start,
            sums: sums.iter().map(|s| s.raw().to_string()).collect(),
            thermal_energy_start: self.thermal_energy_start,
            windows: self.windows.clone(),
            velocity_samples: self.velocity_samples.clone(),
        }
    }

    /// Global thermal energy of the fluid, sum m U (collective; 0 without heat).
    fn thermal_energy(&self) -> f64 {
        let Some(u) = &self.p.energy else { return 0.0 };
        let p = &self.p;
        let mut e = [ExactSum::new(
            (self.prm.mass * self.prm.cp * self.prm.t_init.abs().max(temperature_scale(&self.prm)))
                .max(1e-300),
        )];
        (0..p.n_owned).filter(|&i| p.kind[i] == FLUID).for_each(|i| e[0].add(self.prm.mass * u[i]));
        self.domain.sum_exact(&mut e);
        e[0].value()
    }

    /// The energy budget since the start of this run (collective).
    pub fn energy_budget(&self) -> Option<EnergyBudget> {
        if !self.prm.thermal {
            return None;
        }
        let mut heat = self.heat_through.clone();
        self.domain.sum_exact(&mut heat);
        let heat: Vec<f64> = heat.iter().map(|s| s.value()).collect();
        let change = self.thermal_energy() - self.thermal_energy_start;
        let through: f64 = heat.iter().map(|q| q.abs()).sum();
        Some(EnergyBudget {
            relative_residual: (change - heat.iter().sum::<f64>()) / through.max(1e-300),
            heat_through_walls: heat,
            thermal_energy_change: change,
        })
    }

    /// Exchange, neighbour search and every stage: accelerations and heating at the current
    /// positions. Without flow the particles never move: the first call builds the halo, the
    /// neighbour lists and the number density for good, and later calls only refresh the halo's
    /// temperatures. With a skin the lists and the halo are built only when `must_rebuild`,
    /// and otherwise kept (`keep_lists`).
    fn compute_rates(&mut self) -> anyhow::Result<()> {
        let fixed = !self.prm.flow && self.nb.is_built();
        if !fixed {
            if self.must_rebuild() {
                self.rebuild_lists()?;
            } else {
                self.keep_lists();
            }
        }
        let n = self.p.n_owned;
        if let Some(a) = &mut self.p.acc {
            a[..n].iter_mut().for_each(|a| *a = Vector::zeros());
        }
        if let Some(r) = &mut self.p.energy_rate {
            r[..n].iter_mut().for_each(|r| *r = 0.0);
        }
        self.report.wall_heat.iter_mut().for_each(|s| s.clear());
        self.t_exchange +=
            self.pipeline.run(&mut self.p, &self.nb, &mut self.domain, &mut self.report, fixed);
        Ok(())
    }

    /// Whether this step builds the lists and the halo anew: always without a skin, and with
    /// one when there are no lists to keep (the first step, a restart, a write), a particle
    /// moved half the skin or the halo was dropped (`Skin::due`), or the load check follows
    /// this step (it counts the owned particles, which stay with their rank between builds,
    /// as a migration every step leaves them).
    fn must_rebuild(&self) -> bool {
        let k = self.prm.rebalance_steps;
        let load_check_next = self.prm.flow && k > 0 && (self.step + 1).is_multiple_of(k);
        self.skin.width == 0.0 || self.skin.due || !self.nb.has_candidates() || load_check_next
    }

    /// The skin of a build (m): the case's where the particles move, no wider than the
    /// narrowest strip leaves beside the support (a halo comes from the neighbouring strips
    /// only), and none where they stay put.
    fn skin_width(&self) -> f64 {
        if !self.prm.flow {
            return 0.0;
        }
        let room = self.domain.narrowest_strip() - self.prm.support;
        self.prm.neighbour_skin.min(room).max(0.0)
    }

    /// Migration, the halo (of the support plus the skin) and the neighbour lists, built anew.
    /// Moving particles are put back in cell order every few steps first, for the neighbour
    /// search and the pair loops (they move a fraction of a cell per step); the halo is
    /// dropped first, since the exchange places its copies.
    fn rebuild_lists(&mut self) -> anyhow::Result<()> {
        let skin = self.skin_width();
        if self.prm.flow && self.step >= self.skin.next_cell_order {
            let t = Instant::now();
            self.p.drop_halo();
            let order =
                self.nb.cell_order(&self.p.pos, &self.p.gid, self.prm.origin(), self.prm.support);
            self.p.permute(order);
            self.skin.next_cell_order = (self.step + 1).next_multiple_of(CELL_ORDER_STEPS);
            self.t_neighbours += t.elapsed();
        }
        let t = Instant::now();
        self.domain.set_halo_width(self.prm.support + skin);
        self.domain.exchange(&mut self.p, &self.halo_fields)?;
        self.t_exchange += t.elapsed();
        let t = Instant::now();
        let at = Held::of(&self.p, self.prm.origin());
        let nb = &mut self.nb;
        crate::with_kernel!(self.prm.kernel, self.prm.h, k => nb.rebuild_with_skin(&k, &at, skin));
        self.skin.width = skin;
        self.skin.due = false;
        if skin > 0.0 {
            self.skin.at_build.clear();
            self.skin.at_build.extend_from_slice(&self.p.pos[..self.p.n_owned]);
        }
        self.neighbour_rebuilds += 1;
        self.t_neighbours += t.elapsed();
        Ok(())
    }

    /// The lists of the last build kept: the halo copies' positions and the fields a build's
    /// halo carries refreshed in place, and the pairs within the support taken from the
    /// candidates at the current positions.
    fn keep_lists(&mut self) {
        use crate::particles::Field;
        let t = Instant::now();
        let fields: Vec<Field> = self
            .halo_fields
            .iter()
            .copied()
            .filter(|f| !matches!(f, Field::Gid | Field::Kind))
            .collect();
        self.domain.refresh_halo(&mut self.p, &fields);
        self.t_exchange += t.elapsed();
        let t = Instant::now();
        let at = Held::of(&self.p, self.prm.origin());
        let nb = &mut self.nb;
        crate::with_kernel!(self.prm.kernel, self.prm.h, k => nb.refine(&k, &at));
        self.t_neighbours += t.elapsed();
    }

    /// The largest distance an owned particle of this rank has moved since the last build with
    /// a skin (a wrap across a periodic end counts as the jump it is); 0 without a skin.
    fn moved_since_build(&self) -> f64 {
        if self.skin.width == 0.0 {
            return 0.0;
        }
        let now = &self.p.pos[..self.skin.at_build.len()];
        let most = now
            .iter()
            .zip(&self.skin.at_build)
            .map(|(x, x0)| (x - x0).norm_squared())
            .fold(0.0, f64::max);
        most.sqrt()
    }

    /// Free the neighbour lists while a snapshot or checkpoint is written, where the particles
    /// move: the next step's search builds them anew before any use, and the writing's own
    /// memory (HDF5's, the redistribution's buffers) then takes the place they held instead of
    /// adding to the run's peak. Where the particles never move the lists are kept for good.
    pub fn release_neighbour_lists(&mut self) {
        if self.prm.flow {
            self.nb.release();
        }
    }

    /// The time step from the four limits given the global largest speed and acceleration,
    /// and that speed. A case's fixed time step must stay within the limits, and no step may
    /// fall below the floor: either stops the run (a guard).
    fn time_step(&self, [v, a]: [f64; 2]) -> anyhow::Result<(f64, f64)> {
        let c0 = if self.prm.flow { self.prm.c0 } else { 0.0 };
        let nu = if self.prm.flow { self.prm.nu } else { 0.0 };
        let alpha = if self.prm.thermal { self.prm.alpha_max } else { 0.0 };
        let limit = timestep::limits(self.prm.h, c0, nu, alpha, v, a)
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        let stop = |cause: String| Err(GuardStop { step: self.step, cause: Some(cause) }.into());
        match self.prm.time_step {
            Some(dt) if dt > limit => stop(format!("run.time_step = {dt:e} s exceeds the stability limit {limit:.4e} s (|v|max {v:.4e} m/s, |a|max {a:.4e} m/s^2)")),
            _ if limit < self.prm.min_time_step => stop(format!("the time step limit {limit:.4e} s fell below its floor run.min_time_step = {:.4e} s (|v|max {v:.4e} m/s, |a|max {a:.4e} m/s^2)", self.prm.min_time_step)),
            Some(dt) => Ok((dt, v)),
            None => Ok((limit, v)),
        }
    }

    /// Half kick of velocity and internal energy of the owned fluid, T = U/c_p (eq. 15).
    fn kick(&mut self, half_dt: f64) {
        let p = &mut self.p;
        for i in 0..p.n_owned {
            if p.kind[i] != FLUID {
                continue;
            }
            if let (Some(v), Some(a)) = (&mut p.vel, &p.acc) {
                v[i] += a[i] * half_dt;
            }
            if let (Some(u), Some(r), Some(t)) = (&mut p.energy, &p.energy_rate, &mut p.temp) {
                u[i] += r[i] * half_dt;
                t[i] = u[i] / self.prm.cp;
            }
        }
    }

    /// One kick-drift-kick step, with no stop request (see `advance_with_stop`).
    pub fn advance(&mut self) -> anyhow::Result<()> {
        self.advance_with_stop(0.0).map(drop)
    }

    /// One kick-drift-kick step, with `stop` this rank's stop request (`stop::Request::code`);
    /// returns the largest over the ranks. Where the particles move, the ranks agree once in the
    /// middle of the step whether a particle escaped in the drift (the exchange needs them all
    /// inside); all else the step needs from the other ranks they agree in one fused reduction
    /// at its end (`end_of_step`).
    pub fn advance_with_stop(&mut self, stop: f64) -> anyhow::Result<f64> {
        let dt = self.dt;
        let t = Instant::now();
        self.kick(0.5 * dt);
        if self.prm.flow {
            let shift_scale = self.v_max * dt;
            let p = &mut self.p;
            let vel = p.vel.as_ref().expect("velocity field");
            for i in 0..p.n_owned {
                if p.kind[i] == FLUID {
                    let v = vel[i];
                    p.pos[i] +=
                        v * dt + p.shift.as_ref().map_or(Vector::zeros(), |s| s[i] * shift_scale);
                    self.domain.wrap(&mut p.pos[i]);
                }
            }
            // Before the exchange, which needs every particle inside the domain; the largest
            // move since the last build rides in the same reduction. A build is due when it
            // reaches half the skin (less a relative 1e-6 for rounding), so that every pair
            // within the support was within the support plus the skin at the build.
            let moved =
                self.guard_with(guards::escaped(&self.p, &self.prm), self.moved_since_build())?;
            if moved >= 0.5 * self.skin.width * (1.0 - 1e-6) {
                self.skin.due = true;
            }
        }
        self.t_integrate += t.elapsed();
        let heat_before: Vec<f64> = self.report.wall_heat.iter().map(|s| s.value()).collect();
        let k = self.prm.rebalance_steps;
        if self.prm.flow && k > 0 && self.step.is_multiple_of(k) {
            let t = Instant::now();
            let imbalance = self.domain.imbalance(self.p.n_owned);
            self.max_imbalance = self.max_imbalance.max(imbalance);
            if imbalance > REBALANCE_ABOVE {
                // A re-cut drops the halo, whether it moves the strips or not.
                self.skin.due = true;
                if self.domain.rebalance(&mut self.p) {
                    self.rebalances += 1;
                }
            }
            self.t_exchange += t.elapsed();
        }
        self.compute_rates()?;
        let t = Instant::now();
        self.kick(0.5 * dt);
        self.t_integrate += t.elapsed();
        self.time += dt;
        self.step += 1;
        for ((total, before), now) in
            self.heat_through.iter_mut().zip(&heat_before).zip(&self.report.wall_heat)
        {
            total.add(0.5 * dt * (before + now.value()));
        }
        self.accumulate(dt);
        self.end_of_step(stop)
    }

    /// The step's one fused reduction, of what the ranks must agree on as it ends: whether a
    /// state is unphysical (a guard), the largest fluid speed and acceleration (the next time
    /// step) and the stop request, whose largest over the ranks is returned. A maximum is exact,
    /// so fused or not the values are the same bits.
    fn end_of_step(&mut self, stop: f64) -> anyhow::Result<f64> {
        let unphysical = guards::unphysical(&self.p, &self.prm);
        let (v, a) = timestep::local_maxima(&self.p);
        let mut agreed = [tripped(&unphysical), v, a, stop];
        self.domain.max_all(&mut agreed);
        let [unphysical_anywhere, v, a, stop] = agreed;
        if unphysical_anywhere > 0.0 {
            return Err(GuardStop { step: self.step, cause: unphysical }.into());
        }
        (self.dt, self.v_max) = self.time_step([v, a])?;
        Ok(stop)
    }

    /// Agree over all ranks whether a guard tripped on any after `self.step` steps: then every
    /// rank stops with a `GuardStop`, carrying `cause` where it tripped. The global maximum of
    /// `x` rides in the same reduction, and is returned.
    fn guard_with(&self, cause: Option<String>, x: f64) -> anyhow::Result<f64> {
        let mut anywhere = [tripped(&cause), x];
        self.domain.max_all(&mut anywhere);
        if anywhere[0] > 0.0 {
            return Err(GuardStop { step: self.step, cause }.into());
        }
        Ok(anywhere[1])
    }

    fn accumulate(&mut self, dt: f64) {
        for (w, s) in self.window_heat.iter_mut().zip(&self.report.wall_heat) {
            w.add(s.value() * dt);
        }
        let p = &self.p;
        if let Some(vel) = &p.vel {
            for (v, _) in vel.iter().zip(&p.kind).take(p.n_owned).filter(|(_, &k)| k == FLUID) {
                self.window_ke.add(0.5 * self.prm.mass * v.norm_squared() * dt);
            }
        }
        if self.time - self.window_start >= self.prm.steady_window {
            self.close_window();
        }
    }

    /// Reduce the window integrals over all ranks and record their averages.
    fn close_window(&mut self) {
        let mut sums: Vec<ExactSum> = self.window_heat.clone();
        sums.push(self.window_ke);
        self.domain.sum_exact(&mut sums);
        let span = self.time - self.window_start;
        let heat: Vec<f64> =
            sums[..self.window_heat.len()].iter().map(|s| s.value() / span).collect();
        let (nu_hot, nu_cold) = self.nusselt(&heat);
        self.windows.push(WindowAverage {
            time: self.time,
            nu_hot,
            nu_cold,
            kinetic_energy: sums.last().expect("ke").value() / span,
            error_estimate: None,
        });
        self.estimate_error();
        self.window_heat.iter_mut().for_each(|s| s.clear());
        self.window_ke.clear();
        self.window_start = self.time;
    }

    /// Nu = L/(H k_f dT) x heat flow through the hottest (in) and coldest (out) isothermal
    /// walls, with k_f = k (m/dx^d)/rho0 the conductivity of the fluid as simulated. Its
    /// diffusivity is exact (the Laplacian scale), but its heat capacity per volume is that of
    /// its mass per lattice cell, m/dx^d = rho0/(n0 dx^d), and the lattice's kernel sum n0 dx^d
    /// is not 1 (1.0105 for Wendland C2 at h = 1.3 dx, 1.00006 for the quintic spline at
    /// h = dx). So Nu is the dimensionless wall gradient of de Vahl Davis, and exactly 1 for
    /// pure conduction with any kernel.
    fn nusselt(&self, heat: &[f64]) -> (f64, f64) {
        let walls = &self.prm.walls;
        let iso: Vec<usize> =
            (0..walls.len()).filter(|&g| walls[g].temperature.is_some()).collect();
        if iso.len() < 2 || self.prm.delta_t <= 0.0 {
            return (0.0, 0.0);
        }
        let t = |g: usize| walls[g].temperature.expect("isothermal");
        let hot = *iso.iter().max_by(|&&a, &&b| t(a).total_cmp(&t(b))).expect("two walls");
        let cold = *iso.iter().min_by(|&&a, &&b| t(a).total_cmp(&t(b))).expect("two walls");
        let span = |g: usize| {
            if walls[g].side.axis() == 0 {
                self.prm.height
            } else {
                self.prm.width
            }
        };
        let k_fluid = self.prm.k * self.prm.mass / (self.prm.dx.powi(DIM as i32) * self.prm.rho0);
        let scale = |g: usize| self.prm.length / (span(g) * k_fluid * self.prm.delta_t);
        (heat[hot] * scale(hot), -heat[cold] * scale(cold))
    }

    /// The last window's `error_estimate` from the last three windows, where there are three:
    /// Nu of each wall, and the kinetic energy as its square root (the rms speed, held to the
    /// same relative tolerance as a velocity).
    fn estimate_error(&mut self) {
        let n = self.windows.len();
        if n < 3 {
            return;
        }
        let w = &self.windows[n - 3..];
        let of = |f: fn(&WindowAverage) -> f64| steady_error([f(&w[0]), f(&w[1]), f(&w[2])]);
        let estimate = SteadyError {
            nu_hot: of(|w| w.nu_hot),
            nu_cold: of(|w| w.nu_cold),
            kinetic_energy: of(|w| w.kinetic_energy.sqrt()),
        };
        self.windows[n - 1].error_estimate = Some(estimate);
    }

    /// Steady when, over the last three windows, both changes of each wall's Nu and of the rms
    /// speed (the kinetic energy's square root, where the particles move) between consecutive
    /// windows, relative to their size, and the estimated error left in the last window
    /// (`steady_error`) are below the steady tolerance, and hot and cold Nu agree within the
    /// balance tolerance.
    pub fn is_steady(&self) -> bool {
        let w = &self.windows;
        let Some(error) = w.last().and_then(|l| l.error_estimate) else { return false };
        let tol = self.prm.steady_tolerance;
        let small = |f: fn(&WindowAverage) -> f64| {
            (w.len() - 2..w.len()).all(|k| relative_change(f(&w[k]), f(&w[k - 1])) < tol)
        };
        let mut errors = vec![error.nu_hot, error.nu_cold];
        let mut settled = small(|w| w.nu_hot) && small(|w| w.nu_cold);
        if self.prm.flow {
            errors.push(error.kinetic_energy);
            settled &= small(|w| w.kinetic_energy.sqrt());
        }
        let last = w[w.len() - 1];
        let balanced = relative_change(last.nu_hot, last.nu_cold) < self.prm.balance_tolerance;
        settled && errors.iter().all(|&e| e < tol) && balanced
    }

    /// Total thermal energy sum m U over owned fluid (J per unit depth), this rank.
    pub fn local_thermal_energy(&self) -> f64 {
        let p = &self.p;
        let u = p.energy.as_ref().expect("energy field");
        (0..p.n_owned).filter(|&i| p.kind[i] == FLUID).map(|i| self.prm.mass * u[i]).sum()
    }

    /// Total momentum sum m v over owned fluid, this rank (zero when the particles never move).
    pub fn local_momentum(&self) -> crate::math::Vector {
        let p = &self.p;
        let Some(vel) = &p.vel else { return Vector::zeros() };
        (0..p.n_owned).filter(|&i| p.kind[i] == FLUID).map(|i| vel[i] * self.prm.mass).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::SerialDomain;
    use crate::particles::Field;
    use crate::setup::initial_particles;
    use std::cell::Cell;

    /// The steady test's error estimate: the exact tail of a geometric approach (Aitken) plus
    /// the scatter term; zero for windows that agree; unbounded for a drift that does not slow.
    #[test]
    fn the_error_estimate_is_the_tail_of_a_geometric_approach_plus_the_scatter() {
        let (steady, a, r) = (4.5, 0.08, 0.5);
        let x = [0, 1, 2].map(|k| steady + a * f64::powi(r, k));
        let (d1, d2) = (x[1] - x[0], x[2] - x[1]);
        let scatter = (0.25 * (d1 * d1 + d2 * d2)).sqrt();
        let tail = (x[2] - steady).abs();
        let want = (tail + scatter) / x[2];
        assert!(
            (steady_error(x) - want).abs() < 1e-12 * want,
            "{} against {want}",
            steady_error(x)
        );
        assert_eq!(steady_error([steady; 3]), 0.0);
        assert_eq!(steady_error([1.0, 1.5, 2.0]), f64::INFINITY);
    }

    /// Calls of each collective kind.
    #[derive(Debug, Default, Clone, Copy, PartialEq)]
    struct Calls {
        max_all: u64,
        sum_exact: u64,
        sum_count: u64,
        gather_root: u64,
        imbalance: u64,
    }

    /// The serial domain, counting its collectives.
    #[derive(Default)]
    struct Counting {
        inner: SerialDomain,
        calls: Cell<Calls>,
    }

    impl Counting {
        fn count(&self, kind: impl FnOnce(&mut Calls) -> &mut u64) {
            let mut calls = self.calls.get();
            *kind(&mut calls) += 1;
            self.calls.set(calls);
        }
    }

    impl Domain for Counting {
        fn rank(&self) -> usize {
            self.inner.rank()
        }
        fn size(&self) -> usize {
            self.inner.size()
        }
        fn exchange(&mut self, p: &mut Particles, halo: &[Field]) -> anyhow::Result<()> {
            self.inner.exchange(p, halo)
        }
        fn refresh_halo(&mut self, p: &mut Particles, fields: &[Field]) {
            self.inner.refresh_halo(p, fields)
        }
        fn max_all(&self, xs: &mut [f64]) {
            self.count(|c| &mut c.max_all);
            self.inner.max_all(xs)
        }
        fn sum_exact(&self, sums: &mut [ExactSum]) {
            self.count(|c| &mut c.sum_exact);
            self.inner.sum_exact(sums)
        }
        fn sum_count(&self, x: u64) -> u64 {
            self.count(|c| &mut c.sum_count);
            self.inner.sum_count(x)
        }
        fn gather_root(&self, words: &[f64]) -> Vec<f64> {
            self.count(|c| &mut c.gather_root);
            self.inner.gather_root(words)
        }
        fn halo_words(&self) -> u64 {
            self.inner.halo_words()
        }
        fn imbalance(&self, n_owned: usize) -> f64 {
            self.count(|c| &mut c.imbalance);
            self.inner.imbalance(n_owned)
        }
        fn rebalance(&mut self, p: &mut Particles) -> bool {
            self.inner.rebalance(p)
        }
    }

    /// A solver of the shipped case `name` with `sets` on a counting domain.
    fn counted(name: &str, sets: &[&str]) -> Solver<Counting> {
        let path = format!("{}/cases/{name}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(path).expect("shipped case");
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let (_, prm) = crate::params::load(&text, &sets).expect("valid case");
        Solver::new(prm.clone(), initial_particles(&prm), Counting::default()).expect("starts")
    }

    /// The collectives of `steps` steps of `s`, and the windows they closed.
    fn steps(s: &mut Solver<Counting>, steps: u64) -> (Calls, u64) {
        s.domain.inner.calls.take();
        let windows = s.windows.len();
        for _ in 0..steps {
            s.advance_with_stop(0.0).expect("a step");
        }
        (s.domain.inner.calls.get(), (s.windows.len() - windows) as u64)
    }

    /// A heated cavity with shifting, where every flag is live (a particle may escape in the
    /// drift, a state be unphysical, |v| and |a| limit the time step, a stop be requested):
    /// the escape guard's reduction before the exchange (which needs every particle inside),
    /// and one fused reduction at the end of the step, where there were five. Exact sums only
    /// where a steady-state window closes, a load count every `run.rebalance_steps`.
    #[test]
    fn a_moving_step_makes_the_escape_guards_reduction_and_one_fused_one() {
        let mut s = counted(
            "cavity_ra1e5_boussinesq.toml",
            &["resolution.nx=16", "run.rebalance_steps=10"],
        );
        assert!(s.prm.flow && s.prm.thermal && s.prm.shifting > 0.0 && s.p.shift.is_some());
        // Set up: the maxima of the first time step, and the thermal energy at the start.
        let start = Calls { max_all: 1, sum_exact: 1, ..Calls::default() };
        assert_eq!(s.domain.inner.calls.get(), start);
        // Windows of a few steps, so that some close.
        s.prm.steady_window = 4.5 * s.dt;
        let (calls, windows) = steps(&mut s, 25);
        assert!(windows >= 4, "{windows} windows closed");
        let each = Calls { max_all: 2 * 25, sum_exact: windows, imbalance: 3, ..Calls::default() };
        assert_eq!(calls, each);
    }

    /// Where the particles never move (pure conduction) there is no escape guard: one reduction
    /// a step.
    #[test]
    fn a_step_without_flow_makes_one_fused_reduction() {
        let mut s = counted("slab_conduction_jump.toml", &[]);
        assert!(!s.prm.flow);
        s.prm.steady_window = 4.5 * s.dt;
        let (calls, windows) = steps(&mut s, 25);
        assert!(windows >= 4, "{windows} windows closed");
        assert_eq!(calls, Calls { max_all: 25, sum_exact: windows, ..Calls::default() });
    }
}
