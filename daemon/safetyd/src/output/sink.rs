//! Where the tick's encoded outputs go: the bus boundary. Live mode publishes on LCM, replay
//! writes whole events to an LCM log, tests and the demo collect them in memory; a live run's
//! record ([`crate::output`]) also takes the inputs each tick used.

use std::io::Write;

use msg_types::log::LogWriter;

use crate::input::ChannelClass;

/// A destination for encoded messages.
pub trait OutputSink {
    /// Publish one encoded message (fingerprint + body) on `channel` at tick time `utime_us`.
    fn publish(&mut self, utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()>;

    /// An input message the tick took, with the receive stamp it used; only messages that kept
    /// their bytes (the daemon records its run, [`crate::output`]) come here. Other sinks let
    /// the bytes go.
    fn record_input(&mut self, _recv_us: i64, _class: ChannelClass, _data: Vec<u8>) {}

    /// What the live Foxglove view dropped so far (none without one).
    fn view_drops(&self) -> ViewDrops {
        ViewDrops::default()
    }
}

/// Messages the live Foxglove view dropped (`monitor_stats_t.foxglove_queue_dropped`,
/// `foxglove_client_dropped`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ViewDrops {
    /// Not taken by the view's thread (its queue full).
    pub queue: u64,
    /// Not sent to a client whose backlog was full (once per client).
    pub clients: u64,
}

/// Writes every output as one log event stamped with the tick time (deterministic).
#[derive(Debug)]
pub struct LogSink<W: Write> {
    /// The log writer.
    pub writer: LogWriter<W>,
}

impl<W: Write> OutputSink for LogSink<W> {
    fn publish(&mut self, utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        self.writer.write_event(utime_us, channel, data).map(|_| ())
    }
}

/// One collected output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Collected {
    /// Tick time.
    pub utime_us: i64,
    /// Channel.
    pub channel: String,
    /// Encoded message.
    pub data: Vec<u8>,
}

/// Keeps every output in memory (tests, demo).
#[derive(Debug, Default)]
pub struct VecSink {
    /// What was published, in order.
    pub messages: Vec<Collected>,
}

impl OutputSink for VecSink {
    fn publish(&mut self, utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        self.messages.push(Collected {
            utime_us,
            channel: channel.to_string(),
            data: data.to_vec(),
        });
        Ok(())
    }
}
