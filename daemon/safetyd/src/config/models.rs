//! `[models]`: the model cards, the ONNX Runtime library and the inference engine.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::Invalid;
use crate::model::InferenceEngine;

/// `[models]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelsConfig {
    /// Front-safety model card (the card names its ONNX file).
    pub front_card: PathBuf,
    /// Rear-safety model card.
    pub rear_card: PathBuf,
    /// Speed model card; empty = not used (speed_prediction_mps reported as -1).
    pub speed_card: PathBuf,
    /// ONNX Runtime shared library; empty = `ORT_DYLIB_PATH`, then `.venv`, then the system.
    pub onnxruntime_library: PathBuf,
    /// What runs the networks each tick: `native` (the default: the file's weights in plain
    /// Rust, checked against its ONNX Runtime session at start-up; no heap allocation per
    /// tick), or `onnxruntime` (a session per model).
    pub engine: InferenceEngine,
}

impl Default for ModelsConfig {
    fn default() -> Self {
        Self {
            front_card: "models/front_safety.card.json".into(),
            rear_card: "models/rear_safety.card.json".into(),
            speed_card: "models/speed.card.json".into(),
            onnxruntime_library: PathBuf::new(),
            engine: InferenceEngine::default(),
        }
    }
}

impl ModelsConfig {
    /// The front and rear cards are required; errors name the field.
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        if self.front_card.as_os_str().is_empty() {
            return Invalid::field("models.front_card", "must name a model card");
        }
        if self.rear_card.as_os_str().is_empty() {
            return Invalid::field("models.rear_card", "must name a model card");
        }
        Ok(())
    }
}
