//! Generalised wall boundary condition of Adami, Hu & Adams, J. Comput. Phys. 231 (2012):
//! wall pressure extrapolated from the fluid with the body-force term (eq. 27),
//! p_w = (sum_f p_f W_wf + sum_f rho_f (b_f - a_w) . r_wf W_wf) / sum_f W_wf,
//! wall density from the inverse equation of state, and no-slip by the mirrored velocity
//! v_w = 2 v_wall - sum_f v_f W_wf / sum_f W_wf (eq. 22, fixed walls: v_wall = 0).
//! Isothermal walls keep their temperature; adiabatic walls take the Shepard average of the
//! fluid temperature next to them.

use crate::kernel::Kernel;
use crate::math::Vector;
use crate::neighbours::Neighbours;
use crate::params::WallGroup;
use crate::particles::{Particles, FLUID};
use crate::physics::{BodyForce, EquationOfState};

/// Set pressure, number density, velocity and temperature of the owned wall particles.
/// `mass` is the particle mass, `n0` the number density used where no fluid is near.
pub fn wall_state<K: Kernel>(
    kernel: &K,
    p: &mut Particles,
    nb: &Neighbours,
    eos: Option<&EquationOfState>,
    body: &BodyForce,
    walls: &[WallGroup],
    mass: f64,
    n0: f64,
) {
    for i in 0..p.n_owned {
        if p.kind[i] == FLUID {
            continue;
        }
        let group = &walls[(p.kind[i] - 1) as usize];
        let (mut sw, mut sp, mut sv, mut st) = (0.0, 0.0, Vector::zeros(), 0.0);
        for &j in nb.of(i) {
            let j = j as usize;
            if p.kind[j] != FLUID {
                continue;
            }
            let r = p.pos[i] - p.pos[j];
            let w = kernel.w(r.norm());
            sw += w;
            sv += p.vel[j] * w;
            let tj = p.temp.as_ref().map_or(0.0, |t| t[j]);
            st += tj * w;
            if let Some(pr) = &p.p {
                let rho_j = mass * p.n[j];
                sp += (pr[j] + rho_j * body.at(tj).dot(&r)) * w;
            }
        }
        let has_fluid = sw > 0.0;
        if let Some(t) = &mut p.temp {
            if let Some(tw) = group.temperature {
                t[i] = tw;
            } else if has_fluid {
                t[i] = st / sw;
            }
        }
        p.vel[i] = if has_fluid { -sv / sw } else { Vector::zeros() };
        match (eos, &mut p.p) {
            (Some(eos), Some(pr)) => {
                let tw = p.temp.as_ref().map_or(0.0, |t| t[i]);
                let pw = if has_fluid { sp / sw } else { eos.pressure(mass * n0, tw) };
                pr[i] = pw;
                p.n[i] = eos.density(pw, tw) / mass;
            }
            _ => p.n[i] = n0,
        }
    }
}
