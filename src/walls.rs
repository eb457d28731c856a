//! The walls of the box: the sides a wall can stand on, and a wall group's surface, velocity
//! and thermal condition. Below `params`, which derives them from the case, and `physics`,
//! whose wall and conduction stages read them.

use crate::math::Vector;
use serde::Serialize;

/// A side of the box a wall can stand on: the low or the high end of an axis (x: left and
/// right, y: bottom and top; a third axis adds two more).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// x = 0.
    Left,
    /// x = width.
    Right,
    /// y = 0.
    Bottom,
    /// y = height.
    Top,
}

impl Side {
    /// Every side, in the order of the wall groups (and of the wall particles' kinds).
    pub const ALL: [Side; 4] = [Side::Left, Side::Right, Side::Bottom, Side::Top];

    /// The name of its `[walls.NAME]` table.
    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
            Side::Bottom => "bottom",
            Side::Top => "top",
        }
    }

    /// The axis the side is an end of (0 for x, 1 for y).
    pub fn axis(self) -> usize {
        match self {
            Side::Left | Side::Right => 0,
            Side::Bottom | Side::Top => 1,
        }
    }

    /// True at the high end of its axis (x = width, y = height).
    pub fn is_high(self) -> bool {
        matches!(self, Side::Right | Side::Top)
    }
}

impl std::fmt::Display for Side {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One wall group: a side with its thermal condition.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct WallGroup {
    /// The side it stands on.
    pub side: Side,
    /// Fixed temperature of an isothermal wall (K); `None` for adiabatic walls.
    pub temperature: Option<f64>,
    /// Unit normal of the wall surface, pointing into the fluid.
    pub normal: Vector,
    /// Offset: the signed distance from the surface is `normal . r - offset` (m).
    pub offset: f64,
    /// Velocity of the wall surface (m/s), tangential.
    pub velocity: Vector,
}

impl WallGroup {
    /// Signed distance of `r` from the wall surface, positive on the fluid side (m).
    #[inline]
    pub fn distance(&self, r: &Vector) -> f64 {
        self.normal.dot(r) - self.offset
    }
}
