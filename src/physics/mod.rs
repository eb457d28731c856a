//! The physics: pure functions of particle data and neighbour lists. No MPI, no I/O.
//! Each function works on the owned particles and reads halo copies as neighbours.

pub mod adami2012_walls;
pub mod cleary1999_conduction;
pub mod density;
pub mod lind2012_shifting;
pub mod momentum;
pub mod timestep;

use crate::math::Vector;
use serde::Serialize;

/// Equations of state (PHYSICS.md), with background pressure `pb` (Pa).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum EquationOfState {
    /// p = c0^2 (rho - rho0) + p_b (Morris 1997, eq. 17).
    Linear {
        /// Reference density (kg/m^3).
        rho0: f64,
        /// Sound speed (m/s).
        c0: f64,
        /// Background pressure (Pa).
        pb: f64,
    },
    /// p = c0^2 (rho - rho0)(1 + beta (T - T0)) + p_b (the seed paper's eq. 20).
    Modified {
        /// Reference density (kg/m^3).
        rho0: f64,
        /// Sound speed (m/s).
        c0: f64,
        /// Background pressure (Pa).
        pb: f64,
        /// Tuning parameter beta_eos (1/K).
        beta: f64,
        /// Reference temperature (K).
        t0: f64,
    },
    /// p = c0^2 (rho - rho0 (1 - beta (T - T0))) + p_b: the reference density falls with
    /// temperature (PHYSICS.md, thermal expansion; in the spirit of Szewc et al. 2011).
    ThermalExpansion {
        /// Reference density at T0 (kg/m^3).
        rho0: f64,
        /// Sound speed (m/s).
        c0: f64,
        /// Background pressure (Pa).
        pb: f64,
        /// Thermal expansion coefficient beta (1/K).
        beta: f64,
        /// Reference temperature (K).
        t0: f64,
    },
}

impl EquationOfState {
    /// Pressure (Pa) at density `rho` (kg/m^3) and temperature `t` (K).
    #[inline]
    pub fn pressure(&self, rho: f64, t: f64) -> f64 {
        match *self {
            Self::Linear { rho0, c0, pb } => c0 * c0 * (rho - rho0) + pb,
            Self::Modified { rho0, c0, pb, beta, t0 } => c0 * c0 * (rho - rho0) * (1.0 + beta * (t - t0)) + pb,
            Self::ThermalExpansion { rho0, c0, pb, beta, t0 } => c0 * c0 * (rho - rho0 * (1.0 - beta * (t - t0))) + pb,
        }
    }

    /// Density (kg/m^3) that gives pressure `p` at temperature `t`: the inverse of `pressure`.
    #[inline]
    pub fn density(&self, p: f64, t: f64) -> f64 {
        match *self {
            Self::Linear { rho0, c0, pb } => rho0 + (p - pb) / (c0 * c0),
            Self::Modified { rho0, c0, pb, beta, t0 } => rho0 + (p - pb) / (c0 * c0 * (1.0 + beta * (t - t0))),
            Self::ThermalExpansion { rho0, c0, pb, beta, t0 } => rho0 * (1.0 - beta * (t - t0)) + (p - pb) / (c0 * c0),
        }
    }

    /// Sound speed (m/s).
    pub fn c0(&self) -> f64 {
        match *self {
            Self::Linear { c0, .. } | Self::Modified { c0, .. } | Self::ThermalExpansion { c0, .. } => c0,
        }
    }
}

/// Body forces per unit mass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum BodyForce {
    /// None.
    None,
    /// Gravity g (m/s^2).
    Gravity {
        /// Gravity vector.
        g: Vector,
    },
    /// Boussinesq buoyancy -beta (T - T0) g (eq. 16), gravity itself absorbed in p.
    Boussinesq {
        /// Gravity vector.
        g: Vector,
        /// Expansion coefficient (1/K).
        beta: f64,
        /// Reference temperature (K).
        t0: f64,
    },
}

impl BodyForce {
    /// Acceleration (m/s^2) of a particle at temperature `t` (K).
    #[inline]
    pub fn at(&self, t: f64) -> Vector {
        match *self {
            Self::None => Vector::zeros(),
            Self::Gravity { g } => g,
            Self::Boussinesq { g, beta, t0 } => g * (-beta * (t - t0)),
        }
    }
}

/// eta^2 = 0.01 h^2 regularises 1/|r|^2 in the viscous and conduction sums.
#[inline]
pub fn eta2(h: f64) -> f64 {
    0.01 * h * h
}
