//! Live mode: the receive thread on LCM feeding the hand-over queues, drained by the
//! [`TickLoop`] on absolute CLOCK_MONOTONIC deadlines; a prompt stop on SIGINT/SIGTERM (the
//! receive thread is given at most [`RECEIVER_JOIN_TIMEOUT`]).

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::bus::{spawn_receiver, HandOver, LcmSink};
use crate::bus::{udpm_endpoint, Witness};
use crate::config::Config;
use crate::error::DaemonError;
use crate::input::{InputCounters, InputCounts, InputDecoder};
use crate::output::OutputSink;
use crate::output::Telemetry;
use crate::output::{LiveViewSink, RecordSummary, RecordingSink};
use crate::run::StopSignal;
use crate::run::TickStart;
use crate::run::{Clock, MonotonicClock};
use crate::run::{InputSource, RealTime, Slot, TickLoop};
use crate::stages::{Models, Pipeline, TickCounts};

/// What a finished run reports.
#[derive(Debug)]
pub struct RunReport {
    /// Timing histograms.
    pub telemetry: Telemetry,
    /// Receive-side counters.
    pub input: InputCounts,
    /// Tick-side counters.
    pub ticks: TickCounts,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// The run's record, if one was written.
    pub record: Option<RecordSummary>,
    /// The live Foxglove view's final counters, if it ran.
    pub foxglove: Option<gvf_foxglove::live::LiveStats>,
}

/// What a live run writes or serves besides the bus.
#[derive(Debug, Clone, Copy, Default)]
pub struct LiveOutputs<'a> {
    /// Write the run's record there ([`crate::output`]).
    pub record: Option<&'a Path>,
    /// Serve the live Foxglove view there.
    pub foxglove: Option<SocketAddr>,
}

/// Refuse a multicast URL with a TTL above 0 unless the config allows it.
pub fn check_bus_policy(url: &str, config: &Config) -> Result<(), DaemonError> {
    if !url.starts_with("udpm://") || config.bus.allow_nonzero_ttl {
        return Ok(());
    }
    // liblcm takes the last of repeated options: so does the policy.
    let ttl = url
        .split(['?', '&'])
        .skip(1)
        .filter_map(|kv| kv.strip_prefix("ttl="))
        .last()
        .map(|v| v.parse::<u32>());
    match ttl {
        None | Some(Ok(0)) => Ok(()),
        Some(Ok(n)) => Err(DaemonError::BusPolicy {
            url: url.into(),
            reason: format!("ttl={n} lets multicast leave this host; set bus.allow_nonzero_ttl = true to allow it"),
        }),
        Some(Err(_)) => Err(DaemonError::BusPolicy {
            url: url.into(),
            reason: "ttl is not a number".into(),
        }),
    }
}

/// How long the tick thread waits for the receive thread at stop before leaving it behind
/// (it is then mid-callback on a large message; the process exits anyway).
pub const RECEIVER_JOIN_TIMEOUT: Duration = Duration::from_millis(100);

/// The live loop's input: the hand-over queues the receive thread fills, drained at the top
/// of each tick. Also feeds the loop benchmark (which fills the hand-over from a log).
pub struct HandOverSource<'a> {
    handover: &'a HandOver,
    /// The last tick that drained the hand-over: a message that reached it only afterwards is
    /// stamped after that tick (`InputMsg::stamp_after`), so whichever tick takes a message, a
    /// replay of the record gives it to the same one.
    drained_at_us: i64,
    end_us: Option<i64>,
}

impl<'a> HandOverSource<'a> {
    /// Drain `handover` for a loop whose first tick is due at `start_us`, until the first tick
    /// due at or after `end_us`.
    pub fn new(
        handover: &'a HandOver,
        config: &Config,
        start_us: i64,
        end_us: Option<i64>,
    ) -> Self {
        Self {
            handover,
            drained_at_us: start_us - config.period_us(),
            end_us,
        }
    }
}

impl InputSource for HandOverSource<'_> {
    fn slot(&mut self, start: &TickStart) -> Slot {
        if self.end_us.is_some_and(|end| start.scheduled_us >= end) {
            Slot::End
        } else {
            Slot::Run
        }
    }

    fn feed(&mut self, now_us: i64, pipeline: &mut Pipeline) -> Result<(), DaemonError> {
        for mut msg in self.handover.drain() {
            msg.stamp_after(self.drained_at_us);
            pipeline.push_input(msg);
        }
        self.drained_at_us = now_us;
        Ok(())
    }
}

/// Run live on the bus at `url` ([`crate::bus::bus_url`]) until `stop`, with the record and
/// the live view `outputs` asks for.
pub fn run_live(
    config: &Config,
    url: &str,
    models: Models,
    stop: Arc<StopSignal>,
    outputs: LiveOutputs<'_>,
) -> Result<RunReport, DaemonError> {
    let record = outputs.record;
    let clock = Arc::new(MonotonicClock::new());
    let counters = Arc::new(InputCounters::default());
    let decoder = InputDecoder::new(config, counters.clone());
    let handover = HandOver::new(
        config.sensors.len(),
        config.tick.input_queue_capacity,
        config.tick.input_queue_max_points,
    );
    let mut pipeline = Pipeline::new(config, models)?;
    pipeline.recycle_clouds_to(decoder.cloud_recycler());
    let lcm_sink = LcmSink::new(url)?;
    let mut sink = match (record, outputs.foxglove) {
        (Some(path), None) => LiveSink::Recording(RecordingSink::create(lcm_sink, path, config)?),
        (None, None) => LiveSink::Bus(lcm_sink),
        (None, Some(addr)) => LiveSink::View(LiveViewSink::start(lcm_sink, addr, config, false)?),
        (Some(path), Some(addr)) => LiveSink::ViewRecording(LiveViewSink::start(
            RecordingSink::create(lcm_sink, path, config)?,
            addr,
            config,
            true,
        )?),
    };
    // The receive thread keeps the inputs' bytes for the record and the view.
    let keep_bytes = record.is_some() || outputs.foxglove.is_some();
    let witness = open_witness(url);
    let receiver = spawn_receiver(
        url.to_owned(),
        decoder.clone(),
        handover.clone(),
        clock.clone(),
        stop.clone(),
        keep_bytes,
        config.bus.lcm_queue_messages,
        witness.as_ref().map(Witness::inode),
    )?;
    // The witness stops after the receive thread (its own signal), so what the receiver hands
    // on while stopping is witnessed too.
    let witness_stop = Arc::new(StopSignal::new());
    let witness = witness.and_then(|w| match w.spawn(decoder, witness_stop.clone()) {
        Ok(thread) => Some(thread),
        Err(e) => {
            tracing::warn!(error = %e, "bus witness not started: msgs_undelivered stays 0");
            None
        }
    });

    let period_us = config.period_us();
    let start_us = (clock.now_us() / period_us + 1) * period_us;
    let mut telemetry = Telemetry::new();
    tracing::info!(
        rate_hz = config.tick.rate_hz,
        url = %url,
        "ticking"
    );
    let mut source = HandOverSource::new(&handover, config, start_us, None);
    let totals = TickLoop {
        config,
        pipeline: &mut pipeline,
        clock: &*clock,
        stop: &stop,
        real_time: Some(RealTime {
            counters: &counters,
        }),
        events: Some(&counters),
    }
    .run(start_us, 0, &mut source, sink.as_dyn(), &mut telemetry)?;
    stop.request();
    join_bounded(receiver, RECEIVER_JOIN_TIMEOUT);
    witness_stop.request();
    let witness_ran = witness.is_some();
    if let Some(w) = witness {
        join_bounded(w, RECEIVER_JOIN_TIMEOUT);
    }
    let input = counters.snapshot();
    if witness_ran && input.decoded_unwitnessed() > 0 {
        tracing::warn!(
            decoded_unwitnessed = input.decoded_unwitnessed(),
            witness_drops = input.witness_dropped,
            "the bus witness missed input messages that were decoded (at start-up, by its own \
             socket's drops, or sent to liblcm's socket by another route than the group, e.g. \
             unicast to the port): undelivered is a lower bound"
        );
    }
    let (recording, foxglove) = match sink {
        LiveSink::Bus(_) => (None, None),
        LiveSink::Recording(r) => (Some(r), None),
        LiveSink::View(v) => (None, Some(v.finish().1)),
        LiveSink::ViewRecording(v) => {
            let (r, stats) = v.finish();
            (Some(r), Some(stats))
        }
    };
    let record = match recording {
        Some(r) => {
            let (_, summary) = r.finish()?;
            if summary.dropped > 0 {
                tracing::warn!(
                    dropped = summary.dropped,
                    "the record is incomplete (its writer fell behind): a replay of it will not reproduce the run"
                );
            }
            Some(summary)
        }
        None => None,
    };
    Ok(RunReport {
        telemetry,
        input,
        ticks: pipeline.counts(),
        deadline_misses: totals.deadline_misses,
        record,
        foxglove,
    })
}

/// The bus witness for a `udpm://` bus; `None` for other providers or when its socket cannot
/// be opened (then `msgs_undelivered` stays 0).
fn open_witness(url: &str) -> Option<Witness> {
    if !url.starts_with("udpm://") {
        return None;
    }
    let Some((group, port)) = udpm_endpoint(url) else {
        tracing::warn!(%url, "no bus witness for this udpm URL form: msgs_undelivered stays 0");
        return None;
    };
    Witness::open(group, port)
        .map_err(|e| tracing::warn!(error = %e, %url, "bus witness socket not opened: msgs_undelivered stays 0"))
        .ok()
}

/// The live outputs: the bus, and the run's record and the live view if asked for.
enum LiveSink {
    Bus(LcmSink),
    Recording(RecordingSink<LcmSink>),
    View(LiveViewSink<LcmSink>),
    ViewRecording(LiveViewSink<RecordingSink<LcmSink>>),
}

impl LiveSink {
    fn as_dyn(&mut self) -> &mut dyn OutputSink {
        match self {
            LiveSink::Bus(s) => s,
            LiveSink::Recording(s) => s,
            LiveSink::View(s) => s,
            LiveSink::ViewRecording(s) => s,
        }
    }
}

/// Join `thread` if it ends within `timeout`; otherwise leave it running (detached).
fn join_bounded(thread: JoinHandle<()>, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    while !thread.is_finished() {
        if Instant::now() >= deadline {
            tracing::warn!(
                timeout_ms = timeout.as_millis() as u64,
                "receive-side thread still busy at stop; not waiting for it"
            );
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = thread.join();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_policy_refuses_ttl_above_zero() {
        let c = Config::default();
        assert!(check_bus_policy("udpm://239.255.76.67:7667?ttl=0", &c).is_ok());
        assert!(check_bus_policy("udpm://239.255.76.67:7667", &c).is_ok());
        assert!(check_bus_policy("memq://", &c).is_ok());
        let e =
            check_bus_policy("udpm://239.255.76.67:7667?recv_buf_size=1&ttl=1", &c).unwrap_err();
        assert!(e.to_string().contains("allow_nonzero_ttl"));
        assert!(check_bus_policy("udpm://239.255.76.67:7667?ttl=0&ttl=1", &c).is_err());
        assert!(check_bus_policy("udpm://239.255.76.67:7667?ttl=1&ttl=0", &c).is_ok());
        let mut allow = Config::default();
        allow.bus.allow_nonzero_ttl = true;
        assert!(check_bus_policy("udpm://239.255.76.67:7667?ttl=1", &allow).is_ok());
    }
}
