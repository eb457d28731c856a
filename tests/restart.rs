//! Checkpoint and restart: a run continued from a checkpoint equals the uninterrupted run
//! bitwise, on another rank count and after a restart of a restart; bad restart files are
//! rejected; a stop request writes a checkpoint; a killed run loses no earlier output.

mod common;
use common::*;
use std::path::{Path, PathBuf};

const NX: &str = "resolution.nx=30";

/// `thermosph run` of the Ra = 1e5 cavity at 30 x 30, checkpointing every 200 steps.
fn cavity_args(out: &Path, steps: u64, restart: Option<&str>, extra: &[&str]) -> Vec<String> {
    let mut a = vec![
        "run".into(),
        case("cavity_ra1e5_boussinesq.toml"),
        "--out".into(),
        out.to_str().unwrap().into(),
        "--max-steps".into(),
        steps.to_string(),
    ];
    for s in [NX, "run.checkpoint_steps=200"].iter().chain(extra) {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    if let Some(r) = restart {
        a.extend(["--restart".to_string(), r.to_string()]);
    }
    a
}

fn run_cavity(n: usize, out: &Path, steps: u64, restart: Option<&str>) -> String {
    let a = cavity_args(out, steps, restart, &[]);
    mpirun_ok(n, &a.iter().map(String::as_str).collect::<Vec<_>>())
}

fn checkpoint(dir: &Path, step: u64) -> PathBuf {
    dir.join(format!("checkpoint_{step:010}.h5"))
}

/// The uninterrupted run on 2 ranks against: a restart at step 200 on 3 ranks to step 400,
/// that one's checkpoint continued on 4 ranks to 800, and a restart at 200 on 1 rank to 800.
/// Checkpoints rotate: only the newest three are kept.
#[test]
fn a_restart_continues_bitwise_on_any_rank_count() {
    let full = tmp("full");
    run_cavity(2, &full, 800, None);
    let kept: Vec<String> = h5_files(&full, "checkpoint_")
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into())
        .collect();
    assert_eq!(
        kept,
        ["checkpoint_0000000400.h5", "checkpoint_0000000600.h5", "checkpoint_0000000800.h5"]
    );
    // A fresh run to step 200 provides the checkpoint that rotated away.
    let head = tmp("head");
    run_cavity(2, &head, 200, None);

    let second = tmp("second");
    let msg = run_cavity(3, &second, 400, Some(checkpoint(&head, 200).to_str().unwrap()));
    assert!(msg.contains("continuing from") && msg.contains("at step 200"), "{msg}");
    assert_eq!(summary(&second)["steps"], 400);
    // The wall time carries over: a continuation that has no step left to do reports the
    // wall time its checkpoint recorded plus its own setup and snapshot. (Against the first
    // part's final wall time, which also holds its last snapshot and summary, the comparison
    // would depend on how fast those were.)
    let idle = tmp("idle");
    run_cavity(2, &idle, 200, Some(checkpoint(&head, 200).to_str().unwrap()));
    let wall = |d: &Path| summary(d)["wall_seconds"].as_f64().unwrap();
    let state: hdf5::types::VarLenUnicode = hdf5::File::open(checkpoint(&head, 200))
        .unwrap()
        .attr("state")
        .unwrap()
        .read_scalar()
        .unwrap();
    let carried = serde_json::from_str::<serde_json::Value>(state.as_str()).unwrap()
        ["wall_seconds"]
        .as_f64()
        .unwrap();
    assert!(
        carried > 0.0 && carried <= wall(&head),
        "checkpoint wall {carried} s, first part {} s",
        wall(&head)
    );
    assert!(
        wall(&idle) >= carried,
        "restarted wall {} s does not include the checkpoint's {carried} s",
        wall(&idle)
    );
    // The halo traffic a step is this invocation's over its own steps: about the first part's.
    let cont = tmp("cont");
    run_cavity(2, &cont, 400, Some(checkpoint(&head, 200).to_str().unwrap()));
    let halo = |d: &Path| summary(d)["halo_bytes_per_step"].as_f64().unwrap();
    let ratio = halo(&cont) / halo(&head);
    assert!(
        (0.8..1.25).contains(&ratio),
        "halo bytes a step: continued {} against {}",
        halo(&cont),
        halo(&head)
    );
    assert!(
        differing_datasets(&checkpoint(&full, 400), &checkpoint(&second, 400)).is_empty(),
        "restart at 200 on 3 ranks differs at 400"
    );

    let third = tmp("third");
    run_cavity(4, &third, 800, Some(checkpoint(&second, 400).to_str().unwrap()));
    let diff = differing_datasets(&last_snapshot(&full), &last_snapshot(&third));
    assert!(diff.is_empty(), "restart of a restart on 4 ranks differs at 800 in {diff:?}");

    let single = tmp("single");
    run_cavity(1, &single, 800, Some(checkpoint(&head, 200).to_str().unwrap()));
    assert!(
        differing_datasets(&last_snapshot(&full), &last_snapshot(&single)).is_empty(),
        "restart on 1 rank differs"
    );
    for key in ["steps", "time", "history", "energy_budget"] {
        assert_eq!(summary(&full)[key], summary(&single)[key], "{key}");
    }
}

/// Write `value` into the first word (`last` false) or the last word of dataset `name` of
/// `file`, leaving a valid HDF5 file.
fn overwrite(file: &Path, name: &str, last: bool, value: f64) {
    let f = hdf5::File::open_rw(file).unwrap();
    let ds = f.dataset(name).unwrap();
    let mut v: Vec<f64> = ds.read_raw().unwrap();
    let k = if last { v.len() - 1 } else { 0 };
    v[k] = value;
    ds.write_raw(&v).unwrap();
}

fn restart_error(ranks: usize, dir: &Path, restart: &str, extra: &[&str]) -> String {
    let a = cavity_args(&tmp("rejected"), 10, Some(restart), extra);
    let out = mpirun(ranks, &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!out.status.success(), "restart from {restart} ({}) was accepted", dir.display());
    String::from_utf8_lossy(&out.stderr).to_string()
}

/// Corrupted, truncated, foreign and future-version files are rejected with the reason;
/// `--restart latest` skips a corrupted newest checkpoint, says so, and takes the one before.
/// On 2 ranks each rank reads only its strip and adds its part of the checksum: a value
/// spoiled in one rank's strip is caught all the same.
#[test]
fn bad_restart_files_are_rejected_and_latest_skips_them() {
    let dir = tmp("bad");
    run_cavity(2, &dir, 400, None);
    let (c200, c400) = (checkpoint(&dir, 200), checkpoint(&dir, 400));

    // The first particle lies in rank 0's strip, the last (a wall particle at the right) in
    // rank 1's.
    for last in [false, true] {
        let spoiled = dir.join("spoiled.h5");
        std::fs::copy(&c400, &spoiled).unwrap();
        overwrite(&spoiled, "temperature", last, 0.123);
        for ranks in [1, 2] {
            let e = restart_error(ranks, &dir, spoiled.to_str().unwrap(), &[]);
            assert!(
                e.contains("checksum") && e.contains("corrupted"),
                "{ranks} ranks, last {last}: {e}"
            );
        }
        std::fs::remove_file(&spoiled).unwrap();
    }
    overwrite(&c400, "temperature", false, 0.123);

    // A non-finite position, for which no strips can be cut, is named as such.
    let stopped = dir.join("stopped.h5");
    std::fs::copy(&c200, &stopped).unwrap();
    overwrite(&stopped, "position", false, f64::NAN);
    let e = restart_error(2, &dir, stopped.to_str().unwrap(), &[]);
    assert!(e.contains("1 particles have a non-finite position"), "{e}");
    std::fs::remove_file(&stopped).unwrap();

    let cut = dir.join("truncated.h5");
    let bytes = std::fs::read(&c200).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = restart_error(1, &dir, cut.to_str().unwrap(), &[]);
    assert!(e.contains("truncated"), "{e}");

    let e = restart_error(1, &dir, c200.to_str().unwrap(), &["fluid.prandtl=7.0"]);
    assert!(e.contains("written by another case") && e.contains("fluid.prandtl"), "{e}");

    let future = dir.join("future.h5");
    std::fs::copy(&c200, &future).unwrap();
    {
        let f = hdf5::File::open_rw(&future).unwrap();
        f.attr("format_version").unwrap().write_scalar(&99u64).unwrap();
    }
    let e = restart_error(1, &dir, future.to_str().unwrap(), &[]);
    assert!(e.contains("format version 99"), "{e}");
    std::fs::remove_file(&future).unwrap();
    std::fs::remove_file(&cut).unwrap();

    // latest: the final snapshot (step 400) and checkpoint 400 come first; spoil both.
    overwrite(&last_snapshot(&dir), "velocity", false, 1.0);
    let a = cavity_args(&dir, 300, Some("latest"), &[]);
    let msg = mpirun_ok(2, &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(msg.contains("not restarting from") && msg.contains("corrupted"), "{msg}");
    assert!(msg.contains("checkpoint_0000000200.h5 at step 200"), "{msg}");
}

/// Snapshots every ~5 steps, so the tests can follow a run's progress.
const OFTEN: &str = "run.output_interval=50.0";

/// Send `signal` to the mpirun of the run writing into `dir` (not to the timeout wrapper).
fn signal_mpirun(signal: &str, dir: &Path) {
    let status = std::process::Command::new("pkill")
        .args([signal, "-f", &format!("^mpirun.*{}", dir.display())])
        .status()
        .unwrap();
    assert!(status.success(), "no mpirun to signal");
}

/// SIGTERM to mpirun and a STOP file each end the run with a checkpoint that `--restart
/// latest` continues; the continued run ends where an uninterrupted one does, bitwise.
#[test]
fn a_stop_request_writes_a_checkpoint_that_continues_the_run() {
    let end = 3000;
    let sets = ["run.checkpoint_steps=0", OFTEN];
    let full = tmp("nostop");
    let a = cavity_args(&full, end, None, &sets);
    mpirun_ok(2, &a.iter().map(String::as_str).collect::<Vec<_>>());

    let dir = tmp("sigterm");
    let a = cavity_args(&dir, end, None, &sets);
    let child = mpirun_spawn(2, &a.iter().map(String::as_str).collect::<Vec<_>>());
    wait_for_step(&dir, 100);
    signal_mpirun("-TERM", &dir);
    let out = child.wait_with_output().unwrap();
    let s = summary(&dir);
    assert_eq!(s["stopped_by"], "SIGTERM", "{}", String::from_utf8_lossy(&out.stderr));
    // The ranks finish cleanly; mpirun itself exits with 1 after forwarding a signal.
    assert_eq!(out.status.code(), Some(1), "mpirun's exit code after SIGTERM");
    let stopped_at = s["steps"].as_u64().unwrap();
    assert!(stopped_at < end, "the run was not stopped early");
    assert!(checkpoint(&dir, stopped_at).exists());

    // Continue, stop again with a STOP file, continue to the end.
    let a = cavity_args(&dir, end, Some("latest"), &sets);
    let child = mpirun_spawn(2, &a.iter().map(String::as_str).collect::<Vec<_>>());
    wait_for_step(&dir, stopped_at + 100);
    std::fs::write(dir.join("STOP"), "").unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(summary(&dir)["stopped_by"], "a STOP file");
    assert!(!dir.join("STOP").exists(), "the STOP file was left behind");
    mpirun_ok(2, &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(summary(&dir)["steps"], end);
    let diff = differing_datasets(&last_snapshot(&full), &last_snapshot(&dir));
    assert!(diff.is_empty(), "stopped and continued twice, the run differs in {diff:?}");
}

/// SIGINT, as a batch system sends it to the ranks themselves (`scancel --signal=INT`), and
/// SIGTERM or SIGINT to a run started without mpirun: each stops the run after its step with a
/// checkpoint at that step and exit code 0, and `summary.json` names the signal. (SIGINT to
/// mpirun reaches the ranks as SIGTERM.)
#[test]
fn a_signal_to_the_ranks_ends_the_run_cleanly_with_a_checkpoint() {
    let sets = ["run.checkpoint_steps=0", OFTEN];
    for (signal, name, ranks) in
        [("-INT", "SIGINT", 2), ("-TERM", "SIGTERM", 1), ("-INT", "SIGINT", 1)]
    {
        let dir = tmp(&format!("signal-{ranks}"));
        let a = cavity_args(&dir, 100_000, None, &sets);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let child = if ranks == 1 { spawn(&a) } else { mpirun_spawn(ranks, &a) };
        wait_for_step(&dir, 50);
        let pattern = format!("^{BIN} run.*{}", dir.display());
        let status =
            std::process::Command::new("pkill").args([signal, "-f", &pattern]).status().unwrap();
        assert!(status.success(), "no rank to signal");
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{name} to {ranks} rank(s): {err}");
        let s = summary(&dir);
        assert_eq!(s["stopped_by"], name, "{err}");
        assert!(
            checkpoint(&dir, s["steps"].as_u64().unwrap()).exists(),
            "{name}: no checkpoint at the last step"
        );
    }
}

/// SIGKILL to mpirun while it writes a snapshot every step: every snapshot left under its
/// name reads back whole, and `--restart latest` continues from the newest.
#[test]
fn a_killed_run_leaves_every_snapshot_readable_and_continues() {
    let dir = tmp("killed");
    let sets = ["run.checkpoint_steps=0", "run.output_interval=1e-6"];
    let a = cavity_args(&dir, 100_000, None, &sets);
    let mut child = mpirun_spawn(2, &a.iter().map(String::as_str).collect::<Vec<_>>());
    wait_for_step(&dir, 150);
    signal_mpirun("-KILL", &dir);
    child.wait().unwrap();
    // Ranks orphaned by the killed mpirun go too.
    let _ = std::process::Command::new("pkill")
        .args(["-KILL", "-f", &format!("thermosph run.*{}", dir.display())])
        .status();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let snaps = h5_files(&dir, "snap_");
    assert!(snaps.len() > 100, "{} snapshots", snaps.len());
    // Every dataset of every snapshot, with the names of the first, reads back whole (integers
    // read as floats), and every value is finite.
    let names = hdf5::File::open(&snaps[0]).unwrap().member_names().unwrap();
    assert!(names.len() >= 8, "{names:?}");
    for s in &snaps {
        let f = hdf5::File::open(s).unwrap_or_else(|e| panic!("{}: {e}", s.display()));
        assert_eq!(f.member_names().unwrap(), names, "{}", s.display());
        for name in &names {
            let ds = f.dataset(name).unwrap();
            let v: Vec<f64> =
                ds.read_raw().unwrap_or_else(|e| panic!("{}: {name}: {e}", s.display()));
            assert_eq!(v.len(), ds.shape().iter().product::<usize>(), "{}: {name}", s.display());
            assert!(v.iter().all(|x| x.is_finite()), "{}: {name}", s.display());
        }
    }
    let newest: u64 = hdf5::File::open(snaps.last().unwrap())
        .unwrap()
        .attr("step")
        .unwrap()
        .read_scalar()
        .unwrap();
    let a = cavity_args(&dir, newest + 20, Some("latest"), &sets);
    let msg = mpirun_ok(2, &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(msg.contains(&format!("at step {newest}")), "{msg}");
    assert_eq!(summary(&dir)["steps"], newest + 20);
}

/// Wait until the newest snapshot in `dir` is at `step` or later.
fn wait_for_step(dir: &Path, step: u64) {
    let t0 = std::time::Instant::now();
    while t0.elapsed().as_secs() < 120 {
        let newest = if dir.exists() { h5_files(dir, "snap_").pop() } else { None };
        let reached = newest
            .and_then(|p| hdf5::File::open(p).ok())
            .and_then(|f| f.attr("step").ok()?.read_scalar::<u64>().ok());
        if reached.is_some_and(|s| s >= step) {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    panic!("{} did not reach step {step}", dir.display());
}
