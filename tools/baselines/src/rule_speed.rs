//! GVF rule-based controller with the speed GVF (Graves et al. 2019,
//! Algorithm 2, "Rule-based Safety Controller with Speed").
//!
//! ```text
//! p_front = q_front(s, a_prev), p_speed = q_speed(s, a_prev)
//! if p_front < β:  a = a_prev − α_decel·(1 − p_front)
//! else:            e = clip(v_target − p_speed, e_min, e_max); a = a_prev + α_speed·e
//! return clip(a, a_min, a_max)
//! ```
//! The action space is the models' (pedal in the paper; target speed also
//! works, the update is then in m/s per tick).

use super::controller::{
    check_finite, ActionSpace, Command, ControlError, ControlOutput, Controller, Observation,
    StepCost,
};
use super::predictor::{check_predictions, Head, Predictor, HORIZONS};

/// Parameters of Algorithm 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RuleSpeedParams {
    /// Front-safety threshold β below which the controller brakes.
    pub beta: f64,
    /// Deceleration gain α_decel (action units per tick at p_front = 0).
    pub alpha_decel: f64,
    /// Speed gain α_speed (action units per tick per m/s of error).
    pub alpha_speed: f64,
    /// Speed-error clip e_min (m/s, negative).
    pub e_min_mps: f64,
    /// Speed-error clip e_max (m/s, positive).
    pub e_max_mps: f64,
    /// Which horizon's prediction is used (0: γ=0.95, 1: 0.975, 2: 0.983).
    pub horizon: usize,
    /// Action space (bounds a_min, a_max).
    pub space: ActionSpace,
}

impl RuleSpeedParams {
    /// Pedal action in [-1, 1] (the paper's TORCS set-up).
    pub fn pedal() -> Self {
        Self {
            beta: 0.6,
            alpha_decel: 0.25,
            alpha_speed: 0.01,
            e_min_mps: -5.0,
            e_max_mps: 5.0,
            horizon: 2,
            space: ActionSpace::Pedal {
                min: -1.0,
                max: 1.0,
            },
        }
    }

    /// Target-speed action in [0, max_mps] (the daemon's action column). At 20 Hz α_decel
    /// = 0.4 m/s per tick lets the command fall at 8 m/s² at p_front = 0: the vehicle's
    /// maximum braking and the daemon rule's α_decel.
    pub fn target_speed(max_mps: f64) -> Self {
        Self {
            beta: 0.6,
            alpha_decel: 0.4,
            alpha_speed: 0.025,
            e_min_mps: -2.0,
            e_max_mps: 2.0,
            horizon: 2,
            space: ActionSpace::TargetSpeed { max_mps },
        }
    }
}

/// Which branch of Algorithm 2 the last step took.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RuleBranch {
    /// p_front < β: decelerate.
    Decelerate,
    /// Otherwise: proportional speed control.
    Speed,
}

/// Algorithm 2 as a [`Controller`].
#[derive(Debug, Clone)]
pub struct RuleSpeedController {
    params: RuleSpeedParams,
    last_branch: Option<RuleBranch>,
    cost: StepCost,
}

impl RuleSpeedController {
    /// A controller with the given parameters.
    pub fn new(params: RuleSpeedParams) -> Self {
        Self {
            params,
            last_branch: None,
            cost: StepCost::default(),
        }
    }

    /// Parameters in use.
    pub fn params(&self) -> &RuleSpeedParams {
        &self.params
    }

    /// Branch taken by the last step (None before the first).
    pub fn last_branch(&self) -> Option<RuleBranch> {
        self.last_branch
    }

    /// The pure update of Algorithm 2.
    pub fn update(
        &self,
        a_prev: f64,
        p_front: f64,
        p_speed_mps: f64,
        v_target_mps: f64,
    ) -> (f64, RuleBranch) {
        let p = &self.params;
        let (a, branch) = if p_front < p.beta {
            (
                a_prev - p.alpha_decel * (1.0 - p_front),
                RuleBranch::Decelerate,
            )
        } else {
            let e = (v_target_mps - p_speed_mps).clamp(p.e_min_mps, p.e_max_mps);
            (a_prev + p.alpha_speed * e, RuleBranch::Speed)
        };
        (p.space.clamp(a), branch)
    }
}

impl Controller for RuleSpeedController {
    fn name(&self) -> &'static str {
        "gvf-rule-speed"
    }

    fn reset(&mut self) {
        self.last_branch = None;
        self.cost = StepCost::default();
    }

    fn process(
        &mut self,
        _now_us: i64,
        input: &Observation,
        predictor: &mut dyn Predictor,
        out: &mut ControlOutput,
    ) -> Result<(), ControlError> {
        out.command = self.act(input, predictor)?;
        out.cost = self.cost_last_step();
        out.mode = self.mode_label();
        Ok(())
    }
}

impl RuleSpeedController {
    /// This tick's command (the [`Controller::process`] body).
    pub fn act(
        &mut self,
        obs: &Observation,
        predictor: &mut dyn Predictor,
    ) -> Result<Command, ControlError> {
        check_finite(obs)?;
        let a_prev = [obs.prev_action];
        let mut front = [[0.0; HORIZONS]];
        let mut speed = [[0.0; HORIZONS]];
        predictor.predict(Head::Front, &a_prev, &mut front)?;
        check_predictions(Head::Front, &front)?;
        predictor.predict(Head::Speed, &a_prev, &mut speed)?;
        check_predictions(Head::Speed, &speed)?;
        self.cost = StepCost {
            predictions: 1,
            model_rows: 2,
            inference_calls: 2,
        };
        let h = self.params.horizon.min(HORIZONS - 1);
        let (a, branch) = self.update(obs.prev_action, front[0][h], speed[0][h], obs.set_speed_mps);
        self.last_branch = Some(branch);
        Ok(self.params.space.command(a))
    }

    /// Prediction cost of the last [`Self::act`].
    pub fn cost_last_step(&self) -> StepCost {
        self.cost
    }
    /// Label of the branch or mode taken by the last step.
    pub fn mode_label(&self) -> &'static str {
        match self.last_branch {
            Some(RuleBranch::Decelerate) => "decelerate",
            Some(RuleBranch::Speed) => "speed",
            None => "",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{obs, AnalyticPredictor, TablePredictor};
    use super::*;

    #[test]
    fn unsafe_prediction_brakes_by_alpha_times_unsafety() {
        let c = RuleSpeedController::new(RuleSpeedParams::pedal());
        // p_front = 0.2 < β = 0.6: a = 0.3 − 0.25·0.8 = 0.1.
        let (a, b) = c.update(0.3, 0.2, 20.0, 27.0);
        assert_eq!(b, RuleBranch::Decelerate);
        assert!((a - 0.1).abs() < 1e-12);
        // Clamped at full brake.
        let (a, _) = c.update(-0.9, 0.0, 20.0, 27.0);
        assert_eq!(a, -1.0);
    }

    #[test]
    fn safe_prediction_is_clipped_proportional_speed_control() {
        let c = RuleSpeedController::new(RuleSpeedParams::pedal());
        // e = 27 − 25 = 2 → a = 0.1 + 0.01·2.
        let (a, b) = c.update(0.1, 0.9, 25.0, 27.0);
        assert_eq!(b, RuleBranch::Speed);
        assert!((a - 0.12).abs() < 1e-12);
        // Error clipped at e_max = 5: a = 0.1 + 0.05.
        let (a, _) = c.update(0.1, 0.9, 0.0, 27.0);
        assert!((a - 0.15).abs() < 1e-12);
        // At β exactly the speed branch is taken (strict <).
        let (_, b) = c.update(0.1, 0.6, 27.0, 27.0);
        assert_eq!(b, RuleBranch::Speed);
    }

    #[test]
    fn act_uses_two_predictions_and_the_configured_horizon() {
        let mut c = RuleSpeedController::new(RuleSpeedParams::pedal());
        let mut p = TablePredictor {
            front: vec![0.0],
            speed_mps: vec![20.0],
            rear: vec![],
            calls: 0,
        };
        let cmd = c.act(&obs(20.0, Some((10.0, 5.0)), 0.2), &mut p).unwrap();
        assert_eq!(cmd, Command::Pedal(0.2 - 0.25));
        assert_eq!(c.cost_last_step().model_rows, 2);
        assert_eq!(c.cost_last_step().predictions, 1);
        assert_eq!(p.calls, 2);
        assert_eq!(c.last_branch(), Some(RuleBranch::Decelerate));
    }

    #[test]
    fn closed_loop_on_point_mass_stops_before_a_stopped_car() {
        // Emergency stop at 100 km/h with a stopped car 150 m ahead, closed
        // loop through the analytic GVF: must stop without contact.
        let space = ActionSpace::Pedal {
            min: -1.0,
            max: 1.0,
        };
        let mut c = RuleSpeedController::new(RuleSpeedParams::pedal());
        let mut p = AnalyticPredictor::new(150.0, 27.78, 0.0, space);
        let mut a = 0.0;
        for _ in 0..600 {
            let o = obs(p.ego_speed_mps, Some((p.gap_m, p.ego_speed_mps)), a);
            a = match c.act(&o, &mut p).unwrap() {
                Command::Pedal(x) => x,
                other => panic!("unexpected {other:?}"),
            };
            let acc = if a >= 0.0 { 3.0 * a } else { 8.0 * a };
            p.ego_speed_mps = (p.ego_speed_mps + acc * 0.05).max(0.0);
            p.gap_m -= p.ego_speed_mps * 0.05;
            assert!(p.gap_m > 0.0, "collision");
        }
        assert!(p.ego_speed_mps < 0.5);
        assert!(p.gap_m > 2.0, "stopped {} m short", p.gap_m);
    }
}
