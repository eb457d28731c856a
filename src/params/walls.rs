//! The wall groups of a case: each side's thermal condition, surface and velocity, and what a
//! box periodic in y allows.

use super::resolution::Resolution;
use super::{Effects, Validator};
use crate::case::{Case, CaseError, Wall, WallThermal};
use crate::math::Vector;
use crate::walls::{Side, WallGroup};

/// The wall groups of `case`, in side order.
pub(super) fn derive(
    case: &Case,
    r: &Resolution,
    effects: Effects,
    chk: &Validator,
) -> Result<Vec<WallGroup>, CaseError> {
    let mut walls = Vec::new();
    let sides = [&case.walls.left, &case.walls.right, &case.walls.bottom, &case.walls.top];
    for (&side, w) in Side::ALL.iter().zip(sides) {
        let Some(w) = w else { continue };
        let temperature = temperature(side, w, effects.thermal, chk)?;
        // The unit normal into the fluid, and the surface at 0 or at the box's extent.
        let mut normal = Vector::zeros();
        normal[side.axis()] = if side.is_high() { -1.0 } else { 1.0 };
        let offset = if side.is_high() { -[r.width, r.height][side.axis()] } else { 0.0 };
        let velocity = match &w.velocity {
            None => Vector::zeros(),
            Some(v) => velocity(side, v, &normal, effects.flow, chk)?,
        };
        walls.push(WallGroup { side, temperature, normal, offset, velocity });
    }
    Ok(walls)
}

/// The fixed temperature of an isothermal wall (K), `None` for an adiabatic one.
fn temperature(
    side: Side,
    w: &Wall,
    thermal: bool,
    chk: &Validator,
) -> Result<Option<f64>, CaseError> {
    let key = format!("walls.{side}.temperature");
    let temperature = match (w.thermal, w.temperature) {
        (WallThermal::Isothermal, Some(t)) if t.is_finite() => Some(t),
        (WallThermal::Isothermal, Some(t)) => {
            return Err(chk.err(&key, t.to_string(), "must be finite".into()))
        }
        (WallThermal::Isothermal, None) => {
            return Err(chk.err(
                &format!("walls.{side}"),
                String::new(),
                "an isothermal wall needs `temperature`".into(),
            ))
        }
        (WallThermal::Adiabatic, Some(t)) => {
            return Err(chk.err(
                &key,
                t.to_string(),
                "an adiabatic wall takes no temperature".into(),
            ))
        }
        (WallThermal::Adiabatic, None) => None,
    };
    if temperature.is_some() && !thermal {
        return Err(chk.err(
            &key,
            String::new(),
            "an isothermal wall needs a [thermal] section".into(),
        ));
    }
    Ok(temperature)
}

/// The wall surface's velocity `v` (m/s), tangential to the wall of unit normal `normal`.
fn velocity(
    side: Side,
    v: &[f64],
    normal: &Vector,
    flow: bool,
    chk: &Validator,
) -> Result<Vector, CaseError> {
    let key = format!("walls.{side}.velocity");
    let shown = format!("{v:?}");
    if v.len() != crate::math::DIM || !v.iter().all(|c| c.is_finite()) {
        return Err(chk.err(
            &key,
            shown,
            format!("must be {} finite components (m/s)", crate::math::DIM),
        ));
    }
    let v = Vector::from_column_slice(v);
    if v.dot(normal) != 0.0 {
        return Err(chk.err(
            &key,
            shown,
            "must be tangential to the wall (the wall particles do not move)".into(),
        ));
    }
    if !flow && v != Vector::zeros() {
        return Err(chk.err(&key, shown, "a moving wall needs a [flow] section".into()));
    }
    Ok(v)
}

/// A box periodic in y (geometry.periodic_y) has no bottom or top wall and is at least twice
/// the kernel support high.
pub(super) fn check_periodic(
    case: &Case,
    walls: &[WallGroup],
    r: &Resolution,
    chk: &Validator,
) -> Result<(), CaseError> {
    if !case.geometry.periodic_y {
        return Ok(());
    }
    if let Some(side) =
        [Side::Bottom, Side::Top].into_iter().find(|s| walls.iter().any(|w| w.side == *s))
    {
        return Err(chk.err(
            &format!("walls.{side}"),
            String::new(),
            "a box periodic in y (geometry.periodic_y) has no bottom or top wall".into(),
        ));
    }
    if r.height < 2.0 * r.support {
        return Err(chk.err(
            "geometry.height",
            r.height.to_string(),
            format!(
                "a periodic height must be at least twice the kernel support, {} m",
                2.0 * r.support
            ),
        ));
    }
    Ok(())
}

/// The isothermal walls' temperatures (K), in group order.
pub(super) fn temperatures(walls: &[WallGroup]) -> impl Iterator<Item = f64> + '_ {
    walls.iter().filter_map(|w| w.temperature)
}

/// The wall temperature difference dT (K): the largest isothermal wall temperature less the
/// smallest, 0 with fewer than two isothermal walls.
pub(super) fn temperature_difference(walls: &[WallGroup]) -> f64 {
    let wall_t: Vec<f64> = temperatures(walls).collect();
    if wall_t.len() >= 2 {
        wall_t.iter().cloned().fold(f64::MIN, f64::max)
            - wall_t.iter().cloned().fold(f64::MAX, f64::min)
    } else {
        0.0
    }
}
