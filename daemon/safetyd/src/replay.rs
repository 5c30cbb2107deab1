//! Replay mode: ticks driven from log time. Every input event is received at its log `utime`;
//! tick k runs at `anchor + k·period` with exactly the events received up to then, and its
//! outputs are written to OUT as whole LCM events stamped with the tick time. The same input
//! gives a byte-identical OUT. `monitor_stats_t` (timing telemetry) is not written.
//!
//! A silent stretch of the log longer than `tick.replay_max_gap_s` is not ticked through: the
//! replay resumes at the next event (so a bogus far-future stamp cannot make it run for ever).
//!
//! Anchor: if the input holds the daemon's own `ACC_COMMAND`s (a log recorded from a live run),
//! the first one fixes the tick grid and tick number, and between the first and the last of
//! them only the ticks that have one run: a slot the live run skipped (a deadline miss) is
//! skipped again, so the replay reproduces that run's ticks (record == resim, exact for the
//! daemon's own record, [`crate::record`]); otherwise the first input event's time is tick 0.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use msg_types::log::{LogEvent, LogReader, LogWriter};
use msg_types::{AccCommand, LcmMessage};

use crate::clock::MockClock;
use crate::config::Config;
use crate::error::DaemonError;
use crate::input::{ChannelClass, InputCounters, InputDecoder};
use crate::live::RunReport;
use crate::pipeline::{Models, Pipeline, TickOutputs};
use crate::schedule::{Schedule, TickStart};
use crate::sink::LogSink;
use crate::stop::StopSignal;
use crate::telemetry::Telemetry;
use crate::tick_loop::{InputSource, Slot, TickLoop};

/// Replay options.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Input log.
    pub input: PathBuf,
    /// Output log (created or truncated).
    pub output: PathBuf,
    /// Pace log time at this multiple of real time; `None` = as fast as possible.
    pub speed: Option<f64>,
}

/// Where the replay's tick grid starts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Anchor {
    /// Time of the first tick, µs.
    pub start_us: i64,
    /// Its tick number.
    pub tick: i64,
    /// Time of the last event of the log, µs.
    pub last_us: i64,
    /// Tick numbers of the log's `ACC_COMMAND`s, ascending (empty: no commands).
    pub ran_ticks: Vec<i64>,
}

impl Anchor {
    /// Whether tick `tick` ran in the recorded run (always, outside its commands' span).
    /// `cursor` walks `ran_ticks` as the replay's ticks ascend.
    fn ran(&self, tick: i64, cursor: &mut usize) -> bool {
        let (Some(&first), Some(&last)) = (self.ran_ticks.first(), self.ran_ticks.last()) else {
            return true;
        };
        if tick < first || tick > last {
            return true;
        }
        while self.ran_ticks.get(*cursor).is_some_and(|&t| t < tick) {
            *cursor += 1;
        }
        self.ran_ticks.get(*cursor) == Some(&tick)
    }
}

/// The input log could not be read before the run (opening it, or the anchor pass).
fn open_err(path: &Path) -> impl FnOnce(std::io::Error) -> DaemonError + '_ {
    move |source| DaemonError::OpenInput {
        path: path.to_path_buf(),
        source,
    }
}

/// First pass over the log: the anchor (see the module docs). `None` for a log with no input
/// and no ACC_COMMAND.
pub fn find_anchor(
    path: &Path,
    config: &Config,
    decoder: &InputDecoder,
) -> Result<Option<Anchor>, DaemonError> {
    let mut reader = LogReader::open(path).map_err(open_err(path))?;
    let mut ev = LogEvent::default();
    let mut first_input: Option<i64> = None;
    let mut first_cmd: Option<(i64, i64)> = None;
    let mut ran_ticks = Vec::new();
    let mut last_us = i64::MIN;
    while reader.next_into(&mut ev).map_err(open_err(path))? {
        last_us = last_us.max(ev.utime);
        if ev.channel == config.bus.acc_command_channel {
            if let Ok(cmd) = AccCommand::decode(&ev.data) {
                first_cmd.get_or_insert((cmd.utime, cmd.tick));
                ran_ticks.push(cmd.tick);
            }
        }
        if first_input.is_none()
            && matches!(
                decoder.classify(&ev.channel),
                ChannelClass::SensorPoints | ChannelClass::EgoState
            )
        {
            first_input = Some(ev.utime);
        }
    }
    Ok(match (first_cmd, first_input) {
        (Some((start_us, tick)), _) => {
            ran_ticks.sort_unstable();
            ran_ticks.dedup();
            Some(Anchor {
                start_us,
                tick,
                last_us,
                ran_ticks,
            })
        }
        (None, Some(start_us)) => Some(Anchor {
            start_us,
            tick: 0,
            last_us,
            ran_ticks,
        }),
        (None, None) => None,
    })
}

/// The replay's input: the log's events, each received at its log time, on the anchor's grid.
struct LogSource<'a> {
    path: &'a Path,
    reader: LogReader<File>,
    ev: LogEvent,
    have_ev: bool,
    decoder: &'a InputDecoder,
    anchor: &'a Anchor,
    max_gap_us: i64,
    /// Time of the last event fed in.
    last_fed_us: i64,
    ran_cursor: usize,
    speed: Option<f64>,
    wall_start: Instant,
    stop: &'a StopSignal,
}

impl LogSource<'_> {
    fn advance(&mut self) -> Result<(), DaemonError> {
        self.have_ev =
            self.reader
                .next_into(&mut self.ev)
                .map_err(|source| DaemonError::ReadInput {
                    path: self.path.to_path_buf(),
                    source,
                })?;
        Ok(())
    }
}

impl InputSource for LogSource<'_> {
    fn before_wait(&mut self, schedule: &mut Schedule) -> Result<bool, DaemonError> {
        let next = schedule.next_deadline_us();
        if !self.have_ev {
            // Tick up to the last event of the log, no further.
            return Ok(next <= self.last_fed_us.min(self.anchor.last_us));
        }
        if self.ev.utime > next.saturating_add(self.max_gap_us)
            && next > self.last_fed_us.saturating_add(self.max_gap_us)
        {
            // A silent stretch longer than the limit: resume at the next event.
            schedule.skip_to(self.ev.utime);
        }
        Ok(true)
    }

    fn slot(&mut self, start: &TickStart) -> Slot {
        if self.anchor.ran(start.tick, &mut self.ran_cursor) {
            Slot::Run
        } else {
            // A slot the recorded run skipped: its inputs wait for the next tick, as live.
            Slot::Skip
        }
    }

    fn feed(&mut self, now_us: i64, pipeline: &mut Pipeline) -> Result<(), DaemonError> {
        while self.have_ev && self.ev.utime <= now_us {
            if let Some(msg) = self
                .decoder
                .decode(&self.ev.channel, &self.ev.data, self.ev.utime)
            {
                pipeline.push_input(msg);
            }
            self.last_fed_us = self.last_fed_us.max(self.ev.utime);
            self.advance()?;
        }
        Ok(())
    }

    fn after_tick(
        &mut self,
        now_us: i64,
        _outputs: &TickOutputs,
        _telemetry: &mut Telemetry,
    ) -> Result<bool, DaemonError> {
        if let Some(speed) = self.speed.filter(|s| s.is_finite() && *s > 0.0) {
            let due =
                Duration::from_secs_f64((now_us - self.anchor.start_us) as f64 * 1e-6 / speed);
            if let Some(wait) = due.checked_sub(self.wall_start.elapsed()) {
                self.stop.wait_for(wait);
            }
        }
        Ok(true)
    }
}

/// Replay `opts.input` into `opts.output` until the end of the log or `stop`.
pub fn run_replay(
    config: &Config,
    models: Models,
    opts: &ReplayOptions,
    stop: Arc<StopSignal>,
) -> Result<RunReport, DaemonError> {
    let counters = Arc::new(InputCounters::default());
    let decoder = InputDecoder::new(config, counters.clone());
    let anchor = find_anchor(&opts.input, config, &decoder)?;
    let file = File::create(&opts.output).map_err(|source| DaemonError::CreateOutput {
        path: opts.output.clone(),
        source,
    })?;
    let mut sink = LogSink {
        writer: LogWriter::new(BufWriter::with_capacity(1 << 16, file)),
    };
    let mut pipeline = Pipeline::new(config, models)?;
    pipeline.recycle_clouds_to(decoder.cloud_recycler());
    let mut telemetry = Telemetry::new();
    let mut misses = 0;
    if let Some(anchor) = &anchor {
        let clock = MockClock::new(anchor.start_us);
        let mut source = LogSource {
            path: &opts.input,
            reader: LogReader::open(&opts.input).map_err(open_err(&opts.input))?,
            ev: LogEvent::default(),
            have_ev: false,
            decoder: &decoder,
            anchor,
            max_gap_us: (config.tick.replay_max_gap_s * 1e6).round() as i64,
            last_fed_us: anchor.start_us,
            ran_cursor: 0,
            speed: opts.speed,
            wall_start: Instant::now(),
            stop: &stop,
        };
        source.advance()?;
        misses = TickLoop {
            config,
            pipeline: &mut pipeline,
            clock: &clock,
            stop: &stop,
            real_time: None,
        }
        .run(
            anchor.start_us,
            anchor.tick,
            &mut source,
            &mut sink,
            &mut telemetry,
        )?
        .deadline_misses;
    }
    let write_err = |source| DaemonError::WriteOutput {
        path: opts.output.clone(),
        source,
    };
    sink.writer.flush().map_err(write_err)?;
    if pipeline.counts().publish_errors > 0 {
        return Err(write_err(std::io::Error::other(format!(
            "{} output events could not be written",
            pipeline.counts().publish_errors
        ))));
    }
    Ok(RunReport {
        telemetry,
        input: counters.snapshot(),
        ticks: pipeline.counts(),
        deadline_misses: misses,
        record: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_recorded_ticks_run_inside_the_commands_span() {
        let a = Anchor {
            start_us: 0,
            tick: 5,
            last_us: 0,
            ran_ticks: vec![5, 6, 8, 9],
        };
        let mut cursor = 0;
        let ran: Vec<i64> = (3..12).filter(|&t| a.ran(t, &mut cursor)).collect();
        assert_eq!(ran, vec![3, 4, 5, 6, 8, 9, 10, 11]);
        let none = Anchor {
            ran_ticks: vec![],
            ..a
        };
        assert!((0..4).all(|t| none.ran(t, &mut 0)));
    }
}
