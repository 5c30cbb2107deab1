//! Start-up shared by all modes, everything that can fail before the first tick (exit code 2):
//! load and validate the config, find and load ONNX Runtime, load and verify the models.

use std::path::Path;

use crate::config::{self, Config};
use crate::error::DaemonError;
use crate::model::init_onnxruntime;
use crate::stages::Models;

/// The config and the verified models.
#[derive(Debug)]
pub struct Prepared {
    /// The loaded, validated config (paths resolved).
    pub config: Config,
    /// The models.
    pub models: Models,
}

/// Load the config (`None` = built-in defaults), ONNX Runtime and the models.
pub fn prepare(config_path: Option<&Path>) -> Result<Prepared, DaemonError> {
    let config = config::load(config_path)?;
    let lib = Some(config.models.onnxruntime_library.as_path());
    let (env, lib) = init_onnxruntime(lib)?;
    tracing::info!(library = %lib.path.display(), source = ?lib.source, "ONNX Runtime loaded");
    let models = Models::load(&env, &config)?;
    tracing::info!(
        front = %models.front.onnx_path().display(),
        rear = %models.rear.onnx_path().display(),
        speed = ?models.speed.as_ref().map(|m| m.onnx_path().display().to_string()),
        "models verified"
    );
    Ok(Prepared { config, models })
}
