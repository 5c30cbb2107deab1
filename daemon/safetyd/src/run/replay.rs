//! Replay mode ([`run_replay`]): ticks driven from log time, their outputs written to OUT as whole
//! LCM events stamped with the tick time; the same input gives a byte-identical OUT.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use msg_types::log::{LogEvent, LogReader, LogWriter};

use crate::config::Config;
use crate::error::DaemonError;
use crate::input::{InputCounters, InputDecoder};
use crate::output::LogSink;
use crate::output::Telemetry;
use crate::output::{refuse_same_file, PartialOutput};
use crate::run::MockClock;
use crate::run::RunReport;
use crate::run::StopSignal;
use crate::run::{survey, Anchor};
use crate::run::{InputSource, Slot, TickLoop};
use crate::run::{Schedule, TickStart};
use crate::stages::{Models, Pipeline, TickOutputs};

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
///
/// Every input event is received at its log `utime`; tick k runs at `anchor + k·period` with
/// exactly the events received up to then. `monitor_stats_t` (timing telemetry) is not written.
///
/// A silent stretch of the log longer than `tick.replay_max_gap_s` is not ticked through: the
/// replay resumes at the next event (so a bogus far-future stamp cannot make it run for ever).
///
/// Anchor: if the input holds the daemon's own `ACC_COMMAND`s (a log recorded from a live run), the
/// first one fixes the tick grid and tick number, and between the first and the last of them only
/// the ticks that have one run: a slot the live run skipped (a deadline miss) is skipped again, so
/// the replay reproduces that run's ticks (record == resim, exact for the daemon's own record,
/// [`crate::output`]); otherwise the first input event's time is tick 0.
pub fn run_replay(
    config: &Config,
    models: Models,
    opts: &ReplayOptions,
    stop: Arc<StopSignal>,
) -> Result<RunReport, DaemonError> {
    refuse_same_file(&opts.input, &opts.output)?;
    let survey = survey(&opts.input, config)?;
    survey.check(&opts.input, config)?;
    survey.warn_damage(&opts.input);
    let counters = Arc::new(InputCounters::default());
    let decoder = InputDecoder::new(config, counters.clone());
    let anchor = survey.anchor;
    let mut partial = PartialOutput::create(&opts.output)?;
    let mut sink = LogSink {
        writer: LogWriter::new(BufWriter::with_capacity(1 << 16, partial.take_file())),
    };
    let mut pipeline = Pipeline::new(config, models)?;
    pipeline.recycle_clouds_to(decoder.cloud_recycler());
    let mut telemetry = Telemetry::new();
    let mut misses = 0;
    if let Some(anchor) = &anchor {
        let clock = MockClock::new(anchor.start_us);
        let mut source = LogSource {
            path: &opts.input,
            reader: LogReader::open(&opts.input).map_err(|source| DaemonError::OpenInput {
                path: opts.input.clone(),
                source,
            })?,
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
            events: Some(&counters),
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
    if pipeline.counts().publish_errors > 0 {
        return Err(write_err(std::io::Error::other(format!(
            "{} output events could not be written",
            pipeline.counts().publish_errors
        ))));
    }
    let file = sink
        .writer
        .into_inner()
        .and_then(|w| w.into_inner().map_err(|e| e.into_error()))
        .map_err(write_err)?;
    partial.commit(file)?;
    Ok(RunReport {
        telemetry,
        input: counters.snapshot(),
        ticks: pipeline.counts(),
        deadline_misses: misses,
        record: None,
        foxglove: None,
    })
}
