//! `thermosph check`: the derived parameters of a case, in both physical and dimensionless form.

use crate::case::Case;
use crate::params::Params;
use crate::physics::timestep;
use crate::pipeline::Pipeline;
use crate::setup::particle_counts;
use std::fmt::Write;

/// Keys neither the file nor a `--set` (`overridden`) gives, which took their default, as
/// `key = value`.
pub fn defaulted_keys(case: &Case, text: &str, overridden: &[String]) -> Vec<String> {
    let Ok(effective) = toml::to_string(case) else { return Vec::new() };
    let Ok(table) = effective.parse::<toml::Table>() else { return Vec::new() };
    let mut out = Vec::new();
    let mut stack: Vec<(String, &toml::Value)> =
        table.iter().map(|(k, v)| (k.clone(), v)).collect();
    while let Some((key, v)) = stack.pop() {
        match v {
            toml::Value::Table(t) => stack.extend(t.iter().map(|(k, x)| (format!("{key}.{k}"), x))),
            // Arrays of tables (regions) are written whole or not at all.
            toml::Value::Array(_) if key.starts_with("regions") => {}
            other if crate::case::line_of(text, &key).is_none() && !overridden.contains(&key) => {
                out.push(format!("{key} = {other}"))
            }
            _ => {}
        }
    }
    out.sort();
    out
}

/// Keys the file writes that have no effect in this scene: the adiabatic-wall treatment without
/// adiabatic walls, the reference temperature without a buoyancy model that reads it.
pub fn unused_keys(prm: &Params, text: &str) -> Vec<String> {
    use crate::physics::{BodyForce, EquationOfState};
    let adiabatic = prm.thermal && prm.walls.iter().any(|w| w.temperature.is_none());
    let reads_t0 = matches!(prm.body, BodyForce::Boussinesq { .. })
        || matches!(
            prm.eos,
            Some(EquationOfState::Modified { .. } | EquationOfState::ThermalExpansion { .. })
        );
    [("thermal.adiabatic_walls", !adiabatic), ("thermal.reference_temperature", !reads_t0)]
        .into_iter()
        .filter(|&(key, unused)| unused && crate::case::line_of(text, key).is_some())
        .map(|(key, _)| format!("{key} (line {})", crate::case::line_of(text, key).unwrap_or(0)))
        .collect()
}

/// A human-readable description of what the case will run; `text` is the file as written,
/// `overridden` the keys given with `--set`.
pub fn describe(case: &Case, prm: &Params, text: &str, overridden: &[String]) -> String {
    let mut s = String::new();
    // Writing to a String does not fail.
    let _ = (|| -> std::fmt::Result {
        if !case.title.is_empty() {
            writeln!(s, "case: {}", case.title)?;
        }
        lattice(&mut s, prm)?;
        fluid(&mut s, prm)?;
        flow(&mut s, prm)?;
        run(&mut s, prm)?;
        walls(&mut s, prm)?;
        scene(&mut s, case, prm, text, overridden)
    })();
    s
}

/// Particles, memory, periodicity, spacing, kernel and particle mass.
fn lattice(s: &mut String, prm: &Params) -> std::fmt::Result {
    let (fluid, wall) = particle_counts(prm);
    writeln!(
        s,
        "particles: {} ({} fluid {} x {}, {} wall in {} layers)",
        fluid + wall,
        fluid,
        prm.nx,
        prm.ny,
        wall,
        prm.wall_layers
    )?;
    writeln!(
        s,
        "memory: about {} on one rank, {} a rank on 2, {} a rank on 4 (about {} bytes a particle); this machine has {} available",
        crate::memory::gigabytes(crate::memory::estimate_per_rank(prm, 1)),
        crate::memory::gigabytes(crate::memory::estimate_per_rank(prm, 2)),
        crate::memory::gigabytes(crate::memory::estimate_per_rank(prm, 4)),
        crate::memory::BYTES_PER_PARTICLE,
        crate::procfs::mem_available().map_or("an unknown amount".into(), crate::memory::gigabytes)
    )?;
    if prm.periodic_y {
        writeln!(s, "periodic along y with period {} m", prm.height)?;
    }
    writeln!(
        s,
        "spacing dx = {:.6e} m, h = {:.6e} m, support = {:.6e} m, kernel {:?}",
        prm.dx, prm.h, prm.support, prm.kernel
    )?;
    writeln!(
        s,
        "particle mass = {:.6e} kg per unit depth, lattice number density = {:.6e} 1/m^2",
        prm.mass, prm.n0
    )
}

/// The fluid's properties, its dimensionless groups and the conductivity regions.
fn fluid(s: &mut String, prm: &Params) -> std::fmt::Result {
    writeln!(
        s,
        "fluid: rho0 = {} kg/m^3, mu = {:.6e} Pa s, nu = {:.6e} m^2/s",
        prm.rho0, prm.mu, prm.nu
    )?;
    if prm.thermal {
        writeln!(
            s,
            "       k = {:.6e} W/(m K), c_p = {} J/(kg K), a = {:.6e} m^2/s, beta = {:.6e} 1/K",
            prm.k, prm.cp, prm.alpha, prm.beta
        )?;
        writeln!(
            s,
            "groups: Ra = {:.6e}, Pr = {:.6}, L = {} m, dT = {} K, g = {} m/s^2",
            prm.rayleigh, prm.prandtl, prm.length, prm.delta_t, prm.gravity
        )?;
    }
    for g in &prm.regions {
        writeln!(
            s,
            "region x [{}, {}] y [{}, {}] m: k = {:.6e} W/(m K)",
            g.lo.x, g.hi.x, g.lo.y, g.hi.y, g.k
        )?;
    }
    if prm.wall_speed > 0.0 && prm.nu > 0.0 {
        writeln!(
            s,
            "groups: Re = U L/nu = {:.6e} with the wall speed U = {} m/s, L = {} m",
            prm.wall_speed * prm.length / prm.nu,
            prm.wall_speed,
            prm.length
        )?;
    }
    Ok(())
}

/// The velocity scale, the sound speed and what the equation of state makes of buoyancy.
fn flow(s: &mut String, prm: &Params) -> std::fmt::Result {
    if prm.flow {
        let unit = if prm.alpha > 0.0 {
            format!("; benchmark unit a/L = {:.6e} m/s", prm.alpha / prm.length)
        } else {
            String::new()
        };
        writeln!(
            s,
            "velocity scale {:.6e} m/s (the larger of sqrt(g beta dT L) and the wall speed){unit}",
            prm.velocity_scale
        )?;
        writeln!(
            s,
            "sound speed c0 = {:.6e} m/s (Mach {:.3} at the velocity scale)",
            prm.c0,
            prm.velocity_scale / prm.c0
        )?;
    }
    if let Some(crate::physics::EquationOfState::Modified { rho0, beta, .. }) = prm.eos {
        // At fixed p, rho - rho0 scales with 1/(1 + beta (T - T0)): an effective expansion
        // beta (rho - rho0)/rho, with rho the local density (mean: the fill density).
        let b_eff = beta * (1.0 - rho0 / prm.rho0);
        let ra_eff = if prm.nu > 0.0 && prm.alpha > 0.0 {
            prm.gravity * b_eff * prm.delta_t * prm.length.powi(3) / (prm.nu * prm.alpha)
        } else {
            0.0
        };
        writeln!(s, "modified EOS: effective expansion beta_eos (1 - rho0_eos/rho) = {b_eff:.4e} 1/K at the mean density, effective Ra = {ra_eff:.4e} (varies with depth as rho - rho0_eos; hydrostatic compression g H/c0^2 = {:.3})", prm.gravity * prm.height / (prm.c0 * prm.c0))?;
    }
    if let Some(crate::physics::EquationOfState::ThermalExpansion { beta, .. }) = prm.eos {
        writeln!(s, "thermal-expansion EOS: beta dT = {:.4} (Boussinesq needs beta dT << 1), hydrostatic compression g H/c0^2 = {:.3}", beta * prm.delta_t, prm.gravity * prm.height / (prm.c0 * prm.c0))?;
    }
    Ok(())
}

/// The time-step limits at rest and the run's length, snapshots and steady window.
fn run(s: &mut String, prm: &Params) -> std::fmt::Result {
    let c0 = if prm.flow { prm.c0 } else { 0.0 };
    let nu = if prm.flow { prm.nu } else { 0.0 };
    let a = if prm.thermal { prm.alpha_max } else { 0.0 };
    let [ac, vi, th, _] = timestep::limits(prm.h, c0, nu, a, 0.0, 0.0);
    writeln!(s, "dt limits at rest: acoustic {ac:.4e} s, viscous {vi:.4e} s, thermal {th:.4e} s (force limit set by the run)")?;
    let dt = ac.min(vi).min(th);
    writeln!(s, "run: end time {:.4e} s (about {:.0} steps at {:.4e} s), snapshots every {:.4e} s, steady window {:.4e} s{}",
        prm.end_time, prm.end_time / dt, dt, prm.output_interval, prm.steady_window,
        if prm.stop_at_steady { ", stops when steady" } else { "" })
}

/// Each wall's side, thermal condition and motion.
fn walls(s: &mut String, prm: &Params) -> std::fmt::Result {
    let wall = |w: &crate::walls::WallGroup| {
        let thermal = match w.temperature {
            Some(t) => format!(" isothermal {t} K"),
            None if prm.thermal => " adiabatic".to_string(),
            None => String::new(),
        };
        let motion = if w.velocity.norm() > 0.0 {
            format!(" sliding at {:?} m/s", w.velocity.as_slice())
        } else {
            " at rest".to_string()
        };
        format!("{}{thermal}{motion}", w.side)
    };
    let walls = if prm.walls.is_empty() {
        "none".to_string()
    } else {
        prm.walls.iter().map(wall).collect::<Vec<_>>().join(", ")
    };
    writeln!(s, "walls: {walls}")
}

/// The effects and the pipeline's stages, the unused keys and the defaults taken.
fn scene(
    s: &mut String,
    case: &Case,
    prm: &Params,
    text: &str,
    overridden: &[String],
) -> std::fmt::Result {
    writeln!(s, "active effects: {}", prm.effects().join(", "))?;
    writeln!(s, "pipeline stages: {}", Pipeline::new(prm).names().join(" -> "))?;
    let unused = unused_keys(prm, text);
    if !unused.is_empty() {
        writeln!(s, "unused, no effect in this scene: {}", unused.join(", "))?;
    }
    let defaults = defaulted_keys(case, text, overridden);
    if !defaults.is_empty() {
        writeln!(s, "defaults taken: {}", defaults.join(", "))?;
    }
    Ok(())
}
