//! The one tick driver of every mode: a fixed-rate [`Schedule`] on a [`Clock`], each tick fed by
//! an [`InputSource`] (the live hand-over queues, a log, a simulator) and run through the
//! [`Pipeline`]; live runs add the real-time parts (warm-up, spin, jitter, `monitor_stats_t`),
//! live runs and replays the [`EventLog`].

use std::time::Instant;

use msg_types::{LcmMessage, MonitorStats};

use crate::config::Config;
use crate::error::DaemonError;
use crate::input::InputCounters;
use crate::output::fill_monitor_stats;
use crate::output::OutputSink;
use crate::output::Telemetry;
use crate::run::Clock;
use crate::run::EventLog;
use crate::run::StopSignal;
use crate::run::{Schedule, TickStart};
use crate::stages::{Pipeline, TickContext, TickOutputs};

/// What the loop does with a slot the schedule gave it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// Run the tick.
    Run,
    /// Leave the slot out (its inputs wait for the next tick that runs).
    Skip,
    /// End the loop before this tick.
    End,
}

/// Where a tick loop's inputs come from, and what it does between ticks.
pub trait InputSource {
    /// Before the loop waits for the slot due at `schedule.next_deadline_us()`: may move the
    /// schedule forward ([`Schedule::skip_to`]); `false` ends the loop.
    fn before_wait(&mut self, _schedule: &mut Schedule) -> Result<bool, DaemonError> {
        Ok(true)
    }

    /// Whether the slot the schedule gave runs.
    fn slot(&mut self, _start: &TickStart) -> Slot {
        Slot::Run
    }

    /// Hand the pipeline every input received up to the tick time `now_us`.
    fn feed(&mut self, now_us: i64, pipeline: &mut Pipeline) -> Result<(), DaemonError>;

    /// After the tick has published `outputs`; `false` ends the loop.
    fn after_tick(
        &mut self,
        _now_us: i64,
        _outputs: &TickOutputs,
        _telemetry: &mut Telemetry,
    ) -> Result<bool, DaemonError> {
        Ok(true)
    }
}

/// The parts of a loop on the real clock: what a replay or a simulation on a mock clock leaves
/// out (their time jumps from deadline to deadline).
#[derive(Debug, Clone, Copy)]
pub struct RealTime<'a> {
    /// Receive-side counters, for `monitor_stats_t` every stats period.
    pub counters: &'a InputCounters,
}

/// What the tick loop counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopTotals {
    /// Deadline misses (late starts and skipped slots), as [`Schedule::misses`].
    pub deadline_misses: u64,
    /// Ticks whose compute ran past the end of their own slot.
    pub overruns: u64,
}

/// One thread, absolute deadlines, the tick clock read once per tick: the driver of live runs,
/// replays, the closed-loop demo and the loop benchmark.
pub struct TickLoop<'a> {
    /// The validated configuration.
    pub config: &'a Config,
    /// The stages.
    pub pipeline: &'a mut Pipeline,
    /// The tick clock (monotonic live, a mock clock for replays and simulations).
    pub clock: &'a dyn Clock,
    /// Ends the loop; wakes a tick waiting for its deadline.
    pub stop: &'a StopSignal,
    /// `Some` on the real clock (live runs, the loop benchmark).
    pub real_time: Option<RealTime<'a>>,
    /// `Some` to log the run's state changes ([`EventLog`]) with these receive-side counters
    /// (live runs and replays; the health line only on the real clock).
    pub events: Option<&'a InputCounters>,
}

impl TickLoop<'_> {
    /// Tick from `start_us` (tick number `first_tick`) until a stop request or the source ends
    /// the loop.
    pub fn run(
        &mut self,
        start_us: i64,
        first_tick: i64,
        source: &mut dyn InputSource,
        sink: &mut dyn OutputSink,
        telemetry: &mut Telemetry,
    ) -> Result<LoopTotals, DaemonError> {
        let config = self.config;
        let period_us = config.period_us();
        let late_us = (config.tick.late_threshold_ms * 1e3).round() as i64;
        let mut schedule = Schedule::new(start_us, period_us, first_tick, late_us);
        let stats_period_us = (config.telemetry.stats_period_s * 1e6).round() as i64;
        let mut next_stats_us = start_us + stats_period_us;
        let mut stats = MonitorStats::default();
        let mut stats_buf = Vec::with_capacity(256);
        let mut overruns = 0;
        let mut events = self
            .events
            .map(|c| (EventLog::new(config, self.real_time.is_some()), c));
        let (warm_up_lead_us, spin_lead_us) = match self.real_time {
            Some(_) => (
                (config.tick.warm_up_lead_ms * 1e3).round() as i64,
                config.spin_lead_us(),
            ),
            None => (0, 0),
        };
        loop {
            if !source.before_wait(&mut schedule)? {
                break;
            }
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
            match source.slot(&start) {
                Slot::Run => {}
                Slot::Skip => continue,
                Slot::End => break,
            }
            let ctx = TickContext {
                tick: start.tick,
                now_us: start.scheduled_us,
            };
            if self.real_time.is_some() {
                telemetry.record_jitter(start.actual_us - start.scheduled_us);
            }
            source.feed(ctx.now_us, self.pipeline)?;
            if let Some(rt) = self.real_time {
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
                        &rt.counters.snapshot(),
                        &self.pipeline.counts(),
                        schedule.misses(),
                        sink.view_drops(),
                        telemetry.take_interval(),
                        &mut stats,
                    );
                    stats_buf.clear();
                    stats.encode_into(&mut stats_buf);
                    let _ = sink.publish(ctx.now_us, &config.bus.monitor_stats_channel, &stats_buf);
                }
            } else {
                let t = Instant::now();
                self.pipeline.tick(&ctx, sink, None, telemetry);
                telemetry.record_tick_compute(t.elapsed().as_micros() as i64);
            }
            if let Some((log, counters)) = events.as_mut() {
                log.after_tick(ctx.now_us, self.pipeline, counters);
                if log.health_due(ctx.now_us) {
                    log.health(
                        ctx.now_us,
                        &self.pipeline.counts(),
                        &counters.snapshot(),
                        schedule.misses(),
                        telemetry,
                    );
                }
            }
            if !source.after_tick(ctx.now_us, self.pipeline.outputs(), telemetry)? {
                break;
            }
        }
        Ok(LoopTotals {
            deadline_misses: schedule.misses(),
            overruns,
        })
    }
}
