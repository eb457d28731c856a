//! Restart files. Every snapshot and every checkpoint holds all fields of every particle (rates
//! and half-step quantities included) in global-id order, and the run state: clock, next time
//! step, the steady test's open window as exact sums, the output schedule. A run continued from
//! one takes exactly the steps the uninterrupted run took, on any rank count.
//!
//! A file is checked before it is used: its format and version, the case it was written by
//! (every key outside `[run]` must agree), the fields the case needs, and a checksum of the data
//! (the wrapping sum over particles of a hash of the particle's record, each 64-bit word mixed
//! in with the splitmix64 finaliser, so every rank can add its block and the order of ranks does
//! not matter). A rank reading a file keeps only its strip's particles and adds its part. A
//! guard's final snapshot (`RunState::stopped_by_guard`) is refused: it is kept for inspection.

use crate::domain::{MpiDomain, Ranks};
use crate::math::DIM;
use crate::particles::{Field, Particles};
use crate::solver::SolverState;
use anyhow::{bail, ensure, Context, Result};
use std::path::{Path, PathBuf};

/// Value of the `format` attribute.
pub const FORMAT: &str = "thermosph restart";
/// Value of the `format_version` attribute this build writes and reads.
pub const FORMAT_VERSION: u64 = 1;

/// The run state a restart file carries (the `state` attribute, JSON).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunState {
    /// The solver's clock and open window.
    pub solver: SolverState,
    /// Simulated time of the next snapshot (s).
    pub next_output: f64,
    /// Snapshots written so far: file name, step, time (s), for numbering and the XDMF index.
    pub snapshots: Vec<(String, u64, f64)>,
    /// Wall time of the run up to this file, over every invocation of a restarted run (s; the
    /// slowest rank's). Files written before it was recorded read as 0.
    #[serde(default)]
    pub wall_seconds: f64,
    /// Whether a guard stopped the run in this state: the final snapshot it leaves is for
    /// inspection, and no run continues from it. Files written before it was recorded read as
    /// false.
    #[serde(default)]
    pub stopped_by_guard: bool,
}

/// A restart file read and checked: this rank's strip of the particles, and the state.
pub struct Restart {
    /// The file.
    pub path: PathBuf,
    /// The strip boundaries, balanced for the particles as the file has them.
    pub cuts: Vec<f64>,
    /// The particles of this rank's strip (all owned), in global-id order.
    pub particles: Particles,
    /// The run state.
    pub state: RunState,
}

/// The splitmix64 finaliser (Steele, Lea & Flood 2014): a bijective 64-bit mix in which every
/// input bit affects every output bit.
fn mix(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// `h` with `bytes` mixed in, one at a time.
fn hash_bytes(h: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(h, |h, &b| mix(h ^ u64::from(b)))
}

/// Checksum contribution of records `width` words wide.
pub fn checksum(records: &[f64], width: usize) -> u64 {
    records
        .chunks_exact(width)
        .map(|rec| rec.iter().fold(0x9e37_79b9_7f4a_7c15u64, |h, w| mix(h ^ w.to_bits())))
        .fold(0u64, u64::wrapping_add)
}

/// Read and check `path` for the case whose effective TOML is `case_text`, which has `count`
/// particles with the fields of `empty` (the case's particles, none of them). Collective over
/// `ranks`: every rank reads the x coordinates and cuts the strips balanced for them, then keeps
/// only its own strip's particles, reading one dataset at a time; the checksum is the sum of the
/// ranks' parts. Whatever happens on a rank, the ranks then make the same two reductions, so they
/// all accept or all reject the file.
pub fn read(
    path: &Path,
    case_text: &str,
    empty: &Particles,
    count: u64,
    ranks: &Ranks,
) -> Result<Restart> {
    let strip = read_strip(path, case_text, empty, count, ranks.size(), ranks.rank());
    let mut sums = [u64::from(strip.is_err()), strip.as_ref().map_or(0, |s| s.checksum_part)];
    ranks.sum_u64(&mut sums);
    // What each rank read of the file's record must be the same, or ranks that see different
    // files under one name could decide differently.
    let same_record = same_on_every_rank(ranks, strip.as_ref().map_or(0, |s| s.record));
    let s = strip?;
    ensure!(sums[0] == 0, "{}: {} other rank(s) could not read it", path.display(), sums[0]);
    ensure!(
        same_record,
        "{}: the ranks read a different checksum or state in it: they do not all see the same file",
        path.display()
    );
    let got = sums[1];
    ensure!(got == s.checksum, "{}: the data's checksum is {got:#018x} but the file records {:#018x}: the file is corrupted", path.display(), s.checksum);
    Ok(Restart { path: path.to_path_buf(), cuts: s.cuts, particles: s.particles, state: s.state })
}

/// Whether every rank passed the same `x` (collective): the largest of x and of !x over the
/// ranks are x and !x only if no rank's x differs.
fn same_on_every_rank(ranks: &Ranks, x: u64) -> bool {
    let mut most = [x, !x];
    ranks.max_u64(&mut most);
    most == [x, !x]
}

/// One rank's reading of a restart file, before the ranks compare.
struct Strip {
    cuts: Vec<f64>,
    particles: Particles,
    state: RunState,
    /// This rank's part of the checksum (`checksum` of its records).
    checksum_part: u64,
    /// The checksum the file records.
    checksum: u64,
    /// The recorded checksum and state text, hashed together: what the ranks compare.
    record: u64,
}

/// The checks and the strip of rank `rank` of `ranks` (see `read`): the transient memory is one
/// dataset at a time (at most 16 bytes a particle) and the x coordinates (8), besides the
/// strip's records and particles.
fn read_strip(
    path: &Path,
    case_text: &str,
    empty: &Particles,
    count: u64,
    ranks: usize,
    rank: usize,
) -> Result<Strip> {
    let f = hdf5::File::open(path).map_err(|e| {
        anyhow::anyhow!("{}: not a readable HDF5 file ({e}); it may be truncated", path.display())
    })?;
    let (state, state_text) = read_state(&f, path, case_text)?;
    let file = Datasets { f: &f, path, count, fields: empty.fields() };
    let xs: Vec<f64> = file.words(Field::Position, DIM)?.into_iter().step_by(DIM).collect();
    let bad = xs.iter().filter(|x| !x.is_finite()).count();
    ensure!(
        bad == 0,
        "{}: {bad} particles have a non-finite position, so the strips cannot be cut",
        path.display()
    );
    let cuts = MpiDomain::balanced_cuts(xs.clone(), ranks);
    let (lo, hi) = MpiDomain::strip_of(&cuts, rank);
    let keep: Vec<bool> = xs.into_iter().map(|x| x >= lo && x < hi).collect();
    let records = file.kept_records(empty, &keep)?;
    let checksum = attr_u64(&f, path, "checksum")?;
    let mut particles = empty.clone();
    particles.push_packed(&records, &file.fields);
    particles.n_owned = particles.len();
    Ok(Strip {
        cuts,
        particles,
        state,
        checksum_part: self::checksum(&records, empty.width(&file.fields)),
        checksum,
        record: hash_bytes(checksum, state_text.as_bytes()),
    })
}

/// The error of a file without the attribute `name`.
fn no_attribute(path: &Path, name: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: not a thermosph snapshot or checkpoint: no `{name}` attribute",
        path.display()
    )
}

/// Text attribute `name` of the snapshot or checkpoint `f` at `path` (restarts and
/// `init_from` read them).
pub(crate) fn attr_text(f: &hdf5::File, path: &Path, name: &str) -> Result<String> {
    let a = f.attr(name).map_err(|_| no_attribute(path, name))?;
    let v: hdf5::types::VarLenUnicode = a
        .read_scalar()
        .with_context(|| format!("{}: reading attribute `{name}`", path.display()))?;
    Ok(v.as_str().to_string())
}

/// Integer attribute `name` of the file `f` at `path`.
fn attr_u64(f: &hdf5::File, path: &Path, name: &str) -> Result<u64> {
    f.attr(name).and_then(|a| a.read_scalar::<u64>()).map_err(|_| no_attribute(path, name))
}

/// The file's format, version and case checked, and its run state with the state's text.
fn read_state(f: &hdf5::File, path: &Path, case_text: &str) -> Result<(RunState, String)> {
    let format = attr_text(f, path, "format")?;
    ensure!(format == FORMAT, "{}: format is {format:?}, not {FORMAT:?}", path.display());
    let version = attr_u64(f, path, "format_version")?;
    ensure!(
        version == FORMAT_VERSION,
        "{}: format version {version}; this thermosph reads version {FORMAT_VERSION}",
        path.display()
    );
    same_case(&attr_text(f, path, "case")?, case_text)
        .with_context(|| format!("{} was written by another case", path.display()))?;
    let state_text = attr_text(f, path, "state")?;
    let state: RunState = serde_json::from_str(&state_text)
        .with_context(|| format!("{}: the `state` attribute", path.display()))?;
    ensure!(!state.stopped_by_guard, "{}: a guard stopped the run in this state, after step {}: it is kept for inspection, not to continue from", path.display(), state.solver.step);
    Ok((state, state_text))
}

/// The particle datasets of an open restart file of `count` particles, for a case with `fields`.
struct Datasets<'a> {
    f: &'a hdf5::File,
    path: &'a Path,
    count: u64,
    fields: Vec<Field>,
}

impl Datasets<'_> {
    /// Dataset `field`, whole, as f64 words (integers bit for bit), `width` words a particle.
    fn words(&self, field: Field, width: usize) -> Result<Vec<f64>> {
        let (name, path) = (field.name(), self.path);
        let ds = self.f.dataset(name).map_err(|_| {
            let expected: Vec<&str> = self.fields.iter().map(|f| f.name()).collect();
            anyhow::anyhow!("{}: no dataset `{name}`; this case needs {expected:?}", path.display())
        })?;
        let words: Vec<f64> = match field {
            Field::Gid => ds.read_raw::<u64>().map(|v| v.into_iter().map(f64::from_bits).collect()),
            Field::Kind => ds.read_raw::<u8>().map(|v| v.into_iter().map(f64::from).collect()),
            _ => ds.read_raw::<f64>(),
        }
        .with_context(|| format!("{}: reading dataset `{name}`", path.display()))?;
        let needed = self.count * width as u64;
        ensure!(
            words.len() as u64 == needed,
            "{}: dataset `{name}` holds {} values, this case needs {needed}",
            path.display(),
            words.len()
        );
        Ok(words)
    }

    /// The records (every field, in `fields` order, as `empty` packs them) of the particles
    /// `keep` marks, read one dataset at a time.
    fn kept_records(&self, empty: &Particles, keep: &[bool]) -> Result<Vec<f64>> {
        let mine = keep.iter().filter(|&&k| k).count();
        let width = empty.width(&self.fields);
        let mut records = vec![0.0f64; mine * width];
        let mut offset = 0;
        for &field in &self.fields {
            let w = empty.column(field).expect("listed field").width();
            let words = self.words(field, w)?;
            let kept = words.chunks_exact(w).zip(keep).filter(|(_, &k)| k).map(|(chunk, _)| chunk);
            for (record, chunk) in records.chunks_exact_mut(width).zip(kept) {
                record[offset..offset + w].copy_from_slice(chunk);
            }
            offset += w;
        }
        Ok(records)
    }
}

/// The restart files in `dir` (snapshots and checkpoints), newest step first.
fn candidates(dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if !(name.ends_with(".h5")
            && (name.starts_with("snap_") || name.starts_with("checkpoint_")))
        {
            continue;
        }
        let step =
            hdf5::File::open(&path).and_then(|f| f.attr("step")?.read_scalar::<u64>()).unwrap_or(0);
        found.push((step, path));
    }
    found.sort_by(|a, b| b.cmp(a));
    Ok(found)
}

/// The newest restart file in `dir` that passes every check; the ones skipped on the way are
/// returned with the reason.
pub fn latest(
    dir: &Path,
    case_text: &str,
    empty: &Particles,
    count: u64,
    ranks: &Ranks,
) -> Result<(Restart, Vec<String>)> {
    // Every rank must see the same files, in the same order, or they would read different ones.
    let found = candidates(dir);
    let print = found.as_ref().map_or(u64::MAX, |list| {
        list.iter().fold(0, |h, (step, path)| {
            hash_bytes(mix(h ^ step), path.as_os_str().as_encoded_bytes())
        })
    });
    let same = same_on_every_rank(ranks, print);
    let found = found?;
    ensure!(same, "the ranks see different restart files in {}: a run continues only from a folder they all share", dir.display());
    let mut skipped = Vec::new();
    for (_, path) in found {
        match read(&path, case_text, empty, count, ranks) {
            Ok(r) => return Ok((r, skipped)),
            Err(e) => skipped.push(format!("{e:#}")),
        }
    }
    bail!(
        "no usable snapshot or checkpoint in {}{}",
        dir.display(),
        skipped.iter().map(|s| format!("\n  skipped: {s}")).collect::<String>()
    )
}

/// Every key outside `[run]` of the case that wrote the file must equal this case's.
fn same_case(stored: &str, current: &str) -> Result<()> {
    let flat = |text: &str| -> Result<Vec<(String, String)>> {
        let table: toml::Table = text.parse().context("parsing the case text")?;
        let mut out = Vec::new();
        flatten("", &toml::Value::Table(table), &mut out);
        out.retain(|(k, _)| !k.starts_with("run."));
        Ok(out)
    };
    let (there, here) = (flat(stored)?, flat(current)?);
    let lookup = |v: &[(String, String)], k: &str| {
        v.iter().find(|(key, _)| key == k).map(|(_, x)| x.clone())
    };
    let mut keys: Vec<&String> = there.iter().chain(here.iter()).map(|(k, _)| k).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        let (a, b) = (lookup(&there, k), lookup(&here, k));
        if a != b {
            let show = |v: Option<String>| v.unwrap_or_else(|| "not set".into());
            bail!("key {k} is {} there and {} here", show(a), show(b));
        }
    }
    Ok(())
}

fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<(String, String)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, x, out);
            }
        }
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksum_ignores_record_order_and_sees_one_flipped_bit() {
        let recs = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let swapped = [4.0, 5.0, 6.0, 1.0, 2.0, 3.0];
        assert_eq!(checksum(&recs, 3), checksum(&swapped, 3));
        let mut flipped = recs;
        flipped[4] = f64::from_bits(flipped[4].to_bits() ^ 1);
        assert_ne!(checksum(&recs, 3), checksum(&flipped, 3));
        // Records are hashed whole: moving a word between records changes the sum.
        assert_ne!(checksum(&recs, 3), checksum(&[1.0, 2.0, 6.0, 4.0, 5.0, 3.0], 3));
    }

    #[test]
    fn another_case_is_named_by_its_first_differing_key() {
        let a = "[resolution]\nnx = 30\n[run]\nend_time = 1.0\n";
        assert!(same_case(a, "[resolution]\nnx = 30\n[run]\nend_time = 5.0\n").is_ok());
        let e = same_case(a, "[resolution]\nnx = 70\n").unwrap_err().to_string();
        assert!(e.contains("resolution.nx is 30 there and 70 here"), "{e}");
    }
}
