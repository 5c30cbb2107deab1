//! The controller's rear-aware mode in the tick ([`RearAwareStage`]): `gvf_core`'s
//! [`RearAware`] with the daemon's front and rear models as its candidate evaluator, one batched
//! call per model on the tick's feature rows with each candidate in the action column, into
//! buffers sized at start-up.

use gvf_core::control::rear_aware::MAX_CANDIDATES;
use gvf_core::control::{
    CandidateError, CandidateEvaluator, ParamError, RearAware, RearAwareInput, RearAwareOutput,
    RearAwareParams,
};
use gvf_core::cumulant::NUM_HORIZONS;
use gvf_core::features::{NF, NR};
use gvf_core::{Features, FRONT_SCHEMA, REAR_SCHEMA};

use crate::model::GvfModel;

/// The mode and its candidate rows.
#[derive(Debug)]
pub struct RearAwareStage {
    mode: RearAware,
    rows: Rows,
}

/// Preallocated candidate rows and outputs.
#[derive(Debug)]
struct Rows {
    front_rows: [f32; MAX_CANDIDATES * NF],
    rear_rows: [f32; MAX_CANDIDATES * NR],
    out: [f32; MAX_CANDIDATES * NUM_HORIZONS],
}

/// The evaluator for one tick: the models, this tick's features and the horizons.
struct Evaluator<'a> {
    front: &'a mut GvfModel,
    rear: &'a mut GvfModel,
    features: &'a Features,
    front_h: usize,
    rear_h: usize,
    rows: &'a mut Rows,
}

impl CandidateEvaluator for Evaluator<'_> {
    fn evaluate(
        &mut self,
        candidates_mps: &[f64],
        front: &mut [f32],
        rear: &mut [f32],
    ) -> Result<(), CandidateError> {
        let n = candidates_mps.len().min(MAX_CANDIDATES);
        let r = &mut *self.rows;
        let c = &candidates_mps[..n];
        FRONT_SCHEMA.action_rows(&self.features.front, c, &mut r.front_rows);
        REAR_SCHEMA.action_rows(&self.features.rear, c, &mut r.rear_rows);
        for (model, rows, h, dst) in [
            (
                &mut *self.front,
                &r.front_rows[..],
                self.front_h,
                &mut *front,
            ),
            (&mut *self.rear, &r.rear_rows[..], self.rear_h, &mut *rear),
        ] {
            model
                .predict_batch(rows, n, &mut r.out)
                .map_err(|_| CandidateError)?;
            for (k, d) in dst[..n].iter_mut().enumerate() {
                *d = r.out[k * NUM_HORIZONS + h];
            }
        }
        Ok(())
    }
}

impl RearAwareStage {
    /// The stage for validated parameters.
    pub fn new(params: RearAwareParams) -> Result<Self, ParamError> {
        Ok(Self {
            mode: RearAware::new(params)?,
            rows: Rows {
                front_rows: [0.0; MAX_CANDIDATES * NF],
                rear_rows: [0.0; MAX_CANDIDATES * NR],
                out: [0.0; MAX_CANDIDATES * NUM_HORIZONS],
            },
        })
    }

    /// One tick of the mode on the rule's command (`input`), asking `front` and `rear` about the
    /// candidates on `features` at the controller's (`front_h`) and the alert's (`rear_h`)
    /// horizons.
    #[allow(clippy::too_many_arguments)]
    pub fn process(
        &mut self,
        input: &RearAwareInput,
        front: &mut GvfModel,
        rear: &mut GvfModel,
        features: &Features,
        front_h: usize,
        rear_h: usize,
        out: &mut RearAwareOutput,
    ) {
        let mut evaluator = Evaluator {
            front,
            rear,
            features,
            front_h,
            rear_h,
            rows: &mut self.rows,
        };
        self.mode.process(input, &mut evaluator, out);
    }
}
