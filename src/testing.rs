//! For the tests, unit and integration alike: a check that a test cannot make on this machine
//! (an instruction set the CPU lacks, a program that is not installed) is said on stderr and
//! appended to the file `THERMOSPH_SKIPPED` names, which `scripts/test.sh` counts at the end, so
//! that it never passes unseen.

use std::io::Write;

/// Record that `test` skipped a check, and `why`.
pub fn skipped(test: &str, why: &str) {
    let line = format!("SKIPPED {test}: {why}\n");
    eprint!("{line}");
    if let Some(path) = std::env::var_os("THERMOSPH_SKIPPED") {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .and_then(|mut f| f.write_all(line.as_bytes()))
            .expect("the skip log is writable");
    }
}
