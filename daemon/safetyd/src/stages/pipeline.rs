//! The tick pipeline ([`Pipeline`]): latch → perception → features → GVF inference → quality
//! monitor → rear alert → supervisor and controller (or the fallback; the rear-aware mode on the
//! controller's command) → publish, run in order by [`Pipeline::tick`].

use std::time::Instant;

use gvf_core::control::{
    AlertLevel, ControlMode, ControllerInput, ControllerOutput, FallbackController, FallbackInput,
    FallbackOutput, RearAlert, RearAlertInput, RearAlertOutput, RearAwareDecision, RearAwareInput,
    RearAwareOutput, RuleController, Supervisor, SupervisorInput, SupervisorOutput,
};
use gvf_core::cumulant::{speed_cumulant, speed_from_prediction_mps, NUM_HORIZONS};
use gvf_core::features::{FRONT_SCHEMA, REAR_SCHEMA, SPEED_SCHEMA};
use gvf_core::quality::{QualityInput, QualityOutput};
use gvf_core::rss::{rss_distances, RssDistances, RssParams};
use gvf_core::{
    CloudView, Cumulant, EgoInput, FeatureBuilder, Features, Perception, PerceptionPipeline,
    SensorKind, GAMMAS,
};
use msg_types::{AccCommand, GvfQuality, LcmMessage, RearAlert as RearAlertMsg, SafetyState};
use nalgebra::Isometry3;

use crate::config::Config;
use crate::input::CloudRecycler;
use crate::input::InputMsg;
use crate::model::{GvfModel, ModelError};
use crate::output::OutputSink;
use crate::output::{Stage, Telemetry};
use crate::run::Clock;
use crate::stages::{Latch, LatchCounts, LatchOutput, QualityStage, RearAwareStage};

/// What every stage gets: the tick number and the tick time (read once, at the top).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickContext {
    /// Tick number on the schedule grid.
    pub tick: i64,
    /// Tick time, µs since the epoch (the scheduled start, not the wake-up).
    pub now_us: i64,
}

/// The three GVF models.
#[derive(Debug)]
pub struct Models {
    /// Front safety.
    pub front: GvfModel,
    /// Rear safety.
    pub rear: GvfModel,
    /// Speed (optional).
    pub speed: Option<GvfModel>,
}

impl Models {
    /// Load and verify the configured models (exit code 2 on error, before any tick).
    pub fn load(env: &ort::environment::Environment, config: &Config) -> Result<Self, ModelError> {
        let m = &config.models;
        let front = GvfModel::load(env, &m.front_card, Cumulant::Front, &FRONT_SCHEMA, m.engine)?;
        let rear = GvfModel::load(env, &m.rear_card, Cumulant::Rear, &REAR_SCHEMA, m.engine)?;
        let speed = if m.speed_card.as_os_str().is_empty() {
            None
        } else {
            Some(GvfModel::load(
                env,
                &m.speed_card,
                Cumulant::Speed,
                &SPEED_SCHEMA,
                m.engine,
            )?)
        };
        Ok(Self { front, rear, speed })
    }
}

/// All horizons of all models for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Predictions {
    /// Front safety, one per gamma.
    pub front: [f32; NUM_HORIZONS],
    /// Rear safety, one per gamma.
    pub rear: [f32; NUM_HORIZONS],
    /// Speed (normalised), one per gamma; NaN without a speed model.
    pub speed: [f32; NUM_HORIZONS],
    /// A model failed or produced a non-finite value.
    pub fault: bool,
}

/// Counters of the tick side (the receive side has its own).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickCounts {
    /// Ticks run.
    pub ticks: u64,
    /// Latch counters.
    pub latch: LatchCounts,
    /// Messages dropped while waiting in the latch.
    pub latch_dropped: u64,
    /// Ticks with a model fault.
    pub model_faults: u64,
    /// Fail-safe entries (after having left it).
    pub fail_safe_entries: u64,
    /// Publish errors.
    pub publish_errors: u64,
}

/// The outputs of the last tick (preallocated, reused).
#[derive(Debug, Clone, Default)]
pub struct TickOutputs {
    /// `acc_command_t`.
    pub acc: AccCommand,
    /// `safety_state_t`.
    pub safety: SafetyState,
    /// `rear_alert_t`.
    pub alert: RearAlertMsg,
    /// Whether this tick published `gvf_quality_t` (its content: [`Pipeline::quality_message`]).
    pub quality_published: bool,
}

/// Sensor set-up resolved from the config.
#[derive(Debug, Clone)]
struct SensorSlot {
    kind: SensorKind,
    vehicle_from_sensor: Isometry3<f32>,
}

/// The whole per-tick pipeline with its state.
///
/// Each stage is a plain struct with preallocated output; [`Pipeline::tick`] runs them in order
/// with the tick time from its [`TickContext`]. Only the tick time and the latched inputs feed the
/// outputs; stage durations go to [`Telemetry`].
#[derive(Debug)]
pub struct Pipeline {
    sensors: Vec<SensorSlot>,
    sensor_stale_us: i64,
    ego_stale_us: i64,
    channels: [String; 3],
    quality_channel: String,
    rss: RssParams,
    rss_out: RssDistances,
    controller_h: usize,
    alert_h: usize,
    v_target_mps: f64,
    latch: Latch,
    latch_out: LatchOutput,
    perception: PerceptionPipeline,
    perception_out: Perception,
    features: FeatureBuilder,
    features_out: Features,
    models: Models,
    predictions: Predictions,
    quality: QualityStage,
    quality_in: QualityInput,
    quality_out: QualityOutput,
    supervisor: Supervisor,
    supervisor_out: SupervisorOutput,
    controller: RuleController,
    controller_out: ControllerOutput,
    fallback: FallbackController,
    fallback_out: FallbackOutput,
    /// The rear-aware mode (`rear_aware.enabled`).
    rear_aware: Option<RearAwareStage>,
    rear_aware_out: RearAwareOutput,
    alert: RearAlert,
    alert_out: RearAlertOutput,
    command_mps: Option<f64>,
    outputs: TickOutputs,
    encode_buf: Vec<u8>,
    counts: TickCounts,
}

fn mode_code(mode: ControlMode) -> i8 {
    match mode {
        ControlMode::Cruise => AccCommand::MODE_CRUISE,
        ControlMode::SafetyDecelerate => AccCommand::MODE_SAFETY_DECELERATE,
        ControlMode::Hold => AccCommand::MODE_HOLD,
        ControlMode::FailSafe => AccCommand::MODE_FAIL_SAFE,
        ControlMode::Fallback => AccCommand::MODE_FALLBACK,
        ControlMode::RearAware => AccCommand::MODE_REAR_AWARE,
    }
}

fn level_code(level: AlertLevel) -> i8 {
    match level {
        AlertLevel::None => RearAlertMsg::LEVEL_NONE,
        AlertLevel::Caution => RearAlertMsg::LEVEL_CAUTION,
        AlertLevel::Danger => RearAlertMsg::LEVEL_DANGER,
    }
}

/// Non-finite → 0 (the most unsafe prediction) for published prediction fields.
fn finite_or_zero(v: f32) -> f32 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

impl Pipeline {
    /// A pipeline for a validated `config` and its loaded `models`.
    pub fn new(config: &Config, models: Models) -> Result<Self, gvf_core::control::ParamError> {
        let sensors = config
            .sensors
            .iter()
            .map(|s| SensorSlot {
                kind: s.kind,
                vehicle_from_sensor: s.extrinsics.vehicle_from_sensor(),
            })
            .collect::<Vec<_>>();
        let controller_h =
            Config::horizon_index(config.controller.gamma).unwrap_or(NUM_HORIZONS - 1);
        let alert_h = Config::horizon_index(config.rear_alert.gamma).unwrap_or(NUM_HORIZONS - 1);
        let mut outputs = TickOutputs::default();
        outputs.safety.num_horizons = NUM_HORIZONS as i8;
        outputs.safety.gammas = GAMMAS.to_vec();
        outputs.safety.front_predictions = vec![0.0; NUM_HORIZONS];
        outputs.safety.rear_predictions = vec![0.0; NUM_HORIZONS];
        let b = &config.bus;
        let quality = QualityStage::new(config, &models)?;
        // Room for the largest output (gvf_quality_t's rows are sized now), so no tick grows it.
        let encode_capacity = quality.message().encoded_len().max(512);
        let fallback = FallbackController::new(config.quality.fallback_params(
            config.rss,
            config.controller.v_target_mps,
            config.period_s(),
        ))?;
        Ok(Self {
            latch: Latch::new(
                sensors.len(),
                (config.tick.future_tolerance_ms * 1e3).round() as i64,
                config.tick.input_queue_capacity * 4,
            ),
            sensors,
            sensor_stale_us: config.supervisor_params().sensor_stale_us,
            ego_stale_us: config.supervisor_params().ego_stale_us,
            channels: [
                b.acc_command_channel.clone(),
                b.safety_state_channel.clone(),
                b.rear_alert_channel.clone(),
            ],
            quality_channel: b.gvf_quality_channel.clone(),
            rss: config.rss,
            rss_out: RssDistances::default(),
            controller_h,
            alert_h,
            v_target_mps: config.controller.v_target_mps,
            latch_out: LatchOutput::default(),
            perception: PerceptionPipeline::new(config.perception),
            perception_out: Perception::default(),
            features: FeatureBuilder::new(),
            features_out: Features::default(),
            models,
            predictions: Predictions::default(),
            quality,
            quality_in: QualityInput::default(),
            quality_out: QualityOutput::default(),
            supervisor: Supervisor::new(config.supervisor_params())?,
            supervisor_out: SupervisorOutput::default(),
            controller: RuleController::new(config.controller_params())?,
            controller_out: ControllerOutput::default(),
            fallback,
            fallback_out: FallbackOutput::default(),
            rear_aware: if config.rear_aware.enabled {
                Some(RearAwareStage::new(config.rear_aware_params())?)
            } else {
                None
            },
            rear_aware_out: RearAwareOutput::default(),
            alert: RearAlert::new(config.rear_alert_params())?,
            alert_out: RearAlertOutput::default(),
            command_mps: None,
            outputs,
            encode_buf: Vec::with_capacity(encode_capacity),
            counts: TickCounts::default(),
        })
    }

    /// Hand a received message to the latch (it is used by the first tick at or after its
    /// receive time).
    pub fn push_input(&mut self, msg: InputMsg) {
        self.latch.push(msg);
    }

    /// Give the clouds the latch lets go of back to the decoder's pool (`recycler` from
    /// [`crate::input::InputDecoder::cloud_recycler`]) instead of freeing them on the tick.
    pub fn recycle_clouds_to(&mut self, recycler: CloudRecycler) {
        self.latch.set_recycler(recycler);
    }

    /// Counters so far.
    pub fn counts(&self) -> TickCounts {
        TickCounts {
            latch: self.latch.counts(),
            latch_dropped: self.latch.dropped(),
            fail_safe_entries: self.supervisor.entries(),
            ..self.counts
        }
    }

    /// The last tick's outputs.
    pub fn outputs(&self) -> &TickOutputs {
        &self.outputs
    }

    /// The last tick's perception.
    pub fn perception(&self) -> &Perception {
        &self.perception_out
    }

    /// The last tick's feature rows (front, rear, speed), as the models saw them.
    pub fn features(&self) -> &Features {
        &self.features_out
    }

    /// The last tick's latched inputs and their ages.
    pub fn latched(&self) -> &LatchOutput {
        &self.latch_out
    }

    /// The last tick's quality figures and flag.
    pub fn quality(&self) -> &QualityOutput {
        &self.quality_out
    }

    /// The last `gvf_quality_t` filled (published when [`TickOutputs::quality_published`]).
    pub fn quality_message(&self) -> &GvfQuality {
        self.quality.message()
    }

    /// The last tick's supervisor decision.
    pub fn supervisor_output(&self) -> &SupervisorOutput {
        &self.supervisor_out
    }

    fn stage_perception(&mut self, now_us: i64) {
        let ego_speed = self
            .latch_out
            .ego
            .as_ref()
            .map_or(0.0, |l| l.ego.speed_mps as f32);
        self.perception.begin_tick(now_us, ego_speed);
        for (slot, latched) in self.sensors.iter().zip(&self.latch_out.clouds) {
            let Some(l) = latched else { continue };
            // Zero-order hold, but never data the supervisor calls stale.
            if now_us.saturating_sub(l.recv_us) > self.sensor_stale_us {
                continue;
            }
            let c = &l.cloud;
            let n = c.x.len().min(c.y.len()).min(c.z.len());
            let rv: &[f32] = if c.radial_velocity.len() >= n {
                &c.radial_velocity[..n]
            } else {
                &[]
            };
            let view = CloudView {
                sensor_kind: slot.kind,
                vehicle_from_sensor: &slot.vehicle_from_sensor,
                x: &c.x[..n],
                y: &c.y[..n],
                z: &c.z[..n],
                radial_velocity: rv,
            };
            // Lengths were made consistent above, so this cannot fail; ignore defensively.
            let _ = self.perception.add_cloud(&view);
        }
        self.perception.finish_tick(&mut self.perception_out);
    }

    fn stage_features(&mut self) {
        let fresh_ego = self
            .latch_out
            .ego_age_us
            .is_some_and(|age| age <= self.ego_stale_us);
        if !fresh_ego {
            // No trustworthy action history: start it afresh when the ego state returns (this
            // also makes a replay that starts mid-run agree with the live run).
            self.features.reset();
        }
        let (ego, action) = match self.latch_out.ego.as_ref().map(|l| &l.ego) {
            Some(e) => (
                EgoInput {
                    speed_mps: e.speed_mps as f32,
                    accel_mps2: e.accel_mps2 as f32,
                },
                e.applied_target_speed_mps as f32,
            ),
            None => (EgoInput::default(), self.command_mps.unwrap_or(0.0) as f32),
        };
        self.features
            .process(&self.perception_out, &ego, action, &mut self.features_out);
    }

    /// Run every model on `f` into `p` (all horizons; NaN speed without a speed model) and set
    /// `p.fault` if one failed.
    fn run_models(models: &mut Models, f: &Features, p: &mut Predictions) {
        let mut fault = models.front.predict(&f.front, &mut p.front).is_err();
        fault |= models.rear.predict(&f.rear, &mut p.rear).is_err();
        match models.speed.as_mut() {
            Some(m) => fault |= m.predict(&f.speed, &mut p.speed).is_err(),
            None => p.speed = [f32::NAN; NUM_HORIZONS],
        }
        p.fault = fault;
    }

    fn stage_inference(&mut self) {
        Self::run_models(&mut self.models, &self.features_out, &mut self.predictions);
        if self.predictions.fault {
            self.counts.model_faults += 1;
        }
    }

    /// Run the models once on the last tick's features and throw the results away: the live
    /// loop calls this shortly before a deadline so the tick finds the models' code and
    /// weights in cache (after 50 ms idle at 20 Hz the first inference is many times slower
    /// than a warm one). Touches no state that feeds an output: the predictions go to a
    /// scratch buffer and errors are not counted.
    pub fn warm_up(&mut self) {
        let mut scratch = Predictions::default();
        Self::run_models(&mut self.models, &self.features_out, &mut scratch);
    }

    /// The quality monitor's input: this tick's predictions, the cumulants the perception
    /// measured now (the previous tick's `c_{t+1}`), the action the features used, and whether
    /// the tick is one the supervisor would trust.
    fn stage_quality(&mut self, now_us: i64) {
        let p = &self.perception_out;
        let ego = self.latch_out.ego.as_ref().filter(|_| {
            self.latch_out
                .ego_age_us
                .is_some_and(|a| a <= self.ego_stale_us)
        });
        let sensors_fresh = self
            .latch_out
            .oldest_sensor_age_us
            .is_some_and(|a| a <= self.sensor_stale_us);
        let q = &mut self.quality_in;
        q.valid = ego.is_some() && sensors_fresh && !self.predictions.fault;
        q.action_mps = ego.map_or(f32::NAN, |l| l.ego.applied_target_speed_mps as f32);
        q.predictions = [
            self.predictions.front,
            self.predictions.rear,
            self.predictions.speed,
        ];
        q.cumulants = [
            p.front_cumulant(),
            p.rear_cumulant(),
            ego.map_or(f32::NAN, |l| speed_cumulant(l.ego.speed_mps as f32)),
        ];
        self.quality
            .process(now_us, &self.quality_in, &mut self.quality_out);
    }

    fn stage_control(&mut self, now_us: i64) {
        if self.command_mps.is_none() {
            // Start from what the vehicle is doing, if known.
            self.command_mps = self
                .latch_out
                .ego
                .as_ref()
                .map(|l| l.ego.applied_target_speed_mps)
                .filter(|v| v.is_finite())
                .map(|v| v.clamp(0.0, self.v_target_mps));
        }
        let a_prev = self.command_mps.unwrap_or(0.0);
        let input = SupervisorInput {
            oldest_sensor_age_us: self.latch_out.oldest_sensor_age_us,
            ego_age_us: self.latch_out.ego_age_us,
            model_fault: self.predictions.fault,
            a_prev_mps: a_prev,
        };
        self.supervisor
            .process(now_us, &input, &mut self.supervisor_out);
        let front = self.predictions.front[self.controller_h];
        if self.supervisor_out.fail_safe {
            self.controller.reset();
            self.controller_out = ControllerOutput {
                target_speed_mps: self.supervisor_out.fail_safe_command_mps,
                mode: ControlMode::FailSafe,
                effective_prediction: finite_or_zero(front),
            };
        } else if self.quality_out.unreliable && self.quality.fallback_enabled() {
            // No learned prediction: the RSS distance to the tracked lead.
            self.controller.reset();
            let p = &self.perception_out;
            let input = FallbackInput {
                lead_gap_m: p.front_range_m,
                lead_speed_mps: p.ego_speed_mps + p.front_range_rate_mps,
                a_prev_mps: a_prev,
            };
            self.fallback
                .process(now_us, &input, &mut self.fallback_out);
            self.controller_out = ControllerOutput {
                target_speed_mps: self.fallback_out.target_speed_mps,
                mode: ControlMode::Fallback,
                effective_prediction: finite_or_zero(front),
            };
        } else {
            self.fallback.reset();
            let input = ControllerInput {
                front_prediction: front,
                a_prev_mps: a_prev,
            };
            self.controller
                .process(now_us, &input, &mut self.controller_out);
            self.stage_rear_aware();
        }
        // Until the vehicle has been heard from there is no previous action to continue from.
        if self.command_mps.is_some() || self.latch_out.ego.is_some() {
            self.command_mps = Some(self.controller_out.target_speed_mps);
        }
    }

    /// The rear-aware mode on the rule's command, with this tick's rear alert (run before the
    /// controller; it reads only the perception and the predictions).
    fn stage_rear_aware(&mut self) {
        let Some(stage) = self.rear_aware.as_mut() else {
            return;
        };
        let p = &self.perception_out;
        let input = RearAwareInput {
            alert_level: self.alert_out.level,
            rule_target_mps: self.controller_out.target_speed_mps,
            ego_speed_mps: f64::from(p.ego_speed_mps),
            lead_gap_m: p.front_range_m,
            lead_speed_mps: p.ego_speed_mps + p.front_range_rate_mps,
            front_clear: p.front_safe,
        };
        stage.process(
            &input,
            &mut self.models.front,
            &mut self.models.rear,
            &self.features_out,
            self.controller_h,
            self.alert_h,
            &mut self.rear_aware_out,
        );
        if self.rear_aware_out.decision == RearAwareDecision::Chose {
            self.controller_out.target_speed_mps = self.rear_aware_out.target_speed_mps;
            self.controller_out.mode = ControlMode::RearAware;
        }
    }

    /// What the rear-aware mode did on the last tick (`Idle` when it is off).
    pub fn rear_aware_output(&self) -> &RearAwareOutput {
        &self.rear_aware_out
    }

    fn stage_alert(&mut self, now_us: i64) {
        let p = &self.perception_out;
        let input = RearAlertInput {
            rear_prediction: if self.predictions.fault {
                f32::NAN
            } else {
                self.predictions.rear[self.alert_h]
            },
            rear_range_m: p.rear_range_m.unwrap_or(-1.0),
            closing_speed_mps: p.rear_closing_speed_mps,
            rear_vehicle_speed_mps: p.rear_vehicle_speed_mps,
        };
        self.alert.process(now_us, &input, &mut self.alert_out);
    }

    fn stage_rss(&mut self) {
        self.rss_out = rss_distances(&self.perception_out, &self.rss);
    }

    fn fill_outputs(&mut self, ctx: &TickContext) {
        let p = &self.perception_out;
        let pred = &self.predictions;
        let o = &mut self.outputs;
        o.acc.utime = ctx.now_us;
        o.acc.tick = ctx.tick;
        o.acc.ego_utime = self.latch_out.ego.as_ref().map_or(0, |l| l.ego.utime);
        o.acc.target_speed_mps = self.controller_out.target_speed_mps;
        o.acc.mode = mode_code(self.controller_out.mode);
        o.acc.front_prediction = finite_or_zero(pred.front[self.controller_h]);

        let s = &mut o.safety;
        s.utime = ctx.now_us;
        s.tick = ctx.tick;
        s.front_points = p.front_points.min(i32::MAX as u32) as i32;
        s.rear_points = p.rear_points.min(i32::MAX as u32) as i32;
        s.front_box_length_m = p.front_box_length_m;
        s.rear_box_length_m = p.rear_box_length_m;
        s.front_safe = p.front_safe as i8;
        s.rear_safe = p.rear_safe as i8;
        s.front_range_m = p.front_range_m.unwrap_or(-1.0);
        s.rear_range_m = p.rear_range_m.unwrap_or(-1.0);
        s.rear_vehicle_speed_mps = p.rear_vehicle_speed_mps;
        for h in 0..NUM_HORIZONS {
            s.front_predictions[h] = finite_or_zero(pred.front[h]);
            s.rear_predictions[h] = finite_or_zero(pred.rear[h]);
        }
        let speed = pred.speed[NUM_HORIZONS - 1];
        s.speed_prediction_mps = if speed.is_finite() {
            speed_from_prediction_mps(speed)
        } else {
            -1.0
        };
        s.front_rss_distance_m = self.rss_out.front_m.unwrap_or(-1.0);
        s.rear_rss_distance_m = self.rss_out.rear_m.unwrap_or(-1.0);
        let mut flags = self.supervisor_out.status_flags;
        if p.nonfinite_points > 0 {
            flags |= SafetyState::STATUS_BAD_POINTS;
        }
        if !p.rear_tracked {
            flags |= SafetyState::STATUS_NO_REAR_TRACK;
        }
        if self.quality_out.unreliable {
            flags |= SafetyState::STATUS_PREDICTIONS_UNRELIABLE;
        }
        s.status_flags = flags;

        let a = &mut o.alert;
        a.utime = ctx.now_us;
        a.tick = ctx.tick;
        a.level = level_code(self.alert_out.level);
        a.rear_prediction = finite_or_zero(self.alert_out.rear_prediction);
        a.rear_range_m = self.alert_out.rear_range_m;
        a.closing_speed_mps = self.alert_out.closing_speed_mps;
    }

    fn publish(&mut self, ctx: &TickContext, sink: &mut dyn OutputSink) {
        let o = &self.outputs;
        let msgs: [&dyn Encode; 3] = [&o.acc, &o.safety, &o.alert];
        for (msg, channel) in msgs.iter().zip(&self.channels) {
            self.encode_buf.clear();
            msg.encode_to(&mut self.encode_buf);
            if sink.publish(ctx.now_us, channel, &self.encode_buf).is_err() {
                self.counts.publish_errors += 1;
            }
        }
        self.outputs.quality_published = self.quality.due(ctx.tick);
        if self.outputs.quality_published {
            self.encode_buf.clear();
            self.quality
                .fill(ctx.now_us, ctx.tick, &self.quality_out)
                .encode_into(&mut self.encode_buf);
            if sink
                .publish(ctx.now_us, &self.quality_channel, &self.encode_buf)
                .is_err()
            {
                self.counts.publish_errors += 1;
            }
        }
    }

    /// Give the models back (to reuse them in another pipeline).
    pub fn into_models(self) -> Models {
        self.models
    }

    /// One tick. `latency_clock`, when given, is read after publishing, only for the
    /// input-to-output latency histogram (receive stamps are on its base).
    pub fn tick(
        &mut self,
        ctx: &TickContext,
        sink: &mut dyn OutputSink,
        latency_clock: Option<&dyn Clock>,
        telemetry: &mut Telemetry,
    ) {
        let now_us = ctx.now_us;
        let mut t = Instant::now();
        let mut lap = |telemetry: &mut Telemetry, stage: Stage| {
            let n = Instant::now();
            telemetry.record_stage(stage, n.duration_since(t).as_micros() as i64);
            t = n;
        };
        self.latch.process(now_us, &mut self.latch_out);
        for t in self.latch_out.taken_raw.drain(..) {
            sink.record_input(t.recv_us, t.class, t.data);
        }
        lap(telemetry, Stage::Latch);
        self.stage_perception(now_us);
        lap(telemetry, Stage::Perception);
        self.stage_features();
        lap(telemetry, Stage::Features);
        self.stage_inference();
        lap(telemetry, Stage::Inference);
        self.stage_quality(now_us);
        lap(telemetry, Stage::Quality);
        // The alert before the controller: the rear-aware mode acts on this tick's level.
        self.stage_alert(now_us);
        lap(telemetry, Stage::RearAlert);
        self.stage_control(now_us);
        lap(telemetry, Stage::Control);
        self.stage_rss();
        lap(telemetry, Stage::Rss);
        self.fill_outputs(ctx);
        self.publish(ctx, sink);
        lap(telemetry, Stage::Publish);
        if let Some(clock) = latency_clock {
            let published_us = clock.now_us();
            for &recv in &self.latch_out.latched_recv_us {
                telemetry.record_latency(published_us - recv);
            }
        }
        self.counts.ticks += 1;
    }
}

/// Object-safe encoding of the three output types.
trait Encode {
    fn encode_to(&self, out: &mut Vec<u8>);
}

impl<M: LcmMessage> Encode for M {
    fn encode_to(&self, out: &mut Vec<u8>) {
        self.encode_into(out);
    }
}
