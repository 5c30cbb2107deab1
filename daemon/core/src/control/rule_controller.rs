//! The paper's rule-based target-speed controller (Graves et al. 2019, Alg. 3, "without speed"):
//!
//! ```text
//! if p < β1:  a = a_prev − α_decel·(1 − p)
//! elif p > β2: a = a_prev + α_accel·p
//! else:        a = a_prev
//! return clamp(a, 0, v_target)
//! ```
//!
//! `p` is the front-safety prediction at the configured horizon. The paper's α are per-step
//! increments; here they are rates (m/s per second) multiplied by the tick interval, so the
//! behaviour does not change with the tick rate (α_paper = α · dt). β1 ≤ β2 gives a hold band
//! (hysteresis). An optional derivative term (the paper needed one on the real vehicle) replaces
//! `p` by `clamp(p + k_d · dp/dt, 0, 1)` so a falling prediction brakes earlier.

use super::{tick_dt_s, ParamError};

/// Parameters of [`RuleController`].
#[derive(Debug, Clone, PartialEq)]
pub struct RuleControllerParams {
    /// Below this front prediction the controller decelerates.
    pub beta1: f32,
    /// Above this front prediction the controller accelerates towards `v_target_mps`.
    pub beta2: f32,
    /// Deceleration rate of the commanded speed at p = 0, m/s per second.
    pub alpha_decel_mps2: f64,
    /// Acceleration rate of the commanded speed at p = 1, m/s per second.
    pub alpha_accel_mps2: f64,
    /// Upper clamp of the command (the driver's set speed), m/s.
    pub v_target_mps: f64,
    /// Derivative gain on the prediction, seconds (0 = off).
    pub derivative_gain_s: f64,
    /// Nominal tick interval, used for the first tick.
    pub nominal_dt_s: f64,
}

impl RuleControllerParams {
    /// Checks β1 ≤ β2, thresholds in [0, 1], positive rates and target speed.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, b) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            if !(0.0..=1.0).contains(&b) {
                return Err(ParamError::new(name, format!("{b} is outside [0, 1]")));
            }
        }
        if self.beta1 > self.beta2 {
            return Err(ParamError::new(
                "beta1",
                format!("beta1 = {} must be <= beta2 = {}", self.beta1, self.beta2),
            ));
        }
        for (name, v) in [
            ("alpha_decel_mps2", self.alpha_decel_mps2),
            ("alpha_accel_mps2", self.alpha_accel_mps2),
            ("v_target_mps", self.v_target_mps),
            ("nominal_dt_s", self.nominal_dt_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ParamError::new(name, format!("{v} must be finite and > 0")));
            }
        }
        if !(self.derivative_gain_s.is_finite() && self.derivative_gain_s >= 0.0) {
            return Err(ParamError::new(
                "derivative_gain_s",
                format!("{} must be finite and >= 0", self.derivative_gain_s),
            ));
        }
        Ok(())
    }
}

/// Which branch of the rule the controller took (maps to `acc_command_t.MODE_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ControlMode {
    /// p > β2: accelerating towards (or holding at) the target speed.
    #[default]
    Cruise,
    /// p < β1: decelerating.
    SafetyDecelerate,
    /// β1 ≤ p ≤ β2: holding the previous command.
    Hold,
    /// The supervisor overrode the controller.
    FailSafe,
    /// The predictions were flagged unreliable: the fallback controller (RSS distance to the
    /// tracked lead) commanded.
    Fallback,
    /// The rear alert was raised and the rear-aware mode commanded a target speed above the
    /// rule's (`control::rear_aware`).
    RearAware,
}

/// One tick's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerInput {
    /// Front-safety prediction at the controller's horizon, expected in [0, 1].
    pub front_prediction: f32,
    /// The previous action a_{t-1}, m/s.
    pub a_prev_mps: f64,
}

/// One tick's output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerOutput {
    /// Commanded target speed, m/s, in [0, v_target].
    pub target_speed_mps: f64,
    /// Branch taken.
    pub mode: ControlMode,
    /// The prediction the rule compared (after the optional derivative term).
    pub effective_prediction: f32,
}

/// Rule-based controller state (the previous prediction and tick time, for the derivative term).
#[derive(Debug, Clone)]
pub struct RuleController {
    params: RuleControllerParams,
    prev_prediction: Option<f32>,
    prev_now_us: Option<i64>,
}

impl RuleController {
    /// A controller with validated parameters.
    pub fn new(params: RuleControllerParams) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            params,
            prev_prediction: None,
            prev_now_us: None,
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &RuleControllerParams {
        &self.params
    }

    /// Forget the derivative history (after fail-safe, when predictions were not trusted).
    pub fn reset(&mut self) {
        self.prev_prediction = None;
        self.prev_now_us = None;
    }

    /// One step of Alg. 3. A non-finite prediction is treated as p = 0 (most unsafe); the
    /// supervisor flags it separately.
    pub fn process(&mut self, now_us: i64, input: &ControllerInput, out: &mut ControllerOutput) {
        let p_raw = if input.front_prediction.is_finite() {
            input.front_prediction.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let dt_s = tick_dt_s(self.prev_now_us, now_us, self.params.nominal_dt_s);
        let p = match self.prev_prediction {
            Some(prev) if self.params.derivative_gain_s > 0.0 => {
                let dp_dt = f64::from(p_raw - prev) / dt_s;
                (f64::from(p_raw) + self.params.derivative_gain_s * dp_dt).clamp(0.0, 1.0) as f32
            }
            _ => p_raw,
        };
        self.prev_prediction = Some(p_raw);
        self.prev_now_us = Some(now_us);

        let a_prev = if input.a_prev_mps.is_finite() {
            input.a_prev_mps
        } else {
            0.0
        };
        let (a, mode) = if p < self.params.beta1 {
            (
                a_prev - self.params.alpha_decel_mps2 * dt_s * (1.0 - f64::from(p)),
                ControlMode::SafetyDecelerate,
            )
        } else if p > self.params.beta2 {
            (
                a_prev + self.params.alpha_accel_mps2 * dt_s * f64::from(p),
                ControlMode::Cruise,
            )
        } else {
            (a_prev, ControlMode::Hold)
        };
        out.target_speed_mps = a.clamp(0.0, self.params.v_target_mps);
        out.mode = mode;
        out.effective_prediction = p;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> RuleControllerParams {
        RuleControllerParams {
            beta1: 0.5,
            beta2: 0.8,
            alpha_decel_mps2: 8.0,
            alpha_accel_mps2: 2.0,
            v_target_mps: 27.0,
            derivative_gain_s: 0.0,
            nominal_dt_s: 0.05,
        }
    }

    fn step(c: &mut RuleController, now_us: i64, p: f32, a_prev: f64) -> ControllerOutput {
        let mut out = ControllerOutput::default();
        c.process(
            now_us,
            &ControllerInput {
                front_prediction: p,
                a_prev_mps: a_prev,
            },
            &mut out,
        );
        out
    }

    #[test]
    fn decelerates_below_beta1_proportionally_to_unsafety() {
        let mut c = RuleController::new(params()).unwrap();
        let out = step(&mut c, 0, 0.25, 20.0);
        assert_eq!(out.mode, ControlMode::SafetyDecelerate);
        // 20 - 8 * 0.05 * 0.75 = 19.7
        assert!((out.target_speed_mps - 19.7).abs() < 1e-9, "{out:?}");
    }

    #[test]
    fn accelerates_above_beta2_and_clamps_to_target() {
        let mut c = RuleController::new(params()).unwrap();
        let out = step(&mut c, 0, 0.9, 20.0);
        assert_eq!(out.mode, ControlMode::Cruise);
        assert!((out.target_speed_mps - (20.0 + 2.0 * 0.05 * 0.9)).abs() < 1e-6);
        let out = step(&mut c, 50_000, 1.0, 26.99);
        assert_eq!(out.target_speed_mps, 27.0);
    }

    #[test]
    fn holds_inside_the_band_and_never_goes_negative() {
        let mut c = RuleController::new(params()).unwrap();
        for p in [0.5, 0.65, 0.8] {
            let out = step(&mut c, 0, p, 12.5);
            assert_eq!(out.mode, ControlMode::Hold, "p = {p}");
            assert_eq!(out.target_speed_mps, 12.5);
        }
        let out = step(&mut c, 0, 0.0, 0.1);
        assert_eq!(out.target_speed_mps, 0.0);
    }

    #[test]
    fn non_finite_prediction_is_most_unsafe() {
        let mut c = RuleController::new(params()).unwrap();
        let out = step(&mut c, 0, f32::NAN, 10.0);
        assert_eq!(out.mode, ControlMode::SafetyDecelerate);
        assert!((out.target_speed_mps - 9.6).abs() < 1e-9);
    }

    #[test]
    fn derivative_term_brakes_earlier_on_a_falling_prediction() {
        let mut with_d = RuleController::new(RuleControllerParams {
            derivative_gain_s: 0.5,
            ..params()
        })
        .unwrap();
        let mut without = RuleController::new(params()).unwrap();
        step(&mut with_d, 0, 0.9, 20.0);
        step(&mut without, 0, 0.9, 20.0);
        // p falls 0.9 -> 0.6 in one tick: dp/dt = -6 /s, p_eff = 0.6 - 3 -> 0.
        let a = step(&mut with_d, 50_000, 0.6, 20.0);
        let b = step(&mut without, 50_000, 0.6, 20.0);
        assert_eq!(b.mode, ControlMode::Hold);
        assert_eq!(a.mode, ControlMode::SafetyDecelerate);
        assert_eq!(a.effective_prediction, 0.0);
    }

    #[test]
    fn validation_rejects_inverted_thresholds_and_bad_rates() {
        let e = RuleController::new(RuleControllerParams {
            beta1: 0.9,
            beta2: 0.5,
            ..params()
        })
        .unwrap_err();
        assert_eq!(e.field, "beta1");
        let e = RuleControllerParams {
            alpha_decel_mps2: -1.0,
            ..params()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "alpha_decel_mps2");
        let e = RuleControllerParams {
            beta2: 1.5,
            ..params()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "beta2");
    }
}
