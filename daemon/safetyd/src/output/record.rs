//! The daemon's own record of a live run (`gvf-safetyd run --record FILE`): one LCM log of every
//! input message the tick took and every output, which `gvf-safetyd replay --in FILE` reproduces
//! byte for byte ([`RecordingSink`]).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use msg_types::log::LogWriter;

use crate::config::Config;
use crate::error::DaemonError;
use crate::input::ChannelClass;
use crate::output::OutputSink;

/// Encoded bytes waiting for the writer beyond which events are dropped.
pub const MAX_BYTES_IN_FLIGHT: usize = 256 << 20;

/// Events waiting for the writer beyond which events are dropped.
const MAX_EVENTS_IN_FLIGHT: usize = 8192;

/// Spare buffers kept for output copies (only small ones: a LIDAR cloud's bytes are freed).
const SPARE_BUFFERS: usize = 64;
const SPARE_MAX_CAPACITY: usize = 64 << 10;

struct Event {
    utime_us: i64,
    channel: usize,
    data: Vec<u8>,
}

/// What a finished record holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordSummary {
    /// Events written.
    pub events: u64,
    /// Events dropped because the writer fell behind.
    pub dropped: u64,
}

/// An output sink that also records (wrapping the tick's output sink). The record holds every input
/// message the tick took (latched, stale or future), stamped with the receive stamp the tick used,
/// and every output, stamped with its tick time. Replaying it reproduces the run's outputs byte for
/// byte (record == resim), which a log written by another process on the bus cannot promise: its
/// receive stamps differ from the daemon's by microseconds, enough to put a message on the other
/// side of a tick boundary.
///
/// The tick thread only moves buffers: the inputs' encoded bytes come from the receive thread
/// (which keeps them when recording), the outputs are copied into recycled buffers; a writer thread
/// does the file I/O. If the writer falls behind by more than `MAX_BYTES_IN_FLIGHT`, events are
/// dropped and counted (the record is then incomplete, and says so at exit) rather than the tick
/// waiting for the disk.
pub struct RecordingSink<S: OutputSink> {
    inner: S,
    path: PathBuf,
    /// Channel names: the two input channels first, then the outputs.
    channels: Vec<String>,
    tx: Option<Sender<Event>>,
    spare: Receiver<Vec<u8>>,
    in_flight: Arc<AtomicUsize>,
    dropped: u64,
    writer: Option<JoinHandle<std::io::Result<u64>>>,
}

impl<S: OutputSink> RecordingSink<S> {
    /// Create (or truncate) the record at `path` and start its writer thread.
    pub fn create(inner: S, path: &Path, config: &Config) -> Result<Self, DaemonError> {
        let file = File::create(path).map_err(|source| DaemonError::CreateOutput {
            path: path.to_path_buf(),
            source,
        })?;
        let b = &config.bus;
        let channels: Vec<String> = [
            &b.sensor_points_channel,
            &b.ego_state_channel,
            &b.acc_command_channel,
            &b.safety_state_channel,
            &b.rear_alert_channel,
            &b.monitor_stats_channel,
            &b.gvf_quality_channel,
        ]
        .into_iter()
        .cloned()
        .collect();
        let (tx, rx) = crossbeam_channel::bounded::<Event>(MAX_EVENTS_IN_FLIGHT);
        let (spare_tx, spare) = crossbeam_channel::bounded::<Vec<u8>>(SPARE_BUFFERS);
        let in_flight = Arc::new(AtomicUsize::new(0));
        let names = channels.clone();
        let flight = in_flight.clone();
        let writer = std::thread::Builder::new()
            .name("gvf-record".into())
            .spawn(move || {
                let mut log = LogWriter::new(BufWriter::with_capacity(1 << 20, file));
                let mut events = 0u64;
                for mut ev in rx {
                    log.write_event(ev.utime_us, &names[ev.channel], &ev.data)?;
                    events += 1;
                    flight.fetch_sub(ev.data.len(), Ordering::Relaxed);
                    if ev.data.capacity() <= SPARE_MAX_CAPACITY {
                        ev.data.clear();
                        let _ = spare_tx.try_send(ev.data);
                    }
                }
                log.flush()?;
                Ok(events)
            })
            .map_err(|e| DaemonError::Setup {
                what: format!("cannot start the record writer: {e}"),
            })?;
        Ok(Self {
            inner,
            path: path.to_path_buf(),
            channels,
            tx: Some(tx),
            spare,
            in_flight,
            dropped: 0,
            writer: Some(writer),
        })
    }

    fn send(&mut self, utime_us: i64, channel: usize, data: Vec<u8>) {
        let Some(tx) = &self.tx else {
            return;
        };
        let n = data.len();
        if self.in_flight.load(Ordering::Relaxed) + n > MAX_BYTES_IN_FLIGHT {
            self.dropped += 1;
            return;
        }
        self.in_flight.fetch_add(n, Ordering::Relaxed);
        let ev = Event {
            utime_us,
            channel,
            data,
        };
        match tx.try_send(ev) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.in_flight.fetch_sub(n, Ordering::Relaxed);
                self.dropped += 1;
            }
        }
    }

    /// Stop the writer, flush the file and report what it holds.
    pub fn finish(mut self) -> Result<(S, RecordSummary), DaemonError> {
        self.tx = None;
        let events = match self.writer.take().map(JoinHandle::join) {
            Some(Ok(Ok(n))) => n,
            Some(Ok(Err(source))) => {
                return Err(DaemonError::WriteOutput {
                    path: self.path.clone(),
                    source,
                })
            }
            Some(Err(_)) => {
                return Err(DaemonError::WriteOutput {
                    path: self.path.clone(),
                    source: std::io::Error::other("the record writer panicked"),
                })
            }
            None => 0,
        };
        let summary = RecordSummary {
            events,
            dropped: self.dropped,
        };
        Ok((self.inner, summary))
    }
}

impl<S: OutputSink> OutputSink for RecordingSink<S> {
    fn publish(&mut self, utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        let r = self.inner.publish(utime_us, channel, data);
        let Some(idx) = self.channels.iter().position(|c| c == channel) else {
            // Not one of the configured channels the writer knows: not recorded, counted.
            self.dropped += 1;
            return r;
        };
        let mut buf = self.spare.try_recv().unwrap_or_default();
        buf.extend_from_slice(data);
        self.send(utime_us, idx, buf);
        r
    }

    fn record_input(&mut self, recv_us: i64, class: ChannelClass, data: Vec<u8>) {
        let idx = match class {
            ChannelClass::SensorPoints => 0,
            ChannelClass::EgoState => 1,
            ChannelClass::OwnOutput | ChannelClass::Unknown => return,
        };
        self.send(recv_us, idx, data);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::VecSink;
    use msg_types::log::{LogEvent, LogReader};

    #[test]
    fn records_inputs_and_outputs_in_order() {
        let dir = std::env::temp_dir().join(format!("gvf-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.lcmlog");
        let config = Config::default();
        let mut sink = RecordingSink::create(VecSink::default(), &path, &config).unwrap();
        sink.record_input(10, ChannelClass::SensorPoints, vec![1, 2, 3]);
        sink.record_input(20, ChannelClass::EgoState, vec![4]);
        sink.record_input(25, ChannelClass::Unknown, vec![9]);
        sink.publish(50, &config.bus.acc_command_channel, &[5, 6])
            .unwrap();
        let (inner, summary) = sink.finish().unwrap();
        assert_eq!(
            summary,
            RecordSummary {
                events: 3,
                dropped: 0
            }
        );
        assert_eq!(
            inner.messages.len(),
            1,
            "outputs still reach the inner sink"
        );
        let mut r = LogReader::open(&path).unwrap();
        let mut ev = LogEvent::default();
        let mut got = Vec::new();
        while r.next_into(&mut ev).unwrap() {
            got.push((ev.utime, ev.channel.clone(), ev.data.clone()));
        }
        let b = &config.bus;
        assert_eq!(
            got,
            vec![
                (10, b.sensor_points_channel.clone(), vec![1, 2, 3]),
                (20, b.ego_state_channel.clone(), vec![4]),
                (50, b.acc_command_channel.clone(), vec![5, 6]),
            ]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_unwritable_record_names_the_file() {
        let config = Config::default();
        let path = Path::new("/nonexistent-dir/run.lcmlog");
        let e = RecordingSink::create(VecSink::default(), path, &config)
            .err()
            .unwrap();
        assert!(e.to_string().contains("/nonexistent-dir/run.lcmlog"), "{e}");
        assert_eq!(e.exit_code(), 2);
    }
}
