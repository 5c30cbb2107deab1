//! The GVF query interface the predictive controllers use.
//!
//! A [`Predictor`] answers "what will front safety / speed be if I take
//! action `a` now and keep doing what I'm doing?" for the state it was last
//! given by its owner (the experiment runner builds the feature row of the
//! current tick and overwrites the schema's action column with each
//! candidate). One call to [`Predictor::predict`] is one batched inference
//! (`features` `[N, F]`, N = number of candidate actions).

/// Number of GVF horizons (γ = 0.95, 0.975, 0.983).
pub const HORIZONS: usize = 3;

/// Which GVF is queried.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Head {
    /// Front safety, predictions in [0, 1] (1 = safe).
    Front,
    /// Rear safety, predictions in [0, 1] (1 = safe).
    Rear,
    /// Ego speed, predictions in m/s (the implementor undoes the cumulant
    /// scaling recorded in the model card).
    Speed,
}

/// A failed or unusable prediction.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    /// The predictor has no model for this head.
    #[error("no model for head {0:?}")]
    NoModel(Head),
    /// The model returned NaN or Inf.
    #[error("non-finite prediction from head {0:?}")]
    NonFinite(Head),
    /// Inference failed inside the backend.
    #[error("inference backend: {0}")]
    Backend(String),
}

/// Batched action-conditioned GVF predictions for the current state.
pub trait Predictor {
    /// Fill `out[i]` with the predictions of `head` (one per horizon) for
    /// candidate `actions[i]` (action units of the model: pedal or m/s).
    /// `out.len() == actions.len()`. One call = one inference.
    fn predict(
        &mut self,
        head: Head,
        actions: &[f64],
        out: &mut [[f64; HORIZONS]],
    ) -> Result<(), PredictError>;
}

/// A predictor for controllers that never query one (ACC/CA, MPC); any
/// call is an error so a mis-wired experiment fails loudly.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoPredictor;

impl Predictor for NoPredictor {
    fn predict(
        &mut self,
        head: Head,
        _actions: &[f64],
        _out: &mut [[f64; HORIZONS]],
    ) -> Result<(), PredictError> {
        Err(PredictError::NoModel(head))
    }
}

/// Check every value in `out` is finite.
pub fn check_predictions(head: Head, out: &[[f64; HORIZONS]]) -> Result<(), PredictError> {
    if out.iter().flatten().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(PredictError::NonFinite(head))
    }
}
