//! `[controller]`, `[rear_alert]` and `[fail_safe]`: the rule controller, the rear-collision
//! alert and the fail-safe supervisor, and their conversion to `gvf_core`'s parameters.

use gvf_core::control::{AlertRule, RearAlertParams, RuleControllerParams, SupervisorParams};
use gvf_core::GAMMAS;
use serde::{Deserialize, Serialize};

use super::{Config, Invalid};

/// `[controller]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Decelerate below this front prediction.
    pub beta1: f32,
    /// Accelerate above this front prediction (β1 ≤ β2).
    pub beta2: f32,
    /// Command ramp-down rate at p = 0, m/s².
    pub alpha_decel_mps2: f64,
    /// Command ramp-up rate at p = 1, m/s².
    pub alpha_accel_mps2: f64,
    /// Set speed (upper clamp), m/s.
    pub v_target_mps: f64,
    /// Derivative gain on the prediction, s (0 = off).
    pub derivative_gain_s: f64,
    /// Which prediction horizon the controller uses (one of the model gammas).
    pub gamma: f32,
}

/// `[rear_alert]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RearAlertConfig {
    /// Caution below this rear prediction.
    pub caution_below: f32,
    /// Danger below this rear prediction.
    pub danger_below: f32,
    /// Margin above a threshold to lower the level.
    pub hysteresis: f32,
    /// Minimum hold time of a raised level, ms. Under the threat rule danger is not held
    /// without a closing car (it steps down to caution, and the caution is held).
    pub min_hold_ms: f64,
    /// A level is raised only after the prediction asked for it on consecutive ticks spanning
    /// this long, ms (0 = at once; 50 = two ticks at 20 Hz).
    pub raise_after_ms: f64,
    /// What may raise a level: `threat` (the prediction, capped by what can hit) or
    /// `prediction` (the prediction alone, as in the paper).
    pub rule: RearAlertRule,
    /// Threat rule: danger only while a rear vehicle closes faster than this, m/s.
    pub min_closing_mps: f32,
    /// Threat rule: caution without a closing car only while a tracked rear vehicle moves faster
    /// than this, m/s, or the prediction is falling: a car standing close behind cannot hit.
    pub min_rear_speed_mps: f32,
    /// The prediction is falling when it is more than this below its highest value over the
    /// last `falling_window_ms`.
    pub falling_by: f32,
    /// Window of the falling test, ms, (0, 2000].
    pub falling_window_ms: f64,
    /// Which prediction horizon the alert uses.
    pub gamma: f32,
}

/// `rear_alert.rule`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RearAlertRule {
    /// The prediction, capped by what can hit (the default).
    Threat,
    /// The prediction alone (the paper's alert).
    Prediction,
}

/// `[fail_safe]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailSafeConfig {
    /// A configured sensor with no data for longer than this is stale, ms.
    pub sensor_stale_ms: f64,
    /// No ego state for longer than this is a fault, ms.
    pub ego_stale_ms: f64,
    /// Consecutive healthy ticks needed to leave fail-safe.
    pub recovery_ticks: u32,
    /// Command ramp-down rate in fail-safe, m/s².
    pub decel_mps2: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            beta1: 0.5,
            beta2: 0.8,
            alpha_decel_mps2: 8.0,
            alpha_accel_mps2: 2.0,
            // The paper's target speed, 100 km/h.
            v_target_mps: 100.0 / 3.6,
            derivative_gain_s: 0.0,
            gamma: GAMMAS[GAMMAS.len() - 1],
        }
    }
}

impl Default for RearAlertConfig {
    fn default() -> Self {
        Self {
            caution_below: 0.6,
            danger_below: 0.3,
            hysteresis: 0.1,
            min_hold_ms: 3000.0,
            raise_after_ms: 50.0,
            rule: RearAlertRule::Threat,
            min_closing_mps: 0.5,
            min_rear_speed_mps: 2.0,
            falling_by: 0.1,
            falling_window_ms: 500.0,
            gamma: GAMMAS[GAMMAS.len() - 1],
        }
    }
}

impl Default for FailSafeConfig {
    fn default() -> Self {
        Self {
            sensor_stale_ms: 200.0,
            ego_stale_ms: 200.0,
            recovery_ticks: 4,
            decel_mps2: 3.0,
        }
    }
}

impl ControllerConfig {
    /// The controller's parameters at a tick period of `period_s`.
    pub fn params(&self, period_s: f64) -> RuleControllerParams {
        RuleControllerParams {
            beta1: self.beta1,
            beta2: self.beta2,
            alpha_decel_mps2: self.alpha_decel_mps2,
            alpha_accel_mps2: self.alpha_accel_mps2,
            v_target_mps: self.v_target_mps,
            derivative_gain_s: self.derivative_gain_s,
            nominal_dt_s: period_s,
        }
    }

    pub(super) fn validate(&self, period_s: f64) -> Result<(), Invalid> {
        self.params(period_s)
            .validate()
            .or_else(|e| Invalid::field(&format!("controller.{}", e.field), e.reason))?;
        if Config::horizon_index(self.gamma).is_none() {
            return Invalid::field("controller.gamma", format!("must be one of {GAMMAS:?}"));
        }
        Ok(())
    }
}

impl RearAlertConfig {
    /// The rear alert's parameters.
    pub fn params(&self) -> RearAlertParams {
        RearAlertParams {
            caution_below: self.caution_below,
            danger_below: self.danger_below,
            hysteresis: self.hysteresis,
            min_hold_us: (self.min_hold_ms * 1e3).round() as i64,
            raise_after_us: (self.raise_after_ms * 1e3).round() as i64,
            rule: match self.rule {
                RearAlertRule::Threat => AlertRule::Threat,
                RearAlertRule::Prediction => AlertRule::Prediction,
            },
            min_closing_mps: self.min_closing_mps,
            min_rear_speed_mps: self.min_rear_speed_mps,
            falling_by: self.falling_by,
            falling_window_us: (self.falling_window_ms * 1e3).round() as i64,
        }
    }

    pub(super) fn validate(&self) -> Result<(), Invalid> {
        for (field, v) in [
            ("rear_alert.min_hold_ms", self.min_hold_ms),
            ("rear_alert.raise_after_ms", self.raise_after_ms),
            ("rear_alert.falling_window_ms", self.falling_window_ms),
        ] {
            if !v.is_finite() {
                return Invalid::field(field, format!("{v} must be finite"));
            }
        }
        self.params()
            .validate()
            .or_else(|e| Invalid::field(&format!("rear_alert.{}", e.field), e.reason))?;
        if Config::horizon_index(self.gamma).is_none() {
            return Invalid::field("rear_alert.gamma", format!("must be one of {GAMMAS:?}"));
        }
        Ok(())
    }
}

impl FailSafeConfig {
    /// The supervisor's parameters at a tick period of `period_s`.
    pub fn params(&self, period_s: f64) -> SupervisorParams {
        SupervisorParams {
            sensor_stale_us: (self.sensor_stale_ms * 1e3).round() as i64,
            ego_stale_us: (self.ego_stale_ms * 1e3).round() as i64,
            recovery_ticks: self.recovery_ticks,
            decel_mps2: self.decel_mps2,
            nominal_dt_s: period_s,
        }
    }

    pub(super) fn validate(&self) -> Result<(), Invalid> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.sensor_stale_ms) {
            return Invalid::field("fail_safe.sensor_stale_ms", "must be > 0");
        }
        if !positive(self.ego_stale_ms) {
            return Invalid::field("fail_safe.ego_stale_ms", "must be > 0");
        }
        if !positive(self.decel_mps2) {
            return Invalid::field("fail_safe.decel_mps2", "must be > 0");
        }
        Ok(())
    }
}
