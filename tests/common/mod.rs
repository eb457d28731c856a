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

pub fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).env_remove(FILE_LOCKING).env_remove(SIMD).output().expect("binary runs")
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
    mpirun_command(n, args).stdout(Stdio::null()).stderr(Stdio::piped()).process_group(0).spawn().expect("mpirun starts")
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
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with(prefix) && n.ends_with(".h5")))
        .collect();
    v.sort();
    v
}

pub fn last_snapshot(dir: &Path) -> PathBuf {
    h5_files(dir, "snap_").pop().expect("a snapshot")
}

/// The datasets of `a` whose contents differ in `b` (h5diff, dataset by dataset in global-id
/// order); every dataset of `a` must exist in `b`.
pub fn differing_datasets(a: &Path, b: &Path) -> Vec<String> {
    let names = hdf5::File::open(a).unwrap().member_names().unwrap();
    assert!(names.len() >= 5, "{}: {names:?}", a.display());
    names
        .into_iter()
        .filter(|ds| {
            let path = format!("/{ds}");
            let out = Command::new("h5diff").args([a.to_str().unwrap(), b.to_str().unwrap(), &path, &path]).output().expect("h5diff runs");
            !out.status.success()
        })
        .collect()
}
