//! The run: end time, snapshots, steady-state detection and the time step's bounds.

use super::fluid::Fluid;
use super::resolution::Resolution;
use super::{flow::Flow, Effects, Scales, Validator};
use crate::case::{CaseError, Run as Given};

/// The run of a case.
pub(super) struct Run {
    /// End time (s).
    pub end_time: f64,
    /// Time between snapshots (s).
    pub output_interval: f64,
    /// Steady-state window (s).
    pub steady_window: f64,
    /// Steady tolerance.
    pub steady_tolerance: f64,
    /// Hot/cold Nu balance tolerance.
    pub balance_tolerance: f64,
    /// Fixed time step (s), if the case sets one.
    pub time_step: Option<f64>,
    /// Floor of the time step (s).
    pub min_time_step: f64,
}

/// The steady test's window as a share of sqrt(t_c L^2/a), t_c the circulation time.
pub const STEADY_WINDOW_SHARE: f64 = 0.25;

/// The default steady-test window (s): a quarter of sqrt(t_c t_d), the geometric mean of the
/// circulation time t_c = L/U (U the fastest flow expected, `Scales::expected_flow`) and the
/// diffusion time t_d = L^2/a. In the heated cavity this is 0.25 (0.3 (Ra Pr)^(1/2))^(-1/2)
/// L^2/a, which falls as Ra^(-1/4) like the time the boundary layers take to fill the cavity
/// and settle it (Patterson and Imberger 1980): at Pr = 0.71, 0.050 L^2/a at Ra = 1e4, 0.028
/// at 1e5, 0.016 at 1e6. A window of a few circulation times alone (falling as Ra^(-1/2)) holds
/// too little of the flow to average the particles' noise out of Nu at 0.1%. Never longer than
/// 0.1 t_d or a tenth of the run, which is the window where there is no flow or no heat.
fn default_steady_window(
    t_diff: f64,
    end_time: f64,
    flow: bool,
    scales: &Scales,
    length: f64,
) -> f64 {
    let longest = (0.1 * t_diff).min(end_time / 10.0);
    let u = scales.expected_flow();
    if !flow || u <= 0.0 || !t_diff.is_finite() {
        return longest;
    }
    (STEADY_WINDOW_SHARE * (length / u * t_diff).sqrt()).min(longest)
}

/// The run of section `run`: the times default to the diffusion time L^2/a, or without heat
/// to the advection time L/U.
pub(super) fn derive(
    run: &Given,
    r: &Resolution,
    fluid: &Fluid,
    flow: &Flow,
    effects: Effects,
    scales: &Scales,
    chk: &Validator,
) -> Result<Run, CaseError> {
    let velocity_scale = scales.velocity();
    let (alpha, length) = (fluid.alpha, fluid.length);
    let t_diff = if alpha > 0.0 { length * length / alpha } else { f64::INFINITY };
    let end_time = match run.end_time {
        Some(t) => chk.positive("run.end_time", t)?,
        None if t_diff.is_finite() => 2.0 * t_diff,
        None if velocity_scale > 0.0 => 100.0 * length / velocity_scale,
        None => {
            return Err(chk.err(
                "run.end_time",
                String::new(),
                "missing: no time scale to derive a default from".into(),
            ))
        }
    };
    let output_interval = match run.output_interval {
        Some(t) => chk.positive("run.output_interval", t)?,
        None => end_time / 20.0,
    };
    let steady_window = match run.steady_window {
        Some(t) => chk.positive("run.steady_window", t)?,
        None => default_steady_window(t_diff, end_time, effects.flow, scales, length),
    };
    let steady_tolerance = chk.positive("run.steady_tolerance", run.steady_tolerance)?;
    let balance_tolerance = chk.positive("run.balance_tolerance", run.balance_tolerance)?;
    let (time_step, min_time_step) = time_steps(run, r, fluid, flow, effects, chk)?;
    if run.keep_checkpoints == 0 {
        return Err(chk.err(
            "run.keep_checkpoints",
            "0".into(),
            "must be at least 1: the newest checkpoint is the restart point".into(),
        ));
    }
    Ok(Run {
        end_time,
        output_interval,
        steady_window,
        steady_tolerance,
        balance_tolerance,
        time_step,
        min_time_step,
    })
}

/// The fixed time step, which must not exceed the stability limit at rest, and the floor of
/// the time step, by default a thousandth of that limit (s).
fn time_steps(
    run: &Given,
    r: &Resolution,
    fluid: &Fluid,
    flow: &Flow,
    effects: Effects,
    chk: &Validator,
) -> Result<(Option<f64>, f64), CaseError> {
    let at_rest = {
        let (c, n, a) = (
            if effects.flow { flow.c0 } else { 0.0 },
            if effects.flow { fluid.mu / fluid.rho0 } else { 0.0 },
            if effects.thermal { fluid.alpha_max } else { 0.0 },
        );
        crate::physics::timestep::limits(r.h, c, n, a, 0.0, 0.0)
            .into_iter()
            .fold(f64::INFINITY, f64::min)
    };
    let time_step = match run.time_step {
        Some(t) if chk.positive("run.time_step", t)? > at_rest => {
            return Err(chk.err("run.time_step", t.to_string(), format!("exceeds the stability limit at rest, {at_rest:.4e} s (acoustic, viscous and thermal)")));
        }
        t => t,
    };
    let min_time_step = match run.min_time_step {
        Some(t) => chk.positive("run.min_time_step", t)?,
        None => 1e-3 * at_rest,
    };
    Ok((time_step, min_time_step))
}
