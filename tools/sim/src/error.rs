//! Errors of the simulator library.

/// Everything that can go wrong when building or running a simulated world.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// `ScenarioSpec::named` got a name that is not one of the built-in scenarios.
    #[error("unknown scenario '{0}' (known: emergency-stop, follow-and-stop, rear-approach, stop-and-go, random)")]
    UnknownScenario(String),
    /// `ScenarioParams::set` got a key that does not exist.
    #[error("unknown scenario parameter '{0}' (known: {1})")]
    UnknownParam(String, String),
    /// `ScenarioParams::set` got a value it cannot parse or that is out of range.
    #[error("bad value '{value}' for scenario parameter '{key}': {reason}")]
    BadParam {
        /// The parameter key.
        key: String,
        /// The value as given.
        value: String,
        /// Why the value was rejected.
        reason: String,
    },
    /// A `key=value` string without '='.
    #[error("parameter '{0}' is not of the form key=value")]
    ParamSyntax(String),
    /// An unknown ego driver name.
    #[error("unknown driver '{0}' (known: acc-ca, idm, target-policy, behaviour)")]
    UnknownDriver(String),
    /// A driver that is named in the interface but whose implementation does not exist yet.
    #[error("driver '{0}' is not available yet: {1}")]
    DriverUnavailable(String, String),
    /// A LIDAR resolution string that is not BEAMSxCOLS within limits.
    #[error(
        "bad LIDAR resolution '{0}': expected BEAMSxCOLS with 1..=128 beams and 1..=4096 columns"
    )]
    BadLidarResolution(String),
    /// Writing a log failed.
    #[error("log output: {0}")]
    Io(#[from] std::io::Error),
}
