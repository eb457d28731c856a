//! Case files: TOML, every key in SI units, validated with errors that name the key, the value
//! and the line. `Case` is what the file says; `Params` is everything derived from it.

use crate::kernel::KernelKind;
use serde::{Deserialize, Serialize};
use std::fmt;

/// A case-file error: which key, what value, which line, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseError {
    /// Dotted key (`resolution.nx`), or empty for a syntax error.
    pub key: String,
    /// The offending value as written, if any.
    pub value: String,
    /// 1-based line in the case file; `None` when the key came from `--set` or is missing.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for CaseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(l) = self.line {
            write!(f, "line {l}: ")?;
        }
        if !self.key.is_empty() {
            write!(f, "key `{}`", self.key)?;
            if !self.value.is_empty() {
                write!(f, " = {}", self.value)?;
            }
            write!(f, ": ")?;
        }
        write!(f, "{}", self.message)
    }
}

impl std::error::Error for CaseError {}

/// The whole case file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    /// Free text shown in output.
    #[serde(default)]
    pub title: String,
    /// The rectangular box the fluid fills.
    pub geometry: Geometry,
    /// Particle spacing and kernel.
    pub resolution: Resolution,
    /// Material properties, physical or by dimensionless groups.
    pub fluid: Fluid,
    /// Wall particles on each side that has an entry; a side without one is open.
    #[serde(default)]
    pub walls: Walls,
    /// Heat transport (conduction, temperature field). Absent: isothermal, no energy field.
    pub thermal: Option<Thermal>,
    /// Fluid motion (pressure, viscosity, body forces). Absent: particles stay put.
    pub flow: Option<Flow>,
    /// Run length, output and steady-state detection.
    #[serde(default)]
    pub run: Run,
    /// `[[regions]]`: rectangles whose particles (fluid and wall) take their own conductivity.
    #[serde(default)]
    pub regions: Vec<Region>,
}

/// One `[[regions]]` entry: particles that start inside x and y take `conductivity`; a later
/// region overrides an earlier one where they overlap.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// [x_min, x_max] (m); default unbounded.
    pub x: Option<[f64; 2]>,
    /// [y_min, y_max] (m); default unbounded.
    pub y: Option<[f64; 2]>,
    /// Thermal conductivity k (W/(m K)) inside.
    pub conductivity: f64,
}

/// `[geometry]`: the fluid box [0, width] x [0, height].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Box width along x (m).
    pub width: f64,
    /// Box height along y (m).
    pub height: f64,
    /// Periodic along y (default false): no bottom or top wall, particles leaving through one
    /// end enter at the other.
    #[serde(default)]
    pub periodic_y: bool,
}

/// `[resolution]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Resolution {
    /// Fluid particles across the width (the spacing is dx = width/nx).
    pub nx: usize,
    /// Fluid particles across the height; default height/dx, which must be a whole number.
    pub ny: Option<usize>,
    /// Smoothing length over spacing, h/dx (default 1.3).
    #[serde(default = "default_h_factor")]
    pub h_factor: f64,
    /// Smoothing kernel: "wendland_c2" (default), "cubic_spline", "wendland_c4" (support 2h) or
    /// "quintic_spline" (support 3h).
    #[serde(default = "default_kernel")]
    pub kernel: KernelKind,
    /// Wall particle layers; default enough to fill the kernel support.
    pub wall_layers: Option<usize>,
}

fn default_h_factor() -> f64 {
    1.3
}
fn default_kernel() -> KernelKind {
    KernelKind::WendlandC2
}

/// `[fluid]`: either all of viscosity, conductivity and expansion, or rayleigh and prandtl plus
/// exactly one of viscosity or expansion (with gravity, the wall temperature difference and the
/// length scale as reference scales).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fluid {
    /// Reference density rho0 (kg/m^3).
    pub density: f64,
    /// Specific heat capacity c_p (J/(kg K)); needed with `[thermal]`.
    pub heat_capacity: Option<f64>,
    /// Dynamic viscosity mu (Pa s).
    pub viscosity: Option<f64>,
    /// Thermal conductivity k (W/(m K)).
    pub conductivity: Option<f64>,
    /// Thermal expansion coefficient beta (1/K), used by Boussinesq buoyancy and the
    /// thermal-expansion equation of state.
    pub expansion: Option<f64>,
    /// Rayleigh number g beta dT L^3/(nu a).
    pub rayleigh: Option<f64>,
    /// Prandtl number nu/a.
    pub prandtl: Option<f64>,
    /// Length scale L of Ra and Nu (m); default the box width.
    pub length_scale: Option<f64>,
}

/// `[walls]`: one entry per side.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Walls {
    /// x = 0 (includes the corners below and above it).
    pub left: Option<Wall>,
    /// x = width (includes its corners).
    pub right: Option<Wall>,
    /// y = 0.
    pub bottom: Option<Wall>,
    /// y = height.
    pub top: Option<Wall>,
}

/// Thermal condition of a wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallThermal {
    /// Zero heat flux: no net conduction between fluid and this wall (wall particles at the
    /// conduction-weighted fluid temperature, or mirror pairs; `thermal.adiabatic_walls`).
    Adiabatic,
    /// Fixed temperature `temperature`.
    Isothermal,
}

/// One wall: no-slip, at rest or sliding along itself.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// "adiabatic" (default) or "isothermal".
    #[serde(default = "default_wall_thermal")]
    pub thermal: WallThermal,
    /// Wall temperature (K), for isothermal walls.
    pub temperature: Option<f64>,
    /// Velocity [u, v] of the wall surface (m/s), tangential to it (a moving lid); the wall
    /// particles stay in place. Default at rest.
    pub velocity: Option<Vec<f64>>,
}

fn default_wall_thermal() -> WallThermal {
    WallThermal::Adiabatic
}

/// `[thermal]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thermal {
    /// Initial fluid temperature (K).
    pub initial_temperature: f64,
    /// Reference temperature T0 of buoyancy and the modified EOS (K); default the initial one.
    pub reference_temperature: Option<f64>,
    /// Adiabatic walls in the conduction sum: "average" (default; wall particles carry the
    /// conduction-weighted fluid temperature) or "mirror" (mirror images of the fluid instead).
    #[serde(default)]
    pub adiabatic_walls: AdiabaticWalls,
}

/// How adiabatic walls enter heat conduction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdiabaticWalls {
    /// Wall particles at the conduction-weighted average of the fluid next to them.
    #[default]
    Average,
    /// Mirror images of the fluid pairs across the wall surface.
    Mirror,
}

/// How heat drives flow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Buoyancy {
    /// Body force -beta (T - T0) g, gravity itself absorbed in the pressure (eq. 16).
    Boussinesq,
    /// Gravity applied, buoyancy from p = c0^2 (rho - rho0)(1 + beta_eos (T - T0)) (eq. 20).
    ModifiedEos,
    /// Gravity applied, buoyancy from p = c0^2 (rho - rho0 (1 - beta (T - T0))): the reference
    /// density falls with temperature, valid also for large beta dT.
    ThermalExpansion,
    /// No thermal coupling; gravity applied if non-zero.
    None,
}

/// `[flow]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Flow {
    /// Gravitational acceleration magnitude along -y (m/s^2).
    #[serde(default)]
    pub gravity: f64,
    /// "boussinesq", "modified_eos", "thermal_expansion" or "none".
    pub buoyancy: Buoyancy,
    /// Tuning parameter beta_eos of the modified EOS (1/K).
    pub eos_beta: Option<f64>,
    /// Artificial sound speed c0 (m/s); default 10 x the larger of 0.3 sqrt(g beta dT L) and
    /// the fastest wall speed, and when gravity is applied at least 10 sqrt(g H) (hydrostatic
    /// compression g H/c0^2 = 0.01), or sqrt(5 g H) (0.2) with `subtract_hydrostatic`.
    pub sound_speed: Option<f64>,
    /// Background pressure p_b as a fraction of rho0 c0^2 (default 0).
    #[serde(default)]
    pub background_pressure: f64,
    /// Reference density rho0 of the equation of state (kg/m^3); default `fluid.density`, the
    /// mean density the particles are filled with. Below it the fluid is compressed everywhere,
    /// which the modified EOS needs for buoyancy of one sign at all depths.
    pub eos_density: Option<f64>,
    /// Particle shifting coefficient A (Lind et al. 2012, step as in Skillen et al. 2013 and
    /// Sun et al. 2017): particles drift by an extra -A h |v|max dt grad C. 0 (default) is off.
    #[serde(default)]
    pub shifting: f64,
    /// Monaghan (1992) artificial viscosity coefficient alpha, for inviscid scenes; 0 (default)
    /// is off.
    #[serde(default)]
    pub artificial_viscosity: f64,
    /// Split the hydrostatic pressure of the fluid at rest off the pressure and apply it
    /// analytically (physics::Hydrostatic); needs gravity on the equation of state. Default false.
    #[serde(default)]
    pub subtract_hydrostatic: bool,
}

/// `[run]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// Simulated end time (s); default two diffusion times 2 L^2/a (or 100 L/U without heat).
    pub end_time: Option<f64>,
    /// Step limit.
    pub max_steps: Option<u64>,
    /// Simulated time between snapshots (s); default end_time/20.
    pub output_interval: Option<f64>,
    /// Stop once steady (default true).
    #[serde(default = "yes")]
    pub stop_at_steady: bool,
    /// Averaging window of the steady test (s); default 0.1 L^2/a.
    pub steady_window: Option<f64>,
    /// Largest relative change of window-averaged Nu and kinetic energy between consecutive
    /// windows, over the last three windows, for steady state (default 5e-3).
    #[serde(default = "default_steady_tolerance")]
    pub steady_tolerance: f64,
    /// Largest relative difference of hot- and cold-wall Nu for steady state (default 0.01).
    #[serde(default = "default_balance_tolerance")]
    pub balance_tolerance: f64,
    /// A fixed time step (s) instead of the adaptive one; rejected above the stability limits
    /// at rest, and the run stops if the force limit falls below it.
    pub time_step: Option<f64>,
    /// Floor of the time step (s); default 1e-3 of the stability limit at rest. A run whose
    /// step falls below it stops.
    pub min_time_step: Option<f64>,
    /// Steps between checkpoints (default 10000; 0: only the final one and those a stop
    /// request writes).
    #[serde(default = "default_checkpoint_steps")]
    pub checkpoint_steps: u64,
    /// Checkpoints kept: older ones are deleted once a newer one is complete (default 3).
    #[serde(default = "default_keep_checkpoints")]
    pub keep_checkpoints: u64,
    /// Steps between load checks: the strips are re-cut when the fullest rank holds more
    /// than 2% above the mean (default 100; 0: never).
    #[serde(default = "default_rebalance_steps")]
    pub rebalance_steps: u64,
}

fn default_rebalance_steps() -> u64 {
    100
}

fn default_checkpoint_steps() -> u64 {
    10_000
}
fn default_keep_checkpoints() -> u64 {
    3
}
fn yes() -> bool {
    true
}
fn default_steady_tolerance() -> f64 {
    5e-3
}
fn default_balance_tolerance() -> f64 {
    0.01
}

impl Default for Run {
    fn default() -> Self {
        Self {
            end_time: None,
            max_steps: None,
            output_interval: None,
            stop_at_steady: true,
            steady_window: None,
            steady_tolerance: default_steady_tolerance(),
            balance_tolerance: default_balance_tolerance(),
            time_step: None,
            min_time_step: None,
            checkpoint_steps: default_checkpoint_steps(),
            keep_checkpoints: default_keep_checkpoints(),
            rebalance_steps: default_rebalance_steps(),
        }
    }
}

/// The 1-based line where dotted `key` is set in `text`, if it is written there.
pub fn line_of(text: &str, key: &str) -> Option<usize> {
    // An entry of an array of tables, `name[i].leaf`: the leaf after the (i+1)-th `[[name]]`.
    if let Some((name, rest)) = key.split_once('[') {
        let (index, leaf) = rest.split_once("].")?;
        let index: usize = index.parse().ok()?;
        let header = format!("[[{name}]]");
        let (mut count, mut inside) = (0usize, false);
        for (n, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.starts_with('[') {
                inside = line == header;
                count += usize::from(inside);
                continue;
            }
            if inside
                && count == index + 1
                && line.split_once('=').is_some_and(|(k, _)| k.trim() == leaf)
            {
                return Some(n + 1);
            }
        }
        return None;
    }
    let (table, leaf) = match key.rsplit_once('.') {
        Some((t, l)) => (t, l),
        None => ("", key),
    };
    let mut current = String::new();
    let mut header_line = None;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.starts_with('[') && line.ends_with(']') {
            current = line.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            if current == key {
                header_line = Some(n + 1);
            }
            continue;
        }
        if let Some((k, _)) = line.split_once('=') {
            let k = k.trim();
            let full = if current.is_empty() { k.to_string() } else { format!("{current}.{k}") };
            if full == key || (current == table && k == leaf) {
                return Some(n + 1);
            }
        }
    }
    header_line
}

/// The dotted key and value written on 1-based `line` of `text`, if it holds `key = value`.
fn key_at(text: &str, line: usize) -> Option<(String, String)> {
    let mut table = String::new();
    for (n, raw) in text.lines().enumerate() {
        let l = raw.split('#').next().unwrap_or("").trim();
        if l.starts_with('[') && l.ends_with(']') {
            table = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        } else if n + 1 == line {
            let (k, v) = l.split_once('=')?;
            let k = k.trim();
            let key = if table.is_empty() { k.to_string() } else { format!("{table}.{k}") };
            return Some((key, v.trim().to_string()));
        }
    }
    None
}

/// Every key and table header of `text`: (1-based line, dotted key, value as written; empty
/// for a header).
fn entries(text: &str) -> Vec<(usize, String, String)> {
    let mut table = String::new();
    let mut out = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let l = raw.split('#').next().unwrap_or("").trim();
        if l.starts_with('[') && l.ends_with(']') {
            table = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            out.push((n + 1, table.clone(), String::new()));
        } else if let Some((k, v)) = l.split_once('=') {
            let k = k.trim();
            let key = if table.is_empty() { k.to_string() } else { format!("{table}.{k}") };
            out.push((n + 1, key, v.trim().to_string()));
        }
    }
    out
}

/// Locate a deserialisation error. The parser points at the table for an unknown, missing or
/// duplicate key; name the key itself and, where it is written, its line and value.
fn locate(text: &str, e: &toml::de::Error) -> CaseError {
    let message = e.message().to_string();
    let line = e.span().map(|s| text[..s.start].matches('\n').count() + 1);
    let (key, value) = line.and_then(|l| key_at(text, l)).unwrap_or_default();
    let all = entries(text);
    let quoted = |prefix: &str| {
        message.strip_prefix(prefix).and_then(|m| m.split('`').next()).map(str::to_string)
    };
    let table_of = |k: &str| k.rsplit_once('.').map_or(String::new(), |(t, _)| t.to_string());
    let at = line.unwrap_or(1);
    if let Some(field) = quoted("unknown field `") {
        // The first entry at or after the reported line whose last part is the field.
        if let Some((l, k, v)) =
            all.iter().find(|(l, k, _)| *l >= at && k.rsplit('.').next() == Some(field.as_str()))
        {
            return CaseError { key: k.clone(), value: v.clone(), line: Some(*l), message };
        }
    }
    if let Some(field) = quoted("missing field `") {
        // The table the parser was in: the header at or before the reported line.
        let table = all
            .iter()
            .rfind(|(l, _, v)| *l <= at.max(1) + 1 && v.is_empty())
            .map(|(_, k, _)| k.clone())
            .unwrap_or_default();
        let header = all.iter().find(|(_, k, v)| *k == table && v.is_empty()).map(|(l, _, _)| *l);
        let key = if table.is_empty() { field } else { format!("{table}.{field}") };
        return CaseError {
            key,
            value: String::new(),
            line: header,
            message: format!("{message} (required)"),
        };
    }
    if message.starts_with("duplicate key") {
        // The second time the key is written.
        let table = table_of(&key);
        if let Some((l, k, v)) =
            all.iter().filter(|(_, k, v)| !v.is_empty() && table_of(k) == table && *k == key).nth(1)
        {
            return CaseError { key: k.clone(), value: v.clone(), line: Some(*l), message };
        }
    }
    CaseError { key, value, line, message }
}

/// Parse `text`, apply `--set key=value` overrides, and deserialise.
pub fn parse(text: &str, overrides: &[String]) -> Result<Case, CaseError> {
    let syntax = |e: toml::de::Error| locate(text, &e);
    // The file alone first, so that its errors carry line numbers.
    let case: Case = toml::from_str(text).map_err(syntax)?;
    if overrides.is_empty() {
        return Ok(case);
    }
    let mut table: toml::Table = toml::from_str(text).map_err(syntax)?;
    for o in overrides {
        let (key, value) = o.split_once('=').ok_or_else(|| CaseError {
            key: o.clone(),
            value: String::new(),
            line: None,
            message: "--set takes key=value".into(),
        })?;
        let (key, value) = (key.trim(), value.trim());
        let parsed: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|t| t.get("v").cloned())
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        let mut node = &mut table;
        let parts: Vec<&str> = key.split('.').collect();
        for part in &parts[..parts.len() - 1] {
            node = node
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .ok_or_else(|| CaseError {
                    key: key.into(),
                    value: value.into(),
                    line: None,
                    message: format!("--set: `{part}` is not a table"),
                })?;
        }
        node.insert(parts[parts.len() - 1].to_string(), parsed);
    }
    Case::deserialize(toml::Value::Table(table)).map_err(|e| CaseError {
        key: String::new(),
        value: String::new(),
        line: None,
        message: format!("after --set overrides: {}", e.message()),
    })
}
