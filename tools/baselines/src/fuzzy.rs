//! GVF fuzzy predictive controller (Graves et al. 2019, "Fuzzy Predictive
//! Controller", eq. 9).
//!
//! Sweep [`CANDIDATES`] next actions; for each, one batched front-safety and
//! one batched speed query; fuzzify into "front safe", "close to target
//! speed" and "comfortable"; combine with the product t-norm into the goal
//! set g(a); act on the centroid `Σ g(a)^m a / Σ g(a)^m` (m = greediness).
//!
//! Beyond the paper, a fourth set "rear safe" from one batched rear-safety query
//! ([`FuzzyParams::rear_floor`] < 1; the target-speed preset's 0.5) ranks the
//! candidates by what each does to the vehicle behind, never vetoing one: the
//! rear GVF is action-conditioned like the front one. The pedal preset keeps
//! the paper's three sets.

use super::controller::{
    check_finite, ActionSpace, Command, ControlError, ControlOutput, Controller, Observation,
    StepCost,
};
use super::predictor::{check_predictions, Head, Predictor, HORIZONS};

/// Number of candidate actions swept per step (the paper's 21).
pub const CANDIDATES: usize = 21;

/// Fuzzy-set shapes and the greediness exponent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzyParams {
    /// Front-safe membership is 0 at or below this prediction…
    pub safe_lo: f64,
    /// …and 1 at or above this one (linear in between).
    pub safe_hi: f64,
    /// Speed membership `1 / (1 + (e/σ)²)` with e = v_target − p_speed.
    pub speed_sigma_mps: f64,
    /// Comfort membership `1 − comfort_drop·(|a − a_ref| / span)²`: a_ref is
    /// 0 for pedal actions (small throttle/brake is comfortable) and the
    /// current speed for target-speed actions.
    pub comfort_drop: f64,
    /// Greediness exponent m of eq. 9.
    pub greediness_m: f64,
    /// Rear-safe membership `floor + (1 − floor)·clip((p_rear − safe_lo)/(safe_hi − safe_lo))`
    /// of the rear prediction under each candidate: it ranks candidates and never vetoes one
    /// (> 0). 1 leaves the rear out (the paper's eq. 9, no rear query).
    pub rear_floor: f64,
    /// Which horizon's predictions are fuzzified.
    pub horizon: usize,
    /// Action space; candidates are a uniform grid over it.
    pub space: ActionSpace,
}

impl FuzzyParams {
    /// Pedal action in [-1, 1], the paper's TORCS set-up.
    pub fn pedal() -> Self {
        Self {
            safe_lo: 0.4,
            safe_hi: 0.9,
            speed_sigma_mps: 3.0,
            comfort_drop: 0.5,
            greediness_m: 4.0,
            rear_floor: 1.0,
            horizon: 2,
            space: ActionSpace::Pedal {
                min: -1.0,
                max: 1.0,
            },
        }
    }

    /// Target-speed action in [0, max_mps], with the rear set at floor 0.5 (tuned on the
    /// 12-seed experiments, `docs/baselines.md`).
    pub fn target_speed(max_mps: f64) -> Self {
        Self {
            comfort_drop: 20.0,
            rear_floor: 0.5,
            space: ActionSpace::TargetSpeed { max_mps },
            ..Self::pedal()
        }
    }
}

/// Memberships of one candidate (kept for plots and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Memberships {
    /// Front safe, from the front-safety prediction.
    pub safe: f64,
    /// Close to the set speed, from the speed prediction.
    pub speed: f64,
    /// Comfortable: how close the action is to a released pedal, or to the current speed.
    pub comfort: f64,
    /// Rear safe (1 when the rear is left out).
    pub rear: f64,
    /// Product t-norm of the four.
    pub goal: f64,
}

/// The fuzzy controller.
#[derive(Debug, Clone)]
pub struct FuzzyController {
    params: FuzzyParams,
    candidates: [f64; CANDIDATES],
    front: [[f64; HORIZONS]; CANDIDATES],
    speed: [[f64; HORIZONS]; CANDIDATES],
    rear: [[f64; HORIZONS]; CANDIDATES],
    members: [Memberships; CANDIDATES],
    cost: StepCost,
}

impl FuzzyController {
    /// A controller with these parameters.
    pub fn new(params: FuzzyParams) -> Self {
        let grid = params.space.grid(CANDIDATES);
        let mut candidates = [0.0; CANDIDATES];
        candidates.copy_from_slice(&grid);
        Self {
            params,
            candidates,
            front: [[0.0; HORIZONS]; CANDIDATES],
            speed: [[0.0; HORIZONS]; CANDIDATES],
            rear: [[1.0; HORIZONS]; CANDIDATES],
            members: [Memberships::default(); CANDIDATES],
            cost: StepCost::default(),
        }
    }

    /// The candidate actions swept each step.
    pub fn candidates(&self) -> &[f64; CANDIDATES] {
        &self.candidates
    }

    /// Memberships computed in the last step, per candidate.
    pub fn memberships(&self) -> &[Memberships; CANDIDATES] {
        &self.members
    }

    /// Front-safe membership of a prediction.
    pub fn mu_safe(&self, p_front: f64) -> f64 {
        let p = &self.params;
        ((p_front - p.safe_lo) / (p.safe_hi - p.safe_lo)).clamp(0.0, 1.0)
    }

    /// Rear-safe membership of a rear prediction (in [`FuzzyParams::rear_floor`], 1]).
    pub fn mu_rear(&self, p_rear: f64) -> f64 {
        let f = self.params.rear_floor.clamp(0.0, 1.0);
        f + (1.0 - f) * self.mu_safe(p_rear)
    }

    /// Whether the rear is queried (`rear_floor` < 1).
    pub fn uses_rear(&self) -> bool {
        self.params.rear_floor < 1.0
    }

    /// Close-to-target-speed membership of a speed prediction.
    pub fn mu_speed(&self, p_speed_mps: f64, v_target_mps: f64) -> f64 {
        let e = (v_target_mps - p_speed_mps) / self.params.speed_sigma_mps;
        1.0 / (1.0 + e * e)
    }

    /// Comfort membership of an action.
    pub fn mu_comfort(&self, a: f64, ego_speed_mps: f64) -> f64 {
        let p = &self.params;
        let (a_ref, span) = match p.space {
            ActionSpace::Pedal { min, max } => (0.0, max.abs().max(min.abs())),
            ActionSpace::TargetSpeed { max_mps } => (ego_speed_mps, max_mps.max(1e-6)),
        };
        let r = ((a - a_ref) / span).clamp(-1.0, 1.0);
        // Clamped: with comfort_drop > 1 a far candidate would otherwise get a negative
        // membership, which an even greediness exponent would turn positive.
        (1.0 - p.comfort_drop * r * r).max(0.0)
    }

    /// Eq. 9: the centroid of `goal^m` over `actions`; `None` if the goal
    /// set is empty (every candidate has membership 0).
    pub fn centroid(actions: &[f64], goal: &[f64], m: f64) -> Option<f64> {
        let (mut num, mut den) = (0.0, 0.0);
        for (&a, &g) in actions.iter().zip(goal) {
            let w = g.max(0.0).powf(m);
            num += w * a;
            den += w;
        }
        (den > 1e-12).then(|| num / den)
    }
}

impl Controller for FuzzyController {
    fn name(&self) -> &'static str {
        "gvf-fuzzy"
    }

    fn reset(&mut self) {
        self.cost = StepCost::default();
        self.members = [Memberships::default(); CANDIDATES];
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

impl FuzzyController {
    /// This tick's command (the [`Controller::process`] body).
    pub fn act(
        &mut self,
        obs: &Observation,
        predictor: &mut dyn Predictor,
    ) -> Result<Command, ControlError> {
        check_finite(obs)?;
        predictor.predict(Head::Front, &self.candidates, &mut self.front)?;
        check_predictions(Head::Front, &self.front)?;
        predictor.predict(Head::Speed, &self.candidates, &mut self.speed)?;
        check_predictions(Head::Speed, &self.speed)?;
        let heads = if self.uses_rear() {
            predictor.predict(Head::Rear, &self.candidates, &mut self.rear)?;
            check_predictions(Head::Rear, &self.rear)?;
            3
        } else {
            2
        };
        self.cost = StepCost {
            predictions: CANDIDATES,
            model_rows: heads * CANDIDATES,
            inference_calls: heads,
        };
        let h = self.params.horizon.min(HORIZONS - 1);
        let mut goal = [0.0; CANDIDATES];
        for (k, g_k) in goal.iter_mut().enumerate() {
            let safe = self.mu_safe(self.front[k][h]);
            let speed = self.mu_speed(self.speed[k][h], obs.set_speed_mps);
            let comfort = self.mu_comfort(self.candidates[k], obs.ego_speed_mps);
            // Without the rear query `rear` stays at its initial 1.0 and μ_r(1.0) = 1.
            let rear = self.mu_rear(self.rear[k][h]);
            let g = safe * speed * comfort * rear;
            self.members[k] = Memberships {
                safe,
                speed,
                comfort,
                rear,
                goal: g,
            };
            *g_k = g;
        }
        // An empty goal set means no candidate is predicted safe: brake
        // as hard as the action space allows.
        let a = Self::centroid(&self.candidates, &goal, self.params.greediness_m)
            .unwrap_or(self.params.space.min());
        Ok(self.params.space.command(self.params.space.clamp(a)))
    }

    /// Prediction cost of the last [`Self::act`].
    pub fn cost_last_step(&self) -> StepCost {
        self.cost
    }
    /// Label of the branch or mode taken by the last step.
    pub fn mode_label(&self) -> &'static str {
        "fuzzy"
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{obs, AnalyticPredictor, TablePredictor};
    use super::*;

    #[test]
    fn centroid_of_a_known_goal_set() {
        // g = [0, 1, 1] over actions [-1, 0, 1]: m = 1 → 0.5.
        let a = [-1.0, 0.0, 1.0];
        assert_eq!(
            FuzzyController::centroid(&a, &[0.0, 1.0, 1.0], 1.0),
            Some(0.5)
        );
        // g = [0.5, 1, 0], m = 2: (0.25·(-1) + 1·0) / 1.25 = -0.2.
        let c = FuzzyController::centroid(&a, &[0.5, 1.0, 0.0], 2.0).unwrap();
        assert!((c + 0.2).abs() < 1e-12);
        // Greediness: large m converges on the arg-max.
        let c = FuzzyController::centroid(&a, &[0.5, 0.9, 0.8], 200.0).unwrap();
        assert!(c > 0.0 && c < 1e-6, "{c}");
        assert_eq!(FuzzyController::centroid(&a, &[0.0; 3], 2.0), None);
    }

    #[test]
    fn memberships_have_the_documented_shapes() {
        let f = FuzzyController::new(FuzzyParams::pedal());
        assert_eq!(f.mu_safe(0.4), 0.0);
        assert_eq!(f.mu_safe(0.9), 1.0);
        assert!((f.mu_safe(0.65) - 0.5).abs() < 1e-12);
        assert_eq!(f.mu_speed(27.0, 27.0), 1.0);
        assert!((f.mu_speed(24.0, 27.0) - 0.5).abs() < 1e-12);
        assert_eq!(f.mu_comfort(0.0, 10.0), 1.0);
        assert!((f.mu_comfort(-1.0, 10.0) - 0.5).abs() < 1e-12);
        // Target speed: comfort falls with the distance from the current speed, never below 0.
        let t = FuzzyController::new(FuzzyParams::target_speed(35.0));
        assert_eq!(t.mu_comfort(20.0, 20.0), 1.0);
        assert!((t.mu_comfort(23.5, 20.0) - 0.8).abs() < 1e-12);
        assert_eq!(t.mu_comfort(35.0, 0.0), 0.0);
        assert_eq!(t.mu_comfort(0.0, 30.0), 0.0);
    }

    #[test]
    fn one_batched_call_per_head_with_21_candidates() {
        let mut f = FuzzyController::new(FuzzyParams::pedal());
        let mut p = AnalyticPredictor::new(100.0, 20.0, 20.0, FuzzyParams::pedal().space);
        f.act(&obs(20.0, Some((100.0, 0.0)), 0.0), &mut p).unwrap();
        assert_eq!(p.calls, 2);
        assert_eq!(p.rows, 2 * CANDIDATES);
        let c = f.cost_last_step();
        assert_eq!(
            (c.predictions, c.model_rows, c.inference_calls),
            (21, 42, 2)
        );
    }

    #[test]
    fn goal_set_from_table_gives_the_hand_computed_action() {
        // Only the candidates -1.0 and -0.9 are predicted safe (p=1), the
        // rest p=0; speed predictions all at target. Goal = comfort there:
        // g(-1) = 0.5, g(-0.9) = 1 − 0.5·0.81 = 0.595. m = 4.
        let mut front = vec![0.0; CANDIDATES];
        front[0] = 1.0;
        front[1] = 1.0;
        let mut p = TablePredictor {
            front,
            speed_mps: vec![27.78; CANDIDATES],
            rear: vec![],
            calls: 0,
        };
        let mut f = FuzzyController::new(FuzzyParams::pedal());
        let cmd = f.act(&obs(20.0, Some((30.0, 10.0)), 0.0), &mut p).unwrap();
        let (w0, w1) = (0.5f64.powi(4), 0.595f64.powi(4));
        let want = -(w0 + w1 * 0.9) / (w0 + w1);
        match cmd {
            Command::Pedal(a) => assert!((a - want).abs() < 1e-9, "{a} vs {want}"),
            other => panic!("{other:?}"),
        }
        assert!((f.memberships()[1].goal - 0.595).abs() < 1e-9);
    }

    #[test]
    fn rear_set_ranks_candidates_and_never_vetoes_one() {
        let mut params = FuzzyParams::pedal();
        params.rear_floor = 0.5;
        let f = FuzzyController::new(params);
        assert!(f.uses_rear());
        assert_eq!(f.mu_rear(0.0), 0.5);
        assert_eq!(f.mu_rear(0.9), 1.0);
        assert!((f.mu_rear(0.65) - 0.75).abs() < 1e-12);
        assert!(!FuzzyController::new(FuzzyParams::pedal()).uses_rear());
        // Candidates -1.0 and -0.9 front-safe as in the hand-computed case above; the rear is
        // unsafe (p = 0) under -1.0 and safe under -0.9, so -1.0's goal halves.
        let mut front = vec![0.0; CANDIDATES];
        front[0] = 1.0;
        front[1] = 1.0;
        let mut rear = vec![1.0; CANDIDATES];
        rear[0] = 0.0;
        let mut p = TablePredictor {
            front,
            speed_mps: vec![27.78; CANDIDATES],
            rear,
            calls: 0,
        };
        let mut f = FuzzyController::new(params);
        let cmd = f.act(&obs(20.0, Some((30.0, 10.0)), 0.0), &mut p).unwrap();
        assert_eq!(p.calls, 3);
        let c = f.cost_last_step();
        assert_eq!(
            (c.predictions, c.model_rows, c.inference_calls),
            (21, 63, 3)
        );
        let (w0, w1) = ((0.5f64 * 0.5).powi(4), 0.595f64.powi(4));
        let want = -(w0 + w1 * 0.9) / (w0 + w1);
        match cmd {
            Command::Pedal(a) => assert!((a - want).abs() < 1e-9, "{a} vs {want}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(f.memberships()[0].rear, 0.5);
        // A rear model that fails is an error, not a silent paper-form step.
        let mut no_rear = TablePredictor {
            front: vec![1.0; CANDIDATES],
            speed_mps: vec![27.78; CANDIDATES],
            rear: vec![],
            calls: 0,
        };
        assert!(f.act(&obs(20.0, None, 0.0), &mut no_rear).is_err());
    }

    #[test]
    fn empty_goal_set_brakes_fully() {
        let mut p = TablePredictor {
            front: vec![0.0; CANDIDATES],
            speed_mps: vec![27.78; CANDIDATES],
            rear: vec![],
            calls: 0,
        };
        let mut f = FuzzyController::new(FuzzyParams::pedal());
        let cmd = f.act(&obs(20.0, Some((5.0, 10.0)), 0.0), &mut p).unwrap();
        assert_eq!(cmd, Command::Pedal(-1.0));
    }

    #[test]
    fn cruises_up_towards_target_on_an_empty_road() {
        // No lead (gap huge): the speed set should pull toward throttle.
        let space = FuzzyParams::pedal().space;
        let mut p = AnalyticPredictor::new(1e6, 15.0, 15.0, space);
        let mut f = FuzzyController::new(FuzzyParams::pedal());
        let cmd = f.act(&obs(15.0, None, 0.0), &mut p).unwrap();
        match cmd {
            Command::Pedal(a) => assert!(a > 0.05, "{a}"),
            other => panic!("{other:?}"),
        }
    }
}
