//! What Linux's /proc says of this process, this thread and the machine: peak and file-mapped
//! resident memory, CPU ticks stolen by the hypervisor, time spent waiting for a CPU, memory
//! available. Each reader answers `None` (or 0) where the file is not there.

/// A memory size of this process from /proc/self/status (`VmHWM`, the peak resident set;
/// `RssFile`, the resident pages mapped from files), in bytes; 0 where unknown.
pub fn status_bytes(key: &str) -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(':'))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

/// The machine's cumulative CPU time from the first line of /proc/stat, in clock ticks: (stolen
/// by the hypervisor, all states); None where unknown.
pub fn machine_cpu_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let ticks: Vec<u64> = stat
        .lines()
        .next()?
        .strip_prefix("cpu ")?
        .split_whitespace()
        .map(|t| t.parse().ok())
        .collect::<Option<_>>()?;
    Some((*ticks.get(7)?, ticks.iter().sum()))
}

/// The seconds this thread has waited, ready to run, for a CPU (the second field of Linux
/// /proc/thread-self/schedstat, in ns); None where unknown.
pub fn run_queue_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(stat.split_whitespace().nth(1)?.parse::<u64>().ok()? as f64 * 1e-9)
}

/// Memory available for new work on this machine (bytes; /proc/meminfo `MemAvailable`), or
/// `None` where it cannot be read.
pub fn mem_available() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}
