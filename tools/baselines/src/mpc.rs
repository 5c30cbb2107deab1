//! MPC baseline with a learned next-state model: exhaustive search of
//! every action sequence of depth [`MpcParams::depth`] over a discrete action
//! set (5 actions, depth 5: 5⁵ = 3125 sequences, 3905 model calls with
//! shared prefixes), receding horizon (apply the first action, re-plan next
//! tick). Counts its predictions so the experiments can set them against
//! the fuzzy controller's 21.
//!
//! Stage cost per model step, summed over the sequence:
//! `w_zone·(max(0, h_f − gap)/h_f)² + w_speed·((v_set − v)/v_set)² +
//! w_action·u_n² + w_change·(Δu_n)²` plus `w_collision` if gap ≤ 0, with
//! h_f = d_min + τ·v the front safety zone and u_n the action normalised by
//! the action space's span.

use super::controller::{
    check_finite, ActionSpace, Command, ControlError, ControlOutput, Controller, Observation,
    StepCost,
};
use super::next_state_model::{LinearNextStateModel, ModelState};
use super::predictor::Predictor;

/// MPC parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcParams {
    /// Search depth (model steps).
    pub depth: usize,
    /// Discrete actions: absolute pedal values, or offsets in m/s from the
    /// current speed for a target-speed action space.
    pub actions: Vec<f64>,
    /// Units and bounds of the action.
    pub space: ActionSpace,
    /// Time gap τ of the front safety zone h_f = d_min + τ·v, s.
    pub time_gap_s: f64,
    /// Stand-still distance d_min of the front safety zone, m.
    pub d_min_m: f64,
    /// Weight of the squared front-zone intrusion `(max(0, h_f − gap)/h_f)²`.
    pub w_zone: f64,
    /// Cost added for each model step with gap ≤ 0.
    pub w_collision: f64,
    /// Weight of the squared relative speed error `((v_set − v)/v_set)²`.
    pub w_speed: f64,
    /// Weight of the squared normalised action `u_n²`.
    pub w_action: f64,
    /// Weight of the squared change of the normalised action `(Δu_n)²`.
    pub w_change: f64,
    /// Range assumed when no lead is tracked, m.
    pub free_gap_m: f64,
}

impl MpcParams {
    /// Pedal actions {-1, -0.5, 0, 0.5, 1}, depth 5.
    pub fn pedal() -> Self {
        Self {
            depth: 5,
            actions: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            space: ActionSpace::Pedal {
                min: -1.0,
                max: 1.0,
            },
            time_gap_s: 3.0,
            d_min_m: 4.0,
            w_zone: 50.0,
            w_collision: 1e6,
            w_speed: 1.0,
            w_action: 0.05,
            w_change: 0.05,
            free_gap_m: 1e4,
        }
    }

    /// Target-speed actions: offsets {−6, −3, 0, +1, +2} m/s from the
    /// current speed (through a 0.6 s speed lag: ≈ full braking, −5, 0,
    /// +1.7, +3.3 m/s² demanded), clamped to [0, max_mps]; depth 5.
    pub fn target_speed(max_mps: f64) -> Self {
        Self {
            actions: vec![-6.0, -3.0, 0.0, 1.0, 2.0],
            space: ActionSpace::TargetSpeed { max_mps },
            ..Self::pedal()
        }
    }
}

/// The MPC controller.
#[derive(Debug, Clone)]
pub struct MpcController {
    params: MpcParams,
    model: LinearNextStateModel,
    cost: StepCost,
    /// Best sequence found by the last step.
    best: Vec<f64>,
}

impl MpcController {
    /// An MPC over `model` with `params`.
    pub fn new(params: MpcParams, model: LinearNextStateModel) -> Self {
        Self {
            params,
            model,
            cost: StepCost::default(),
            best: Vec::new(),
        }
    }

    /// The learned model in use.
    pub fn model(&self) -> &LinearNextStateModel {
        &self.model
    }

    /// Best action sequence of the last step.
    pub fn best_sequence(&self) -> &[f64] {
        &self.best
    }

    /// Model calls a full search makes: Σ_{k=1..d} |A|^k.
    pub fn calls_per_search(&self) -> usize {
        let n = self.params.actions.len();
        (1..=self.params.depth).map(|k| n.pow(k as u32)).sum()
    }

    fn stage_cost(&self, s: &ModelState, u: f64, u_prev: f64, v_set: f64) -> f64 {
        let p = &self.params;
        let h = p.d_min_m + p.time_gap_s * s.ego_speed_mps;
        let intrusion = ((h - s.gap_m) / h).max(0.0);
        let span = (p.space.max() - p.space.min()).max(1e-9);
        let (un, dn) = match p.space {
            ActionSpace::Pedal { .. } => (u / span, (u - u_prev) / span),
            ActionSpace::TargetSpeed { .. } => ((u - s.ego_speed_mps) / span, (u - u_prev) / span),
        };
        let ev = (v_set - s.ego_speed_mps) / v_set.max(1.0);
        let mut c = p.w_zone * intrusion * intrusion
            + p.w_speed * ev * ev
            + p.w_action * un * un
            + p.w_change * dn * dn;
        if s.gap_m <= 0.0 {
            c += p.w_collision;
        }
        c
    }

    /// Depth-first exhaustive search; returns (best cost, best sequence).
    fn search(
        &mut self,
        s: &ModelState,
        u_prev: f64,
        v_set: f64,
        depth: usize,
        seq: &mut Vec<f64>,
    ) -> (f64, Vec<f64>) {
        if depth == 0 {
            return (0.0, seq.clone());
        }
        let mut best = (f64::INFINITY, Vec::new());
        for i in 0..self.params.actions.len() {
            let u = self.resolve(self.params.actions[i], s.ego_speed_mps);
            let next = self.model.predict(s, u);
            self.cost.predictions += 1;
            self.cost.model_rows += 1;
            let c = self.stage_cost(&next, u, u_prev, v_set);
            seq.push(u);
            let (rest, full) = self.search(&next, u, v_set, depth - 1, seq);
            seq.pop();
            if c + rest < best.0 {
                best = (c + rest, full);
            }
        }
        best
    }

    fn resolve(&self, a: f64, v: f64) -> f64 {
        match self.params.space {
            ActionSpace::Pedal { .. } => self.params.space.clamp(a),
            ActionSpace::TargetSpeed { .. } => self.params.space.clamp(v + a),
        }
    }
}

impl Controller for MpcController {
    fn name(&self) -> &'static str {
        "mpc"
    }

    fn reset(&mut self) {
        self.cost = StepCost::default();
        self.best.clear();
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

impl MpcController {
    /// This tick's command (the [`Controller::process`] body).
    pub fn act(
        &mut self,
        obs: &Observation,
        _predictor: &mut dyn Predictor,
    ) -> Result<Command, ControlError> {
        check_finite(obs)?;
        self.cost = StepCost::default();
        let (gap, lead) = match obs.front {
            Some(f) => (f.gap_m, (obs.ego_speed_mps + f.range_rate_mps).max(0.0)),
            None => (self.params.free_gap_m, obs.ego_speed_mps),
        };
        let s = ModelState {
            gap_m: gap,
            ego_speed_mps: obs.ego_speed_mps,
            ego_accel_mps2: obs.ego_accel_mps2,
            lead_speed_mps: lead,
        };
        let mut seq = Vec::with_capacity(self.params.depth);
        let (_, best) = self.search(
            &s,
            obs.prev_action,
            obs.set_speed_mps,
            self.params.depth,
            &mut seq,
        );
        self.cost.inference_calls = self.cost.predictions;
        let a = best.first().copied().unwrap_or(self.params.space.min());
        self.best = best;
        Ok(self.params.space.command(a))
    }

    /// Prediction cost of the last [`Self::act`].
    pub fn cost_last_step(&self) -> StepCost {
        self.cost
    }
    /// Label of the branch or mode taken by the last step.
    pub fn mode_label(&self) -> &'static str {
        "search"
    }
}

#[cfg(test)]
mod tests {
    use super::super::next_state_model::{Transition, FEATURES};
    use super::super::predictor::NoPredictor;
    use super::super::test_support::obs;
    use super::*;
    use nalgebra::SMatrix;

    /// Exact model of a plant with accel = 3u (throttle) / 8u (brake) held
    /// for 0.5 s (accel state ignored).
    fn pedal_model() -> LinearNextStateModel {
        let mut w = SMatrix::<f64, 2, FEATURES>::zeros();
        w[(0, 0)] = 1.0;
        w[(0, 2)] = 3.0 * 0.5;
        w[(0, 3)] = 8.0 * 0.5;
        w[(1, 2)] = 3.0;
        w[(1, 3)] = 8.0;
        LinearNextStateModel {
            w,
            step_s: 0.5,
            rms_residual: [0.0; 2],
        }
    }

    #[test]
    fn counts_every_node_of_the_depth_5_tree() {
        let mut m = MpcController::new(MpcParams::pedal(), pedal_model());
        assert_eq!(m.calls_per_search(), 5 + 25 + 125 + 625 + 3125);
        m.act(&obs(20.0, Some((60.0, 0.0)), 0.0), &mut NoPredictor)
            .unwrap();
        assert_eq!(m.cost_last_step().predictions, 3905);
        assert_eq!(m.best_sequence().len(), 5);
    }

    #[test]
    fn brakes_hard_toward_a_close_stopped_car_and_accelerates_on_free_road() {
        let mut m = MpcController::new(MpcParams::pedal(), pedal_model());
        let cmd = m
            .act(&obs(20.0, Some((30.0, 20.0)), 0.0), &mut NoPredictor)
            .unwrap();
        assert_eq!(cmd, Command::Pedal(-1.0));
        let cmd = m.act(&obs(10.0, None, 0.0), &mut NoPredictor).unwrap();
        match cmd {
            Command::Pedal(a) => assert!(a > 0.0, "{a}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn learned_model_from_transitions_drives_the_search() {
        // Fit on plant data, then the MPC must agree with the exact model.
        let exact = pedal_model();
        let mut data = Vec::new();
        for i in 0..100 {
            let v = 10.0 + (i % 20) as f64;
            let u = ((i * 7) % 21) as f64 / 10.0 - 1.0;
            let (nv, na) = exact.predict_ego(v, 0.0, u);
            data.push(Transition {
                speed_mps: v,
                accel_mps2: 0.0,
                action: u,
                next_speed_mps: nv,
                next_accel_mps2: na,
            });
        }
        let fitted = LinearNextStateModel::fit(&data, 0.5).unwrap();
        let mut a = MpcController::new(MpcParams::pedal(), exact);
        let mut b = MpcController::new(MpcParams::pedal(), fitted);
        let o = obs(25.0, Some((70.0, 10.0)), 0.0);
        assert_eq!(
            a.act(&o, &mut NoPredictor).unwrap(),
            b.act(&o, &mut NoPredictor).unwrap()
        );
    }
}
