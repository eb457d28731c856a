//! Bitwise reproducibility: the same case on 1, 2, 3 and 4 ranks (oversubscribed on small
//! machines) gives identical snapshots, dataset by dataset in global-id order, and so does a
//! repeated run. Neighbour order, reductions and diagnostics do not depend on the
//! decomposition, nor on the instruction set the hot loops run in.

mod common;
use common::*;
use std::path::PathBuf;

/// Run `case` with `sets` for `steps` steps on each rank count; return the output folders.
fn on_ranks(
    tag: &str,
    case_file: &str,
    sets: &[&str],
    steps: u64,
    ranks: &[usize],
) -> Vec<PathBuf> {
    ranks
        .iter()
        .map(|&n| {
            let dir = tmp(&format!("{tag}-{n}"));
            let mut args = vec![
                "run".to_string(),
                case(case_file),
                "--out".into(),
                dir.to_str().unwrap().into(),
                "--max-steps".into(),
                steps.to_string(),
            ];
            for s in sets {
                args.extend(["--set".to_string(), s.to_string()]);
            }
            mpirun_ok(n, &args.iter().map(String::as_str).collect::<Vec<_>>());
            dir
        })
        .collect()
}

/// Fluid particles whose x crossed `cut` between the first and the last snapshot.
fn crossings(dir: &std::path::Path, cut: f64) -> usize {
    let read = |p: PathBuf| -> Vec<f64> {
        hdf5::File::open(p).unwrap().dataset("position").unwrap().read_raw().unwrap()
    };
    let kind: Vec<u8> =
        hdf5::File::open(last_snapshot(dir)).unwrap().dataset("kind").unwrap().read_raw().unwrap();
    let (first, last) = (read(h5_files(dir, "snap_")[0].clone()), read(last_snapshot(dir)));
    (0..kind.len()).filter(|&i| kind[i] == 0 && (first[2 * i] < cut) != (last[2 * i] < cut)).count()
}

fn assert_identical(dirs: &[PathBuf], what: &str) {
    let first = last_snapshot(&dirs[0]);
    for d in &dirs[1..] {
        let diff = differing_datasets(&first, &last_snapshot(d));
        assert!(
            diff.is_empty(),
            "{what}: {} and {} differ in {diff:?}",
            dirs[0].display(),
            d.display()
        );
        let (s0, s) = (summary(&dirs[0]), summary(d));
        for key in [
            "steps",
            "time",
            "nu_hot",
            "nu_cold",
            "u_max",
            "y_u_max",
            "v_max",
            "x_v_max",
            "u_max_scatter",
            "v_max_scatter",
            "velocity_samples",
            "steady_error_estimate",
            "history",
            "energy_budget",
        ] {
            assert_eq!(s0[key], s[key], "{what}: {key} differs");
        }
    }
}

/// The seed cavity at Ra = 1e5 (30 x 30) after 2000 steps on 1, 2, 3 and 4 ranks; convection
/// carries particles across every strip boundary on the way.
#[test]
fn the_cavity_is_bitwise_identical_on_one_to_four_ranks() {
    let dirs = on_ranks(
        "cavity",
        "cavity_ra1e5_boussinesq.toml",
        &["resolution.nx=30", "run.steady_window=2000.0"],
        2000,
        &[1, 2, 3, 4],
    );
    assert_identical(&dirs, "Ra = 1e5 cavity");
    assert!(summary(&dirs[0])["nu_hot"].as_f64().unwrap() > 1.0, "no convection measured");
    for (d, ranks) in dirs.iter().zip(1..) {
        let residual =
            summary(d)["energy_budget"]["relative_residual"].as_f64().expect("an energy budget");
        assert!(
            residual.abs() < 1e-12,
            "{ranks} ranks: energy budget off by {residual:e} of the heat through the walls"
        );
    }
    for cut in [0.25, 1.0 / 3.0, 0.5, 2.0 / 3.0, 0.75] {
        assert!(crossings(&dirs[0], cut) > 10, "too few particles crossed x = {cut}");
    }
}

/// The lid-driven cavity (a moving wall, migration through the strips) and the
/// thermal-expansion cavity (gravity on the equation of state, hydrostatic split; on 4 ranks
/// its strips are re-cut for load balance during the run) on 1 to 4 ranks, and a repeated run
/// at the same rank count.
#[test]
fn other_scenes_and_repeated_runs_are_bitwise_identical() {
    let lid = on_ranks("lid", "lid_driven_re100.toml", &["resolution.nx=30"], 1500, &[1, 3, 4, 3]);
    assert_identical(&lid, "lid-driven cavity");
    assert!(crossings(&lid[0], 0.5) > 10, "too few particles crossed x = 0.5");
    let te = on_ranks(
        "te",
        "cavity_ra1e5_thermal_expansion.toml",
        &["resolution.nx=24", "run.rebalance_steps=50"],
        1000,
        &[1, 2, 4],
    );
    assert_identical(&te, "thermal-expansion cavity");
    let four = summary(&te[2]);
    assert!(
        four["rebalances"].as_u64().unwrap() > 0,
        "the strips were never re-cut: {}",
        four["max_load_imbalance"]
    );
}

/// The seed cavity (30 x 30, 500 steps, 2 ranks) in every instruction set this CPU has
/// (`THERMOSPH_SIMD`: the scalar forms, AVX2, AVX-512) gives identical snapshots, and each
/// run's summary names the set it ran in.
#[test]
fn every_instruction_set_gives_identical_snapshots() {
    let mut dirs = Vec::new();
    let mut sets = Vec::new();
    for isa in ["scalar", "avx2", "avx512"] {
        let dir = tmp(&format!("isa-{isa}"));
        let out = mpirun_with(
            2,
            &[("THERMOSPH_SIMD", isa)],
            &[
                "run",
                &case("cavity_ra1e5_boussinesq.toml"),
                "--out",
                dir.to_str().unwrap(),
                "--max-steps",
                "500",
                "--set",
                "resolution.nx=30",
            ],
        );
        let err = String::from_utf8_lossy(&out.stderr);
        if !out.status.success() {
            // The CPU lacks it: then the run must say so, and the test that it compared no more.
            assert!(
                err.contains("error: THERMOSPH_SIMD = \"")
                    && err.contains("asks for more than this CPU has")
                    && !err.contains("panicked"),
                "{isa}: {err}"
            );
            thermosph::testing::skipped(
                "every_instruction_set_gives_identical_snapshots",
                &format!("this CPU lacks {isa} (and every set after it)"),
            );
            break;
        }
        assert_eq!(summary(&dir)["simd"], isa, "the summary names the set");
        dirs.push(dir);
        sets.push(isa);
    }
    assert!(
        dirs.len() >= 2 || cfg!(not(target_arch = "x86_64")),
        "only {sets:?} ran: this test needs an x86-64 CPU with AVX2"
    );
    assert_identical(&dirs, &format!("instruction sets {sets:?}"));
}

/// Writing does not change a run. The seed cavity (moving particles: each write frees the
/// neighbour lists, which the next step builds anew) and the conductivity-jump slab (particles
/// at rest: the lists are kept for good), writing a snapshot every step and a checkpoint every
/// 7 steps on 2 ranks, end bitwise where the same runs writing only their first and last
/// snapshots do.
#[test]
fn writing_snapshots_and_checkpoints_does_not_change_a_run() {
    for (tag, case_file, nx, steps) in [
        ("cavity", "cavity_ra1e5_boussinesq.toml", 30, 300),
        ("slab", "slab_conduction_jump.toml", 40, 200),
    ] {
        let nx = format!("resolution.nx={nx}");
        let quiet = on_ranks(
            &format!("write-none-{tag}"),
            case_file,
            &[&nx, "run.output_interval=1e30", "run.checkpoint_steps=0"],
            steps,
            &[2],
        );
        let busy = on_ranks(
            &format!("write-every-{tag}"),
            case_file,
            &[&nx, "run.output_interval=1e-9", "run.checkpoint_steps=7"],
            steps,
            &[2],
        );
        let taken = summary(&busy[0])["steps"].as_u64().unwrap();
        assert!(
            taken > 100 && h5_files(&busy[0], "snap_").len() as u64 > taken / 2,
            "{tag}: a snapshot nearly every one of {taken} steps"
        );
        assert!(!h5_files(&busy[0], "checkpoint_").is_empty(), "{tag}: checkpoints written");
        assert_identical(
            &[quiet[0].clone(), busy[0].clone()],
            &format!("{tag} with and without writing"),
        );
    }
}

/// The periodic scenes: Poiseuille start-up (periodic along y, strips along x between the
/// walls) and the conductivity-jump slab (periodic along y, a conductivity field), on 1 and
/// 3 ranks.
#[test]
fn the_periodic_scenes_are_bitwise_identical_on_one_and_three_ranks() {
    let poiseuille = on_ranks(
        "poiseuille",
        "poiseuille.toml",
        &["resolution.nx=30", "geometry.height=0.2"],
        1500,
        &[1, 3],
    );
    assert_identical(&poiseuille, "Poiseuille start-up");
    // Its kinetic energy is summed at its own scale (it has no buoyancy or wall speed): the sum
    // once lost its range and read -1.4e-319.
    let history = summary(&poiseuille[0])["history"].clone();
    let ke = history.as_array().and_then(|h| h.last()).map(|w| w["kinetic_energy"].clone());
    assert!(ke.as_ref().and_then(|k| k.as_f64()).is_some_and(|k| k > 0.0), "kinetic energy {ke:?}");
    let slab = on_ranks(
        "slab",
        "slab_conduction_jump.toml",
        &["resolution.nx=30", "geometry.height=0.2"],
        1500,
        &[1, 3],
    );
    assert_identical(&slab, "conductivity-jump slab");
}

/// Angular momentum per unit mass of the fluid about the box centre (`width` x `height`), from
/// the last snapshot in `dir`, in units of the box size times `speed`: negative for a clockwise
/// turn, up the left (hot) wall and down the right (cold) one.
fn fluid_angular_momentum(dir: &std::path::Path, width: f64, height: f64, speed: f64) -> f64 {
    let f = hdf5::File::open(last_snapshot(dir)).unwrap();
    let kind: Vec<u8> = f.dataset("kind").unwrap().read_raw().unwrap();
    let pos: Vec<f64> = f.dataset("position").unwrap().read_raw().unwrap();
    let vel: Vec<f64> = f.dataset("velocity").unwrap().read_raw().unwrap();
    let fluid: Vec<usize> = (0..kind.len()).filter(|&i| kind[i] == 0).collect();
    let l: f64 = fluid
        .iter()
        .map(|&i| {
            (pos[2 * i] - width / 2.0) * vel[2 * i + 1]
                - (pos[2 * i + 1] - height / 2.0) * vel[2 * i]
        })
        .sum();
    l / fluid.len() as f64 / (width.max(height) * speed)
}

/// The seed paper's modified-EOS cavity (30 x 30) on 1 and 3 ranks is bitwise identical; the
/// 3-rank run closes its energy budget to round-off, and its flow turns the way the heating
/// drives it (clockwise), as the Boussinesq cavity's does.
#[test]
fn the_modified_eos_cavity_is_bitwise_identical_on_one_and_three_ranks_and_turns_clockwise() {
    let dirs =
        on_ranks("meos", "cavity_ra1e5_modified_eos.toml", &["resolution.nx=30"], 3000, &[1, 3]);
    assert_identical(&dirs, "modified-EOS cavity");
    let s = summary(&dirs[1]);
    let residual =
        s["energy_budget"]["relative_residual"].as_f64().expect("the summary has an energy budget");
    assert!(
        residual.abs() < 1e-12,
        "3 ranks: energy budget off by {residual:e} of the heat through the walls"
    );
    let speed = 1.0; // m/s: sqrt(g beta_eff dT L) in the case's free-fall units
    let turn = fluid_angular_momentum(&dirs[1], 1.0, 1.0, speed);
    println!("modified EOS: angular momentum {turn:.3e}; nu_hot {}", s["nu_hot"]);
    assert!(turn < -1e-3, "modified EOS: angular momentum {turn:e} (L x sqrt(g beta dT L) per unit mass): not clockwise");
}

/// Neighbour lists kept across steps with a skin (`resolution.neighbour_skin`) give the run a
/// search every step gives, bitwise, on 1 to 4 ranks: the seed cavity (particles cross the
/// strip boundaries, which they do not between builds) and the periodic channel (particles
/// wrap across the periodic ends, which forces a build), each over enough steps that the
/// lists are built several times, and kept at most steps.
#[test]
fn a_neighbour_skin_gives_the_run_of_a_search_every_step() {
    let sets = ["resolution.nx=30", "run.steady_window=2000.0"];
    let zero = [sets[0], sets[1], "resolution.neighbour_skin=0"];
    let kept = [sets[0], sets[1], "resolution.neighbour_skin=0.3"];
    let steps = 800;
    let mut dirs = on_ranks("skin0", "cavity_ra1e5_boussinesq.toml", &zero, steps, &[1]);
    dirs.extend(on_ranks("skin", "cavity_ra1e5_boussinesq.toml", &kept, steps, &[1, 2, 3, 4]));
    assert_identical(&dirs, "cavity with a neighbour skin");
    assert_eq!(summary(&dirs[0])["neighbour_rebuilds"].as_u64(), Some(steps + 1));
    for d in &dirs[1..] {
        let builds = summary(d)["neighbour_rebuilds"].as_u64().unwrap();
        assert!(builds > 1 && builds < steps, "{}: {builds} builds in {steps} steps", d.display());
    }
    let channel = ["geometry.height=0.2", "resolution.nx=30"];
    let mut pois = on_ranks(
        "pois-skin0",
        "poiseuille.toml",
        &[channel[0], channel[1], "resolution.neighbour_skin=0"],
        600,
        &[1],
    );
    pois.extend(on_ranks(
        "pois-skin",
        "poiseuille.toml",
        &[channel[0], channel[1], "resolution.neighbour_skin=0.3"],
        600,
        &[1, 3],
    ));
    assert_identical(&pois, "periodic channel with a neighbour skin");
    let builds = summary(&pois[2])["neighbour_rebuilds"].as_u64().unwrap();
    assert!(builds > 1 && builds < 600, "channel: {builds} builds in 600 steps");
}

/// A run through many steady-test windows, each sampling the centre-line maxima five times,
/// with snapshots between: the same on 1 and 2 ranks, and every snapshot complete. The
/// samples are rank 0's on every rank, so the state each rank writes into a snapshot agrees;
/// before they were, a 2-rank run hung in its first snapshot after the samples diverged.
#[test]
fn sampled_windows_and_their_snapshots_are_the_same_on_one_and_two_ranks() {
    let dirs = on_ranks(
        "sampled",
        "cavity_ra1e3_boussinesq.toml",
        &["resolution.nx=12", "run.stop_at_steady=false"],
        100_000,
        &[1, 2],
    );
    assert_identical(&dirs, "Ra 1e3, 12 x 12, to its end time");
    let s = summary(&dirs[1]);
    assert_eq!(s["velocity_samples"], 5, "the last window's samples");
    assert!(s["history"].as_array().unwrap().len() > 10, "many windows");
    for d in &dirs {
        let partial = std::fs::read_dir(d)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(".partial"))
            .count();
        assert_eq!(partial, 0, "{}: unfinished snapshots", d.display());
        // The initial state, one every end_time/20, and the final one.
        assert_eq!(h5_files(d, "snap_").len(), 22, "{}: every snapshot", d.display());
    }
}
