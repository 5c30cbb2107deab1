//! The tick thread's publisher: its own LCM instance, publishing each encoded output.

use gvf_lcm::Lcm;

use super::BusError;
use crate::output::OutputSink;

/// Publishes on LCM: the tick thread's own instance, publishing each encoded output from the
/// caller's buffer (no allocation once the daemon's four output channels have been seen).
pub struct LcmSink {
    lcm: Lcm,
}

impl LcmSink {
    /// A publishing instance on `url`.
    pub fn new(url: &str) -> Result<Self, BusError> {
        let lcm = Lcm::new(url).map_err(BusError::Lcm)?;
        Ok(Self { lcm })
    }
}

impl OutputSink for LcmSink {
    fn publish(&mut self, _utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        self.lcm
            .publish(channel, data)
            .map_err(std::io::Error::other)
    }
}
