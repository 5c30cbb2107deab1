//! The rear-aware mode's candidate evaluator on the shipped front and rear models' weights
//! (`gvf_core::mlp` forward passes, one batch per model), as the daemon's stage builds it: this
//! tick's feature rows with each candidate in the action column, and the mode's parameters
//! for them. Shared by the allocation test and the mode's benchmark.

use gvf_core::control::rear_aware::MAX_CANDIDATES;
use gvf_core::control::{AlertLevel, CandidateError, CandidateEvaluator, RearAwareParams};
use gvf_core::cumulant::NUM_HORIZONS;
use gvf_core::features::{Features, NF, NR};
use gvf_core::mlp::{layers_from_onnx, Mlp};
use gvf_core::rss::RssParams;
use gvf_core::{FRONT_SCHEMA, REAR_SCHEMA};

/// The mode's parameters both users run it with: 21 candidates over 3 m/s.
pub fn params() -> RearAwareParams {
    RearAwareParams {
        candidates: 21,
        span_mps: 3.0,
        rear_tie: 0.02,
        trigger: AlertLevel::Danger,
        front_threshold: 0.5,
        d_min_m: 4.0,
        rss: RssParams {
            response_time_s: 0.5,
            min_brake_mps2: 6.0,
            ..RssParams::default()
        },
        v_target_mps: 30.0,
    }
}

/// Both networks, the tick's features and preallocated rows.
pub struct MlpCandidates {
    pub front: Mlp,
    pub rear: Mlp,
    pub features: Features,
    front_rows: Vec<f32>,
    rear_rows: Vec<f32>,
    out: Vec<f32>,
}

impl MlpCandidates {
    /// The shipped `models/front_safety.onnx` and `models/rear_safety.onnx`.
    pub fn shipped() -> Self {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
        let load = |name: &str| {
            let bytes = std::fs::read(dir.join(name)).expect("the shipped models");
            Mlp::new(layers_from_onnx(&bytes).expect("exporter's graph")).expect("valid layers")
        };
        Self {
            front: load("front_safety.onnx"),
            rear: load("rear_safety.onnx"),
            features: Features::default(),
            front_rows: vec![0.0; MAX_CANDIDATES * NF],
            rear_rows: vec![0.0; MAX_CANDIDATES * NR],
            out: vec![0.0; MAX_CANDIDATES * NUM_HORIZONS],
        }
    }
}

impl CandidateEvaluator for MlpCandidates {
    fn evaluate(
        &mut self,
        candidates_mps: &[f64],
        front: &mut [f32],
        rear: &mut [f32],
    ) -> Result<(), CandidateError> {
        let n = candidates_mps.len();
        FRONT_SCHEMA.action_rows(&self.features.front, candidates_mps, &mut self.front_rows);
        REAR_SCHEMA.action_rows(&self.features.rear, candidates_mps, &mut self.rear_rows);
        self.front.forward(&self.front_rows, n, &mut self.out);
        for (k, f) in front.iter_mut().enumerate().take(n) {
            *f = self.out[k * NUM_HORIZONS + 2];
        }
        self.rear.forward(&self.rear_rows, n, &mut self.out);
        for (k, r) in rear.iter_mut().enumerate().take(n) {
            *r = self.out[k * NUM_HORIZONS + 2];
        }
        Ok(())
    }
}
