//! Helpers shared by the tests that drive the binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

pub const BIN: &str = env!("CARGO_BIN_EXE_thermosph");

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn case(name: &str) -> String {
    root().join("cases").join(name).to_str().unwrap().to_string()
}

/// The binary without mpirun (one rank), in the environment of a real run (see `FILE_LOCKING`
/// and `SIMD`).
fn binary(args: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.args(args).env_remove(FILE_LOCKING).env_remove(SIMD);
    c
}

pub fn run(args: &[&str]) -> Output {
    binary(args).output().expect("binary runs")
}

/// The binary started without mpirun (one rank) in the background, in its own process group,
/// output discarded.
pub fn spawn(args: &[&str]) -> Child {
    use std::os::unix::process::CommandExt;
    binary(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .expect("binary starts")
}

/// `scripts/test.sh` runs the tests with HDF5 file locking off in the test process (this
/// variable FALSE) and removes it for the code under test, which locks its files as in a real
/// run. The HDF5 library opens files without close-on-exec, so a file a test has open, while
/// another test starts a run, stays open in that run's processes after the test closes it, and
/// with it the file's lock: a later run then could not open it ("unable to lock file").
const FILE_LOCKING: &str = "HDF5_USE_FILE_LOCKING";

/// The runs under test choose their instruction set themselves unless a test sets this
/// (`mpirun_with`), whatever the shell that started the tests exported.
const SIMD: &str = "THERMOSPH_SIMD";

fn mpirun_command(n: usize, args: &[&str]) -> Command {
    mpirun_command_with(n, &[], args)
}

fn mpirun_command_with(n: usize, envs: &[(&str, &str)], args: &[&str]) -> Command {
    let mut c = Command::new("timeout");
    c.arg("300")
        .args(["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", &n.to_string(), BIN])
        .args(args)
        .env_remove(FILE_LOCKING)
        .env_remove(SIMD)
        .env("OMPI_MCA_btl", "self,vader")
        .env("OMPI_MCA_pml", "ob1")
        .env("OMPI_MCA_btl_vader_single_copy_mechanism", "none")
        .envs(envs.iter().copied());
    c
}

/// `mpirun -n N thermosph ...` with a timeout, so that a hung collective fails the test.
pub fn mpirun(n: usize, args: &[&str]) -> Output {
    mpirun_command(n, args).output().expect("mpirun runs")
}

/// `mpirun` with extra environment variables (the ranks inherit them).
pub fn mpirun_with(n: usize, envs: &[(&str, &str)], args: &[&str]) -> Output {
    mpirun_command_with(n, envs, args).output().expect("mpirun runs")
}

/// `mpirun` started in the background (its own process group), output discarded.
pub fn mpirun_spawn(n: usize, args: &[&str]) -> Child {
    use std::os::unix::process::CommandExt;
    mpirun_command(n, args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .expect("mpirun starts")
}

/// `mpirun` that must succeed; returns its stderr.
pub fn mpirun_ok(n: usize, args: &[&str]) -> String {
    let out = mpirun(n, args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "mpirun -n {n} {args:?} failed:\n{err}");
    err
}

pub fn tmp(name: &str) -> PathBuf {
    static COUNT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = COUNT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let d = std::env::temp_dir().join(format!("thermosph-test-{}-{name}-{k}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// The files of `dir` whose names start with `prefix` and end in .h5, sorted.
pub fn h5_files(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(prefix) && n.ends_with(".h5"))
        })
        .collect();
    v.sort();
    v
}

pub fn last_snapshot(dir: &Path) -> PathBuf {
    h5_files(dir, "snap_").pop().expect("a snapshot")
}

/// How the datasets of two HDF5 files differ, one line each: a dataset in one file and not the
/// other, a different shape, element type or any bit of the contents (in the stored order,
/// which for snapshots is global-id order). Empty when every dataset is the same both ways.
/// Groups are walked; `a` must hold at least one dataset, so that two empty files do not pass.
pub fn differing_datasets(a: &Path, b: &Path) -> Vec<String> {
    let open = |p: &Path| hdf5::File::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let (fa, fb) = (open(a), open(b));
    let (na, nb) = (dataset_paths(&fa, "/"), dataset_paths(&fb, "/"));
    assert!(!na.is_empty(), "{}: no datasets", a.display());
    let mut diff: Vec<String> = na
        .iter()
        .filter(|n| !nb.contains(n))
        .map(|n| format!("{n}: only in {}", a.display()))
        .collect();
    diff.extend(
        nb.iter().filter(|n| !na.contains(n)).map(|n| format!("{n}: only in {}", b.display())),
    );
    for name in na.iter().filter(|n| nb.contains(n)) {
        let (da, db) = (fa.dataset(name).unwrap(), fb.dataset(name).unwrap());
        let (ta, tb) = (
            da.dtype().unwrap().to_descriptor().unwrap(),
            db.dtype().unwrap().to_descriptor().unwrap(),
        );
        if da.shape() != db.shape() {
            diff.push(format!("{name}: shape {:?} against {:?}", da.shape(), db.shape()));
        } else if ta != tb {
            diff.push(format!("{name}: type {ta:?} against {tb:?}"));
        } else if let Some(k) = first_differing_element(&da, &db, &ta) {
            diff.push(format!("{name}: element {k} differs"));
        }
    }
    diff
}

/// The paths of every dataset under `group`, sorted.
fn dataset_paths(group: &hdf5::Group, prefix: &str) -> Vec<String> {
    let mut paths = Vec::new();
    for name in group.member_names().unwrap() {
        let path = format!("{prefix}{name}");
        match group.group(&name) {
            Ok(g) => paths.extend(dataset_paths(&g, &format!("{path}/"))),
            Err(_) => paths.push(path),
        }
    }
    paths.sort();
    paths
}

/// The index of the first element whose bits differ between two datasets of the same shape and
/// element type `t` (floats are compared by their bits, so -0.0 and 0.0 differ and a NaN equals
/// only the same NaN).
fn first_differing_element(
    a: &hdf5::Dataset,
    b: &hdf5::Dataset,
    t: &hdf5::types::TypeDescriptor,
) -> Option<usize> {
    use hdf5::types::{FloatSize, IntSize, TypeDescriptor as T};
    fn first<E: hdf5::H5Type, K: PartialEq>(
        a: &hdf5::Dataset,
        b: &hdf5::Dataset,
        key: impl Fn(&E) -> K,
    ) -> Option<usize> {
        let (va, vb) = (a.read_raw::<E>().unwrap(), b.read_raw::<E>().unwrap());
        va.iter().zip(&vb).position(|(x, y)| key(x) != key(y))
    }
    match t {
        T::Float(FloatSize::U8) => first::<f64, _>(a, b, |x| x.to_bits()),
        T::Float(FloatSize::U4) => first::<f32, _>(a, b, |x| x.to_bits()),
        T::Unsigned(IntSize::U1) => first::<u8, _>(a, b, |x| *x),
        T::Unsigned(IntSize::U4) => first::<u32, _>(a, b, |x| *x),
        T::Unsigned(IntSize::U8) => first::<u64, _>(a, b, |x| *x),
        T::Integer(IntSize::U4) => first::<i32, _>(a, b, |x| *x),
        T::Integer(IntSize::U8) => first::<i64, _>(a, b, |x| *x),
        other => panic!("{}: no bitwise comparison for element type {other:?}", a.name()),
    }
}
