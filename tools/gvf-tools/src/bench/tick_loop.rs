//! Loop benchmark of `gvf-tools bench loop`: the daemon's own fixed-rate tick loop
//! (`gvf_safetyd::run::TickLoop`) at a given rate on a recorded log, beside `cyclictest` (Debian
//! `rt-tests`) at the same interval and scheduling policy, run at the same time; optionally
//! writing the run's record as `run --record` does, or serving the live Foxglove view to a
//! subscriber as `run --foxglove` does.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use gvf_foxglove::live::client::{spawn_subscriber, Received};
use gvf_safetyd::bus::HandOver;
use gvf_safetyd::input::{InputCounters, InputDecoder, InputMsg};
use gvf_safetyd::output::Telemetry;
use gvf_safetyd::output::{FlushPolicy, LiveViewSink, OutputSink, RecordSummary, RecordingSink};
use gvf_safetyd::run::HandOverSource;
use gvf_safetyd::run::StopSignal;
use gvf_safetyd::run::{Clock, MonotonicClock};
use gvf_safetyd::run::{RealTime, TickLoop};
use gvf_safetyd::stages::{Models, Pipeline};
use gvf_safetyd::Config;
use msg_types::log::{LogEvent, LogReader};
use serde::Serialize;

use super::common::{daemon_config, pct, pct_header, pct_line, write_hgrm, ModelSet, Pct};

/// Nice value of the tick thread and of cyclictest (the systemd unit's `Nice=-5`).
pub const NICE: i32 = -5;
/// cyclictest histogram range, µs (later wake-ups are counted as overflows).
pub const CYCLICTEST_HIST_US: u64 = 10_000;

/// Publishes nothing; counts messages and bytes (the encode happens in `Pipeline::tick`).
#[derive(Debug, Default)]
pub struct CountingSink {
    /// Messages.
    pub messages: u64,
    /// Bytes.
    pub bytes: u64,
}

impl OutputSink for CountingSink {
    fn publish(&mut self, _utime_us: i64, _channel: &str, data: &[u8]) -> std::io::Result<()> {
        self.messages += 1;
        self.bytes += data.len() as u64;
        Ok(())
    }
}

/// cyclictest's own summary (µs).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Cyclictest {
    /// Command line.
    pub command: String,
    /// `# Total:`.
    pub total: u64,
    /// `# Min Latencies:`.
    pub min_us: u64,
    /// `# Avg Latencies:`.
    pub avg_us: u64,
    /// `# Max Latencies:`.
    pub max_us: u64,
    /// `# Histogram Overflows:` (wake-ups later than the histogram range).
    pub overflows: u64,
    /// p99 from its 1 µs histogram (overflows count as beyond the range).
    pub p99_us: u64,
    /// p99.9 from its histogram.
    pub p999_us: u64,
    /// File with cyclictest's full output.
    pub output_file: PathBuf,
}

/// One loop run.
#[derive(Debug, Clone, Serialize)]
pub struct LoopResult {
    /// e.g. "radar 20 Hz".
    pub label: String,
    /// Log played.
    pub log: PathBuf,
    /// Tick rate.
    pub rate_hz: f64,
    /// Wall time of the run, s.
    pub duration_s: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Deadline misses as the daemon counts them (late threshold below).
    pub deadline_misses: u64,
    /// Late threshold, ms: min(10 ms default, half a period).
    pub late_threshold_ms: f64,
    /// Ticks that ended after the next tick's deadline.
    pub overruns: u64,
    /// Tick compute, µs.
    pub tick_compute_us: Pct,
    /// Wake-up jitter (actual − scheduled start), µs.
    pub jitter_us: Pct,
    /// Per-stage, µs.
    pub stages_us: Vec<(String, Pct)>,
    /// Input messages fed, clouds among them, largest cloud.
    pub messages_fed: u64,
    /// Largest cloud fed, points.
    pub max_cloud_points: usize,
    /// Messages dropped by the hand-over or the latch.
    pub dropped: u64,
    /// Fail-safe entries (a sign of starved inputs).
    pub fail_safe_entries: u64,
    /// cyclictest beside it.
    pub cyclictest: Option<Cyclictest>,
    /// The run's record, when the variant writes one.
    pub record: Option<RecordRun>,
    /// The live view, when the variant serves one.
    pub foxglove: Option<FoxgloveRun>,
    /// Where the `.hgrm` files are.
    pub hgrm_dir: PathBuf,
}

/// What the record writer of a recording run did.
#[derive(Debug, Clone, Serialize)]
pub struct RecordRun {
    /// Timed flush interval, ms (`None`: flushed only when its 1 MiB buffer is full).
    pub flush_interval_ms: Option<u64>,
    /// `fdatasync` after every this many flushes (0 = never).
    pub sync_every_flushes: u32,
    /// Record file size at the end, bytes (the file is deleted after the run).
    pub bytes: u64,
    /// Events written.
    pub events: u64,
    /// Events dropped (writer behind).
    pub dropped: u64,
    /// Timed flushes that wrote something.
    pub flushes: u64,
    /// Longest timed flush, µs.
    pub flush_max_us: u64,
    /// `fdatasync` calls.
    pub syncs: u64,
    /// Longest `fdatasync`, µs.
    pub sync_max_us: u64,
    /// Mean `fdatasync`, µs.
    pub sync_mean_us: f64,
}

impl RecordRun {
    fn new(policy: FlushPolicy, bytes: u64, s: &RecordSummary) -> Self {
        Self {
            flush_interval_ms: policy.interval.map(|i| i.as_millis() as u64),
            sync_every_flushes: policy.sync_every_flushes,
            bytes,
            events: s.events,
            dropped: s.dropped,
            flushes: s.flushes,
            flush_max_us: s.flush_max_us,
            syncs: s.syncs,
            sync_max_us: s.sync_max_us,
            sync_mean_us: s.sync_total_us as f64 / s.syncs.max(1) as f64,
        }
    }
}

/// What the live view and its one subscriber did in a run.
#[derive(Debug, Clone, Serialize)]
pub struct FoxgloveRun {
    /// Messages the server sent.
    pub sent: u64,
    /// Messages the tick's queue dropped.
    pub queue_dropped: u64,
    /// Messages not sent to the slow subscriber.
    pub client_dropped: u64,
    /// Channels the subscriber took.
    pub channels: u64,
    /// Message frames it received.
    pub received: u64,
    /// Their bytes.
    pub received_bytes: u64,
}

fn set_nice(nice: i32) {
    // SAFETY: plain syscalls on the calling thread.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice);
    }
}

/// The feeder: plays `log` in real time from `start_us` into `handover`, looping, until `stop`;
/// with `keep_raw` every message keeps its encoded bytes for the record, as the receive thread
/// of a recording daemon does.
fn spawn_feeder(
    log: PathBuf,
    decoder: InputDecoder,
    handover: HandOver,
    clock: Arc<MonotonicClock>,
    start_us: i64,
    stop: Arc<StopSignal>,
    keep_raw: bool,
) -> std::thread::JoinHandle<Result<(u64, usize)>> {
    std::thread::Builder::new()
        .name("bench-feed".into())
        .spawn(move || -> Result<(u64, usize)> {
            set_nice(NICE);
            let mut fed = 0u64;
            let mut max_points = 0usize;
            let mut offset_us = 0i64;
            let mut ev = LogEvent::default();
            loop {
                let mut r =
                    LogReader::open(&log).with_context(|| format!("open {}", log.display()))?;
                let mut first: Option<i64> = None;
                let mut last = 0i64;
                while r.next_into(&mut ev)? {
                    let t0 = *first.get_or_insert(ev.utime);
                    last = ev.utime - t0;
                    let due = start_us + offset_us + last;
                    clock.sleep_until_us(due);
                    if stop.is_requested() {
                        return Ok((fed, max_points));
                    }
                    let now = clock.now_us();
                    if let Some(mut msg) = decoder.decode(&ev.channel, &ev.data, now) {
                        match &mut msg {
                            InputMsg::Cloud { cloud, .. } => {
                                cloud.utime = now;
                                max_points = max_points.max(cloud.x.len());
                            }
                            InputMsg::Ego { ego, .. } => ego.utime = now,
                        }
                        if keep_raw {
                            msg.set_raw(ev.data.clone());
                        }
                        fed += 1;
                        for _ in 0..handover.push(msg) {
                            decoder.counters().count_dropped();
                        }
                    }
                }
                if first.is_none() {
                    bail!("{} holds no events", log.display());
                }
                // Next pass one 20 Hz step after the last event.
                offset_us += last + 50_000;
            }
        })
        .expect("spawn feeder thread")
}

/// Start cyclictest at `interval_us` for `duration_s`, SCHED_OTHER at nice −5.
fn spawn_cyclictest(interval_us: i64, duration_s: f64) -> Result<(std::process::Child, String)> {
    let args = vec![
        "-n".to_string(),
        NICE.to_string(),
        "cyclictest".into(),
        "-q".into(),
        "-t".into(),
        "1".into(),
        "--policy=other".into(),
        "-i".into(),
        interval_us.to_string(),
        "-D".into(),
        format!("{}", duration_s.ceil() as u64),
        "-h".into(),
        CYCLICTEST_HIST_US.to_string(),
    ];
    let command = format!("nice {}", args.join(" "));
    let child = Command::new("nice")
        .args(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("start cyclictest (Debian rt-tests; scripts/bench.sh installs it)")?;
    Ok((child, command))
}

fn field(text: &str, key: &str) -> u64 {
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// Parse cyclictest's `-h` output: histogram lines `NNNNNN CCCCCC` and the `#` summary.
pub fn parse_cyclictest(text: &str, command: String, output_file: PathBuf) -> Cyclictest {
    let mut hist: Vec<(u64, u64)> = Vec::new();
    for l in text.lines() {
        let mut it = l.split_whitespace();
        if let (Some(a), Some(b), None) = (it.next(), it.next(), it.next()) {
            if let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>()) {
                hist.push((us, n));
            }
        }
    }
    let overflows = field(text, "# Histogram Overflows:");
    let total = hist.iter().map(|x| x.1).sum::<u64>() + overflows;
    let quantile = |q: f64| -> u64 {
        let want = (q * total as f64).ceil() as u64;
        let mut acc = 0;
        for &(us, n) in &hist {
            acc += n;
            if acc >= want {
                return us;
            }
        }
        CYCLICTEST_HIST_US
    };
    Cyclictest {
        command,
        total: field(text, "# Total:").max(total),
        min_us: field(text, "# Min Latencies:"),
        avg_us: field(text, "# Avg Latencies:"),
        max_us: field(text, "# Max Latencies:"),
        overflows,
        p99_us: quantile(0.99),
        p999_us: quantile(0.999),
        output_file,
    }
}

/// Options of one loop run.
#[derive(Debug, Clone)]
pub struct LoopOptions {
    /// e.g. "radar".
    pub log_label: String,
    /// The recorded log.
    pub log: PathBuf,
    /// Configure the roof LIDAR.
    pub lidar: bool,
    /// Tick rate.
    pub rate_hz: f64,
    /// Run length, s.
    pub duration_s: f64,
    /// Run cyclictest beside it.
    pub cyclictest: bool,
    /// The daemon's loop as configured, or with one of its timing aids off.
    pub variant: LoopVariant,
    /// Where a recording variant writes its record (deleted after the run).
    pub work_dir: PathBuf,
}

/// Which timing aids of the tick loop a run uses (none of them changes an output), or ONNX
/// Runtime instead of the default native inference engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopVariant {
    /// The daemon's configuration (pre-deadline warm-up and busy-wait as configured).
    AsConfigured,
    /// `tick.warm_up_lead_ms = 0`.
    NoWarmUp,
    /// `tick.spin_lead_ms = 0`.
    NoSpin,
    /// `models.engine = "onnxruntime"` (the networks in ONNX Runtime sessions instead of
    /// plain Rust).
    OrtEngine,
    /// Writing the run's record with the writer flushing only when its 1 MiB buffer is full
    /// (no timed flush).
    RecordUntimed,
    /// Writing the run's record flushed every `record.flush_interval_ms` (the daemon's
    /// `run --record`).
    Record,
    /// As [`LoopVariant::Record`], with an `fdatasync` after every flush
    /// (`record.sync_every_flushes = 1`).
    RecordSync,
    /// Serving the live Foxglove view (on loopback) to one subscriber that takes every
    /// channel (`run --foxglove`).
    Foxglove,
}

impl LoopVariant {
    /// The comparison variants (every one but the daemon's own).
    pub const COMPARISONS: [LoopVariant; 7] = [
        LoopVariant::NoWarmUp,
        LoopVariant::NoSpin,
        LoopVariant::OrtEngine,
        LoopVariant::RecordUntimed,
        LoopVariant::Record,
        LoopVariant::RecordSync,
        LoopVariant::Foxglove,
    ];

    /// The three recording variants, in the order `--compare-record` runs them.
    pub const RECORDING: [LoopVariant; 3] = [
        LoopVariant::RecordUntimed,
        LoopVariant::Record,
        LoopVariant::RecordSync,
    ];

    /// How a recording variant's writer flushes under `config`; `None`: no record.
    pub fn record_policy(self, config: &Config) -> Option<FlushPolicy> {
        let timed = FlushPolicy::from_config(&config.record);
        match self {
            LoopVariant::RecordUntimed => Some(FlushPolicy {
                interval: None,
                sync_every_flushes: 0,
            }),
            LoopVariant::Record => Some(timed),
            LoopVariant::RecordSync => Some(FlushPolicy {
                sync_every_flushes: 1,
                ..timed
            }),
            _ => None,
        }
    }

    /// Label suffix and directory suffix of a comparison run; `None` for the daemon's own.
    pub fn suffix(self) -> Option<(&'static str, &'static str)> {
        match self {
            LoopVariant::AsConfigured => None,
            LoopVariant::NoWarmUp => Some(("no warm-up", "no-warm-up")),
            LoopVariant::NoSpin => Some(("no spin", "no-spin")),
            LoopVariant::OrtEngine => Some(("onnxruntime engine", "onnxruntime-engine")),
            LoopVariant::RecordUntimed => {
                Some(("record, flushed when its buffer is full", "record-untimed"))
            }
            LoopVariant::Record => Some(("record, timed flush", "record-timed")),
            LoopVariant::RecordSync => {
                Some(("record, timed flush and fdatasync", "record-fdatasync"))
            }
            LoopVariant::Foxglove => Some(("foxglove live view, one subscriber", "foxglove")),
        }
    }

    /// Whether a run label (as [`run_one`] writes it) is a comparison run's.
    pub fn is_comparison_label(label: &str) -> bool {
        Self::COMPARISONS
            .iter()
            .filter_map(|v| v.suffix())
            .any(|(suffix, _)| label.contains(suffix))
    }
}

/// One loop run; `.hgrm` files and cyclictest's output go under `out_dir`.
///
/// The tick side is the loop `run_live` runs: `MonotonicClock`, `Schedule` (absolute deadlines),
/// `HandOver`, `Pipeline::tick`, `Telemetry`, `monitor_stats_t` every second. Only the two ends
/// differ: a feeder thread plays the log in real time into the hand-over (decoding with the
/// daemon's `InputDecoder`, as the receive thread does; message `utime`s are rebased to the receive
/// time and the log is looped when shorter than the run), and outputs are encoded and published
/// into a [`CountingSink`] instead of LCM (the bus has its own benchmark). Policy: SCHED_OTHER at
/// nice −5, as the systemd unit runs the daemon; cyclictest gets the same
/// (`nice -n -5 cyclictest --policy=other`).
pub fn run_one(
    env: &ort::environment::Environment,
    models: &ModelSet,
    o: &LoopOptions,
    out_dir: &Path,
) -> Result<LoopResult> {
    let (label, dir) = match o.variant.suffix() {
        None => (
            format!("{} {} Hz", o.log_label, o.rate_hz),
            out_dir.join(format!("loop-{}-{}hz", o.log_label, o.rate_hz)),
        ),
        Some((label, dir)) => (
            format!("{} {} Hz, {label}", o.log_label, o.rate_hz),
            out_dir.join(format!("loop-{}-{}hz-{dir}", o.log_label, o.rate_hz)),
        ),
    };
    let mut config: Config = daemon_config(models, o.rate_hz, o.lidar);
    match o.variant {
        LoopVariant::AsConfigured => {}
        LoopVariant::NoWarmUp => config.tick.warm_up_lead_ms = 0.0,
        LoopVariant::NoSpin => config.tick.spin_lead_ms = 0.0,
        LoopVariant::OrtEngine => {
            config.models.engine = gvf_safetyd::model::InferenceEngine::Onnxruntime
        }
        LoopVariant::RecordUntimed
        | LoopVariant::Record
        | LoopVariant::RecordSync
        | LoopVariant::Foxglove => {}
    }
    let period_us = config.period_us();
    config.tick.late_threshold_ms = config.tick.late_threshold_ms.min(period_us as f64 * 0.5e-3);
    if let Err(e) = config.validate() {
        bail!("bench config: {e}");
    }
    let models_loaded = Models::load(env, &config)?;
    let mut pipeline = Pipeline::new(&config, models_loaded)?;
    let clock = Arc::new(MonotonicClock::new());
    let counters = Arc::new(InputCounters::default());
    let decoder = InputDecoder::new(&config, counters.clone());
    pipeline.recycle_clouds_to(decoder.cloud_recycler());
    let handover = HandOver::new(
        config.sensors.len(),
        config.tick.input_queue_capacity,
        config.tick.input_queue_max_points,
    );
    let stop = Arc::new(StopSignal::new());
    let mut counting = CountingSink::default();
    let policy = o.variant.record_policy(&config);
    let record_path = o.work_dir.join(format!(
        "record-{}.lcmlog",
        dir.file_name().unwrap_or_default().to_string_lossy()
    ));
    let mut recording = match policy {
        Some(p) => {
            std::fs::create_dir_all(&o.work_dir)?;
            Some(RecordingSink::create_with(
                CountingSink::default(),
                &record_path,
                &config,
                p,
            )?)
        }
        None => None,
    };
    let mut view = match o.variant {
        LoopVariant::Foxglove => {
            let addr = "127.0.0.1:0".parse().expect("an address");
            Some(LiveViewSink::start(
                CountingSink::default(),
                addr,
                &config,
                false,
            )?)
        }
        _ => None,
    };
    let subscriber_stop = Arc::new(AtomicBool::new(false));
    let subscriber = match &view {
        Some(v) => Some(spawn_subscriber(v.local_addr(), subscriber_stop.clone())?),
        None => None,
    };
    let keep_raw = policy.is_some() || view.is_some();
    let sink: &mut dyn OutputSink = match (recording.as_mut(), view.as_mut()) {
        (Some(r), _) => r,
        (None, Some(v)) => v,
        (None, None) => &mut counting,
    };
    let mut telemetry = Telemetry::new();

    // cyclictest and the priority first: spawning a process can take seconds with a cold page
    // cache (the LIDAR log is 3.4 GB), and the schedule must not start before the loop does.
    let cyc = if o.cyclictest {
        Some(spawn_cyclictest(period_us, o.duration_s)?)
    } else {
        None
    };
    set_nice(NICE);
    // Inputs start one period before the first tick.
    let start_us = (clock.now_us() / period_us + 2) * period_us;
    let feeder = spawn_feeder(
        o.log.clone(),
        decoder,
        handover.clone(),
        clock.clone(),
        start_us - period_us,
        stop.clone(),
        keep_raw,
    );
    let end_us = start_us + (o.duration_s * 1e6).round() as i64;
    let wall = Instant::now();
    let mut source = HandOverSource::new(&handover, &config, start_us, Some(end_us));
    let totals = TickLoop {
        config: &config,
        pipeline: &mut pipeline,
        clock: &*clock,
        stop: &stop,
        real_time: Some(RealTime {
            counters: &counters,
        }),
        events: None,
    }
    .run(start_us, 0, &mut source, sink, &mut telemetry)?;
    let duration_s = wall.elapsed().as_secs_f64();
    stop.request();
    let (fed, max_points) = feeder
        .join()
        .map_err(|_| anyhow::anyhow!("feeder thread panicked"))??;
    let record = match (recording, policy) {
        (Some(r), Some(p)) => {
            let (_, summary) = r.finish()?;
            let bytes = std::fs::metadata(&record_path)?.len();
            std::fs::remove_file(&record_path)?;
            Some(RecordRun::new(p, bytes, &summary))
        }
        _ => None,
    };
    let foxglove = match (view, subscriber) {
        (Some(v), Some(sub)) => {
            // Let the server send what it converted last, then stop the subscriber.
            std::thread::sleep(std::time::Duration::from_millis(200));
            subscriber_stop.store(true, std::sync::atomic::Ordering::Relaxed);
            let got: Received = sub
                .join()
                .map_err(|_| anyhow::anyhow!("subscriber thread panicked"))??;
            let (_, stats) = v.finish();
            Some(FoxgloveRun {
                sent: stats.sent,
                queue_dropped: stats.queue_dropped,
                client_dropped: stats.client_dropped,
                channels: got.channels,
                received: got.messages,
                received_bytes: got.bytes,
            })
        }
        _ => None,
    };
    let cyclictest = match cyc {
        Some((child, command)) => {
            let out = child.wait_with_output().context("wait for cyclictest")?;
            let text = String::from_utf8_lossy(&out.stdout).to_string();
            std::fs::create_dir_all(&dir)?;
            let file = dir.join("cyclictest.txt");
            std::fs::write(&file, format!("# {command}\n{text}"))?;
            if !out.status.success() {
                bail!(
                    "cyclictest failed: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            Some(parse_cyclictest(&text, command, file))
        }
        None => None,
    };
    write_hgrm(&dir, "tick_compute_us", &telemetry.tick_compute.hist)?;
    write_hgrm(&dir, "wakeup_jitter_us", &telemetry.jitter.hist)?;
    for s in &telemetry.stages {
        write_hgrm(&dir, &format!("stage_{}_us", s.name), &s.hist)?;
    }
    let counts = pipeline.counts();
    let input = counters.snapshot();
    let r = LoopResult {
        label,
        log: o.log.clone(),
        rate_hz: o.rate_hz,
        duration_s,
        ticks: counts.ticks,
        deadline_misses: totals.deadline_misses,
        late_threshold_ms: config.tick.late_threshold_ms,
        overruns: totals.overruns,
        tick_compute_us: pct(&telemetry.tick_compute.hist),
        jitter_us: pct(&telemetry.jitter.hist),
        stages_us: telemetry
            .stages
            .iter()
            .map(|s| (s.name.to_string(), pct(&s.hist)))
            .collect(),
        messages_fed: fed,
        max_cloud_points: max_points,
        dropped: input.dropped + counts.latch_dropped,
        fail_safe_entries: counts.fail_safe_entries,
        cyclictest,
        record,
        foxglove,
        hgrm_dir: dir,
    };
    print(&r);
    Ok(r)
}

fn print(r: &LoopResult) {
    println!(
        "loop {}: {} ticks in {:.1} s, deadline misses {} (late > {} ms), overruns {}, fed {} msgs (largest cloud {} pts), dropped {}, fail-safe entries {}",
        r.label,
        r.ticks,
        r.duration_s,
        r.deadline_misses,
        r.late_threshold_ms,
        r.overruns,
        r.messages_fed,
        r.max_cloud_points,
        r.dropped,
        r.fail_safe_entries
    );
    println!("{}", pct_header());
    println!("{}", pct_line("tick compute", "µs", &r.tick_compute_us));
    println!("{}", pct_line("wake-up jitter", "µs", &r.jitter_us));
    for (name, p) in &r.stages_us {
        println!("{}", pct_line(&format!("  stage {name}"), "µs", p));
    }
    if let Some(w) = &r.record {
        println!(
            "  record: {} events ({} bytes), {} dropped; flush every {} ms, fdatasync every {} flushes; {} flushes (longest {} µs), {} fdatasync (mean {:.0} µs, longest {} µs)",
            w.events,
            w.bytes,
            w.dropped,
            w.flush_interval_ms.map_or("(none)".into(), |m| m.to_string()),
            w.sync_every_flushes,
            w.flushes,
            w.flush_max_us,
            w.syncs,
            w.sync_mean_us,
            w.sync_max_us
        );
    }
    if let Some(f) = &r.foxglove {
        println!(
            "  foxglove: {} messages sent, {} dropped by the queue, {} for the subscriber; the subscriber took {} channels and received {} messages ({} bytes)",
            f.sent, f.queue_dropped, f.client_dropped, f.channels, f.received, f.received_bytes
        );
    }
    if let Some(c) = &r.cyclictest {
        println!(
            "  cyclictest: Min {} Avg {} Max {} µs, p99 {} p99.9 {} µs, overflows (> {} µs) {}, total {}",
            c.min_us, c.avg_us, c.max_us, c.p99_us, c.p999_us, CYCLICTEST_HIST_US, c.overflows, c.total
        );
    }
}
