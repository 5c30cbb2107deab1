//! The live Foxglove view of a run (`gvf-safetyd run --foxglove ADDR:PORT`): an output sink
//! that also hands every input the tick took and every output to the view's server thread
//! ([`gvf_foxglove::live`]), never waiting for it; what it cannot take is dropped and counted
//! in `monitor_stats_t`.

use std::net::SocketAddr;
use std::time::Duration;

use gvf_foxglove::live::{LiveFeed, LiveOptions, LiveServer, LiveStats};
use gvf_foxglove::Rig;

use crate::config::Config;
use crate::error::DaemonError;
use crate::input::ChannelClass;
use crate::output::{OutputSink, ViewDrops};

/// The address `--foxglove` listens on when given without one: loopback, Foxglove's port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// How long the end of a run waits for the view's thread.
const STOP_TIMEOUT: Duration = Duration::from_millis(100);

/// The vehicle as the view draws it: the config's sensors, geometry and boxes.
pub fn rig(config: &Config) -> Rig {
    Rig {
        sensors: config
            .sensors
            .iter()
            .map(|s| (s.id.clone(), s.kind, s.extrinsics.vehicle_from_sensor()))
            .collect(),
        geometry: config.perception.geometry,
        zones: config.perception.zones,
    }
}

/// An output sink that also feeds the live view (wrapping the tick's output sink).
pub struct LiveViewSink<S: OutputSink> {
    inner: S,
    server: LiveServer,
    feed: LiveFeed,
    channels: Vec<String>,
    /// The inner sink keeps the inputs' bytes too (a record): the view gets copies.
    inner_takes_inputs: bool,
    unknown_channel: u64,
}

impl<S: OutputSink> LiveViewSink<S> {
    /// Starts the view's server on `addr` (bound before this returns); `inner_takes_inputs`
    /// when `inner` keeps the inputs it is given (the run's record).
    pub fn start(
        inner: S,
        addr: SocketAddr,
        config: &Config,
        inner_takes_inputs: bool,
    ) -> Result<Self, DaemonError> {
        let channels = config.bus.run_channels();
        let (server, feed) =
            LiveServer::start(rig(config), LiveOptions::new(addr, channels.clone())).map_err(
                |e| DaemonError::Setup {
                    what: format!("{e}: {}", source_text(&e)),
                },
            )?;
        if !server.local_addr().ip().is_loopback() {
            tracing::warn!(addr = %server.local_addr(), "the Foxglove live view listens beyond this host");
        }
        tracing::info!(addr = %server.local_addr(), "Foxglove live view listening");
        Ok(Self {
            inner,
            server,
            feed,
            channels,
            inner_takes_inputs,
            unknown_channel: 0,
        })
    }

    /// Where clients connect.
    pub fn local_addr(&self) -> SocketAddr {
        self.server.local_addr()
    }

    /// Stops the view and returns the inner sink and the view's final counters.
    pub fn finish(self) -> (S, LiveStats) {
        let Self { inner, server, .. } = self;
        (inner, server.finish(STOP_TIMEOUT))
    }
}

fn source_text(e: &dyn std::error::Error) -> String {
    e.source().map(|s| s.to_string()).unwrap_or_default()
}

impl<S: OutputSink> OutputSink for LiveViewSink<S> {
    fn publish(&mut self, utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        let r = self.inner.publish(utime_us, channel, data);
        match self.channels.iter().position(|c| c == channel) {
            Some(i) => self.feed.send_copy(utime_us, i, data),
            None => self.unknown_channel += 1,
        }
        r
    }

    fn record_input(&mut self, recv_us: i64, class: ChannelClass, data: Vec<u8>) {
        let idx = match class {
            ChannelClass::SensorPoints => 0,
            ChannelClass::EgoState => 1,
            ChannelClass::OwnOutput | ChannelClass::Unknown => {
                return self.inner.record_input(recv_us, class, data)
            }
        };
        if self.inner_takes_inputs {
            self.feed.send_copy(recv_us, idx, &data);
            self.inner.record_input(recv_us, class, data);
        } else {
            self.feed.send(recv_us, idx, data);
        }
    }

    fn view_drops(&self) -> ViewDrops {
        let s = self.feed.stats();
        ViewDrops {
            queue: s.queue_dropped + self.unknown_channel,
            clients: s.client_dropped,
        }
    }
}
