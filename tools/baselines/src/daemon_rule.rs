//! The daemon's rule-based target-speed controller (paper Algorithm 3,
//! `gvf_core::control::RuleController`) behind the experiments' [`Controller`]
//! trait: one front-safety query at the previous action, then the daemon's
//! own rule. No logic is duplicated here.

use gvf_core::control::{ControlMode, ControllerInput, ControllerOutput, RuleController};

use super::controller::{
    check_finite, Command, ControlError, ControlOutput, Controller, Observation, StepCost,
};
use super::predictor::{check_predictions, Head, Predictor, HORIZONS};

/// Adapter around the daemon's [`RuleController`].
#[derive(Debug, Clone)]
pub struct DaemonRule {
    inner: RuleController,
    /// Which horizon's front prediction feeds the rule.
    horizon: usize,
}

impl DaemonRule {
    /// Wrap a daemon controller; `horizon` indexes the GVF's γ list.
    pub fn new(inner: RuleController, horizon: usize) -> Self {
        Self {
            inner,
            horizon: horizon.min(HORIZONS - 1),
        }
    }

    /// The wrapped controller.
    pub fn inner(&self) -> &RuleController {
        &self.inner
    }
}

impl Controller for DaemonRule {
    fn name(&self) -> &'static str {
        "gvf-rule-target"
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn process(
        &mut self,
        now_us: i64,
        input: &Observation,
        predictor: &mut dyn Predictor,
        out: &mut ControlOutput,
    ) -> Result<(), ControlError> {
        check_finite(input)?;
        let mut front = [[0.0; HORIZONS]];
        predictor.predict(Head::Front, &[input.prev_action], &mut front)?;
        check_predictions(Head::Front, &front)?;
        let mut o = ControllerOutput::default();
        self.inner.process(
            now_us,
            &ControllerInput {
                front_prediction: front[0][self.horizon] as f32,
                a_prev_mps: input.prev_action,
            },
            &mut o,
        );
        out.command = Command::TargetSpeedMps(o.target_speed_mps);
        out.cost = StepCost {
            predictions: 1,
            model_rows: 1,
            inference_calls: 1,
        };
        out.mode = mode_label(o.mode);
        Ok(())
    }
}

/// The experiments' label of a daemon controller mode.
pub fn mode_label(mode: ControlMode) -> &'static str {
    match mode {
        ControlMode::Cruise => "cruise",
        ControlMode::SafetyDecelerate => "decelerate",
        ControlMode::Hold => "hold",
        ControlMode::FailSafe => "fail-safe",
        ControlMode::Fallback => "fallback",
        ControlMode::RearAware => "rear-aware",
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{obs, TablePredictor};
    use super::*;
    use gvf_core::control::RuleControllerParams;

    #[test]
    fn forwards_the_prediction_at_the_previous_action_to_the_daemon_rule() {
        let params = RuleControllerParams {
            beta1: 0.5,
            beta2: 0.8,
            alpha_decel_mps2: 8.0,
            alpha_accel_mps2: 2.0,
            v_target_mps: 27.0,
            derivative_gain_s: 0.0,
            nominal_dt_s: 0.05,
        };
        let mut c = DaemonRule::new(RuleController::new(params).unwrap(), 2);
        let mut p = TablePredictor {
            front: vec![0.25],
            speed_mps: vec![0.0],
            rear: vec![],
            calls: 0,
        };
        let mut out = ControlOutput::default();
        c.process(0, &obs(20.0, Some((30.0, 5.0)), 20.0), &mut p, &mut out)
            .unwrap();
        // Same number as the daemon's own test: 20 − 8·0.05·0.75.
        match out.command {
            Command::TargetSpeedMps(v) => assert!((v - 19.7).abs() < 1e-6, "{v}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(out.mode, "decelerate");
        assert_eq!(out.cost.predictions, 1);
        assert_eq!(p.calls, 1);
    }
}
