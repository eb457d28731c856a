//! Domain decomposition: strips along x, one per rank, with halo copies of the neighbours within
//! the kernel support and migration of particles that cross a strip boundary. This is the only
//! code that touches MPI, besides its start and abort in `main.rs`. `SerialDomain` is the same
//! contract on one process without MPI (tests, tools).
//!
//! `Ranks` holds the communicator: the decomposition (`MpiDomain`) is built on it and hands it
//! out (`MpiDomain::ranks`) for the collectives of restart reading and parallel output, which
//! take it, never a raw communicator. It offers only what they need: rank and size, sums and
//! maxima of a few words, a barrier, the all-to-all of the writer's redistribution, and the
//! creation of an HDF5 file opened by every rank over MPI-IO. Restart reading happens before
//! the strips exist (their cuts come from the file), so the driver holds the `Ranks` until it
//! builds the domain.

use crate::exact_sum::ExactSum;
use crate::particles::{Field, Particles};
use mpi::collective::{CommunicatorCollectives, SystemOperation};
use mpi::point_to_point::{Destination, Source};
use mpi::topology::{Communicator, SimpleCommunicator};
use mpi::traits::AsRaw;
use std::cell::Cell;
use std::path::Path;
use std::time::{Duration, Instant};

/// What the solver needs from a decomposition.
pub trait Domain {
    /// This rank (0-based).
    fn rank(&self) -> usize;
    /// Number of ranks.
    fn size(&self) -> usize;
    /// Move owned particles that left this strip to their new owner with every field present,
    /// then rebuild the halo with `halo` (in the order of `Particles::fields`; the halo
    /// copies' other fields are zero until refreshed).
    fn exchange(&mut self, p: &mut Particles, halo: &[Field]) -> anyhow::Result<()>;
    /// Refresh `fields` of the halo copies from their owners.
    fn refresh_halo(&mut self, p: &mut Particles, fields: &[Field]);
    /// Global maxima of every entry of `xs`, in place, in one reduction (a step fuses its
    /// flags and maxima into one call; a minimum is the maximum of the negative).
    fn max_all(&self, xs: &mut [f64]);
    /// Global sums, exact and independent of rank count and order.
    fn sum_exact(&self, sums: &mut [ExactSum]);
    /// Global sum of counts.
    fn sum_count(&self, x: u64) -> u64;
    /// All ranks' `words` concatenated in rank order, on rank 0 (empty elsewhere).
    fn gather_root(&self, words: &[f64]) -> Vec<f64>;
    /// Halo words sent by this rank since the start (for profiling).
    fn halo_words(&self) -> u64;
    /// Owned-particle load: (largest count on a rank)/(mean count) - 1.
    fn imbalance(&self, n_owned: usize) -> f64;
    /// Set the halo width (m) of the next exchanges: the kernel support at first, the support
    /// plus the neighbour-list skin for lists kept across steps. Between exchanges the halo
    /// copies stay where the exchange placed them (`refresh_halo` keeps them current) and no
    /// particle migrates.
    fn set_halo_width(&mut self, _width: f64) {}
    /// The narrowest strip (m), the same on every rank: a halo, which comes from the
    /// neighbouring strips only, is no wider.
    fn narrowest_strip(&self) -> f64 {
        f64::INFINITY
    }
    /// Re-cut the strips for equal counts of the particles as they are now and move every owned
    /// particle to its new owner (the halo is dropped; the next exchange rebuilds it). Returns
    /// false, changing nothing, when the balanced strips would be narrower than the kernel
    /// support.
    fn rebalance(&mut self, p: &mut Particles) -> bool;
}

/// The narrowest of the inner strips between `cuts` (the outer ones are open).
fn narrowest(cuts: &[f64]) -> f64 {
    cuts.windows(2).map(|w| w[1] - w[0]).fold(f64::INFINITY, f64::min)
}

/// Where each rank's block starts in a buffer of blocks of `counts` words, in rank order.
fn displacements(counts: &[i32]) -> Vec<i32> {
    counts
        .iter()
        .scan(0, |start, &c| {
            let d = *start;
            *start += c;
            Some(d)
        })
        .collect()
}

/// The ranks of a run, for the collectives that are not the decomposition's own (see the module
/// documentation). Not timed in `MpiDomain::communication_time`.
pub struct Ranks {
    comm: SimpleCommunicator,
}

impl Ranks {
    /// The ranks of `comm`.
    pub fn new(comm: SimpleCommunicator) -> Self {
        Self { comm }
    }

    /// This rank (0-based).
    pub fn rank(&self) -> usize {
        self.comm.rank() as usize
    }

    /// Number of ranks.
    pub fn size(&self) -> usize {
        self.comm.size() as usize
    }

    /// Number of the ranks on this rank's node (collective).
    pub fn on_this_node(&self) -> usize {
        self.comm.split_shared(0).size() as usize
    }

    /// Global sums of every entry of `xs`, in place (collective).
    pub fn sum_u64(&self, xs: &mut [u64]) {
        let mine = xs.to_vec();
        self.comm.all_reduce_into(&mine[..], xs, SystemOperation::sum());
    }

    /// Global maxima of every entry of `xs`, in place (collective).
    pub fn max_u64(&self, xs: &mut [u64]) {
        let mine = xs.to_vec();
        self.comm.all_reduce_into(&mine[..], xs, SystemOperation::max());
    }

    /// Global maximum (collective).
    pub fn max_f64(&self, x: f64) -> f64 {
        let mut r = 0.0;
        self.comm.all_reduce_into(&x, &mut r, SystemOperation::max());
        r
    }

    /// Wait for every rank.
    pub fn barrier(&self) {
        self.comm.barrier();
    }

    /// Create `path` for writing by every rank at once, with MPI-IO file access over these
    /// ranks (collective).
    pub fn create_file(&self, path: &Path) -> hdf5::Result<hdf5::File> {
        hdf5::File::with_options().with_fapl(|p| p.mpio(self.comm.as_raw(), None)).create(path)
    }

    /// Send `per_rank[r]` to rank r, all ranks at once; returns what this rank received, in
    /// rank order (collective). The blocks are freed once copied into the send buffer, so at
    /// most two copies of the data are held at a time.
    pub fn all_to_all_words(&self, per_rank: Vec<Vec<f64>>) -> Vec<f64> {
        use mpi::datatype::{Partition, PartitionMut};
        let send_counts: Vec<i32> = per_rank.iter().map(|v| v.len() as i32).collect();
        let mut recv_counts = vec![0i32; self.size()];
        self.comm.all_to_all_into(&send_counts[..], &mut recv_counts[..]);
        let send: Vec<f64> = per_rank.concat();
        drop(per_rank);
        let mut recv = vec![0.0f64; recv_counts.iter().sum::<i32>() as usize];
        let (sd, rd) = (displacements(&send_counts), displacements(&recv_counts));
        let s = Partition::new(&send[..], &send_counts[..], &sd[..]);
        let mut r = PartitionMut::new(&mut recv[..], &recv_counts[..], &rd[..]);
        self.comm.all_to_all_varcount_into(&s, &mut r);
        recv
    }
}

/// One process, no MPI: no halo, reductions are identities.
#[derive(Debug, Default)]
pub struct SerialDomain;

impl Domain for SerialDomain {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn exchange(&mut self, p: &mut Particles, _: &[Field]) -> anyhow::Result<()> {
        p.drop_halo();
        Ok(())
    }
    fn refresh_halo(&mut self, _: &mut Particles, _: &[Field]) {}
    fn max_all(&self, _: &mut [f64]) {}
    fn sum_exact(&self, _: &mut [ExactSum]) {}
    fn sum_count(&self, x: u64) -> u64 {
        x
    }
    fn gather_root(&self, words: &[f64]) -> Vec<f64> {
        words.to_vec()
    }
    fn halo_words(&self) -> u64 {
        0
    }
    fn imbalance(&self, _: usize) -> f64 {
        0.0
    }
    fn rebalance(&mut self, _: &mut Particles) -> bool {
        false
    }
}

/// Strips along x over the ranks.
pub struct MpiDomain {
    ranks: Ranks,
    rank: usize,
    size: usize,
    /// Strip of this rank: [lo, hi).
    lo: f64,
    hi: f64,
    /// The kernel support (m): no strip may be narrower.
    width: f64,
    /// Halo width (m): the kernel support, or more (`set_halo_width`).
    halo: f64,
    /// The narrowest strip (m).
    narrowest: f64,
    /// Owned particles sent as halo to the left and right neighbours.
    send: [Vec<usize>; 2],
    /// Where the halo received from left and right starts, and how many.
    recv: [(usize, usize); 2],
    halo_words: u64,
    /// Wall time inside this domain's MPI calls since the start (`communication_time`).
    mpi_time: Cell<Duration>,
}

const TAG_MIGRATE: i32 = 1;
const TAG_HALO: i32 = 2;
const TAG_REFRESH: i32 = 3;

impl MpiDomain {
    /// Strips with boundaries `cuts` (size-1 increasing x values), halo width `width`.
    pub fn new(ranks: Ranks, cuts: &[f64], width: f64) -> anyhow::Result<Self> {
        let (rank, size) = (ranks.rank(), ranks.size());
        anyhow::ensure!(
            cuts.len() + 1 == size,
            "need {} strip boundaries, got {}",
            size - 1,
            cuts.len()
        );
        let (lo, hi) = Self::strip_of(cuts, rank);
        for w in cuts.windows(2) {
            anyhow::ensure!(
                w[1] - w[0] >= width,
                "strip width {} m is below the kernel support {} m: use fewer ranks or more particles",
                w[1] - w[0],
                width
            );
        }
        Ok(Self {
            ranks,
            rank,
            size,
            lo,
            hi,
            width,
            halo: width,
            narrowest: narrowest(cuts),
            send: [Vec::new(), Vec::new()],
            recv: [(0, 0); 2],
            halo_words: 0,
            mpi_time: Cell::default(),
        })
    }

    /// Rank `rank`'s strip [lo, hi) between the boundaries `cuts` (the outer strips are open).
    pub fn strip_of(cuts: &[f64], rank: usize) -> (f64, f64) {
        let lo = if rank == 0 { f64::NEG_INFINITY } else { cuts[rank - 1] };
        let hi = if rank == cuts.len() { f64::INFINITY } else { cuts[rank] };
        (lo, hi)
    }

    /// Strip boundaries that split the x values `xs` (sorted here, in place) into `ranks` nearly
    /// equal counts, placed midway between neighbouring distinct values.
    pub fn balanced_cuts(mut xs: Vec<f64>, ranks: usize) -> Vec<f64> {
        xs.sort_by(f64::total_cmp);
        (1..ranks)
            .map(|r| {
                let k = (r * xs.len() / ranks).clamp(1, xs.len() - 1);
                // Move to a gap between distinct values so a lattice column is not split.
                let mut m = k;
                while m < xs.len() - 1 && xs[m] == xs[m - 1] {
                    m += 1;
                }
                0.5 * (xs[m - 1] + xs[m])
            })
            .collect()
    }

    /// This rank's strip [lo, hi).
    pub fn strip(&self) -> (f64, f64) {
        (self.lo, self.hi)
    }

    /// The ranks, for the collective reading and writing of restart files and snapshots.
    pub fn ranks(&self) -> &Ranks {
        &self.ranks
    }

    fn neighbours(&self) -> [Option<usize>; 2] {
        [(self.rank > 0).then(|| self.rank - 1), (self.rank + 1 < self.size).then(|| self.rank + 1)]
    }

    /// Wall time this rank has spent inside the domain's MPI calls (migration, halo exchange
    /// and refresh, reductions, gathers, re-cuts): the transfers, and the waiting for ranks that
    /// reach the call later. The collective writes of snapshots and checkpoints (over
    /// `ranks`) are not in it.
    pub fn communication_time(&self) -> Duration {
        self.mpi_time.get()
    }

    /// Run the MPI call `f`, adding its wall time to `communication_time`.
    fn in_mpi<T>(&self, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let r = f();
        self.mpi_time.set(self.mpi_time.get() + t.elapsed());
        r
    }

    /// Send `out[side]` to the left/right neighbour and receive from both.
    fn swap(&self, out: &[Vec<f64>; 2], tag: i32) -> [Vec<f64>; 2] {
        let nbrs = self.neighbours();
        let mut got = [Vec::new(), Vec::new()];
        self.in_mpi(|| {
            mpi::request::scope(|scope| {
                let mut reqs = Vec::new();
                for side in 0..2 {
                    if let Some(r) = nbrs[side] {
                        reqs.push(
                            self.ranks.comm.process_at_rank(r as i32).immediate_send_with_tag(
                                scope,
                                &out[side][..],
                                tag,
                            ),
                        );
                    }
                }
                for side in 0..2 {
                    if let Some(r) = nbrs[side] {
                        let (v, _) = self
                            .ranks
                            .comm
                            .process_at_rank(r as i32)
                            .receive_vec_with_tag::<f64>(tag);
                        got[side] = v;
                    }
                }
                for r in reqs {
                    r.wait();
                }
            })
        });
        got
    }
}

impl Domain for MpiDomain {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.size
    }

    fn exchange(&mut self, p: &mut Particles, halo: &[Field]) -> anyhow::Result<()> {
        p.drop_halo();
        let fields = p.fields();
        // Migration.
        let mut leaving = [Vec::new(), Vec::new()];
        for i in 0..p.n_owned {
            let x = p.pos[i].x;
            let side = if x < self.lo {
                0
            } else if x >= self.hi {
                1
            } else if x.is_nan() {
                // Neither side, and not inside: only the arrivals are checked below.
                anyhow::bail!("particle {} has a non-finite position x = {x}", p.gid[i]);
            } else {
                continue;
            };
            anyhow::ensure!(
                self.neighbours()[side].is_some(),
                "particle {} at x = {x} left the domain",
                p.gid[i]
            );
            leaving[side].push(i);
        }
        if self.size > 1 {
            let out = leaving.each_ref().map(|idx| p.records(idx, &fields));
            // Most steps no particle leaves, and the columns stay as they are.
            if leaving.iter().any(|l| !l.is_empty()) {
                let mut keep = vec![true; p.n_owned];
                leaving.iter().flatten().for_each(|&i| keep[i] = false);
                p.retain_owned(&keep);
            }
            let stayed = p.len();
            for buf in self.swap(&out, TAG_MIGRATE) {
                p.push_packed(&buf, &fields);
            }
            p.n_owned = p.len();
            // Those that stayed are inside; check the arrivals.
            for i in stayed..p.n_owned {
                let x = p.pos[i].x;
                anyhow::ensure!(
                    x >= self.lo && x < self.hi,
                    "particle {} at x = {x} moved past a whole strip in one step",
                    p.gid[i]
                );
            }
        }
        // Halo.
        self.send = [Vec::new(), Vec::new()];
        if self.size == 1 {
            return Ok(());
        }
        for i in 0..p.n_owned {
            let x = p.pos[i].x;
            if x < self.lo + self.halo && self.rank > 0 {
                self.send[0].push(i);
            }
            if x >= self.hi - self.halo && self.rank + 1 < self.size {
                self.send[1].push(i);
            }
        }
        let out = self.send.each_ref().map(|idx| p.records(idx, halo));
        self.halo_words += (out[0].len() + out[1].len()) as u64;
        let got = self.swap(&out, TAG_HALO);
        let w = p.width(halo);
        for (recv, got) in self.recv.iter_mut().zip(&got) {
            let start = p.len();
            p.push_packed(got, halo);
            *recv = (start, got.len() / w);
        }
        Ok(())
    }

    fn refresh_halo(&mut self, p: &mut Particles, fields: &[Field]) {
        if self.size == 1 {
            return;
        }
        let out = self.send.each_ref().map(|idx| p.records(idx, fields));
        self.halo_words += (out[0].len() + out[1].len()) as u64;
        let got = self.swap(&out, TAG_REFRESH);
        for (&(start, count), got) in self.recv.iter().zip(&got) {
            debug_assert_eq!(
                got.len(),
                count * p.width(fields),
                "a refresh of as many halo copies as the exchange made"
            );
            p.set_packed(start, fields, got);
        }
    }

    fn set_halo_width(&mut self, width: f64) {
        self.halo = width;
    }
    fn narrowest_strip(&self) -> f64 {
        self.narrowest
    }
    fn max_all(&self, xs: &mut [f64]) {
        let mine = xs.to_vec();
        self.in_mpi(|| self.ranks.comm.all_reduce_into(&mine[..], xs, SystemOperation::max()));
    }
    fn sum_exact(&self, sums: &mut [ExactSum]) {
        if self.size == 1 {
            return;
        }
        let mine: Vec<u64> = sums
            .iter()
            .flat_map(|s| {
                let r = s.raw() as u128;
                [r as u64, (r >> 64) as u64]
            })
            .collect();
        let mut all = vec![0u64; mine.len() * self.size];
        self.in_mpi(|| self.ranks.comm.all_gather_into(&mine[..], &mut all[..]));
        for s in sums.iter_mut() {
            s.clear();
        }
        for chunk in all.chunks_exact(mine.len()) {
            for (k, s) in sums.iter_mut().enumerate() {
                let raw = ((chunk[2 * k + 1] as u128) << 64 | chunk[2 * k] as u128) as i128;
                s.add_raw(raw);
            }
        }
    }
    fn sum_count(&self, x: u64) -> u64 {
        let mut r = 0u64;
        self.in_mpi(|| self.ranks.comm.all_reduce_into(&x, &mut r, SystemOperation::sum()));
        r
    }
    fn gather_root(&self, words: &[f64]) -> Vec<f64> {
        let all = self.gather_all(words);
        if self.rank == 0 {
            all
        } else {
            Vec::new()
        }
    }
    fn halo_words(&self) -> u64 {
        self.halo_words
    }
    fn imbalance(&self, n_owned: usize) -> f64 {
        let mut counts = vec![0u64; self.size];
        self.in_mpi(|| self.ranks.comm.all_gather_into(&(n_owned as u64), &mut counts[..]));
        let max = *counts.iter().max().expect("one rank at least") as f64;
        let mean = counts.iter().sum::<u64>() as f64 / self.size as f64;
        max / mean.max(1.0) - 1.0
    }
    fn rebalance(&mut self, p: &mut Particles) -> bool {
        if self.size == 1 {
            return false;
        }
        p.drop_halo();
        let mine: Vec<f64> = p.pos[..p.n_owned].iter().map(|r| r.x).collect();
        let cuts = Self::balanced_cuts(self.gather_all(&mine), self.size);
        if cuts.windows(2).any(|w| w[1] - w[0] < self.width) {
            return false;
        }
        let fields = p.fields();
        let mut to = vec![Vec::new(); self.size];
        let mut keep = vec![false; p.n_owned];
        for (i, (kept, r)) in keep.iter_mut().zip(&p.pos).enumerate() {
            let owner = cuts.partition_point(|&c| c <= r.x);
            if owner == self.rank {
                *kept = true;
            } else {
                to[owner].push(i);
            }
        }
        let per = to.iter().map(|idx| p.records(idx, &fields)).collect();
        p.retain_owned(&keep);
        p.push_packed(&self.in_mpi(|| self.ranks.all_to_all_words(per)), &fields);
        p.n_owned = p.len();
        self.lo = if self.rank == 0 { f64::NEG_INFINITY } else { cuts[self.rank - 1] };
        self.hi = if self.rank + 1 == self.size { f64::INFINITY } else { cuts[self.rank] };
        self.narrowest = narrowest(&cuts);
        true
    }
}

impl MpiDomain {
    /// Every rank's `words`, concatenated in rank order, on every rank.
    fn gather_all(&self, words: &[f64]) -> Vec<f64> {
        let mut counts = vec![0i32; self.size];
        self.in_mpi(|| self.ranks.comm.all_gather_into(&(words.len() as i32), &mut counts[..]));
        let displs = displacements(&counts);
        let mut all = vec![0.0; counts.iter().sum::<i32>() as usize];
        let mut part = mpi::datatype::PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
        self.in_mpi(|| self.ranks.comm.all_gather_varcount_into(words, &mut part));
        all
    }
}
