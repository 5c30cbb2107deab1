//! ACC/CA baseline after Moon, Moon & Yi (2009): LQ state feedback on the
//! clearance error and relative speed through a first-order vehicle lag,
//! with collision-avoidance mode switching (see [`super::acc_ca_modes`]).
//!
//! Model (continuous, discretised by zero-order hold at the tick period):
//! ```text
//! x = [e_c, v_rel, a_s],  e_c = c − (d_min + τ·v_s),  v_rel = v_p − v_s
//! ė_c   = v_rel − τ·a_s
//! v̇_rel = a_p − a_s            (a_p: lead acceleration, a disturbance)
//! ȧ_s   = (u − a_s) / T_lag
//! ```
//! `u = −K x` with K from the DARE for the mode's (Q, R); the command is
//! `min(u, u_cruise)` so the set speed is never exceeded, clipped to the
//! mode's acceleration range; the dangerous mode brakes at a_max.

use nalgebra::{Matrix1, Matrix3, RowVector3, Vector3};

use super::acc_ca_modes::{danger, select_mode, AccCaMode, Danger, DangerParams, ModeThresholds};
use super::controller::{
    check_finite, Command, ControlError, ControlOutput, Controller, Observation, StepCost,
};
use super::dare::{discretize_zoh, solve_dare, DareError, DareSolution};
use super::predictor::Predictor;

/// LQ weights of one mode: Q = diag(q_gap, q_rel_speed, q_accel), R = r.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqWeights {
    /// Q weight on the squared clearance error e_c (m).
    pub q_gap: f64,
    /// Q weight on the squared relative speed v_rel (m/s).
    pub q_rel_speed: f64,
    /// Q weight on the squared ego acceleration a_s (m/s²).
    pub q_accel: f64,
    /// R weight on the squared acceleration command u (m/s²).
    pub r: f64,
}

/// Every ACC/CA parameter (docs/baselines.md says where each comes from).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccCaParams {
    /// Desired time gap τ of the clearance model, s (paper: 3 s).
    pub time_gap_s: f64,
    /// Stand-still distance d_min, m (paper: 4 m).
    pub d_min_m: f64,
    /// Vehicle lag T_lag from commanded to actual acceleration, s.
    pub vehicle_lag_s: f64,
    /// Controller period, s.
    pub dt_s: f64,
    /// Comfort weights (safe mode).
    pub safe: LqWeights,
    /// Safety weights (warning mode).
    pub warning: LqWeights,
    /// Danger measures.
    pub danger: DangerParams,
    /// Mode thresholds.
    pub thresholds: ModeThresholds,
    /// Maximum acceleration command, m/s².
    pub max_accel_mps2: f64,
    /// Maximum deceleration in safe mode (comfort limit), m/s² (positive).
    pub comfort_decel_mps2: f64,
    /// Cruise speed-loop gain, 1/s.
    pub cruise_gain_per_s: f64,
    /// Deceleration held at standstill behind a stopped lead, m/s².
    pub hold_decel_mps2: f64,
}

impl Default for AccCaParams {
    fn default() -> Self {
        Self {
            time_gap_s: 3.0,
            d_min_m: 4.0,
            vehicle_lag_s: 0.3,
            dt_s: 0.05,
            safe: LqWeights {
                q_gap: 0.01,
                q_rel_speed: 0.25,
                q_accel: 0.25,
                r: 0.25,
            },
            warning: LqWeights {
                q_gap: 0.1,
                q_rel_speed: 1.0,
                q_accel: 0.05,
                r: 0.04,
            },
            danger: DangerParams {
                system_delay_s: 0.5,
                max_decel_mps2: 8.0,
                warning_time_s: 1.0,
            },
            thresholds: ModeThresholds {
                x_warn: 1.0,
                x_danger: 0.0,
                ttc_inv_warn: 0.2,
                ttc_inv_danger: 0.5,
                exit_margin: 0.5,
            },
            max_accel_mps2: 1.5,
            comfort_decel_mps2: 3.0,
            cruise_gain_per_s: 0.4,
            hold_decel_mps2: 2.0,
        }
    }
}

/// Discrete model matrices of the LQ design.
pub fn model(p: &AccCaParams) -> (Matrix3<f64>, Vector3<f64>) {
    let tau = p.time_gap_s;
    let tl = p.vehicle_lag_s;
    #[rustfmt::skip]
    let a = Matrix3::new(
        0.0, 1.0, -tau,
        0.0, 0.0, -1.0,
        0.0, 0.0, -1.0 / tl,
    );
    let b = Vector3::new(0.0, 0.0, 1.0 / tl);
    discretize_zoh(&a, &b, p.dt_s)
}

/// Solve the DARE for one mode's weights.
pub fn lq_gain(p: &AccCaParams, w: &LqWeights) -> Result<DareSolution<3, 1>, DareError> {
    let (a, b) = model(p);
    let q = Matrix3::from_diagonal(&Vector3::new(w.q_gap, w.q_rel_speed, w.q_accel));
    let r = Matrix1::new(w.r);
    solve_dare(&a, &b, &q, &r, 1e-12, 200_000)
}

/// The ACC/CA controller.
#[derive(Debug, Clone)]
pub struct AccCa {
    params: AccCaParams,
    k_safe: RowVector3<f64>,
    k_warning: RowVector3<f64>,
    mode: AccCaMode,
    last_danger: Option<Danger>,
}

impl AccCa {
    /// Build the controller; solves both DAREs.
    pub fn new(params: AccCaParams) -> Result<Self, DareError> {
        let k_safe = lq_gain(&params, &params.safe)?.k;
        let k_warning = lq_gain(&params, &params.warning)?.k;
        Ok(Self {
            params,
            k_safe,
            k_warning,
            mode: AccCaMode::Safe,
            last_danger: None,
        })
    }

    /// Parameters in use.
    pub fn params(&self) -> &AccCaParams {
        &self.params
    }

    /// Gains (safe, warning).
    pub fn gains(&self) -> (RowVector3<f64>, RowVector3<f64>) {
        (self.k_safe, self.k_warning)
    }

    /// Mode of the last step.
    pub fn mode(&self) -> AccCaMode {
        self.mode
    }

    /// Danger measures of the last step (None without a lead).
    pub fn last_danger(&self) -> Option<Danger> {
        self.last_danger
    }

    /// The desired acceleration for this observation (pure function of the
    /// observation and the previous mode; updates the mode).
    pub fn accel_command(&mut self, obs: &Observation) -> f64 {
        let p = self.params;
        let v_s = obs.ego_speed_mps.max(0.0);
        let u_cruise = (p.cruise_gain_per_s * (obs.set_speed_mps - v_s))
            .clamp(-p.comfort_decel_mps2, p.max_accel_mps2);
        let Some(front) = obs.front else {
            self.mode = AccCaMode::Safe;
            self.last_danger = None;
            return u_cruise;
        };
        let c = front.gap_m;
        let v_rel = front.range_rate_mps;
        let v_p = v_s + v_rel;
        let d = danger(&p.danger, c, v_s, v_p);
        self.last_danger = Some(d);
        self.mode = select_mode(&p.thresholds, &d, self.mode);
        // Standstill behind a (nearly) stopped lead: hold the brake.
        if v_s < 0.3 && v_p < 0.5 && c < p.d_min_m + 2.0 {
            return -p.hold_decel_mps2;
        }
        let x = Vector3::new(
            c - (p.d_min_m + p.time_gap_s * v_s),
            v_rel,
            obs.ego_accel_mps2,
        );
        let (k, lo) = match self.mode {
            AccCaMode::Safe => (self.k_safe, -p.comfort_decel_mps2),
            AccCaMode::Warning => (self.k_warning, -p.danger.max_decel_mps2),
            AccCaMode::Dangerous => return -p.danger.max_decel_mps2,
        };
        let u_lq = -(k * x)[(0, 0)];
        u_lq.min(u_cruise).clamp(lo, p.max_accel_mps2)
    }
}

impl Controller for AccCa {
    fn name(&self) -> &'static str {
        "acc-ca"
    }

    fn reset(&mut self) {
        self.mode = AccCaMode::Safe;
        self.last_danger = None;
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

impl AccCa {
    /// This tick's command (the [`Controller::process`] body).
    pub fn act(
        &mut self,
        obs: &Observation,
        _predictor: &mut dyn Predictor,
    ) -> Result<Command, ControlError> {
        check_finite(obs)?;
        Ok(Command::AccelMps2(self.accel_command(obs)))
    }

    /// Prediction cost of the last [`Self::act`].
    pub fn cost_last_step(&self) -> StepCost {
        StepCost::default()
    }
    /// Label of the branch or mode taken by the last step.
    pub fn mode_label(&self) -> &'static str {
        match self.mode {
            AccCaMode::Safe => "safe",
            AccCaMode::Warning => "warning",
            AccCaMode::Dangerous => "dangerous",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::dare::dare_residual;
    use super::super::test_support::obs;
    use super::*;

    #[test]
    fn gains_solve_the_riccati_equation_for_both_modes() {
        let p = AccCaParams::default();
        let (a, b) = model(&p);
        for w in [p.safe, p.warning] {
            let sol = lq_gain(&p, &w).unwrap();
            let q = Matrix3::from_diagonal(&Vector3::new(w.q_gap, w.q_rel_speed, w.q_accel));
            assert!(dare_residual(&a, &b, &q, &Matrix1::new(w.r), &sol.p) < 1e-8);
            let eig = (a - b * sol.k).complex_eigenvalues();
            assert!(eig.iter().all(|l| l.norm() < 1.0), "unstable: {eig:?}");
            // Too far → accelerate (K_gap < 0); lead faster → accelerate.
            assert!(sol.k[(0, 0)] < 0.0 && sol.k[(0, 1)] < 0.0);
        }
    }

    #[test]
    fn warning_gains_are_stiffer_than_comfort_gains() {
        let c = AccCa::new(AccCaParams::default()).unwrap();
        let (ks, kw) = c.gains();
        assert!(kw[(0, 0)].abs() > ks[(0, 0)].abs());
        assert!(kw[(0, 1)].abs() > ks[(0, 1)].abs());
    }

    #[test]
    fn cruise_without_lead_and_full_brake_when_dangerous() {
        let mut c = AccCa::new(AccCaParams::default()).unwrap();
        // No lead, 5 m/s under set speed: cruise loop, clipped to 1.5.
        let u = c.accel_command(&obs(22.78, None, 0.0));
        assert!((u - 1.5).abs() < 1e-12);
        assert_eq!(c.mode(), AccCaMode::Safe);
        // 20 m/s toward a stopped car 15 m ahead: x < 0 → dangerous.
        let u = c.accel_command(&obs(20.0, Some((15.0, 20.0)), 0.0));
        assert_eq!(c.mode(), AccCaMode::Dangerous);
        assert_eq!(u, -8.0);
    }

    #[test]
    fn steady_following_at_the_desired_clearance_needs_no_accel() {
        let mut c = AccCa::new(AccCaParams::default()).unwrap();
        let v = 20.0;
        let u = c.accel_command(&obs(v, Some((4.0 + 3.0 * v, 0.0)), 0.0));
        assert_eq!(c.mode(), AccCaMode::Safe);
        assert!(u.abs() < 1e-9, "{u}");
    }

    #[test]
    fn closed_loop_converges_to_the_clearance_model() {
        // Point mass with first-order lag behind a lead at 20 m/s, starting
        // 30 m too far at 25 m/s; converge to c_des = 4 + 3·v within 1 m.
        let p = AccCaParams::default();
        let mut c = AccCa::new(p).unwrap();
        let (mut gap, mut v, mut a) = (94.0, 25.0, 0.0);
        for _ in 0..(120.0 / p.dt_s) as usize {
            let mut o = obs(v, Some((gap, v - 20.0)), 0.0);
            o.ego_accel_mps2 = a;
            o.set_speed_mps = 30.0;
            let u = c.accel_command(&o);
            a += (u - a) * p.dt_s / p.vehicle_lag_s;
            v += a * p.dt_s;
            gap += (20.0 - v) * p.dt_s;
            assert!(gap > 4.0);
        }
        assert!((gap - (4.0 + 3.0 * v)).abs() < 1.0, "gap {gap} v {v}");
        assert!((v - 20.0).abs() < 0.1);
    }

    #[test]
    fn emergency_stop_point_mass_without_collision() {
        let p = AccCaParams::default();
        let mut c = AccCa::new(p).unwrap();
        let (mut gap, mut v, mut a) = (150.0, 27.78, 0.0);
        let mut modes = std::collections::HashSet::new();
        for _ in 0..(40.0 / p.dt_s) as usize {
            let mut o = obs(v, Some((gap, v)), 0.0);
            o.ego_accel_mps2 = a;
            let u = c.accel_command(&o);
            modes.insert(c.mode());
            a += (u - a) * p.dt_s / p.vehicle_lag_s;
            v = (v + a * p.dt_s).max(0.0);
            gap -= v * p.dt_s;
            assert!(gap > 0.0, "collision");
        }
        assert!(v < 0.1);
        assert!(gap >= 2.0, "stopped {gap} m short");
        assert!(modes.contains(&AccCaMode::Warning));
    }
}
