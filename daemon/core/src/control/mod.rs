//! Controllers and alerts on top of the GVF predictions: pure algorithms, no I/O, no clocks.
//!
//! Each is a plain struct driven once per tick by `process(&mut self, now_us, &input, &mut output)`
//! with the tick time injected by the caller, so the same inputs always give the same outputs.
//! - [`rule_controller`]: the paper's rule-based target-speed controller (Graves et al. 2019, Alg. 3).
//! - [`rear_alert`]: caution / danger rear-collision alert with hysteresis and a minimum hold time.
//! - [`rear_aware`]: the controller's rear-aware mode: while the rear alert is raised, the
//!   candidate target speed at or above the rule's command with the best rear prediction that
//!   keeps the front prediction at or above β1 and the speed within an RSS gap bound.
//! - [`supervisor`]: the fail-safe supervisor (stale sensors, missing ego state, model faults).
//! - [`fallback`]: the conservative controller (RSS distance to the tracked lead, no learned
//!   prediction) used while the predictions are flagged unreliable.
//! - [`status`]: the `status_flags` bits shared with `safety_state_t`.

pub mod fallback;
pub mod rear_alert;
pub mod rear_aware;
pub mod rule_controller;
pub mod status;
pub mod supervisor;

pub use fallback::{
    rss_allowed_speed_mps, FallbackController, FallbackInput, FallbackOutput, FallbackParams,
};
pub use rear_alert::{
    AlertLevel, AlertRule, RearAlert, RearAlertInput, RearAlertOutput, RearAlertParams,
};
pub use rear_aware::{
    CandidateError, CandidateEvaluator, RearAware, RearAwareDecision, RearAwareInput,
    RearAwareOutput, RearAwareParams,
};
pub use rule_controller::{
    ControlMode, ControllerInput, ControllerOutput, RuleController, RuleControllerParams,
};
pub use supervisor::{Supervisor, SupervisorInput, SupervisorOutput, SupervisorParams};

/// A parameter set that failed validation: which parameter and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid control parameter `{field}`: {reason}")]
pub struct ParamError {
    /// The parameter's name as it appears in the daemon's config.
    pub field: &'static str,
    /// What is wrong with its value.
    pub reason: String,
}

impl ParamError {
    pub(crate) fn new(field: &'static str, reason: impl Into<String>) -> Self {
        Self {
            field,
            reason: reason.into(),
        }
    }
}

/// Checks that each `positive` value is finite and > 0 and each `non_negative` one finite and
/// ≥ 0, naming the first that is not.
pub(crate) fn check_ranges(
    positive: &[(&'static str, f64)],
    non_negative: &[(&'static str, f64)],
) -> Result<(), ParamError> {
    for &(name, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return Err(ParamError::new(name, format!("{v} must be finite and > 0")));
        }
    }
    for &(name, v) in non_negative {
        if !(v.is_finite() && v >= 0.0) {
            return Err(ParamError::new(
                name,
                format!("{v} must be finite and >= 0"),
            ));
        }
    }
    Ok(())
}

/// Tick interval in seconds between two tick times, for rate-based updates. The first tick (no
/// previous time) and non-increasing times use `nominal_s`; long gaps are capped at one second so
/// a stalled caller cannot produce a huge single step.
pub(crate) fn tick_dt_s(prev_us: Option<i64>, now_us: i64, nominal_s: f64) -> f64 {
    match prev_us {
        Some(prev) if now_us > prev => ((now_us - prev) as f64 * 1e-6).min(1.0),
        _ => nominal_s,
    }
}
