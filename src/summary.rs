//! `summary.json` and the terminal report: what a run found (Nu, velocity maxima, the errors
//! against the benchmark, the energy budget) and what it cost (steps, wall time, stages,
//! communication, memory).

use crate::benchmark::{LidDrivenErrors, Reference};
use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
    /// Maximum u on x = 1/2 (a/L with heat; in units of the velocity scale without): the mean
    /// over the samples of the last steady-test window (`velocity_samples`), or the final
    /// state's before a window has closed.
    pub u_max: f64,
    /// Its height (L), averaged as u_max.
    pub y_u_max: f64,
    /// Maximum v on y = 1/2 (as u_max).
    pub v_max: f64,
    /// Its position (L), averaged as u_max.
    pub x_v_max: f64,
    /// Standard deviation of u_max over the samples (as u_max); null for the final state's.
    pub u_max_scatter: Option<f64>,
    /// Standard deviation of v_max over the samples; null for the final state's.
    pub v_max_scatter: Option<f64>,
    /// Samples behind u_max and v_max, taken at each fifth of the last steady-test window (0:
    /// the final state alone).
    pub velocity_samples: usize,
    /// The estimated relative error left in the last window's Nu and rms speed against their
    /// steady values (`solver::steady_error`); null before three windows have closed.
    pub steady_error_estimate: Option<crate::solver::SteadyError>,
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
    /// Builds of the neighbour lists, with the halo and the migration between ranks (every
    /// step without a skin; with one, when a particle moved half of it, and at the first step,
    /// a restart, a write, a load check and a re-cut).
    pub neighbour_rebuilds: u64,
    /// With heat: heat through the walls against the fluid's energy gain since step 0 (carried
    /// across restarts).
    pub energy_budget: Option<crate::solver::EnergyBudget>,
    /// Window averages of Nu and kinetic energy, from the third on with their error estimates.
    pub history: Vec<crate::solver::WindowAverage>,
    /// The restart file this run continued from, if any.
    pub restarted_from: Option<PathBuf>,
    /// The snapshot whose temperature and velocity the fluid started from (`--init-from`), if
    /// any.
    pub initialized_from: Option<PathBuf>,
    /// What stopped the run before its end (a signal or a STOP file), if anything; the
    /// checkpoint it wrote continues it.
    pub stopped_by: Option<String>,
}

/// Write `s` to `path` through a temporary file, so that a reader never sees half of it and an
/// earlier summary stays whole until the new one is complete.
pub fn write_json(path: &Path, s: &Summary) -> Result<()> {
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
