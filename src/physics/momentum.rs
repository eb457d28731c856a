//! Momentum equation terms in number-density form (Hu & Adams 2006; eqs. 11, 12, 16).
//! Each adds to the acceleration of the owned fluid particles.

use crate::neighbours::Neighbours;
use crate::particles::{Particles, FLUID};
use crate::physics::{eta2, BodyForce, Hydrostatic};

/// Pressure force a_i = -(1/m) sum_j (p_i/n_i^2 + p_j/n_j^2) grad_i W_ij (eq. 11); with a
/// hydrostatic split, of p' = p - p_h(y) instead of p.
pub fn pressure_force(p: &mut Particles, nb: &Neighbours, mass: f64, split: Option<&Hydrostatic>) {
    let pr = p.p.as_ref().expect("pressure field");
    let acc = p.acc.as_mut().expect("acceleration field");
    let pos = &p.pos;
    // p/n^2 of every particle (halo included) once, not once per pair.
    let q: Vec<f64> = (0..pos.len()).map(|j| split.map_or(pr[j], |s| pr[j] - s.pressure(pos[j].y)) / (p.n[j] * p.n[j])).collect();
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let mut a = crate::math::Vector::zeros();
        for (j, _, f) in nb.pairs_of(i) {
            let grad = (pos[i] - pos[j]) * f;
            a -= grad * (q[i] + q[j]);
        }
        acc[i] += a / mass;
    }
}

/// Viscous force a_i = (1/m) sum_j mu_ij/(n_i n_j) (r_ij . grad_i W_ij)/(|r_ij|^2 + eta^2) v_ij
/// with mu_ij = 2 mu for one fluid (Morris, Fox & Zhu 1997; eq. 12). Wall particles carry the
/// mirrored no-slip velocity.
pub fn viscous_force(p: &mut Particles, nb: &Neighbours, mass: f64, mu: f64, h: f64) {
    let acc = p.acc.as_mut().expect("acceleration field");
    let vel = p.vel.as_ref().expect("velocity field");
    let mu_ij = 2.0 * mu;
    let e2 = eta2(h);
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let mut a = crate::math::Vector::zeros();
        for (j, _, f) in nb.pairs_of(i) {
            let d2 = (p.pos[i] - p.pos[j]).norm_squared();
            let c = d2 * f / (d2 + e2) / (p.n[i] * p.n[j]);
            a += (vel[i] - vel[j]) * (mu_ij * c);
        }
        acc[i] += a / mass;
    }
}

/// Body force: gravity, or Boussinesq buoyancy -beta (T - T0) g (eq. 16); with a hydrostatic
/// split, gravity less the hydrostatic pressure gradient, g (1 - rho_h(y)/rho).
pub fn body_force(p: &mut Particles, body: &BodyForce, mass: f64, split: Option<&Hydrostatic>) {
    let acc = p.acc.as_mut().expect("acceleration field");
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let t = p.temp.as_ref().map_or(0.0, |t| t[i]);
        let carried = split.map_or(0.0, |s| s.density(p.pos[i].y) / (mass * p.n[i]));
        acc[i] += body.at(t) * (1.0 - carried);
    }
}

/// Artificial viscosity of Monaghan (1992): a_i = -sum_j m Pi_ij grad_i W_ij with
/// Pi_ij = -alpha c0 h mu_ij / rho_ij, mu_ij = v_ij . r_ij/(|r_ij|^2 + eta^2), for approaching
/// pairs only (v_ij . r_ij < 0), and rho_ij the mean of the pair's densities. It damps the
/// sound waves and particle-scale noise an inviscid weakly compressible fluid otherwise keeps;
/// pairwise antisymmetric, so momentum is conserved.
pub fn artificial_viscosity(p: &mut Particles, nb: &Neighbours, mass: f64, alpha: f64, c0: f64, h: f64) {
    let acc = p.acc.as_mut().expect("acceleration field");
    let vel = p.vel.as_ref().expect("velocity field");
    let (e2, coef) = (eta2(h), alpha * c0 * h);
    for i in 0..p.n_owned {
        if p.kind[i] != FLUID {
            continue;
        }
        let mut a = crate::math::Vector::zeros();
        for (j, _, f) in nb.pairs_of(i) {
            let r = p.pos[i] - p.pos[j];
            let vr = (vel[i] - vel[j]).dot(&r);
            if vr < 0.0 {
                let rho_ij = 0.5 * mass * (p.n[i] + p.n[j]);
                let mu = vr / (r.norm_squared() + e2);
                a += r * (f * coef * mu / rho_ij);
            }
        }
        acc[i] += a;
    }
}
