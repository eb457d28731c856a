//! Hard cases at reduced length: each must keep every guard (finite fields, particles inside
//! the fluid box, number density within bounds, time step above its floor; see `guards`),
//! conserve mass exactly, close the energy budget to round-off (the fluid's thermal energy gain
//! equals the heat through the walls) and keep the kinetic energy below that of the whole fluid
//! moving at the free-fall speed sqrt(g beta dT L). `scripts/hard_cases.py` runs them at full
//! length and checks the heat balance at steady state.

use thermosph::case;
use thermosph::domain::SerialDomain;
use thermosph::params;
use thermosph::particles::FLUID;
use thermosph::setup::initial_particles;
use thermosph::solver::Solver;

/// Run `case` (under cases/) with `overrides` for `steps` steps; returns the largest kinetic
/// energy over the run as a fraction of the bound.
fn hold(case: &str, overrides: &[&str], steps: u64) -> f64 {
    let text = std::fs::read_to_string(format!("{}/cases/{case}", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let sets: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let c = case::parse(&text, &sets).expect("case parses");
    let prm = params::derive(&c, &text, &[]).expect("case is valid");
    let mut s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
    let fluid = |s: &Solver<SerialDomain>| (0..s.p.n_owned).filter(|&i| s.p.kind[i] == FLUID).count();
    let n_fluid = fluid(&s);
    let bound = 0.5 * prm.mass * n_fluid as f64 * prm.velocity_scale.powi(2);
    let mut worst = 0.0f64;
    while s.step < steps {
        s.advance().unwrap_or_else(|e| panic!("{case}: {e:#}"));
        let ke: f64 = (0..s.p.n_owned).filter(|&i| s.p.kind[i] == FLUID).map(|i| 0.5 * prm.mass * s.p.vel.as_ref().expect("velocity")[i].norm_squared()).sum();
        worst = worst.max(ke / bound);
    }
    assert_eq!(fluid(&s), n_fluid, "{case}: fluid particles lost");
    if let Some(b) = s.energy_budget() {
        println!("{case}: energy budget {b:?}");
        assert!(b.relative_residual.abs() < 1e-12, "{case}: energy budget off by {:e} of the heat through the walls", b.relative_residual);
    }
    println!("{case}: {steps} steps to t = {:.4e} s, largest kinetic energy {worst:.3e} of the bound", s.time);
    assert!(worst < 1.0, "{case}: kinetic energy {worst} of the free-fall bound");
    worst
}

#[test]
fn thin_boundary_layers_at_ra_1e6_and_1e7() {
    hold("hard/ra1e6_coarse.toml", &[], 4000);
    hold("hard/ra1e7_coarse.toml", &[], 4000);
}

#[test]
fn large_temperature_difference_with_thermal_expansion() {
    hold("cavity_ra1e5_thermal_expansion.toml", &["resolution.nx=30"], 6000);
}

#[test]
fn conductivity_jump_of_1_to_1000() {
    hold("hard/conductivity_jump_1000.toml", &[], 4000);
}

#[test]
fn low_and_high_prandtl_number() {
    hold("hard/prandtl_0.01.toml", &[], 4000);
    hold("hard/prandtl_7.toml", &[], 4000);
}

#[test]
fn very_coarse_lattice() {
    hold("hard/coarse_16.toml", &[], 6000);
}
