//! `thermosph run --init-from SNAPSHOT`: a new run (time 0, step 0, the case's own particles)
//! whose fluid particles start with the temperature (and the energy cp T that goes with it) and
//! the velocity of another run's snapshot, of the same box at any resolution. Wall particles
//! keep what the case gives them.
//!
//! Each new fluid particle i takes the Shepard-normalised kernel interpolation of the
//! snapshot's fluid particles j, f_i = sum_j W(r_ij) f_j / sum_j W(r_ij), with the kernel and
//! smoothing length of the case that wrote the snapshot (its case text, stored in the file).
//! The sum is taken as f_0 + sum_j W_ij (f_j - f_0) / sum_j W_ij, f_0 the value of the first
//! particle summed, so that a constant field maps exactly. Where no snapshot particle lies
//! within the support, the particle takes the value of the nearest one (the lowest global id
//! among equals). The snapshot's particles are found through a grid of cells a support wide,
//! each cell's particles in global-id order, and the cells visited in a fixed order: every rank
//! reads the whole snapshot's fluid and computes its own particles from it, so the result is
//! the same bit for bit on any rank count.

use crate::domain::Ranks;
use crate::kernel::{Kernel, KernelKind};
use crate::math::{Vector, DIM};
use crate::params::Params;
use crate::particles::{Particles, FLUID};
use crate::restart::attr_text;
use anyhow::{ensure, Context, Result};
use std::path::{Path, PathBuf};

/// The fluid of a snapshot, as the mapping reads it.
pub struct Source {
    /// The snapshot file.
    pub path: PathBuf,
    /// The step it was written at.
    pub step: u64,
    /// The particle spacing of the run that wrote it (m).
    pub dx: f64,
    /// Positions of its fluid particles, in global-id order (m).
    pos: Vec<Vector>,
    /// Their temperatures (K), read when the new case transports heat.
    temp: Option<Vec<f64>>,
    /// Their velocities (m/s), read when the new case's particles move.
    vel: Option<Vec<Vector>>,
    /// The kernel and smoothing length (m) of the run that wrote it.
    kernel: KernelKind,
    h: f64,
    /// The box height where that run was periodic in y (then distances wrap in y).
    periodic_height: Option<f64>,
}

impl Source {
    /// Number of fluid particles in the snapshot.
    pub fn fluid(&self) -> usize {
        self.pos.len()
    }
}

/// Read the fluid of the snapshot at `path` for the case `prm` (collective over `ranks`: every
/// rank reads the whole file, and all accept it or all reject it).
pub fn read(path: &Path, prm: &Params, ranks: &Ranks) -> Result<Source> {
    let source = read_source(path, prm);
    let mut failed = [u64::from(source.is_err())];
    ranks.sum_u64(&mut failed);
    let s = source?;
    ensure!(failed[0] == 0, "{}: {} other rank(s) could not read it", path.display(), failed[0]);
    Ok(s)
}

/// The parameters of the case that wrote the snapshot `f` at `path`, checked against `prm`:
/// the same box.
fn source_params(f: &hdf5::File, path: &Path, prm: &Params) -> Result<Params> {
    let format = attr_text(f, path, "format")?;
    ensure!(
        format == crate::restart::FORMAT,
        "{}: not a thermosph snapshot (format {format:?})",
        path.display()
    );
    let text = attr_text(f, path, "case")?;
    let (_, src) = crate::params::load(&text, &[]).map_err(|e| {
        anyhow::anyhow!("{}: the case stored in it does not load: {e}", path.display())
    })?;
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
    ensure!(
        same(src.width, prm.width) && same(src.height, prm.height),
        "{}: a snapshot of a {} m x {} m box; this case's box is {} m x {} m",
        path.display(),
        src.width,
        src.height,
        prm.width,
        prm.height
    );
    Ok(src)
}

/// Dataset `name` of the snapshot `f` at `path` as `T`s, `width` a particle for `count`
/// particles; `why` says what needs it when it is missing.
fn dataset<T: hdf5::H5Type>(
    f: &hdf5::File,
    path: &Path,
    (name, width, count): (&str, usize, usize),
    why: &str,
) -> Result<Vec<T>> {
    let ds = f
        .dataset(name)
        .map_err(|_| anyhow::anyhow!("{}: no `{name}` dataset, which {why}", path.display()))?;
    let v: Vec<T> =
        ds.read_raw().with_context(|| format!("{}: reading dataset `{name}`", path.display()))?;
    ensure!(
        v.len() == width * count,
        "{}: dataset `{name}` holds {} values, not {} for its {count} particles",
        path.display(),
        v.len(),
        width * count
    );
    Ok(v)
}

/// One rank's reading of the snapshot (see `read`).
fn read_source(path: &Path, prm: &Params) -> Result<Source> {
    std::fs::metadata(path).with_context(|| format!("{}: cannot open it", path.display()))?;
    let f = hdf5::File::open(path).map_err(|e| {
        anyhow::anyhow!("{}: not a readable HDF5 file ({e}); it may be truncated", path.display())
    })?;
    let src = source_params(&f, path, prm)?;
    let kind: Vec<u8> = f.dataset("kind").and_then(|d| d.read_raw()).map_err(|_| {
        anyhow::anyhow!("{}: not a thermosph snapshot: no `kind` dataset", path.display())
    })?;
    let n = kind.len();
    let fluid = |values: Vec<f64>, w: usize| -> Vec<f64> {
        let kept = values.chunks_exact(w).zip(&kind).filter(|(_, &k)| k == FLUID);
        kept.flat_map(|(c, _)| c.iter().copied()).collect()
    };
    let vectors = |v: Vec<f64>| -> Vec<Vector> {
        fluid(v, DIM).chunks_exact(DIM).map(Vector::from_column_slice).collect()
    };
    let pos = vectors(dataset(&f, path, ("position", DIM, n), "every snapshot has")?);
    let temp = match prm.thermal {
        true => Some(fluid(
            dataset(&f, path, ("temperature", 1, n), "this case needs: it transports heat")?,
            1,
        )),
        false => None,
    };
    let vel = match prm.flow {
        true => Some(vectors(dataset(
            &f,
            path,
            ("velocity", DIM, n),
            "this case needs: its fluid moves",
        )?)),
        false => None,
    };
    ensure!(!pos.is_empty(), "{}: holds no fluid particles", path.display());
    let step = f.attr("step").and_then(|a| a.read_scalar::<u64>()).unwrap_or(0);
    Ok(Source {
        path: path.to_path_buf(),
        step,
        dx: src.dx,
        pos,
        temp,
        vel,
        kernel: src.kernel,
        h: src.h,
        periodic_height: src.periodic_y.then_some(src.height),
    })
}

/// The snapshot's fluid particles sorted into square-ish cells at least a support wide, each
/// cell's in global-id order.
struct Grid {
    /// The lower corner of cell (0, 0) (m).
    origin: Vector,
    /// Cell width and height (m).
    cell: [f64; 2],
    /// Cells along x and y.
    n: [usize; 2],
    /// Where each cell's particles start in `items` (one more entry than cells).
    start: Vec<usize>,
    /// Particle indices, cell by cell.
    items: Vec<usize>,
}

impl Grid {
    /// The grid of `src` for a kernel of support `support` (m).
    fn new(src: &Source, support: f64) -> Self {
        let (mut lo, mut hi) = (src.pos[0], src.pos[0]);
        for r in &src.pos {
            lo = lo.inf(r);
            hi = hi.sup(r);
        }
        let mut origin = lo;
        let mut n = [0; 2];
        let mut cell = [support; 2];
        for d in 0..2 {
            n[d] = (((hi[d] - lo[d]) / support).floor() as usize + 1).max(1);
        }
        if let Some(height) = src.periodic_height {
            // Cells tile the period exactly, so that neighbouring cells wrap.
            origin[1] = 0.0;
            n[1] = ((height / support).floor() as usize).max(1);
            cell[1] = height / n[1] as f64;
        }
        let mut grid = Self { origin, cell, n, start: vec![0; n[0] * n[1] + 1], items: Vec::new() };
        let cells: Vec<usize> = src.pos.iter().map(|r| grid.index(grid.cell_of(r))).collect();
        cells.iter().for_each(|&c| grid.start[c + 1] += 1);
        (0..n[0] * n[1]).for_each(|c| grid.start[c + 1] += grid.start[c]);
        let mut next = grid.start.clone();
        grid.items = vec![0; cells.len()];
        for (j, &c) in cells.iter().enumerate() {
            grid.items[next[c]] = j;
            next[c] += 1;
        }
        grid
    }

    /// The cell of `r`, clamped into the grid.
    fn cell_of(&self, r: &Vector) -> [usize; 2] {
        let mut c = [0; 2];
        for d in 0..2 {
            let k = ((r[d] - self.origin[d]) / self.cell[d]).floor();
            c[d] = (k.max(0.0) as usize).min(self.n[d] - 1);
        }
        c
    }

    fn index(&self, c: [usize; 2]) -> usize {
        c[1] * self.n[0] + c[0]
    }

    /// The cells next to `c` and `c` itself, in a fixed order (y, then x), each once; in y
    /// they wrap when `periodic`.
    fn around(&self, c: [usize; 2], periodic: bool) -> Vec<usize> {
        let mut cells = Vec::with_capacity(9);
        for dy in -1i64..=1 {
            let y = c[1] as i64 + dy;
            let y = match periodic {
                true => y.rem_euclid(self.n[1] as i64),
                false if y < 0 || y >= self.n[1] as i64 => continue,
                false => y,
            };
            for dx in -1i64..=1 {
                let x = c[0] as i64 + dx;
                if x >= 0 && x < self.n[0] as i64 {
                    let k = self.index([x as usize, y as usize]);
                    if !cells.contains(&k) {
                        cells.push(k);
                    }
                }
            }
        }
        cells
    }

    /// The particles of cell `k`.
    fn members(&self, k: usize) -> &[usize] {
        &self.items[self.start[k]..self.start[k + 1]]
    }
}

/// The temperature and velocity of one new particle.
struct Mapped {
    temp: Option<f64>,
    vel: Option<Vector>,
}

impl Source {
    /// The vector from snapshot particle `j` to `r`, wrapped in y where the run was periodic.
    fn offset(&self, r: &Vector, j: usize) -> Vector {
        let mut d = r - self.pos[j];
        if let Some(height) = self.periodic_height {
            d[1] -= height * (d[1] / height).round();
        }
        d
    }

    /// The values of snapshot particle `j`.
    fn at(&self, j: usize) -> Mapped {
        Mapped { temp: self.temp.as_ref().map(|t| t[j]), vel: self.vel.as_ref().map(|v| v[j]) }
    }

    /// The Shepard interpolation at `r` (see the module documentation), or none where no
    /// particle lies within the support.
    fn interpolate<K: Kernel>(&self, k: &K, grid: &Grid, r: &Vector) -> Option<Mapped> {
        let mut first: Option<Mapped> = None;
        let (mut sw, mut st, mut sv) = (0.0, 0.0, Vector::zeros());
        for cell in grid.around(grid.cell_of(r), self.periodic_height.is_some()) {
            for &j in grid.members(cell) {
                let w = k.w(self.offset(r, j).norm());
                if w <= 0.0 {
                    continue;
                }
                let f0 = first.get_or_insert_with(|| self.at(j));
                sw += w;
                if let (Some(t), Some(t0)) = (&self.temp, f0.temp) {
                    st += w * (t[j] - t0);
                }
                if let (Some(v), Some(v0)) = (&self.vel, f0.vel) {
                    sv += w * (v[j] - v0);
                }
            }
        }
        let f0 = first?;
        Some(Mapped { temp: f0.temp.map(|t0| t0 + st / sw), vel: f0.vel.map(|v0| v0 + sv / sw) })
    }

    /// The values of the snapshot particle nearest `r` (the first in global-id order among
    /// equals): rare (only where none lies within the support), so a plain scan.
    fn nearest(&self, r: &Vector) -> Mapped {
        let d2 = |j: usize| self.offset(r, j).norm_squared();
        let best = (1..self.pos.len()).fold(0, |b, j| if d2(j) < d2(b) { j } else { b });
        self.at(best)
    }
}

/// Set the temperature, energy (cp T, `prm.cp`) and velocity of the owned fluid particles of
/// `p` from `src`; returns how many took the nearest snapshot particle's values.
pub fn apply(src: &Source, prm: &Params, p: &mut Particles) -> u64 {
    crate::with_kernel!(src.kernel, src.h, k => map_owned(&k, src, prm.cp, p))
}

/// `apply` with the kernel `k`.
fn map_owned<K: Kernel>(k: &K, src: &Source, cp: f64, p: &mut Particles) -> u64 {
    let grid = Grid::new(src, k.support());
    let mut nearest = 0;
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let m = src.interpolate(k, &grid, &p.pos[i]).unwrap_or_else(|| {
            nearest += 1;
            src.nearest(&p.pos[i])
        });
        if let (Some(t), Some(temp), Some(u)) = (m.temp, &mut p.temp, &mut p.energy) {
            temp[i] = t;
            u[i] = cp * t;
        }
        if let (Some(v), Some(vel)) = (m.vel, &mut p.vel) {
            vel[i] = v;
        }
    }
    nearest
}
