//! Stopping a run from outside, as batch systems do: SIGINT or SIGTERM to any rank, or a file
//! named `STOP` in the output folder. The ranks agree at the end of a step, write a
//! checkpoint and exit cleanly; `--restart latest` continues it.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI32, Ordering};

const SIGINT: i32 = 2;
const SIGTERM: i32 = 15;

/// The last signal received (0: none).
static RECEIVED: AtomicI32 = AtomicI32::new(0);

extern "C" {
    /// C library `signal(2)`; std links the C library on every supported target.
    fn signal(signum: i32, handler: extern "C" fn(i32)) -> usize;
}

extern "C" fn on_signal(signum: i32) {
    RECEIVED.store(signum, Ordering::SeqCst);
}

/// Catch SIGINT and SIGTERM from now on: they only set a flag.
pub fn install() {
    for s in [SIGINT, SIGTERM] {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        unsafe {
            signal(s, on_signal);
        }
    }
}

/// This rank's stop request as a step begins: the ranks agree on it in the step's one fused
/// reduction (`Solver::advance_with_stop`), so every rank stops after the same step.
#[derive(Debug)]
pub struct Request {
    /// 3: SIGTERM, 2: SIGINT, 1: a STOP file, 0: none (the largest over the ranks wins).
    code: f64,
    /// `dir/STOP`, where rank 0 saw it.
    stop_file: Option<PathBuf>,
}

impl Request {
    /// A signal received on this rank, or on rank 0 a file `dir/STOP`.
    pub fn observe(rank0: bool, dir: &Path) -> Self {
        let code = match RECEIVED.load(Ordering::SeqCst) {
            SIGTERM => 3.0,
            SIGINT => 2.0,
            _ => 0.0,
        };
        let stop_file = Some(dir.join("STOP")).filter(|f| rank0 && f.exists());
        let code = if stop_file.is_some() { f64::max(code, 1.0) } else { code };
        Self { code, stop_file }
    }

    /// The code this rank puts in the reduction.
    pub fn code(&self) -> f64 {
        self.code
    }

    /// Why the run must stop, given the largest `code` over the ranks. The STOP file is then
    /// removed, so the continued run does not stop at once.
    pub fn agreed(&self, code: f64) -> Option<&'static str> {
        let reason = match code {
            c if c >= 3.0 => "SIGTERM",
            c if c >= 2.0 => "SIGINT",
            c if c >= 1.0 => "a STOP file",
            _ => return None,
        };
        if let Some(f) = &self.stop_file {
            // Whoever made it may remove it first; either way it is gone.
            let _ = std::fs::remove_file(f);
        }
        Some(reason)
    }
}
