//! Latch stage ([`Latch`]): zero-order hold of the latest point cloud per configured sensor and the
//! latest ego state, the first stage of each tick.

use std::collections::VecDeque;

use msg_types::{EgoState, PointCloud};

use crate::input::CloudRecycler;
use crate::input::{ChannelClass, InputMsg};

/// A latched cloud.
#[derive(Debug, Clone, Default)]
pub struct LatchedCloud {
    /// The cloud.
    pub cloud: Box<PointCloud>,
    /// Receive time, µs.
    pub recv_us: i64,
    /// Non-finite points in it.
    pub nonfinite_points: u32,
}

/// Counters of the latch stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LatchCounts {
    /// Not newer than the latched message.
    pub stale: u64,
    /// Too far in the future.
    pub future: u64,
    /// Non-finite points in latched clouds.
    pub points_nonfinite: u64,
}

/// The latched ego state.
#[derive(Debug, Clone, Default)]
pub struct LatchedEgo {
    /// The state.
    pub ego: EgoState,
    /// Receive time, µs.
    pub recv_us: i64,
}

/// The latch stage's output: what the later stages of the tick read. It is also the hold: the
/// latch updates it in place each tick, so a stream with nothing new keeps its last message.
#[derive(Debug, Clone, Default)]
pub struct LatchOutput {
    /// The latest usable cloud of each configured sensor (`None` until it first reports).
    pub clouds: Vec<Option<LatchedCloud>>,
    /// The latest usable ego state (`None` until the vehicle is heard).
    pub ego: Option<LatchedEgo>,
    /// Age of the stalest configured sensor, µs (`None` if one never reported).
    pub oldest_sensor_age_us: Option<i64>,
    /// Age of the ego state, µs (`None` if none).
    pub ego_age_us: Option<i64>,
    /// Receive stamps of the messages latched this tick (for the latency histogram).
    pub latched_recv_us: Vec<i64>,
    /// The encoded messages taken this tick (latched, stale or future) that carried their
    /// bytes, with their receive stamps: what the daemon's record holds ([`crate::output`]).
    pub taken_raw: Vec<TakenRaw>,
}

/// An encoded input message the latch took, for the record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TakenRaw {
    /// Receive stamp, µs.
    pub recv_us: i64,
    /// Its channel class (sensor points or ego state).
    pub class: ChannelClass,
    /// The encoded message.
    pub data: Vec<u8>,
}

/// Latch state.
///
/// Each input stream (sensor, ego) is taken in receive order up to the tick time only (later
/// messages wait for the next tick), so a tick's inputs are defined by receive stamps and the tick
/// time alone; this is what makes a replay of a recorded run reproduce it. Streams wait in separate
/// bounded queues, like the hand-over's ([`crate::input`]).
///
/// A message whose `utime` is not newer than the latched one (duplicated, reordered, backwards) is
/// stale; one whose `utime` is further ahead of the tick time than the tolerance is future; both
/// are counted and dropped. A latched message stamped ahead of the tick time (inside the tolerance)
/// does not make later messages stale, so one forged future stamp cannot mask a sensor.
///
/// A cloud the latch lets go of (replaced by a newer one, stale, future, or dropped from a full
/// queue) goes back to the decoder's buffer pool when a [`CloudRecycler`] is set
/// ([`crate::input`]), so the tick thread frees no cloud memory.
#[derive(Debug)]
pub struct Latch {
    /// Messages waiting for a later tick: one queue per sensor, then the ego state's.
    pending: Vec<VecDeque<InputMsg>>,
    pending_capacity: usize,
    num_sensors: usize,
    future_tolerance_us: i64,
    counts: LatchCounts,
    dropped: u64,
    recycler: Option<CloudRecycler>,
}

impl Latch {
    /// A latch for `num_sensors` configured sensors. At most `pending_capacity` messages per
    /// stream wait for a later tick (beyond that the stream's oldest are dropped and counted).
    pub fn new(num_sensors: usize, future_tolerance_us: i64, pending_capacity: usize) -> Self {
        Self {
            pending: (0..=num_sensors)
                .map(|_| VecDeque::with_capacity(pending_capacity.max(1)))
                .collect(),
            pending_capacity: pending_capacity.max(1),
            num_sensors,
            future_tolerance_us,
            counts: LatchCounts::default(),
            dropped: 0,
            recycler: None,
        }
    }

    /// Give clouds the latch lets go of to `recycler` (instead of freeing them here).
    pub fn set_recycler(&mut self, recycler: CloudRecycler) {
        self.recycler = Some(recycler);
    }

    /// A cloud the latch lets go of: back to the pool if a recycler is set, else freed here.
    fn recycle(&self, cloud: Box<PointCloud>) {
        if let Some(r) = &self.recycler {
            r.give(cloud);
        }
    }

    /// Queue a received message (each stream in receive order). A cloud from a sensor the latch
    /// does not know is let go of.
    pub fn push(&mut self, msg: InputMsg) {
        let stream = match &msg {
            InputMsg::Cloud { sensor, .. } => *sensor,
            InputMsg::Ego { .. } => self.num_sensors,
        };
        let Some(queue) = self.pending.get_mut(stream) else {
            if let InputMsg::Cloud { cloud, .. } = msg {
                self.recycle(cloud);
            }
            return;
        };
        let spent = if queue.len() >= self.pending_capacity {
            self.dropped += 1;
            queue.pop_front()
        } else {
            None
        };
        queue.push_back(msg);
        if let Some(InputMsg::Cloud { cloud, .. }) = spent {
            self.recycle(cloud);
        }
    }

    /// Messages dropped because too many were waiting.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Counters so far.
    pub fn counts(&self) -> LatchCounts {
        self.counts
    }

    /// Take every waiting message received at or before `now_us`, latch the usable ones into
    /// `out` (the previous tick's output: the hold), and report ages at `now_us`.
    pub fn process(&mut self, now_us: i64, out: &mut LatchOutput) {
        if out.clouds.len() != self.num_sensors {
            // First tick (or an output made elsewhere): one slot per configured sensor.
            out.clouds.resize_with(self.num_sensors, || None);
        }
        out.latched_recv_us.clear();
        out.taken_raw.clear();
        let horizon = now_us.saturating_add(self.future_tolerance_us);
        for stream in 0..self.pending.len() {
            while self.pending[stream]
                .front()
                .is_some_and(|m| m.recv_us() <= now_us)
            {
                let Some(msg) = self.pending[stream].pop_front() else {
                    break;
                };
                self.latch_one(msg, now_us, horizon, out);
            }
        }
        out.oldest_sensor_age_us = out.clouds.iter().try_fold(0i64, |acc, c| {
            c.as_ref()
                .map(|l| acc.max(now_us.saturating_sub(l.recv_us)))
        });
        out.ego_age_us = out.ego.as_ref().map(|l| now_us.saturating_sub(l.recv_us));
    }

    /// Latch one message taken from its queue, or count it stale or future and let it go.
    fn latch_one(&mut self, msg: InputMsg, now_us: i64, horizon: i64, out: &mut LatchOutput) {
        let class = msg.class();
        match msg {
            InputMsg::Cloud {
                sensor,
                recv_us,
                cloud,
                nonfinite_points,
                raw,
            } => {
                if let Some(data) = raw {
                    out.taken_raw.push(TakenRaw {
                        recv_us,
                        class,
                        data,
                    });
                }
                let Some(slot) = out.clouds.get_mut(sensor) else {
                    self.recycle(cloud);
                    return;
                };
                let spent = if cloud.utime > horizon {
                    self.counts.future += 1;
                    Some(cloud)
                } else if slot
                    .as_ref()
                    .is_some_and(|l| l.cloud.utime <= now_us && cloud.utime <= l.cloud.utime)
                {
                    self.counts.stale += 1;
                    Some(cloud)
                } else {
                    self.counts.points_nonfinite += u64::from(nonfinite_points);
                    out.latched_recv_us.push(recv_us);
                    slot.replace(LatchedCloud {
                        cloud,
                        recv_us,
                        nonfinite_points,
                    })
                    .map(|old| old.cloud)
                };
                if let Some(c) = spent {
                    self.recycle(c);
                }
            }
            InputMsg::Ego { recv_us, ego, raw } => {
                if let Some(data) = raw {
                    out.taken_raw.push(TakenRaw {
                        recv_us,
                        class,
                        data,
                    });
                }
                if ego.utime > horizon {
                    self.counts.future += 1;
                } else if out
                    .ego
                    .as_ref()
                    .is_some_and(|l| l.ego.utime <= now_us && ego.utime <= l.ego.utime)
                {
                    self.counts.stale += 1;
                } else {
                    out.latched_recv_us.push(recv_us);
                    out.ego = Some(LatchedEgo { ego, recv_us });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud_msg(sensor: usize, utime: i64, recv_us: i64) -> InputMsg {
        let cloud = Box::new(PointCloud {
            utime,
            num_points: 2,
            x: vec![1.0, f32::NAN],
            y: vec![0.0; 2],
            z: vec![0.0; 2],
            intensity: vec![0.0; 2],
            radial_velocity: vec![0.0; 2],
            ..Default::default()
        });
        InputMsg::Cloud {
            sensor,
            recv_us,
            nonfinite_points: crate::input::count_nonfinite(&cloud),
            cloud,
            raw: None,
        }
    }

    fn ego_msg(utime: i64, recv_us: i64) -> InputMsg {
        InputMsg::Ego {
            recv_us,
            ego: EgoState {
                utime,
                ..Default::default()
            },
            raw: None,
        }
    }

    #[test]
    fn holds_latest_and_waits_for_later_messages() {
        let mut l = Latch::new(2, 500_000, 16);
        let mut out = LatchOutput::default();
        l.push(cloud_msg(0, 100, 1_000));
        l.push(ego_msg(100, 1_100));
        l.push(cloud_msg(1, 100, 60_000)); // received after the first tick
        l.process(50_000, &mut out);
        assert_eq!(out.latched_recv_us, vec![1_000, 1_100]);
        assert_eq!(out.oldest_sensor_age_us, None); // sensor 1 has not reported yet
        assert_eq!(out.ego_age_us, Some(48_900));
        l.process(100_000, &mut out);
        assert_eq!(out.latched_recv_us, vec![60_000]);
        assert_eq!(out.oldest_sensor_age_us, Some(99_000));
        // Zero-order hold: nothing new, the same data ages.
        l.process(150_000, &mut out);
        assert!(out.latched_recv_us.is_empty());
        assert_eq!(out.oldest_sensor_age_us, Some(149_000));
        assert_eq!(l.counts().points_nonfinite, 2);
    }

    #[test]
    fn stale_and_future_messages_are_counted_and_dropped() {
        let mut l = Latch::new(1, 500_000, 16);
        let mut out = LatchOutput::default();
        l.push(cloud_msg(0, 200, 1_000));
        l.push(cloud_msg(0, 200, 1_001)); // duplicate
        l.push(cloud_msg(0, 150, 1_002)); // backwards
        l.push(ego_msg(10_000_000, 1_003)); // 10 s ahead of the tick clock
        l.push(ego_msg(300, 1_004));
        l.process(10_000, &mut out);
        assert_eq!(l.counts().stale, 2);
        assert_eq!(l.counts().future, 1);
        assert_eq!(out.ego.as_ref().unwrap().ego.utime, 300);
        assert_eq!(out.clouds[0].as_ref().unwrap().recv_us, 1_000);
    }

    #[test]
    fn clouds_let_go_of_go_back_to_the_pool() {
        let pool = crate::input::CloudPool::default();
        let mut l = Latch::new(1, 500_000, 3);
        l.set_recycler(pool.recycler());
        let mut out = LatchOutput::default();
        l.push(cloud_msg(0, 200, 1_000));
        l.push(cloud_msg(0, 300, 2_000)); // replaces the first
        l.push(cloud_msg(0, 250, 3_000)); // stale: older than the latched one
        l.process(10_000, &mut out);
        assert_eq!(out.clouds[0].as_ref().unwrap().cloud.utime, 300);
        assert_eq!(pool.len(), 2, "the replaced and the stale cloud");
        l.push(cloud_msg(0, 400, 20_000));
        l.push(cloud_msg(0, 500, 20_001));
        l.push(cloud_msg(0, 600, 20_002));
        l.push(cloud_msg(0, 700, 20_003)); // the queue holds 3: the oldest is dropped
        assert_eq!(l.dropped(), 1);
        assert_eq!(pool.len(), 3);
        assert_eq!(
            l.counts().points_nonfinite,
            2,
            "one NaN in each of two latched clouds"
        );
    }

    #[test]
    fn a_future_stamp_inside_the_tolerance_does_not_mask_later_messages() {
        let mut l = Latch::new(1, 500_000, 16);
        let mut out = LatchOutput::default();
        l.push(cloud_msg(0, 1_000_000 + 400_000, 1_000_000)); // forged: 400 ms ahead
        l.process(1_000_000, &mut out);
        l.push(cloud_msg(0, 1_040_000, 1_045_000)); // genuine, older stamp than the forgery
        l.process(1_050_000, &mut out);
        assert_eq!(l.counts().stale, 0);
        assert_eq!(out.clouds[0].as_ref().unwrap().cloud.utime, 1_040_000);
    }

    #[test]
    fn a_flood_on_one_stream_does_not_push_out_another() {
        let mut l = Latch::new(2, 500_000, 3);
        let mut out = LatchOutput::default();
        l.push(cloud_msg(0, 100, 1_000));
        for k in 0..10 {
            l.push(cloud_msg(1, 200 + k, 2_000 + k));
        }
        assert_eq!(l.dropped(), 7);
        l.process(10_000, &mut out);
        assert_eq!(out.clouds[0].as_ref().unwrap().cloud.utime, 100);
        assert_eq!(out.clouds[1].as_ref().unwrap().cloud.utime, 209);
    }

    #[test]
    fn pending_queue_is_bounded_dropping_the_oldest() {
        let mut l = Latch::new(1, 500_000, 3);
        for k in 0..5 {
            l.push(ego_msg(k, 1_000_000 + k));
        }
        assert_eq!(l.dropped(), 2);
        let mut out = LatchOutput::default();
        l.process(2_000_000, &mut out);
        assert_eq!(out.ego.as_ref().unwrap().ego.utime, 4);
        assert_eq!(out.latched_recv_us.len(), 3);
    }
}
