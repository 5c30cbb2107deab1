//! Unit-test helpers: an analytic predictor that rolls a point-mass world
//! forward under "keep doing this action" and returns the (1-γ)-scaled
//! discounted returns of the paper's cumulants, plus observation builders.

use super::controller::{ActionSpace, FrontTrack, Observation};
use super::predictor::{Head, PredictError, Predictor, HORIZONS};

/// Discount factors of the shipped models.
pub const GAMMAS: [f64; HORIZONS] = [0.95, 0.975, 0.983];

/// Point-mass world: ego behind a lead moving at constant speed.
#[derive(Debug, Clone)]
pub struct AnalyticPredictor {
    pub gap_m: f64,
    pub ego_speed_mps: f64,
    pub lead_speed_mps: f64,
    pub space: ActionSpace,
    /// Number of `predict` calls and rows served.
    pub calls: usize,
    pub rows: usize,
}

impl AnalyticPredictor {
    pub fn new(gap_m: f64, ego_speed_mps: f64, lead_speed_mps: f64, space: ActionSpace) -> Self {
        Self {
            gap_m,
            ego_speed_mps,
            lead_speed_mps,
            space,
            calls: 0,
            rows: 0,
        }
    }

    /// Ego acceleration produced by holding action `a` at speed `v`.
    fn accel(&self, a: f64, v: f64) -> f64 {
        match self.space {
            ActionSpace::Pedal { .. } => {
                if a >= 0.0 {
                    3.0 * a
                } else {
                    8.0 * a
                }
            }
            ActionSpace::TargetSpeed { .. } => ((a - v) / 1.0).clamp(-8.0, 3.0),
        }
    }

    fn returns(&self, head: Head, a: f64) -> [f64; HORIZONS] {
        let dt = 0.05;
        let (mut gap, mut v) = (self.gap_m, self.ego_speed_mps);
        let mut acc = [0.0; HORIZONS];
        let mut disc = [1.0; HORIZONS];
        for _ in 0..1200 {
            let acc_mps2 = self.accel(a, v);
            v = (v + acc_mps2 * dt).max(0.0);
            gap += (self.lead_speed_mps - v) * dt;
            let c = match head {
                Head::Front | Head::Rear => f64::from(u8::from(gap > 4.0 + 3.0 * v)),
                Head::Speed => v,
            };
            for h in 0..HORIZONS {
                acc[h] += (1.0 - GAMMAS[h]) * disc[h] * c;
                disc[h] *= GAMMAS[h];
            }
        }
        acc
    }
}

impl Predictor for AnalyticPredictor {
    fn predict(
        &mut self,
        head: Head,
        actions: &[f64],
        out: &mut [[f64; HORIZONS]],
    ) -> Result<(), PredictError> {
        assert_eq!(actions.len(), out.len());
        self.calls += 1;
        self.rows += actions.len();
        for (o, &a) in out.iter_mut().zip(actions) {
            *o = self.returns(head, a);
        }
        Ok(())
    }
}

/// A predictor returning fixed values per action index (for hand checks).
#[derive(Debug, Clone)]
pub struct TablePredictor {
    pub front: Vec<f64>,
    pub speed_mps: Vec<f64>,
    /// Empty: no rear model.
    pub rear: Vec<f64>,
    pub calls: usize,
}

impl Predictor for TablePredictor {
    fn predict(
        &mut self,
        head: Head,
        actions: &[f64],
        out: &mut [[f64; HORIZONS]],
    ) -> Result<(), PredictError> {
        self.calls += 1;
        let table = match head {
            Head::Front => &self.front,
            Head::Speed => &self.speed_mps,
            Head::Rear if self.rear.is_empty() => return Err(PredictError::NoModel(head)),
            Head::Rear => &self.rear,
        };
        assert_eq!(table.len(), actions.len());
        for (o, &v) in out.iter_mut().zip(table) {
            *o = [v; HORIZONS];
        }
        Ok(())
    }
}

/// An observation at speed `v` with an optional lead at `gap`, closing at
/// `closing` m/s.
pub fn obs(v: f64, front: Option<(f64, f64)>, prev_action: f64) -> Observation {
    Observation {
        ego_speed_mps: v,
        ego_accel_mps2: 0.0,
        front: front.map(|(gap_m, closing)| FrontTrack {
            gap_m,
            range_rate_mps: -closing,
        }),
        rear: None,
        front_clear: front.is_none(),
        prev_action,
        set_speed_mps: 27.78,
        dt_s: 0.05,
    }
}
