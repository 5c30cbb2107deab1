//! `gvf-bench-alloc`: heap allocations per steady-state tick of the daemon's pipeline (with the
//! live loop's event log after each tick; alone, and followed by a sweeping controller), counted
//! by a `malloc` interposer (Rust and ONNX Runtime alike) and by a counting `#[global_allocator]`
//! (Rust only), as `docs/BENCHMARKS.md` describes. It is its own binary so that no other command
//! runs on the interposed allocator; `gvf-tools bench alloc` starts it and reads its JSON line.

#[allow(dead_code)]
mod common;
#[allow(dead_code)]
#[path = "../experiments/predictor.rs"]
mod predictor;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::ffi::c_void;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{Context, Result};
use gvf_baselines::controller::{ControlOutput, Controller, Observation};
use gvf_baselines::fuzzy::{FuzzyController, FuzzyParams, CANDIDATES};
use gvf_core::cumulant::NUM_HORIZONS;
use gvf_core::Cumulant;
use gvf_safetyd::input::{InputCounters, InputDecoder};
use gvf_safetyd::model::{GvfModel, InferenceEngine};
use gvf_safetyd::output::Telemetry;
use gvf_safetyd::output::{OutputSink, RecordingSink};
use gvf_safetyd::run::EventLog;
use gvf_safetyd::stages::{Models, Pipeline, TickContext};
use msg_types::log::{LogEvent, LogReader};
use serde::Serialize;

extern "C" {
    fn __libc_malloc(size: usize) -> *mut c_void;
    fn __libc_calloc(n: usize, size: usize) -> *mut c_void;
    fn __libc_realloc(p: *mut c_void, size: usize) -> *mut c_void;
    fn __libc_free(p: *mut c_void);
    fn __libc_memalign(align: usize, size: usize) -> *mut c_void;
}

static ALLOCS: AtomicU64 = AtomicU64::new(0);
static FREES: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);
/// Allocations through Rust's global allocator (a subset of `ALLOCS`).
static RUST_ALLOCS: AtomicU64 = AtomicU64::new(0);

/// Counts Rust's allocations (and reallocations) while the thread counts, then forwards
/// to `System` (which calls the interposed `malloc` family below).
struct RustCounting;

// SAFETY: forwards every call unchanged to `System`, which upholds the `GlobalAlloc`
// contract; the counting in `note_rust_alloc` neither allocates nor unwinds (an atomic add and
// a read of a const-initialised thread-local `Cell<bool>`, which has no destructor).
unsafe impl GlobalAlloc for RustCounting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_rust_alloc();
        // SAFETY: the caller upholds `alloc`'s contract for `layout` (non-zero size), which is
        // exactly what `System.alloc` requires.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_rust_alloc();
        // SAFETY: as for `alloc`: the caller's `layout` meets `System.alloc_zeroed`'s contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_rust_alloc();
        // SAFETY: `ptr` was allocated by this allocator with `layout`, i.e. by `System` (every
        // allocation is forwarded there), and the caller guarantees `new_size` is valid for
        // `layout`'s alignment, as `System.realloc` requires.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by this allocator with `layout`, i.e. by `System`, as
        // `System.dealloc` requires.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: RustCounting = RustCounting;

#[inline]
fn note_rust_alloc() {
    if COUNTING.with(Cell::get) {
        RUST_ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

#[inline]
fn note_alloc(size: usize) {
    if COUNTING.with(Cell::get) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(size as u64, Ordering::Relaxed);
    }
}

/// Counting `malloc` (forwards to glibc).
///
/// # Safety
/// The C contract of `malloc`.
#[no_mangle]
pub unsafe extern "C" fn malloc(size: usize) -> *mut c_void {
    note_alloc(size);
    // SAFETY: glibc's `__libc_malloc` accepts any size; `note_alloc` does not allocate, so
    // this does not recurse.
    unsafe { __libc_malloc(size) }
}

/// Counting `calloc`.
///
/// # Safety
/// The C contract of `calloc`.
#[no_mangle]
pub unsafe extern "C" fn calloc(n: usize, size: usize) -> *mut c_void {
    note_alloc(n.saturating_mul(size));
    // SAFETY: glibc's `__libc_calloc` accepts any (n, size) and checks the product for overflow.
    unsafe { __libc_calloc(n, size) }
}

/// Counting `realloc`.
///
/// # Safety
/// The C contract of `realloc`.
#[no_mangle]
pub unsafe extern "C" fn realloc(p: *mut c_void, size: usize) -> *mut c_void {
    note_alloc(size);
    // SAFETY: the caller passes null or a live pointer from this `malloc` family, all of which
    // forward to glibc's allocator, so `__libc_realloc` owns it.
    unsafe { __libc_realloc(p, size) }
}

/// Counting `free`.
///
/// # Safety
/// The C contract of `free`.
#[no_mangle]
pub unsafe extern "C" fn free(p: *mut c_void) {
    if !p.is_null() && COUNTING.with(Cell::get) {
        FREES.fetch_add(1, Ordering::Relaxed);
    }
    // SAFETY: the caller passes null or a live pointer from this `malloc` family, all of which
    // forward to glibc's allocator, so `__libc_free` owns it.
    unsafe { __libc_free(p) }
}

/// Counting `memalign`.
///
/// # Safety
/// The C contract of `memalign`.
#[no_mangle]
pub unsafe extern "C" fn memalign(align: usize, size: usize) -> *mut c_void {
    note_alloc(size);
    // SAFETY: the same call with the same arguments; glibc validates `align` itself.
    unsafe { __libc_memalign(align, size) }
}

/// Counting `aligned_alloc`.
///
/// # Safety
/// The C contract of `aligned_alloc`.
#[no_mangle]
pub unsafe extern "C" fn aligned_alloc(align: usize, size: usize) -> *mut c_void {
    note_alloc(size);
    // SAFETY: glibc implements `aligned_alloc` as `memalign`; it validates `align` itself.
    unsafe { __libc_memalign(align, size) }
}

/// Counting `posix_memalign`.
///
/// # Safety
/// The C contract of `posix_memalign`.
#[no_mangle]
pub unsafe extern "C" fn posix_memalign(out: *mut *mut c_void, align: usize, size: usize) -> i32 {
    if !align.is_power_of_two() || !align.is_multiple_of(std::mem::size_of::<usize>()) {
        return libc::EINVAL;
    }
    note_alloc(size);
    // SAFETY: `align` is a power of two and a multiple of the pointer size (checked above),
    // which `__libc_memalign` accepts for any size.
    let p = unsafe { __libc_memalign(align, size) };
    if p.is_null() {
        return libc::ENOMEM;
    }
    // SAFETY: `posix_memalign`'s C contract: `out` points to writable storage for a pointer.
    unsafe { *out = p };
    0
}

/// (allocations, frees, bytes, Rust allocations) made by `f` on this thread.
fn count<R>(f: impl FnOnce() -> R) -> (R, [u64; 4]) {
    let counters = [&ALLOCS, &FREES, &BYTES, &RUST_ALLOCS];
    let before = counters.map(|c| c.load(Ordering::Relaxed));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    let after = counters.map(|c| c.load(Ordering::Relaxed));
    (r, [0, 1, 2, 3].map(|i| after[i] - before[i]))
}

struct NullSink;

impl OutputSink for NullSink {
    fn publish(&mut self, _utime_us: i64, _channel: &str, data: &[u8]) -> std::io::Result<()> {
        std::hint::black_box(data);
        Ok(())
    }
}

/// The experiments' fuzzy controller after each pipeline tick: its sweep of [`CANDIDATES`]
/// target speeds through the front, speed and rear models (three batched calls of 21 rows) on
/// the tick's feature rows.
struct Sweep {
    controller: FuzzyController,
    predictor: predictor::GvfPredictor,
    out: ControlOutput,
    prev_action_mps: f64,
}

impl Sweep {
    fn new(
        env: &ort::environment::Environment,
        models: &common::ModelSet,
        engine: InferenceEngine,
    ) -> Result<Self> {
        let dir = models.cards[0]
            .parent()
            .context("model card without a directory")?;
        Ok(Self {
            controller: FuzzyController::new(FuzzyParams::target_speed(35.0)),
            predictor: predictor::GvfPredictor::load(env, dir, engine)?,
            out: ControlOutput::default(),
            prev_action_mps: 20.0,
        })
    }

    /// One controller step on the pipeline's last tick.
    fn step(&mut self, pipeline: &Pipeline, now_us: i64) -> Result<()> {
        self.predictor.set_state(pipeline.features());
        let ego_speed_mps = pipeline
            .latched()
            .ego
            .as_ref()
            .map_or(0.0, |l| l.ego.speed_mps);
        let obs = Observation {
            ego_speed_mps,
            ego_accel_mps2: 0.0,
            front: None,
            rear: None,
            front_clear: true,
            prev_action: self.prev_action_mps,
            set_speed_mps: 30.0,
            dt_s: 0.05,
        };
        self.controller
            .process(now_us, &obs, &mut self.predictor, &mut self.out)?;
        self.prev_action_mps = match self.out.command {
            gvf_baselines::controller::Command::TargetSpeedMps(v) => v,
            _ => self.prev_action_mps,
        };
        Ok(())
    }
}

/// Per-tick allocation counts of one (log, sink) case.
#[derive(Debug, Clone, Serialize)]
struct Case {
    /// `[models] engine` (serialised as in the config: `onnxruntime` or `native`).
    engine: InferenceEngine,
    log: String,
    sink: String,
    /// What runs after the pipeline in the counted window: nothing (`None`), or the fuzzy
    /// controller's sweep.
    sweep: Option<String>,
    ticks: u64,
    allocs_total: u64,
    allocs_per_tick_mean: f64,
    allocs_per_tick_max: u64,
    ticks_with_allocs: u64,
    frees_per_tick_mean: f64,
    bytes_per_tick_mean: f64,
    /// Of the allocations, those made through Rust's global allocator.
    rust_allocs_total: u64,
    rust_allocs_per_tick_mean: f64,
    rust_allocs_per_tick_max: u64,
}

/// One component counted alone.
#[derive(Debug, Clone, Serialize)]
struct Part {
    name: String,
    calls: u64,
    allocs_per_call: f64,
    frees_per_call: f64,
    rust_allocs_per_call: f64,
}

#[derive(Debug, Clone, Serialize)]
struct Report {
    counter_self_check_allocs: u64,
    /// The Rust counter's view of the same `vec![0; 100]`.
    counter_self_check_rust_allocs: u64,
    cases: Vec<Case>,
    parts: Vec<Part>,
    models: String,
    /// The daemon's default `models.engine` in the build that measured (for the report's label).
    default_engine: InferenceEngine,
}

#[allow(clippy::too_many_arguments)]
fn run_case(
    env: &ort::environment::Environment,
    models: &common::ModelSet,
    engine: InferenceEngine,
    label: &str,
    log: &PathBuf,
    lidar: bool,
    sink: &mut dyn OutputSink,
    sink_name: &str,
    ticks: u64,
    hands_off: bool,
    mut sweep: Option<&mut Sweep>,
) -> Result<Case> {
    const WARM: u64 = 100;
    let mut config = common::daemon_config(models, 20.0, lidar);
    config.models.engine = engine;
    let mut pipeline = Pipeline::new(&config, Models::load(env, &config)?)?;
    let counters = std::sync::Arc::new(InputCounters::default());
    let decoder = InputDecoder::new(&config, counters.clone());
    // The live loop's event log runs after every tick; a tick without a state change must not
    // allocate (no subscriber is installed here, so a line that is due costs no formatting).
    let mut events = EventLog::new(&config, true);
    pipeline.recycle_clouds_to(decoder.cloud_recycler());
    let mut telemetry = Telemetry::new();
    let mut reader = LogReader::open(log).with_context(|| format!("open {}", log.display()))?;
    let mut ev = LogEvent::default();
    let mut have = reader.next_into(&mut ev)?;
    let t0 = ev.utime;
    let period = config.period_us();
    let (mut total, mut max, mut with, mut frees, mut bytes, mut n) =
        (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let (mut rust_total, mut rust_max) = (0u64, 0u64);
    for k in 0..WARM + ticks {
        let now_us = t0 + k as i64 * period;
        while have && ev.utime <= now_us {
            if let Some(mut msg) = decoder.decode(&ev.channel, &ev.data, ev.utime) {
                // Receive-thread work, outside the counted window: the inputs of a daemon that
                // records or serves the live view keep their encoded bytes.
                if hands_off {
                    msg.set_raw(ev.data.clone());
                }
                pipeline.push_input(msg);
            }
            have = reader.next_into(&mut ev)?;
        }
        if !have && k < WARM {
            anyhow::bail!("{} is too short for {} warm-up ticks", log.display(), WARM);
        }
        let ctx = TickContext {
            tick: k as i64,
            now_us,
        };
        let (swept, [a, f, b, ra]) = count(|| {
            pipeline.tick(&ctx, &mut *sink, None, &mut telemetry);
            events.after_tick(now_us, &pipeline, &counters);
            sweep
                .as_deref_mut()
                .map_or(Ok(()), |s| s.step(&pipeline, now_us))
        });
        swept?;
        if hands_off {
            // The record's writer thread (or the view's) runs between ticks, as it does between
            // the ticks of a live run; 1 ms apart is the daemon's fastest rate (1 kHz).
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        if k >= WARM {
            rust_total += ra;
            rust_max = rust_max.max(ra);
            n += 1;
            total += a;
            max = max.max(a);
            with += u64::from(a > 0);
            frees += f;
            bytes += b;
        }
        if !have {
            break;
        }
    }
    let nf = n.max(1) as f64;
    Ok(Case {
        engine,
        log: label.into(),
        sink: sink_name.into(),
        sweep: sweep.is_some().then(|| {
            format!("fuzzy controller, {CANDIDATES} candidates x front, speed and rear models")
        }),
        ticks: n,
        allocs_total: total,
        allocs_per_tick_mean: total as f64 / nf,
        allocs_per_tick_max: max,
        ticks_with_allocs: with,
        frees_per_tick_mean: frees as f64 / nf,
        bytes_per_tick_mean: bytes as f64 / nf,
        rust_allocs_total: rust_total,
        rust_allocs_per_tick_mean: rust_total as f64 / nf,
        rust_allocs_per_tick_max: rust_max,
    })
}

fn part(name: &str, calls: u64, mut f: impl FnMut()) -> Part {
    for _ in 0..10 {
        f();
    }
    let ((), [a, fr, _, ra]) = count(|| {
        for _ in 0..calls {
            f();
        }
    });
    Part {
        name: name.into(),
        calls,
        allocs_per_call: a as f64 / calls as f64,
        frees_per_call: fr as f64 / calls as f64,
        rust_allocs_per_call: ra as f64 / calls as f64,
    }
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let (Some(radar), Some(lidar), Some(work)) = (args.next(), args.next(), args.next()) else {
        anyhow::bail!("usage: gvf-bench-alloc RADAR.lcmlog LIDAR.lcmlog WORKDIR [TICKS]");
    };
    let ticks: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(400);
    let ((), [self_check, _, _, self_check_rust]) = count(|| {
        std::hint::black_box(vec![0u8; 100]);
    });
    let root = gvf_safetyd::config::project_root();
    let models = common::model_set(&root, &PathBuf::from(&work).join("models"))?;
    let (env, _) = common::init_ort()?;
    let (radar, lidar) = (PathBuf::from(radar), PathBuf::from(lidar));
    let mut cases = Vec::new();
    let url = gvf_tests::env_lcm_url();
    let on_private_bus = {
        url.starts_with("udpm://")
            && url.contains("ttl=0")
            && std::env::var("GVF_NETNS_INSIDE").is_ok_and(|v| v == "1")
    };
    for engine in [InferenceEngine::Onnxruntime, InferenceEngine::Native] {
        for (label, log, lidar) in [("radar", &radar, false), ("lidar", &lidar, true)] {
            let case = |sink: &mut dyn OutputSink, sink_name: &str, hands_off: bool| {
                run_case(
                    &env, &models, engine, label, log, lidar, sink, sink_name, ticks, hands_off,
                    None,
                )
            };
            cases.push(case(&mut NullSink, "discard", false)?);
            // The run's record (`run --record`): the tick hands buffers to the writer thread,
            // which writes and flushes the file on its own timer.
            let record = PathBuf::from(&work).join(format!("alloc-record-{label}.lcmlog"));
            let config = common::daemon_config(&models, 20.0, lidar);
            let mut recording = RecordingSink::create(NullSink, &record, &config)?;
            cases.push(case(&mut recording, "RecordingSink file", true)?);
            let (_, summary) = recording.finish()?;
            std::fs::remove_file(&record)?;
            anyhow::ensure!(
                summary.dropped == 0 && summary.events > 0,
                "record of the allocation case: {summary:?}"
            );
            // The live Foxglove view (`run --foxglove`) with one subscriber taking every
            // channel: the tick hands copies and the inputs' bytes to the view's thread.
            let mut view = gvf_safetyd::output::LiveViewSink::start(
                NullSink,
                "127.0.0.1:0".parse().expect("an address"),
                &config,
                false,
            )?;
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let subscriber =
                gvf_foxglove::live::client::spawn_subscriber(view.local_addr(), stop.clone())?;
            cases.push(case(&mut view, "LiveViewSink, one subscriber", true)?);
            std::thread::sleep(std::time::Duration::from_millis(200));
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            let got = subscriber
                .join()
                .map_err(|_| anyhow::anyhow!("subscriber panicked"))??;
            let (_, stats) = view.finish();
            anyhow::ensure!(
                got.messages > 0 && stats.queue_dropped == 0,
                "live view of the allocation case: {stats:?}, subscriber {got:?}"
            );
            if on_private_bus {
                cases.push(case(
                    &mut gvf_safetyd::bus::LcmSink::new(&url)?,
                    "LcmSink udpm",
                    false,
                )?);
            }
        }
    }
    // A sweeping controller after each tick (radar, discarding sink), with either engine.
    for engine in [InferenceEngine::Onnxruntime, InferenceEngine::Native] {
        let mut sweep = Sweep::new(&env, &models, engine)?;
        cases.push(run_case(
            &env,
            &models,
            engine,
            "radar",
            &radar,
            false,
            &mut NullSink,
            "discard",
            ticks,
            false,
            Some(&mut sweep),
        )?);
    }
    // Components alone.
    let mut parts = Vec::new();
    for (engine, name) in [
        (
            InferenceEngine::Onnxruntime,
            "GvfModel::predict (ONNX Runtime run, batch 1)",
        ),
        (
            InferenceEngine::Native,
            "GvfModel::predict (native engine, batch 1)",
        ),
    ] {
        let mut model = GvfModel::load(
            &env,
            &models.cards[0],
            Cumulant::Front,
            &gvf_core::features::FRONT_SCHEMA,
            engine,
        )?;
        let input = vec![0.1f32; model.num_features()];
        let mut out = [0f32; NUM_HORIZONS];
        parts.push(part(name, 1000, || {
            let _ = model.predict(&input, &mut out);
        }));
    }
    let acc = msg_types::AccCommand::default();
    let mut buf = Vec::with_capacity(256);
    parts.push(part(
        "acc_command_t encode_into (reused buffer)",
        1000,
        || {
            buf.clear();
            msg_types::LcmMessage::encode_into(&acc, &mut buf);
        },
    ));
    let report = Report {
        counter_self_check_allocs: self_check,
        counter_self_check_rust_allocs: self_check_rust,
        cases,
        parts,
        models: models.source.clone(),
        default_engine: InferenceEngine::default(),
    };
    for c in &report.cases {
        eprintln!(
            "alloc {:?} / {} / {}{}: {} ticks, {:.2} allocations per tick (max {}, {} ticks with any; Rust {:.2}, max {}), {:.2} frees, {:.0} bytes per tick",
            c.engine, c.log, c.sink, c.sweep.as_ref().map_or(String::new(), |s| format!(" + {s}")), c.ticks, c.allocs_per_tick_mean, c.allocs_per_tick_max, c.ticks_with_allocs,
            c.rust_allocs_per_tick_mean, c.rust_allocs_per_tick_max, c.frees_per_tick_mean, c.bytes_per_tick_mean
        );
    }
    for p in &report.parts {
        eprintln!(
            "alloc part {}: {:.2} allocations ({:.2} Rust), {:.2} frees per call",
            p.name, p.allocs_per_call, p.rust_allocs_per_call, p.frees_per_call
        );
    }
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
