//! Cell-list neighbour search that lists every pair once, in a decomposition-independent
//! order. Particles are ordered globally: by cell of a grid fixed in global coordinates (last
//! dimension slowest), then by global id. Each particle's row lists the partners after it in
//! that order (from its own cell on in its stencil row, then the later rows of its 3^d
//! stencil), so the rows in order visit every pair (i, j) with i before j once. A stage that
//! adds pair (i, j)'s term to both particles while walking the rows in order gives each
//! particle its terms in the global order of its partners: the order of a sum over its full
//! neighbour list. Every rank that holds a particle's neighbourhood therefore forms the same
//! sums in the same order, and results are bitwise identical for any number of ranks.
//! Halo particles have rows too, with their owned partners only, so that no pair of an owned
//! particle is missed and no pair of two halo particles is formed.

use crate::kernel::Kernel;
use crate::math::{Vector, DIM};
use crate::particles::{Kind, FLUID};
use crate::simd::{self, Filter};

/// The pairs, one row per particle in the global order, and the full neighbour lists of the
/// owned wall particles, which besides their pairs gather one-sided sums over their fluid
/// neighbours (the wall boundary condition). Rebuilding reuses every buffer (`release` frees
/// them).
#[derive(Debug, Clone, Default)]
pub struct Neighbours {
    /// Row k: the partners after particle `sorted[k]`.
    pairs: Rows,
    /// Row k: every neighbour of particle `wall_rows[k]`, itself included, in the global order.
    walls: Rows,
    wall_rows: Vec<u32>,
    /// W(0), the self term of kernel sums (no row of `pairs` lists a particle itself).
    w_self: f64,
    /// Scratch: linear cell index of each particle, cell starts, fill cursors.
    linear: Vec<u32>,
    cell_start: Vec<usize>,
    fill: Vec<usize>,
    /// The particles in the global order: the particle of each row.
    sorted: Vec<u32>,
    /// Coordinates in `sorted` order, one array per dimension, so a stencil row's candidates
    /// are contiguous in memory and load as whole vectors.
    sorted_coords: [Vec<f64>; DIM],
    /// With a skin: each particle's candidates, kept across steps (`Candidates`).
    candidates: Candidates,
    /// Scratch: the row of each particle in the global order (`refine`).
    rank: Vec<u32>,
}

/// The candidate partners of every particle within the support plus the skin at the last
/// build, in compressed-row form by particle index: all of an owned particle's (itself
/// excluded), a halo particle's owned ones only. Each step sorts each list by the current
/// global order (a list is nearly in order from the step before) and keeps of it the
/// partners inside the support (`Neighbours::refine`).
#[derive(Debug, Clone, Default)]
struct Candidates {
    start: Vec<u32>,
    list: Vec<u32>,
    /// Whether the lists are in build order, not yet sorted by the global order.
    fresh: bool,
    /// The cell of each particle at the last sort.
    cells: Vec<[i64; DIM]>,
    /// Where each particle's sorted list passes it in the global order: its candidates from
    /// there on come after it. It changes only with the order of the list, so only when the
    /// list is sorted again.
    after: Vec<u32>,
    /// Scratch: the lists to sort.
    dirty: Vec<u32>,
}

impl Candidates {
    /// Where particle `i`'s candidates lie.
    #[inline(always)]
    fn span(&self, i: usize) -> std::ops::Range<usize> {
        self.start[i] as usize..self.start[i + 1] as usize
    }
}

/// What a search reads of the particles a rank holds: positions, global ids and kinds of the
/// owned particles (the first `n_owned`) and of the halo, and the origin of the global grid.
#[derive(Debug, Clone, Copy)]
pub struct Held<'a> {
    /// Positions (m).
    pub pos: &'a [Vector],
    /// Global ids.
    pub gid: &'a [u64],
    /// Kinds.
    pub kind: &'a [Kind],
    /// Owned particles: the first `n_owned`.
    pub n_owned: usize,
    /// Origin of the global cell grid.
    pub origin: Vector,
}

impl<'a> Held<'a> {
    /// What a search reads of the particles `p`, on the global grid of `origin`.
    pub fn of(p: &'a crate::particles::Particles, origin: Vector) -> Self {
        Self { pos: &p.pos, gid: &p.gid, kind: &p.kind, n_owned: p.n_owned, origin }
    }
}

/// Rows of pair entries in compressed-row form, with the kernel value W(r_ij) and
/// F_ij = (dW/dr)/r_ij (grad_i W_ij = F_ij r_ij) of every pair, computed once per step since
/// positions are fixed between drifts, in one vectorised pass. `list` and `w` are longer than
/// the entries (`start` marks where they end).
#[derive(Debug, Clone, Default)]
struct Rows {
    start: Vec<u32>,
    list: Vec<u32>,
    w: Vec<f64>,
    f: Vec<f64>,
}

impl Rows {
    fn clear(&mut self) {
        self.start.clear();
        self.start.push(0);
    }

    fn len(&self) -> usize {
        *self.start.last().expect("a cleared Rows") as usize
    }

    /// Append to the open row the candidates `idx` (at `coords`) within sqrt(`r2`) of `xi`.
    ///
    /// # Safety
    /// The CPU must have `F`'s instruction set.
    #[inline(always)]
    unsafe fn keep<F: Filter>(
        &mut self,
        len: &mut usize,
        xi: &Vector,
        r2: f64,
        idx: &[u32],
        coords: [&[f64]; DIM],
    ) {
        // The buffers grow ahead of `len` by at least the candidates (and the filter's slack),
        // and by 1/32 at a time, so that they stay close to the pair count.
        if *len + idx.len() + simd::SLACK > self.list.len() {
            let grown =
                (self.list.len() + self.list.len() / 32).max(*len + idx.len() + simd::SLACK);
            self.list.resize(grown, 0);
            self.w.resize(grown, 0.0);
        }
        // The squared distances go where W_ij replaces them in `finish`.
        *len += F::keep(xi, r2, idx, coords, &mut self.list[*len..], &mut self.w[*len..]);
    }

    /// Keep of the open row's `entries` only the partners below `n_owned` (a halo particle's
    /// owned partners), in order; return the row's new end.
    #[inline(always)]
    fn keep_owned(&mut self, entries: std::ops::Range<usize>, n_owned: usize) -> usize {
        let mut kept = entries.start;
        for k in entries {
            if (self.list[k] as usize) < n_owned {
                self.list[kept] = self.list[k];
                self.w[kept] = self.w[k];
                kept += 1;
            }
        }
        kept
    }

    /// Close the open row at `len` entries.
    fn end_row(&mut self, len: usize) {
        self.start.push(u32::try_from(len).expect("fewer than 2^32 pairs on a rank"));
    }

    /// Kernel values of every entry from its squared distance, in one pass without branches,
    /// which the compiler vectorises.
    #[inline(always)]
    fn finish<K: Kernel>(&mut self, kernel: &K) {
        let len = self.len();
        self.f.resize(len, 0.0);
        for (w, f) in self.w[..len].iter_mut().zip(self.f.iter_mut()) {
            (*w, *f) = kernel.w_and_f(w.sqrt());
        }
    }

    /// Where row `row`'s entries lie.
    #[inline(always)]
    fn span(&self, row: usize) -> std::ops::Range<usize> {
        self.start[row] as usize..self.start[row + 1] as usize
    }

    #[inline(always)]
    fn row(&self, row: usize) -> impl Iterator<Item = Pair> + '_ {
        let r = self.span(row);
        let entries = self.list[r.clone()].iter().zip(&self.w[r.clone()]).zip(&self.f[r]);
        entries.map(|((&j, &w), &f)| Pair { j: j as usize, w, f })
    }
}

/// One entry of a row: the partner j and the pair's kernel values.
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    /// Index of the partner in the particle arrays.
    pub j: usize,
    /// W_ij (1/m^d).
    pub w: f64,
    /// F_ij = (dW/dr)/r_ij, so that grad_i W_ij = F_ij r_ij (1/m^(d+2)).
    pub f: f64,
}

impl Neighbours {
    /// The particle of each row, in the global order (after `cell_order`, that order of the
    /// particles, with no rows until the next `rebuild`).
    #[inline]
    pub fn order(&self) -> &[u32] {
        &self.sorted
    }

    /// Pair entries of row `row` (the particle `order()[row]`, i): each partner j after i in
    /// the global order, in that order.
    #[inline(always)]
    pub fn row(&self, row: usize) -> impl Iterator<Item = Pair> + '_ {
        self.pairs.row(row)
    }

    /// The partners of row `row`, as in `row`.
    #[inline(always)]
    pub fn partners(&self, row: usize) -> &[u32] {
        &self.pairs.list[self.pairs.span(row)]
    }

    /// W(0), the self term of a kernel sum (1/m^d).
    #[inline]
    pub fn w_self(&self) -> f64 {
        self.w_self
    }

    /// Each owned wall particle with its neighbour entries, itself included, in the global
    /// order.
    pub fn wall_rows(&self) -> impl Iterator<Item = (usize, impl Iterator<Item = Pair> + '_)> + '_ {
        self.wall_rows.iter().enumerate().map(|(k, &i)| (i as usize, self.walls.row(k)))
    }

    /// The pairs of `pos` within the kernel support that have an owned particle (the first
    /// `n_owned`), and the neighbours of the owned particles that are not `FLUID` by `kind`;
    /// `origin` fixes the global cell grid (cells of edge the support radius).
    pub fn build<K: Kernel>(
        kernel: &K,
        pos: &[Vector],
        gid: &[u64],
        kind: &[Kind],
        n_owned: usize,
        origin: Vector,
    ) -> Self {
        let mut nb = Self::default();
        nb.rebuild_with_skin(kernel, &Held { pos, gid, kind, n_owned, origin }, 0.0);
        nb
    }

    /// Free every buffer; the next `rebuild` builds the lists in new ones.
    pub fn release(&mut self) {
        *self = Self::default();
    }

    /// Whether the lists have been built.
    pub fn is_built(&self) -> bool {
        !self.pairs.start.is_empty()
    }

    /// `build` into the existing buffers, compiled for the instruction set `simd::isa()`
    /// chose; every set gives bitwise the same lists and kernel values.
    pub fn rebuild<K: Kernel>(
        &mut self,
        kernel: &K,
        pos: &[Vector],
        gid: &[u64],
        kind: &[Kind],
        n_owned: usize,
        origin: Vector,
    ) {
        self.rebuild_with_skin(kernel, &Held { pos, gid, kind, n_owned, origin }, 0.0);
    }

    /// `rebuild` with a skin (m): with a positive one the candidates within the support plus
    /// `skin` are kept (`refine` then gives each later step's lists from them, while no
    /// particle has moved half the skin), and the pairs are those `refine` keeps of them,
    /// bitwise those of a search at the support. Compiled for `simd::isa()`.
    pub fn rebuild_with_skin<K: Kernel>(&mut self, kernel: &K, at: &Held, skin: f64) {
        // SAFETY: `isa()` takes only a set the CPU has.
        #[cfg(target_arch = "x86_64")]
        match simd::isa() {
            simd::Isa::Avx512 => return unsafe { self.rebuild_avx512(kernel, at, skin) },
            simd::Isa::Avx2 => return unsafe { self.rebuild_avx2(kernel, at, skin) },
            simd::Isa::Scalar => {}
        }
        // SAFETY: the scalar filter runs anywhere.
        unsafe { self.rebuild_with::<K, simd::Scalar>(kernel, at, skin) }
    }

    /// `rebuild_with` compiled for AVX-512: its candidate filter, and wider vectors in the
    /// kernel pass (Rust does not contract a * b + c into a fused multiply-add, so the values
    /// are bitwise those of the scalar build).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and VL and POPCNT.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl,popcnt")]
    unsafe fn rebuild_avx512<K: Kernel>(&mut self, kernel: &K, at: &Held, skin: f64) {
        self.rebuild_with::<K, simd::Avx512>(kernel, at, skin)
    }

    /// `rebuild_with` compiled for AVX2, as `rebuild_avx512`.
    ///
    /// # Safety
    /// The CPU must have AVX2 and POPCNT.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,popcnt")]
    unsafe fn rebuild_avx2<K: Kernel>(&mut self, kernel: &K, at: &Held, skin: f64) {
        self.rebuild_with::<K, simd::Avx2>(kernel, at, skin)
    }

    /// The build with `F`'s candidate filter: without a skin the search at the support gives
    /// the lists; with one, the search at the support plus the skin gives the candidates,
    /// and `refine` the lists.
    ///
    /// # Safety
    /// The CPU must have `F`'s instruction set.
    #[inline(always)]
    unsafe fn rebuild_with<K: Kernel, F: Filter>(&mut self, kernel: &K, at: &Held, skin: f64) {
        self.w_self = kernel.w_and_f(0.0).0;
        // No candidates until `gather_candidates` (their buffers are reused).
        self.candidates.start.clear();
        if skin == 0.0 {
            self.search::<F>(at, true, kernel.support());
            self.pairs.finish(kernel);
            self.walls.finish(kernel);
            return;
        }
        self.search::<F>(at, false, kernel.support() + skin);
        self.gather_candidates(at.pos.len());
        self.refine_with(kernel, at);
    }

    /// The cell-list search at `radius`: the pair rows, their entries' squared distances in
    /// place of W, and with `walls` the owned wall particles' full rows.
    ///
    /// # Safety
    /// The CPU must have `F`'s instruction set.
    #[inline(always)]
    unsafe fn search<F: Filter>(&mut self, at: &Held, walls: bool, radius: f64) {
        let Held { pos, gid, kind, n_owned, origin } = *at;
        self.clear_lists();
        if pos.is_empty() {
            return;
        }
        let grid = self.sort_by_cell(pos, gid, origin, radius);
        let Grid { lo, extent, .. } = grid;
        let ncells = grid.cells();

        for (d, c) in self.sorted_coords.iter_mut().enumerate() {
            c.clear();
            c.extend(self.sorted.iter().map(|&j| pos[j as usize][d]));
        }

        // Row by row in cell order: a cell's candidate ranges once for all its particles.
        let rows: [[i64; DIM]; STENCIL_ROWS] =
            stencil_rows().try_into().expect("3^(d-1) stencil rows");
        let own_row = STENCIL_ROWS / 2;
        debug_assert_eq!(
            rows[own_row], [0; DIM],
            "the particle's own stencil row is the middle one"
        );
        let stride: [usize; DIM] = std::array::from_fn(|d| extent[..d].iter().product());
        let r2 = radius * radius;
        let (mut len, mut wall_len) = (0, 0);
        for cell in 0..ncells {
            let members = self.cell_start[cell]..self.cell_start[cell + 1];
            if members.is_empty() {
                continue;
            }
            let ci: [i64; DIM] =
                std::array::from_fn(|d| ((cell / stride[d]) % extent[d]) as i64 + lo[d]);
            let stencil = self.stencil(&grid, &rows, ci);
            for row in members {
                let i = self.sorted[row] as usize;
                let row_start = len;
                // The rest of its own stencil row after it, then the later rows.
                let own = row + 1..stencil[own_row].end;
                for r in std::iter::once(own).chain(stencil[own_row + 1..].iter().cloned()) {
                    let coords: [&[f64]; DIM] =
                        std::array::from_fn(|d| &self.sorted_coords[d][r.clone()]);
                    self.pairs.keep::<F>(&mut len, &pos[i], r2, &self.sorted[r], coords);
                }
                if i >= n_owned {
                    len = self.pairs.keep_owned(row_start..len, n_owned);
                } else if walls && kind[i] != FLUID {
                    for r in stencil.iter().cloned() {
                        let coords: [&[f64]; DIM] =
                            std::array::from_fn(|d| &self.sorted_coords[d][r.clone()]);
                        self.walls.keep::<F>(&mut wall_len, &pos[i], r2, &self.sorted[r], coords);
                    }
                    self.walls.end_row(wall_len);
                    self.wall_rows.push(i as u32);
                }
                self.pairs.end_row(len);
            }
        }
    }

    /// Turn the rows of a search without walls into `candidates`: each pair (i, j) of a row
    /// goes to the lists of both i and j, of the `n` particles.
    fn gather_candidates(&mut self, n: usize) {
        let c = &mut self.candidates;
        c.start.clear();
        c.start.resize(n + 1, 0);
        for (row, &i) in self.sorted.iter().enumerate() {
            c.start[i as usize + 1] += self.pairs.span(row).len() as u32;
            for &j in &self.pairs.list[self.pairs.span(row)] {
                c.start[j as usize + 1] += 1;
            }
        }
        for k in 0..n {
            c.start[k + 1] += c.start[k];
        }
        c.list.clear();
        c.list.resize(c.start[n] as usize, 0);
        self.fill.clear();
        self.fill.extend(c.start[..n].iter().map(|&s| s as usize));
        for (row, &i) in self.sorted.iter().enumerate() {
            for &j in &self.pairs.list[self.pairs.span(row)] {
                c.list[self.fill[i as usize]] = j;
                c.list[self.fill[j as usize]] = i;
                self.fill[i as usize] += 1;
                self.fill[j as usize] += 1;
            }
        }
        c.fresh = true;
    }

    /// Whether `refine` can give the lists: a build with a skin was made and not dropped.
    pub fn has_candidates(&self) -> bool {
        !self.candidates.start.is_empty() && self.is_built()
    }

    /// The lists at the current positions `at` (the same particles, in the same places, as at
    /// the last build with a skin, none moved half the skin since) from the kept candidates:
    /// the current global order, each candidate list sorted by it, and of each the partners
    /// within the support, their squared distances computed as the search computes them, so
    /// that the lists and kernel values are bitwise those of `rebuild` at these positions.
    /// Compiled for `simd::isa()` (the kernel pass).
    pub fn refine<K: Kernel>(&mut self, kernel: &K, at: &Held) {
        // SAFETY: `isa()` takes only a set the CPU has.
        #[cfg(target_arch = "x86_64")]
        match simd::isa() {
            simd::Isa::Avx512 => return unsafe { self.refine_avx512(kernel, at) },
            simd::Isa::Avx2 => return unsafe { self.refine_avx2(kernel, at) },
            simd::Isa::Scalar => {}
        }
        self.refine_with(kernel, at)
    }

    /// `refine_with` compiled for AVX-512 (the kernel pass's vectors; the same values).
    ///
    /// # Safety
    /// The CPU must have AVX-512 F and VL.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl")]
    unsafe fn refine_avx512<K: Kernel>(&mut self, kernel: &K, at: &Held) {
        self.refine_with(kernel, at)
    }

    /// `refine_with` compiled for AVX2, as `refine_avx512`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn refine_avx2<K: Kernel>(&mut self, kernel: &K, at: &Held) {
        self.refine_with(kernel, at)
    }

    /// `refine`, in the instruction set of its caller.
    #[inline(always)]
    fn refine_with<K: Kernel>(&mut self, kernel: &K, at: &Held) {
        let Held { pos, gid, n_owned, origin, .. } = *at;
        assert_eq!(pos.len() + 1, self.candidates.start.len(), "the particles of the build");
        self.clear_lists();
        if pos.is_empty() {
            return;
        }
        // The global order at the current positions, and each particle's row in it.
        self.sort_by_cell(pos, gid, origin, kernel.support());
        self.rank.resize(pos.len(), 0);
        for (row, &i) in self.sorted.iter().enumerate() {
            self.rank[i as usize] = row as u32;
        }
        self.sort_candidates(pos, origin, kernel.support());
        // Every candidate pair is in two lists and in at most one row; each owned wall
        // particle's row holds at most its candidates and itself.
        let c = &self.candidates;
        let most = c.list.len() / 2 + simd::SLACK;
        if self.pairs.list.len() < most {
            self.pairs.list.resize(most, 0);
            self.pairs.w.resize(most, 0.0);
        }
        let wall_most: usize = (0..n_owned)
            .filter(|&i| at.kind[i] != FLUID)
            .map(|i| c.span(i).len() + 1)
            .sum::<usize>()
            + simd::SLACK;
        if self.walls.list.len() < wall_most {
            self.walls.list.resize(wall_most, 0);
            self.walls.w.resize(wall_most, 0.0);
        }
        self.keep_within(at, kernel.support().powi(2));
        self.pairs.finish(kernel);
        self.walls.finish(kernel);
    }

    /// Sort the candidate lists by `rank`: each fully after a build; later only the lists a
    /// particle that changed cell since the last sort is in (its own and its candidates', the
    /// lists being symmetric), by insertion, since such a list is nearly in order. The order
    /// of two particles that kept their cells is the same (by cell, then global id).
    fn sort_candidates(&mut self, pos: &[Vector], origin: Vector, radius: f64) {
        let c = &mut self.candidates;
        let cell = |x: &Vector| cell_of(x, &origin, radius);
        let rank = &self.rank;
        if c.fresh {
            c.cells.clear();
            c.cells.extend(pos.iter().map(cell));
            c.after.clear();
            for i in 0..pos.len() {
                let span = c.span(i);
                let list = &mut c.list[span];
                list.sort_unstable_by_key(|&j| rank[j as usize]);
                c.after.push(list.partition_point(|&j| rank[j as usize] < rank[i]) as u32);
            }
            c.fresh = false;
            return;
        }
        c.dirty.clear();
        for (i, x) in pos.iter().enumerate() {
            let now = cell(x);
            if now != c.cells[i] {
                c.cells[i] = now;
                c.dirty.push(i as u32);
                c.dirty.extend_from_slice(&c.list[c.span(i)]);
            }
        }
        c.dirty.sort_unstable();
        c.dirty.dedup();
        for k in 0..c.dirty.len() {
            let span = c.span(c.dirty[k] as usize);
            let list = &mut c.list[span];
            for a in 1..list.len() {
                let x = list[a];
                let rx = rank[x as usize];
                let mut b = a;
                while b > 0 && rank[list[b - 1] as usize] > rx {
                    list[b] = list[b - 1];
                    b -= 1;
                }
                list[b] = x;
            }
            let i = c.dirty[k] as usize;
            c.after[i] = list.partition_point(|&j| rank[j as usize] < rank[i]) as u32;
        }
    }

    /// The rows in the global order `sorted`: of each particle's sorted candidates those after
    /// it within sqrt(`r2`), and for an owned wall particle all within it and itself, with
    /// their squared distances in place of W (as the search leaves them).
    #[inline(always)]
    fn keep_within(&mut self, at: &Held, r2: f64) {
        let Held { pos, kind, n_owned, .. } = *at;
        let Neighbours { pairs, walls, wall_rows, sorted, candidates, .. } = self;
        let (cands, starts, after) =
            (&candidates.list[..], &candidates.start[..], &candidates.after[..]);
        let Rows { start: pair_start, list: pair_list, w: pair_d2, .. } = pairs;
        let (pair_list, pair_d2) = (&mut pair_list[..], &mut pair_d2[..]);
        // Each candidate pair is in two lists and after its first particle in one of them.
        assert!(pair_list.len().min(pair_d2.len()) >= cands.len() / 2, "room for every pair");
        let (mut len, mut wall_len) = (0, 0);
        let d2 = |xi: &Vector, j: usize| {
            // SAFETY: every candidate is a particle of the build (`gather_candidates`), which
            // held as many as `pos` (asserted in `refine_with`).
            let xj = unsafe { pos.get_unchecked(j) };
            // As the search's filter: sum over the dimensions of (x_i - x_j)^2 from 0.
            let mut s = 0.0;
            for (a, b) in xi.iter().zip(xj.iter()) {
                let e = a - b;
                s += e * e;
            }
            s
        };
        for &i in sorted.iter() {
            let i = i as usize;
            let xi = pos[i];
            let list = &cands[starts[i] as usize..starts[i + 1] as usize];
            let (before, later) = list.split_at(after[i] as usize);
            for &j in later {
                let s = d2(&xi, j as usize);
                // SAFETY: `len` counts the pairs kept so far, fewer than the entries after
                // their particles visited so far, at most `cands.len() / 2` (asserted above).
                unsafe {
                    *pair_list.get_unchecked_mut(len) = j;
                    *pair_d2.get_unchecked_mut(len) = s;
                }
                len += (s < r2) as usize;
            }
            if i < n_owned && kind[i] != FLUID {
                let me = [i as u32];
                for &j in before.iter().chain(&me).chain(later) {
                    let s = d2(&xi, j as usize);
                    walls.list[wall_len] = j;
                    walls.w[wall_len] = s;
                    wall_len += (s < r2) as usize;
                }
                walls.end_row(wall_len);
                wall_rows.push(i as u32);
            }
            pair_start.push(u32::try_from(len).expect("fewer than 2^32 pairs on a rank"));
        }
    }

    /// The candidates of each stencil row of the cell at `ci` of `grid`, as ranges of
    /// `sorted`: cells x - 1 ..= x + 1 of the row's offsets `rows` (none outside the grid).
    #[inline(always)]
    fn stencil(
        &self,
        grid: &Grid,
        rows: &[[i64; DIM]; STENCIL_ROWS],
        ci: [i64; DIM],
    ) -> [std::ops::Range<usize>; STENCIL_ROWS] {
        let Grid { lo, hi, .. } = *grid;
        std::array::from_fn(|k| {
            let mut first: [i64; DIM] = std::array::from_fn(|d| ci[d] + rows[k][d]);
            if (1..DIM).any(|d| first[d] < lo[d] || first[d] > hi[d]) {
                return 0..0;
            }
            let mut last = first;
            first[0] = (ci[0] - 1).max(lo[0]);
            last[0] = (ci[0] + 1).min(hi[0]);
            self.cell_start[grid.linear(&first)]..self.cell_start[grid.linear(&last) + 1]
        })
    }

    /// Empty the pair and wall lists and the global order, for a search or a refinement to
    /// fill anew.
    fn clear_lists(&mut self) {
        self.pairs.clear();
        self.walls.clear();
        self.wall_rows.clear();
        self.sorted.clear();
    }

    /// Sort the particles by cell of the grid of edge `radius` fixed by `origin` (a counting
    /// sort), then by global id inside each cell, into `sorted`, with each cell's range in
    /// `cell_start`; the grid spans the particles' cells. `pos` must not be empty.
    #[inline(always)]
    fn sort_by_cell(&mut self, pos: &[Vector], gid: &[u64], origin: Vector, radius: f64) -> Grid {
        let cell = |x: &Vector| cell_of(x, &origin, radius);
        // The cells of the smallest and largest coordinates bound the grid (the cell index is
        // monotonic in each coordinate). Plain comparisons (the positions are finite) take half
        // the time of nalgebra's `inf`/`sup`.
        let (mut least, mut most) =
            (Vector::repeat(f64::INFINITY), Vector::repeat(f64::NEG_INFINITY));
        for x in pos {
            for d in 0..DIM {
                if x[d] < least[d] {
                    least[d] = x[d];
                }
                if x[d] > most[d] {
                    most[d] = x[d];
                }
            }
        }
        let (lo, hi) = (cell(&least), cell(&most));
        let grid = Grid { lo, hi, extent: std::array::from_fn(|d| (hi[d] - lo[d] + 1) as usize) };
        let ncells = grid.cells();
        self.linear.clear();
        self.linear.extend(pos.iter().map(|x| grid.linear(&cell(x)) as u32));
        // The particles are stored in cell order (`cell_order`, every few steps), so they come
        // in runs of one cell: each run is counted and placed at once, rather than by one
        // increment after another of the same counter, each waiting for the last.
        self.cell_start.clear();
        self.cell_start.resize(ncells + 1, 0);
        for run in self.linear.chunk_by(|a, b| a == b) {
            self.cell_start[run[0] as usize + 1] += run.len();
        }
        for k in 0..ncells {
            self.cell_start[k + 1] += self.cell_start[k];
        }
        self.sorted.resize(pos.len(), 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.cell_start);
        let mut first = 0;
        for run in self.linear.chunk_by(|a, b| a == b) {
            let at = &mut self.fill[run[0] as usize];
            self.sorted[*at..*at + run.len()]
                .iter_mut()
                .zip(first as u32..)
                .for_each(|(s, i)| *s = i);
            *at += run.len();
            first += run.len();
        }
        for k in 0..ncells {
            self.sorted[self.cell_start[k]..self.cell_start[k + 1]]
                .sort_unstable_by_key(|&j| gid[j as usize]);
        }
        grid
    }

    /// A storage order for `pos` that follows the neighbour search: by cell of the grid
    /// `build` uses (edge `radius`, fixed by `origin`; last dimension slowest, x fastest), then
    /// by global id (new element k is old element `order[k]`). Particles stored in it visit
    /// their neighbours' data nearly in memory order, and the search's own sort becomes a pass
    /// over sorted input. Results do not depend on storage order. The order is the search's
    /// own sort, in its buffers, so that no memory is taken for it while the lists are held;
    /// the lists are dropped (no rows, `is_built` false) until the next `rebuild`.
    pub fn cell_order(
        &mut self,
        pos: &[Vector],
        gid: &[u64],
        origin: Vector,
        radius: f64,
    ) -> &[u32] {
        self.pairs.start.clear();
        self.walls.start.clear();
        self.wall_rows.clear();
        self.sorted.clear();
        self.candidates.start.clear();
        if !pos.is_empty() {
            self.sort_by_cell(pos, gid, origin, radius);
        }
        &self.sorted
    }
}

/// The cells spanned by a rank's particles, `lo` to `hi` (inclusive) in each dimension, and
/// their linear index (x fastest, so the cells of one stencil row are contiguous).
#[derive(Debug, Clone, Copy)]
struct Grid {
    lo: [i64; DIM],
    hi: [i64; DIM],
    extent: [usize; DIM],
}

impl Grid {
    fn cells(&self) -> usize {
        self.extent.iter().product()
    }

    #[inline]
    fn linear(&self, c: &[i64; DIM]) -> usize {
        let mut idx = 0usize;
        for d in (0..DIM).rev() {
            idx = idx * self.extent[d] + (c[d] - self.lo[d]) as usize;
        }
        idx
    }
}

/// The cell of `x` in the global grid of cells of edge `radius` from `origin`.
#[inline]
fn cell_of(x: &Vector, origin: &Vector, radius: f64) -> [i64; DIM] {
    std::array::from_fn(|d| floor((x[d] - origin[d]) / radius))
}

/// floor(v) as an integer, exactly, for |v| < 2^63, without the library call `f64::floor` is
/// on x86-64 targets before SSE4.1: truncate towards zero, then step down below zero.
#[inline]
fn floor(v: f64) -> i64 {
    let t = v as i64;
    t - ((t as f64) > v) as i64
}

/// Rows of cells in a stencil: 3^(d-1).
const STENCIL_ROWS: usize = 3usize.pow(DIM as u32 - 1);

/// The 3^(d-1) offsets in the dimensions after x, in a fixed order (last dimension slowest);
/// with x -1, 0, 1 inside each row this is the 3^d stencil in linear cell order.
fn stencil_rows() -> Vec<[i64; DIM]> {
    let mut out = vec![[0i64; DIM]];
    for d in 1..DIM {
        out = out
            .into_iter()
            .flat_map(|o| {
                (-1..=1).map(move |s| {
                    let mut c = o;
                    c[d] = s;
                    c
                })
            })
            .collect();
    }
    out.sort_by(|a, b| a.iter().rev().cmp(b.iter().rev()));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::WendlandC2;

    /// A jittered lattice of 900 particles, every seventh a wall particle.
    fn lattice() -> (Vec<Vector>, Vec<u64>, Vec<Kind>) {
        let (mut pos, mut gid, mut kind) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..900u64 {
            let (i, j) = ((k % 30) as f64, (k / 30) as f64);
            let jitter = ((k * 2654435761) % 1000) as f64 / 1000.0 - 0.5;
            pos.push(Vector::new(0.1 * i + 0.03 * jitter, 0.1 * j - 0.02 * jitter));
            gid.push(1000 - k);
            kind.push(if k % 7 == 0 { 1 } else { FLUID });
        }
        (pos, gid, kind)
    }

    #[test]
    fn rows_hold_every_pair_once_in_the_global_order() {
        let (pos, gid, kind) = lattice();
        let kernel = WendlandC2::new(0.13);
        let radius = kernel.support();
        let n_owned = 700;
        let origin = Vector::new(-1.0, -1.0);
        let nb = Neighbours::build(&kernel, &pos, &gid, &kind, n_owned, origin);
        let key = |i: usize| {
            let mut c = cell_of(&pos[i], &origin, radius);
            c.reverse();
            (c, gid[i])
        };
        // The rows follow the global order, and each row's partners come after its particle,
        // in that order.
        let order: Vec<usize> = nb.order().iter().map(|&i| i as usize).collect();
        assert!(order.windows(2).all(|w| key(w[0]) < key(w[1])));
        let mut got = Vec::new();
        for (row, &i) in order.iter().enumerate() {
            let partners: Vec<usize> = nb.row(row).map(|p| p.j).collect();
            assert!(
                partners.iter().all(|&j| key(j) > key(i))
                    && partners.windows(2).all(|w| key(w[0]) < key(w[1])),
                "row of {i}"
            );
            for p in nb.row(row) {
                let (w, f) = kernel.w_and_f((pos[i] - pos[p.j]).norm());
                assert!(
                    (p.w - w).abs() <= 1e-12 * w && (p.f - f).abs() <= 1e-12 * f.abs(),
                    "kernel values of ({i}, {})",
                    p.j
                );
            }
            got.extend(partners.into_iter().map(|j| (i.min(j), i.max(j))));
        }
        got.sort();
        let want: Vec<(usize, usize)> = (0..pos.len())
            .flat_map(|i| (i + 1..pos.len()).map(move |j| (i, j)))
            .filter(|&(i, j)| (i < n_owned || j < n_owned) && (pos[i] - pos[j]).norm() < radius)
            .collect();
        assert!(!want.is_empty());
        assert_eq!(got, want, "each pair with an owned particle once, and no other");
        // Owned wall particles have their full lists, themselves included, in the global order.
        let walls: Vec<usize> = (0..n_owned).filter(|&i| kind[i] != FLUID).collect();
        let mut seen = Vec::new();
        for (w, entries) in nb.wall_rows() {
            let got: Vec<usize> = entries.map(|p| p.j).collect();
            let mut want: Vec<usize> =
                (0..pos.len()).filter(|&j| (pos[w] - pos[j]).norm() < radius).collect();
            want.sort_by_key(|&j| key(j));
            assert_eq!(got, want, "wall particle {w}");
            seen.push(w);
        }
        seen.sort();
        assert_eq!(seen, walls);
    }

    /// `cell_order` is the search's own order: particles stored in it are searched in storage
    /// order, and its buffers serve the next search as before.
    #[test]
    fn cell_order_is_the_search_order() {
        let (pos, gid, kind) = lattice();
        let k = WendlandC2::new(0.13);
        let origin = Vector::new(-1.0, -1.0);
        let mut nb = Neighbours::default();
        assert!(nb.cell_order(&[], &[], origin, k.support()).is_empty());
        let mut nb = Neighbours::build(&k, &pos, &gid, &kind, pos.len(), origin);
        let order = nb.cell_order(&pos, &gid, origin, k.support()).to_vec();
        assert!(!nb.is_built(), "the lists are dropped with the search's buffers");
        fn permuted<T: Copy>(v: &[T], order: &[u32]) -> Vec<T> {
            order.iter().map(|&k| v[k as usize]).collect()
        }
        let (pos, gid, kind) =
            (permuted(&pos, &order), permuted(&gid, &order), permuted(&kind, &order));
        let n = pos.len();
        nb.rebuild(&k, &pos, &gid, &kind, n, origin);
        assert_eq!(nb.order(), (0..n as u32).collect::<Vec<_>>());
        let fresh = Neighbours::build(&k, &pos, &gid, &kind, n, origin);
        assert!((0..n).all(|row| nb.partners(row) == fresh.partners(row)));
    }

    /// A row's particle and its entries' partners and W and F bits, by global id.
    type RowBits = (u64, Vec<(u64, u64, u64)>);

    /// Every row's partners, W and F bits, and every owned wall particle's row, by global id.
    fn bits(nb: &Neighbours, gid: &[u64]) -> Vec<RowBits> {
        let entries = |row: &mut dyn Iterator<Item = Pair>| -> Vec<(u64, u64, u64)> {
            row.map(|p| (gid[p.j], p.w.to_bits(), p.f.to_bits())).collect()
        };
        let rows = nb.order().iter().enumerate();
        let mut out: Vec<_> =
            rows.map(|(row, &i)| (gid[i as usize], entries(&mut nb.row(row)))).collect();
        out.extend(nb.wall_rows().map(|(i, mut e)| (u64::MAX - gid[i], entries(&mut e))));
        out
    }

    /// Lists kept with a skin and refined at moved positions are bitwise those of a search
    /// there, also where particles changed cell (which changes the global order).
    #[test]
    fn refined_lists_are_those_of_a_search() {
        let (mut pos, gid, kind) = lattice();
        let k = WendlandC2::new(0.13);
        let (n_owned, origin, skin) = (700, Vector::new(-1.0, -1.0), 0.04);
        let mut nb = Neighbours::default();
        let at = Held { pos: &pos, gid: &gid, kind: &kind, n_owned, origin };
        nb.rebuild_with_skin(&k, &at, skin);
        let fresh = Neighbours::build(&k, &pos, &gid, &kind, n_owned, origin);
        assert_eq!(bits(&nb, &gid), bits(&fresh, &gid));
        let cells = |pos: &[Vector]| -> Vec<[i64; DIM]> {
            pos.iter().map(|x| cell_of(x, &origin, k.support())).collect()
        };
        let before = cells(&pos);
        for step in 1..=4 {
            for (i, x) in pos.iter_mut().enumerate() {
                let a = ((i as u64 * 7919) % 1000) as f64 / 1000.0;
                let move_by = 0.0049 * Vector::new((6.3 * a).cos(), (6.3 * a).sin());
                *x += move_by;
            }
            let at = Held { pos: &pos, gid: &gid, kind: &kind, n_owned, origin };
            nb.refine(&k, &at);
            let fresh = Neighbours::build(&k, &pos, &gid, &kind, n_owned, origin);
            assert_eq!(bits(&nb, &gid), bits(&fresh, &gid), "step {step}");
        }
        let changed = cells(&pos).iter().zip(&before).filter(|(a, b)| a != b).count();
        assert!(changed > 10, "{changed} particles changed cell");
    }

    #[test]
    fn integer_floor_is_floor() {
        for v in [
            -2.5,
            -2.0,
            -1e-300,
            -0.0,
            0.0,
            1e-300,
            0.999_999_999_999_999_9,
            1.0,
            3.5,
            -7.000_000_000_000_001,
            1e15 + 0.5,
        ] {
            assert_eq!(floor(v), v.floor() as i64, "floor({v})");
        }
    }

    #[test]
    fn order_does_not_depend_on_storage_order() {
        let (pos, gid, kind) = lattice();
        let k = WendlandC2::new(0.125);
        let n = pos.len();
        let a = Neighbours::build(&k, &pos, &gid, &kind, n, Vector::zeros());
        fn reversed<T: Copy>(v: &[T]) -> Vec<T> {
            v.iter().rev().copied().collect()
        }
        let (pos_r, gid_r, kind_r) = (reversed(&pos), reversed(&gid), reversed(&kind));
        let b = Neighbours::build(&k, &pos_r, &gid_r, &kind_r, n, Vector::zeros());
        let rows = |nb: &Neighbours, gid: &[u64]| -> Vec<(u64, Vec<u64>)> {
            nb.order()
                .iter()
                .enumerate()
                .map(|(row, &i)| (gid[i as usize], nb.row(row).map(|p| gid[p.j]).collect()))
                .collect()
        };
        assert_eq!(rows(&a, &gid), rows(&b, &gid_r));
    }
}
