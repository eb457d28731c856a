//! The `thermosph` command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use mpi::collective::CommunicatorCollectives;
use mpi::topology::Communicator;
use std::path::PathBuf;
use thermosph::guards::GuardStop;
use thermosph::{case, driver, params};

#[derive(Parser)]
#[command(name = "thermosph", version, about = "MPI-parallel SPH for thermally driven flow")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a case (under `mpirun -n N` for N ranks).
    Run {
        /// Case file (TOML).
        case: PathBuf,
        /// Output folder for snapshots and summary.json.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Stop after this many steps.
        #[arg(long)]
        max_steps: Option<u64>,
        /// Override a case key, e.g. --set resolution.nx=100 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Continue from a snapshot or checkpoint file, or `latest`: the newest usable one in
        /// the output folder. The case must match the file's in every key outside [run].
        #[arg(long, value_name = "FILE|latest")]
        restart: Option<String>,
        /// Start a new run with the fluid's temperature and velocity mapped from this snapshot
        /// (of the same box, any resolution): Shepard kernel interpolation of its fluid.
        #[arg(long, value_name = "SNAPSHOT", conflicts_with = "restart")]
        init_from: Option<PathBuf>,
        /// Write timing.csv: each step's wall time and time in the decomposition's MPI calls
        /// (halo exchange and refresh, migration, reductions), on every rank.
        #[arg(long)]
        timing: bool,
    },
    /// Validate a case and print the derived parameters without running.
    Check {
        /// Case file (TOML).
        case: PathBuf,
        /// Override a case key (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Print the reference of every case key (type, unit, default, meaning) in Markdown, as in
    /// docs/cases.md.
    Keys {
        /// Print the JSON Schema of a case file instead (for editors that validate TOML).
        #[arg(long)]
        schema: bool,
    },
}

/// The case as parsed, its parameters, its effective TOML (overrides applied) and the file text.
fn load(path: &PathBuf, sets: &[String]) -> Result<(case::Case, params::Params, String, String)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let (c, prm) =
        params::load(&text, sets).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let effective = toml::to_string(&c).context("serialising the case")?;
    Ok((c, prm, effective, text))
}

/// Every heap buffer of 128 KiB or more gets a mapping of its own, returned to the system when
/// it is freed (glibc's `M_MMAP_THRESHOLD`, fixed at its initial value). By default glibc raises
/// the threshold to the size of each such buffer freed, up to 32 MiB, and buffers below it then
/// come from the heap, whose freed middle stays resident: the columns re-allocated when the
/// particles are put back in cell order left holes that took the peak resident memory of 1M
/// particles on 2 ranks from 693 to 818 bytes per particle. A threshold set in the environment
/// (`MALLOC_MMAP_THRESHOLD_`, or `glibc.malloc.mmap_threshold` in `GLIBC_TUNABLES`) is left
/// alone. The program sets it for its whole process, before any particle is made; the library
/// leaves the allocator to its user.
fn map_large_buffers_alone() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_none()
        && !std::env::var("GLIBC_TUNABLES").is_ok_and(|t| t.contains("glibc.malloc.mmap_threshold"))
    {
        extern "C" {
            fn mallopt(param: std::ffi::c_int, value: std::ffi::c_int) -> std::ffi::c_int;
        }
        const M_MMAP_THRESHOLD: std::ffi::c_int = -3;
        // SAFETY: mallopt only changes an allocator setting; it returns 0 if it refused, and
        // then the default stays, which is correct, only less frugal.
        unsafe { mallopt(M_MMAP_THRESHOLD, 128 * 1024) };
    }
}

fn main() {
    let cli = Cli::parse();
    match cli.command {
        Command::Keys { schema } => {
            let text = if schema {
                serde_json::to_string_pretty(&thermosph::keys::schema())
                    .map(|json| json + "\n")
                    .map_err(|e| e.to_string())
            } else {
                thermosph::keys::reference()
            };
            match text {
                Ok(text) => print!("{text}"),
                Err(e) => {
                    eprintln!("error: {e}");
                    std::process::exit(2);
                }
            }
        }
        Command::Check { case, sets } => {
            match thermosph::simd::init().and_then(|isa| Ok((isa, load(&case, &sets)?))) {
                Ok((isa, (c, prm, _, text))) => {
                    print!(
                        "{}",
                        thermosph::check::describe(&c, &prm, &text, &params::set_keys(&sets))
                    );
                    println!("instruction set on this machine: {} (of the search and pair terms; THERMOSPH_SIMD picks a less capable one)", isa.name());
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    std::process::exit(2);
                }
            }
        }
        Command::Run { case, out, max_steps, sets, restart, init_from, timing } => {
            map_large_buffers_alone();
            let universe = mpi::initialize().expect("MPI initialises once");
            install_abort_hook();
            thermosph::stop::install();
            let world = universe.world();
            let rank = world.rank();
            let result = thermosph::simd::init().and_then(|_| load(&case, &sets)).and_then(
                |(_, prm, text, _)| {
                    driver::run(
                        thermosph::domain::Ranks::new(world.duplicate()),
                        prm,
                        text,
                        &driver::RunOptions { out, max_steps, restart, init_from, timing },
                    )
                },
            );
            match result {
                Ok(s) => {
                    if rank == 0 {
                        print!("{}", thermosph::summary::report(&s));
                    }
                }
                Err(e) => match e.downcast_ref::<GuardStop>() {
                    // Every rank stopped together: the ranks that saw the cause report it, and
                    // all have done so before the job ends.
                    Some(stop) => {
                        if stop.cause.is_some() {
                            say(&format!("thermosph: rank {rank}: stopped: {e:#}"));
                        }
                        world.barrier();
                        world.abort(3);
                    }
                    None => {
                        say(&format!("thermosph: rank {rank}: error: {e:#}"));
                        world.abort(1);
                    }
                },
            }
        }
    }
}

/// One line to stderr in a single write, so that mpirun does not interleave it with another
/// rank's line.
fn say(line: &str) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(format!("{line}\n").as_bytes());
}

/// A panic on one rank ends the whole job at once: unwinding would otherwise finalise MPI on
/// that rank while the others wait for it in a collective, and the job would hang.
fn install_abort_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        default(info);
        // SAFETY: MPI is initialised; MPI_Abort does not return.
        unsafe {
            mpi::ffi::MPI_Abort(mpi::ffi::RSMPI_COMM_WORLD, 101);
        }
    }));
}
