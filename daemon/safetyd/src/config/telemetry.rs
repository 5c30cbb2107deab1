//! `[telemetry]`: `monitor_stats_t`'s period, the histogram files and the shutdown table.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::Invalid;

/// `[telemetry]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// Period of `monitor_stats_t`, s.
    pub stats_period_s: f64,
    /// Where `.hgrm` files are written at shutdown; empty = not written.
    pub histogram_dir: PathBuf,
    /// Print the percentile table at shutdown.
    pub print_table: bool,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            stats_period_s: 1.0,
            histogram_dir: PathBuf::new(),
            print_table: true,
        }
    }
}

impl TelemetryConfig {
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        if !(self.stats_period_s.is_finite() && self.stats_period_s >= 0.01) {
            return Invalid::field("telemetry.stats_period_s", "must be >= 0.01");
        }
        Ok(())
    }
}
