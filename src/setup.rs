//! Initial particles: a square lattice of fluid in the box [0, width] x [0, height] and
//! `wall_layers` layers of wall particles on every side that has a wall. Left and right walls
//! include the corners. Global ids: fluid row by row, then walls in group order.

use crate::math::Vector;
use crate::params::Params;
use crate::particles::{Kind, Particles, FLUID};

/// Every particle of the case (each rank makes them all and keeps its strip).
pub fn initial_particles(prm: &Params) -> Particles {
    let mut p = Particles::new(prm.flow, prm.thermal, prm.shifting > 0.0);
    let dx = prm.dx;
    let mut gid = 0u64;
    let mut add = |p: &mut Particles, kind: Kind, x: f64, y: f64, t: f64| {
        p.push(gid, kind, Vector::new(x, y), Vector::zeros(), prm.cp * t, t);
        gid += 1;
    };
    for j in 0..prm.ny {
        for i in 0..prm.nx {
            add(&mut p, FLUID, (i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx, prm.t_init);
        }
    }
    let layers = prm.wall_layers as i64;
    let (nx, ny) = (prm.nx as i64, prm.ny as i64);
    let has = |side: &str| prm.walls.iter().any(|w| w.side == side);
    let (ylo, yhi) = (if has("bottom") { -layers } else { 0 }, if has("top") { ny + layers } else { ny });
    for (g, wall) in prm.walls.iter().enumerate() {
        let kind = (g + 1) as Kind;
        let t = wall.temperature.unwrap_or(prm.t_init);
        let cells: Vec<(i64, i64)> = match wall.side {
            "left" => (0..layers).flat_map(|l| (ylo..yhi).map(move |j| (-1 - l, j))).collect(),
            "right" => (0..layers).flat_map(|l| (ylo..yhi).map(move |j| (nx + l, j))).collect(),
            "bottom" => (0..layers).flat_map(|l| (0..nx).map(move |i| (i, -1 - l))).collect(),
            "top" => (0..layers).flat_map(|l| (0..nx).map(move |i| (i, ny + l))).collect(),
            _ => unreachable!("sides are fixed"),
        };
        for (i, j) in cells {
            add(&mut p, kind, (i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx, t);
        }
    }
    p.n_owned = p.len();
    p
}
