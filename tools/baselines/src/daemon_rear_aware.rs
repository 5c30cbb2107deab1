//! The daemon's controller with its rear-aware mode (`gvf_core::control::RearAware` on top of
//! the rule controller, driven by the daemon's rear alert) behind the experiments' [`Controller`]
//! trait: the front and rear queries at the previous action, the rule, the alert, and while the
//! alert is raised one batched front and one batched rear query of the mode's candidates. No
//! logic is duplicated here.

use gvf_core::control::{
    AlertLevel, CandidateError, CandidateEvaluator, ControlMode, ControllerInput, ControllerOutput,
    RearAlert, RearAlertInput, RearAlertOutput, RearAlertParams, RearAware, RearAwareDecision,
    RearAwareInput, RearAwareOutput, RuleController,
};

use super::controller::{
    check_finite, Command, ControlError, ControlOutput, Controller, Observation, StepCost,
};
use super::daemon_rule::mode_label;
use super::predictor::{check_predictions, Head, Predictor, HORIZONS};
use gvf_core::control::rear_aware::MAX_CANDIDATES;

/// The rule controller, the daemon's rear alert and the rear-aware mode.
#[derive(Debug, Clone)]
pub struct DaemonRearAware {
    rule: RuleController,
    alert: RearAlert,
    /// The alert's parameters, to start it afresh on [`Controller::reset`].
    alert_params: RearAlertParams,
    mode: RearAware,
    /// Horizon of the rule's (and the mode's front) prediction.
    front_h: usize,
    /// Horizon of the alert's (and the mode's rear) prediction.
    rear_h: usize,
    /// What the mode did on the last tick.
    last: RearAwareOutput,
    alert_level: AlertLevel,
}

/// The predictor's batched queries, as the mode asks for them.
struct Batched<'a> {
    predictor: &'a mut dyn Predictor,
    front_h: usize,
    rear_h: usize,
    buf: [[f64; HORIZONS]; MAX_CANDIDATES],
    error: Option<ControlError>,
}

impl CandidateEvaluator for Batched<'_> {
    fn evaluate(
        &mut self,
        candidates_mps: &[f64],
        front: &mut [f32],
        rear: &mut [f32],
    ) -> Result<(), CandidateError> {
        let n = candidates_mps.len();
        for (head, h, out) in [
            (Head::Front, self.front_h, &mut *front),
            (Head::Rear, self.rear_h, &mut *rear),
        ] {
            let buf = &mut self.buf[..n];
            if let Err(e) = self
                .predictor
                .predict(head, candidates_mps, buf)
                .and_then(|()| check_predictions(head, buf))
            {
                self.error = Some(e.into());
                return Err(CandidateError);
            }
            for (o, row) in out.iter_mut().zip(buf.iter()) {
                *o = row[h] as f32;
            }
        }
        Ok(())
    }
}

impl DaemonRearAware {
    /// The daemon's rule, alert (built from `alert_params`) and mode; `front_h` / `rear_h` index the GVFs' γ list.
    pub fn new(
        rule: RuleController,
        alert_params: RearAlertParams,
        mode: RearAware,
        front_h: usize,
        rear_h: usize,
    ) -> Result<Self, gvf_core::control::ParamError> {
        Ok(Self {
            rule,
            alert: RearAlert::new(alert_params.clone())?,
            alert_params,
            mode,
            front_h: front_h.min(HORIZONS - 1),
            rear_h: rear_h.min(HORIZONS - 1),
            last: RearAwareOutput::default(),
            alert_level: AlertLevel::None,
        })
    }

    /// What the mode did on the last tick.
    pub fn last(&self) -> &RearAwareOutput {
        &self.last
    }

    /// The rear alert's level on the last tick.
    pub fn alert_level(&self) -> AlertLevel {
        self.alert_level
    }
}

impl Controller for DaemonRearAware {
    fn name(&self) -> &'static str {
        "gvf-rule-rear"
    }

    fn reset(&mut self) {
        self.rule.reset();
        self.alert = RearAlert::new(self.alert_params.clone())
            .expect("the alert's parameters were validated when it was built");
        self.last = RearAwareOutput::default();
        self.alert_level = AlertLevel::None;
    }

    fn process(
        &mut self,
        now_us: i64,
        input: &Observation,
        predictor: &mut dyn Predictor,
        out: &mut ControlOutput,
    ) -> Result<(), ControlError> {
        check_finite(input)?;
        let (mut front, mut rear) = ([[0.0; HORIZONS]], [[0.0; HORIZONS]]);
        predictor.predict(Head::Front, &[input.prev_action], &mut front)?;
        check_predictions(Head::Front, &front)?;
        predictor.predict(Head::Rear, &[input.prev_action], &mut rear)?;
        check_predictions(Head::Rear, &rear)?;
        let mut rule_out = ControllerOutput::default();
        self.rule.process(
            now_us,
            &ControllerInput {
                front_prediction: front[0][self.front_h] as f32,
                a_prev_mps: input.prev_action,
            },
            &mut rule_out,
        );
        let r = input.rear;
        let mut alert_out = RearAlertOutput::default();
        self.alert.process(
            now_us,
            &RearAlertInput {
                rear_prediction: rear[0][self.rear_h] as f32,
                rear_range_m: r.map_or(-1.0, |r| r.gap_m as f32),
                closing_speed_mps: r.map_or(0.0, |r| r.closing_speed_mps as f32),
                rear_vehicle_speed_mps: r.map_or(0.0, |r| r.vehicle_speed_mps as f32),
            },
            &mut alert_out,
        );
        self.alert_level = alert_out.level;
        let mut batched = Batched {
            predictor,
            front_h: self.front_h,
            rear_h: self.rear_h,
            buf: [[0.0; HORIZONS]; MAX_CANDIDATES],
            error: None,
        };
        self.mode.process(
            &RearAwareInput {
                alert_level: alert_out.level,
                rule_target_mps: rule_out.target_speed_mps,
                ego_speed_mps: input.ego_speed_mps,
                lead_gap_m: input.front.map(|f| f.gap_m as f32),
                lead_speed_mps: input
                    .front
                    .map_or(0.0, |f| (input.ego_speed_mps + f.range_rate_mps) as f32),
                front_clear: input.front_clear,
            },
            &mut batched,
            &mut self.last,
        );
        if let Some(e) = batched.error {
            return Err(e);
        }
        let n = self.last.candidates_evaluated;
        out.command = Command::TargetSpeedMps(self.last.target_speed_mps);
        out.cost = StepCost {
            predictions: 1 + n,
            model_rows: 2 + 2 * n,
            inference_calls: 2 + if n > 0 { 2 } else { 0 },
        };
        out.mode = mode_label(if self.last.decision == RearAwareDecision::Chose {
            ControlMode::RearAware
        } else {
            rule_out.mode
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::controller::RearTrack;
    use super::super::predictor::PredictError;
    use super::super::test_support::obs;
    use super::*;
    use gvf_core::control::{AlertRule, RearAwareParams, RuleControllerParams};
    use gvf_core::rss::RssParams;

    /// Front 0.9 up to `front_ok_mps`, 0.2 above; rear rising with the action.
    struct Shaped {
        front_ok_mps: f64,
        calls: usize,
    }

    impl Predictor for Shaped {
        fn predict(
            &mut self,
            head: Head,
            actions: &[f64],
            out: &mut [[f64; HORIZONS]],
        ) -> Result<(), PredictError> {
            self.calls += 1;
            for (o, &a) in out.iter_mut().zip(actions) {
                *o = [match head {
                    Head::Front if a <= self.front_ok_mps => 0.9,
                    Head::Front => 0.2,
                    // Below the alert's danger threshold at the previous action (10 m/s).
                    Head::Rear => (a / 40.0).min(1.0),
                    Head::Speed => a,
                }; HORIZONS];
            }
            Ok(())
        }
    }

    fn controller() -> DaemonRearAware {
        let rule = RuleController::new(RuleControllerParams {
            beta1: 0.5,
            beta2: 0.8,
            alpha_decel_mps2: 8.0,
            alpha_accel_mps2: 2.0,
            v_target_mps: 27.0,
            derivative_gain_s: 0.0,
            nominal_dt_s: 0.05,
        })
        .unwrap();
        let alert = RearAlertParams {
            caution_below: 0.6,
            danger_below: 0.3,
            hysteresis: 0.1,
            min_hold_us: 0,
            raise_after_us: 0,
            rule: AlertRule::Threat,
            min_closing_mps: 0.5,
            min_rear_speed_mps: 2.0,
            falling_by: 0.1,
            falling_window_us: 500_000,
        };
        let mode = RearAware::new(RearAwareParams {
            candidates: 21,
            span_mps: 2.0,
            rear_tie: 0.001,
            trigger: AlertLevel::Danger,
            front_threshold: 0.5,
            d_min_m: 4.0,
            rss: RssParams::default(),
            v_target_mps: 27.0,
        })
        .unwrap();
        DaemonRearAware::new(rule, alert, mode, 2, 2).unwrap()
    }

    #[test]
    fn a_closing_rear_car_takes_the_fastest_front_safe_candidate() {
        let mut c = controller();
        let mut p = Shaped {
            front_ok_mps: 11.0,
            calls: 0,
        };
        // A lead far ahead at the ego's speed, the front box clear.
        let mut o = obs(10.0, Some((200.0, 0.0)), 10.0);
        o.front_clear = true;
        o.rear = Some(RearTrack {
            gap_m: 5.0,
            closing_speed_mps: 4.0,
            vehicle_speed_mps: 14.0,
        });
        let mut out = ControlOutput::default();
        c.process(0, &o, &mut p, &mut out).unwrap();
        assert_eq!(c.alert_level(), AlertLevel::Danger);
        assert_eq!(out.mode, "rear-aware");
        // The rule cruises to 10 + 2·0.05·0.9 = 10.09; candidates up to the ego's 10 + 2 m/s
        // span in 20 steps of 0.0955: the fastest with front ≥ 0.5 is 10.09 + 9·0.0955.
        match out.command {
            Command::TargetSpeedMps(v) => assert!((v - 10.9495).abs() < 1e-6, "{v}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(out.cost.predictions, 22);
        assert_eq!(out.cost.model_rows, 44);
        assert_eq!(p.calls, 4);
        // Nothing closing from behind: the rule alone, two single-row queries.
        let mut c = controller();
        let mut p = Shaped {
            front_ok_mps: 11.0,
            calls: 0,
        };
        c.process(0, &obs(10.0, None, 10.0), &mut p, &mut out)
            .unwrap();
        assert_eq!(out.mode, "cruise");
        assert_eq!(out.cost.predictions, 1);
        assert_eq!(p.calls, 2);
    }
}
