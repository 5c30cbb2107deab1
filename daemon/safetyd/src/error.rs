//! The daemon's top-level error and its exit codes: 2 for anything that stops the daemon
//! before its first tick (config, ONNX Runtime library, models, bus set-up, input files),
//! 1 for a failure while running.

use crate::bus::BusError;
use crate::config::ConfigError;
use crate::model::ModelError;
use crate::ort_lib::OrtLibError;

/// Everything that can stop the daemon.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// No usable ONNX Runtime library.
    #[error(transparent)]
    OrtLib(#[from] OrtLibError),
    /// A model or its card is missing, corrupt or does not match.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Controller, alert or supervisor parameters out of range.
    #[error(transparent)]
    Params(#[from] gvf_core::control::ParamError),
    /// LCM could not be set up.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// A bus URL the security policy refuses.
    #[error("LCM URL {url:?}: {reason}")]
    BusPolicy {
        /// The URL.
        url: String,
        /// Why it is refused.
        reason: String,
    },
    /// An input or output file problem before the first tick.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// A failure while running.
    #[error("{0}")]
    Runtime(String),
}

impl DaemonError {
    /// Process exit code.
    pub fn exit_code(&self) -> i32 {
        match self {
            DaemonError::Runtime(_) => 1,
            _ => 2,
        }
    }
}
