//! Live mode: the receive thread on LCM, the fixed-rate tick loop on absolute CLOCK_MONOTONIC
//! deadlines ([`TickLoop`], shared with the loop benchmark), `monitor_stats_t` every stats
//! period, and a prompt stop on SIGINT/SIGTERM: the stop request wakes a tick that waits for
//! its deadline, and the receive thread is given at most [`RECEIVER_JOIN_TIMEOUT`].

use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use msg_types::{LcmMessage, MonitorStats};

use crate::bus::{spawn_receiver, HandOver, LcmSink};
use crate::clock::{Clock, MonotonicClock};
use crate::config::Config;
use crate::error::DaemonError;
use crate::input::{InputCounters, InputCounts, InputDecoder};
use crate::lcm_witness::{udpm_endpoint, Witness};
use crate::monitor::fill_monitor_stats;
use crate::pipeline::{Models, Pipeline, TickContext, TickCounts};
use crate::record::{RecordSummary, RecordingSink};
use crate::schedule::Schedule;
use crate::sink::OutputSink;
use crate::stop::StopSignal;
use crate::telemetry::Telemetry;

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

/// What the tick loop counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopTotals {
    /// Deadline misses (late starts and skipped slots), as [`Schedule::misses`].
    pub deadline_misses: u64,
    /// Ticks whose compute ran past the end of their own slot.
    pub overruns: u64,
}

/// The tick side of a live run: one thread, absolute deadlines, the clock read once per tick,
/// inputs drained from the hand-over, `monitor_stats_t` every stats period. Shared by
/// [`run_live`] and the loop benchmark (which feeds the hand-over from a log instead of LCM).
pub struct TickLoop<'a> {
    /// The validated configuration.
    pub config: &'a Config,
    /// The stages.
    pub pipeline: &'a mut Pipeline,
    /// Inputs from the receive side.
    pub handover: &'a HandOver,
    /// Receive-side counters (for `monitor_stats_t`).
    pub counters: &'a InputCounters,
    /// The tick clock.
    pub clock: &'a dyn Clock,
    /// Ends the loop; wakes a tick waiting for its deadline.
    pub stop: &'a StopSignal,
}

impl TickLoop<'_> {
    /// Tick from `start_us` (on the period grid) until a stop request, or until the first tick
    /// due at or after `end_us`.
    pub fn run(
        &mut self,
        start_us: i64,
        end_us: Option<i64>,
        sink: &mut dyn OutputSink,
        telemetry: &mut Telemetry,
    ) -> LoopTotals {
        let config = self.config;
        let period_us = config.period_us();
        let late_us = (config.tick.late_threshold_ms * 1e3).round() as i64;
        let mut schedule = Schedule::new(start_us, period_us, 0, late_us);
        let stats_period_us = (config.telemetry.stats_period_s * 1e6).round() as i64;
        let mut next_stats_us = start_us + stats_period_us;
        let mut stats = MonitorStats::default();
        let mut stats_buf = Vec::with_capacity(256);
        let mut overruns = 0;
        // The last tick that drained the hand-over: a message that reached it only afterwards
        // is stamped after that tick (`InputMsg::stamp_after`), so whichever tick takes a
        // message, a replay of the record gives it to the same one.
        let mut drained_at_us = start_us - period_us;
        let warm_up_lead_us = (config.tick.warm_up_lead_ms * 1e3).round() as i64;
        let spin_lead_us = config.spin_lead_us();
        loop {
            if warm_up_lead_us > 0 {
                // Timing only: this clock read decides when to warm the caches, never an output.
                let warm_at_us = schedule.next_deadline_us() - warm_up_lead_us;
                if self.clock.now_us() < warm_at_us {
                    if self.clock.sleep_until_us_or_stop(warm_at_us, self.stop) {
                        break;
                    }
                    self.pipeline.warm_up();
                }
            }
            if spin_lead_us > 0 {
                // Timing only, like the warm-up: sleep to the last stretch, then spin to the
                // deadline so the tick starts on a thread that is already running.
                let deadline_us = schedule.next_deadline_us();
                let spin_at_us = deadline_us - spin_lead_us;
                if self.clock.now_us() < spin_at_us
                    && self.clock.sleep_until_us_or_stop(spin_at_us, self.stop)
                {
                    break;
                }
                self.clock.spin_until_us(deadline_us);
            }
            let Some(start) = schedule.wait_or_stop(self.clock, self.stop) else {
                break;
            };
            if end_us.is_some_and(|end| start.scheduled_us >= end) {
                break;
            }
            telemetry.record_jitter(start.actual_us - start.scheduled_us);
            for mut msg in self.handover.drain() {
                msg.stamp_after(drained_at_us);
                self.pipeline.push_input(msg);
            }
            drained_at_us = start.scheduled_us;
            let ctx = TickContext {
                tick: start.tick,
                now_us: start.scheduled_us,
            };
            self.pipeline.tick(&ctx, sink, Some(self.clock), telemetry);
            let done_us = self.clock.now_us();
            telemetry.record_tick_compute(done_us - start.actual_us);
            if done_us > start.scheduled_us + period_us {
                overruns += 1;
            }
            if start.missed > 0 {
                tracing::debug!(missed = start.missed, tick = start.tick, "deadline miss");
            }
            if ctx.now_us >= next_stats_us {
                next_stats_us +=
                    stats_period_us * ((ctx.now_us - next_stats_us) / stats_period_us + 1);
                fill_monitor_stats(
                    ctx.now_us,
                    &self.counters.snapshot(),
                    &self.pipeline.counts(),
                    schedule.misses(),
                    telemetry.take_interval(),
                    &mut stats,
                );
                stats_buf.clear();
                stats.encode_into(&mut stats_buf);
                let _ = sink.publish(ctx.now_us, &config.bus.monitor_stats_channel, &stats_buf);
            }
        }
        LoopTotals {
            deadline_misses: schedule.misses(),
            overruns,
        }
    }
}

/// Run live on the bus at `url` ([`crate::bus::bus_url`]) until `stop`; with `record`, write
/// the run's record there ([`crate::record`]).
pub fn run_live(
    config: &Config,
    url: &str,
    models: Models,
    stop: Arc<StopSignal>,
    record: Option<&Path>,
) -> Result<RunReport, DaemonError> {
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
    let mut sink = match record {
        Some(path) => LiveSink::Recording(RecordingSink::create(lcm_sink, path, config)?),
        None => LiveSink::Bus(lcm_sink),
    };
    let witness = open_witness(url);
    let receiver = spawn_receiver(
        url.to_owned(),
        decoder.clone(),
        handover.clone(),
        clock.clone(),
        stop.clone(),
        record.is_some(),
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
    let totals = TickLoop {
        config,
        pipeline: &mut pipeline,
        handover: &handover,
        counters: &counters,
        clock: &*clock,
        stop: &stop,
    }
    .run(start_us, None, sink.as_dyn(), &mut telemetry);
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
    let record = match sink {
        LiveSink::Recording(r) => {
            let (_, summary) = r.finish()?;
            if summary.dropped > 0 {
                tracing::warn!(
                    dropped = summary.dropped,
                    "the record is incomplete (its writer fell behind): a replay of it will not reproduce the run"
                );
            }
            Some(summary)
        }
        LiveSink::Bus(_) => None,
    };
    Ok(RunReport {
        telemetry,
        input,
        ticks: pipeline.counts(),
        deadline_misses: totals.deadline_misses,
        record,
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

/// The live outputs: the bus, or the bus and the run's record.
enum LiveSink {
    Bus(LcmSink),
    Recording(RecordingSink<LcmSink>),
}

impl LiveSink {
    fn as_dyn(&mut self) -> &mut dyn OutputSink {
        match self {
            LiveSink::Bus(s) => s,
            LiveSink::Recording(s) => s,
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
