//! `thermosph run`: set up, decompose into strips, integrate to steady state or the end time,
//! write snapshots and `summary.json`, and print the result next to the benchmark.

use crate::benchmark::{
    centre_line_maxima, lid_driven_errors, near_centre_lines, reference_for, CentreLineMaxima,
    LidDrivenErrors,
};
use crate::domain::{Domain, MpiDomain, Ranks};
use crate::guards::GuardStop;
use crate::math::{Vector, DIM};
use crate::output::SnapshotWriter;
use crate::params::Params;
use crate::particles::{Field, Particles, FLUID};
use crate::progress::Progress;
use crate::setup::{initial_particles_where, initial_x, particle_count};
use crate::solver::Solver;
use crate::summary::{write_json, Summary};
use crate::{init_from, procfs, restart, stop};
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Centre-line samples in each steady-test window: at each fifth of it, the fifth as it closes.
const SAMPLES_PER_WINDOW: usize = 5;

/// Options of `thermosph run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Step limit overriding the case.
    pub max_steps: Option<u64>,
    /// Continue from this snapshot or checkpoint; `latest`: the newest usable one in `out`.
    pub restart: Option<String>,
    /// Start the fluid from this snapshot's temperature and velocity, mapped onto the case's
    /// particles (`init_from`); the run itself starts at time 0. Excludes `restart`.
    pub init_from: Option<PathBuf>,
    /// Write `timing.csv`: each step's wall time and time in the decomposition's MPI calls, on
    /// every rank.
    pub timing: bool,
}

/// Run a case on `ranks`.
pub fn run(ranks: Ranks, prm: Params, case_text: String, opts: &RunOptions) -> Result<Summary> {
    if ranks.rank() == 0 {
        std::fs::create_dir_all(&opts.out)
            .with_context(|| format!("creating {}", opts.out.display()))?;
    }
    let total = particle_count(&prm) as u64;
    // Before any particle is made: the ranks on this node must fit in its memory.
    crate::memory::check_fits(&prm, ranks.size() as u64, ranks.on_this_node() as u64)?;
    if let (Some(r), Some(i)) = (&opts.restart, &opts.init_from) {
        anyhow::bail!(
            "--restart {r} and --init-from {} exclude each other: a restart continues a run, \
             --init-from starts a new one",
            i.display()
        );
    }
    let restart = read_restart(&ranks, &prm, &case_text, opts, total)?;
    let init =
        opts.init_from.as_deref().map(|path| init_from::read(path, &prm, &ranks)).transpose()?;
    let mut run = Run::start(ranks, &prm, case_text, opts, (restart, init), total)?;
    let looped = run.integrate()?;
    run.finish(looped)
}

/// The restart file `opts.restart` names, read and checked (collective); none without one.
fn read_restart(
    ranks: &Ranks,
    prm: &Params,
    case_text: &str,
    opts: &RunOptions,
    total: u64,
) -> Result<Option<restart::Restart>> {
    let Some(which) = opts.restart.as_deref() else { return Ok(None) };
    let empty = initial_particles_where(prm, |_| false);
    if which != "latest" {
        return restart::read(Path::new(which), case_text, &empty, total, ranks).map(Some);
    }
    let (r, skipped) = restart::latest(&opts.out, case_text, &empty, total, ranks)?;
    if ranks.rank() == 0 {
        skipped.iter().for_each(|s| eprintln!("thermosph: not restarting from {s}"));
    }
    Ok(Some(r))
}

/// A run under way on this rank.
struct Run<'a> {
    prm: &'a Params,
    opts: &'a RunOptions,
    solver: Solver<MpiDomain>,
    writer: SnapshotWriter,
    /// Simulated time of the next snapshot (s).
    next_output: f64,
    /// Particles, and fluid particles, over all ranks.
    total: u64,
    fluid: u64,
    restarted_from: Option<PathBuf>,
    initialized_from: Option<PathBuf>,
}

/// What the time loop leaves for the summary.
struct Looped {
    first_step: u64,
    steady: bool,
    stopped_by: Option<String>,
    loop_seconds: f64,
    communication_seconds: Vec<f64>,
    run_queue_fraction: Vec<f64>,
    cpu_steal_fraction: Option<f64>,
}

impl<'a> Run<'a> {
    /// The domain with strips balanced for the particles as they are now, whose ranks each
    /// hold only their own strip's particles (read from `restart`, or made anew, their fluid's
    /// temperature and velocity mapped from `init` when given), and the solver on it; a new run
    /// writes its first snapshot.
    fn start(
        ranks: Ranks,
        prm: &'a Params,
        case_text: String,
        opts: &'a RunOptions,
        (restart, init): (Option<restart::Restart>, Option<init_from::Source>),
        total: u64,
    ) -> Result<Self> {
        let restarted_from = restart.as_ref().map(|r| r.path.clone());
        let cuts = match &restart {
            Some(r) => r.cuts.clone(),
            None => MpiDomain::balanced_cuts(initial_x(prm), ranks.size()),
        };
        let domain = MpiDomain::new(ranks, &cuts, prm.support)?;
        let (lo, hi) = domain.strip();
        let (mut mine, state) = match restart {
            Some(r) => (r.particles, Some(r.state)),
            None => (initial_particles_where(prm, |r| r.x >= lo && r.x < hi), None),
        };
        let fluid = domain.sum_count(mine.kind.iter().filter(|&&k| k == FLUID).count() as u64);
        let initialized_from = init.map(|src| initialize(&src, prm, &domain, &mut mine, fluid));
        let new_writer = |p: &Particles, snapshots, wall_before| {
            SnapshotWriter::new(&opts.out, total, case_text, p, snapshots, wall_before)
        };
        let (solver, writer, next_output) = match state {
            None => {
                let solver = Solver::new(prm.clone(), mine, domain)?;
                let writer = new_writer(&solver.p, Vec::new(), 0.0);
                (solver, writer, prm.output_interval)
            }
            Some(state) => {
                let solver = Solver::resume(prm.clone(), mine, domain, &state.solver)?;
                let writer = new_writer(&solver.p, state.snapshots, state.wall_seconds);
                (solver, writer, state.next_output)
            }
        };
        let mut run = Self {
            prm,
            opts,
            solver,
            writer,
            next_output,
            total,
            fluid,
            restarted_from,
            initialized_from,
        };
        match &run.restarted_from {
            None => run.snapshot()?,
            Some(from) if run.rank0() => eprintln!(
                "thermosph: continuing from {} at step {}",
                from.display(),
                run.solver.step
            ),
            Some(_) => {}
        }
        Ok(run)
    }

    /// Whether this is rank 0, which reports and writes the run's own files.
    fn rank0(&self) -> bool {
        self.solver.domain.rank() == 0
    }

    /// Write a snapshot (collective), with the neighbour lists freed first
    /// (`Solver::release_neighbour_lists`), so that every write takes the place they held rather
    /// than adding to the run's peak; so are `checkpoint` and the guard's snapshot.
    fn snapshot(&mut self) -> Result<()> {
        self.solver.release_neighbour_lists();
        let (s, state) = (&self.solver, self.solver.state());
        self.writer.snapshot(s.domain.inner.ranks(), &s.p, state, self.next_output)?;
        Ok(())
    }

    /// Write a checkpoint (collective) and keep only the newest `run.keep_checkpoints`.
    fn checkpoint(&mut self) -> Result<()> {
        self.solver.release_neighbour_lists();
        let (s, state) = (&self.solver, self.solver.state());
        let keep = self.prm.keep_checkpoints;
        self.writer.checkpoint(s.domain.inner.ranks(), &s.p, state, self.next_output, keep)?;
        Ok(())
    }

    /// The error `e` of a step; a guard's (which stops every rank at once) after the final
    /// snapshot of the state it tripped on, kept for inspection.
    fn failed(&mut self, e: anyhow::Error) -> anyhow::Error {
        if !e.is::<GuardStop>() {
            return e;
        }
        self.solver.release_neighbour_lists();
        let (s, state) = (&self.solver, self.solver.state());
        match self.writer.guard_snapshot(s.domain.inner.ranks(), &s.p, state, self.next_output) {
            Ok(path) => e.context(format!("final snapshot {}", path.display())),
            Err(write) => write,
        }
    }

    /// One step, with its snapshot and checkpoint when due; the reason when the ranks agreed to
    /// stop after it (`stop`).
    fn step(&mut self) -> Result<Option<&'static str>> {
        let request = stop::Request::observe(self.rank0(), &self.opts.out);
        let windows_before = self.solver.windows.len();
        let agreed = match self.solver.advance_with_stop(request.code()) {
            Ok(agreed) => agreed,
            Err(e) => return Err(self.failed(e)),
        };
        self.sample_velocities(windows_before);
        if self.solver.time >= self.next_output {
            self.next_output += self.prm.output_interval;
            self.snapshot()?;
        }
        let stop = request.agreed(agreed);
        let every = self.prm.checkpoint_steps;
        if stop.is_some() || (every > 0 && self.solver.step.is_multiple_of(every)) {
            self.checkpoint()?;
        }
        Ok(stop)
    }

    /// Step to steady state, the end time, the step limit or a stop request, and measure it.
    fn integrate(&mut self) -> Result<Looped> {
        let (prm, opts) = (self.prm, self.opts);
        let max_steps = opts.max_steps.or(prm.max_steps).unwrap_or(u64::MAX);
        let mut progress = Progress::new(self.rank0(), prm.end_time, max_steps);
        let (start, first_step, ticks_start, queued_start) = (
            Instant::now(),
            self.solver.step,
            procfs::machine_cpu_ticks(),
            procfs::run_queue_seconds(),
        );
        let comm_start = self.solver.domain.inner.communication_time();
        // With `opts.timing`: each step's wall seconds and seconds in the domain's MPI calls on
        // this rank.
        let mut step_timing: Vec<f64> = Vec::new();
        let mut steady = self.solver.is_steady();
        let mut stopped_by = None;
        while self.solver.time < prm.end_time
            && self.solver.step < max_steps
            && !(steady && prm.stop_at_steady)
        {
            let (step_start, comm_at_step_start) =
                (Instant::now(), self.solver.domain.inner.communication_time());
            let stop = self.step()?;
            if opts.timing {
                step_timing.extend([
                    step_start.elapsed().as_secs_f64(),
                    (self.solver.domain.inner.communication_time() - comm_at_step_start)
                        .as_secs_f64(),
                ]);
            }
            if let Some(reason) = stop {
                stopped_by = Some(reason.to_string());
                break;
            }
            steady = self.solver.is_steady();
            let nu = self.solver.windows.last().map(|w| 0.5 * (w.nu_hot + w.nu_cold));
            progress.update(self.solver.step, self.solver.time, self.solver.dt, nu);
        }
        let loop_seconds = start.elapsed().as_secs_f64();
        let queued = match (queued_start, procfs::run_queue_seconds()) {
            (Some(a), Some(b)) => (b - a) / loop_seconds.max(1e-9),
            _ => f64::NAN,
        };
        let seconds = self.solver.domain.inner.communication_time() - comm_start;
        let (communication_seconds, run_queue_fraction) =
            self.per_rank(seconds.as_secs_f64(), queued);
        if opts.timing {
            let gathered = self.solver.domain.gather_root(&step_timing);
            if self.rank0() {
                let size = self.solver.domain.size();
                write_timing(&opts.out.join("timing.csv"), first_step, size, &gathered)?;
            }
        }
        let cpu_steal_fraction = match (ticks_start, procfs::machine_cpu_ticks()) {
            (Some((s0, t0)), Some((s1, t1))) if t1 > t0 => {
                Some((s1 - s0) as f64 / (t1 - t0) as f64)
            }
            _ => None,
        };
        progress.finish();
        Ok(Looped {
            first_step,
            steady,
            stopped_by,
            loop_seconds,
            communication_seconds,
            run_queue_fraction,
            cpu_steal_fraction,
        })
    }

    /// Each rank's seconds in MPI calls and share of the loop waiting for a CPU, in one gather
    /// to rank 0; the shares are empty unless every rank could measure its own.
    fn per_rank(&self, communication: f64, queued: f64) -> (Vec<f64>, Vec<f64>) {
        let per_rank = self.solver.domain.gather_root(&[communication, queued]);
        let communication_seconds: Vec<f64> = per_rank.iter().step_by(2).copied().collect();
        let run_queue_fraction: Vec<f64> = per_rank.iter().skip(1).step_by(2).copied().collect();
        if run_queue_fraction.iter().all(|q| q.is_finite()) {
            (communication_seconds, run_queue_fraction)
        } else {
            (communication_seconds, Vec::new())
        }
    }

    /// The final snapshot, itself a restart point (to run on past the end; a stopped run has
    /// just written its checkpoint), and `summary.json`.
    fn finish(mut self, looped: Looped) -> Result<Summary> {
        if looped.stopped_by.is_none() {
            self.snapshot()?;
        }
        let summary = self.summary(looped)?;
        if self.rank0() {
            write_json(&self.opts.out.join("summary.json"), &summary)?;
        }
        Ok(summary)
    }

    /// Where the particles move, sample the centre-line maxima (collective) at each
    /// `SAMPLES_PER_WINDOW`th of the steady test's window, the last as the window closes (after a
    /// step that closed one when there were `windows_before`); a closed window's samples become
    /// the last window's. Sampling only reads the particles: the steps are the same.
    fn sample_velocities(&mut self, windows_before: usize) {
        let s = &self.solver;
        if s.p.vel.is_none() {
            return;
        }
        let closed = s.windows.len() > windows_before;
        let taken = s.velocity_samples.open.len();
        let next = (taken + 1) as f64 * self.prm.steady_window / SAMPLES_PER_WINDOW as f64;
        if !closed && (taken + 1 >= SAMPLES_PER_WINDOW || s.time - s.window_start() < next) {
            return;
        }
        let (m, _) = self.centre_line_results();
        // Rank 0's sample on every rank, so that the state each rank writes into a snapshot is
        // the same (a maximum with -inf from the others).
        let mut sample = [m.u_max, m.y_u_max, m.v_max, m.x_v_max];
        if !self.rank0() {
            sample = [f64::NEG_INFINITY; 4];
        }
        self.solver.domain.max_all(&mut sample);
        let samples = &mut self.solver.velocity_samples;
        samples.open.push(sample);
        if closed {
            samples.last = std::mem::take(&mut samples.open);
        }
    }

    /// The centre-line maxima the summary reports, with the standard deviation of u_max and
    /// v_max and the number of samples: the mean over the last completed window's samples, or
    /// the final state's `maxima` (no scatter, 0 samples) before a window has closed.
    fn reported_maxima(
        &self,
        maxima: CentreLineMaxima,
    ) -> (CentreLineMaxima, Option<[f64; 2]>, usize) {
        let samples = &self.solver.velocity_samples.last;
        if samples.is_empty() {
            return (maxima, None, 0);
        }
        let n = samples.len() as f64;
        let mean = |k: usize| samples.iter().map(|s| s[k]).sum::<f64>() / n;
        let sd = |k: usize| {
            let m = mean(k);
            (samples.iter().map(|s| (s[k] - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt()
        };
        let m =
            CentreLineMaxima { u_max: mean(0), y_u_max: mean(1), v_max: mean(2), x_v_max: mean(3) };
        (m, Some([sd(0), sd(2)]), samples.len())
    }

    /// Centre-line maxima from the fluid particles near the centre lines (those the
    /// interpolation uses), gathered in global-id order on rank 0; none where the particles
    /// never move.
    fn centre_line_results(&self) -> (CentreLineMaxima, Option<LidDrivenErrors>) {
        let (prm, p) = (self.prm, &self.solver.p);
        if p.vel.is_none() {
            return (CentreLineMaxima::default(), None);
        }
        let mut words = Vec::new();
        for i in 0..p.n_owned {
            if p.kind[i] == FLUID
                && near_centre_lines(&p.pos[i], prm.width, prm.height, prm.support).contains(&true)
            {
                p.pack(i, &[Field::Gid, Field::Position, Field::Velocity], &mut words);
            }
        }
        let gathered = self.solver.domain.gather_root(&words);
        if self.rank0() {
            centre_lines(prm, &gathered)
        } else {
            (CentreLineMaxima::default(), None)
        }
    }

    /// Every stage's wall seconds, and the exchange's, the search's and the integration's.
    fn stage_seconds(&self) -> BTreeMap<String, f64> {
        let s = &self.solver;
        let mut stages: BTreeMap<String, f64> = s
            .pipeline
            .stage_names()
            .into_iter()
            .zip(&s.pipeline.timers)
            .map(|(n, t)| (n.to_string(), t.as_secs_f64()))
            .collect();
        stages.insert("halo_exchange".into(), s.t_exchange.as_secs_f64());
        stages.insert("neighbour_search".into(), s.t_neighbours.as_secs_f64());
        stages.insert("integration".into(), s.t_integrate.as_secs_f64());
        stages
    }

    /// What `summary.json` holds (collective: the centre lines, the halo traffic, the wall time,
    /// the memory and the energy budget are reduced over the ranks).
    fn summary(&self, looped: Looped) -> Result<Summary> {
        let (prm, solver) = (self.prm, &self.solver);
        let (final_maxima, lid_driven) = self.centre_line_results();
        let (maxima, scatter, velocity_samples) = self.reported_maxima(final_maxima);
        let last = solver.windows.last().copied().unwrap_or_default();
        let halo_words = solver.domain.sum_count(solver.domain.halo_words());
        let steps = (solver.step - looped.first_step) as f64;
        let unit_v = velocity_unit(prm);
        Ok(Summary {
            title: prm.title.clone(),
            steps: solver.step,
            time: solver.time,
            wall_seconds: self.writer.wall_seconds(solver.domain.inner.ranks()),
            ranks: solver.domain.size(),
            particles: self.total,
            fluid_particles: self.fluid,
            steady: looped.steady,
            rayleigh: prm.rayleigh,
            prandtl: prm.prandtl,
            nu_hot: last.nu_hot,
            nu_cold: last.nu_cold,
            u_max: maxima.u_max * unit_v,
            y_u_max: maxima.y_u_max / prm.length,
            v_max: maxima.v_max * unit_v,
            x_v_max: maxima.x_v_max / prm.length,
            u_max_scatter: scatter.map(|s| s[0] * unit_v),
            v_max_scatter: scatter.map(|s| s[1] * unit_v),
            velocity_samples,
            steady_error_estimate: last.error_estimate,
            velocity_unit: 1.0 / unit_v,
            particle_updates_per_second: self.fluid as f64 * steps / looped.loop_seconds.max(1e-9),
            loop_seconds: looped.loop_seconds,
            communication_seconds: looped.communication_seconds,
            simd: crate::simd::isa().name(),
            reference: reference_for(prm.rayleigh, prm.prandtl),
            lid_driven,
            stage_seconds: self.stage_seconds(),
            halo_bytes_per_step: 8.0 * halo_words as f64 / steps.max(1.0),
            peak_memory_bytes: solver.domain.sum_count(procfs::status_bytes("VmHWM")),
            library_memory_bytes: solver.domain.sum_count(procfs::status_bytes("RssFile")),
            cpu_steal_fraction: looped.cpu_steal_fraction,
            run_queue_fraction: looped.run_queue_fraction,
            max_load_imbalance: solver.max_imbalance,
            rebalances: solver.rebalances,
            neighbour_rebuilds: solver.neighbour_rebuilds,
            energy_budget: solver.energy_budget(),
            history: solver.windows.clone(),
            restarted_from: self.restarted_from.clone(),
            initialized_from: self.initialized_from.clone(),
            stopped_by: looped.stopped_by,
        })
    }
}

/// Map the temperature and velocity of `src` onto the owned fluid particles of `mine`
/// (collective: the count of those that took the nearest snapshot particle is summed), report
/// it on rank 0, and return the snapshot's path.
fn initialize(
    src: &init_from::Source,
    prm: &Params,
    domain: &MpiDomain,
    mine: &mut Particles,
    fluid: u64,
) -> PathBuf {
    let nearest = domain.sum_count(init_from::apply(src, prm, mine));
    if domain.rank() == 0 {
        eprintln!(
            "thermosph: initialized from {} (step {}, {} fluid particles at dx {:.4e} m): \
             temperature and velocity of {fluid} fluid particles, {nearest} from the nearest",
            src.path.display(),
            src.step,
            src.fluid(),
            src.dx,
        );
    }
    src.path.clone()
}

/// The unit of the summary's speeds (reported in 1/unit): de Vahl Davis's a/L with heat; the
/// velocity scale (e.g. the lid speed) without; m/s in a scene with neither (a fluid at rest).
fn velocity_unit(prm: &Params) -> f64 {
    if prm.alpha > 0.0 {
        prm.length / prm.alpha
    } else if prm.velocity_scale > 0.0 {
        1.0 / prm.velocity_scale
    } else {
        1.0
    }
}

/// Centre-line maxima, and the lid-driven comparison when the scene is one, from gathered
/// (gid, position, velocity) records.
fn centre_lines(prm: &Params, gathered: &[f64]) -> (CentreLineMaxima, Option<LidDrivenErrors>) {
    let w = 1 + 2 * DIM;
    let mut recs: Vec<&[f64]> = gathered.chunks_exact(w).collect();
    recs.sort_by_key(|r| r[0].to_bits());
    let pos: Vec<Vector> = recs.iter().map(|r| Vector::from_column_slice(&r[1..1 + DIM])).collect();
    let vel: Vec<Vector> =
        recs.iter().map(|r| Vector::from_column_slice(&r[1 + DIM..1 + 2 * DIM])).collect();
    let moving: Vec<_> = prm.walls.iter().filter(|w| w.velocity.norm() > 0.0).collect();
    let lid = match moving.as_slice() {
        [top]
            if top.side == crate::params::Side::Top
                && top.velocity.x > 0.0
                && !prm.thermal
                && prm.width == prm.height
                && prm.nu > 0.0 =>
        {
            Some(top.velocity.x)
        }
        _ => None,
    };
    crate::with_kernel!(prm.kernel, prm.h, k => (
        centre_line_maxima(&k, &pos, &vel, prm.width, prm.height, 400),
        lid.and_then(|u| lid_driven_errors(&k, &pos, &vel, prm.width, u, u * prm.width / prm.nu)),
    ))
}

/// `timing.csv` from every rank's (step seconds, communication seconds) per step, gathered in
/// rank order: a row a step, numbered from `first_step + 1`, with the two columns of each rank.
fn write_timing(path: &Path, first_step: u64, ranks: usize, gathered: &[f64]) -> Result<()> {
    let steps = gathered.len() / (2 * ranks);
    assert_eq!(gathered.len(), 2 * ranks * steps, "every rank times the same steps");
    let mut csv = String::from("step");
    (0..ranks).for_each(|r| csv += &format!(",seconds_rank{r},communication_rank{r}"));
    csv += "\n";
    for k in 0..steps {
        csv += &(first_step + 1 + k as u64).to_string();
        (0..ranks).for_each(|r| {
            csv += &format!(
                ",{:.9},{:.9}",
                gathered[2 * (r * steps + k)],
                gathered[2 * (r * steps + k) + 1]
            )
        });
        csv += "\n";
    }
    std::fs::write(path, csv).with_context(|| format!("writing {}", path.display()))
}
