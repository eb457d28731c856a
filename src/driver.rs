//! `thermosph run`: set up, decompose into strips, integrate to steady state or the end time,
//! write snapshots and `summary.json`, and print the result next to the benchmark.

use crate::benchmark::{
    centre_line_maxima, lid_driven_errors, near_centre_lines, reference_for, CentreLineMaxima,
    LidDrivenErrors, Reference,
};
use crate::domain::{Domain, MpiDomain};
use crate::guards::GuardStop;
use crate::math::{Vector, DIM};
use crate::output::SnapshotWriter;
use crate::params::Params;
use crate::particles::{Field, Particles, FLUID};
use crate::progress::Progress;
use crate::setup::{initial_particles_where, initial_x, particle_count};
use crate::solver::{Solver, SolverState};
use crate::{restart, stop};
use anyhow::{Context, Result};
use mpi::topology::{Communicator, SimpleCommunicator};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Case title.
    pub title: String,
    /// Steps taken.
    pub steps: u64,
    /// Simulated time (s).
    pub time: f64,
    /// Wall time of the run (s), over every invocation of a restarted run.
    pub wall_seconds: f64,
    /// MPI ranks.
    pub ranks: usize,
    /// All particles (fluid and wall).
    pub particles: u64,
    /// Fluid particles.
    pub fluid_particles: u64,
    /// Steady state reached.
    pub steady: bool,
    /// Rayleigh number.
    pub rayleigh: f64,
    /// Prandtl number.
    pub prandtl: f64,
    /// Nu of the hot wall, averaged over the last steady window.
    pub nu_hot: f64,
    /// Nu of the cold wall.
    pub nu_cold: f64,
    /// Maximum u on x = 1/2 (a/L with heat; in units of the velocity scale without).
    pub u_max: f64,
    /// Its height (L).
    pub y_u_max: f64,
    /// Maximum v on y = 1/2 (as u_max).
    pub v_max: f64,
    /// Its position (L).
    pub x_v_max: f64,
    /// The unit of u_max and v_max in m/s (a/L with heat, the velocity scale without).
    pub velocity_unit: f64,
    /// Fluid particles x steps of this invocation / wall seconds of its time loop.
    pub particle_updates_per_second: f64,
    /// Wall seconds of this invocation's time loop, on rank 0.
    pub loop_seconds: f64,
    /// Wall seconds of the time loop each rank spent inside the decomposition's MPI calls
    /// (`MpiDomain::communication_time`: migration, halo exchange and refresh, reductions), in
    /// rank order (on rank 0): the transfers, and the waiting for ranks that arrive later. The
    /// writing of snapshots and checkpoints is not in it.
    pub communication_seconds: Vec<f64>,
    /// The instruction set the search and the pair terms ran in (`simd::Isa`, on rank 0).
    pub simd: &'static str,
    /// de Vahl Davis's values for this Ra, if tabulated.
    pub reference: Option<Reference>,
    /// Lid-driven cavity (only the top wall moving, no heat) at Re = 100: centre-line errors
    /// against Ghia et al. (1982).
    pub lid_driven: Option<LidDrivenErrors>,
    /// Wall seconds per stage on rank 0 (the physics stages, halo exchange, neighbour search,
    /// integration).
    pub stage_seconds: BTreeMap<String, f64>,
    /// Halo bytes sent per step, all ranks.
    pub halo_bytes_per_step: f64,
    /// Peak resident memory, summed over ranks (bytes; Linux VmHWM, 0 where unknown).
    pub peak_memory_bytes: u64,
    /// The resident pages mapped from files at the end of the run, summed over ranks (bytes;
    /// Linux RssFile, 0 where unknown): the code and data of the program and its libraries,
    /// part of the peak, which do not grow with the particle count and which the ranks of one
    /// node share.
    pub library_memory_bytes: u64,
    /// Share of the machine's CPU time that the hypervisor took (steal) during the time loop,
    /// on rank 0's node (Linux /proc/stat; null where unknown or the loop took less than a
    /// clock tick). Timings with a large share are not those of an idle machine.
    pub cpu_steal_fraction: Option<f64>,
    /// Share of the time loop each rank's main thread was ready to run but waiting for a CPU
    /// that other threads or processes held, in rank order (on rank 0; Linux
    /// /proc/thread-self/schedstat; empty where unknown). With a small share, waiting in MPI
    /// calls is not the guest's scheduler holding a rank off its CPU; what a hypervisor takes
    /// from a virtual CPU does not show here.
    pub run_queue_fraction: Vec<f64>,
    /// Largest load imbalance at a load check, (max/mean - 1) of owned particles.
    pub max_load_imbalance: f64,
    /// Times the strips were re-cut.
    pub rebalances: u64,
    /// With heat: heat through the walls against the fluid's energy gain since step 0 (carried
    /// across restarts).
    pub energy_budget: Option<crate::solver::EnergyBudget>,
    /// Window averages of Nu and kinetic energy.
    pub history: Vec<crate::solver::WindowAverage>,
    /// The restart file this run continued from, if any.
    pub restarted_from: Option<PathBuf>,
    /// What stopped the run before its end (a signal or a STOP file), if anything; the
    /// checkpoint it wrote continues it.
    pub stopped_by: Option<String>,
}

/// Options of `thermosph run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Step limit overriding the case.
    pub max_steps: Option<u64>,
    /// Continue from this snapshot or checkpoint; `latest`: the newest usable one in `out`.
    pub restart: Option<String>,
    /// Write `timing.csv`: each step's wall time and time in the decomposition's MPI calls, on
    /// every rank.
    pub timing: bool,
}

/// Run a case on the ranks of `comm`.
pub fn run(
    comm: SimpleCommunicator,
    prm: Params,
    case_text: String,
    opts: &RunOptions,
) -> Result<Summary> {
    let rank = comm.rank() as usize;
    let size = comm.size() as usize;
    if rank == 0 {
        std::fs::create_dir_all(&opts.out)
            .with_context(|| format!("creating {}", opts.out.display()))?;
    }
    let total = particle_count(&prm) as u64;
    // Before any particle is made: the ranks on this node must fit in its memory.
    let local_ranks = comm.split_shared(0).size() as u64;
    crate::memory::check_fits(&prm, size as u64, local_ranks)?;
    let restart = match opts.restart.as_deref() {
        None => None,
        Some(which) => {
            let empty = initial_particles_where(&prm, |_| false);
            match which {
                "latest" => {
                    let (r, skipped) =
                        restart::latest(&opts.out, &case_text, &empty, total, &comm)?;
                    if rank == 0 {
                        skipped
                            .iter()
                            .for_each(|s| eprintln!("thermosph: not restarting from {s}"));
                    }
                    Some(r)
                }
                file => Some(restart::read(Path::new(file), &case_text, &empty, total, &comm)?),
            }
        }
    };
    let restarted_from = restart.as_ref().map(|r| r.path.clone());
    // Strips balanced for the particles as they are now, whose ranks each hold only their own
    // strip's particles: read from the restart file, or made anew.
    let cuts = match &restart {
        Some(r) => r.cuts.clone(),
        None => MpiDomain::balanced_cuts(initial_x(&prm), size),
    };
    let domain = MpiDomain::new(comm, &cuts, prm.support)?;
    let (lo, hi) = domain.strip();
    let (mine, state) = match restart {
        Some(r) => (r.particles, Some(r.state)),
        None => (initial_particles_where(&prm, |r| r.x >= lo && r.x < hi), None),
    };
    let fluid = domain.sum_count(mine.kind.iter().filter(|&&k| k == FLUID).count() as u64);

    let (mut solver, mut writer, mut next_output) = match state {
        None => {
            let mut solver = Solver::new(prm.clone(), mine, domain)?;
            let mut writer =
                SnapshotWriter::new(&opts.out, total, case_text, &solver.p, Vec::new(), 0.0);
            let (comm, p, state) = to_write(&mut solver);
            writer.snapshot(comm, p, state, prm.output_interval)?;
            (solver, writer, prm.output_interval)
        }
        Some(state) => {
            let solver = Solver::resume(prm.clone(), mine, domain, &state.solver)?;
            let writer = SnapshotWriter::new(
                &opts.out,
                total,
                case_text,
                &solver.p,
                state.snapshots,
                state.wall_seconds,
            );
            if rank == 0 {
                eprintln!(
                    "thermosph: continuing from {} at step {}",
                    restarted_from.as_ref().expect("restarted").display(),
                    solver.step
                );
            }
            (solver, writer, state.next_output)
        }
    };
    let max_steps = opts.max_steps.or(prm.max_steps).unwrap_or(u64::MAX);
    let mut progress = Progress::new(rank == 0, prm.end_time, max_steps);
    let (start, first_step, ticks_start, queued_start) =
        (Instant::now(), solver.step, machine_cpu_ticks(), run_queue_seconds());
    let comm_start = solver.domain.inner.communication_time();
    // With `opts.timing`: each step's wall seconds and seconds in the domain's MPI calls on
    // this rank.
    let mut step_timing: Vec<f64> = Vec::new();
    let mut steady = solver.is_steady();
    let mut stopped_by = None;
    while solver.time < prm.end_time && solver.step < max_steps && !(steady && prm.stop_at_steady) {
        let (step_start, comm_at_step_start) =
            (Instant::now(), solver.domain.inner.communication_time());
        if let Err(e) = solver.advance() {
            // A guard stops every rank at once: the state it tripped on is kept for inspection.
            if e.is::<GuardStop>() {
                let (comm, p, state) = to_write(&mut solver);
                let path = writer.guard_snapshot(comm, p, state, next_output)?;
                return Err(e.context(format!("final snapshot {}", path.display())));
            }
            return Err(e);
        }
        if solver.time >= next_output {
            next_output += prm.output_interval;
            let (comm, p, state) = to_write(&mut solver);
            writer.snapshot(comm, p, state, next_output)?;
        }
        let stop = stop::requested(&solver.domain, &opts.out);
        if stop.is_some() || (prm.checkpoint_steps > 0 && solver.step % prm.checkpoint_steps == 0) {
            let (comm, p, state) = to_write(&mut solver);
            writer.checkpoint(comm, p, state, next_output, prm.keep_checkpoints)?;
        }
        if opts.timing {
            step_timing.extend([
                step_start.elapsed().as_secs_f64(),
                (solver.domain.inner.communication_time() - comm_at_step_start).as_secs_f64(),
            ]);
        }
        if let Some(reason) = stop {
            stopped_by = Some(reason.to_string());
            break;
        }
        steady = solver.is_steady();
        let nu = solver.windows.last().map(|w| 0.5 * (w.nu_hot + w.nu_cold));
        progress.update(solver.step, solver.time, solver.dt, nu);
    }
    let (loop_seconds, queued_end) = (start.elapsed().as_secs_f64(), run_queue_seconds());
    let queued = match (queued_start, queued_end) {
        (Some(a), Some(b)) => (b - a) / loop_seconds.max(1e-9),
        _ => f64::NAN,
    };
    // Each rank's (seconds in MPI calls, share waiting for a CPU), in one gather.
    let per_rank = solver.domain.gather_root(&[
        (solver.domain.inner.communication_time() - comm_start).as_secs_f64(),
        queued,
    ]);
    let communication_seconds: Vec<f64> = per_rank.iter().step_by(2).copied().collect();
    let run_queue_fraction: Vec<f64> = per_rank.iter().skip(1).step_by(2).copied().collect();
    let run_queue_fraction = if run_queue_fraction.iter().all(|q| q.is_finite()) {
        run_queue_fraction
    } else {
        Vec::new()
    };
    if opts.timing {
        let gathered = solver.domain.gather_root(&step_timing);
        if rank == 0 {
            write_timing(&opts.out.join("timing.csv"), first_step, size, &gathered)?;
        }
    }
    let cpu_steal_fraction = match (ticks_start, machine_cpu_ticks()) {
        (Some((s0, t0)), Some((s1, t1))) if t1 > t0 => Some((s1 - s0) as f64 / (t1 - t0) as f64),
        _ => None,
    };
    progress.finish();
    // The final snapshot, itself a restart point (to run on past the end); a stopped run has
    // just written its checkpoint.
    if stopped_by.is_none() {
        let (comm, p, state) = to_write(&mut solver);
        writer.snapshot(comm, p, state, next_output)?;
    }

    // Centre-line maxima from the fluid particles near the centre lines (those the
    // interpolation uses), gathered in global-id order on rank 0; none where the particles
    // never move.
    let p = &solver.p;
    let (maxima, lid_driven) = if p.vel.is_some() {
        let mut words = Vec::new();
        for i in 0..p.n_owned {
            if p.kind[i] == FLUID
                && near_centre_lines(&p.pos[i], prm.width, prm.height, prm.support).contains(&true)
            {
                p.pack(i, &[Field::Gid, Field::Position, Field::Velocity], &mut words);
            }
        }
        let gathered = solver.domain.gather_root(&words);
        if rank == 0 {
            centre_lines(&prm, &gathered)
        } else {
            (CentreLineMaxima::default(), None)
        }
    } else {
        (CentreLineMaxima::default(), None)
    };

    let last = solver.windows.last().copied().unwrap_or_default();
    let mut stage_seconds: BTreeMap<String, f64> = solver
        .pipeline
        .stage_names()
        .into_iter()
        .zip(&solver.pipeline.timers)
        .map(|(n, t)| (n.to_string(), t.as_secs_f64()))
        .collect();
    stage_seconds.insert("halo_exchange".into(), solver.t_exchange.as_secs_f64());
    stage_seconds.insert("neighbour_search".into(), solver.t_neighbours.as_secs_f64());
    stage_seconds.insert("integration".into(), solver.t_integrate.as_secs_f64());
    let halo_words = solver.domain.sum_count(solver.domain.halo_words());
    // de Vahl Davis's unit a/L with heat; the velocity scale (e.g. the lid speed) without; m/s
    // in a scene with neither (a fluid at rest).
    let unit_v = if prm.alpha > 0.0 {
        prm.length / prm.alpha
    } else if prm.velocity_scale > 0.0 {
        1.0 / prm.velocity_scale
    } else {
        1.0
    };
    let summary = Summary {
        title: prm.title.clone(),
        steps: solver.step,
        time: solver.time,
        wall_seconds: writer.wall_seconds(solver.domain.inner.comm()),
        ranks: size,
        particles: total,
        fluid_particles: fluid,
        steady,
        rayleigh: prm.rayleigh,
        prandtl: prm.prandtl,
        nu_hot: last.nu_hot,
        nu_cold: last.nu_cold,
        u_max: maxima.u_max * unit_v,
        y_u_max: maxima.y_u_max / prm.length,
        v_max: maxima.v_max * unit_v,
        x_v_max: maxima.x_v_max / prm.length,
        velocity_unit: 1.0 / unit_v,
        particle_updates_per_second: fluid as f64 * (solver.step - first_step) as f64
            / loop_seconds.max(1e-9),
        loop_seconds,
        communication_seconds,
        simd: crate::simd::isa().name(),
        reference: reference_for(prm.rayleigh, prm.prandtl),
        lid_driven,
        stage_seconds,
        halo_bytes_per_step: 8.0 * halo_words as f64 / (solver.step - first_step).max(1) as f64,
        peak_memory_bytes: solver.domain.sum_count(status_bytes("VmHWM")),
        library_memory_bytes: solver.domain.sum_count(status_bytes("RssFile")),
        cpu_steal_fraction,
        run_queue_fraction,
        max_load_imbalance: solver.max_imbalance,
        rebalances: solver.rebalances,
        energy_budget: solver.energy_budget(),
        history: solver.windows.clone(),
        restarted_from,
        stopped_by,
    };
    if rank == 0 {
        write_json(&opts.out.join("summary.json"), &summary)?;
    }
    Ok(summary)
}

/// What a snapshot or checkpoint writes (the communicator, the particles, the solver's state),
/// with the neighbour lists freed first (`Solver::release_neighbour_lists`), so that every write
/// takes the place they held rather than adding to the run's peak.
fn to_write(solver: &mut Solver<MpiDomain>) -> (&SimpleCommunicator, &Particles, SolverState) {
    solver.release_neighbour_lists();
    (solver.domain.inner.comm(), &solver.p, solver.state())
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

/// A memory size of this process from /proc/self/status (`VmHWM`, the peak resident set;
/// `RssFile`, the resident pages mapped from files), in bytes; 0 where unknown.
fn status_bytes(key: &str) -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(':'))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

/// The machine's cumulative CPU time from the first line of /proc/stat, in clock ticks: (stolen
/// by the hypervisor, all states); None where unknown.
fn machine_cpu_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let ticks: Vec<u64> = stat
        .lines()
        .next()?
        .strip_prefix("cpu ")?
        .split_whitespace()
        .map(|t| t.parse().ok())
        .collect::<Option<_>>()?;
    Some((*ticks.get(7)?, ticks.iter().sum()))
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

/// The seconds this thread has waited, ready to run, for a CPU (the second field of Linux
/// /proc/thread-self/schedstat, in ns); None where unknown.
fn run_queue_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(stat.split_whitespace().nth(1)?.parse::<u64>().ok()? as f64 * 1e-9)
}

fn write_json(path: &Path, s: &Summary) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(s)?)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// The share of the step's wall time in each stage (rank 0), largest first.
fn stage_shares(s: &Summary) -> String {
    let total: f64 = s.stage_seconds.values().sum();
    let mut v: Vec<(&String, &f64)> = s.stage_seconds.iter().collect();
    v.sort_by(|a, b| b.1.total_cmp(a.1));
    let parts: Vec<String> =
        v.iter().map(|(n, t)| format!("{n} {:.1}%", 100.0 * **t / total.max(1e-300))).collect();
    format!("time by stage: {}\n", parts.join(", "))
}

/// The result next to the benchmark, for the terminal.
pub fn report(s: &Summary) -> String {
    let mut out = format!(
        "steps {}  time {:.6e} s  wall {:.1} s  ranks {}  particles {}  steady {}\n",
        s.steps, s.time, s.wall_seconds, s.ranks, s.particles, s.steady
    );
    out += &stage_shares(s);
    if s.ranks > 1 {
        let shares: Vec<String> = s
            .communication_seconds
            .iter()
            .enumerate()
            .map(|(r, c)| format!("rank {r} {:.1}%", 100.0 * c / s.loop_seconds.max(1e-9)))
            .collect();
        out += &format!(
            "time loop in the decomposition's MPI calls (transfers and waiting): {}\n",
            shares.join(", ")
        );
        if !s.run_queue_fraction.is_empty() {
            let queued: Vec<String> = s
                .run_queue_fraction
                .iter()
                .enumerate()
                .map(|(r, q)| format!("rank {r} {:.1}%", 100.0 * q))
                .collect();
            out += &format!(
                "time loop waiting for a CPU held by other threads or processes: {}\n",
                queued.join(", ")
            );
        }
    }
    if let Some(why) = &s.stopped_by {
        out += &format!("stopped by {why} after step {}: a checkpoint was written; continue with --restart latest\n", s.steps);
    }
    if let Some(l) = s.lid_driven {
        out += &format!("lid-driven cavity Re = {:.1}: RMS centre-line error against Ghia et al. 1982: u {:.4}, v {:.4} (lid speed units)\n", l.reynolds, l.l2_u, l.l2_v);
    }
    if s.rayleigh == 0.0 {
        out += &format!(
            "u_max {:.4} at y {:.4}, v_max {:.4} at x {:.4} (in units of {:.4e} m/s)\n",
            s.u_max, s.y_u_max, s.v_max, s.x_v_max, s.velocity_unit
        );
        out += &format!("particle updates per second: {:.3e}\n", s.particle_updates_per_second);
        return out;
    }
    out += &format!("Ra = {:.4e}  Pr = {:.4}\n", s.rayleigh, s.prandtl);
    out += "               thermosph   de Vahl Davis   error\n";
    let row = |name: &str, got: f64, want: Option<f64>| match want {
        Some(w) => {
            format!("{name:<14} {got:>9.4}   {w:>13.4}   {:>+6.2}%\n", 100.0 * (got / w - 1.0))
        }
        None => format!("{name:<14} {got:>9.4}\n"),
    };
    let r = s.reference;
    out += &row("Nu (hot wall)", s.nu_hot, r.map(|r| r.nu));
    out += &row("Nu (cold wall)", s.nu_cold, r.map(|r| r.nu));
    out += &row("u_max", s.u_max, r.map(|r| r.u_max));
    out += &row("  at y", s.y_u_max, r.map(|r| r.y_u_max));
    out += &row("v_max", s.v_max, r.map(|r| r.v_max));
    out += &row("  at x", s.x_v_max, r.map(|r| r.x_v_max));
    out += &format!("particle updates per second: {:.3e}\n", s.particle_updates_per_second);
    out
}
