//! The physics: pure functions of particle data and neighbour lists. No MPI, no I/O.
//! Each function works on the owned particles and reads halo copies as neighbours.

pub mod adami2012_walls;
pub mod cleary1999_conduction;
pub mod density;
pub mod lind2012_shifting;
pub mod momentum;
pub mod pair_terms;
pub mod timestep;

use crate::math::Vector;
use serde::Serialize;

/// Equations of state (docs/method.md), with background pressure `pb` (Pa).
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
    /// temperature (docs/method.md, thermal expansion; in the spirit of Szewc et al. 2011).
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
            Self::Modified { rho0, c0, pb, beta, t0 } => {
                c0 * c0 * (rho - rho0) * (1.0 + beta * (t - t0)) + pb
            }
            Self::ThermalExpansion { rho0, c0, pb, beta, t0 } => {
                c0 * c0 * (rho - rho0 * (1.0 - beta * (t - t0))) + pb
            }
        }
    }

    /// Density (kg/m^3) that gives pressure `p` at temperature `t`: the inverse of `pressure`.
    #[inline]
    pub fn density(&self, p: f64, t: f64) -> f64 {
        match *self {
            Self::Linear { rho0, c0, pb } => rho0 + (p - pb) / (c0 * c0),
            Self::Modified { rho0, c0, pb, beta, t0 } => {
                rho0 + (p - pb) / (c0 * c0 * (1.0 + beta * (t - t0)))
            }
            Self::ThermalExpansion { rho0, c0, pb, beta, t0 } => {
                rho0 * (1.0 - beta * (t - t0)) + (p - pb) / (c0 * c0)
            }
        }
    }

    /// Sound speed (m/s).
    pub fn c0(&self) -> f64 {
        match *self {
            Self::Linear { c0, .. }
            | Self::Modified { c0, .. }
            | Self::ThermalExpansion { c0, .. } => c0,
        }
    }
}

/// The fluid at rest at the reference temperature in gravity g along -y, in a box from y = 0 to
/// `height`: with p = c0^2 (rho - rho_eos) + p_b, dp/dy = -rho g gives rho_h = rho_b exp(-k y)
/// with k = g/c0^2, and rho_b makes the mean density over the height rho0.
/// Splitting p = p_h + p' with p_h = c0^2 (rho_h - rho_eos) turns the momentum equation
/// -grad p/rho + g exactly into -grad p'/rho + g (1 - rho_h/rho): the SPH sums then carry only
/// the pressure that drives the flow, not the hydrostatic load, whose discretisation error and
/// lattice stiffness would otherwise swamp a buoyancy of beta dT times gravity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Hydrostatic {
    /// Gravity magnitude (m/s^2).
    pub g: f64,
    /// Inverse scale height g/c0^2 (1/m).
    pub k: f64,
    /// Density at y = 0 (kg/m^3).
    pub rho_b: f64,
    /// Reference density of the equation of state (kg/m^3).
    pub rho_eos: f64,
    /// Sound speed (m/s).
    pub c0: f64,
}

impl Hydrostatic {
    /// The state of mean density `rho0` over `height` (m).
    pub fn new(g: f64, c0: f64, rho0: f64, rho_eos: f64, height: f64) -> Self {
        let k = g / (c0 * c0);
        Self { g, k, rho_b: rho0 * height * k / (1.0 - (-k * height).exp()), rho_eos, c0 }
    }

    /// rho_h(y) (kg/m^3).
    pub fn density(&self, y: f64) -> f64 {
        self.rho_b * (-self.k * y).exp()
    }

    /// p_h(y) = c0^2 (rho_h - rho_eos) (Pa).
    pub fn pressure(&self, y: f64) -> f64 {
        self.c0 * self.c0 * (self.density(y) - self.rho_eos)
    }

    /// Height below which the column holds mass `m` per unit width (the inverse of the
    /// integral of rho_h from 0 to y).
    pub fn height_of_mass(&self, m: f64) -> f64 {
        -(1.0 - self.k * m / self.rho_b).ln() / self.k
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

/// The pair factor (r_ij . grad_i W_ij)/(|r_ij|^2 + eta^2) = F_ij |r_ij|^2/(|r_ij|^2 + eta^2) of
/// the second-derivative sums (eqs. 12 and 14), from |r_ij|^2 = `d2` and eta^2 = `e2`.
#[inline(always)]
pub fn laplacian_factor(d2: f64, f: f64, e2: f64) -> f64 {
    d2 * f / (d2 + e2)
}

#[cfg(test)]
mod tests {
    use super::Hydrostatic;

    #[test]
    fn hydrostatic_state_balances_gravity_and_holds_the_mean_density() {
        let s = Hydrostatic::new(9.81, 3.0, 998.0, 990.0, 1.0);
        for y in [0.0, 0.3, 0.9] {
            let e = 1e-5;
            let dpdy = (s.pressure(y + e) - s.pressure(y - e)) / (2.0 * e);
            assert!(
                (dpdy + s.density(y) * s.g).abs() < 1e-6 * s.density(y) * s.g,
                "dp/dy {dpdy} at y = {y}"
            );
        }
        // The column's mass is rho0 H, and height_of_mass inverts the cumulative mass.
        let n = 20000;
        let mass: f64 = (0..n).map(|j| s.density((j as f64 + 0.5) / n as f64) / n as f64).sum();
        assert!((mass - 998.0).abs() < 1e-6, "mass {mass}");
        let half: f64 =
            (0..n).map(|j| s.density(0.5 * (j as f64 + 0.5) / n as f64) * 0.5 / n as f64).sum();
        assert!((s.height_of_mass(half) - 0.5).abs() < 1e-9, "{}", s.height_of_mass(half));
    }
}
