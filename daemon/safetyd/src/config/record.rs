//! `[record]`: how often the writer of a live run's record (`run --record FILE`) hands what it
//! holds to the kernel, and how often it asks the disk to keep it (`fdatasync`).

use serde::{Deserialize, Serialize};

use super::Invalid;

/// `[record]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// The record's writer thread writes its buffered events to the file at least this often,
    /// ms: a crash of the daemon (SIGKILL, an out-of-memory kill) loses at most the events of the
    /// last interval and one tick. [1, 60000].
    pub flush_interval_ms: u64,
    /// After every this many flushes the writer also calls `fdatasync`, so a power cut loses at
    /// most that many intervals; 0 = never (the kernel writes back in its own time).
    pub sync_every_flushes: u32,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self {
            flush_interval_ms: 100,
            sync_every_flushes: 0,
        }
    }
}

impl RecordConfig {
    /// Range checks; errors name the field.
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        if !(1..=60_000).contains(&self.flush_interval_ms) {
            return Invalid::field(
                "record.flush_interval_ms",
                format!("{} must be in 1..=60000", self.flush_interval_ms),
            );
        }
        if self.sync_every_flushes > 1_000_000 {
            return Invalid::field(
                "record.sync_every_flushes",
                format!("{} must be in 0..=1000000", self.sync_every_flushes),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flush_interval_and_sync_are_range_checked() {
        RecordConfig::default().validate().unwrap();
        assert!(RecordConfig::default().flush_interval_ms <= 1000);
        for bad_ms in [0, 60_001, u64::MAX] {
            let c = RecordConfig {
                flush_interval_ms: bad_ms,
                ..RecordConfig::default()
            };
            assert_eq!(
                c.validate().unwrap_err().field,
                "record.flush_interval_ms",
                "{bad_ms}"
            );
        }
        for ok in [0, 1, 1_000_000] {
            let c = RecordConfig {
                sync_every_flushes: ok,
                ..RecordConfig::default()
            };
            c.validate().unwrap();
        }
        let c = RecordConfig {
            sync_every_flushes: 1_000_001,
            ..RecordConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "record.sync_every_flushes");
    }
}
