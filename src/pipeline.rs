//! The case turned into a pipeline of stages. A stage declares which halo fields it reads and
//! which fields it writes; the pipeline refreshes exactly the stale halo fields the next stage
//! reads. An effect the case does not name has no stage. Kernel values come precomputed with
//! the neighbour lists, so stages are kernel-independent.

use crate::domain::Domain;
use crate::exact_sum::ExactSum;
use crate::kernel::KernelKind;
use crate::neighbours::Neighbours;
use crate::params::Params;
use crate::particles::{Field, Particles, FLUID};
use crate::physics::cleary1999_conduction::Conduction;
use crate::physics::lind2012_shifting::Shifting;
use crate::physics::momentum::{ArtificialViscosity, PressureForce, ViscousForce};
use crate::physics::pair_terms::{PairScratch, TermSet};
use crate::physics::{self, BodyForce, EquationOfState, Hydrostatic};
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

/// Per-step results a stage reports besides particle fields.
#[derive(Debug, Clone)]
pub struct StepReport {
    /// Heat flow rate from each wall group into the fluid (W per unit depth).
    pub wall_heat: Vec<ExactSum>,
}

/// One step of the physics.
pub trait Stage {
    /// Name shown in profiles.
    fn name(&self) -> &'static str;
    /// The effects it computes.
    fn effects(&self) -> Vec<&'static str> {
        vec![self.name()]
    }
    /// Fields of neighbours (halo copies included) this stage reads.
    fn reads(&self) -> &[Field];
    /// Fields this stage writes on owned particles.
    fn writes(&self) -> &[Field];
    /// Run on the owned particles.
    fn run(&mut self, p: &mut Particles, nb: &Neighbours, report: &mut StepReport);
    /// Whether the result depends on the particle positions alone (then it holds while the
    /// particles stay where they are).
    fn positional(&self) -> bool {
        false
    }
}

struct Density {
    rest: physics::density::RestState,
    scratch: physics::density::DensityScratch,
}
impl Stage for Density {
    fn name(&self) -> &'static str {
        "number_density"
    }
    /// With thermal expansion, the temperature of adiabatic walls from the previous evaluation.
    fn reads(&self) -> &[Field] {
        if self.rest.expands() {
            &[Field::Temperature]
        } else {
            &[]
        }
    }
    fn writes(&self) -> &[Field] {
        &[Field::NumberDensity]
    }
    fn run(&mut self, p: &mut Particles, nb: &Neighbours, _: &mut StepReport) {
        physics::density::summation_number_density(p, nb, &self.rest, &mut self.scratch);
    }
    fn positional(&self) -> bool {
        self.reads().is_empty()
    }
}

struct Eos {
    eos: EquationOfState,
    mass: f64,
}
impl Stage for Eos {
    fn name(&self) -> &'static str {
        "equation_of_state"
    }
    fn reads(&self) -> &[Field] {
        &[]
    }
    fn writes(&self) -> &[Field] {
        &[Field::Pressure]
    }
    fn run(&mut self, p: &mut Particles, _: &Neighbours, _: &mut StepReport) {
        let pr = p.p.as_mut().expect("pressure field");
        for i in 0..p.n_owned {
            if p.kind[i] == FLUID {
                let t = p.temp.as_ref().map_or(0.0, |t| t[i]);
                pr[i] = self.eos.pressure(self.mass * p.n[i], t);
            }
        }
    }
}

struct Walls {
    model: physics::adami2012_walls::WallModel,
}
impl Stage for Walls {
    fn name(&self) -> &'static str {
        "adami2012_walls"
    }
    fn reads(&self) -> &[Field] {
        &[Field::NumberDensity, Field::Pressure, Field::Temperature, Field::Velocity]
    }
    fn writes(&self) -> &[Field] {
        &[Field::NumberDensity, Field::Pressure, Field::Temperature, Field::Velocity]
    }
    fn run(&mut self, p: &mut Particles, nb: &Neighbours, _: &mut StepReport) {
        physics::adami2012_walls::wall_state(p, nb, &self.model);
    }
}

struct Body {
    force: BodyForce,
    mass: f64,
    split: Option<Hydrostatic>,
}
impl Stage for Body {
    fn name(&self) -> &'static str {
        match self.force {
            BodyForce::Boussinesq { .. } => "boussinesq_buoyancy",
            _ => "gravity",
        }
    }
    fn reads(&self) -> &[Field] {
        &[]
    }
    fn writes(&self) -> &[Field] {
        &[Field::Acceleration]
    }
    fn run(&mut self, p: &mut Particles, _: &Neighbours, _: &mut StepReport) {
        physics::momentum::body_force(p, &self.force, self.mass, self.split.as_ref());
    }
}

crate::pair_terms! {
    case: Params;
    /// Particle shifting direction (writes `Shift`).
    shifting: Shifting = |prm| (prm.shifting > 0.0).then(|| {
        let w_dx = crate::with_kernel!(prm.kernel, prm.h, k => crate::kernel::Kernel::w(&k, prm.dx));
        Shifting { a: prm.shifting, h: prm.h, inv_w_dx: 1.0 / w_dx }
    });
    /// Pressure force (adds to `Acceleration`).
    pressure: PressureForce = |prm| {
        prm.flow.then(|| PressureForce { mass: prm.mass, split: prm.hydrostatic_split() })
    };
    /// Viscous force (adds to `Acceleration`).
    viscous: ViscousForce = |prm| {
        (prm.flow && prm.mu > 0.0).then(|| ViscousForce::new(prm.mass, prm.mu * prm.laplacian_scale))
    };
    /// Artificial viscosity (adds to `Acceleration`).
    artificial_viscosity: ArtificialViscosity = |prm| {
        (prm.flow && prm.artificial_viscosity > 0.0)
            .then(|| ArtificialViscosity::new(prm.artificial_viscosity, prm.c0, prm.h))
    };
    /// Heat conduction (adds to `EnergyRate`).
    conduction: Conduction = |prm| {
        prm.thermal.then(|| {
            Conduction::new(
                prm.mass,
                prm.k,
                prm.laplacian_scale,
                prm.h,
                prm.support,
                &prm.walls,
                prm.mirror_adiabatic,
            )
        })
    };
}

/// The pair terms, summed in one pass (see `physics::pair_terms`).
struct Pairs {
    terms: PairTerms,
    scratch: PairScratch<PairSums>,
    reads: Vec<Field>,
    writes: Vec<Field>,
    kernel: KernelKind,
    h: f64,
}
impl Stage for Pairs {
    fn name(&self) -> &'static str {
        "pair_terms"
    }
    fn effects(&self) -> Vec<&'static str> {
        self.terms.effects()
    }
    fn reads(&self) -> &[Field] {
        &self.reads
    }
    fn writes(&self) -> &[Field] {
        &self.writes
    }
    fn run(&mut self, p: &mut Particles, nb: &Neighbours, report: &mut StepReport) {
        crate::with_kernel!(self.kernel, self.h, k => self.terms.evaluate(&k, p, nb, &mut report.wall_heat, &mut self.scratch));
    }
}

/// The stages of a case, with their accumulated wall time.
pub struct Pipeline {
    stages: Vec<Box<dyn Stage>>,
    /// Wall time spent in each stage, in stage order.
    pub timers: Vec<Duration>,
}

impl Pipeline {
    /// The pipeline the case calls for.
    pub fn new(prm: &Params) -> Self {
        let stages = build(prm);
        let timers = vec![Duration::ZERO; stages.len()];
        Self { stages, timers }
    }

    /// The effects the stages compute, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.stages.iter().flat_map(|s| s.effects()).collect()
    }

    /// Stage names, in the order of `timers`.
    pub fn stage_names(&self) -> Vec<&'static str> {
        self.stages.iter().map(|s| s.name()).collect()
    }

    /// The fields a rebuilt halo carries, in the order of `Particles::fields`: global id, kind
    /// and position for the neighbour search, and the fields some stage reads before a stage of
    /// the same evaluation writes them. Every other field a stage reads is refreshed after it
    /// is written, so it need not travel with the rebuild.
    pub fn halo_fields(&self, p: &Particles) -> Vec<Field> {
        let mut needed: BTreeSet<Field> = [Field::Gid, Field::Kind, Field::Position].into();
        let mut written: BTreeSet<Field> = BTreeSet::new();
        for s in &self.stages {
            needed.extend(s.reads().iter().filter(|f| !written.contains(f)));
            written.extend(s.writes());
        }
        p.fields().into_iter().filter(|f| needed.contains(f)).collect()
    }

    /// Run every stage once, refreshing stale halo fields before the stage that reads them.
    /// `fixed`: the particles have not moved and the halo was not rebuilt since the last run,
    /// so positional stages keep their results and the halo's temperatures are out of date.
    pub fn run(
        &mut self,
        p: &mut Particles,
        nb: &Neighbours,
        domain: &mut dyn Domain,
        report: &mut StepReport,
        fixed: bool,
    ) -> Duration {
        let mut stale: BTreeSet<Field> = BTreeSet::new();
        if fixed {
            stale.insert(Field::Temperature);
        }
        let mut halo_time = Duration::ZERO;
        for (s, timer) in self.stages.iter_mut().zip(self.timers.iter_mut()) {
            if fixed && s.positional() {
                continue;
            }
            let need: Vec<Field> =
                s.reads().iter().copied().filter(|f| stale.contains(f)).collect();
            if !need.is_empty() {
                let t = Instant::now();
                domain.refresh_halo(p, &need);
                halo_time += t.elapsed();
                need.iter().for_each(|f| {
                    stale.remove(f);
                });
            }
            let t = Instant::now();
            s.run(p, nb, report);
            *timer += t.elapsed();
            stale.extend(s.writes().iter().copied());
        }
        halo_time
    }
}

fn build(prm: &Params) -> Vec<Box<dyn Stage>> {
    let mut s: Vec<Box<dyn Stage>> =
        vec![Box::new(Density { rest: prm.rest_state(), scratch: Default::default() })];
    if let Some(eos) = prm.eos {
        s.push(Box::new(Eos { eos, mass: prm.mass }));
    }
    if !prm.walls.is_empty() {
        s.push(Box::new(Walls { model: prm.wall_model() }));
    }
    let terms = PairTerms::from_case(prm);
    if !terms.effects().is_empty() {
        let (reads, writes) = (terms.reads(), terms.writes());
        s.push(Box::new(Pairs {
            terms,
            scratch: PairScratch::default(),
            reads,
            writes,
            kernel: prm.kernel,
            h: prm.h,
        }));
    }
    if prm.flow && prm.body != BodyForce::None {
        s.push(Box::new(Body { force: prm.body, mass: prm.mass, split: prm.hydrostatic_split() }));
    }
    s
}
