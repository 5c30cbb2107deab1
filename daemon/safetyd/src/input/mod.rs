//! Input classification, decoding and counting ([`InputDecoder`], [`InputCounters`]), shared by the
//! live receive thread and replay.

mod first_name;
mod handover;
mod recycle;

pub use first_name::{FirstName, Name, FIRST_NAME_BYTES};
pub use handover::HandOver;
pub use recycle::{CloudPool, CloudRecycler};

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use msg_types::{DecodeErrorKind, EgoState, LcmMessage, PointCloud};

use crate::config::{Config, MAX_SENSOR_ID_BYTES};

/// Counters written by the receive side and read by the tick for `monitor_stats_t`.
#[derive(Debug, Default)]
pub struct InputCounters {
    /// Messages on input channels.
    pub received: AtomicU64,
    /// Wrong fingerprint.
    pub bad_fingerprint: AtomicU64,
    /// Truncated payload.
    pub truncated: AtomicU64,
    /// Inconsistent payload (including clouds over `max_points_per_cloud`).
    pub inconsistent: AtomicU64,
    /// Messages on channels the daemon does not consume.
    pub unknown_channel: AtomicU64,
    /// Clouds from a sensor id not in the config (or of another kind than configured).
    pub unknown_sensor: AtomicU64,
    /// The first unknown channel since the event log last looked.
    pub first_unknown_channel: FirstName,
    /// The first unknown sensor id since the event log last looked.
    pub first_unknown_sensor: FirstName,
    /// Dropped by the hand-over queue (oldest first).
    pub dropped: AtomicU64,
    /// Datagrams the kernel dropped on the daemon's UDP sockets (receive buffer full), as last
    /// read by the receive thread (`/proc/self/net/udp`).
    pub kernel_dropped: AtomicU64,
    /// Messages on input channels seen by the bus witness ([`crate::bus`]; 0 without).
    pub witnessed: AtomicU64,
    /// Datagrams the kernel dropped on the witness's own socket (stored when it stops).
    pub witness_dropped: AtomicU64,
}

/// A snapshot of [`InputCounters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InputCounts {
    /// See [`InputCounters::received`].
    pub received: u64,
    /// See [`InputCounters::bad_fingerprint`].
    pub bad_fingerprint: u64,
    /// See [`InputCounters::truncated`].
    pub truncated: u64,
    /// See [`InputCounters::inconsistent`].
    pub inconsistent: u64,
    /// See [`InputCounters::unknown_channel`].
    pub unknown_channel: u64,
    /// See [`InputCounters::unknown_sensor`].
    pub unknown_sensor: u64,
    /// See [`InputCounters::dropped`].
    pub dropped: u64,
    /// See [`InputCounters::kernel_dropped`].
    pub kernel_dropped: u64,
    /// See [`InputCounters::witnessed`].
    pub witnessed: u64,
    /// See [`InputCounters::witness_dropped`].
    pub witness_dropped: u64,
}

impl InputCounts {
    /// Input messages the witness saw that the decoder did not: lost inside liblcm (its queue
    /// full, or a later fragment dropped) or still queued there. 0 without a witness; a lower
    /// bound when the witness missed messages (`decoded_unwitnessed`, `witness_dropped`).
    pub fn undelivered(&self) -> u64 {
        self.witnessed.saturating_sub(self.received)
    }

    /// Input messages decoded that a running witness did not see (start-up, shutdown, or its
    /// own socket's drops); without a witness, all of them.
    pub fn decoded_unwitnessed(&self) -> u64 {
        self.received.saturating_sub(self.witnessed)
    }

    /// All malformed messages.
    pub fn malformed(&self) -> u64 {
        self.bad_fingerprint + self.truncated + self.inconsistent
    }
}

impl InputCounters {
    fn inc(c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }

    /// Count one dropped message.
    pub fn count_dropped(&self) {
        Self::inc(&self.dropped);
    }

    /// Count one message on an unknown channel (`None`: its name is not UTF-8).
    pub fn count_unknown_channel(&self, channel: Option<&str>) {
        self.first_unknown_channel
            .note(channel.unwrap_or("(not UTF-8)"));
        Self::inc(&self.unknown_channel);
    }

    /// A snapshot.
    pub fn snapshot(&self) -> InputCounts {
        let l = |c: &AtomicU64| c.load(Ordering::Relaxed);
        InputCounts {
            received: l(&self.received),
            bad_fingerprint: l(&self.bad_fingerprint),
            truncated: l(&self.truncated),
            inconsistent: l(&self.inconsistent),
            unknown_channel: l(&self.unknown_channel),
            unknown_sensor: l(&self.unknown_sensor),
            dropped: l(&self.dropped),
            kernel_dropped: l(&self.kernel_dropped),
            witnessed: l(&self.witnessed),
            witness_dropped: l(&self.witness_dropped),
        }
    }
}

/// A decoded input message with its receive time (tick-clock base, µs).
#[derive(Debug, Clone, PartialEq)]
pub enum InputMsg {
    /// A point cloud from configured sensor number `sensor`.
    Cloud {
        /// Index into the configured sensors.
        sensor: usize,
        /// Receive time, µs.
        recv_us: i64,
        /// The cloud.
        cloud: Box<PointCloud>,
        /// Points with a NaN or infinite coordinate (counted here, on the receive side).
        nonfinite_points: u32,
        /// The encoded message, kept only when the daemon records its run ([`crate::output`]).
        raw: Option<Vec<u8>>,
    },
    /// An ego state.
    Ego {
        /// Receive time, µs.
        recv_us: i64,
        /// The state.
        ego: EgoState,
        /// See `Cloud::raw`.
        raw: Option<Vec<u8>>,
    },
}

impl InputMsg {
    /// Receive time, µs.
    pub fn recv_us(&self) -> i64 {
        match self {
            InputMsg::Cloud { recv_us, .. } | InputMsg::Ego { recv_us, .. } => *recv_us,
        }
    }

    /// A receive stamp at or before `tick_us` becomes `tick_us + 1`: the live loop applies this
    /// to messages that reached the hand-over only after the tick at `tick_us` had drained it,
    /// so a message is always stamped after the last tick that could not see it (and a replay
    /// of the daemon's record feeds it to the same tick as the live run did).
    pub fn stamp_after(&mut self, tick_us: i64) {
        let (InputMsg::Cloud { recv_us, .. } | InputMsg::Ego { recv_us, .. }) = self;
        if *recv_us <= tick_us {
            *recv_us = tick_us + 1;
        }
    }

    /// Keep the encoded message beside the decoded one (for the record).
    pub fn set_raw(&mut self, bytes: Vec<u8>) {
        let (InputMsg::Cloud { raw, .. } | InputMsg::Ego { raw, .. }) = self;
        *raw = Some(bytes);
    }

    /// The input channel class of the message.
    pub fn class(&self) -> ChannelClass {
        match self {
            InputMsg::Cloud { .. } => ChannelClass::SensorPoints,
            InputMsg::Ego { .. } => ChannelClass::EgoState,
        }
    }
}

/// What a channel name is to the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelClass {
    /// `point_cloud_t` input.
    SensorPoints,
    /// `ego_state_t` input.
    EgoState,
    /// One of the daemon's outputs (heard back on the bus; ignored).
    OwnOutput,
    /// Anything else.
    Unknown,
}

/// Classifies, decodes and counts raw messages.
///
/// Every message seen is classified by channel: an input channel (point clouds, ego state), one of
/// the daemon's own output channels (ignored: it hears itself on udpm), or unknown (counted). Input
/// messages are decoded by `msg_types` (never panics) and counted: ok, malformed by
/// [`DecodeErrorKind`], unknown sensor, oversize. Checks that need the latched state (stale,
/// future) happen in the tick's latch stage ([`crate::stages`]).
#[derive(Debug, Clone)]
pub struct InputDecoder {
    sensor_points: String,
    ego_state: String,
    outputs: [String; 5],
    sensors: Vec<(String, i8)>,
    max_points: usize,
    counters: Arc<InputCounters>,
    /// Cloud buffers given back by the tick ([`crate::input`]).
    pool: CloudPool,
}

/// Points of `c` with a NaN or infinite coordinate.
pub fn count_nonfinite(c: &PointCloud) -> u32 {
    let n = c.x.len().min(c.y.len()).min(c.z.len());
    (0..n)
        .filter(|&i| !(c.x[i].is_finite() && c.y[i].is_finite() && c.z[i].is_finite()))
        .count() as u32
}

impl InputDecoder {
    /// A decoder for `config`'s channels and sensors, counting into `counters`.
    pub fn new(config: &Config, counters: Arc<InputCounters>) -> Self {
        let b = &config.bus;
        Self {
            sensor_points: b.sensor_points_channel.clone(),
            ego_state: b.ego_state_channel.clone(),
            outputs: [
                b.acc_command_channel.clone(),
                b.safety_state_channel.clone(),
                b.rear_alert_channel.clone(),
                b.monitor_stats_channel.clone(),
                b.gvf_quality_channel.clone(),
            ],
            sensors: config
                .sensors
                .iter()
                .map(|s| (s.id.clone(), s.kind as i8))
                .collect(),
            max_points: config.tick.max_points_per_cloud,
            counters,
            pool: CloudPool::default(),
        }
    }

    /// The handle the tick gives spent cloud buffers back with (see [`crate::input`]).
    pub fn cloud_recycler(&self) -> CloudRecycler {
        self.pool.recycler()
    }

    /// The shared counters.
    pub fn counters(&self) -> &Arc<InputCounters> {
        &self.counters
    }

    /// The input channels (to subscribe to).
    pub fn input_channels(&self) -> [&str; 2] {
        [&self.sensor_points, &self.ego_state]
    }

    /// The daemon's own output channels.
    pub fn output_channels(&self) -> &[String; 5] {
        &self.outputs
    }

    /// What a channel whose name may not be text is (`None`: not UTF-8, so unknown).
    pub fn classify_name(&self, channel: Option<&str>) -> ChannelClass {
        channel.map_or(ChannelClass::Unknown, |ch| self.classify(ch))
    }

    /// What `channel` is.
    pub fn classify(&self, channel: &str) -> ChannelClass {
        if channel == self.sensor_points {
            ChannelClass::SensorPoints
        } else if channel == self.ego_state {
            ChannelClass::EgoState
        } else if self.outputs.iter().any(|c| c == channel) {
            ChannelClass::OwnOutput
        } else {
            ChannelClass::Unknown
        }
    }

    fn count_error(&self, kind: DecodeErrorKind) {
        let c = &self.counters;
        InputCounters::inc(match kind {
            DecodeErrorKind::BadFingerprint => &c.bad_fingerprint,
            DecodeErrorKind::Truncated => &c.truncated,
            DecodeErrorKind::Inconsistent => &c.inconsistent,
        });
    }

    /// Decode one message on an input channel (`class` from [`Self::classify`]); counts it and
    /// returns the decoded input if it is usable.
    pub fn decode_input(&self, class: ChannelClass, data: &[u8], recv_us: i64) -> Option<InputMsg> {
        match class {
            ChannelClass::SensorPoints => {
                InputCounters::inc(&self.counters.received);
                if data.len() > max_cloud_bytes(self.max_points) {
                    // Larger than any cloud of at most `max_points` points with a configured
                    // sensor id could be: refused before decoding into memory.
                    InputCounters::inc(&self.counters.inconsistent);
                    return None;
                }
                let mut cloud = self.pool.take();
                if let Err(e) = cloud.decode_into(data) {
                    self.count_error(e.kind());
                    self.pool.give_back(cloud);
                    return None;
                }
                if cloud.x.len() > self.max_points {
                    InputCounters::inc(&self.counters.inconsistent);
                    self.pool.give_back(cloud);
                    return None;
                }
                let Some(sensor) = self
                    .sensors
                    .iter()
                    .position(|(id, kind)| *id == cloud.sensor_id && *kind == cloud.sensor_kind)
                else {
                    self.counters.first_unknown_sensor.note(&cloud.sensor_id);
                    InputCounters::inc(&self.counters.unknown_sensor);
                    self.pool.give_back(cloud);
                    return None;
                };
                let nonfinite_points = count_nonfinite(&cloud);
                Some(InputMsg::Cloud {
                    sensor,
                    recv_us,
                    cloud,
                    nonfinite_points,
                    raw: None,
                })
            }
            ChannelClass::EgoState => {
                InputCounters::inc(&self.counters.received);
                match EgoState::decode(data) {
                    Ok(ego) => Some(InputMsg::Ego {
                        recv_us,
                        ego,
                        raw: None,
                    }),
                    Err(e) => {
                        self.count_error(e.kind());
                        None
                    }
                }
            }
            ChannelClass::OwnOutput | ChannelClass::Unknown => None,
        }
    }

    /// Classify, count and decode one raw message (replay and tests; the live receive thread's
    /// subscriptions split inputs from the rest first, [`crate::bus::receiver`]).
    pub fn decode(&self, channel: &str, data: &[u8], recv_us: i64) -> Option<InputMsg> {
        match self.classify(channel) {
            ChannelClass::Unknown => {
                self.counters.count_unknown_channel(Some(channel));
                None
            }
            ChannelClass::OwnOutput => None,
            class => self.decode_input(class, data, recv_us),
        }
    }
}

/// Encoded size of the largest acceptable `point_cloud_t`: fingerprint, `utime`, a sensor id of
/// the longest configurable length ([`MAX_SENSOR_ID_BYTES`], with its length and NUL), kind,
/// count, and five
/// f32 arrays of `max_points`.
pub fn max_cloud_bytes(max_points: usize) -> usize {
    8 + 8 + (4 + MAX_SENSOR_ID_BYTES + 1) + 1 + 4 + 5 * 4 * max_points
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decoder() -> InputDecoder {
        InputDecoder::new(&Config::default(), Arc::new(InputCounters::default()))
    }

    fn cloud(id: &str, n: usize) -> Vec<u8> {
        PointCloud {
            utime: 5,
            sensor_id: id.into(),
            sensor_kind: PointCloud::KIND_RADAR,
            num_points: n as i32,
            x: vec![1.0; n],
            y: vec![0.0; n],
            z: vec![0.5; n],
            intensity: vec![0.0; n],
            radial_velocity: vec![0.0; n],
        }
        .encode()
    }

    #[test]
    fn a_late_message_is_stamped_after_the_tick_that_missed_it() {
        let d = decoder();
        let mut m = d
            .decode("SENSOR_POINTS", &cloud("radar_rear", 3), 990)
            .unwrap();
        m.stamp_after(1_000);
        assert_eq!(m.recv_us(), 1_001);
        m.stamp_after(500);
        assert_eq!(m.recv_us(), 1_001, "a later stamp is kept");
    }

    #[test]
    fn decodes_and_counts_every_kind() {
        let d = decoder();
        let ok = d.decode("SENSOR_POINTS", &cloud("radar_rear", 3), 10);
        assert!(matches!(
            ok,
            Some(InputMsg::Cloud {
                sensor: 1,
                recv_us: 10,
                ..
            })
        ));
        assert!(d
            .decode("SENSOR_POINTS", &cloud("radar_side", 3), 10)
            .is_none());
        let mut bad_fp = cloud("radar_front", 1);
        bad_fp[0] ^= 0xff;
        assert!(d.decode("SENSOR_POINTS", &bad_fp, 10).is_none());
        let full = cloud("radar_front", 4);
        assert!(d
            .decode("SENSOR_POINTS", &full[..full.len() - 3], 10)
            .is_none());
        let mut trailing = EgoState::default().encode();
        trailing.push(0);
        assert!(d.decode("EGO_STATE", &trailing, 10).is_none());
        assert!(d
            .decode("EGO_STATE", &EgoState::default().encode(), 10)
            .is_some());
        assert!(d.decode("SIM_TRUTH", &[1, 2, 3], 10).is_none());
        assert!(d.decode("ACC_COMMAND", &[1, 2, 3], 10).is_none());
        let c = d.counters().snapshot();
        assert_eq!(
            c,
            InputCounts {
                received: 6,
                bad_fingerprint: 1,
                truncated: 1,
                inconsistent: 1,
                unknown_channel: 1,
                unknown_sensor: 1,
                dropped: 0,
                kernel_dropped: 0,
                witnessed: 0,
                witness_dropped: 0,
            }
        );
        assert_eq!(c.malformed(), 3);
    }

    #[test]
    fn oversize_clouds_are_inconsistent() {
        let mut cfg = Config::default();
        cfg.tick.max_points_per_cloud = 2;
        let d = InputDecoder::new(&cfg, Arc::new(InputCounters::default()));
        assert!(d
            .decode("SENSOR_POINTS", &cloud("radar_front", 3), 0)
            .is_none());
        assert_eq!(d.counters().snapshot().inconsistent, 1);
        assert!(d
            .decode("SENSOR_POINTS", &cloud("radar_front", 2), 0)
            .is_some());
        // A payload bigger than any acceptable cloud is refused by its size, undecoded: this
        // one claims 1000 points in 10 kB and would otherwise decode as truncated.
        let mut big = cloud("radar_front", 0);
        assert_eq!(big.len(), 37);
        big[33..37].copy_from_slice(&1000i32.to_be_bytes());
        big.resize(10_000, 0);
        assert!(d.decode("SENSOR_POINTS", &big, 0).is_none());
        let c = d.counters().snapshot();
        assert_eq!((c.inconsistent, c.truncated), (2, 0));
    }

    #[test]
    fn the_size_bound_fits_the_largest_valid_cloud_exactly() {
        let c = PointCloud {
            sensor_id: "s".repeat(MAX_SENSOR_ID_BYTES),
            num_points: 7,
            x: vec![0.0; 7],
            y: vec![0.0; 7],
            z: vec![0.0; 7],
            intensity: vec![0.0; 7],
            radial_velocity: vec![0.0; 7],
            ..Default::default()
        };
        assert_eq!(c.encode().len(), max_cloud_bytes(7));
    }
}
