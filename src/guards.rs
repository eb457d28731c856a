//! Guards: a run stops, on every rank at once, as soon as its state is no longer physical (a
//! non-finite value, a particle outside the domain, a number density far from the lattice's, or
//! a time step collapsing below its floor). No warn-and-continue: the driver writes a final
//! snapshot for inspection and the job exits non-zero with the step, the particle and the cause.

use crate::math::{Vector, DIM};
use crate::params::Params;
use crate::particles::{Particles, FLUID};

/// Number density bounds as fractions of the lattice's n0: far outside what compression,
/// thermal expansion and the kernel sums at walls produce.
pub const DENSITY_BOUNDS: (f64, f64) = (0.5, 2.0);

/// A run stopped by a guard. Every rank returns one; `cause` is set on the ranks that saw it.
#[derive(Debug)]
pub struct GuardStop {
    /// Steps completed when the guard tripped: the step of the final snapshot.
    pub step: u64,
    /// What this rank saw, if it tripped here.
    pub cause: Option<String>,
}

impl std::fmt::Display for GuardStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.cause {
            Some(c) => write!(f, "after step {}: {c}", self.step),
            None => write!(f, "after step {}: stopped by a guard on another rank", self.step),
        }
    }
}

impl std::error::Error for GuardStop {}

/// The first owned fluid particle whose position is non-finite, outside the domain or behind
/// the surface of a wall. A pass without branches over all of them comes first; only when it
/// finds one is the first one sought, with its cause.
pub fn escaped(p: &Particles, prm: &Params) -> Option<String> {
    let (lo, hi) = (prm.origin(), prm.far_corner());
    // False for a NaN or infinite coordinate too.
    let in_box = |x: &Vector| (0..DIM).fold(true, |ok, d| ok & (x[d] > lo[d]) & (x[d] < hi[d]));
    let wall_entered = |x: &Vector| prm.walls.iter().find(|w| w.distance(x) < 0.0);
    let clear_of_walls =
        |x: &Vector| prm.walls.iter().fold(true, |ok, w| ok & (w.distance(x) >= 0.0));
    if all_owned_fluid(p, &p.pos, |x| in_box(x) & clear_of_walls(x)) {
        return None;
    }
    (0..p.n_owned).filter(|&i| p.kind[i] == FLUID).find_map(|i| {
        let x = p.pos[i];
        let state = || match &p.vel {
            Some(v) => format!("(position {:?}, velocity {:?})", x.as_slice(), v[i].as_slice()),
            None => format!("(position {:?})", x.as_slice()),
        };
        if !in_box(&x) {
            return Some(format!(
                "in the next drift, fluid particle {} left the domain {}",
                p.gid[i],
                state()
            ));
        }
        wall_entered(&x).map(|w| {
            format!(
                "in the next drift, fluid particle {} entered the {} wall {}",
                p.gid[i],
                w.side,
                state()
            )
        })
    })
}

/// The first owned fluid particle with a non-finite velocity, acceleration, temperature or
/// heating rate, or a number density outside `DENSITY_BOUNDS`. As in `escaped`, a pass without
/// branches comes first.
pub fn unphysical(p: &Particles, prm: &Params) -> Option<String> {
    // The bounds on n itself, so that no particle divides.
    let (n_lo, n_hi) = (DENSITY_BOUNDS.0 * prm.n0, DENSITY_BOUNDS.1 * prm.n0);
    let finite_vector = |v: &Vector| v.iter().fold(true, |ok, c| ok & c.is_finite());
    let finite_scalar = |v: &f64| v.is_finite();
    let in_bounds = |n: &f64| (*n >= n_lo) & (*n <= n_hi);
    let all_vectors =
        |f: &Option<Vec<Vector>>| f.as_ref().is_none_or(|v| all_owned_fluid(p, v, finite_vector));
    let all_scalars =
        |f: &Option<Vec<f64>>| f.as_ref().is_none_or(|v| all_owned_fluid(p, v, finite_scalar));
    if all_vectors(&p.vel)
        & all_vectors(&p.acc)
        & all_scalars(&p.temp)
        & all_scalars(&p.energy_rate)
        & all_owned_fluid(p, &p.n, in_bounds)
    {
        return None;
    }
    (0..p.n_owned).filter(|&i| p.kind[i] == FLUID).find_map(|i| {
        let finite = |name: &str, ok: bool| (!ok).then(|| format!("fluid particle {} has a non-finite {name}", p.gid[i]));
        finite("velocity", p.vel.as_ref().is_none_or(|v| finite_vector(&v[i])))
            .or_else(|| finite("acceleration", p.acc.as_ref().is_none_or(|a| finite_vector(&a[i]))))
            .or_else(|| finite("temperature", p.temp.as_ref().is_none_or(|t| finite_scalar(&t[i]))))
            .or_else(|| finite("heating rate", p.energy_rate.as_ref().is_none_or(|r| finite_scalar(&r[i]))))
            .or_else(|| {
                (!in_bounds(&p.n[i])).then(|| {
                    format!(
                        "fluid particle {} has number density {:.4} n0, outside [{}, {}] n0 (position {:?})",
                        p.gid[i],
                        p.n[i] / prm.n0,
                        DENSITY_BOUNDS.0,
                        DENSITY_BOUNDS.1,
                        p.pos[i].as_slice()
                    )
                })
            })
    })
}

/// Whether `ok` holds for `field` of every owned fluid particle: every particle is visited, with
/// no branch and no early exit, so that the pass compiles to straight-line (vector) code.
#[inline(always)]
fn all_owned_fluid<T>(p: &Particles, field: &[T], ok: impl Fn(&T) -> bool) -> bool {
    let n = p.n_owned;
    p.kind[..n]
        .iter()
        .zip(&field[..n])
        .fold(true, |all, (&kind, x)| all & ((kind != FLUID) | ok(x)))
}
