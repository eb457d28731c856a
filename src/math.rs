//! Dimension and scalar types in one place (after salva's `math` module): 3-D is a new
//! `DIM` and a new case, not a rewrite.

/// Spatial dimension of the build. 2-D ships now.
pub const DIM: usize = 2;

/// A position, velocity or acceleration vector.
pub type Vector = nalgebra::SVector<f64, DIM>;

/// pi, for kernel normalisation constants.
pub fn pi() -> f64 {
    std::f64::consts::PI
}
