//! Progress line on rank 0 (step, simulated time, dt, Nu, ETA), shown only when standard error
//! is a terminal and refreshed at most twice a second.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Progress display state.
pub struct Progress {
    on: bool,
    start: Instant,
    last: Instant,
    end_time: f64,
    max_steps: u64,
}

impl Progress {
    /// Shown when `root` and standard error is a terminal.
    pub fn new(root: bool, end_time: f64, max_steps: u64) -> Self {
        let now = Instant::now();
        Self {
            on: root && std::io::stderr().is_terminal(),
            start: now,
            last: now,
            end_time,
            max_steps,
        }
    }

    /// Redraw if due.
    pub fn update(&mut self, step: u64, time: f64, dt: f64, nu: Option<f64>) {
        if !self.on || self.last.elapsed() < Duration::from_millis(500) {
            return;
        }
        self.last = Instant::now();
        let frac = (time / self.end_time).max(step as f64 / self.max_steps as f64).clamp(1e-9, 1.0);
        let elapsed = self.start.elapsed().as_secs_f64();
        let eta = elapsed * (1.0 - frac) / frac;
        let nu = nu.map_or("-".to_string(), |n| format!("{n:.4}"));
        eprint!(
            "\rstep {step:>9}  t {time:.4e} s  dt {dt:.3e} s  Nu {nu}  ETA {:.0} s (at most)   ",
            eta
        );
        let _ = std::io::stderr().flush();
    }

    /// End the line.
    pub fn finish(&self) {
        if self.on {
            eprintln!();
        }
    }
}
