//! One closed-loop episode: simulator → radar clouds → `gvf_core`
//! perception and features (the daemon's own pipeline) → controller → ego
//! command, with the daemon's rear alert running on the rear GVF; truth is
//! recorded for the metrics.

use std::time::Instant;

use anyhow::Result;
use gvf_baselines::predictor::{NoPredictor, Predictor, HORIZONS};
use gvf_baselines::{
    ControlOutput, FrontTrack, Head, LinearNextStateModel, Observation, RearTrack,
};
use gvf_core::cloud::CloudView;
use gvf_core::control::{AlertRule, RearAlert, RearAlertInput, RearAlertOutput, RearAlertParams};
use gvf_core::{EgoInput, FeatureBuilder, Features, Perception, PerceptionPipeline};
use gvf_safetyd::config::Config;
use gvf_sim::sensors::SensorFrame;
use gvf_sim::{CollisionKind, EgoCommand, World};

use super::cases::Case;
use super::controllers::{build, ControllerKind};
use super::metrics::{summarise, EpisodeMetrics, TickSample, D_MIN_M, RULES, TAU_S};
use super::predictor::GvfPredictor;

/// Tick period, s.
pub const DT_S: f64 = 0.05;

/// One traced tick, true state after the step (the Fig. 4 plots and `--trace` CSVs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TracePoint {
    pub t_s: f64,
    /// Lead vehicle: bumper-to-bumper gap m, speed m/s (None when no lead is ahead).
    pub lead: Option<(f64, f64)>,
    /// Rear vehicle: gap m, speed m/s.
    pub rear: Option<(f64, f64)>,
    pub ego_speed_mps: f64,
    pub ego_accel_mps2: f64,
    /// Target speed the simulator applied this step, m/s.
    pub applied_target_mps: f64,
    /// The controller's mode label.
    pub mode: &'static str,
    /// Front and rear GVF predictions at the previous action, the daemon's horizons
    /// (NaN without the models).
    pub front_prediction: f64,
    pub rear_prediction: f64,
    /// The rear alert's level (0 none, 1 caution, 2 danger).
    pub rear_alert_level: u8,
}

impl TracePoint {
    /// Gap minus the front zone length h_f (< 0: inside the zone), m.
    pub fn safe_margin_m(&self) -> Option<f64> {
        self.lead
            .map(|(gap, _)| gap - (D_MIN_M + TAU_S * self.ego_speed_mps))
    }
}

/// An episode's result.
#[derive(Debug, Clone)]
pub struct EpisodeOutput {
    pub metrics: EpisodeMetrics,
    pub trace: Vec<TracePoint>,
}

/// Run `kind` on `case` with `seed`. GVF controllers (and the rear alert)
/// need `predictor`.
pub fn run_episode(
    case: &Case,
    seed: u64,
    kind: ControllerKind,
    mpc_model: &LinearNextStateModel,
    mut predictor: Option<&mut GvfPredictor>,
    record_trace: bool,
) -> Result<EpisodeOutput> {
    let spec = case.spec()?;
    let mut world = World::new(&spec, seed);
    let set_speed = world.params().ego_target_mps;
    let lag_s = world.params().ego_lag_tau_s;
    let mut ctrl = build(kind, set_speed, mpc_model)?;
    let config = Config::default();
    let mut perception_params = config.perception;
    perception_params.geometry = *world.ego_geometry();
    let mut pipeline = PerceptionPipeline::new(perception_params);
    let mut features = FeatureBuilder::new();
    let mut feats = Features::default();
    let mut perc = Perception::default();
    let mut frame = SensorFrame::default();
    // The daemon's alert (threat rule) and, beside it for comparison, the paper's
    // prediction-only alert; neither drives anything.
    let mut alerts = [
        RearAlert::new(config.rear_alert_params())?,
        RearAlert::new(RearAlertParams {
            rule: AlertRule::Prediction,
            ..config.rear_alert_params()
        })?,
    ];
    let alert_h = Config::horizon_index(config.rear_alert.gamma).unwrap_or(HORIZONS - 1);
    let front_h = Config::horizon_index(config.controller.gamma).unwrap_or(HORIZONS - 1);
    let mut alert_out = [RearAlertOutput::default(); RULES];
    let mut out = ControlOutput::default();
    let mut samples = Vec::with_capacity((world.duration_us() / 50_000) as usize + 1);
    let mut trace = Vec::new();
    let mut applied = world.ego().applied_target_speed_mps;
    let mut collision = None;
    let mut isos: Vec<nalgebra::Isometry3<f32>> = Vec::new();
    loop {
        let now_us = world.time_us();
        world.sense(&mut frame);
        let ego = world.ego();
        {
            if isos.len() != frame.clouds.len() {
                isos = frame
                    .clouds
                    .iter()
                    .map(|c| c.extrinsics.vehicle_from_sensor())
                    .collect();
            }
            let mut views = Vec::with_capacity(frame.clouds.len());
            for (c, iso) in frame.clouds.iter().zip(&isos) {
                views.push(CloudView::new(
                    c.kind,
                    iso,
                    &c.cloud.x,
                    &c.cloud.y,
                    &c.cloud.z,
                    &c.cloud.radial_velocity,
                )?);
            }
            // A malformed cloud is skipped inside; the tick still completes.
            let _ = pipeline.process(now_us, ego.speed_mps as f32, &views, &mut perc);
        }
        let ego_in = EgoInput {
            speed_mps: ego.speed_mps as f32,
            accel_mps2: ego.accel_mps2 as f32,
        };
        features.process(&perc, &ego_in, applied as f32, &mut feats);
        let mut rear_level = [0u8; RULES];
        let (mut front_prediction, mut rear_prediction) = (f64::NAN, f64::NAN);
        if let Some(p) = predictor.as_deref_mut() {
            p.set_state(&feats);
            let mut rear = [[0.0; HORIZONS]];
            p.predict(Head::Rear, &[applied], &mut rear)?;
            rear_prediction = rear[0][alert_h];
            if record_trace {
                let mut front = [[0.0; HORIZONS]];
                p.predict(Head::Front, &[applied], &mut front)?;
                front_prediction = front[0][front_h];
            }
            let input = RearAlertInput {
                rear_prediction: rear[0][alert_h] as f32,
                rear_range_m: perc.rear_range_m.unwrap_or(-1.0),
                closing_speed_mps: perc.rear_closing_speed_mps,
                rear_vehicle_speed_mps: perc.rear_vehicle_speed_mps,
            };
            for ((a, o), level) in alerts.iter_mut().zip(&mut alert_out).zip(&mut rear_level) {
                a.process(now_us, &input, o);
                *level = o.level as u8;
            }
        }
        let obs = Observation {
            ego_speed_mps: ego.speed_mps,
            ego_accel_mps2: ego.accel_mps2,
            front: FrontTrack::of(&perc),
            rear: RearTrack::of(&perc),
            front_clear: perc.front_safe,
            prev_action: applied,
            set_speed_mps: set_speed,
            dt_s: DT_S,
        };
        let t0 = Instant::now();
        match predictor.as_deref_mut() {
            Some(p) => ctrl.process(now_us, &obs, p, &mut out)?,
            None => {
                let mut none = NoPredictor;
                ctrl.process(now_us, &obs, &mut none as &mut dyn Predictor, &mut out)?
            }
        }
        let compute_us = t0.elapsed().as_secs_f64() * 1e6;
        let cmd = EgoCommand::from_controller(out.command, ego.speed_mps, lag_s);
        let step = world.step(cmd);
        let truth = world.truth();
        applied = world.ego().applied_target_speed_mps;
        let lead = truth.lead.map(|l| (l.gap_m, l.speed_mps));
        samples.push(TickSample {
            t_s: truth.time_us as f64 * 1e-6,
            ego_speed_mps: truth.ego_speed_mps,
            ego_accel_mps2: truth.ego_accel_mps2,
            lead,
            rear: truth.rear.map(|r| (r.gap_m, r.speed_mps)),
            rear_level,
            predictions: out.cost.predictions,
            model_rows: out.cost.model_rows,
            compute_us,
        });
        if record_trace {
            trace.push(TracePoint {
                t_s: truth.time_us as f64 * 1e-6,
                lead,
                rear: truth.rear.map(|r| (r.gap_m, r.speed_mps)),
                ego_speed_mps: truth.ego_speed_mps,
                ego_accel_mps2: truth.ego_accel_mps2,
                applied_target_mps: applied,
                mode: out.mode,
                front_prediction,
                rear_prediction,
                rear_alert_level: rear_level[0],
            });
        }
        if let Some(c) = step.collision {
            collision = Some(match c {
                CollisionKind::Front => "front",
                CollisionKind::Rear => "rear",
            });
        }
        if step.done {
            break;
        }
    }
    Ok(EpisodeOutput {
        metrics: summarise(&samples, DT_S, collision),
        trace,
    })
}
