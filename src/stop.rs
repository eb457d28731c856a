//! Stopping a run from outside, as batch systems do: SIGINT or SIGTERM to any rank, or a file
//! named `STOP` in the output folder. The run notices at the end of a step, writes a
//! checkpoint and exits cleanly; `--restart latest` continues it.

use crate::domain::Domain;
use std::path::Path;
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

/// Why the run must stop, agreed by all ranks (collective; every rank calls it each step):
/// a signal on any rank, or `dir/STOP` seen by rank 0. The STOP file is removed so the
/// continued run does not stop at once.
pub fn requested(domain: &dyn Domain, dir: &Path) -> Option<&'static str> {
    let stop_file = dir.join("STOP");
    let mut code = match RECEIVED.load(Ordering::SeqCst) {
        SIGTERM => 3.0,
        SIGINT => 2.0,
        _ => 0.0,
    };
    let file_seen = domain.rank() == 0 && stop_file.exists();
    if file_seen {
        code = f64::max(code, 1.0);
    }
    let reason = match domain.max(code) {
        c if c >= 3.0 => "SIGTERM",
        c if c >= 2.0 => "SIGINT",
        c if c >= 1.0 => "a STOP file",
        _ => return None,
    };
    if file_seen {
        // Whoever made it may remove it first; either way it is gone.
        let _ = std::fs::remove_file(stop_file);
    }
    Some(reason)
}
