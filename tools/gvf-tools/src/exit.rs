//! The tools' exit codes, the daemon's contract: 2 when a command could not start (a bad
//! argument, an input that is missing or unreadable, a config, model or library the daemon's
//! set-up refuses), 3 for an I/O failure during or after the run, 1 for any other failure.

use gvf_safetyd::DaemonError;

/// A command-line argument or input the command cannot start with (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Usage(pub String);

/// Return early with a [`Usage`] error (exit code 2), formatted like `format!`.
macro_rules! usage {
    ($($arg:tt)*) => {
        return Err($crate::exit::Usage(format!($($arg)*)).into())
    };
}
pub(crate) use usage;

/// The exit code of a failed command: the first cause in the chain that says which it is.
/// An I/O error that means "cannot open" (missing, not permitted, a directory) is a start-up
/// failure; any other I/O error happened while reading or writing, during or after the run.
pub fn exit_code(err: &anyhow::Error) -> i32 {
    use std::io::ErrorKind;
    for cause in err.chain() {
        if cause.is::<Usage>() {
            return 2;
        }
        if let Some(e) = cause.downcast_ref::<DaemonError>() {
            return e.exit_code();
        }
        if cause.is::<gvf_safetyd::config::ConfigError>() || cause.is::<clap::Error>() {
            return 2;
        }
        if let Some(e) = cause.downcast_ref::<std::io::Error>() {
            return match e.kind() {
                ErrorKind::NotFound | ErrorKind::PermissionDenied | ErrorKind::IsADirectory => 2,
                _ => 3,
            };
        }
    }
    1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn usage_error() -> anyhow::Result<()> {
        usage!("--duration must be positive, got {}", -1)
    }

    #[test]
    fn each_cause_maps_to_its_code() {
        let e = usage_error().unwrap_err();
        assert_eq!(e.to_string(), "--duration must be positive, got -1");
        assert_eq!(exit_code(&e), 2);
        let missing = anyhow::Error::from(std::io::Error::from(std::io::ErrorKind::NotFound))
            .context("reading in.lcmlog");
        assert_eq!(exit_code(&missing), 2);
        let full = anyhow::Error::from(std::io::Error::other("disk full")).context("writing");
        assert_eq!(exit_code(&full), 3);
        let daemon = anyhow::Error::from(DaemonError::Runtime("x".into()));
        assert_eq!(exit_code(&daemon), 1);
        assert_eq!(
            exit_code(&anyhow::anyhow!("a demo scenario ended in a collision")),
            1
        );
    }
}
