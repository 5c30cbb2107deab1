//! The receive → tick hand-over ([`HandOver`]): bounded queues of decoded inputs, filled by the
//! receive thread and drained by the tick thread at the top of each tick.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::input::InputMsg;

/// Bounded hand-over queues, one per input stream.
///
/// There is one queue per stream: each configured sensor, and the ego state.
///
/// Drop policy: when a stream's queue is full its oldest message is dropped (and counted), so the
/// receiver never blocks on the tick and a flood on one stream cannot push another stream's data
/// out. Per-stream queues also keep the tick's inputs fresh under wake-up jitter: the latch
/// ([`crate::stages`]) takes only messages received at or before the tick's scheduled time, so the
/// queue must still hold, for every stream, the newest message received before the deadline when
/// the tick thread wakes up late. A single shared queue, flooded, would hold only messages received
/// after the deadline, and the tick would reuse data one period old. A stream's queue covers
/// `capacity × its message interval` of lateness.
///
/// A budget of cloud points in flight (all streams) bounds memory: beyond it the oldest messages of
/// the arriving message's own stream go first, then those of the other streams.
#[derive(Debug, Clone)]
pub struct HandOver {
    streams: Arc<[(Sender<InputMsg>, Receiver<InputMsg>)]>,
    num_sensors: usize,
    points: Arc<AtomicUsize>,
    max_points: usize,
}

fn points_of(msg: &InputMsg) -> usize {
    match msg {
        InputMsg::Cloud { cloud, .. } => cloud.x.len(),
        InputMsg::Ego { .. } => 0,
    }
}

impl HandOver {
    /// Queues for `num_sensors` configured sensors and the ego state, `capacity` messages each,
    /// holding at most `max_points` cloud points in all.
    pub fn new(num_sensors: usize, capacity: usize, max_points: usize) -> Self {
        let streams = (0..=num_sensors)
            .map(|_| crossbeam_channel::bounded(capacity.max(1)))
            .collect();
        Self {
            streams,
            num_sensors,
            points: Arc::new(AtomicUsize::new(0)),
            max_points: max_points.max(1),
        }
    }

    /// The stream a message belongs to: its sensor, or the ego stream after the sensors.
    fn stream_of(&self, msg: &InputMsg) -> usize {
        match msg {
            InputMsg::Cloud { sensor, .. } => (*sensor).min(self.num_sensors),
            InputMsg::Ego { .. } => self.num_sensors,
        }
    }

    fn take(&self, stream: usize) -> Option<InputMsg> {
        let m = self.streams[stream].1.try_recv().ok()?;
        self.points.fetch_sub(points_of(&m), Ordering::Relaxed);
        Some(m)
    }

    /// Everything queued now: stream by stream, each oldest first (the tick side).
    pub fn drain(&self) -> impl Iterator<Item = InputMsg> + '_ {
        (0..self.streams.len()).flat_map(move |s| std::iter::from_fn(move || self.take(s)))
    }

    /// Enqueue, dropping the oldest messages of the stream while full (and, over the point
    /// budget, of the others); returns how many were dropped.
    pub fn push(&self, mut msg: InputMsg) -> u64 {
        let stream = self.stream_of(&msg);
        let mut dropped = 0;
        let n = points_of(&msg);
        let others = (0..self.streams.len()).filter(|&s| s != stream);
        for s in std::iter::once(stream).chain(others) {
            while self.points.load(Ordering::Relaxed) + n > self.max_points
                && self.take(s).is_some()
            {
                dropped += 1;
            }
        }
        self.points.fetch_add(n, Ordering::Relaxed);
        loop {
            match self.streams[stream].0.try_send(msg) {
                Ok(()) => return dropped,
                Err(TrySendError::Full(m)) => {
                    msg = m;
                    if self.take(stream).is_some() {
                        dropped += 1;
                    }
                }
                Err(TrySendError::Disconnected(_)) => return dropped,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg_types::{EgoState, PointCloud};

    fn ego(recv_us: i64) -> InputMsg {
        InputMsg::Ego {
            recv_us,
            ego: EgoState {
                utime: recv_us,
                ..Default::default()
            },
            raw: None,
        }
    }

    fn cloud(sensor: usize, recv_us: i64, n: usize) -> InputMsg {
        InputMsg::Cloud {
            sensor,
            recv_us,
            cloud: Box::new(PointCloud {
                num_points: n as i32,
                x: vec![0.0; n],
                ..Default::default()
            }),
            nonfinite_points: 0,
            raw: None,
        }
    }

    fn recv_stamps(q: &HandOver) -> Vec<i64> {
        q.drain().map(|m| m.recv_us()).collect()
    }

    #[test]
    fn drops_the_oldest_never_the_newest() {
        let q = HandOver::new(1, 3, 1000);
        let mut dropped = 0;
        for k in 0..10 {
            dropped += q.push(ego(k));
        }
        assert_eq!(dropped, 7);
        assert_eq!(recv_stamps(&q), vec![7, 8, 9]);
    }

    #[test]
    fn a_flood_on_one_stream_keeps_the_others() {
        let q = HandOver::new(2, 3, 1000);
        q.push(cloud(0, 1, 1));
        q.push(ego(2));
        let dropped: u64 = (10..40).map(|k| q.push(cloud(1, k, 1))).sum();
        assert_eq!(dropped, 27);
        // Stream by stream: sensor 0, sensor 1 (its newest three), ego.
        assert_eq!(recv_stamps(&q), vec![1, 37, 38, 39, 2]);
    }

    #[test]
    fn bounds_the_points_in_flight() {
        let q = HandOver::new(2, 100, 250);
        assert_eq!(q.push(cloud(0, 1, 100)), 0);
        assert_eq!(q.push(cloud(1, 2, 100)), 0);
        assert_eq!(q.push(ego(3)), 0);
        // 300 points would be in flight: the oldest cloud of the same stream goes.
        assert_eq!(q.push(cloud(1, 4, 100)), 1);
        assert_eq!(recv_stamps(&q), vec![1, 4, 3]);
        // Over the budget with nothing of its own stream queued: the other streams' go.
        q.push(cloud(0, 5, 200));
        assert_eq!(q.push(cloud(1, 6, 100)), 1);
        assert_eq!(recv_stamps(&q), vec![6]);
        assert_eq!(q.push(cloud(0, 7, 250)), 0);
    }
}
