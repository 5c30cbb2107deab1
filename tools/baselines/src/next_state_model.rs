//! The MPC baseline's learned next-state model: ego speed and acceleration
//! one model step (the action held for `step_s`) ahead, linear in a small
//! feature vector, fitted by least squares (nalgebra SVD) on simulator
//! transitions. The lead is extrapolated at constant speed (the model has
//! no knowledge of other drivers), and the gap follows by integration.
//!
//! Features φ = [v_s, a_s, u⁺, u⁻, u − v_s, 1] with u⁺ = max(u, 0),
//! u⁻ = min(u, 0): the pedal's throttle and brake halves get their own
//! gains; for a target-speed action `u − v_s` carries the speed error.

use nalgebra::{DMatrix, SMatrix};

/// Number of regression features.
pub const FEATURES: usize = 6;

/// The state the model propagates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelState {
    /// Clearance from the ego's front bumper to the lead's rear, m.
    pub gap_m: f64,
    /// Ego speed over ground, m/s.
    pub ego_speed_mps: f64,
    /// Ego longitudinal acceleration, m/s².
    pub ego_accel_mps2: f64,
    /// Lead speed over ground (held constant by the model), m/s.
    pub lead_speed_mps: f64,
}

/// One observed transition (ego only) for fitting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Ego speed at the start of the step, m/s.
    pub speed_mps: f64,
    /// Ego acceleration at the start of the step, m/s².
    pub accel_mps2: f64,
    /// Action held during the step.
    pub action: f64,
    /// Ego speed one model step later, m/s.
    pub next_speed_mps: f64,
    /// Ego acceleration one model step later, m/s².
    pub next_accel_mps2: f64,
}

/// Fit failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer transitions than features.
    #[error("need at least {FEATURES} transitions, got {0}")]
    TooFew(usize),
    /// The least-squares solve failed.
    #[error("least squares failed: {0}")]
    Solve(&'static str),
}

/// Linear next-state model `[v', a'] = W φ(v, a, u)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearNextStateModel {
    /// Weights, one row per output (speed, accel).
    pub w: SMatrix<f64, 2, FEATURES>,
    /// Time the action is held per model step, s.
    pub step_s: f64,
    /// RMS training residual of (speed, accel).
    pub rms_residual: [f64; 2],
}

fn features(v: f64, a: f64, u: f64) -> [f64; FEATURES] {
    [v, a, u.max(0.0), u.min(0.0), u - v, 1.0]
}

impl LinearNextStateModel {
    /// Least-squares fit on `data` (transitions of length `step_s`).
    pub fn fit(data: &[Transition], step_s: f64) -> Result<Self, FitError> {
        if data.len() < FEATURES {
            return Err(FitError::TooFew(data.len()));
        }
        let n = data.len();
        let x = DMatrix::from_fn(n, FEATURES, |i, j| {
            let t = &data[i];
            features(t.speed_mps, t.accel_mps2, t.action)[j]
        });
        let y = DMatrix::from_fn(n, 2, |i, j| {
            if j == 0 {
                data[i].next_speed_mps
            } else {
                data[i].next_accel_mps2
            }
        });
        let sol = x
            .clone()
            .svd(true, true)
            .solve(&y, 1e-9)
            .map_err(FitError::Solve)?;
        let w = SMatrix::<f64, 2, FEATURES>::from_fn(|i, j| sol[(j, i)]);
        let res = &x * &sol - &y;
        let rms = |j: usize| (res.column(j).norm_squared() / n as f64).sqrt();
        Ok(Self {
            w,
            step_s,
            rms_residual: [rms(0), rms(1)],
        })
    }

    /// Ego (speed, accel) one step ahead under action `u`.
    pub fn predict_ego(&self, v: f64, a: f64, u: f64) -> (f64, f64) {
        let phi = SMatrix::<f64, FEATURES, 1>::from(features(v, a, u));
        let out = self.w * phi;
        (out[0].max(0.0), out[1])
    }

    /// Full state one step ahead under action `u`.
    pub fn predict(&self, s: &ModelState, u: f64) -> ModelState {
        let (v1, a1) = self.predict_ego(s.ego_speed_mps, s.ego_accel_mps2, u);
        let ego_dist = 0.5 * (s.ego_speed_mps + v1) * self.step_s;
        ModelState {
            gap_m: s.gap_m + s.lead_speed_mps * self.step_s - ego_dist,
            ego_speed_mps: v1,
            ego_accel_mps2: a1,
            lead_speed_mps: s.lead_speed_mps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A known piecewise-linear plant the features can represent exactly.
    fn plant(v: f64, a: f64, u: f64) -> (f64, f64) {
        let acc = 0.3 * a + 2.0 * u.max(0.0) + 6.0 * u.min(0.0) - 0.01 * v;
        (v + 0.5 * acc, acc)
    }

    #[test]
    fn recovers_an_exactly_representable_plant() {
        let mut data = Vec::new();
        for i in 0..200 {
            let v = (i % 31) as f64;
            let a = ((i * 7) % 11) as f64 - 5.0;
            let u = ((i * 13) % 21) as f64 / 10.0 - 1.0;
            let (nv, na) = plant(v, a, u);
            data.push(Transition {
                speed_mps: v,
                accel_mps2: a,
                action: u,
                next_speed_mps: nv,
                next_accel_mps2: na,
            });
        }
        let m = LinearNextStateModel::fit(&data, 0.5).unwrap();
        assert!(m.rms_residual[0] < 1e-8 && m.rms_residual[1] < 1e-8);
        let (v, a) = m.predict_ego(12.0, 1.0, -0.4);
        let (wv, wa) = plant(12.0, 1.0, -0.4);
        assert!((v - wv).abs() < 1e-8 && (a - wa).abs() < 1e-8);
    }

    #[test]
    fn gap_integrates_relative_motion() {
        let mut w = SMatrix::<f64, 2, FEATURES>::zeros();
        w[(0, 0)] = 1.0; // speed held
        let m = LinearNextStateModel {
            w,
            step_s: 0.5,
            rms_residual: [0.0; 2],
        };
        let s = ModelState {
            gap_m: 50.0,
            ego_speed_mps: 20.0,
            ego_accel_mps2: 0.0,
            lead_speed_mps: 10.0,
        };
        let n = m.predict(&s, 0.0);
        assert!((n.gap_m - 45.0).abs() < 1e-12);
        assert!(LinearNextStateModel::fit(&[], 0.5).is_err());
    }
}
