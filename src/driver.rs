//! `thermosph run`: set up, decompose into strips, integrate to steady state or the end time,
//! write snapshots and `summary.json`, and print the result next to the benchmark.

use crate::benchmark::{
    centre_line_maxima, lid_driven_errors, near_centre_lines, reference_for, CentreLineMaxima,
    LidDrivenErrors,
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
use crate::summary::{write_json, Summary};
use crate::{procfs, restart, stop};
use anyhow::{Context, Result};
use mpi::topology::{Communicator, SimpleCommunicator};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
        (Instant::now(), solver.step, procfs::machine_cpu_ticks(), procfs::run_queue_seconds());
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
    let (loop_seconds, queued_end) = (start.elapsed().as_secs_f64(), procfs::run_queue_seconds());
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
    let cpu_steal_fraction = match (ticks_start, procfs::machine_cpu_ticks()) {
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
        peak_memory_bytes: solver.domain.sum_count(procfs::status_bytes("VmHWM")),
        library_memory_bytes: solver.domain.sum_count(procfs::status_bytes("RssFile")),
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
