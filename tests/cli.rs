//! The binary: `check` on every shipped case and on malformed ones, and short runs on 1 and 2
//! MPI ranks that must agree, with snapshots that read back as written.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::*;

/// The case files under cases/ and cases/hard/.
fn shipped_cases() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = ["cases", "cases/hard"]
        .iter()
        .flat_map(|d| std::fs::read_dir(root().join(d)).unwrap().map(|e| e.unwrap().path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn check_accepts_every_shipped_case() {
    for path in shipped_cases() {
        let out = run(&["check", path.to_str().unwrap()]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        for word in ["particles:", "h = ", "dt limits", "active effects:", "pipeline stages:"] {
            assert!(text.contains(word), "{}: no `{word}` in\n{text}", path.display());
        }
        // Heated scenes show Ra and Pr, lid-driven ones Re, flows their sound speed.
        let needs = [
            ("isothermal", "Ra = "),
            ("isothermal", "Pr = "),
            ("sliding", "Re = "),
            ("pressure force", "c0 = "),
        ];
        for (scene, word) in needs {
            assert!(
                !text.contains(scene) || text.contains(word),
                "{}: no `{word}` in\n{text}",
                path.display()
            );
        }
    }
}

#[test]
fn every_shipped_case_runs_a_few_steps_on_two_ranks() {
    for path in shipped_cases() {
        let dir = tmp("case");
        let out = mpirun(
            2,
            &["run", path.to_str().unwrap(), "--out", dir.to_str().unwrap(), "--max-steps", "5"],
        );
        assert!(
            out.status.success(),
            "{}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(summary(&dir)["steps"], 5, "{}", path.display());
        // Null where the loop is shorter than a clock tick of /proc/stat.
        let s = summary(&dir);
        let steal = s.get("cpu_steal_fraction").expect("summary has cpu_steal_fraction");
        assert!(
            steal.is_null() || steal.as_f64().is_some_and(|f| (0.0..=1.0).contains(&f)),
            "{}: cpu_steal_fraction {steal}",
            path.display()
        );
        // The program's own code is mapped from a file, and the particles are not.
        let (peak, library) =
            (s["peak_memory_bytes"].as_u64().unwrap(), s["library_memory_bytes"].as_u64().unwrap());
        assert!(
            0 < library && library < peak,
            "{}: library_memory_bytes {library} of peak_memory_bytes {peak}",
            path.display()
        );
    }
}

fn check_error(case_text: &str) -> String {
    let dir = tmp("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, case_text).unwrap();
    let out = run(&["check", path.to_str().unwrap()]);
    assert!(!out.status.success(), "a malformed case was accepted");
    String::from_utf8_lossy(&out.stderr).to_string()
}

fn seed_text() -> String {
    std::fs::read_to_string(root().join("cases/cavity_ra1e5_boussinesq.toml")).unwrap()
}

#[test]
fn check_rejects_a_bad_value_naming_key_value_and_line() {
    let text = seed_text().replace("h_factor = 1.3 ", "h_factor = 7.5 ");
    let line = text.lines().position(|l| l.starts_with("h_factor")).unwrap() + 1;
    let err = check_error(&text);
    assert!(err.contains("resolution.h_factor"), "{err}");
    assert!(err.contains("7.5"), "{err}");
    assert!(err.contains(&format!("line {line}")), "{err}");
}

#[test]
fn check_rejects_an_unknown_key_and_a_wrong_type() {
    let err = check_error(&seed_text().replace("h_factor = 1.3 ", "h_fctor = 1.3 "));
    assert!(err.contains("h_fctor"), "{err}");
    let err = check_error(&seed_text().replace("nx = 70 ", "nx = \"seventy\" "));
    assert!(err.contains("line 11") && err.contains("resolution.nx"), "{err}");
}

#[test]
fn check_rejects_the_hydrostatic_split_without_gravity_on_the_equation_of_state() {
    let text =
        seed_text().replace("shifting = 1.0 ", "subtract_hydrostatic = true\nshifting = 1.0 ");
    let err = check_error(&text);
    assert!(err.contains("flow.subtract_hydrostatic") && err.contains("gravity"), "{err}");
}

/// Effects that contradict the scene: a moving wall without flow, a wall temperature without
/// heat, heat without a conductivity.
#[test]
fn check_rejects_effects_the_scene_does_not_have() {
    let slab = std::fs::read_to_string(root().join("cases/slab_conduction_jump.toml")).unwrap();
    let err = check_error(&slab.replace("[walls.left]\n", "[walls.left]\nvelocity = [0.0, 1.0]\n"));
    assert!(err.contains("walls.left.velocity") && err.contains("[flow]"), "{err}");
    let err = check_error(&slab.replace("conductivity = 1.0 ", "# no conductivity "));
    assert!(err.contains("fluid.conductivity"), "{err}");
    let lid = std::fs::read_to_string(root().join("cases/lid_driven_re100.toml")).unwrap();
    let err =
        check_error(&lid.replace(
            "[walls.left]\n",
            "[walls.left]\nthermal = \"isothermal\"\ntemperature = 1.0\n",
        ));
    assert!(err.contains("walls.left") && err.contains("[thermal]"), "{err}");
}

#[test]
fn check_rejects_a_missing_modified_eos_parameter() {
    let text = seed_text().replace("buoyancy = \"boussinesq\"", "buoyancy = \"modified_eos\"");
    let err = check_error(&text);
    assert!(err.contains("flow.eos_beta"), "{err}");
}

#[test]
fn set_overrides_a_key() {
    let case = root().join("cases/cavity_ra1e5_boussinesq.toml");
    let out = run(&["check", case.to_str().unwrap(), "--set", "resolution.nx=20"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("400 fluid 20 x 20"));
    let out = run(&["check", case.to_str().unwrap(), "--set", "resolution.h_factor=9"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--set"), "{err}");
}

/// `check` lists the keys written without effect in the scene.
#[test]
fn check_lists_the_unused_keys() {
    let slab = std::fs::read_to_string(root().join("cases/slab_conduction_jump.toml")).unwrap();
    let dir = tmp("unused");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("slab.toml");
    std::fs::write(
        &path,
        slab.replace(
            "[thermal]\n",
            "[thermal]\nadiabatic_walls = \"mirror\"\nreference_temperature = 0.3\n",
        ),
    )
    .unwrap();
    let out = run(&["check", path.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.starts_with("unused")).expect("an unused line");
    assert!(
        line.contains("thermal.adiabatic_walls (line 34)")
            && line.contains("thermal.reference_temperature (line 35)"),
        "{line}"
    );
    let seed = run(&["check", root().join("cases/cavity_ra1e5_boussinesq.toml").to_str().unwrap()]);
    assert!(
        !String::from_utf8_lossy(&seed.stdout).contains("unused"),
        "the seed case uses every key"
    );
}

/// `check` names the instruction set the run would take on this machine, and the one
/// `THERMOSPH_SIMD` picks.
#[test]
fn check_names_the_instruction_set() {
    let case = case("poiseuille.toml");
    let line = |simd: Option<&str>| {
        let mut c = std::process::Command::new(BIN);
        c.args(["check", &case]).env_remove("THERMOSPH_SIMD");
        if let Some(s) = simd {
            c.env("THERMOSPH_SIMD", s);
        }
        let out = c.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .find(|l| l.starts_with("instruction set on this machine: "))
            .expect("an instruction-set line")
            .to_string()
    };
    let detected = line(None);
    assert!(
        ["scalar", "avx2", "avx512"].iter().any(|n| detected.contains(&format!(": {n} "))),
        "{detected}"
    );
    assert!(line(Some("scalar")).contains(": scalar "));
}

/// `check` lists the keys that took their default: not those in the file or given with --set.
#[test]
fn check_lists_the_defaulted_keys() {
    let case = root().join("cases/cavity_ra1e5_boussinesq.toml");
    let out = run(&["check", case.to_str().unwrap(), "--set", "run.keep_checkpoints=5"]);
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.starts_with("defaults taken:")).expect("a defaults line");
    assert!(
        line.contains("run.checkpoint_steps = 10000")
            && line.contains("flow.subtract_hydrostatic = false"),
        "{line}"
    );
    assert!(
        !line.contains("keep_checkpoints")
            && !line.contains("resolution.nx")
            && !line.contains("flow.shifting"),
        "{line}"
    );
}

/// The step-0 snapshot holds the initial lattice in global-id order with its attributes.
#[test]
fn snapshots_read_back_with_the_values_written() {
    let case = root().join("cases/cavity_ra1e3_boussinesq.toml");
    let dir = tmp("h5");
    let out = mpirun(
        2,
        &[
            "run",
            case.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--max-steps",
            "3",
            "--set",
            "resolution.nx=20",
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let f = hdf5::File::open(dir.join("snap_000000.h5")).unwrap();
    let gid: Vec<u64> = f.dataset("gid").unwrap().read_raw().unwrap();
    assert_eq!(gid, (0..gid.len() as u64).collect::<Vec<_>>());
    let pos: Vec<f64> = f.dataset("position").unwrap().read_raw().unwrap();
    let dx = 1.0 / 20.0;
    // Fluid first, row by row: particle k at ((k % 20) + 1/2, (k / 20) + 1/2) dx.
    for k in 0..400 {
        assert_eq!(pos[2 * k], ((k % 20) as f64 + 0.5) * dx);
        assert_eq!(pos[2 * k + 1], ((k / 20) as f64 + 0.5) * dx);
    }
    let kind: Vec<u8> = f.dataset("kind").unwrap().read_raw().unwrap();
    assert!(kind[..400].iter().all(|&k| k == 0) && kind[400..].iter().all(|&k| k > 0));
    let t: Vec<f64> = f.dataset("temperature").unwrap().read_raw().unwrap();
    assert!(t[..400].iter().all(|&x| x == 0.5));
    assert_eq!(f.attr("step").unwrap().read_scalar::<u64>().unwrap(), 0);
    let text: hdf5::types::VarLenUnicode = f.attr("case").unwrap().read_scalar().unwrap();
    assert!(text.as_str().contains("rayleigh = 1000.0"), "{}", text.as_str());
    let later = hdf5::File::open(dir.join("snap_000001.h5")).unwrap();
    assert_eq!(later.attr("step").unwrap().read_scalar::<u64>().unwrap(), 3);
}

/// `--timing` writes a row for every step of the loop, numbered on from the step the run
/// starts at, whose per-rank seconds in MPI calls add up to the summary's
/// `communication_seconds`; no step spends more in MPI calls than its wall time, and rank 0's
/// steps together no more than its loop. Each rank reports its share of the loop spent waiting
/// for a CPU.
#[test]
fn the_timing_log_has_every_step_and_adds_up_to_the_summary() {
    let case = root().join("cases/cavity_ra1e5_boussinesq.toml");
    let dir = tmp("timing");
    let d = dir.to_str().unwrap();
    let args = [
        "run",
        case.to_str().unwrap(),
        "--out",
        d,
        "--set",
        "resolution.nx=24",
        "--set",
        "run.checkpoint_steps=7",
        "--timing",
    ];
    mpirun_ok(2, &[&args[..], &["--max-steps", "20"]].concat());
    let first = std::fs::read_to_string(dir.join("timing.csv")).unwrap();
    mpirun_ok(2, &[&args[..], &["--max-steps", "30", "--restart", "latest"]].concat());
    let again = std::fs::read_to_string(dir.join("timing.csv")).unwrap();
    let s = summary(&dir);
    let loop_seconds = s["loop_seconds"].as_f64().unwrap();
    let comm: Vec<f64> = s["communication_seconds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect();
    assert_eq!(comm.len(), 2, "{comm:?}");
    let queued = s["run_queue_fraction"].as_array().unwrap();
    assert!(
        queued.len() == 2 && queued.iter().all(|q| (0.0..=1.0).contains(&q.as_f64().unwrap())),
        "run_queue_fraction {queued:?}"
    );
    for (text, steps) in [(&first, 1..=20), (&again, 21..=30)] {
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("step,seconds_rank0,communication_rank0,seconds_rank1,communication_rank1")
        );
        let rows: Vec<Vec<f64>> =
            lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
        assert_eq!(rows.iter().map(|r| r[0] as u64).collect::<Vec<_>>(), steps.collect::<Vec<_>>());
        for r in &rows {
            assert!((0.0 <= r[2] && r[2] <= r[1]) && (0.0 <= r[4] && r[4] <= r[3]), "{r:?}");
        }
        if text == &again {
            for rank in 0..2 {
                let (sum_comm, sum_steps) = rows
                    .iter()
                    .fold((0.0, 0.0), |(c, t), r| (c + r[2 + 2 * rank], t + r[1 + 2 * rank]));
                assert!(
                    (sum_comm - comm[rank]).abs() < 1e-6,
                    "rank {rank}: the steps' {sum_comm} s in MPI calls against the summary's {}",
                    comm[rank]
                );
                assert!(
                    rank > 0 || sum_steps <= loop_seconds + 1e-6,
                    "the steps' {sum_steps} s against a loop of {loop_seconds} s"
                );
            }
        }
    }
}

/// An isothermal scene's snapshots hold no temperature or energy datasets, and a conduction
/// scene's no pressure and no velocity.
#[test]
fn snapshots_hold_only_the_fields_the_scene_has() {
    for (case, absent, present) in [
        ("lid_driven_re100.toml", ["temperature", "internal_energy", "conductivity"], "pressure"),
        ("slab_conduction_jump.toml", ["pressure", "acceleration", "velocity"], "temperature"),
    ] {
        let dir = tmp("fields");
        let out = mpirun(
            2,
            &[
                "run",
                root().join("cases").join(case).to_str().unwrap(),
                "--out",
                dir.to_str().unwrap(),
                "--max-steps",
                "3",
            ],
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let f = hdf5::File::open(dir.join("snap_000001.h5")).unwrap();
        let names = f.member_names().unwrap();
        assert!(names.iter().all(|n| !absent.contains(&n.as_str())), "{case}: {names:?}");
        assert!(names.iter().any(|n| n == present), "{case}: {names:?}");
    }
}

/// A run that blows up (the inviscid tank without its damping and hydrostatic split) stops on
/// every rank with the step, the particle and the cause, and leaves a readable final snapshot
/// of the state it stopped in.
#[test]
fn a_run_that_blows_up_stops_with_the_cause_and_a_final_snapshot() {
    let dir = tmp("blowup");
    let case = root().join("cases/hydrostatic_tank.toml");
    let sets = [
        "--set",
        "resolution.nx=20",
        "--set",
        "flow.artificial_viscosity=0",
        "--set",
        "flow.subtract_hydrostatic=false",
    ];
    let out = mpirun(
        2,
        &[&["run", case.to_str().unwrap(), "--out", dir.to_str().unwrap()][..], &sets].concat(),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "a guard stop's exit code (124: the job hung): {err}");
    let line = err.lines().find(|l| l.contains("stopped:")).unwrap_or_else(|| panic!("{err}"));
    let causes = ["left the domain", "entered the", "number density", "non-finite"];
    assert!(line.contains("fluid particle") && causes.iter().any(|c| line.contains(c)), "{line}");
    let digits = |t: &str| -> u64 {
        t.chars().take_while(|c| c.is_ascii_digit()).collect::<String>().parse().unwrap()
    };
    let step = digits(line.split("after step ").nth(1).unwrap());
    let path = line.split("final snapshot ").nth(1).unwrap();
    let snap = &path[..path.find(".h5").unwrap() + 3];
    let f = hdf5::File::open(snap).unwrap();
    assert_eq!(f.attr("step").unwrap().read_scalar::<u64>().unwrap(), step);
    assert!(step > 100, "stopped at step {step}");
    // No run continues from that state: named, it is refused; `latest` passes over it to the
    // snapshot before.
    let again = |restart: &str, max_steps: &str| {
        let args = [
            "run",
            case.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--restart",
            restart,
            "--set",
            max_steps,
        ];
        mpirun(2, &[&args[..], &sets].concat())
    };
    let named = again(snap, "run.max_steps=1000000");
    let err = String::from_utf8_lossy(&named.stderr);
    assert!(
        !named.status.success() && err.contains("a guard stopped the run in this state"),
        "{err}"
    );
    let latest = again("latest", &format!("run.max_steps={}", step - 1));
    let err = String::from_utf8_lossy(&latest.stderr);
    assert!(
        latest.status.success() && err.contains("a guard stopped the run in this state"),
        "{err}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(summary["restarted_from"].as_str().unwrap().ends_with("snap_000000.h5"), "{summary}");
    // The continued run wrote its own snapshots beside the guard's, which is still there.
    let f = hdf5::File::open(snap).unwrap();
    assert_eq!(
        f.attr("step").unwrap().read_scalar::<u64>().unwrap(),
        step,
        "{snap} was written over"
    );
}

/// A fixed time step above the stability limits is rejected, naming the limit.
#[test]
fn check_rejects_a_time_step_above_the_stability_limit() {
    let err = check_error(&seed_text().replace("[run]\n", "[run]\ntime_step = 100.0\n"));
    assert!(
        err.contains("run.time_step") && err.contains("100") && err.contains("stability limit"),
        "{err}"
    );
}

/// An error on the ranks ends the job with a non-zero exit and the cause, not a hang.
#[test]
fn a_bad_case_ends_a_parallel_run_with_the_cause() {
    let dir = tmp("abort");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, seed_text().replace("nx = 70 ", "nx = 1 ")).unwrap();
    let out = mpirun(2, &["run", path.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1), "an error's exit code (124: the job hung)");
    assert!(String::from_utf8_lossy(&out.stderr).contains("resolution.nx"));
}

/// The summary's centre-line maxima and Ghia errors, which the run computes from the particles
/// gathered near the centre lines, equal those from every fluid particle of the final snapshot.
#[test]
fn summary_centre_lines_are_those_of_all_fluid_particles() {
    use thermosph::benchmark::{centre_line_maxima, lid_driven_errors};
    use thermosph::kernel::{Kernel, WendlandC2};
    let name = "lid_driven_re100.toml";
    let sets = ["resolution.nx=24".to_string()];
    let text = std::fs::read_to_string(case(name)).unwrap();
    let (_, prm) = thermosph::params::load(&text, &sets).unwrap();
    assert_eq!(
        prm.kernel,
        thermosph::kernel::KernelKind::WendlandC2,
        "the test builds the case's kernel"
    );
    let dir = tmp("centre_lines");
    mpirun_ok(
        2,
        &[
            "run",
            &case(name),
            "--out",
            dir.to_str().unwrap(),
            "--max-steps",
            "200",
            "--set",
            &sets[0],
        ],
    );
    let f = hdf5::File::open(last_snapshot(&dir)).unwrap();
    let kind: Vec<u8> = f.dataset("kind").unwrap().read_raw().unwrap();
    let xy = |name: &str| -> Vec<thermosph::math::Vector> {
        let v: Vec<f64> = f.dataset(name).unwrap().read_raw().unwrap();
        v.chunks_exact(2)
            .zip(&kind)
            .filter(|(_, &k)| k == 0)
            .map(|(c, _)| thermosph::math::Vector::new(c[0], c[1]))
            .collect()
    };
    let (pos, vel) = (xy("position"), xy("velocity"));
    let k = WendlandC2::new(prm.h);
    assert_eq!(k.support(), prm.support);
    let want = centre_line_maxima(&k, &pos, &vel, prm.width, prm.height, 400);
    let s = summary(&dir);
    // 200 steps close no steady-test window (10 L/U): the maxima are the final state's.
    assert_eq!(s["velocity_samples"], 0, "a window closed: the maxima are its samples' mean");
    let unit = s["velocity_unit"].as_f64().unwrap();
    assert_eq!(s["u_max"].as_f64().unwrap(), want.u_max / unit);
    assert_eq!(s["v_max"].as_f64().unwrap(), want.v_max / unit);
    assert_eq!(s["y_u_max"].as_f64().unwrap(), want.y_u_max / prm.length);
    let lid = prm.walls.iter().find(|w| w.side == thermosph::params::Side::Top).unwrap().velocity.x;
    let errors = lid_driven_errors(&k, &pos, &vel, prm.width, lid, lid * prm.width / prm.nu)
        .expect("Re = 100");
    assert_eq!(s["lid_driven"]["l2_u"].as_f64().unwrap(), errors.l2_u);
    assert_eq!(s["lid_driven"]["l2_v"].as_f64().unwrap(), errors.l2_v);
}

/// `scripts/study.py --quick` runs exactly the runs its plan makes, none failing but the one
/// expected to stop on a guard, and writes the table, the CSV and the plots from them. The study is given 15 minutes.
#[test]
fn the_accuracy_study_runs_in_quick_mode() {
    let (out, runs) = (tmp("study"), tmp("study-runs"));
    let study = |args: &[&str]| {
        Command::new("timeout")
            .args(["900", "python3"])
            .args(args)
            .current_dir(root().join("scripts"))
            .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
            .output()
            .expect("python3 runs")
    };
    let o = study(&["-c", "import study; [print(f'{ra:.0e},{nx},{k},{o}') for ra, nx, k, o in study.plan(True, None)]"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut planned: Vec<String> =
        String::from_utf8_lossy(&o.stdout).lines().map(String::from).collect();
    assert_eq!(planned.len(), 11, "the quick plan: {planned:?}");
    let o = study(&[
        "study.py",
        "--quick",
        "--ranks",
        "2",
        "--bin",
        BIN,
        "--out",
        out.to_str().unwrap(),
        "--runs",
        runs.to_str().unwrap(),
    ]);
    assert_ne!(o.status.code(), Some(124), "the quick study took over 15 minutes");
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let csv = std::fs::read_to_string(out.join("study.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|r| r.split(',').collect()).collect();
    let mut made: Vec<String> = rows.iter().map(|r| r[..4].join(",")).collect();
    planned.sort();
    made.sort();
    assert_eq!(made, planned, "the study's rows are not its plan's runs");
    // Without shifting the particles drift onto the walls, and the 16 x 16 run stops on the
    // guard: a result the study records (as the full study's Ra = 1e4 at 30 x 30). Every other
    // run finishes.
    let stops = "1e+03,16,wendland_c2,no_shifting";
    for r in &rows {
        let (run, status) = (r[..4].join(","), r[col("status")]);
        if run == stops {
            assert!(
                status.starts_with("failed: after step")
                    && status.contains("fluid particle")
                    && status.contains("entered the"),
                "{run}: {status}"
            );
        } else {
            assert!(status == "steady" || status == "end time", "{run}: {status}");
        }
    }
    // The finest Wendland C2 run at Ra = 1e3 has Nu within 2% of de Vahl Davis.
    let finest = rows
        .iter()
        .find(|r| r[1] == "24" && r[2] == "wendland_c2" && r[3] == "baseline")
        .expect("24 x 24 run");
    let nu_err: f64 = finest[col("Nu_err_%")].parse().unwrap();
    assert!(nu_err.abs() < 2.0, "Nu error {nu_err}% at 24 x 24");
    for f in [
        "study.md",
        "study.json",
        "error_vs_time.png",
        "error_vs_resolution.png",
        "profiles_ra1e3.png",
    ] {
        assert!(
            std::fs::metadata(out.join(f)).map(|m| m.len() > 0).unwrap_or(false),
            "{f} missing"
        );
    }
    chained_quick_study(&study, &out, &runs, &planned);
}

/// `study.py --quick --chain` after the quick study: the same runs tabulated, each size of a
/// series after its coarsest started from the previous one (`from_nx`), which runs anew, and
/// `chain_wall_s` the wall time of the series up to it.
fn chained_quick_study(
    study: &dyn Fn(&[&str]) -> std::process::Output,
    out: &Path,
    runs: &Path,
    planned: &[String],
) {
    let (o, r) = (out.to_str().unwrap(), runs.to_str().unwrap());
    let args =
        ["study.py", "--quick", "--chain", "--ranks", "2", "--bin", BIN, "--out", o, "--runs", r];
    let o = study(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("study_chain.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|r| r.split(',').collect()).collect();
    let mut made: Vec<String> = rows.iter().map(|r| r[..4].join(",")).collect();
    made.sort();
    assert_eq!(made, planned, "the chained study's rows are not its plan's runs");
    let mut chained = 0;
    for series in rows.chunk_by(|a, b| a[..1] == b[..1] && a[2..4] == b[2..4]) {
        let mut wall = 0.0;
        for (k, r) in series.iter().enumerate() {
            let from = if k == 0 { "" } else { series[k - 1][1] };
            assert_eq!(r[col("from_nx")], from, "{r:?}");
            if r[col("status")].starts_with("failed") {
                continue;
            }
            wall += r[col("wall_s")].parse::<f64>().unwrap();
            let chain: f64 = r[col("chain_wall_s")].parse().unwrap();
            assert!((chain - wall).abs() < 0.2, "{r:?}: chain wall {chain} s, the sum {wall} s");
            chained += usize::from(k > 0);
        }
    }
    assert_eq!(chained, 6, "two chained sizes in each of the three series");
    let record = out.join("runs").join("ra1e3_nx24_wendland_c2_baseline_from16.json");
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(record).unwrap()).unwrap();
    let from = rec["summary"]["initialized_from"].as_str().unwrap();
    assert!(from.contains("ra1e3_nx16_wendland_c2_baseline_from12"), "{from}");
}

/// `check` answers at once for any size, with the particle count and the memory a run would
/// need; a run too large for the machine stops before it makes a particle, naming what it needs
/// and what the machine has (it was killed by the kernel's out-of-memory killer at 24 GB).
#[test]
fn a_case_too_large_is_counted_at_once_and_refused_before_it_allocates() {
    let out = Command::new("timeout")
        .args([
            "10",
            BIN,
            "check",
            &case("cavity_ra1e5_boussinesq.toml"),
            "--set",
            "resolution.nx=100000000",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "check took over 10 s or failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("10000000000000000 fluid 100000000 x 100000000")
            && text.contains("memory: about"),
        "{text}"
    );
    let dir = tmp("too-large");
    let t0 = std::time::Instant::now();
    let out = mpirun(
        2,
        &[
            "run",
            &case("cavity_ra1e5_boussinesq.toml"),
            "--out",
            dir.to_str().unwrap(),
            "--set",
            "resolution.nx=200000",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("the run needs about") && err.contains("GB available"), "{err}");
    assert!(t0.elapsed().as_secs() < 30, "refused after {:?}", t0.elapsed());
}
