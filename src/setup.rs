//! Initial particles: a square lattice of fluid in the box [0, width] x [0, height] and
//! `wall_layers` layers of wall particles on every side that has a wall. Left and right walls
//! include the corners. Global ids: fluid row by row, then walls in group order.

use crate::math::Vector;
use crate::params::{Params, Side};
use crate::particles::{Kind, Particles, FLUID};

/// Heights of the fluid rows: uniform, or, where gravity acts on the equation of state, spaced
/// for hydrostatic balance (Params::rest, physics::Hydrostatic) so the run does not start with
/// a collapse: rows sit where the cumulative mass per column reaches (j + 1/2) rho0 dx.
pub fn row_heights(prm: &Params) -> Vec<f64> {
    let uniform = |j: usize| (j as f64 + 0.5) * prm.dx;
    match &prm.rest {
        Some(state) => (0..prm.ny).map(|j| state.height_of_mass(uniform(j) * prm.rho0)).collect(),
        None => (0..prm.ny).map(uniform).collect(),
    }
}

/// Every particle of the case in global id order, handed to `visit` as (global id, kind,
/// position, temperature).
fn lattice(prm: &Params, mut visit: impl FnMut(u64, Kind, Vector, f64)) {
    let dx = prm.dx;
    let mut gid = 0u64;
    let mut add = |kind: Kind, x: f64, y: f64, t: f64| {
        visit(gid, kind, Vector::new(x, y), t);
        gid += 1;
    };
    for y in row_heights(prm) {
        for i in 0..prm.nx {
            add(FLUID, (i as f64 + 0.5) * dx, y, prm.t_init);
        }
    }
    let layers = prm.wall_layers as i64;
    let (nx, ny) = (prm.nx as i64, prm.ny as i64);
    let has = |side: Side| prm.walls.iter().any(|w| w.side == side);
    let (ylo, yhi) = (
        if has(Side::Bottom) { -layers } else { 0 },
        if has(Side::Top) { ny + layers } else { ny },
    );
    for (g, wall) in prm.walls.iter().enumerate() {
        let kind = (g + 1) as Kind;
        let t = wall.temperature.unwrap_or(prm.t_init);
        let cells: Vec<(i64, i64)> = match wall.side {
            Side::Left => (0..layers).flat_map(|l| (ylo..yhi).map(move |j| (-1 - l, j))).collect(),
            Side::Right => (0..layers).flat_map(|l| (ylo..yhi).map(move |j| (nx + l, j))).collect(),
            Side::Bottom => (0..layers).flat_map(|l| (0..nx).map(move |i| (i, -1 - l))).collect(),
            Side::Top => (0..layers).flat_map(|l| (0..nx).map(move |i| (i, ny + l))).collect(),
        };
        for (i, j) in cells {
            add(kind, (i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx, t);
        }
    }
}

/// The numbers of fluid and of wall particles of the case, from the lattice's dimensions
/// (no particle is made, so any size answers at once): the fluid nx x ny, left and right walls
/// `wall_layers` columns as tall as the fluid and the bottom and top layers, bottom and top
/// walls `wall_layers` rows as wide as the fluid.
pub fn particle_counts(prm: &Params) -> (u64, u64) {
    let (nx, ny, layers) = (prm.nx as u64, prm.ny as u64, prm.wall_layers as u64);
    let has = |side: Side| prm.walls.iter().any(|w| w.side == side) as u64;
    let column = ny + layers * (has(Side::Bottom) + has(Side::Top));
    let wall =
        prm.walls.iter().map(|w| layers * if w.side.axis() == 0 { column } else { nx }).sum();
    (nx * ny, wall)
}

/// The number of particles of the case.
pub fn particle_count(prm: &Params) -> usize {
    let (fluid, wall) = particle_counts(prm);
    (fluid + wall) as usize
}

/// The x coordinate of every initial particle, in global id order (8 bytes a particle, for the
/// strip boundaries before any rank makes its particles).
pub fn initial_x(prm: &Params) -> Vec<f64> {
    let mut xs = Vec::new();
    lattice(prm, |_, _, r, _| xs.push(r.x));
    xs
}

/// Every initial particle of the case, in global id order.
pub fn initial_particles(prm: &Params) -> Particles {
    initial_particles_where(prm, |_| true)
}

/// The initial particles at positions where `keep` holds, in global id order: each rank makes
/// only those of its own strip.
pub fn initial_particles_where(prm: &Params, keep: impl Fn(&Vector) -> bool) -> Particles {
    let mut p = Particles::new(prm.flow, prm.thermal, prm.shifting > 0.0, !prm.regions.is_empty());
    lattice(prm, |gid, kind, r, t| {
        if keep(&r) {
            p.push(gid, kind, r, Vector::zeros(), [prm.cp * t, t], prm.conductivity_at(&r));
        }
    });
    p.n_owned = p.len();
    p
}
