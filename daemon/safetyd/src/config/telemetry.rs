//! `[telemetry]`: `monitor_stats_t`'s period, the live health line's period, the histogram files
//! and the shutdown table.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::Invalid;

/// `[telemetry]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// Period of `monitor_stats_t`, s.
    pub stats_period_s: f64,
    /// Period of the one-line health summary a live run logs (`tracing`, info), s; 0 = off.
    pub health_log_period_s: f64,
    /// Where `.hgrm` files are written at shutdown; empty = not written.
    pub histogram_dir: PathBuf,
    /// Print the percentile table at shutdown.
    pub print_table: bool,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            stats_period_s: 1.0,
            health_log_period_s: 10.0,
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
        let h = self.health_log_period_s;
        if !(h.is_finite() && (h == 0.0 || (0.1..=86_400.0).contains(&h))) {
            return Invalid::field(
                "telemetry.health_log_period_s",
                "must be 0 (off) or in [0.1, 86400]",
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn health_log_period_is_off_or_a_sane_period() {
        for ok in [0.0, 0.1, 10.0, 86_400.0] {
            let c = TelemetryConfig {
                health_log_period_s: ok,
                ..TelemetryConfig::default()
            };
            c.validate().unwrap();
        }
        for bad in [-1.0, 0.05, 86_401.0, f64::NAN, f64::INFINITY] {
            let c = TelemetryConfig {
                health_log_period_s: bad,
                ..TelemetryConfig::default()
            };
            let e = c.validate().unwrap_err();
            assert_eq!(e.field, "telemetry.health_log_period_s", "{bad}");
        }
    }
}
