//! Mock-clock tests of the whole tick pipeline with hand-built inputs and hand-built models.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use gvf_core::control::{RearAwareDecision, RearAwareOutput};
use gvf_core::features::{FRONT_SCHEMA, REAR_SCHEMA, SPEED_SCHEMA};
use gvf_core::{Cumulant, FeatureSchema, GAMMAS};
use gvf_train::card::{export_layers, CardInputs};
use gvf_train::net::LayerWeights;
use msg_types::{AccCommand, EgoState, GvfQuality, LcmMessage, PointCloud, RearAlert, SafetyState};

use crate::config::{Config, RearAlertRule};
use crate::input::{InputCounters, InputDecoder};
use crate::model::init_onnxruntime;
use crate::model::InferenceEngine;
use crate::output::Telemetry;
use crate::output::VecSink;
use crate::run::MockClock;
use crate::run::Schedule;
use crate::stages::{Models, Pipeline, TickContext, TickOutputs};

const START_US: i64 = 1_700_000_000_000_000;
const PERIOD_US: i64 = 50_000;
/// The hand-built world's messages are captured this long before the next tick…
const CAPTURE_BEFORE_US: i64 = 10_000;
/// …and received this long before it.
const RECEIVE_BEFORE_US: i64 = 5_000;

/// How a hand-built model computes its logit (same for every horizon).
#[derive(Clone, Copy)]
enum Logit {
    /// `k · raw[column]`, with the schema's scale undone.
    Column(&'static str, f32),
    /// Constant.
    Bias(f32),
    /// `+inf · raw[column]`: NaN when the column is 0, 1.0 otherwise.
    InfTimes(&'static str),
}

/// A hand-built model, written with the trainer's ONNX exporter (`gvf_train::card::export_layers`):
/// one Gemm + Sigmoid computing `logit`. The tests' front and rear logits are typically
/// `0.4 · (gap − box length)` in metres, so an object nearer than its safety box predicts unsafe.
fn write_model(
    dir: &Path,
    name: &str,
    cumulant: Cumulant,
    schema: &FeatureSchema,
    logit: Logit,
) -> PathBuf {
    let f = schema.len();
    let h = GAMMAS.len();
    let mut weight = vec![0.0f32; h * f];
    let mut bias = vec![0.0f32; h];
    for o in 0..h {
        match logit {
            Logit::Column(col, k) => {
                let i = schema.column(col).expect("column exists");
                weight[o * f + i] = k * schema.scale[i];
            }
            Logit::Bias(b) => bias[o] = b,
            Logit::InfTimes(col) => {
                let i = schema.column(col).expect("column exists");
                weight[o * f + i] = f32::INFINITY;
            }
        }
    }
    let layers = [LayerWeights {
        in_dim: f,
        out_dim: h,
        weight,
        bias,
    }];
    let inputs = CardInputs::hand_set(cumulant, "hand-built test model (stages tests)");
    export_layers(dir, name, &layers, &inputs).expect("model exports")
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "gvf-pipeline-{tag}-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Config with hand-built models in a temp dir.
fn config_with_models(tag: &str, front: Logit) -> Config {
    let dir = temp_dir(tag);
    let mut c = Config::default();
    c.models.front_card = write_model(&dir, "front", Cumulant::Front, &FRONT_SCHEMA, front);
    c.models.rear_card = write_model(
        &dir,
        "rear",
        Cumulant::Rear,
        &REAR_SCHEMA,
        Logit::Column("rear_gap_minus_box_m", 0.4),
    );
    c.models.speed_card = write_model(
        &dir,
        "speed",
        Cumulant::Speed,
        &SPEED_SCHEMA,
        Logit::Bias(0.0),
    );
    c.validate().unwrap();
    c
}

/// What the hand-built world sends before a tick.
#[derive(Clone, Copy)]
struct World {
    /// Range of a stopped-ish object ahead of the front radar, m.
    front_range_m: Option<f32>,
    /// Gap to a vehicle behind the rear radar, m.
    rear_gap_m: Option<f32>,
    /// Doppler of the rear vehicle's returns, m/s (negative: approaching).
    rear_radial_mps: f32,
    send_front: bool,
    send_rear: bool,
    send_ego: bool,
    speed_mps: f64,
    applied_target_mps: f64,
}

impl Default for World {
    fn default() -> Self {
        Self {
            front_range_m: None,
            rear_gap_m: None,
            rear_radial_mps: 0.0,
            send_front: true,
            send_rear: true,
            send_ego: true,
            speed_mps: 10.0,
            applied_target_mps: 10.0,
        }
    }
}

/// Ticks come from [`Schedule`] on a [`MockClock`]: time only moves when the test says so, nothing
/// sleeps.
struct Rig {
    pipeline: Pipeline,
    decoder: InputDecoder,
    clock: MockClock,
    schedule: Schedule,
    telemetry: Telemetry,
    sink: VecSink,
    config: Config,
}

impl Rig {
    fn new(config: Config) -> Self {
        let (env, _) = init_onnxruntime(None).expect("ONNX Runtime (run scripts/setup.sh)");
        let models = Models::load(&env, &config).expect("test models load");
        Self {
            pipeline: Pipeline::new(&config, models).unwrap(),
            decoder: InputDecoder::new(&config, Arc::new(InputCounters::default())),
            clock: MockClock::new(START_US - 1),
            schedule: Schedule::new(START_US, PERIOD_US, 0, 10_000),
            telemetry: Telemetry::new(),
            sink: VecSink::default(),
            config,
        }
    }

    fn cloud(id: &str, x: f32, radial_mps: f32) -> PointCloud {
        // Three returns of one object, 0.3 m apart, on the sensor axis.
        let xs = vec![x, x + 0.3, x + 0.6];
        PointCloud {
            utime: 0,
            sensor_id: id.into(),
            sensor_kind: PointCloud::KIND_RADAR,
            num_points: 3,
            x: xs,
            y: vec![0.0, 0.1, -0.1],
            z: vec![0.0; 3],
            intensity: vec![10.0; 3],
            radial_velocity: vec![radial_mps; 3],
        }
    }

    /// Send the world's messages (captured [`CAPTURE_BEFORE_US`], received
    /// [`RECEIVE_BEFORE_US`] before the next tick), then run the next tick and return its
    /// outputs.
    fn tick(&mut self, w: World) -> TickOutputs {
        let next = self.schedule.next_deadline_us();
        let (capture, recv) = (next - CAPTURE_BEFORE_US, next - RECEIVE_BEFORE_US);
        let ch_points = self.config.bus.sensor_points_channel.clone();
        let ch_ego = self.config.bus.ego_state_channel.clone();
        let mut send = |channel: &str, bytes: Vec<u8>| {
            if let Some(m) = self.decoder.decode(channel, &bytes, recv) {
                self.pipeline.push_input(m);
            }
        };
        if w.send_front {
            // No object: an empty cloud (the radar still reports).
            let mut c = w.front_range_m.map_or_else(
                || Self::cloud("radar_front", 0.0, 0.0),
                |r| Self::cloud("radar_front", r, 0.0),
            );
            if w.front_range_m.is_none() {
                c = PointCloud {
                    num_points: 0,
                    x: vec![],
                    y: vec![],
                    z: vec![],
                    intensity: vec![],
                    radial_velocity: vec![],
                    ..c
                };
            }
            c.utime = capture;
            send(&ch_points, c.encode());
        }
        if w.send_rear {
            let mut c = w.rear_gap_m.map_or_else(
                || Self::cloud("radar_rear", 0.0, 0.0),
                |g| Self::cloud("radar_rear", g, w.rear_radial_mps),
            );
            if w.rear_gap_m.is_none() {
                c = PointCloud {
                    num_points: 0,
                    x: vec![],
                    y: vec![],
                    z: vec![],
                    intensity: vec![],
                    radial_velocity: vec![],
                    ..c
                };
            }
            c.utime = capture;
            send(&ch_points, c.encode());
        }
        if w.send_ego {
            let e = EgoState {
                utime: capture,
                speed_mps: w.speed_mps,
                applied_target_speed_mps: w.applied_target_mps,
                ..Default::default()
            };
            send(&ch_ego, e.encode());
        }
        let start = self.schedule.wait(&self.clock);
        assert_eq!(start.scheduled_us, next);
        let ctx = TickContext {
            tick: start.tick,
            now_us: start.scheduled_us,
        };
        self.pipeline
            .tick(&ctx, &mut self.sink, None, &mut self.telemetry);
        self.pipeline.outputs().clone()
    }
}

fn fail_safe(o: &TickOutputs) -> bool {
    o.acc.mode == AccCommand::MODE_FAIL_SAFE
        && o.safety.status_flags & SafetyState::STATUS_FAIL_SAFE != 0
}

/// Healthy inputs until the start-up fail-safe is over (recovery_ticks = 4 by default).
fn warm_up(rig: &mut Rig, w: World) {
    for k in 0..3 {
        let o = rig.tick(w);
        assert!(fail_safe(&o), "tick {k}: start-up is fail-safe");
        assert_ne!(o.safety.status_flags & SafetyState::STATUS_RECOVERING, 0);
    }
    let o = rig.tick(w);
    assert!(
        !fail_safe(&o),
        "recovered after 4 healthy ticks: {:?}",
        o.acc
    );
}

#[test]
fn controller_decelerates_for_a_close_object_and_cruises_when_clear() {
    let mut rig = Rig::new(config_with_models(
        "ctl",
        Logit::Column("front_gap_minus_box_m", 0.4),
    ));
    warm_up(&mut rig, World::default());
    let o = rig.tick(World::default());
    assert_eq!(o.acc.mode, AccCommand::MODE_CRUISE);
    assert!(o.acc.front_prediction > 0.99, "{:?}", o.acc);
    // A stopped car 12 m ahead: the front box (4 + 10·3 = 34 m) is occupied.
    let close = World {
        front_range_m: Some(12.0),
        ..World::default()
    };
    // First sight: the box count sees it at once, the tracker confirms it on the next scan.
    let o = rig.tick(close);
    assert_eq!(o.safety.front_safe, 0);
    let before = o.acc.target_speed_mps;
    let o = rig.tick(close);
    assert_eq!(
        o.acc.mode,
        AccCommand::MODE_SAFETY_DECELERATE,
        "{:?}",
        o.acc
    );
    assert!(o.acc.front_prediction < 0.01);
    assert_eq!(o.safety.front_safe, 0);
    assert!(o.safety.front_points >= 3);
    assert!(
        (o.safety.front_range_m - 12.0).abs() < 0.5,
        "{:?}",
        o.safety
    );
    // a = a_prev − α_decel·dt·(1 − p) with α_decel = 8 m/s², dt = 50 ms.
    let dropped = before - o.acc.target_speed_mps;
    assert!((dropped - 0.4).abs() < 0.01, "dropped {dropped}");
    let mut last = o.acc.target_speed_mps;
    for _ in 0..5 {
        let o = rig.tick(close);
        assert!(o.acc.target_speed_mps < last);
        last = o.acc.target_speed_mps;
    }
    // The object leaves: once the front track stops coasting (≤ 0.5 s), back to cruise,
    // accelerating at α_accel·p.
    let cruise = (0..15)
        .map(|_| rig.tick(World::default()))
        .find(|o| o.acc.mode == AccCommand::MODE_CRUISE);
    let o = cruise.expect("back to cruise within 15 ticks");
    assert!(o.acc.target_speed_mps > 0.0 && o.acc.front_prediction > 0.8);
    let next = rig.tick(World::default());
    assert!(
        (next.acc.target_speed_mps
            - o.acc.target_speed_mps
            - 2.0 * 0.05 * f64::from(next.acc.front_prediction))
        .abs()
            < 1e-6
    );
    assert_eq!(o.safety.gammas, GAMMAS.to_vec());
    assert_eq!(o.safety.num_horizons, 3);
}

#[test]
fn the_gvf_action_input_is_the_applied_target_speed() {
    // logit = 0.1 · action_mps: the prediction tells which action the model was given.
    let mut rig = Rig::new(config_with_models(
        "action",
        Logit::Column("action_mps", 0.1),
    ));
    warm_up(&mut rig, World::default());
    // The vehicle's own controller applies 30 m/s while the daemon commands about 10 m/s
    // (passive monitoring): the model must see 30 m/s.
    let o = rig.tick(World {
        applied_target_mps: 30.0,
        ..World::default()
    });
    assert!(o.acc.target_speed_mps < 11.0, "{:?}", o.acc);
    let expected = 1.0 / (1.0 + (-3.0f32).exp());
    assert!(
        (o.safety.front_predictions[0] - expected).abs() < 1e-4,
        "{:?}",
        o.safety
    );
}

#[test]
fn rear_alert_raises_caution_then_danger_and_holds() {
    let mut rig = Rig::new(config_with_models("rear", Logit::Bias(5.0)));
    let far = World {
        rear_gap_m: Some(80.0),
        ..World::default()
    };
    warm_up(&mut rig, far);
    let o = rig.tick(far);
    assert_eq!(o.alert.level, RearAlert::LEVEL_NONE, "{:?}", o.alert);
    assert!(
        o.alert.rear_range_m > 79.0 && o.alert.rear_range_m < 81.0,
        "{:?}",
        o.alert
    );
    assert_eq!(o.safety.status_flags & SafetyState::STATUS_NO_REAR_TRACK, 0);
    // Close in at 5 m/s (the radar's doppler says so too): once gap − box < 0 the prediction
    // falls through caution to danger.
    let mut levels = Vec::new();
    let mut gap = 80.0;
    for _ in 0..300 {
        gap -= 0.25;
        let o = rig.tick(World {
            rear_gap_m: Some(gap),
            rear_radial_mps: -5.0,
            ..World::default()
        });
        levels.push(o.alert.level);
        if o.alert.level == RearAlert::LEVEL_DANGER {
            assert!(
                (o.alert.closing_speed_mps - 5.0).abs() < 1.0,
                "closing at 5 m/s: {:?}",
                o.alert
            );
            break;
        }
    }
    let first_caution = levels.iter().position(|&l| l == RearAlert::LEVEL_CAUTION);
    let first_danger = levels.iter().position(|&l| l == RearAlert::LEVEL_DANGER);
    assert!(
        matches!((first_caution, first_danger), (Some(c), Some(d)) if c < d),
        "{levels:?}"
    );
    // The rear vehicle drops back far at once and no longer closes. The tracker coasts the
    // closing track for a few ticks (danger stays while it does); on the first tick without a
    // closing car danger steps down to caution (the threat rule holds danger only while a car
    // closes), and the caution is held for min_hold (3 s = 60 ticks).
    let hold_ticks = (Config::default().rear_alert.min_hold_ms / 50.0).round() as usize;
    assert_eq!(hold_ticks, 60);
    let min_closing = Config::default().rear_alert.min_closing_mps;
    let far_again = World {
        rear_gap_m: Some(140.0),
        ..World::default()
    };
    let mut coasting = 0;
    loop {
        let o = rig.tick(far_again);
        if o.alert.closing_speed_mps <= min_closing {
            assert_eq!(o.alert.level, RearAlert::LEVEL_CAUTION, "{:?}", o.alert);
            break;
        }
        assert_eq!(o.alert.level, RearAlert::LEVEL_DANGER, "{:?}", o.alert);
        coasting += 1;
        assert!(coasting < 20, "the closing track is dropped within 1 s");
    }
    for k in 0..hold_ticks - 1 {
        let o = rig.tick(far_again);
        assert_eq!(
            o.alert.level,
            RearAlert::LEVEL_CAUTION,
            "tick {k} after: held: {:?}",
            o.alert
        );
    }
    let mut released = None;
    for k in 0..hold_ticks + 10 {
        if rig.tick(far_again).alert.level == RearAlert::LEVEL_NONE {
            released = Some(k);
            break;
        }
    }
    assert!(
        released.is_some_and(|k| k <= 1),
        "the alert is released once the hold time is over, not later: {released:?}"
    );
}

#[test]
fn rear_alert_is_quiet_for_a_car_standing_close_behind() {
    // Ego standing, a car standing 1 m behind: the rear box (d_min = 4 m) is occupied and the
    // rear prediction is below danger, but nothing can hit. The paper's prediction rule says
    // danger on every tick; the default threat rule says nothing.
    let standing = World {
        rear_gap_m: Some(1.0),
        speed_mps: 0.0,
        applied_target_mps: 0.0,
        ..World::default()
    };
    let danger_below = Config::default().rear_alert.danger_below;
    for rule in [RearAlertRule::Threat, RearAlertRule::Prediction] {
        let mut config = config_with_models("rear-standing", Logit::Bias(5.0));
        config.rear_alert.rule = rule;
        let mut rig = Rig::new(config);
        warm_up(&mut rig, standing);
        for k in 0..400 {
            let o = rig.tick(standing);
            assert!(
                o.alert.rear_prediction < danger_below,
                "the box is occupied: {:?}",
                o.alert
            );
            // The track appearing makes the prediction fall at start-up, which may raise a
            // caution for its hold (3 s); after that, and never danger, under the threat rule.
            let ok = match rule {
                RearAlertRule::Threat if k < 80 => o.alert.level < RearAlert::LEVEL_DANGER,
                RearAlertRule::Threat => o.alert.level == RearAlert::LEVEL_NONE,
                RearAlertRule::Prediction => k == 0 || o.alert.level == RearAlert::LEVEL_DANGER,
            };
            assert!(ok, "{rule:?}, tick {k}: {:?}", o.alert);
        }
    }
}

#[test]
fn stale_sensor_enters_fail_safe_within_two_ticks_and_recovers_with_hysteresis() {
    let mut rig = Rig::new(config_with_models("stale", Logit::Bias(5.0)));
    warm_up(&mut rig, World::default());
    let no_rear = World {
        send_rear: false,
        ..World::default()
    };
    // The last rear cloud was received 5 ms before the last tick; stale after 200 ms: the
    // fourth tick without it (age 205 ms) is fail-safe; none before.
    let mut entered = None;
    for k in 0..6 {
        let o = rig.tick(no_rear);
        if fail_safe(&o) {
            assert_ne!(o.safety.status_flags & SafetyState::STATUS_STALE_SENSOR, 0);
            assert_eq!(o.safety.status_flags & SafetyState::STATUS_NO_EGO_STATE, 0);
            entered = Some(k);
            break;
        }
    }
    assert_eq!(
        entered,
        Some(3),
        "entered on the first tick the data was older than 200 ms"
    );
    let a = rig.tick(no_rear).acc.target_speed_mps;
    let b = rig.tick(no_rear).acc.target_speed_mps;
    // Ramp-down at the configured 3 m/s².
    assert!((a - b - 0.15).abs() < 1e-6, "{a} -> {b}");
    // Data returns: RECOVERING for 3 ticks, out on the 4th.
    for k in 0..3 {
        let o = rig.tick(World::default());
        assert!(fail_safe(&o), "recovery tick {k}");
        assert_ne!(o.safety.status_flags & SafetyState::STATUS_RECOVERING, 0);
        assert_eq!(o.safety.status_flags & SafetyState::STATUS_STALE_SENSOR, 0);
    }
    let o = rig.tick(World::default());
    assert!(!fail_safe(&o));
    assert_eq!(
        o.safety.status_flags & (SafetyState::STATUS_RECOVERING | SafetyState::STATUS_FAIL_SAFE),
        0
    );
    assert_eq!(rig.pipeline.counts().fail_safe_entries, 1);
}

#[test]
fn missing_ego_state_enters_fail_safe() {
    let mut rig = Rig::new(config_with_models("ego", Logit::Bias(5.0)));
    warm_up(&mut rig, World::default());
    let no_ego = World {
        send_ego: false,
        ..World::default()
    };
    let entered = (0..6).find(|_| {
        let o = rig.tick(no_ego);
        fail_safe(&o) && o.safety.status_flags & SafetyState::STATUS_NO_EGO_STATE != 0
    });
    assert_eq!(entered, Some(3));
}

#[test]
fn non_finite_model_output_enters_fail_safe_on_the_same_tick_and_recovers() {
    // logit = +inf · ego speed: 1.0 while moving, NaN (0 · inf) at standstill. The native
    // engine refuses such a model at load (its all-zeros probe gives NaN), so this runs the
    // ONNX Runtime engine, which loads it and faults at run time.
    let mut config = config_with_models("nan", Logit::InfTimes("ego_speed_mps"));
    config.models.engine = InferenceEngine::Onnxruntime;
    let mut rig = Rig::new(config);
    warm_up(&mut rig, World::default());
    let stopped = World {
        speed_mps: 0.0,
        ..World::default()
    };
    let o = rig.tick(stopped);
    assert!(fail_safe(&o), "{:?}", o.acc);
    assert_ne!(o.safety.status_flags & SafetyState::STATUS_MODEL_FAULT, 0);
    // Published predictions stay finite (0 = most unsafe).
    assert!(o.safety.front_predictions.iter().all(|p| *p == 0.0));
    assert_eq!(o.acc.front_prediction, 0.0);
    for _ in 0..3 {
        assert!(fail_safe(&rig.tick(World::default())));
    }
    assert!(!fail_safe(&rig.tick(World::default())));
    assert_eq!(rig.pipeline.counts().model_faults, 1);
}

#[test]
fn same_inputs_give_byte_identical_outputs() {
    let run = || {
        let mut rig = Rig::new(config_with_models(
            "det",
            Logit::Column("front_gap_minus_box_m", 0.4),
        ));
        for k in 0..30 {
            rig.tick(World {
                front_range_m: Some(60.0 - k as f32),
                rear_gap_m: Some(20.0 + k as f32),
                ..World::default()
            });
        }
        rig.sink.messages
    };
    let a = run();
    let b = run();
    // Three outputs per tick, and gvf_quality_t on ticks 0 and 20.
    assert_eq!(a.len(), 92);
    assert_eq!(a.iter().filter(|m| m.channel == "GVF_QUALITY").count(), 2);
    assert_eq!(a, b);
}

#[test]
fn outputs_decode_with_the_tick_time_and_number() {
    let mut rig = Rig::new(config_with_models("dec", Logit::Bias(5.0)));
    rig.tick(World::default());
    rig.tick(World::default());
    let m = &rig.sink.messages;
    // Tick 0: the three outputs and the first gvf_quality_t; tick 1: the three outputs.
    assert_eq!(m.len(), 7);
    assert_eq!(m[3].channel, "GVF_QUALITY");
    let q = GvfQuality::decode(&m[3].data).unwrap();
    assert_eq!((q.utime, q.tick), (START_US, 0));
    let acc = AccCommand::decode(&m[4].data).unwrap();
    assert_eq!((acc.utime, acc.tick), (START_US + PERIOD_US, 1));
    assert_eq!(m[4].channel, "ACC_COMMAND");
    assert_eq!(m[5].channel, "SAFETY_STATE");
    assert_eq!(m[6].channel, "REAR_ALERT");
    let s = SafetyState::decode(&m[5].data).unwrap();
    assert_eq!(s.tick, 1);
    RearAlert::decode(&m[6].data).unwrap();
}

#[test]
fn acc_command_names_the_ego_state_it_answers() {
    let mut rig = Rig::new(config_with_models("egout", Logit::Bias(5.0)));
    let silent = World {
        send_ego: false,
        ..World::default()
    };
    // Before the vehicle has been heard from: 0.
    assert_eq!(rig.tick(silent).acc.ego_utime, 0);
    // Each tick answers the state captured 10 ms before it.
    for _ in 0..3 {
        let next = rig.schedule.next_deadline_us();
        assert_eq!(
            rig.tick(World::default()).acc.ego_utime,
            next - CAPTURE_BEFORE_US
        );
    }
    // A tick without a new state still names the latched one.
    let latched = rig.pipeline.outputs().acc.ego_utime;
    assert_eq!(rig.tick(silent).acc.ego_utime, latched);
}

#[test]
fn the_native_engine_refuses_a_model_that_gives_nan_on_a_probe() {
    let config = config_with_models("nanload", Logit::InfTimes("ego_speed_mps"));
    assert_eq!(config.models.engine, InferenceEngine::Native);
    let (env, _) = init_onnxruntime(None).expect("ONNX Runtime (run scripts/setup.sh)");
    let Err(err) = Models::load(&env, &config) else {
        panic!("the native engine loaded a model that gives NaN");
    };
    let err = err.to_string();
    assert!(err.contains("front.onnx") && err.contains("probe"), "{err}");
}

/// Give a hand-built card a held-out RMSE of `rmse` for every horizon (what `gvf-tools
/// eval-predictions` records), so the quality monitor has a reference.
fn set_card_rmse(card: &Path, rmse: f64) {
    let mut c: gvf_core::model_card::ModelCard =
        serde_json::from_str(&std::fs::read_to_string(card).unwrap()).unwrap();
    for g in GAMMAS {
        c.metrics.insert(format!("eval.all.gamma_{g}.rmse"), rmse);
    }
    std::fs::write(card, serde_json::to_string_pretty(&c).unwrap()).unwrap();
}

/// A front model that always says "safe" in a world whose front box is always occupied: the
/// quality monitor sets the flag as soon as enough returns are known, and the controller falls
/// back (or, with `quality.fallback = false`, only reports it).
fn run_against_a_wrong_model(fallback: bool) -> (Rig, Vec<TickOutputs>) {
    let mut config = config_with_models(&format!("qual{fallback}"), Logit::Bias(5.0));
    set_card_rmse(&config.models.front_card, 0.05);
    config.quality.fallback = fallback;
    let mut rig = Rig::new(config);
    // A car 8 m ahead, as fast as the ego (no Doppler): inside the 34 m front box.
    let close = World {
        front_range_m: Some(8.0),
        ..World::default()
    };
    let outs = (0..200).map(|_| rig.tick(close)).collect();
    (rig, outs)
}

#[test]
fn a_wrong_model_sets_the_unreliable_bit_and_the_fallback_commands() {
    let (rig, outs) = run_against_a_wrong_model(true);
    let unreliable =
        |o: &TickOutputs| o.safety.status_flags & SafetyState::STATUS_PREDICTIONS_UNRELIABLE != 0;
    // gamma 0.95: the first return is known at tick 90 (n = 90), the 100th counted one at 189.
    let first = outs.iter().position(unreliable).expect("the bit was set");
    assert_eq!(first, 189);
    assert!(outs[first..].iter().all(unreliable), "it stays set");
    let o = &outs[first];
    assert_eq!(o.acc.mode, AccCommand::MODE_FALLBACK);
    // The RSS distance to a car 8 m ahead at 10 m/s allows about 2.7 m/s (5 m margin): the
    // command ramps down at 6 m/s² from the rule controller's 10 m/s.
    let before = outs[first - 1].acc.target_speed_mps;
    assert!(
        (before - o.acc.target_speed_mps - 0.3).abs() < 1e-6,
        "{before} -> {:?}",
        o.acc
    );
    assert!(outs[first - 1].acc.mode != AccCommand::MODE_FALLBACK);
    // The last gvf_quality_t (tick 180, before the flag): 18 rows (3 models × 3 gammas × 2
    // windows); the front rows carry the card's RMSE and the threshold, `factor_front` (12) ×
    // 0.05.
    let q = GvfQuality::decode(
        &rig.sink
            .messages
            .iter()
            .rev()
            .find(|m| m.channel == "GVF_QUALITY")
            .unwrap()
            .data,
    )
    .unwrap();
    assert_eq!((q.tick, q.num_rows, q.unreliable), (180, 18, 0));
    assert_eq!(q.fallback_enabled, 1);
    assert_eq!(q.cumulant[0], GvfQuality::CUMULANT_FRONT);
    assert_eq!(
        (q.gamma[0], q.window_s[0], q.window_s[1]),
        (0.95, 10.0, 60.0)
    );
    assert_eq!(q.return_ticks[0], 90);
    assert_eq!((q.matured_ticks[0], q.counted_ticks[0]), (91, 91));
    assert!(q.rmse[0] > 0.9, "{q:?}");
    assert!((q.card_rmse[0] - 0.05).abs() < 1e-6 && (q.threshold_rmse[0] - 0.6).abs() < 1e-6);
    assert_eq!(
        q.over_threshold[0], 0,
        "91 counted ticks are not enough yet"
    );
    // The other models' cards have no held-out RMSE: shown, not judged.
    assert!(q.card_rmse[6].is_nan() && q.threshold_rmse[6].is_nan());
    assert_eq!(q.cumulant[12], GvfQuality::CUMULANT_SPEED);
}

/// Write closed-loop reference figures (what `gvf-tools quality --calibrate` records) for the
/// 10 s window into a card, leaving out `skip`.
fn set_closed_loop(card: &Path, value: f64, skip: Option<&str>) {
    let mut c: gvf_core::model_card::ModelCard =
        serde_json::from_str(&std::fs::read_to_string(card).unwrap()).unwrap();
    for g in GAMMAS {
        for stat in gvf_core::quality::STATISTICS {
            let key = gvf_core::quality::closed_loop_key(g, 10.0, stat);
            if Some(key.as_str()) != skip {
                c.metrics.insert(key, value);
            }
        }
    }
    std::fs::write(card, serde_json::to_string_pretty(&c).unwrap()).unwrap();
}

#[test]
fn a_closed_loop_reference_replaces_the_card_rmse_for_its_window() {
    let mut config = config_with_models("qualcl", Logit::Bias(5.0));
    set_card_rmse(&config.models.front_card, 0.05);
    set_closed_loop(&config.models.front_card, 0.2, None);
    config.quality.closed_loop_factor = 2.0;
    let mut rig = Rig::new(config);
    let close = World {
        front_range_m: Some(8.0),
        ..World::default()
    };
    let outs: Vec<TickOutputs> = (0..200).map(|_| rig.tick(close)).collect();
    let q = GvfQuality::decode(
        &rig.sink
            .messages
            .iter()
            .rev()
            .find(|m| m.channel == "GVF_QUALITY")
            .unwrap()
            .data,
    )
    .unwrap();
    // Row 0 (front, γ = 0.95, 10 s): 2 × the closed-loop figures; row 1 (60 s): no
    // closed-loop figure, so 12 × the card's RMSE and only the RMSE.
    assert!((q.threshold_rmse[0] - 0.4).abs() < 1e-6, "{q:?}");
    assert!((q.threshold_abs_bias[0] - 0.4).abs() < 1e-6);
    assert!((q.threshold_mean_abs_td_error[0] - 0.4).abs() < 1e-6);
    assert!((q.threshold_rmse[1] - 0.6).abs() < 1e-6);
    assert!(q.threshold_abs_bias[1].is_nan() && q.threshold_mean_abs_td_error[1].is_nan());
    // The wrong model is still caught.
    assert!(
        outs.last().unwrap().safety.status_flags & SafetyState::STATUS_PREDICTIONS_UNRELIABLE != 0
    );

    // An incomplete or non-positive reference is refused at start-up, naming card and key.
    for (value, skip) in [
        (
            0.2,
            Some("quality.closed_loop.gamma_0.975.window_10s.abs_bias"),
        ),
        (0.0, None),
    ] {
        let config = config_with_models("qualclbad", Logit::Bias(5.0));
        set_closed_loop(&config.models.front_card, value, skip);
        let (env, _) = init_onnxruntime(None).expect("ONNX Runtime (run scripts/setup.sh)");
        let models = Models::load(&env, &config).expect("test models load");
        let Err(err) = Pipeline::new(&config, models) else {
            panic!("an invalid closed-loop reference was accepted");
        };
        let text = err.to_string();
        assert_eq!(err.field, "models.front_card");
        assert!(
            text.contains("front.card.json") && text.contains("quality.closed_loop.gamma_0."),
            "{text}"
        );
    }
}

#[test]
fn without_the_fallback_the_bit_is_only_reported() {
    let (_, outs) = run_against_a_wrong_model(false);
    let o = outs.last().unwrap();
    assert_ne!(
        o.safety.status_flags & SafetyState::STATUS_PREDICTIONS_UNRELIABLE,
        0
    );
    assert!(outs.iter().all(|o| o.acc.mode != AccCommand::MODE_FALLBACK));
}

#[test]
fn the_core_status_bits_and_modes_are_the_contracts() {
    use gvf_core::control::status;
    for (core, wire) in [
        (status::STALE_SENSOR, SafetyState::STATUS_STALE_SENSOR),
        (status::NO_EGO_STATE, SafetyState::STATUS_NO_EGO_STATE),
        (status::MODEL_FAULT, SafetyState::STATUS_MODEL_FAULT),
        (status::FAIL_SAFE, SafetyState::STATUS_FAIL_SAFE),
        (status::BAD_POINTS, SafetyState::STATUS_BAD_POINTS),
        (status::NO_REAR_TRACK, SafetyState::STATUS_NO_REAR_TRACK),
        (status::RECOVERING, SafetyState::STATUS_RECOVERING),
        (
            status::PREDICTIONS_UNRELIABLE,
            SafetyState::STATUS_PREDICTIONS_UNRELIABLE,
        ),
    ] {
        assert_eq!(core, wire);
    }
    assert_eq!(AccCommand::MODE_REAR_AWARE, 5);
}

/// A rear car closing from 80 m at 5 m/s (its radar doppler says so too), a lead 150 m ahead at
/// the ego's speed (the front box clear), an ego that reaches each command by the next tick; the outputs of each tick after the warm-up
/// and what the rear-aware mode did on it.
fn run_rear_approach(
    config: Config,
    ticks: usize,
) -> (Rig, Vec<TickOutputs>, Vec<RearAwareOutput>) {
    let mut rig = Rig::new(config);
    let far = World {
        rear_gap_m: Some(80.0),
        front_range_m: Some(150.0),
        ..World::default()
    };
    warm_up(&mut rig, far);
    let mut gap = 80.0;
    let (mut outs, mut decisions) = (Vec::new(), Vec::new());
    let mut speed_mps = 10.0;
    for _ in 0..ticks {
        gap = (gap - 0.25f32).max(3.0);
        let o = rig.tick(World {
            rear_gap_m: Some(gap),
            rear_radial_mps: -5.0,
            front_range_m: Some(150.0),
            speed_mps,
            applied_target_mps: speed_mps,
            ..World::default()
        });
        speed_mps = o.acc.target_speed_mps;
        outs.push(o);
        decisions.push(*rig.pipeline.rear_aware_output());
    }
    (rig, outs, decisions)
}

fn rear_aware_config(tag: &str, front: Logit) -> Config {
    let mut c = config_with_models(tag, front);
    c.rear_aware.enabled = true;
    c.validate().unwrap();
    c
}

#[test]
fn the_rear_aware_mode_brakes_less_when_a_car_closes_from_behind() {
    let front = Logit::Column("front_gap_minus_box_m", 0.4);
    let (_, off, idle) = run_rear_approach(config_with_models("ra-off", front), 250);
    assert!(idle.iter().all(|d| d.decision == RearAwareDecision::Idle));
    let (_, on, mode) = run_rear_approach(rear_aware_config("ra-on", front), 250);
    let first = on
        .iter()
        .position(|o| o.acc.mode == AccCommand::MODE_REAR_AWARE)
        .expect("the mode acts once the alert is at danger");
    // Before: the same bytes as without the mode (no rear danger: the rule's command).
    assert_eq!(on[..first].len(), off[..first].len());
    for (a, b) in on[..first].iter().zip(&off[..first]) {
        assert_eq!(a.acc, b.acc);
    }
    let o = &on[first];
    assert_eq!(o.alert.level, RearAlert::LEVEL_DANGER, "{:?}", o.alert);
    // Every candidate's rear prediction is the same (the hand-built rear model ignores the
    // action) and every front one is safe: the fastest candidate, the ego speed (the previous
    // command) plus the span, at most the set speed.
    let c = Config::default();
    let want =
        (on[first - 1].acc.target_speed_mps + c.rear_aware.span_mps).min(c.controller.v_target_mps);
    assert!(
        (o.acc.target_speed_mps - want).abs() < 1e-4,
        "{:?} vs {want}",
        o.acc
    );
    assert!(o.acc.target_speed_mps > off[first].acc.target_speed_mps);
    assert_eq!(mode[first].decision, RearAwareDecision::Chose);
    assert_eq!(mode[first].candidates_evaluated, 21);
    // No tick evaluated more than the 21 candidates (42 predictions).
    assert!(mode.iter().all(|m| m.candidates_evaluated <= 21));
}

#[test]
fn front_safety_always_wins_over_the_rear() {
    // A front model that predicts unsafe for every candidate: the rule decelerates and the mode,
    // although the alert is at danger, never takes a faster candidate.
    let front = Logit::Bias(-5.0);
    let (_, off, _) = run_rear_approach(config_with_models("raw-off", front), 320);
    let (_, on, mode) = run_rear_approach(rear_aware_config("raw-on", front), 320);
    let decisions: Vec<RearAwareDecision> = mode.iter().map(|m| m.decision).collect();
    assert!(on.iter().any(|o| o.alert.level == RearAlert::LEVEL_DANGER));
    assert!(on
        .iter()
        .all(|o| o.acc.mode == AccCommand::MODE_SAFETY_DECELERATE));
    // Evaluated while the alert was at danger, and the rule's command kept every time.
    assert!(decisions.contains(&RearAwareDecision::KeptRule));
    assert!(!decisions.contains(&RearAwareDecision::Chose));
    for (a, b) in on.iter().zip(&off) {
        assert_eq!(a.acc, b.acc);
        assert_eq!(a.safety, b.safety);
        assert_eq!(a.alert, b.alert);
    }
}

#[test]
fn the_rear_aware_mode_is_deterministic() {
    let front = Logit::Column("front_gap_minus_box_m", 0.4);
    let (a, _, _) = run_rear_approach(rear_aware_config("rad-a", front), 200);
    let (b, _, _) = run_rear_approach(rear_aware_config("rad-b", front), 200);
    assert!(a.sink.messages.iter().any(|m| m.channel == "ACC_COMMAND"
        && AccCommand::decode(&m.data).unwrap().mode == AccCommand::MODE_REAR_AWARE));
    assert_eq!(a.sink.messages, b.sink.messages);
}
