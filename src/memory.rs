//! What a run will need in memory, estimated from the case before any particle is made, against
//! what the machine has: a run too large for its node stops at once with both figures, instead
//! of being killed by the kernel part way through its set-up.

use crate::params::Params;
use crate::setup::particle_counts;

/// Resident bytes a particle, owned or halo: the slope of the peak resident memory of the
/// Boussinesq cavity, the scene with every field, between 100k and 400k particles on one rank
/// (489 bytes), rounded up. Scenes with fewer fields need less.
pub const BYTES_PER_PARTICLE: u64 = 500;

/// Resident bytes a rank needs whatever its particles: the libraries and fixed buffers (the
/// same measurement's intercept, 28 MB, rounded up).
pub const BYTES_PER_RANK: u64 = 32 << 20;

/// The estimated peak resident memory of one rank of a run of `prm` on `ranks` ranks (bytes):
/// its share of the particles plus the halo on either side of its strip.
pub fn estimate_per_rank(prm: &Params, ranks: u64) -> u64 {
    let (fluid, wall) = particle_counts(prm);
    let halo_columns = if ranks > 1 { 2 * (prm.support / prm.dx).ceil() as u64 } else { 0 };
    let column = prm.ny as u64 + 2 * prm.wall_layers as u64;
    let particles = (fluid + wall).div_ceil(ranks) + halo_columns * column;
    particles.saturating_mul(BYTES_PER_PARTICLE).saturating_add(BYTES_PER_RANK)
}

/// `bytes` in GB with three significant figures.
pub fn gigabytes(bytes: u64) -> String {
    format!("{:.3} GB", bytes as f64 / 1e9)
}

/// An error when `local_ranks` ranks of `ranks` on this node would need more than the machine
/// has available.
pub fn check_fits(prm: &Params, ranks: u64, local_ranks: u64) -> anyhow::Result<()> {
    let per_rank = estimate_per_rank(prm, ranks);
    let Some(have) = crate::procfs::mem_available() else { return Ok(()) };
    let need = per_rank.saturating_mul(local_ranks);
    if need > have {
        let (fluid, wall) = particle_counts(prm);
        anyhow::bail!(
            "the run needs about {} a rank ({} particles on {ranks} ranks, about {BYTES_PER_PARTICLE} bytes each), {} for the {local_ranks} ranks on this node, which has {} available: use fewer particles or more nodes",
            gigabytes(per_rank),
            fluid + wall,
            gigabytes(need),
            gigabytes(have)
        );
    }
    Ok(())
}
