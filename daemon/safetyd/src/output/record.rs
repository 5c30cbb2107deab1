//! The daemon's own record of a live run (`gvf-safetyd run --record FILE`): one LCM log of every
//! input message the tick took and every output, which `gvf-safetyd replay --in FILE` reproduces
//! byte for byte ([`RecordingSink`]); its writer thread flushes it on a timer so that a crash
//! loses only the last moments.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use msg_types::log::LogWriter;

use crate::config::{Config, RecordConfig};
use crate::error::DaemonError;
use crate::input::ChannelClass;
use crate::output::OutputSink;

/// Encoded bytes waiting for the writer beyond which events are dropped.
pub const MAX_BYTES_IN_FLIGHT: usize = 256 << 20;

/// Events waiting for the writer beyond which events are dropped.
const MAX_EVENTS_IN_FLIGHT: usize = 8192;

/// How long the writer sleeps when it finds its queue empty.
const WRITER_POLL: Duration = Duration::from_millis(2);

/// Spare buffers kept for output copies (only small ones: a LIDAR cloud's bytes are freed).
const SPARE_BUFFERS: usize = 64;
const SPARE_MAX_CAPACITY: usize = 64 << 10;
/// Capacity of every spare buffer, more than any output message needs (`safety_state_t`, the
/// largest, is a few hundred bytes), so that copying an output into one never reallocates on the
/// tick. The writer grows a returned buffer to it; the pool starts full.
const SPARE_MIN_CAPACITY: usize = 4 << 10;

struct Event {
    utime_us: i64,
    channel: usize,
    data: Vec<u8>,
}

/// When the writer thread hands its buffer to the kernel and asks the disk to keep it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FlushPolicy {
    /// Write the buffered events to the file at least this often; `None`: only when the 1 MiB
    /// buffer is full and at the end of the run (what a crash then loses is unbounded).
    pub interval: Option<Duration>,
    /// `fdatasync` after every this many flushes (and at the end); 0 = never.
    pub sync_every_flushes: u32,
}

impl FlushPolicy {
    /// The policy of `[record]`.
    pub fn from_config(c: &RecordConfig) -> Self {
        Self {
            interval: Some(Duration::from_millis(c.flush_interval_ms)),
            sync_every_flushes: c.sync_every_flushes,
        }
    }
}

/// What a finished record holds, and what its writer spent on flushing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordSummary {
    /// Events written.
    pub events: u64,
    /// Events dropped because the writer fell behind.
    pub dropped: u64,
    /// Timed flushes of the write buffer that wrote something (the final one not counted).
    pub flushes: u64,
    /// `fdatasync` calls (the final one included).
    pub syncs: u64,
    /// Longest timed flush, µs.
    pub flush_max_us: u64,
    /// Longest `fdatasync`, µs.
    pub sync_max_us: u64,
    /// All `fdatasync` calls together, µs.
    pub sync_total_us: u64,
}

/// The writer thread's side of a [`RecordSummary`].
#[derive(Debug, Default)]
struct WriterTotals {
    events: u64,
    flushes: u64,
    syncs: u64,
    flush_max_us: u64,
    sync_max_us: u64,
    sync_total_us: u64,
}

/// The writer thread: events from `rx` into `file`, flushed as `policy` says, buffers given
/// back on `spare_tx`, until the tick side hangs up.
fn write_record(
    file: File,
    names: &[String],
    rx: &Receiver<Event>,
    spare_tx: &Sender<Vec<u8>>,
    in_flight: &AtomicUsize,
    policy: FlushPolicy,
) -> std::io::Result<WriterTotals> {
    let mut log = LogWriter::new(BufWriter::with_capacity(1 << 20, file));
    let mut t = WriterTotals::default();
    // Events written since the last flush.
    let mut unflushed = false;
    let mut next_flush = policy.interval.map(|i| Instant::now() + i);
    loop {
        // Polled, not blocked on: a writer parked on the queue would have to be woken by the
        // tick's hand-over (a system call on the tick for every event); a sleeping one is not.
        match rx.try_recv() {
            Ok(mut ev) => {
                log.write_event(ev.utime_us, &names[ev.channel], &ev.data)?;
                t.events += 1;
                unflushed = true;
                in_flight.fetch_sub(ev.data.len(), Ordering::Relaxed);
                if ev.data.capacity() <= SPARE_MAX_CAPACITY {
                    ev.data.clear();
                    ev.data.reserve(SPARE_MIN_CAPACITY);
                    let _ = spare_tx.try_send(ev.data);
                }
            }
            Err(TryRecvError::Empty) => {
                let nap = next_flush.map_or(WRITER_POLL, |at| {
                    at.saturating_duration_since(Instant::now())
                        .min(WRITER_POLL)
                });
                std::thread::sleep(nap);
            }
            Err(TryRecvError::Disconnected) => break,
        }
        let (Some(at), Some(interval)) = (next_flush, policy.interval) else {
            continue;
        };
        let now = Instant::now();
        if now < at {
            continue;
        }
        next_flush = Some(now + interval);
        if !unflushed {
            continue;
        }
        log.flush()?;
        unflushed = false;
        t.flushes += 1;
        t.flush_max_us = t.flush_max_us.max(now.elapsed().as_micros() as u64);
        if policy.sync_every_flushes > 0 && t.flushes % u64::from(policy.sync_every_flushes) == 0 {
            sync(&log, &mut t)?;
        }
    }
    log.flush()?;
    if policy.sync_every_flushes > 0 {
        sync(&log, &mut t)?;
    }
    Ok(t)
}

/// `fdatasync` the record's file, timed.
fn sync(log: &LogWriter<BufWriter<File>>, t: &mut WriterTotals) -> std::io::Result<()> {
    let start = Instant::now();
    log.get_ref().get_ref().sync_data()?;
    let us = start.elapsed().as_micros() as u64;
    t.syncs += 1;
    t.sync_max_us = t.sync_max_us.max(us);
    t.sync_total_us += us;
    Ok(())
}

/// An output sink that also records (wrapping the tick's output sink). The record holds every input
/// message the tick took (latched, stale or future), stamped with the receive stamp the tick used,
/// and every output, stamped with its tick time. Replaying it reproduces the run's outputs byte for
/// byte (record == resim), which a log written by another process on the bus cannot promise: its
/// receive stamps differ from the daemon's by microseconds, enough to put a message on the other
/// side of a tick boundary.
///
/// The tick thread only moves buffers: the inputs' encoded bytes come from the receive thread
/// (which keeps them when recording), the outputs are copied into recycled buffers of
/// `SPARE_MIN_CAPACITY` (the tick allocates only when the writer is more than `SPARE_BUFFERS`
/// events behind); a writer thread does the file I/O and flushes on its own timer
/// ([`FlushPolicy`]), never the tick. If the writer falls behind by more than
/// `MAX_BYTES_IN_FLIGHT`, events are dropped and counted (the record is then incomplete, and
/// says so at exit) rather than the tick waiting for the disk.
pub struct RecordingSink<S: OutputSink> {
    inner: S,
    path: PathBuf,
    /// Channel names: the two input channels first, then the outputs.
    channels: Vec<String>,
    tx: Option<Sender<Event>>,
    spare: Receiver<Vec<u8>>,
    in_flight: Arc<AtomicUsize>,
    dropped: u64,
    writer: Option<JoinHandle<std::io::Result<WriterTotals>>>,
}

impl<S: OutputSink> RecordingSink<S> {
    /// Create (or truncate) the record at `path` and start its writer thread, flushing as
    /// `config.record` says.
    pub fn create(inner: S, path: &Path, config: &Config) -> Result<Self, DaemonError> {
        Self::create_with(
            inner,
            path,
            config,
            FlushPolicy::from_config(&config.record),
        )
    }

    /// [`RecordingSink::create`] with another flush policy (the benchmarks compare them).
    pub fn create_with(
        inner: S,
        path: &Path,
        config: &Config,
        policy: FlushPolicy,
    ) -> Result<Self, DaemonError> {
        let file = File::create(path).map_err(|source| DaemonError::CreateOutput {
            path: path.to_path_buf(),
            source,
        })?;
        let channels = config.bus.run_channels();
        let (tx, rx) = crossbeam_channel::bounded::<Event>(MAX_EVENTS_IN_FLIGHT);
        let (spare_tx, spare) = crossbeam_channel::bounded::<Vec<u8>>(SPARE_BUFFERS);
        for _ in 0..SPARE_BUFFERS {
            let _ = spare_tx.try_send(Vec::with_capacity(SPARE_MIN_CAPACITY));
        }
        let in_flight = Arc::new(AtomicUsize::new(0));
        let names = channels.clone();
        let flight = in_flight.clone();
        let writer = std::thread::Builder::new()
            .name("gvf-record".into())
            .spawn(move || write_record(file, &names, &rx, &spare_tx, &flight, policy))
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
        let totals = match self.writer.take().map(JoinHandle::join) {
            Some(Ok(Ok(t))) => t,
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
            None => WriterTotals::default(),
        };
        let summary = RecordSummary {
            events: totals.events,
            dropped: self.dropped,
            flushes: totals.flushes,
            syncs: totals.syncs,
            flush_max_us: totals.flush_max_us,
            sync_max_us: totals.sync_max_us,
            sync_total_us: totals.sync_total_us,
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
        assert_eq!((summary.events, summary.dropped), (3, 0));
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

    fn events_in(path: &Path) -> u64 {
        let mut r = LogReader::open(path).unwrap();
        let mut ev = LogEvent::default();
        while r.next_into(&mut ev).unwrap() {}
        r.stats().events
    }

    #[test]
    fn the_writer_flushes_on_its_timer_while_the_run_goes_on() {
        let dir = std::env::temp_dir().join(format!("gvf-record-flush-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let config = Config::default();
        let timed = FlushPolicy {
            interval: Some(Duration::from_millis(20)),
            sync_every_flushes: 2,
        };
        let untimed = FlushPolicy {
            interval: None,
            sync_every_flushes: 0,
        };
        let mut sinks = Vec::new();
        for (name, policy) in [("timed", timed), ("untimed", untimed)] {
            let path = dir.join(format!("{name}.lcmlog"));
            let mut sink =
                RecordingSink::create_with(VecSink::default(), &path, &config, policy).unwrap();
            sink.record_input(10, ChannelClass::EgoState, vec![4; 100]);
            sink.publish(50, &config.bus.acc_command_channel, &[5, 6])
                .unwrap();
            sinks.push((path, sink));
        }
        // The timed writer has written both events well before the run ends; the untimed one
        // (a 1 MiB buffer and no timer) holds them until the end.
        let (timed_path, untimed_path) = (sinks[0].0.clone(), sinks[1].0.clone());
        let written = (0..200).any(|_| {
            std::thread::sleep(Duration::from_millis(10));
            events_in(&timed_path) == 2
        });
        assert!(written, "the timed writer did not flush within 2 s");
        assert_eq!(events_in(&untimed_path), 0);
        let mut summaries = Vec::new();
        for (path, sink) in sinks {
            let (_, summary) = sink.finish().unwrap();
            assert_eq!(events_in(&path), 2);
            summaries.push(summary);
        }
        let (t, u) = (summaries[0], summaries[1]);
        assert_eq!(t.events, 2, "{t:?}");
        // Both events usually go in one flush (two if the test was descheduled between them);
        // a sync follows every second flush, and one more ends the run.
        assert!((1..=2).contains(&t.flushes), "{t:?}");
        assert_eq!(t.syncs, t.flushes / 2 + 1, "{t:?}");
        assert_eq!((u.events, u.flushes, u.syncs), (2, 0, 0), "{u:?}");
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
