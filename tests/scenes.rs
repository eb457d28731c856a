//! Scenes pay only for the effects they name: the pipeline holds exactly those stages, and the
//! fields and halo traffic of the others do not exist.

use thermosph::domain::SerialDomain;
use thermosph::params::{self, Params};
use thermosph::setup::{initial_particles, initial_particles_where};
use thermosph::solver::Solver;

fn shipped(name: &str) -> Params {
    let text =
        std::fs::read_to_string(format!("{}/cases/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap();
    params::load(&text, &[]).expect("case is valid").1
}

/// Pure conduction: no momentum stage, no pressure or acceleration field, and the particles stay
/// exactly where they started, while the temperatures change.
#[test]
fn a_conduction_scene_runs_no_momentum_stage_and_never_moves() {
    let prm = shipped("slab_conduction_jump.toml");
    let start = initial_particles(&prm);
    let mut s = Solver::new(prm.clone(), start.clone(), SerialDomain).unwrap();
    let names = s.pipeline.names();
    assert_eq!(names, ["number_density", "adami2012_walls", "heat_conduction"], "{names:?}");
    assert!(s.p.p.is_none() && s.p.acc.is_none() && s.p.shift.is_none() && s.p.vel.is_none());
    for _ in 0..300 {
        s.advance().unwrap();
    }
    let n = s.p.n_owned;
    assert_eq!(s.p.pos[..n], start.pos[..n], "a particle moved");
    let (t0, t) = (start.temp.as_ref().unwrap(), s.p.temp.as_ref().unwrap());
    assert!((0..n).any(|i| t[i] != t0[i]), "no heat flowed");
}

/// Isothermal flow: no energy stage and no temperature, energy or conductivity field.
#[test]
fn an_isothermal_scene_has_no_energy_stage_or_temperature() {
    for case in ["lid_driven_re100.toml", "poiseuille.toml", "hydrostatic_tank.toml"] {
        let prm = shipped(case);
        let s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
        assert!(!s.pipeline.names().contains(&"heat_conduction"), "{case}");
        assert!(s.p.temp.is_none() && s.p.energy.is_none() && s.p.energy_rate.is_none(), "{case}");
    }
}

/// The hydrostatic tank has gravity and pressure only; the cavities have the full pipeline.
#[test]
fn the_tank_has_gravity_and_pressure_only_and_the_cavity_everything() {
    let tank = Solver::new(
        shipped("hydrostatic_tank.toml"),
        initial_particles(&shipped("hydrostatic_tank.toml")),
        SerialDomain,
    )
    .unwrap();
    assert_eq!(
        tank.pipeline.names(),
        [
            "number_density",
            "equation_of_state",
            "adami2012_walls",
            "pressure_force",
            "artificial_viscosity",
            "gravity"
        ]
    );
    let prm = shipped("cavity_ra1e5_boussinesq.toml");
    let cavity = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
    let names = cavity.pipeline.names();
    for stage in [
        "number_density",
        "equation_of_state",
        "adami2012_walls",
        "particle_shifting",
        "pressure_force",
        "viscous_force",
        "boussinesq_buoyancy",
        "heat_conduction",
    ] {
        assert!(names.contains(&stage), "{stage} missing from {names:?}");
    }
}

/// A rebuilt halo carries identity, position and only the fields a stage reads before this
/// evaluation writes them: never pressure, number density, acceleration or heating rate, which
/// are refreshed after they are computed or never read from neighbours.
#[test]
fn the_halo_carries_only_the_fields_read_before_they_are_written() {
    use thermosph::particles::Field::*;
    for (case, want) in [
        ("slab_conduction_jump.toml", vec![Gid, Kind, Position, Temperature, Conductivity]),
        ("lid_driven_re100.toml", vec![Gid, Kind, Position, Velocity]),
        ("hydrostatic_tank.toml", vec![Gid, Kind, Position, Velocity]),
        ("cavity_ra1e5_boussinesq.toml", vec![Gid, Kind, Position, Velocity, Temperature]),
        ("cavity_ra1e5_thermal_expansion.toml", vec![Gid, Kind, Position, Velocity, Temperature]),
    ] {
        let prm = shipped(case);
        let s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
        assert_eq!(s.pipeline.halo_fields(&s.p), want, "{case}");
    }
}

/// A fluid particle behind a wall surface trips the guard at the next drift, naming the
/// particle and the wall.
#[test]
fn a_particle_behind_a_wall_stops_the_run() {
    let prm = shipped("lid_driven_re100.toml");
    let mut p = initial_particles(&prm);
    p.pos[0].x = -0.1 * prm.dx;
    let mut s = Solver::new(prm, p, SerialDomain).unwrap();
    let e = s.advance().expect_err("the guard must trip");
    let stop = e.downcast_ref::<thermosph::guards::GuardStop>().expect("a guard stop");
    let cause = stop.cause.as_deref().unwrap();
    assert!(cause.contains("fluid particle 0 entered the left wall"), "{cause}");
}

/// The guards find a bad state in any owned fluid particle, not only in the first: each
/// cause, set on one particle in the middle of the arrays, is named with that particle.
#[test]
fn the_guards_name_each_cause_wherever_it_is() {
    use thermosph::guards::{escaped, unphysical};
    use thermosph::particles::{Particles, FLUID};
    let prm = shipped("cavity_ra1e5_boussinesq.toml");
    // After one step every field the guards read is set.
    let mut s = Solver::new(prm.clone(), initial_particles(&prm), SerialDomain).unwrap();
    s.advance().unwrap();
    let clean = s.p.clone();
    assert!(escaped(&clean, &prm).is_none() && unphysical(&clean, &prm).is_none());
    let fluid: Vec<usize> = (0..clean.n_owned).filter(|&i| clean.kind[i] == FLUID).collect();
    let k = fluid[fluid.len() / 2];
    let (dx, n0) = (prm.dx, prm.n0);
    type Spoil = (&'static str, fn(&mut Particles, usize, f64, f64));
    let spoils: [Spoil; 9] = [
        ("left the domain", |p, k, _, _| p.pos[k].y = f64::NAN),
        ("left the domain", |p, k, _, _| p.pos[k].x = 1e9),
        ("entered the left wall", |p, k, dx, _| p.pos[k].x = -0.1 * dx),
        ("non-finite velocity", |p, k, _, _| p.vel.as_mut().unwrap()[k].x = f64::NAN),
        ("non-finite acceleration", |p, k, _, _| p.acc.as_mut().unwrap()[k].y = f64::INFINITY),
        ("non-finite temperature", |p, k, _, _| p.temp.as_mut().unwrap()[k] = f64::NAN),
        ("non-finite heating rate", |p, k, _, _| {
            p.energy_rate.as_mut().unwrap()[k] = f64::NEG_INFINITY
        }),
        ("number density 3.0000 n0", |p, k, _, n0| p.n[k] = 3.0 * n0),
        ("number density 0.4000 n0", |p, k, _, n0| p.n[k] = 0.4 * n0),
    ];
    for (cause, spoil) in spoils {
        let mut p = clean.clone();
        spoil(&mut p, k, dx, n0);
        let msg = escaped(&p, &prm)
            .or_else(|| unphysical(&p, &prm))
            .unwrap_or_else(|| panic!("{cause}: no guard tripped"));
        assert!(
            msg.contains(cause) && msg.contains(&format!("particle {} ", p.gid[k])),
            "{cause}: {msg}"
        );
    }
}

/// Each rank makes only the particles of its strip: strip by strip, they are the case's
/// particles, every field of them (with the conductivity of the slab's regions), in the order
/// of the whole set.
#[test]
fn the_particles_made_strip_by_strip_are_those_of_the_whole_case() {
    for name in ["cavity_ra1e5_boussinesq.toml", "slab_conduction_jump.toml"] {
        let prm = shipped(name);
        let all = initial_particles(&prm);
        let fields = all.fields();
        let words = |p: &thermosph::particles::Particles| {
            let mut w = Vec::new();
            (0..p.len()).for_each(|i| p.pack(i, &fields, &mut w));
            w.into_iter().map(f64::to_bits).collect::<Vec<u64>>()
        };
        let cuts = [
            f64::NEG_INFINITY,
            0.3 * prm.width,
            0.3 * prm.width + prm.dx,
            0.8 * prm.width,
            f64::INFINITY,
        ];
        let mut joined = Vec::new();
        for s in cuts.windows(2) {
            let strip = initial_particles_where(&prm, |r| r.x >= s[0] && r.x < s[1]);
            assert!(!strip.is_empty() && strip.n_owned == strip.len(), "{name}: strip {s:?}");
            assert!(
                strip.pos.iter().all(|r| r.x >= s[0] && r.x < s[1]),
                "{name}: a particle outside strip {s:?}"
            );
            joined.extend(words(&strip));
        }
        // Every particle once, with the data of the whole set's particle of its id (a record's
        // first word; the whole set is in id order).
        let whole = words(&all);
        let mut by_gid: Vec<&[u64]> = joined.chunks(whole.len() / all.len()).collect();
        by_gid.sort_by_key(|w| w[0]);
        assert_eq!(by_gid.concat(), whole, "{name}");
    }
}

/// The particle counts from the lattice's dimensions (which `check` and the memory estimate use
/// without making a particle) are those of the particles made, for every shipped case: walls on
/// four, two or three sides, periodic along y, regions.
#[test]
fn the_counted_particles_are_the_particles_made() {
    let mut names: Vec<String> = ["cases", "cases/hard"]
        .iter()
        .flat_map(|d| std::fs::read_dir(format!("{}/{d}", env!("CARGO_MANIFEST_DIR"))).unwrap())
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|p| {
            p.strip_prefix(format!("{}/cases", env!("CARGO_MANIFEST_DIR")))
                .unwrap()
                .display()
                .to_string()
        })
        .collect();
    names.sort();
    assert!(names.len() >= 15, "{names:?}");
    for name in names {
        let prm = shipped(&name);
        let p = initial_particles(&prm);
        let fluid = p.kind.iter().filter(|&&k| k == thermosph::particles::FLUID).count() as u64;
        let made = (fluid, p.len() as u64 - fluid);
        assert_eq!(thermosph::setup::particle_counts(&prm), made, "{name}: (fluid, wall)");
    }
}

/// What `check` lists as active effects agrees with the stages the pipeline runs, for each kind
/// of scene (conduction, convection, lid, tank, channel): the number density is an effect
/// exactly where its stage runs (conduction needs it too), an equation of state exactly where
/// its stage runs, and no effect is blank.
#[test]
fn the_effects_listed_are_the_stages_run() {
    for name in [
        "slab_conduction_jump.toml",
        "cavity_ra1e5_boussinesq.toml",
        "lid_driven_re100.toml",
        "hydrostatic_tank.toml",
        "poiseuille.toml",
    ] {
        let prm = shipped(name);
        let effects = prm.effects();
        let stages = thermosph::pipeline::Pipeline::new(&prm).names();
        assert!(effects.iter().all(|e| !e.is_empty()), "{name}: a blank effect in {effects:?}");
        let listed = |e: &str| effects.iter().any(|x| x.contains(e));
        let runs = |s: &str| stages.contains(&s);
        assert_eq!(
            listed("number density"),
            runs("number_density"),
            "{name}: {effects:?} against {stages:?}"
        );
        assert_eq!(
            listed("equation of state"),
            runs("equation_of_state"),
            "{name}: {effects:?} against {stages:?}"
        );
    }
}
