//! The daemon's top-level error and its exit-code contract: 2 when the run could not start
//! (arguments, config, ONNX Runtime, models, bus set-up, input and output files), 3 for an I/O
//! failure during or after the run (an input log that cannot be read on, an output that cannot
//! be written), 1 for any other failure while running.

use std::path::PathBuf;

use crate::bus::BusError;
use crate::config::ConfigError;
use crate::model::ModelError;
use crate::model::OrtLibError;

/// Exit code of a run that could not start.
pub const EXIT_NOT_STARTED: i32 = 2;
/// Exit code of an I/O failure during or after a run.
pub const EXIT_IO: i32 = 3;
/// Exit code of any other failure while running.
pub const EXIT_RUN_FAILED: i32 = 1;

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
    /// A command-line argument the run cannot start with.
    #[error("{arg}: {reason}")]
    Argument {
        /// The argument, e.g. `--speed`.
        arg: &'static str,
        /// Why.
        reason: String,
    },
    /// The process could not be set up (signal handler, threads) before the first tick.
    #[error("{what}")]
    Setup {
        /// What could not be set up.
        what: String,
    },
    /// An input file that cannot be opened before the run.
    #[error("{}: cannot open the input", path.display())]
    OpenInput {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// An input log the daemon cannot replay (empty, foreign, no input channel).
    #[error("{}: {what}", path.display())]
    UnusableInput {
        /// The file.
        path: PathBuf,
        /// What was found in it.
        what: String,
    },
    /// An output file that cannot be created before the run.
    #[error("{}: cannot create the output", path.display())]
    CreateOutput {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// An input log that could not be read on during the run.
    #[error("{}: cannot read the input", path.display())]
    ReadInput {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// An output that could not be written during or after the run.
    #[error("{}: cannot write the output", path.display())]
    WriteOutput {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Any other failure while running.
    #[error("{0}")]
    Runtime(String),
}

impl DaemonError {
    /// Process exit code ([`EXIT_NOT_STARTED`], [`EXIT_IO`] or [`EXIT_RUN_FAILED`]).
    pub fn exit_code(&self) -> i32 {
        match self {
            DaemonError::ReadInput { .. } | DaemonError::WriteOutput { .. } => EXIT_IO,
            DaemonError::Runtime(_) => EXIT_RUN_FAILED,
            _ => EXIT_NOT_STARTED,
        }
    }

    /// The message with its chain of causes, `outer: cause: cause`.
    pub fn report(&self) -> String {
        let mut text = self.to_string();
        let mut source = std::error::Error::source(self);
        while let Some(cause) = source {
            let s = cause.to_string();
            // A transparent wrapper repeats its inner error's text: say each cause once.
            if !text.ends_with(&s) {
                text.push_str(": ");
                text.push_str(&s);
            }
            source = cause.source();
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_follow_the_contract() {
        let io = || std::io::Error::other("disk full");
        let path = PathBuf::from("out.lcmlog");
        let cases = [
            (
                DaemonError::CreateOutput {
                    path: path.clone(),
                    source: io(),
                },
                EXIT_NOT_STARTED,
            ),
            (
                DaemonError::Argument {
                    arg: "--speed",
                    reason: "0 must be a positive number".into(),
                },
                EXIT_NOT_STARTED,
            ),
            (
                DaemonError::WriteOutput {
                    path: path.clone(),
                    source: io(),
                },
                EXIT_IO,
            ),
            (
                DaemonError::ReadInput {
                    path: path.clone(),
                    source: io(),
                },
                EXIT_IO,
            ),
            (DaemonError::Runtime("x".into()), EXIT_RUN_FAILED),
        ];
        for (e, code) in cases {
            assert_eq!(e.exit_code(), code, "{e}");
        }
    }

    #[test]
    fn the_report_names_every_cause_once() {
        let e = DaemonError::WriteOutput {
            path: PathBuf::from("/x/out.lcmlog"),
            source: std::io::Error::other("disk full"),
        };
        assert_eq!(
            e.report(),
            "/x/out.lcmlog: cannot write the output: disk full"
        );
    }
}
