//! `thermosph run --init-from SNAPSHOT`: the fluid's temperature and velocity mapped from
//! another run's snapshot. A constant field maps exactly, a linear one to within the stated
//! error, 1 and 3 ranks start bitwise alike, a 30 x 30 cavity started from a steady 20 x 20 one
//! reaches steady state in fewer steps than from rest, and bad inputs are refused by name.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const RA1E4: &str = "cavity_ra1e4_boussinesq.toml";

/// `thermosph run` of the Ra = 1e4 cavity at `nx` x `nx` into `out`, with `--set`s `extra`
/// and the flags `flags`.
fn cavity_args(nx: usize, out: &Path, extra: &[&str], flags: &[&str]) -> Vec<String> {
    let mut a = vec!["run".to_string(), case(RA1E4), "--out".into(), out.display().to_string()];
    a.extend(["--set".to_string(), format!("resolution.nx={nx}")]);
    for s in extra {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    a.extend(flags.iter().map(|f| f.to_string()));
    a
}

/// Run it on `ranks` ranks; its stderr.
fn run_cavity(ranks: usize, nx: usize, out: &Path, extra: &[&str], flags: &[&str]) -> String {
    let a = cavity_args(nx, out, extra, flags);
    mpirun_ok(ranks, &a.iter().map(String::as_str).collect::<Vec<_>>())
}

/// The final snapshot of the Ra = 1e4 cavity at 20 x 20 run to steady state (made once).
fn steady_20() -> &'static Path {
    static SNAP: OnceLock<PathBuf> = OnceLock::new();
    SNAP.get_or_init(|| {
        let out = tmp("steady20");
        run_cavity(1, 20, &out, &[], &[]);
        assert_eq!(summary(&out)["steady"], true, "the 20 x 20 source reached steady state");
        last_snapshot(&out)
    })
}

/// The step-0 snapshot of the cavity at `nx` x `nx` with temperature `t(x, y)` and velocity
/// `v(x, y)` written into every particle.
fn written_field(
    nx: usize,
    t: impl Fn(f64, f64) -> f64,
    v: impl Fn(f64, f64) -> [f64; 2],
) -> PathBuf {
    let out = tmp(&format!("field{nx}"));
    run_cavity(1, nx, &out, &[], &["--max-steps", "0"]);
    let snap = out.join("snap_000000.h5");
    let f = hdf5::File::open_rw(&snap).unwrap();
    let pos: Vec<f64> = f.dataset("position").unwrap().read_raw().unwrap();
    let temp: Vec<f64> = pos.chunks_exact(2).map(|r| t(r[0], r[1])).collect();
    let vel: Vec<f64> = pos.chunks_exact(2).flat_map(|r| v(r[0], r[1])).collect();
    f.dataset("temperature").unwrap().write_raw(&temp).unwrap();
    f.dataset("velocity").unwrap().write_raw(&vel).unwrap();
    snap
}

/// Fields of an HDF5 snapshot: kind, position (x, y), temperature, internal energy, velocity.
struct Fields {
    kind: Vec<u8>,
    pos: Vec<[f64; 2]>,
    temp: Vec<f64>,
    energy: Vec<f64>,
    vel: Vec<[f64; 2]>,
}

fn fields(snap: &Path) -> Fields {
    let f = hdf5::File::open(snap).unwrap();
    let pairs = |name: &str| -> Vec<[f64; 2]> {
        let v: Vec<f64> = f.dataset(name).unwrap().read_raw().unwrap();
        v.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
    };
    let words = |name: &str| -> Vec<f64> { f.dataset(name).unwrap().read_raw().unwrap() };
    Fields {
        kind: f.dataset("kind").unwrap().read_raw().unwrap(),
        pos: pairs("position"),
        temp: words("temperature"),
        energy: words("internal_energy"),
        vel: pairs("velocity"),
    }
}

/// The new run's first snapshot (step 0, the mapped fields) of the cavity at `nx` x `nx`
/// started from `source` on `ranks` ranks; and its folder.
fn mapped(ranks: usize, nx: usize, source: &Path, steps: u64) -> (Fields, PathBuf) {
    let out = tmp(&format!("mapped{nx}"));
    let from = source.display().to_string();
    let msg = run_cavity(
        ranks,
        nx,
        &out,
        &[],
        &["--init-from", &from, "--max-steps", &steps.to_string()],
    );
    assert!(msg.contains(&format!("initialized from {from}")), "{msg}");
    assert_eq!(summary(&out)["initialized_from"], from.as_str());
    (fields(&out.join("snap_000000.h5")), out)
}

/// Shepard interpolation is exact for a constant field: every new fluid particle has the
/// constant temperature (and cp T energy) and velocity bit for bit; the walls are the case's.
#[test]
fn a_constant_field_maps_exactly() {
    let (t0, v0) = (0.3173, [1.5e-5, -2.5e-5]);
    let snap = written_field(12, |_, _| t0, |_, _| v0);
    let (m, _) = mapped(1, 17, &snap, 0);
    let fluid: Vec<usize> = (0..m.kind.len()).filter(|&i| m.kind[i] == 0).collect();
    assert_eq!(fluid.len(), 17 * 17);
    for &i in &fluid {
        assert_eq!(m.temp[i], t0, "temperature of particle {i}");
        assert_eq!(m.energy[i], 4182.0 * t0, "energy of particle {i}");
        assert_eq!(m.vel[i], v0, "velocity of particle {i}");
    }
    // The walls are the case's. At step 0 a wall particle holds either the wall model's value
    // from the fluid next to it, as in the case started from rest at t0, or, where the model
    // sets none, the case's initial temperature (0.5 K), as in the case from rest.
    let rest_t0 = tmp("rest17t0");
    let t_init = format!("thermal.initial_temperature={t0}");
    run_cavity(1, 17, &rest_t0, &[&t_init], &["--max-steps", "0"]);
    let r0 = fields(&rest_t0.join("snap_000000.h5"));
    assert_eq!((&m.kind, &m.pos), (&r0.kind, &r0.pos));
    for i in (0..m.kind.len()).filter(|&i| m.kind[i] != 0) {
        let kept = m.temp[i] == 0.5 && r0.temp[i] == t0;
        assert!(
            m.temp[i] == r0.temp[i] || kept,
            "wall particle {i}: {} against {}",
            m.temp[i],
            r0.temp[i]
        );
    }
}

/// T = 0.2 + 0.6 x and v = (0, 1e-5 x) from 20 x 20 onto 30 x 30: within 1e-3 of the exact
/// values (relative to their range 0.6 and 1e-5) away from the walls (farther than the source's
/// support 2.6 dx = 0.13), and within 0.05 of it everywhere: next to a wall the source
/// particles lie on one side only, and the Shepard average is biased by up to about the
/// gradient times the support.
#[test]
fn a_linear_field_maps_within_the_stated_error() {
    let snap = written_field(20, |x, _| 0.2 + 0.6 * x, |x, _| [0.0, 1e-5 * x]);
    let (m, _) = mapped(2, 30, &snap, 0);
    let (mut inner, mut all) = (0.0f64, 0.0f64);
    for i in (0..m.kind.len()).filter(|&i| m.kind[i] == 0) {
        let [x, y] = m.pos[i];
        let e = ((m.temp[i] - (0.2 + 0.6 * x)) / 0.6)
            .abs()
            .max((m.vel[i][1] / 1e-5 - x).abs())
            .max(m.vel[i][0].abs());
        all = all.max(e);
        if x.min(1.0 - x).min(y).min(1.0 - y) > 0.13 {
            inner = inner.max(e);
        }
    }
    eprintln!("linear field: largest relative error {inner:.3e} inside, {all:.3e} everywhere");
    assert!(inner < 1e-3, "inside: {inner:e}");
    assert!(all < 0.05, "everywhere: {all:e}");
}

/// The mapped start on 1 and on 3 ranks: the same snapshot at step 0 and after 20 steps, bit
/// for bit, and the same results in summary.json.
#[test]
fn one_and_three_ranks_start_bitwise_alike() {
    let source = steady_20();
    let (_, one) = mapped(1, 30, source, 20);
    let (_, three) = mapped(3, 30, source, 20);
    for snap in ["snap_000000.h5", "snap_000001.h5"] {
        let diff = differing_datasets(&one.join(snap), &three.join(snap));
        assert!(diff.is_empty(), "{snap}: {diff:?}");
    }
    let (a, b) = (summary(&one), summary(&three));
    for key in
        ["steps", "time", "nu_hot", "nu_cold", "history", "energy_budget", "initialized_from"]
    {
        assert_eq!(a[key], b[key], "{key}");
    }
}

/// The Ra = 1e4 cavity at 30 x 30 from the steady 20 x 20 one against from rest, both to steady
/// state with windows of 35000 s (half the default, so that the windows resolve the difference):
/// fewer steps from the coarse run (at the time of writing 4986 against 8701).
#[test]
fn a_start_from_a_coarser_steady_run_is_steady_in_fewer_steps() {
    let window = "run.steady_window=35000";
    let rest = tmp("rest30");
    run_cavity(1, 30, &rest, &[window], &[]);
    let from = tmp("from30");
    let source = steady_20().display().to_string();
    run_cavity(1, 30, &from, &[window], &["--init-from", &source]);
    let (r, f) = (summary(&rest), summary(&from));
    assert_eq!((r["steady"].as_bool(), f["steady"].as_bool()), (Some(true), Some(true)));
    let (rs, fs) = (r["steps"].as_u64().unwrap(), f["steps"].as_u64().unwrap());
    eprintln!(
        "30 x 30 to steady state: {rs} steps from rest (Nu {}), {fs} from 20 x 20 (Nu {})",
        r["nu_hot"], f["nu_hot"]
    );
    assert!(fs < rs, "from 20 x 20: {fs} steps, from rest: {rs}");
    let rel = (f["nu_hot"].as_f64().unwrap() / r["nu_hot"].as_f64().unwrap() - 1.0).abs();
    assert!(rel < 0.01, "Nu {} from 20 x 20 against {} from rest", f["nu_hot"], r["nu_hot"]);
}

/// The error of a run started from `source` with the `--set`s `extra` on `ranks` ranks, which
/// must fail.
fn refused(ranks: usize, source: &str, extra: &[&str], flags: &[&str]) -> String {
    let mut f = vec!["--init-from", source, "--max-steps", "0"];
    f.extend(flags);
    let a = cavity_args(12, &tmp("refused"), extra, &f);
    let out = mpirun(ranks, &a.iter().map(String::as_str).collect::<Vec<_>>());
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "--init-from {source} {extra:?} was accepted");
    err
}

/// Missing and unreadable files, another box and a snapshot without the temperature are
/// refused with the file's name and what differs, on every rank at once; `--restart` with it
/// is refused by the command line.
#[test]
fn bad_sources_are_refused_by_name() {
    let dir = tmp("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.h5").display().to_string();
    let err = refused(2, &missing, &[], &[]);
    assert!(err.contains(&missing) && err.contains("cannot open"), "{err}");
    let text = dir.join("text.h5");
    std::fs::write(&text, "not HDF5").unwrap();
    let text = text.display().to_string();
    let err = refused(2, &text, &[], &[]);
    assert!(err.contains(&text) && err.contains("not a readable HDF5 file"), "{err}");
    let snap = written_field(12, |_, _| 0.5, |_, _| [0.0; 2]).display().to_string();
    let err = refused(2, &snap, &["geometry.width=1.5"], &[]);
    assert!(
        err.contains(&snap) && err.contains("1 m x 1 m box") && err.contains("1.5 m x 1 m"),
        "{err}"
    );
    let lid = tmp("lid");
    mpirun_ok(
        1,
        &[
            "run",
            &case("lid_driven_re100.toml"),
            "--out",
            lid.to_str().unwrap(),
            "--max-steps",
            "0",
            "--set",
            "resolution.nx=12",
        ],
    );
    let lid = lid.join("snap_000000.h5").display().to_string();
    let err = refused(1, &lid, &[], &[]);
    assert!(err.contains(&lid) && err.contains("no `temperature` dataset"), "{err}");
    let err = refused(1, &snap, &[], &["--restart", "latest"]);
    assert!(err.contains("--init-from") && err.contains("--restart"), "{err}");
}
