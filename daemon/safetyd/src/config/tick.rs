//! `[tick]`: the tick rate, the schedule's lateness threshold, the input hand-over's bounds and
//! the live loop's warm-up and spin.

use serde::{Deserialize, Serialize};

use super::Invalid;

/// `[tick]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TickConfig {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// A tick starting later than this after its deadline is a deadline miss, ms.
    pub late_threshold_ms: f64,
    /// Capacity of each input stream's receive → tick queue (one per sensor and one for the ego
    /// state), messages; when full the stream's oldest is dropped.
    pub input_queue_capacity: usize,
    /// Cloud points the receive → tick queue may hold (bounds memory); beyond, the oldest go.
    pub input_queue_max_points: usize,
    /// Messages whose utime is further ahead of the tick clock than this are dropped, ms.
    pub future_tolerance_ms: f64,
    /// Clouds with more points than this are dropped (counted as inconsistent).
    pub max_points_per_cloud: usize,
    /// Replay: when the log is silent for longer than this, stop ticking and resume at the
    /// next event (bounds the output of a log with a bogus far-future stamp), s.
    pub replay_max_gap_s: f64,
    /// Live: this long before each deadline, when the loop is idle that long, run the models
    /// once on the last features with the results thrown away, so the tick starts with warm
    /// caches (ms; 0 = off). Outputs do not change. Equal to `spin_lead_ms` by default, so
    /// the busy-wait follows the warm-up at once and the thread does not sleep (and lose its
    /// caches) between the two, unless the spin is capped at a quarter period (1 kHz).
    pub warm_up_lead_ms: f64,
    /// Live: the last stretch before each deadline the tick thread busy-waits instead of
    /// sleeping, so the tick starts without a scheduler wake-up (ms; 0 = off; at most 10, and
    /// never more than a quarter of the tick period). Costs that much CPU per tick; outputs do
    /// not change.
    pub spin_lead_ms: f64,
}

impl Default for TickConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            late_threshold_ms: 10.0,
            input_queue_capacity: 64,
            input_queue_max_points: 1_048_576,
            future_tolerance_ms: 500.0,
            max_points_per_cloud: 262_144,
            replay_max_gap_s: 5.0,
            warm_up_lead_ms: 0.5,
            spin_lead_ms: 0.5,
        }
    }
}

impl TickConfig {
    /// Range checks; errors name the field.
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(self.rate_hz) && self.rate_hz <= 1000.0) {
            return Invalid::field(
                "tick.rate_hz",
                format!("{} must be in (0, 1000]", self.rate_hz),
            );
        }
        if !(self.late_threshold_ms.is_finite() && self.late_threshold_ms >= 0.0) {
            return Invalid::field("tick.late_threshold_ms", "must be >= 0");
        }
        if !(1..=100_000).contains(&self.input_queue_capacity) {
            return Invalid::field("tick.input_queue_capacity", "must be in 1..=100000");
        }
        if self.input_queue_max_points < self.max_points_per_cloud {
            return Invalid::field(
                "tick.input_queue_max_points",
                "must be >= tick.max_points_per_cloud",
            );
        }
        if !(self.warm_up_lead_ms.is_finite() && (0.0..=1000.0).contains(&self.warm_up_lead_ms)) {
            return Invalid::field("tick.warm_up_lead_ms", "must be in [0, 1000]");
        }
        if !(self.spin_lead_ms.is_finite() && (0.0..=10.0).contains(&self.spin_lead_ms)) {
            return Invalid::field("tick.spin_lead_ms", "must be in [0, 10]");
        }
        if !positive(self.replay_max_gap_s) {
            return Invalid::field("tick.replay_max_gap_s", "must be > 0");
        }
        if !positive(self.future_tolerance_ms) {
            return Invalid::field("tick.future_tolerance_ms", "must be > 0");
        }
        if !(1..=16_777_216).contains(&self.max_points_per_cloud) {
            return Invalid::field("tick.max_points_per_cloud", "must be in 1..=16777216");
        }
        Ok(())
    }
}
