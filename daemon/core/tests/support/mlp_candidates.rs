//! The rear-aware mode's candidate evaluator on the shipped front and rear models' weights
//! (`gvf_core::mlp` forward passes, one batch per model), as the daemon's stage builds it: this
//! tick's feature rows with each candidate in the action column. Shared by the allocation test
//! and the mode's benchmark.

use gvf_core::control::rear_aware::MAX_CANDIDATES;
use gvf_core::control::{CandidateError, CandidateEvaluator};
use gvf_core::cumulant::NUM_HORIZONS;
use gvf_core::features::{Features, NF, NR};
use gvf_core::mlp::{layers_from_onnx, Mlp};
use gvf_core::{FRONT_SCHEMA, REAR_SCHEMA};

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
        for (k, &c) in candidates_mps.iter().enumerate() {
            let row = &mut self.front_rows[k * NF..(k + 1) * NF];
            row.copy_from_slice(&self.features.front);
            row[FRONT_SCHEMA.action_index] = FRONT_SCHEMA.normalise_action(c as f32);
            let row = &mut self.rear_rows[k * NR..(k + 1) * NR];
            row.copy_from_slice(&self.features.rear);
            row[REAR_SCHEMA.action_index] = REAR_SCHEMA.normalise_action(c as f32);
        }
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
