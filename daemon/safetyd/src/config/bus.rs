//! `[bus]`: the LCM URL and its policy, liblcm's queue, and the channel names (checked so that
//! liblcm's regular-expression subscription matches each name exactly).

use serde::{Deserialize, Serialize};

use super::Invalid;

/// `[bus]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// LCM URL used when `LCM_DEFAULT_URL` is not set.
    pub default_url: String,
    /// Allow a udpm:// URL whose ttl is not 0 (multicast leaving the host).
    pub allow_nonzero_ttl: bool,
    /// Input messages (all input channels together) liblcm may hold for the receive thread while
    /// that thread is not scheduled (liblcm's default is 30; when the queue is full liblcm drops
    /// the newest message, counted only by the bus witness as undelivered). Memory held is at
    /// most this many raw input messages (+1: liblcm keeps limit + 1).
    pub lcm_queue_messages: usize,
    /// Input: `point_cloud_t`.
    pub sensor_points_channel: String,
    /// Input: `ego_state_t`.
    pub ego_state_channel: String,
    /// Output: `acc_command_t`.
    pub acc_command_channel: String,
    /// Output: `safety_state_t`.
    pub safety_state_channel: String,
    /// Output: `rear_alert_t`.
    pub rear_alert_channel: String,
    /// Output: `monitor_stats_t`.
    pub monitor_stats_channel: String,
    /// Output: `gvf_quality_t`.
    pub gvf_quality_channel: String,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            default_url: "udpm://239.255.76.67:7667?ttl=0".into(),
            allow_nonzero_ttl: false,
            lcm_queue_messages: 256,
            sensor_points_channel: msg_types::channels::SENSOR_POINTS.into(),
            ego_state_channel: msg_types::channels::EGO_STATE.into(),
            acc_command_channel: msg_types::channels::ACC_COMMAND.into(),
            safety_state_channel: msg_types::channels::SAFETY_STATE.into(),
            rear_alert_channel: msg_types::channels::REAR_ALERT.into(),
            monitor_stats_channel: msg_types::channels::SAFETY_MONITOR_STATS.into(),
            gvf_quality_channel: msg_types::channels::GVF_QUALITY.into(),
        }
    }
}

impl BusConfig {
    /// Every channel with its config key: the two inputs first, then the outputs.
    fn named_channels(&self) -> [(&'static str, &String); 7] {
        [
            ("bus.sensor_points_channel", &self.sensor_points_channel),
            ("bus.ego_state_channel", &self.ego_state_channel),
            ("bus.acc_command_channel", &self.acc_command_channel),
            ("bus.safety_state_channel", &self.safety_state_channel),
            ("bus.rear_alert_channel", &self.rear_alert_channel),
            ("bus.monitor_stats_channel", &self.monitor_stats_channel),
            ("bus.gvf_quality_channel", &self.gvf_quality_channel),
        ]
    }

    /// The channels a record or the live view carries, numbered in this order: the two
    /// inputs (points, ego state) first, then the outputs.
    pub fn run_channels(&self) -> Vec<String> {
        self.named_channels()
            .into_iter()
            .map(|(_, c)| c.clone())
            .collect()
    }

    /// Range and channel-name checks; errors name the field.
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        if !(1..=10_000).contains(&self.lcm_queue_messages) {
            return Invalid::field("bus.lcm_queue_messages", "must be in 1..=10000");
        }
        let channels = self.named_channels();
        for (i, (field, ch)) in channels.iter().enumerate() {
            if ch.is_empty() || ch.len() > 63 || !ch.bytes().all(channel_name_byte) {
                return Invalid::field(
                    field,
                    format!(
                        "{ch:?} is not a valid LCM channel name (1..=63 of A-Z a-z 0-9 _ - / :; \
                         channels are subscribed as regular expressions, so . * + ? [ ] ( ) \
                         {{ }} ^ $ | \\ are refused)"
                    ),
                );
            }
            if channels[..i].iter().any(|(_, other)| other == ch) {
                return Invalid::field(field, format!("channel {ch:?} is used twice"));
            }
        }
        Ok(())
    }
}

/// A byte allowed in a configured channel name: nothing that is special in a regular
/// expression (liblcm subscribes by regex), so a name matches exactly itself.
fn channel_name_byte(b: u8) -> bool {
    b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'/' | b':')
}
