//! Hard cases at reduced length: each must keep every guard (finite fields, particles inside
//! the fluid box, number density within bounds, time step above its floor; see `guards`),
//! conserve mass exactly, close the energy budget to round-off (the fluid's thermal energy gain
//! equals the heat through the walls) and stay within what its flow can physically reach: no
//! fluid particle faster than twice the peak speed of the steady flow, and no more kinetic
//! energy than the whole fluid moving at that peak speed. (The start-up of a heated cavity
//! overshoots its steady speeds: over these runs the fastest particle reaches 1.3-1.9 times
//! the steady peak, and the kinetic energy 0.2-0.8 of the bound.) `scripts/hard_cases.py` runs
//! them at full length and checks the heat balance at steady state.

use thermosph::domain::SerialDomain;
use thermosph::params;
use thermosph::particles::FLUID;
use thermosph::setup::initial_particles;
use thermosph::solver::Solver;

/// Peak speed of the steady flow on the cavity's centre lines, in units of a/L: de Vahl Davis
/// (1983) at Ra = 1e5 (v_max 68.59; the cavity whose right half conducts 1000 times less can
/// only be slower, and the large temperature difference, with density varying by 20%, has the
/// same Ra), at Ra = 1e6 (219.36), Le Quere (1991) at Ra = 1e7 (699.18); where no benchmark
/// exists, this code's own steady full-length run (`docs/hard_cases`: Pr = 7, 69.82; Pr = 0.01
/// at Ra = 1e4, 11.76 at its end time).
const RA_1E5: f64 = 68.59;

/// Run `case` (under cases/) with `overrides` for `steps` steps against the steady peak speed
/// `peak` (a/L); returns the largest fluid speed over the run as a fraction of `peak` and the
/// largest kinetic energy as a fraction of that of the whole fluid at `peak`.
fn hold(case: &str, overrides: &[&str], steps: u64, peak: f64) -> (f64, f64) {
    let text =
        std::fs::read_to_string(format!("{}/cases/{case}", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let sets: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let (_, prm) = params::load(&text, &sets).expect("case is valid");
    let mut s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
    let fluid = |s: &Solver<SerialDomain>| -> Vec<usize> {
        (0..s.p.n_owned).filter(|&i| s.p.kind[i] == FLUID).collect()
    };
    let n_fluid = fluid(&s).len();
    let peak_speed = peak * prm.alpha / prm.length;
    let bound = 0.5 * prm.mass * n_fluid as f64 * peak_speed.powi(2);
    let (mut fastest, mut most_energy) = (0.0f64, 0.0f64);
    while s.step < steps {
        s.advance().unwrap_or_else(|e| panic!("{case}: {e:#}"));
        let vel = s.p.vel.as_ref().expect("velocity");
        let fluid = fluid(&s);
        let ke: f64 = fluid.iter().map(|&i| 0.5 * prm.mass * vel[i].norm_squared()).sum();
        fastest = fluid.iter().map(|&i| vel[i].norm()).fold(fastest, f64::max);
        most_energy = most_energy.max(ke);
    }
    assert_eq!(fluid(&s).len(), n_fluid, "{case}: fluid particles lost");
    let b = s
        .energy_budget()
        .unwrap_or_else(|| panic!("{case}: a heated scene without an energy budget"));
    assert!(
        b.relative_residual.abs() < 1e-12,
        "{case}: energy budget off by {:e} of the heat through the walls",
        b.relative_residual
    );
    let (speed, energy) = (fastest / peak_speed, most_energy / bound);
    println!("{case}: {steps} steps to t = {:.4e} s; energy budget {:.1e}; fastest particle {speed:.3} of the steady peak {peak} a/L, kinetic energy {energy:.3} of the bound", s.time, b.relative_residual);
    assert!(
        speed < 2.0,
        "{case}: a fluid particle at {speed:.3} times the steady peak speed {peak} a/L"
    );
    assert!(
        energy < 1.0,
        "{case}: kinetic energy {energy:.3} of the whole fluid at the steady peak speed {peak} a/L"
    );
    (speed, energy)
}

#[test]
fn thin_boundary_layers_at_ra_1e6_and_1e7() {
    hold("hard/ra1e6_coarse.toml", &[], 4000, 219.36);
    hold("hard/ra1e7_coarse.toml", &[], 4000, 699.18);
}

#[test]
fn large_temperature_difference_with_thermal_expansion() {
    hold("cavity_ra1e5_thermal_expansion.toml", &["resolution.nx=30"], 6000, RA_1E5);
}

#[test]
fn conductivity_jump_of_1_to_1000() {
    hold("hard/conductivity_jump_1000.toml", &[], 4000, RA_1E5);
}

#[test]
fn low_and_high_prandtl_number() {
    hold("hard/prandtl_0.01.toml", &[], 4000, 11.76);
    hold("hard/prandtl_7.toml", &[], 4000, 69.82);
}

#[test]
fn very_coarse_lattice() {
    hold("hard/coarse_16.toml", &[], 6000, RA_1E5);
}
