//! Physics through the library on one process (`SerialDomain`): conservation to round-off and
//! the 1-D steady conduction profile.

use thermosph::domain::SerialDomain;
use thermosph::kernel::{Kernel, WendlandC2};
use thermosph::math::Vector;
use thermosph::params::{self, Params};
use thermosph::particles::{Particles, FLUID};
use thermosph::setup::initial_particles;
use thermosph::solver::Solver;

fn params(text: &str) -> Params {
    params::load(text, &[]).expect("case is valid").1
}

/// A pseudo-random number in [-1, 1) from an integer (no dependency on a generator crate).
fn noise(k: u64) -> f64 {
    let x = k.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

#[test]
fn momentum_is_conserved_without_walls_or_body_force() {
    let prm = params(
        r#"
        [geometry]
        width = 1.0
        height = 1.0
        [resolution]
        nx = 20
        [fluid]
        density = 1000.0
        viscosity = 0.05
        [flow]
        buoyancy = "none"
        sound_speed = 10.0
        background_pressure = 0.05
        artificial_viscosity = 0.1
        [run]
        end_time = 1.0
        "#,
    );
    assert!(prm.effects().iter().any(|e| e == "artificial viscosity"));
    let mut p = initial_particles(&prm);
    for i in 0..p.len() {
        p.vel.as_mut().expect("velocity")[i] =
            Vector::new(noise(2 * i as u64), noise(2 * i as u64 + 1)) * 0.5;
    }
    let mut s = Solver::new(prm, p, SerialDomain).unwrap();
    let before = s.local_momentum();
    let scale: f64 =
        (0..s.p.n_owned).map(|i| s.prm.mass * s.p.vel.as_ref().expect("velocity")[i].norm()).sum();
    for _ in 0..200 {
        s.advance().unwrap();
    }
    let drift = (s.local_momentum() - before).norm() / scale;
    assert!(drift < 1e-13, "relative momentum change {drift:e}");
    // The flow did something: velocities changed.
    let moved: f64 = (0..s.p.n_owned).map(|i| s.p.vel.as_ref().expect("velocity")[i].norm()).sum();
    assert!(moved.is_finite() && moved > 0.0);
}

const ADIABATIC_BOX: &str = r#"
    [geometry]
    width = 1.0
    height = 1.0
    [resolution]
    nx = 24
    [fluid]
    density = 1.0
    viscosity = 0.01
    conductivity = 0.01
    heat_capacity = 1.0
    expansion = 1.0
    [walls.left]
    [walls.right]
    [walls.bottom]
    [walls.top]
    [thermal]
    initial_temperature = 0.5
    [flow]
    gravity = 1.0
    buoyancy = "boussinesq"
    sound_speed = 5.0
    [run]
    end_time = 10.0
"#;

#[test]
fn thermal_energy_is_conserved_with_adiabatic_walls() {
    conserves_thermal_energy(ADIABATIC_BOX);
}

#[test]
fn thermal_energy_is_conserved_with_mirrored_adiabatic_walls() {
    conserves_thermal_energy(&ADIABATIC_BOX.replace(
        "initial_temperature = 0.5",
        "initial_temperature = 0.5\n    adiabatic_walls = \"mirror\"",
    ));
}

fn conserves_thermal_energy(text: &str) {
    let prm = params(text);
    let mut p = initial_particles(&prm);
    // Hot left half, cold right half: heat flows and buoyancy stirs the fluid. Jittered
    // positions make the number density uneven, so only exact pair antisymmetry conserves.
    for i in 0..p.len() {
        if p.kind[i] == FLUID {
            p.pos[i] += Vector::new(noise(3 * i as u64), noise(3 * i as u64 + 1)) * (0.1 * prm.dx);
            let t = if p.pos[i].x < 0.5 { 1.0 } else { 0.0 };
            p.temp.as_mut().unwrap()[i] = t;
            p.energy.as_mut().unwrap()[i] = prm.cp * t;
        }
    }
    let mut s = Solver::new(prm, p, SerialDomain).unwrap();
    let before = s.local_thermal_energy();
    for _ in 0..300 {
        s.advance().unwrap();
    }
    let after = s.local_thermal_energy();
    assert!(
        ((after - before) / before).abs() < 1e-12,
        "relative energy change {:e}",
        (after - before) / before
    );
    // Heat did flow: the sharp front has spread.
    let t = s.p.temp.as_ref().unwrap();
    let mixed =
        (0..s.p.n_owned).filter(|&i| s.p.kind[i] == FLUID && t[i] > 0.05 && t[i] < 0.95).count();
    assert!(mixed > 20, "only {mixed} particles between the two temperatures");
    let speed =
        (0..s.p.n_owned).map(|i| s.p.vel.as_ref().expect("velocity")[i].norm()).fold(0.0, f64::max);
    assert!(speed > 0.0, "buoyancy moved nothing");
}

#[test]
fn steady_conduction_between_isothermal_walls_is_linear() {
    let prm = params(SLAB);
    let mut s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
    while s.time < s.prm.end_time && !s.is_steady() {
        s.advance().unwrap();
    }
    assert!(s.is_steady(), "not steady by t = {}", s.time);
    let t = s.p.temp.as_ref().unwrap();
    let (mut worst, mut at) = (0.0f64, Vector::zeros());
    for ((&kind, r), &ti) in s.p.kind.iter().zip(&s.p.pos).zip(t).take(s.p.n_owned) {
        let error = (ti - (2.0 - r.x)).abs();
        if kind == FLUID && error > worst {
            (worst, at) = (error, *r);
        }
    }
    // Largest error sits in the corners, where the adiabatic wall average is one-sided.
    assert!(
        worst < 3e-3,
        "largest deviation from the linear profile {worst} at {at:?}, t = {}",
        s.time
    );
    let w = s.windows.last().unwrap();
    // Nu = 1 for pure conduction; the corner wall particles add a little heat near the corners.
    assert!(
        (w.nu_hot - 1.0).abs() < 0.02 && (w.nu_cold - 1.0).abs() < 0.02,
        "Nu {} / {}",
        w.nu_hot,
        w.nu_cold
    );
}

/// With exact zero-flux (mirrored) adiabatic walls, pure conduction carries exactly the
/// conductive flux: Nu = 1, whatever the kernel's lattice sum n0 dx^2 (1.0105 for Wendland C2
/// at h = 1.3 dx, which Nu once came out short by).
#[test]
fn conduction_nusselt_is_one_for_every_kernel() {
    for (kernel, h_factor) in [("wendland_c2", 1.3), ("quintic_spline", 1.0), ("cubic_spline", 1.3)]
    {
        let text = SLAB
            .replace("nx = 30", &format!("nx = 20\nkernel = \"{kernel}\"\nh_factor = {h_factor}"))
            .replace(
                "initial_temperature = 1.0",
                "initial_temperature = 1.0\nadiabatic_walls = \"mirror\"",
            );
        let prm = params(&text);
        let mut s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
        while s.time < s.prm.end_time && !s.is_steady() {
            s.advance().unwrap();
        }
        assert!(s.is_steady(), "{kernel}: not steady by t = {}", s.time);
        let w = s.windows.last().unwrap();
        assert!(
            (w.nu_hot - 1.0).abs() < 1e-4 && (w.nu_cold - 1.0).abs() < 1e-4,
            "{kernel}: Nu {} / {}",
            w.nu_hot,
            w.nu_cold
        );
    }
}

/// A slab between a wall at 2 K and one at 1 K, adiabatic top and bottom, no flow.
const SLAB: &str = r#"
    [geometry]
    width = 1.0
    height = 1.0
    [resolution]
    nx = 30
    [fluid]
    density = 1.0
    conductivity = 1.0
    heat_capacity = 1.0
    [walls.left]
    thermal = "isothermal"
    temperature = 2.0
    [walls.right]
    thermal = "isothermal"
    temperature = 1.0
    [walls.bottom]
    [walls.top]
    [thermal]
    initial_temperature = 1.0
    [run]
    end_time = 3.0
    steady_tolerance = 1e-5
"#;

/// The cavity at Ra = 100 is in the Stokes limit: the stream function solves
/// nabla^4 psi = Ra dT/dx with T = 1 - x, the clamped-plate problem, whose centre value is
/// 0.00126532 Ra in units of a (Timoshenko & Woinowsky-Krieger, Table 35). psi at the centre is
/// the integral of u along x = 1/2 from the bottom wall to mid-height.
#[test]
fn stokes_limit_cavity_matches_the_clamped_plate() {
    let text = r#"
        [geometry]
        width = 1.0
        height = 1.0
        [resolution]
        nx = 30
        [fluid]
        density = 1.0
        heat_capacity = 1.0
        expansion = 1.0
        rayleigh = 100.0
        prandtl = 0.71
        [walls.left]
        thermal = "isothermal"
        temperature = 1.0
        [walls.right]
        thermal = "isothermal"
        temperature = 0.0
        [walls.bottom]
        [walls.top]
        [thermal]
        initial_temperature = 0.5
        [flow]
        gravity = 1.0
        buoyancy = "boussinesq"
        shifting = 1.0
        [run]
        end_time = 20.0
        stop_at_steady = false
    "#;
    let prm = params(text);
    let mut s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
    let kernel = WendlandC2::new(prm.h);
    let centre_psi = |s: &Solver<SerialDomain>| -> f64 {
        let samples = 100;
        let mut psi = 0.0;
        for k in 0..samples {
            let at = Vector::new(0.5, 0.5 * (k as f64 + 0.5) / samples as f64);
            let (mut uw, mut w) = (0.0, 0.0);
            for i in 0..s.p.n_owned {
                if s.p.kind[i] == FLUID {
                    let wk = kernel.w((at - s.p.pos[i]).norm());
                    uw += wk * s.p.vel.as_ref().expect("velocity")[i].x;
                    w += wk;
                }
            }
            psi += uw / w * 0.5 / samples as f64;
        }
        psi.abs()
    };
    // Particle noise makes psi wander by about 2%: average over the second diffusion time.
    let t_diff = prm.length * prm.length / prm.alpha;
    let (mut sum, mut count) = (0.0, 0);
    while s.time < 2.0 * t_diff {
        s.advance().unwrap();
        if s.time > t_diff && s.step.is_multiple_of(100) {
            sum += centre_psi(&s);
            count += 1;
        }
    }
    let psi = sum / count as f64;
    let psi = psi.abs() * prm.length / prm.alpha;
    let plate = 0.00126532 * 100.0;
    assert!((psi / plate - 1.0).abs() < 0.03, "psi at the centre {psi}, clamped plate {plate}");
}

/// The viscous sum, scaled by the lattice Laplacian constant, is exact for the parabolic
/// profile u = 4 y (1 - y) on the initial lattice away from the walls: nu u'' = -8 nu. (The
/// first row next to a wall is off by about 30%: the linear wall extrapolation misses the
/// curvature.)
#[test]
fn viscous_force_of_a_parabolic_profile_is_exact_on_the_lattice() {
    let prm = params(
        r#"
        [geometry]
        width = 2.0
        height = 1.0
        [resolution]
        nx = 60
        [fluid]
        density = 1.0
        viscosity = 0.1
        [walls.bottom]
        [walls.top]
        [flow]
        buoyancy = "none"
        sound_speed = 10.0
        [run]
        end_time = 1.0
        "#,
    );
    let mut p = initial_particles(&prm);
    for i in 0..p.len() {
        if p.kind[i] == FLUID {
            let y = p.pos[i].y;
            p.vel.as_mut().expect("velocity")[i] = Vector::new(4.0 * y * (1.0 - y), 0.0);
        }
    }
    let s = Solver::new(prm, p, SerialDomain).unwrap();
    let acc = s.p.acc.as_ref().unwrap();
    let support = s.prm.support;
    let mut checked = 0;
    for ((&kind, r), a) in s.p.kind.iter().zip(&s.p.pos).zip(acc).take(s.p.n_owned) {
        // Away from the open ends (free surfaces) and from the walls.
        if kind == FLUID && (r.x - 1.0).abs() < 0.5 && r.y > support && r.y < 1.0 - support {
            assert!((a.x / (-8.0 * 0.1) - 1.0).abs() < 1e-9, "a_x = {} at {r:?}", a.x);
            assert!(a.y.abs() < 1e-9, "a_y = {} at {r:?}", a.y);
            checked += 1;
        }
    }
    assert!(checked > 500);
}

/// The shipped hydrostatic tank (inviscid, gravity and pressure only) at 20 x 20, held for
/// 5 s (150 sound crossings): the largest fluid speed over all steps in units of sqrt(g H), and
/// the largest displacement from the initial rows in particle spacings.
fn hydrostatic_tank(split: bool) -> (f64, f64) {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/cases/hydrostatic_tank.toml"
    ))
    .unwrap();
    let sets = [
        "resolution.nx=20".to_string(),
        "run.end_time=5.0".into(),
        format!("flow.subtract_hydrostatic={split}"),
    ];
    let (_, prm) = params::load(&text, &sets).expect("case is valid");
    let start = initial_particles(&prm);
    let mut s = Solver::new(prm.clone(), start.clone(), SerialDomain).unwrap();
    let fluid: Vec<usize> = (0..s.p.n_owned).filter(|&i| s.p.kind[i] == FLUID).collect();
    let mut speed = 0.0f64;
    while s.time < prm.end_time {
        s.advance().unwrap();
        speed = fluid
            .iter()
            .map(|&i| s.p.vel.as_ref().expect("velocity")[i].norm())
            .fold(speed, f64::max);
    }
    let by_gid = |p: &thermosph::particles::Particles, g: u64| {
        p.pos[p.gid.iter().position(|&x| x == g).unwrap()]
    };
    let moved =
        fluid.iter().map(|&i| (s.p.pos[i] - by_gid(&start, s.p.gid[i])).norm()).fold(0.0, f64::max);
    (speed / (prm.gravity * prm.height).sqrt(), moved / prm.dx)
}

#[test]
fn hydrostatic_tank_stays_at_rest_and_layered() {
    let ((speed, moved), (speed_plain, moved_plain)) =
        (hydrostatic_tank(true), hydrostatic_tank(false));
    println!("hydrostatic tank over 5 s: largest speed {speed:.3e} sqrt(g H), displacement {moved:.3e} dx with the split; {speed_plain:.3e}, {moved_plain:.3e} without");
    assert!(speed < 5e-3, "spurious speed {speed} sqrt(g H)");
    assert!(moved < 0.05, "particles moved {moved} spacings from their rows");
}

/// The Ra = 1e5 cavity case at 16 x 16, its fluid particles moved off the lattice by up to
/// 0.1 dx.
fn disordered_cavity() -> (Params, Particles) {
    let text = std::fs::read_to_string(format!(
        "{}/cases/cavity_ra1e5_boussinesq.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let overrides = vec!["resolution.nx=16".to_string()];
    let (_, prm) = params::load(&text, &overrides).unwrap();
    let mut p = initial_particles(&prm);
    for i in 0..p.len() {
        if p.kind[i] == FLUID {
            let k = 8 * i as u64;
            p.pos[i] += Vector::new(noise(k), noise(k + 1)) * (0.1 * prm.dx);
        }
    }
    (prm, p)
}

/// The pair terms summed in one pass give bitwise what each term gives alone, applied one after
/// another in the same order: no term reads or disturbs another's sum. Disordered particles with
/// their own velocity, temperature, number density and pressure, near isothermal walls and
/// mirrored adiabatic ones, with every term present.
#[test]
fn pair_terms_in_one_pass_equal_each_term_alone() {
    use thermosph::exact_sum::ExactSum;
    use thermosph::neighbours::Neighbours;
    use thermosph::physics::pair_terms::{PairScratch, TermSet};
    use thermosph::pipeline::PairTerms;
    let (prm, mut p) = disordered_cavity();
    for i in 0..p.len() {
        let k = 8 * i as u64;
        p.vel.as_mut().unwrap()[i] = Vector::new(noise(k + 2), noise(k + 3));
        p.temp.as_mut().unwrap()[i] = prm.t_ref + noise(k + 4);
        p.n[i] = prm.n0 * (1.0 + 0.01 * noise(k + 5));
        p.p.as_mut().unwrap()[i] = noise(k + 6);
    }
    let kernel = WendlandC2::new(prm.h);
    let nb = Neighbours::build(&kernel, &p.pos, &p.gid, &p.kind, p.len(), prm.origin());
    let mut every = prm.clone();
    (every.shifting, every.artificial_viscosity, every.mirror_adiabatic) = (0.5, 0.1, true);
    let all = PairTerms::from_case(&every);
    assert_eq!(all.present(), (1 << PairTerms::COUNT) - 1, "every term");
    let alone: Vec<PairTerms> = (0..PairTerms::COUNT).map(|k| all.subset(1 << k)).collect();
    let evaluate = |terms: &[PairTerms]| {
        let mut q = p.clone();
        q.acc.as_mut().unwrap().iter_mut().for_each(|a| *a = Vector::zeros());
        q.energy_rate.as_mut().unwrap().iter_mut().for_each(|r| *r = 0.0);
        let mut heat = vec![ExactSum::new(1.0); prm.walls.len()];
        let mut scratch = PairScratch::default();
        terms.iter().for_each(|t| t.evaluate(&kernel, &mut q, &nb, &mut heat, &mut scratch));
        (q, heat.iter().map(|h| h.value()).collect::<Vec<f64>>())
    };
    let (one_pass, heat) = evaluate(std::slice::from_ref(&all));
    let (in_turn, heat_in_turn) = evaluate(&alone);
    assert!(
        one_pass.acc.as_ref().unwrap().iter().any(|a| a.norm() > 0.0)
            && heat.iter().any(|h| *h != 0.0),
        "no forces or heat"
    );
    let first_difference = |a: &[Vector], b: &[Vector]| a.iter().zip(b).position(|(x, y)| x != y);
    for (name, a, b) in
        [("acceleration", &one_pass.acc, &in_turn.acc), ("shift", &one_pass.shift, &in_turn.shift)]
    {
        assert_eq!(
            first_difference(a.as_ref().unwrap(), b.as_ref().unwrap()),
            None,
            "{name}: first particle that differs"
        );
    }
    let rates = (one_pass.energy_rate.unwrap(), in_turn.energy_rate.unwrap());
    assert_eq!(
        rates.0.iter().zip(&rates.1).position(|(x, y)| x != y),
        None,
        "dU/dt: first particle that differs"
    );
    assert_eq!(heat, heat_in_turn);
}

/// The number density summed pair by pair, each pair visited once, is bitwise every owned
/// fluid particle's sum over its full neighbour list in the global order of the neighbour
/// search: for all particles owned, and again, with the same scratch space, for a rank that
/// owns two thirds of them and holds the rest as halo copies.
#[test]
fn density_pair_by_pair_is_the_full_sum_in_the_global_order() {
    use thermosph::neighbours::Neighbours;
    use thermosph::physics::density::{summation_number_density, DensityScratch};
    let (prm, p) = disordered_cavity();
    let kernel = WendlandC2::new(prm.h);
    let rest = prm.rest_state();
    let weight = |j: usize| match p.kind[j] {
        FLUID => 1.0,
        k => {
            let t = prm.walls[(k - 1) as usize]
                .temperature
                .or(p.temp.as_ref().map(|t| t[j]))
                .unwrap_or(prm.t_ref);
            rest.density(p.pos[j].y, t) / prm.rho0
        }
    };
    let mut scratch = DensityScratch::default();
    for n_owned in [p.len(), 2 * p.len() / 3] {
        let mut q = p.clone();
        q.n_owned = n_owned;
        let nb = Neighbours::build(&kernel, &q.pos, &q.gid, &q.kind, n_owned, prm.origin());
        summation_number_density(&mut q, &nb, &rest, &mut scratch);
        let mut place = vec![0; p.len()];
        for (row, &i) in nb.order().iter().enumerate() {
            place[i as usize] = row;
        }
        let distance = |i: usize, j: usize| {
            let e = p.pos[i] - p.pos[j];
            (e.x * e.x + e.y * e.y).sqrt()
        };
        let mut checked = 0;
        for i in (0..n_owned).filter(|&i| p.kind[i] == FLUID) {
            let mut partners: Vec<usize> =
                (0..p.len()).filter(|&j| distance(i, j) < kernel.support()).collect();
            partners.sort_by_key(|&j| place[j]);
            let want =
                partners.iter().fold(0.0, |n, &j| n + kernel.w_and_f(distance(i, j)).0 * weight(j));
            assert_eq!(
                q.n[i].to_bits(),
                want.to_bits(),
                "particle {i} of {n_owned} owned: {} against {want}",
                q.n[i]
            );
            checked += 1;
        }
        assert!(checked > 100);
    }
}

/// Artificial viscosity (the only term of the tank that could) does not depend on the unit of
/// mass: the tank with its density in kg/m^3 and in units of 1/1024 of that (every mass and
/// pressure a power of two apart, so the arithmetic scales exactly) moves its particles
/// bitwise the same way. Without the mass factor of Monaghan's sum the effective alpha was
/// alpha / m, and the two runs parted.
#[test]
fn artificial_viscosity_does_not_depend_on_the_unit_of_mass() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/cases/hydrostatic_tank.toml"
    ))
    .unwrap();
    let run = |density: f64| {
        let sets = ["resolution.nx=20".to_string(), format!("fluid.density={density}")];
        let (_, prm) = params::load(&text, &sets).expect("case is valid");
        assert!(prm.artificial_viscosity > 0.0, "the tank has artificial viscosity");
        let mut s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
        while s.step < 400 {
            s.advance().unwrap();
        }
        s.p.vel.clone().expect("velocity")
    };
    let (kg, scaled) = (run(1000.0), run(1000.0 * 1024.0));
    let largest = kg.iter().map(|v| v.norm()).fold(0.0, f64::max);
    let apart = kg.iter().zip(&scaled).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
    assert!(largest > 0.0, "the tank never moved");
    assert_eq!(apart, 0.0, "velocities up to {largest:e} m/s differ by up to {apart:e} m/s");
}

/// The energy budget closes to round-off whatever the temperatures: with one isothermal wall
/// (no wall temperature difference), with two at the same temperature, and from an initial
/// temperature of 0 K. The exact sums' scale came from the wall temperature difference and
/// the initial temperature, about 1e-300 in these scenes, and their sums overflowed without
/// an error.
#[test]
fn the_energy_budget_closes_without_a_wall_temperature_difference() {
    let one_wall = SLAB.replace(
        "[walls.right]\n    thermal = \"isothermal\"\n    temperature = 1.0",
        "[walls.right]",
    );
    let same = SLAB.replace("temperature = 2.0", "temperature = 1.0");
    let from_zero = one_wall.replace("initial_temperature = 1.0", "initial_temperature = 0.0");
    for (what, text) in
        [("one isothermal wall", &one_wall), ("two walls at 1 K", &same), ("from 0 K", &from_zero)]
    {
        assert_ne!(text, SLAB, "{what}: the scene was changed");
        let prm = params(text);
        let start = initial_particles(&prm);
        let mut s = Solver::new(prm, start, SerialDomain).unwrap();
        for _ in 0..200 {
            s.advance().unwrap();
        }
        let b = s.energy_budget().expect("a heated scene has an energy budget");
        let through: f64 = b.heat_through_walls.iter().map(|q| q.abs()).sum();
        println!("{what}: heat through the walls {through:e}, residual {:e}", b.relative_residual);
        assert!(b.relative_residual.abs() < 1e-12 || through == 0.0, "{what}: {b:?}");
        assert!(
            b.thermal_energy_change.is_finite()
                && b.heat_through_walls.iter().all(|q| q.is_finite()),
            "{what}: {b:?}"
        );
        if what != "two walls at 1 K" {
            assert!(through > 0.0, "{what}: no heat came in");
        }
    }
}
