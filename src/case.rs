//! Case files: TOML, every key in SI units, validated with errors that name the key, the value
//! and the line. `Case` is what the file says; `Params` is everything derived from it.
//!
//! The doc comment of each key is its entry in the key reference (`thermosph keys`, written to
//! docs/cases.md; see `keys`): it gives the unit in parentheses, e.g. "(m)", and an optional
//! key whose default `params` derives states it as "default ...".

use crate::kernel::KernelKind;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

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
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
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
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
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
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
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
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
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
    #[schemars(schema_with = "kernel_schema")]
    pub kernel: KernelKind,
    /// Wall particle layers, at least the kernel support over the spacing; default that
    /// support over the spacing, rounded up.
    pub wall_layers: Option<usize>,
    /// Neighbour-list skin over the spacing, in [0, 1] (default 0): the lists hold the
    /// candidates within the kernel support plus this skin and are rebuilt (with the halo and
    /// the migration of particles between ranks) only when a particle has moved half the skin
    /// since the last build; between builds each step keeps the candidates inside the support,
    /// so the results are bitwise those of a search every step. 0 searches every step, which is
    /// the faster in a developed flow: at 0.3 the lists are rebuilt every six steps or so and
    /// each step between re-sorts the lists of the particles that changed cell (docs/performance.md).
    #[serde(default = "default_neighbour_skin")]
    pub neighbour_skin: f64,
}

fn default_neighbour_skin() -> f64 {
    0.0
}

fn default_h_factor() -> f64 {
    1.3
}
fn default_kernel() -> KernelKind {
    KernelKind::WendlandC2
}

/// The kernels a case can name, as it names them.
fn kernel_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
    use KernelKind::*;
    // Each kind once; the match stops compiling when a kind is added without listing it.
    let every = [WendlandC2, CubicSpline, WendlandC4, QuinticSpline].map(|k| match k {
        WendlandC2 | CubicSpline | WendlandC4 | QuinticSpline => k,
    });
    let names: Vec<_> = every.iter().filter_map(|k| serde_json::to_value(k).ok()).collect();
    schemars::json_schema!({ "type": "string", "enum": names })
}

/// `[fluid]`: either all of viscosity, conductivity and expansion, or rayleigh and prandtl plus
/// exactly one of viscosity or expansion (with gravity, the wall temperature difference and the
/// length scale as reference scales).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Fluid {
    /// Reference density rho0 (kg/m^3).
    pub density: f64,
    /// Specific heat capacity c_p (J/(kg K)); default none: needed with `[thermal]`, unused
    /// without it.
    pub heat_capacity: Option<f64>,
    /// Dynamic viscosity mu (Pa s); default 0 (inviscid: no viscous force), or with `rayleigh` and
    /// `prandtl` the one they give with `expansion`.
    pub viscosity: Option<f64>,
    /// Thermal conductivity k (W/(m K)) of the fluid and the walls outside every region; default
    /// with `rayleigh` and `prandtl` rho0 c_p nu/Pr (then it must not be given), else none:
    /// needed with `[thermal]`.
    pub conductivity: Option<f64>,
    /// Thermal expansion coefficient beta (1/K), used by Boussinesq buoyancy and the
    /// thermal-expansion equation of state; default 0, or with `rayleigh` and `prandtl` the one
    /// they give with `viscosity`.
    pub expansion: Option<f64>,
    /// Rayleigh number g beta dT L^3/(nu a), dT the difference of the isothermal walls and L
    /// `length_scale`; with `prandtl` in place of `conductivity` and one of `viscosity` or
    /// `expansion`; default none (the properties given directly).
    pub rayleigh: Option<f64>,
    /// Prandtl number nu/a, with `rayleigh`; default none.
    pub prandtl: Option<f64>,
    /// Length scale L of Ra and Nu (m); default `geometry.width`.
    pub length_scale: Option<f64>,
}

/// `[walls]`: one entry per side.
#[derive(Debug, Clone, Default, Serialize, Deserialize, JsonSchema)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum WallThermal {
    /// Zero heat flux: no net conduction between fluid and this wall (wall particles at the
    /// conduction-weighted fluid temperature, or mirror pairs; `thermal.adiabatic_walls`).
    Adiabatic,
    /// Fixed temperature `temperature`.
    Isothermal,
}

/// One wall: no-slip, at rest or sliding along itself.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// "adiabatic" (default) or "isothermal".
    #[serde(default = "default_wall_thermal")]
    pub thermal: WallThermal,
    /// Wall temperature (K); default none: needed on an isothermal wall, rejected on an
    /// adiabatic one.
    pub temperature: Option<f64>,
    /// Velocity [u, v] of the wall surface (m/s), tangential to it (a moving lid); the wall
    /// particles stay in place; default [0, 0] (at rest).
    pub velocity: Option<Vec<f64>>,
}

fn default_wall_thermal() -> WallThermal {
    WallThermal::Adiabatic
}

/// `[thermal]`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Thermal {
    /// Initial fluid temperature (K).
    pub initial_temperature: f64,
    /// Reference temperature T0 of buoyancy and the modified EOS (K); default
    /// `initial_temperature`.
    pub reference_temperature: Option<f64>,
    /// Adiabatic walls in the conduction sum: "average" (default; wall particles carry the
    /// conduction-weighted fluid temperature) or "mirror" (mirror images of the fluid instead).
    #[serde(default)]
    pub adiabatic_walls: AdiabaticWalls,
}

/// How adiabatic walls enter heat conduction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum AdiabaticWalls {
    /// Wall particles at the conduction-weighted average of the fluid next to them.
    #[default]
    Average,
    /// Mirror images of the fluid pairs across the wall surface.
    Mirror,
}

/// How heat drives flow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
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
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Flow {
    /// Gravitational acceleration magnitude along -y (m/s^2).
    #[serde(default)]
    pub gravity: f64,
    /// "boussinesq", "modified_eos", "thermal_expansion" or "none".
    pub buoyancy: Buoyancy,
    /// Tuning parameter beta_eos of the modified EOS (1/K); default none: needed with
    /// `buoyancy = "modified_eos"`, rejected with "boussinesq" and "thermal_expansion".
    pub eos_beta: Option<f64>,
    /// Artificial sound speed c0 (m/s); default 10 x the larger of 0.3 sqrt(g beta dT L) and
    /// the fastest wall speed, and when gravity is applied (buoyancy not "boussinesq") at least
    /// 10 sqrt(g H) (hydrostatic compression g H/c0^2 = 0.01), or sqrt(5 g H) (0.2) with
    /// `subtract_hydrostatic`.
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
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// Simulated end time (s); default two diffusion times 2 L^2/a, or without heat conduction
    /// 100 L/U, U the larger of the buoyancy velocity sqrt(g beta dT L) and the fastest wall speed.
    pub end_time: Option<f64>,
    /// Step limit (`run --max-steps` overrides it); default none: until `end_time` or steady
    /// state.
    pub max_steps: Option<u64>,
    /// Simulated time between snapshots (s); default end_time/20.
    pub output_interval: Option<f64>,
    /// Stop once steady (default true).
    #[serde(default = "yes")]
    pub stop_at_steady: bool,
    /// Averaging window of the steady test (s). Default where the fluid flows and conducts
    /// heat: a quarter of sqrt(t_c L^2/a), the geometric mean of the circulation time t_c =
    /// L/U (U the fastest flow expected: 0.3 sqrt(g beta dT L), or the fastest wall speed) and
    /// the diffusion time, which falls as Ra^(-1/4) (0.050, 0.028, 0.016 L^2/a at Ra = 1e4,
    /// 1e5, 1e6, Pr = 0.71); never more than the smaller of 0.1 L^2/a and end_time/10, which
    /// is the default elsewhere.
    pub steady_window: Option<f64>,
    /// Steady state: over the last three windows, the relative changes of window-averaged Nu
    /// (each wall) and rms speed (the square root of the kinetic energy, where the fluid
    /// flows) between consecutive windows, and the estimated relative error left in the last
    /// window (the changes' geometric tail plus their scatter), are all below this (default
    /// 5e-3).
    #[serde(default = "default_steady_tolerance")]
    pub steady_tolerance: f64,
    /// Largest relative difference of hot- and cold-wall Nu for steady state (default 0.01).
    #[serde(default = "default_balance_tolerance")]
    pub balance_tolerance: f64,
    /// A fixed time step (s) instead of the adaptive one; rejected above the stability limits
    /// at rest, and the run stops if the force limit falls below it; default none (adaptive).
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

/// One key of a case file where the TOML parser found it.
struct Entry {
    /// Dotted key; an element of an array of tables is `name[i]`.
    key: String,
    /// 1-based line of the key (of its header for a table from one, of its start for an
    /// element of an array of tables).
    line: usize,
    /// Bytes from the key to the end of its value.
    extent: Range<usize>,
    /// Bytes of the value (of the header for a table from one).
    value_span: Range<usize>,
    /// The value as written, on one line; empty for a table.
    value: String,
    /// A table (from a header, inline, by a dotted key, or an element of an array of tables).
    table: bool,
}

/// The 1-based line of byte `at` of `text`.
fn line_at(text: &str, at: usize) -> usize {
    text.as_bytes()[..at.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}

/// Every key and table of `text` in the order written, with the spans the TOML parser gives
/// them (a file with a syntax error: what the parser recovered).
fn entries(text: &str) -> Vec<Entry> {
    let (doc, _) = DeTable::parse_recoverable(text);
    let mut out = Vec::new();
    collect(text, "", doc.get_ref(), &mut out);
    out.sort_by_key(|e| (e.extent.start, e.key.len()));
    out
}

/// The entries of `table`, whose keys are `prefix` + their own, and of everything inside.
fn collect(text: &str, prefix: &str, table: &DeTable<'_>, out: &mut Vec<Entry>) {
    for (k, v) in table.iter() {
        push(text, format!("{prefix}{}", k.get_ref()), Some(k.span()), v, out);
    }
}

/// The entry of `key` (written at `key_span`, if it has a key of its own) and those inside it.
fn push(
    text: &str,
    key: String,
    key_span: Option<Range<usize>>,
    v: &Spanned<DeValue<'_>>,
    out: &mut Vec<Entry>,
) {
    let vs = v.span();
    let ks = key_span.unwrap_or_else(|| vs.clone());
    let extent = ks.start.min(vs.start)..ks.end.max(vs.end);
    let line = line_at(text, ks.start);
    let tables = match v.get_ref() {
        DeValue::Array(a) if !a.is_empty() && a.iter().all(|e| e.get_ref().is_table()) => Some(a),
        _ => None,
    };
    let table = v.get_ref().is_table();
    let value = match text.get(vs.clone()) {
        _ if table || tables.is_some() => String::new(),
        Some(raw) if !raw.contains('\n') => raw.trim().to_string(),
        _ => shown(v.get_ref()),
    };
    out.push(Entry { key: key.clone(), line, extent, value_span: vs, value, table });
    match v.get_ref() {
        DeValue::Table(t) => collect(text, &format!("{key}."), t, out),
        _ => {
            for (i, e) in tables.into_iter().flatten().enumerate() {
                push(text, format!("{key}[{i}]"), None, e, out);
            }
        }
    }
}

/// A value on one line, numbers as written.
fn shown(v: &DeValue<'_>) -> String {
    match v {
        DeValue::String(s) => toml::Value::String(s.to_string()).to_string(),
        DeValue::Integer(i) => i.as_str().to_string(),
        DeValue::Float(x) => x.as_str().to_string(),
        DeValue::Boolean(b) => b.to_string(),
        DeValue::Datetime(d) => d.to_string(),
        DeValue::Array(a) => {
            let items: Vec<String> = a.iter().map(|e| shown(e.get_ref())).collect();
            format!("[{}]", items.join(", "))
        }
        DeValue::Table(t) => {
            let mut items: Vec<_> = t.iter().collect();
            items.sort_by_key(|(k, _)| k.span().start);
            let items: Vec<String> = items
                .iter()
                .map(|(k, v)| format!("{} = {}", k.get_ref(), shown(v.get_ref())))
                .collect();
            format!("{{ {} }}", items.join(", "))
        }
    }
}

/// The 1-based line where dotted `key` is set in `text`, if it is written there (a table: its
/// header; an entry of an array of tables: `name[i].leaf`).
pub fn line_of(text: &str, key: &str) -> Option<usize> {
    entries(text).into_iter().find(|e| e.key == key).map(|e| e.line)
}

/// Locate a deserialisation error. The parser points at the key for an unknown or duplicate key,
/// at the table for a missing one and at the value for a bad one; name the dotted key and, where
/// it is written, its line and value.
fn locate(text: &str, e: &toml::de::Error) -> CaseError {
    let message = e.message().to_string();
    let Some(span) = e.span() else {
        return CaseError { key: String::new(), value: String::new(), line: None, message };
    };
    let all = entries(text);
    let at = span.start;
    let quoted = |prefix: &str| {
        message.strip_prefix(prefix).and_then(|m| m.split('`').next()).map(str::to_string)
    };
    if let Some(field) = quoted("missing field `") {
        // The table the parser was in; none: the top level.
        let table = all.iter().find(|t| t.table && t.value_span == span);
        let key = table.map_or(field.clone(), |t| format!("{}.{field}", t.key));
        return CaseError {
            key,
            value: String::new(),
            line: table.map(|t| t.line),
            message: format!("{message} (required)"),
        };
    }
    if message.starts_with("duplicate key") {
        // The parser keeps the first; read the second from where it starts.
        let rest = &text[at.min(text.len())..];
        let name = text.get(span.clone()).unwrap_or_default();
        let value = entries(rest)
            .into_iter()
            .find(|x| x.extent.start == 0 && !x.table)
            .map(|x| x.value)
            .unwrap_or_default();
        let key = match enclosing_table(text, &all, at) {
            Some(t) => format!("{}.{name}", t.key),
            None => name.to_string(),
        };
        return CaseError { key, value, line: Some(line_at(text, at)), message };
    }
    // The innermost entry the error points into; in a file that is not valid TOML, whose
    // tables the parser recovered only in part, the value the error lies in.
    let syntax = DeTable::parse(text).is_err();
    let inner = all
        .iter()
        .filter(|x| {
            let around = if syntax { &x.value_span } else { &x.extent };
            (!syntax || !x.table) && around.start <= at && at < around.end.max(around.start + 1)
        })
        .min_by_key(|x| (x.extent.len(), std::cmp::Reverse(x.key.len())));
    match inner {
        Some(x) => {
            CaseError { key: x.key.clone(), value: x.value.clone(), line: Some(x.line), message }
        }
        None => CaseError {
            key: String::new(),
            value: String::new(),
            line: Some(line_at(text, at)),
            message,
        },
    }
}

/// The table whose body holds byte `at`: the innermost inline table around it, else the last
/// table header before it; `None` at the top level.
fn enclosing_table<'a>(text: &str, all: &'a [Entry], at: usize) -> Option<&'a Entry> {
    let inline = all
        .iter()
        .filter(|t| t.table && t.value_span.start < at && at < t.value_span.end)
        .min_by_key(|t| t.value_span.len());
    inline.or_else(|| {
        all.iter()
            .filter(|t| {
                t.table
                    && t.value_span.end <= at
                    && text.get(t.value_span.clone()).is_some_and(|h| h.starts_with('['))
            })
            .max_by_key(|t| (t.value_span.start, t.key.len()))
    })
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
