//! Generalised wall boundary condition of Adami, Hu & Adams, J. Comput. Phys. 231 (2012):
//! wall pressure extrapolated from the fluid with the body-force term (eq. 27),
//! p_w = (sum_f p_f W_wf + sum_f rho_f (b_f - a_w) . r_wf W_wf) / sum_f W_wf,
//! and wall density from the inverse equation of state.
//! No-slip and isothermal walls extrapolate the fluid linearly through the wall surface: with
//! the Shepard averages A~ = sum_f A_f W_wf / sum_f W_wf and s~ = sum_f s_f W_wf / sum_f W_wf of
//! the fluid values and the fluid distances s_f from the surface, a wall particle at depth d
//! takes A_w = A_wall - (A~ - A_wall) d / s~. This is exact for a linear profile; d = s~ gives
//! Adami's mirror v_w = 2 v_wall - v~ (eq. 22). A moving lid has v_wall != 0 while its
//! particles stay in place.
//! Adiabatic walls take the average of the fluid temperature next to them weighted with the
//! conduction coefficients c_wf = F_wf r^2/((r^2 + eta^2) n_f) of eq. 14, so that each
//! adiabatic wall particle exchanges zero net heat with the fluid (energy is conserved to
//! round-off), while heat still flows along the wall through them.

use crate::math::Vector;
use crate::neighbours::{Neighbours, Pair};
use crate::particles::{Particles, FLUID};
use crate::physics::{BodyForce, EquationOfState};
use crate::walls::WallGroup;

/// What the wall condition needs of a case.
#[derive(Debug, Clone)]
pub struct WallModel {
    /// Wall groups, in kind order (kind = 1 + index).
    pub groups: Vec<WallGroup>,
    /// Equation of state, with flow.
    pub eos: Option<EquationOfState>,
    /// Body force b of eq. 27.
    pub body: BodyForce,
    /// Particle mass per unit depth (kg/m^(3-d)).
    pub mass: f64,
    /// Number density of the full lattice (1/m^d): a wall particle's where no fluid is near.
    pub n0: f64,
    /// Smoothing length (m), for eta^2.
    pub h: f64,
}

/// Set pressure, number density, velocity and temperature of the owned wall particles from
/// the case's equation of state, body force and wall groups; `model.n0` is the number density
/// used where no fluid is near.
pub fn wall_state(p: &mut Particles, nb: &Neighbours, model: &WallModel) {
    let WallModel { groups: walls, eos, body, mass, n0, h } = model;
    let (eos, mass, n0) = (eos.as_ref(), *mass, *n0);
    let eta2 = crate::physics::eta2(*h);
    for (i, pairs) in nb.wall_rows() {
        let group = &walls[(p.kind[i] - 1) as usize];
        let (mut sw, mut sp, mut sv, mut st, mut ss) = (0.0, 0.0, Vector::zeros(), 0.0, 0.0);
        let (mut sc, mut sct) = (0.0, 0.0);
        for Pair { j, w, f, .. } in pairs {
            if p.kind[j] != FLUID {
                continue;
            }
            let r = p.pos[i] - p.pos[j];
            sw += w;
            if let Some(v) = &p.vel {
                sv += v[j] * w;
            }
            ss += group.distance(&p.pos[j]) * w;
            let tj = p.temp.as_ref().map_or(0.0, |t| t[j]);
            st += tj * w;
            let d2 = r.norm_squared();
            let c = f * d2 / ((d2 + eta2) * p.n[j]);
            sc += c;
            sct += c * tj;
            if let Some(pr) = &p.p {
                let rho_j = mass * p.n[j];
                sp += (pr[j] + rho_j * body.at(tj).dot(&r)) * w;
            }
        }
        let has_fluid = sw > 0.0;
        // Depth behind the surface over mean fluid distance in front of it.
        let ratio = if has_fluid { -group.distance(&p.pos[i]) / (ss / sw) } else { 0.0 };
        if let Some(t) = &mut p.temp {
            match group.temperature {
                Some(tw) => t[i] = if has_fluid { tw - (st / sw - tw) * ratio } else { tw },
                None if sc != 0.0 => t[i] = sct / sc,
                None => {}
            }
        }
        if let Some(v) = &mut p.vel {
            let vw = group.velocity;
            v[i] = if has_fluid { vw - (sv / sw - vw) * ratio } else { vw };
        }
        match (eos, &mut p.p) {
            (Some(eos), Some(pr)) => {
                // An isothermal wall's own temperature, not its extrapolated ghost value, goes
                // into the equation of state: the ghost value may leave the range where the
                // modified EOS factor 1 + beta (T - T0) is positive.
                let tw = group.temperature.or(p.temp.as_ref().map(|t| t[i])).unwrap_or(0.0);
                let pw = if has_fluid { sp / sw } else { eos.pressure(mass * n0, tw) };
                pr[i] = pw;
                p.n[i] = eos.density(pw, tw) / mass;
            }
            _ => p.n[i] = n0,
        }
    }
}
