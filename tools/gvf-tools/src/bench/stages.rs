//! Stage benchmarks of `gvf-tools bench stages`, each against its floor, interleaved in one run so
//! that both sides see the same machine state.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use gvf_core::control::{
    ControllerInput, ControllerOutput, RearAlert, RearAlertInput, RearAlertOutput, RuleController,
    Supervisor, SupervisorInput, SupervisorOutput,
};
use gvf_core::cumulant::NUM_HORIZONS;
use gvf_core::features::{EgoInput, FeatureBuilder, Features};
use gvf_core::pass::PointPass;
use gvf_core::quality::{
    ModelSlot, QualityInput, QualityMonitor, QualityOutput, WindowReference, NUM_WINDOWS,
};
use gvf_core::{CloudView, Cumulant, Perception, PerceptionPipeline, SensorKind};
use gvf_safetyd::model::{GvfModel, InferenceEngine};
use gvf_safetyd::Config;
use hdrhistogram::Histogram;
use msg_types::log::{LogEvent, LogReader};
use msg_types::{LcmMessage, PointCloud};
use nalgebra::Isometry3;
use ort::memory::Allocator;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session};
use ort::value::{Tensor, TensorRef};
use serde::Serialize;

use super::common::{
    daemon_config, ns_histogram, pct, pct_header, pct_line, record, write_hgrm, ModelSet, Pct,
    LIDAR_ID,
};
use super::gemv_rows::GemvRows;

/// Name of the quality monitor's stage row (the report gives it its target).
pub const QUALITY_STAGE: &str = "quality monitor (3 models x 3 gammas x 2 windows)";

/// Point counts of the box-pass targets.
pub const LIDAR_POINTS: usize = 131_072;
/// Radar-sized cloud.
pub const RADAR_POINTS: usize = 64;

/// One measured stage (ns per call).
#[derive(Debug, Clone, Serialize)]
pub struct StageResult {
    /// Name.
    pub name: String,
    /// Percentiles, ns per call.
    pub ns: Pct,
}

/// A measured ratio against a floor (medians and p99 of the interleaved samples).
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    /// What.
    pub name: String,
    /// Median of the stage / median of the floor.
    pub p50: f64,
    /// p99 / p99.
    pub p99: f64,
    /// Minimum / minimum (the least disturbed sample of each).
    pub min: f64,
    /// The target, as a maximum ratio (`None`: reported beside a target row, no verdict).
    pub target: Option<f64>,
}

impl Ratio {
    /// `stage / floor` of two percentile summaries.
    fn of(name: String, stage: &Pct, floor: &Pct, target: Option<f64>) -> Self {
        Self {
            name,
            p50: stage.p50 as f64 / floor.p50.max(1) as f64,
            p99: stage.p99 as f64 / floor.p99.max(1) as f64,
            min: stage.min as f64 / floor.min.max(1) as f64,
            target,
        }
    }
}

/// All stage results.
#[derive(Debug, Clone, Serialize)]
pub struct StagesReport {
    /// Per stage.
    pub stages: Vec<StageResult>,
    /// Ratios against floors.
    pub ratios: Vec<Ratio>,
    /// Points in the LIDAR cloud as recorded (before trimming or tiling to 131,072).
    pub lidar_points_recorded: usize,
    /// Points in the radar cloud as recorded (before tiling to 64).
    pub radar_points_recorded: usize,
    /// Largest |ORT − native| over every compared output.
    pub max_abs_diff_ort_native: f32,
    /// The models.
    pub models: String,
    /// Layer shapes of the front model.
    pub front_layers: Vec<(usize, usize)>,
}

/// The first cloud of `sensor_id` in a log.
fn first_cloud(log: &Path, sensor_id: &str) -> Result<PointCloud> {
    let mut r = LogReader::open(log).with_context(|| format!("open {}", log.display()))?;
    let mut ev = LogEvent::default();
    let mut best: Option<PointCloud> = None;
    // Take the largest of the first few clouds of that sensor (early radar scans can be empty).
    let mut seen = 0;
    while r.next_into(&mut ev)? {
        if ev.channel != msg_types::channels::SENSOR_POINTS {
            continue;
        }
        let Ok(pc) = PointCloud::decode(&ev.data) else {
            continue;
        };
        if pc.sensor_id != sensor_id {
            continue;
        }
        seen += 1;
        if best.as_ref().is_none_or(|b| pc.x.len() > b.x.len()) {
            best = Some(pc);
        }
        if seen >= 100 {
            break;
        }
    }
    best.with_context(|| format!("no {sensor_id} cloud in {}", log.display()))
}

/// `pc` with exactly `n` points: trimmed, or tiled (repeated) if it has fewer.
fn resize_cloud(pc: &PointCloud, n: usize) -> Result<PointCloud> {
    let m = pc.x.len();
    if m == 0 {
        bail!("cloud {} has no points", pc.sensor_id);
    }
    let take = |v: &Vec<f32>| -> Vec<f32> {
        if v.len() < m {
            return vec![0.0; n];
        }
        (0..n).map(|i| v[i % m]).collect()
    };
    Ok(PointCloud {
        num_points: n as i32,
        x: take(&pc.x),
        y: take(&pc.y),
        z: take(&pc.z),
        intensity: take(&pc.intensity),
        radial_velocity: take(&pc.radial_velocity),
        ..pc.clone()
    })
}

/// Interleaved box pass vs memcpy (and decode) over one cloud.
struct PassBench<'a> {
    kind: SensorKind,
    iso: Isometry3<f32>,
    cloud: &'a PointCloud,
    pass: PointPass,
    pipeline: PerceptionPipeline,
    out: Perception,
    tick: i64,
}

/// The cloud as the pipeline sees it (doppler only for radar).
fn cloud_view<'a>(kind: SensorKind, iso: &'a Isometry3<f32>, c: &'a PointCloud) -> CloudView<'a> {
    CloudView {
        sensor_kind: kind,
        vehicle_from_sensor: iso,
        x: &c.x,
        y: &c.y,
        z: &c.z,
        radial_velocity: if kind == SensorKind::Radar {
            &c.radial_velocity
        } else {
            &[]
        },
    }
}

impl PassBench<'_> {
    /// The box pass alone: box lengths from the speeds, the points, the counts and
    /// nearest objects.
    fn run_pass(&mut self) {
        let view = cloud_view(self.kind, &self.iso, self.cloud);
        self.pass.begin(20.0, 15.0);
        let _ = self.pass.add_cloud(black_box(&view));
        black_box(self.pass.result());
    }

    /// The box pass over a cloud of no points from the same sensor: what a pass costs
    /// whatever the points (box lengths, kernel, validation, nearest-object selection).
    fn run_empty_pass(&mut self) {
        let mut view = cloud_view(self.kind, &self.iso, self.cloud);
        (view.x, view.y, view.z, view.radial_velocity) = (&[], &[], &[], &[]);
        self.pass.begin(20.0, 15.0);
        let _ = self.pass.add_cloud(black_box(&view));
        black_box(self.pass.result());
    }

    /// The perception tick: the box pass plus both trackers.
    fn run_perception(&mut self) {
        let view = cloud_view(self.kind, &self.iso, self.cloud);
        self.tick += 1;
        self.pipeline.begin_tick(self.tick * 50_000, 20.0);
        let _ = self.pipeline.add_cloud(black_box(&view));
        self.pipeline.finish_tick(&mut self.out);
        black_box(&self.out);
    }
}

/// Box pass, memcpy, decode, features on one cloud; `reps` interleaved rounds.
#[allow(clippy::too_many_arguments)]
fn pass_vs_memcpy(
    label: &str,
    kind: SensorKind,
    iso: Isometry3<f32>,
    cloud: &PointCloud,
    config: &Config,
    reps: usize,
    stages: &mut Vec<StageResult>,
    ratios: &mut Vec<Ratio>,
    hgrm_dir: &Path,
) -> Result<Features> {
    let n = cloud.x.len();
    let mut b = PassBench {
        kind,
        iso,
        cloud,
        pass: PointPass::new(
            config.perception.geometry,
            config.perception.zones,
            config.perception.corridor,
        ),
        pipeline: PerceptionPipeline::new(config.perception),
        out: Perception::default(),
        tick: 0,
    };
    let (mut dx, mut dy, mut dz) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    let encoded = cloud.encode();
    let mut decoded = Box::<PointCloud>::default();
    let mut builder = FeatureBuilder::new();
    let mut features = Features::default();
    let ego = EgoInput {
        speed_mps: 20.0,
        accel_mps2: 0.0,
    };
    // Tiny clouds: time a batch of calls so the clock's own cost does not dominate.
    let small = n < 1024;
    let batch = if small { 64 } else { 1 };
    let (mut h_pass, mut h_perc, mut h_copy, mut h_dec, mut h_feat, mut h_empty) = (
        ns_histogram(),
        ns_histogram(),
        ns_histogram(),
        ns_histogram(),
        ns_histogram(),
        ns_histogram(),
    );
    let warm = reps / 10 + 1;
    for i in 0..reps + warm {
        let t = Instant::now();
        for _ in 0..batch {
            dx.copy_from_slice(black_box(&cloud.x));
            dy.copy_from_slice(black_box(&cloud.y));
            dz.copy_from_slice(black_box(&cloud.z));
            black_box((&mut dx, &mut dy, &mut dz));
        }
        let c = t.elapsed().as_nanos() as i64 / batch as i64;
        let t = Instant::now();
        for _ in 0..batch {
            b.run_pass();
        }
        let p = t.elapsed().as_nanos() as i64 / batch as i64;
        let t = Instant::now();
        for _ in 0..batch {
            b.run_perception();
        }
        let q = t.elapsed().as_nanos() as i64 / batch as i64;
        let t = Instant::now();
        for _ in 0..batch {
            decoded
                .decode_into(black_box(&encoded))
                .context("decode point_cloud_t")?;
            black_box(&decoded);
        }
        let d = t.elapsed().as_nanos() as i64 / batch as i64;
        let t = Instant::now();
        for _ in 0..batch {
            builder.process(black_box(&b.out), &ego, 20.0, &mut features);
            black_box(&features);
        }
        let f = t.elapsed().as_nanos() as i64 / batch as i64;
        let e = if small {
            let t = Instant::now();
            for _ in 0..batch {
                b.run_empty_pass();
            }
            t.elapsed().as_nanos() as i64 / batch as i64
        } else {
            0
        };
        if i >= warm {
            if small {
                record(&mut h_empty, e);
            }
            record(&mut h_copy, c);
            record(&mut h_pass, p);
            record(&mut h_perc, q);
            record(&mut h_dec, d);
            record(&mut h_feat, f);
        }
    }
    let tag = label.replace(' ', "_");
    for (name, h) in [
        (format!("box pass {label}"), &h_pass),
        (
            format!("perception tick (box pass + trackers) {label}"),
            &h_perc,
        ),
        (format!("memcpy x/y/z {label}"), &h_copy),
        (format!("decode point_cloud_t {label}"), &h_dec),
        (format!("features ({label} perception)"), &h_feat),
    ] {
        stages.push(StageResult { name, ns: pct(h) });
    }
    write_hgrm(hgrm_dir, &format!("box_pass_{tag}_ns"), &h_pass)?;
    write_hgrm(hgrm_dir, &format!("memcpy_{tag}_ns"), &h_copy)?;
    let c = pct(&h_copy);
    ratios.push(Ratio::of(
        format!("box pass / memcpy, {label}"),
        &pct(&h_pass),
        &c,
        Some(2.0),
    ));
    if small {
        // The part of the pass that does not depend on the points, against the same memcpy.
        stages.push(StageResult {
            name: format!("box pass 0 pts (fixed cost; the {label} cloud's sensor)"),
            ns: pct(&h_empty),
        });
        ratios.push(Ratio::of(
            format!("box pass over 0 pts / memcpy, {label}"),
            &pct(&h_empty),
            &c,
            None,
        ));
    }
    ratios.push(Ratio::of(
        format!("perception tick / memcpy, {label}"),
        &pct(&h_perc),
        &c,
        None,
    ));
    Ok(features)
}

/// A session with the daemon's options (1 intra-op thread, sequential, level 3) and a
/// preallocated `[n, H]` output, as `gvf_safetyd::model` does for batch 1.
struct OrtRunner {
    session: Session,
    run_options: RunOptions<HasSelectedOutputs>,
    input: Vec<f32>,
    n: usize,
    f: usize,
}

impl OrtRunner {
    fn new(env: &ort::environment::Environment, bytes: &[u8], n: usize, f: usize) -> Result<Self> {
        let session = Session::builder(env)
            .and_then(|b| Ok(b.with_intra_threads(1)?))
            .and_then(|b| Ok(b.with_inter_threads(1)?))
            .and_then(|b| Ok(b.with_parallel_execution(false)?))
            .and_then(|b| Ok(b.with_optimization_level(GraphOptimizationLevel::Level3)?))
            .and_then(|mut b| b.commit_from_memory(bytes))?;
        let out = Tensor::<f32>::new(&Allocator::default(), [n, NUM_HORIZONS])?;
        let run_options = RunOptions::new()?.with_outputs(
            OutputSelector::no_default()
                .with("predictions")
                .preallocate("predictions", out),
        );
        Ok(Self {
            session,
            run_options,
            input: vec![0.0; n * f],
            n,
            f,
        })
    }

    fn run(&mut self, out: &mut [f32]) -> Result<()> {
        let input = TensorRef::from_array_view(([self.n, self.f], &self.input[..]))?;
        let outputs = self
            .session
            .run_with_options(ort::inputs![input], &self.run_options)?;
        let (_, data) = outputs
            .get("predictions")
            .context("no predictions output")?
            .try_extract_tensor::<f32>()?;
        out.copy_from_slice(data);
        Ok(())
    }
}

fn stage(stages: &mut Vec<StageResult>, name: &str, h: &Histogram<u64>) {
    stages.push(StageResult {
        name: name.into(),
        ns: pct(h),
    });
}

/// Batch sizes of the inference stages: one row (the daemon's tick), the fuzzy controller's
/// sweep of 21 candidate actions on one model, and two such sweeps.
pub const INFERENCE_BATCHES: [usize; 3] = [1, 21, 42];

/// Inference at each of [`INFERENCE_BATCHES`]: the daemon's GvfModel (batch 1), a plain ORT
/// session, the native pass and the per-row `gemv` reference, interleaved.
#[allow(clippy::too_many_arguments)]
fn inference(
    env: &ort::environment::Environment,
    card: &Path,
    features: &[f32],
    reps: usize,
    stages: &mut Vec<StageResult>,
    ratios: &mut Vec<Ratio>,
    hgrm_dir: &Path,
    max_diff: &mut f32,
) -> Result<Vec<(usize, usize)>> {
    let mut model = GvfModel::load(
        env,
        card,
        Cumulant::Front,
        &gvf_core::features::FRONT_SCHEMA,
        InferenceEngine::Onnxruntime,
    )?;
    let bytes = std::fs::read(model.onnx_path())?;
    let layers = gvf_core::mlp::layers_from_onnx(&bytes)?;
    let shapes = layers.iter().map(|l| (l.in_dim, l.out_dim)).collect();
    let f = features.len();
    let mut rows_ref = GemvRows::new(&layers);
    let mut native = gvf_core::mlp::Mlp::new(layers)?;
    let mut out_daemon = [0f32; NUM_HORIZONS];
    for batch in INFERENCE_BATCHES {
        let mut ort_run = OrtRunner::new(env, &bytes, batch, f)?;
        for r in 0..batch {
            for (i, v) in features.iter().enumerate() {
                // Rows differ a little so nothing is trivially cached.
                ort_run.input[r * f + i] = v + 0.01 * r as f32;
            }
        }
        let input = ort_run.input.clone();
        let out = || vec![0f32; batch * NUM_HORIZONS];
        let (mut o_ort, mut o_nat, mut o_ref) = (out(), out(), out());
        let [mut h_ort, mut h_nat, mut h_ref, mut h_daemon] = [(); 4].map(|()| ns_histogram());
        let warm = reps / 10 + 1;
        for i in 0..reps + warm {
            // The calls take turns at going first, so none of them always finds the caches as
            // another one (ORT's code) left them.
            let mut t_ns = [0i64; 4];
            for k in 0..4 {
                let which = (i + k) % 4;
                let t = Instant::now();
                match which {
                    0 => ort_run.run(&mut o_ort)?,
                    1 => native.forward(black_box(&input), batch, &mut o_nat),
                    2 => rows_ref.forward(black_box(&input), batch, &mut o_ref),
                    _ if batch == 1 => model.predict(black_box(features), &mut out_daemon)?,
                    _ => {}
                }
                black_box((&o_nat, &o_ref));
                t_ns[which] = t.elapsed().as_nanos() as i64;
            }
            if i >= warm {
                record(&mut h_ort, t_ns[0]);
                record(&mut h_nat, t_ns[1]);
                record(&mut h_ref, t_ns[2]);
                if batch == 1 {
                    record(&mut h_daemon, t_ns[3]);
                }
            }
        }
        for (x, y) in o_ort.iter().zip(&o_nat) {
            *max_diff = max_diff.max((x - y).abs());
        }
        // The reference sums unfused in another order: rounding apart, the same network.
        let tol = gvf_safetyd::model::NATIVE_TOLERANCE;
        let diffs = || o_nat.iter().zip(&o_ref).map(|(x, y)| (x - y).abs());
        if diffs().any(|d| d.is_nan() || d > tol) {
            let off = diffs().fold(0.0f32, f32::max);
            bail!("batch {batch}: the native pass is {off:e} off the per-row gemv reference");
        }
        if batch == 1 {
            for (x, y) in out_daemon.iter().zip(&o_nat) {
                *max_diff = max_diff.max((x - y).abs());
            }
            stage(
                stages,
                "inference daemon GvfModel::predict, batch 1",
                &h_daemon,
            );
            write_hgrm(hgrm_dir, "inference_daemon_b1_ns", &h_daemon)?;
        }
        stage(stages, &format!("inference ORT, batch {batch}"), &h_ort);
        stage(stages, &format!("inference native, batch {batch}"), &h_nat);
        stage(
            stages,
            &format!("inference per-row gemv reference, batch {batch}"),
            &h_ref,
        );
        write_hgrm(hgrm_dir, &format!("inference_ort_b{batch}_ns"), &h_ort)?;
        write_hgrm(hgrm_dir, &format!("inference_native_b{batch}_ns"), &h_nat)?;
        write_hgrm(
            hgrm_dir,
            &format!("inference_gemv_rows_b{batch}_ns"),
            &h_ref,
        )?;
        let (o, n, g) = (pct(&h_ort), pct(&h_nat), pct(&h_ref));
        if batch == 1 {
            // The verdict at batch 1 is the daemon's own call (bound input and output).
            ratios.push(Ratio::of(
                "inference ORT (daemon GvfModel::predict) / native, batch 1".into(),
                &pct(&h_daemon),
                &n,
                Some(1.5),
            ));
            ratios.push(Ratio::of(
                "inference ORT (plain session run) / native, batch 1".into(),
                &o,
                &n,
                None,
            ));
        } else {
            ratios.push(Ratio::of(
                format!("inference ORT / native, batch {batch}"),
                &o,
                &n,
                Some(1.5),
            ));
            // The controllers' sweeps: the native pass must be no slower than ORT's GEMM.
            ratios.push(Ratio::of(
                format!("inference native / ORT, batch {batch}"),
                &n,
                &o,
                (batch == 21).then_some(1.0),
            ));
        }
        // Batch 1 must not lose to the per-row pass (the batched pass's one-row tiles).
        ratios.push(Ratio::of(
            format!("inference native / per-row gemv reference, batch {batch}"),
            &n,
            &g,
            (batch == 1).then_some(1.05),
        ));
    }
    Ok(shapes)
}

/// Controller, supervisor, rear alert: batches of 256 calls with varying inputs.
fn control(config: &Config, reps: usize, stages: &mut Vec<StageResult>) -> Result<()> {
    const B: i64 = 256;
    let mut ctl = RuleController::new(config.controller_params())?;
    let mut sup = Supervisor::new(config.supervisor_params())?;
    let mut alert = RearAlert::new(config.rear_alert_params())?;
    let (mut co, mut so, mut ao) = (
        ControllerOutput::default(),
        SupervisorOutput::default(),
        RearAlertOutput::default(),
    );
    let (mut hc, mut hs, mut ha) = (ns_histogram(), ns_histogram(), ns_histogram());
    let period = config.period_us();
    let mut now = 0i64;
    let mut a_prev = 20.0f64;
    for i in 0..reps {
        let base = now;
        let t = Instant::now();
        for k in 0..B {
            let p = ((k as f32) * 0.37).sin() * 0.5 + 0.5;
            let input = ControllerInput {
                front_prediction: p,
                a_prev_mps: a_prev,
            };
            ctl.process(base + k * period, black_box(&input), &mut co);
            a_prev = co.target_speed_mps;
        }
        let c = t.elapsed().as_nanos() as i64 / B;
        let t = Instant::now();
        for k in 0..B {
            let input = SupervisorInput {
                oldest_sensor_age_us: Some(10_000 + (k % 7) * 1000),
                ego_age_us: Some(20_000),
                model_fault: false,
                a_prev_mps: a_prev,
            };
            sup.process(base + k * period, black_box(&input), &mut so);
        }
        let s = t.elapsed().as_nanos() as i64 / B;
        let t = Instant::now();
        for k in 0..B {
            let p = ((k as f32) * 0.11).cos() * 0.5 + 0.5;
            let input = RearAlertInput {
                rear_prediction: p,
                rear_range_m: 10.0 + k as f32 * 0.01,
                closing_speed_mps: 2.0,
                rear_vehicle_speed_mps: 22.0,
            };
            alert.process(base + k * period, black_box(&input), &mut ao);
        }
        let a = t.elapsed().as_nanos() as i64 / B;
        black_box((&co, &so, &ao));
        now += B * period;
        if i > 0 {
            record(&mut hc, c);
            record(&mut hs, s);
            record(&mut ha, a);
        }
    }
    stage(stages, "controller (rule, Alg. 3)", &hc);
    stage(stages, "supervisor (fail-safe)", &hs);
    stage(stages, "rear alert", &ha);
    quality(config, reps, stages)
}

/// The quality monitor as the daemon runs it (three models, every horizon, both windows, all
/// rows known): batches of 256 ticks of varying predictions, cumulants and actions, after its
/// windows have filled.
fn quality(config: &Config, reps: usize, stages: &mut Vec<StageResult>) -> Result<()> {
    const B: usize = 256;
    let slot = ModelSlot {
        present: true,
        card_rmse: [0.05; NUM_HORIZONS],
        closed_loop: [[WindowReference {
            rmse: 0.2,
            abs_bias: 0.1,
            mean_abs_td_error: 0.01,
        }; NUM_WINDOWS]; NUM_HORIZONS],
    };
    let target = gvf_core::policy_params::TargetPolicyParams {
        sigma_mps: 0.1,
        ..Default::default()
    };
    let mut q = QualityMonitor::new(config.quality.params(config.period_s(), &target), [slot; 3])?;
    let mut out = QualityOutput::default();
    let mut h = ns_histogram();
    let mut k = 0usize;
    let next = |k: usize| {
        let x = k as f32;
        let p = (x * 0.013).sin() * 0.4 + 0.5;
        QualityInput {
            valid: true,
            action_mps: 20.0 + (x * 0.01).sin(),
            predictions: [[p, p * 0.9, p * 0.8]; 3],
            cumulants: [(k % 97 > 5) as u8 as f32, 1.0, 0.5],
        }
    };
    // Fill the long window first: the steady state has every sum and ring in use.
    for _ in 0..config
        .quality
        .params(config.period_s(), &target)
        .window_ticks[1]
        + 300
    {
        q.process(&next(k), &mut out);
        k += 1;
    }
    let inputs: Vec<QualityInput> = (0..B).map(|i| next(k + i)).collect();
    for i in 0..reps {
        let t = Instant::now();
        for input in &inputs {
            q.process(black_box(input), &mut out);
        }
        let per = t.elapsed().as_nanos() as i64 / B as i64;
        black_box(&out);
        if i > 0 {
            record(&mut h, per);
        }
    }
    stage(stages, QUALITY_STAGE, &h);
    Ok(())
}

/// Run the stage benchmarks on clouds from `radar_log` and `lidar_log`.
///
/// The stages (table in `docs/BENCHMARKS.md`):
/// - box pass (gvf_core `PointPass`: transform, both safety boxes, corridor nearest) over 131,072
///   and 64 points of recorded clouds vs a memcpy of the same x/y/z bytes, and the perception tick
///   around it (the pass plus the two trackers); for the small cloud also the pass over an empty
///   cloud from the same sensor, the part of its cost the points do not set;
/// - `point_cloud_t` decode of the same clouds (the receive thread's work);
/// - features (gvf_core `FeatureBuilder`);
/// - GVF inference through ONNX Runtime (the daemon's `GvfModel::predict` at batch 1, which is the
///   batch-1 verdict, and a plain session with the daemon's options at batch 1, 21 and 42) vs a
///   native forward pass of the same weights (`gvf_core::mlp::Mlp`, one matrix product per layer,
///   read back from the ONNX file; the daemon's `native` engine runs the same code), and the
///   per-row `gemv` pass it replaced as a reference;
/// - controller (rule, Alg. 3), supervisor and rear alert;
/// - the quality monitor (all three models, every horizon and window).
///
/// Sub-µs stages are timed in batches of calls (the clock's own cost would swamp a single call);
/// per-call values are the batch time divided by the batch size.
pub fn run(
    env: &ort::environment::Environment,
    models: &ModelSet,
    radar_log: &Path,
    lidar_log: &Path,
    quick: bool,
    out_dir: &Path,
) -> Result<StagesReport> {
    let config = daemon_config(models, 20.0, true);
    let hgrm_dir: PathBuf = out_dir.join("stages");
    let lidar_rec = first_cloud(lidar_log, LIDAR_ID)?;
    let radar_rec = first_cloud(radar_log, "radar_front")?;
    let lidar = resize_cloud(&lidar_rec, LIDAR_POINTS)?;
    let radar = resize_cloud(&radar_rec, RADAR_POINTS)?;
    let iso_of = |id: &str| -> Result<Isometry3<f32>> {
        let s = config
            .sensors
            .iter()
            .find(|s| s.id == id)
            .with_context(|| format!("sensor {id} not configured"))?;
        Ok(s.extrinsics.vehicle_from_sensor())
    };
    let (mut stages, mut ratios) = (Vec::new(), Vec::new());
    let scale = if quick { 10 } else { 1 };
    pass_vs_memcpy(
        "131072 pts",
        SensorKind::Lidar,
        iso_of(LIDAR_ID)?,
        &lidar,
        &config,
        2000 / scale,
        &mut stages,
        &mut ratios,
        &hgrm_dir,
    )?;
    let features = pass_vs_memcpy(
        "64 pts",
        SensorKind::Radar,
        iso_of("radar_front")?,
        &radar,
        &config,
        20_000 / scale,
        &mut stages,
        &mut ratios,
        &hgrm_dir,
    )?;
    let mut max_diff = 0f32;
    let front_layers = inference(
        env,
        &models.cards[0],
        &features.front,
        20_000 / scale,
        &mut stages,
        &mut ratios,
        &hgrm_dir,
        &mut max_diff,
    )?;
    control(&config, 4000 / scale, &mut stages)?;
    let report = StagesReport {
        stages,
        ratios,
        lidar_points_recorded: lidar_rec.x.len(),
        radar_points_recorded: radar_rec.x.len(),
        max_abs_diff_ort_native: max_diff,
        models: models.source.clone(),
        front_layers,
    };
    print(&report);
    Ok(report)
}

fn print(r: &StagesReport) {
    println!(
        "stages (ns per call; recorded clouds: lidar {} pts -> {LIDAR_POINTS}, radar {} pts -> {RADAR_POINTS}; models: {})",
        r.lidar_points_recorded, r.radar_points_recorded, r.models
    );
    println!("{}", pct_header());
    for s in &r.stages {
        println!("{}", pct_line(&s.name, "ns", &s.ns));
    }
    for q in &r.ratios {
        let target = q
            .target
            .map_or_else(|| "reported".to_string(), |t| format!("target <= {t}x"));
        println!(
            "  ratio {:<64} p50 {:>6.2}x  p99 {:>6.2}x  min {:>6.2}x  ({target})",
            q.name, q.p50, q.p99, q.min
        );
    }
    println!(
        "  front model layers {:?}; max |ORT - native| = {:.2e}",
        r.front_layers, r.max_abs_diff_ort_native
    );
}
