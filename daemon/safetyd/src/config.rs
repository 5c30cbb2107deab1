//! The daemon's configuration: TOML via serde (`deny_unknown_fields` everywhere), built-in
//! defaults (the paper's parameters, the simulator's front and rear radar, the shipped models),
//! and validation. Errors name the file, the line and the field.

use std::path::{Path, PathBuf};

use gvf_core::control::{RearAlertParams, RuleControllerParams, SupervisorParams};
use gvf_core::geometry::{Extrinsics, VehicleGeometry};
use gvf_core::rss::RssParams;
use gvf_core::{PerceptionParams, SensorKind, GAMMAS};
use serde::{Deserialize, Serialize};

use crate::config_error::{locate_key, ConfigError};
use crate::model::InferenceEngine;

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Tick rate, schedule and input hand-over.
    pub tick: TickConfig,
    /// LCM bus URL policy and channel names.
    pub bus: BusConfig,
    /// Configured sensors: only clouds from these ids are used.
    pub sensors: Vec<SensorConfig>,
    /// gvf_core perception: vehicle geometry, safety zones (τ, d_min, β_f), corridor, trackers.
    pub perception: PerceptionParams,
    /// RSS distances reported beside the predictions.
    pub rss: RssParams,
    /// The GVF models and the ONNX Runtime library.
    pub models: ModelsConfig,
    /// Rule-based target-speed controller (Alg. 3).
    pub controller: ControllerConfig,
    /// Rear-collision alert.
    pub rear_alert: RearAlertConfig,
    /// Fail-safe supervisor.
    pub fail_safe: FailSafeConfig,
    /// Histograms and `monitor_stats_t`.
    pub telemetry: TelemetryConfig,
}

/// `[tick]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TickConfig {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// A tick starting later than this after its deadline is a deadline miss, ms.
    pub late_threshold_ms: f64,
    /// Capacity of each input stream's receive → tick queue (one per sensor and one for the ego
    /// state), messages; when full the stream's oldest is dropped.
    pub input_queue_capacity: usize,
    /// Cloud points the receive → tick queue may hold (bounds memory); beyond, the oldest go.
    pub input_queue_max_points: usize,
    /// Messages whose utime is further ahead of the tick clock than this are dropped, ms.
    pub future_tolerance_ms: f64,
    /// Clouds with more points than this are dropped (counted as inconsistent).
    pub max_points_per_cloud: usize,
    /// Replay: when the log is silent for longer than this, stop ticking and resume at the
    /// next event (bounds the output of a log with a bogus far-future stamp), s.
    pub replay_max_gap_s: f64,
    /// Live: this long before each deadline, when the loop is idle that long, run the models
    /// once on the last features with the results thrown away, so the tick starts with warm
    /// caches (ms; 0 = off). Outputs do not change. Equal to `spin_lead_ms` by default, so
    /// the busy-wait follows the warm-up at once and the thread does not sleep (and lose its
    /// caches) between the two, unless the spin is capped at a quarter period (1 kHz).
    pub warm_up_lead_ms: f64,
    /// Live: the last stretch before each deadline the tick thread busy-waits instead of
    /// sleeping, so the tick starts without a scheduler wake-up (ms; 0 = off; at most 10, and
    /// never more than a quarter of the tick period). Costs that much CPU per tick; outputs do
    /// not change.
    pub spin_lead_ms: f64,
}

/// `[bus]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// LCM URL used when `LCM_DEFAULT_URL` is not set.
    pub default_url: String,
    /// Allow a udpm:// URL whose ttl is not 0 (multicast leaving the host).
    pub allow_nonzero_ttl: bool,
    /// Input messages (all input channels together) liblcm may hold for the receive thread while
    /// that thread is not scheduled (liblcm's default is 30; when the queue is full liblcm drops
    /// the newest message, counted only by the bus witness as undelivered). Memory held is at
    /// most this many raw input messages (+1: liblcm keeps limit + 1).
    pub lcm_queue_messages: usize,
    /// Input: `point_cloud_t`.
    pub sensor_points_channel: String,
    /// Input: `ego_state_t`.
    pub ego_state_channel: String,
    /// Output: `acc_command_t`.
    pub acc_command_channel: String,
    /// Output: `safety_state_t`.
    pub safety_state_channel: String,
    /// Output: `rear_alert_t`.
    pub rear_alert_channel: String,
    /// Output: `monitor_stats_t`.
    pub monitor_stats_channel: String,
}

/// `[[sensors]]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// `point_cloud_t.sensor_id`.
    pub id: String,
    /// `lidar` or `radar`.
    pub kind: SensorKind,
    /// Mounting pose, vehicle_from_sensor.
    pub extrinsics: Extrinsics,
}

/// `[models]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelsConfig {
    /// Front-safety model card (the card names its ONNX file).
    pub front_card: PathBuf,
    /// Rear-safety model card.
    pub rear_card: PathBuf,
    /// Speed model card; empty = not used (speed_prediction_mps reported as -1).
    pub speed_card: PathBuf,
    /// ONNX Runtime shared library; empty = `ORT_DYLIB_PATH`, then `.venv`, then the system.
    pub onnxruntime_library: PathBuf,
    /// What runs the networks each tick: `native` (the default: the file's weights in plain
    /// Rust, checked against its ONNX Runtime session at start-up; no heap allocation per
    /// tick), or `onnxruntime` (a session per model).
    pub engine: InferenceEngine,
}

/// `[controller]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Decelerate below this front prediction.
    pub beta1: f32,
    /// Accelerate above this front prediction (β1 ≤ β2).
    pub beta2: f32,
    /// Command ramp-down rate at p = 0, m/s².
    pub alpha_decel_mps2: f64,
    /// Command ramp-up rate at p = 1, m/s².
    pub alpha_accel_mps2: f64,
    /// Set speed (upper clamp), m/s.
    pub v_target_mps: f64,
    /// Derivative gain on the prediction, s (0 = off).
    pub derivative_gain_s: f64,
    /// Which prediction horizon the controller uses (one of the model gammas).
    pub gamma: f32,
}

/// `[rear_alert]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RearAlertConfig {
    /// Caution below this rear prediction.
    pub caution_below: f32,
    /// Danger below this rear prediction.
    pub danger_below: f32,
    /// Margin above a threshold to lower the level.
    pub hysteresis: f32,
    /// Minimum hold time of a raised level, ms. 3 s keeps a caution up while a rear car that
    /// stopped close behind stands and then starts again (its zone shrinks to d_min and grows
    /// back); with 1 s the alert dropped in between and rose again too late for the re-entry.
    pub min_hold_ms: f64,
    /// A level is raised only after the prediction asked for it on consecutive ticks spanning
    /// this long, ms (0 = at once; 50 = two ticks at 20 Hz).
    pub raise_after_ms: f64,
    /// Which prediction horizon the alert uses.
    pub gamma: f32,
}

/// `[fail_safe]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailSafeConfig {
    /// A configured sensor with no data for longer than this is stale, ms.
    pub sensor_stale_ms: f64,
    /// No ego state for longer than this is a fault, ms.
    pub ego_stale_ms: f64,
    /// Consecutive healthy ticks needed to leave fail-safe.
    pub recovery_ticks: u32,
    /// Command ramp-down rate in fail-safe, m/s².
    pub decel_mps2: f64,
}

/// `[telemetry]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// Period of `monitor_stats_t`, s.
    pub stats_period_s: f64,
    /// Where `.hgrm` files are written at shutdown; empty = not written.
    pub histogram_dir: PathBuf,
    /// Print the percentile table at shutdown.
    pub print_table: bool,
}

/// The simulator's default ego car (`gvf_sim` PASSENGER_CAR: 4.8 m long, rear overhang 0.95 m).
pub const DEFAULT_GEOMETRY: VehicleGeometry = VehicleGeometry {
    length_m: 4.8,
    width_m: 1.85,
    height_m: 1.5,
    front_bumper_x_m: 3.85,
    rear_bumper_x_m: -0.95,
};

/// Radar mounting height of the simulator's default rig.
const RADAR_HEIGHT_M: f32 = 0.5;

impl Default for TickConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            late_threshold_ms: 10.0,
            input_queue_capacity: 64,
            input_queue_max_points: 1_048_576,
            future_tolerance_ms: 500.0,
            max_points_per_cloud: 262_144,
            replay_max_gap_s: 5.0,
            warm_up_lead_ms: 0.5,
            spin_lead_ms: 0.5,
        }
    }
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            default_url: "udpm://239.255.76.67:7667?ttl=0".into(),
            allow_nonzero_ttl: false,
            lcm_queue_messages: 256,
            sensor_points_channel: msg_types::channels::SENSOR_POINTS.into(),
            ego_state_channel: msg_types::channels::EGO_STATE.into(),
            acc_command_channel: msg_types::channels::ACC_COMMAND.into(),
            safety_state_channel: msg_types::channels::SAFETY_STATE.into(),
            rear_alert_channel: msg_types::channels::REAR_ALERT.into(),
            monitor_stats_channel: msg_types::channels::SAFETY_MONITOR_STATS.into(),
        }
    }
}

impl Default for ModelsConfig {
    fn default() -> Self {
        Self {
            front_card: "models/front_safety.card.json".into(),
            rear_card: "models/rear_safety.card.json".into(),
            speed_card: "models/speed.card.json".into(),
            onnxruntime_library: PathBuf::new(),
            engine: InferenceEngine::default(),
        }
    }
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            beta1: 0.5,
            beta2: 0.8,
            alpha_decel_mps2: 8.0,
            alpha_accel_mps2: 2.0,
            // The paper's target speed, 100 km/h.
            v_target_mps: 100.0 / 3.6,
            derivative_gain_s: 0.0,
            gamma: GAMMAS[GAMMAS.len() - 1],
        }
    }
}

impl Default for RearAlertConfig {
    fn default() -> Self {
        Self {
            caution_below: 0.6,
            danger_below: 0.3,
            hysteresis: 0.1,
            min_hold_ms: 3000.0,
            raise_after_ms: 50.0,
            gamma: GAMMAS[GAMMAS.len() - 1],
        }
    }
}

impl Default for FailSafeConfig {
    fn default() -> Self {
        Self {
            sensor_stale_ms: 200.0,
            ego_stale_ms: 200.0,
            recovery_ticks: 4,
            decel_mps2: 3.0,
        }
    }
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            stats_period_s: 1.0,
            histogram_dir: PathBuf::new(),
            print_table: true,
        }
    }
}

/// The front and rear radar of `gvf_sim::sensors::default_rig()`.
pub fn default_sensors() -> Vec<SensorConfig> {
    let radar = |id: &str, x_m: f32, yaw_rad: f32| SensorConfig {
        id: id.into(),
        kind: SensorKind::Radar,
        extrinsics: Extrinsics {
            x_m,
            z_m: RADAR_HEIGHT_M,
            yaw_rad,
            ..Default::default()
        },
    };
    vec![
        radar("radar_front", DEFAULT_GEOMETRY.front_bumper_x_m, 0.0),
        radar(
            "radar_rear",
            DEFAULT_GEOMETRY.rear_bumper_x_m,
            std::f32::consts::PI,
        ),
    ]
}

impl Default for Config {
    fn default() -> Self {
        let perception = PerceptionParams {
            geometry: DEFAULT_GEOMETRY,
            ..PerceptionParams::default()
        };
        Self {
            tick: TickConfig::default(),
            bus: BusConfig::default(),
            sensors: default_sensors(),
            perception,
            rss: RssParams::default(),
            models: ModelsConfig::default(),
            controller: ControllerConfig::default(),
            rear_alert: RearAlertConfig::default(),
            fail_safe: FailSafeConfig::default(),
            telemetry: TelemetryConfig::default(),
        }
    }
}

/// Where relative paths of a config resolve.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BaseDir {
    /// The directory of the config file.
    ConfigFile(PathBuf),
    /// The built-in defaults: the project root (found from the executable or the current dir).
    Project(PathBuf),
}

/// A loaded, validated configuration with its relative paths resolved.
#[derive(Debug, Clone)]
pub struct LoadedConfig {
    /// The configuration (paths absolute or as resolved).
    pub config: Config,
    /// The file it came from (`None` = built-in defaults).
    pub source: Option<PathBuf>,
}

impl Config {
    /// The full configuration as TOML (what `print-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("the config types serialise to TOML")
    }

    /// Tick period, µs.
    pub fn period_us(&self) -> i64 {
        (1e6 / self.tick.rate_hz).round() as i64
    }

    /// Nominal tick interval, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.tick.rate_hz
    }

    /// The busy-wait before each deadline actually used, µs: `tick.spin_lead_ms`, at most a
    /// quarter of the tick period.
    pub fn spin_lead_us(&self) -> i64 {
        ((self.tick.spin_lead_ms * 1e3).round() as i64).min(self.period_us() / 4)
    }

    /// Index of `gamma` in the models' horizons.
    pub fn horizon_index(gamma: f32) -> Option<usize> {
        GAMMAS.iter().position(|g| (g - gamma).abs() < 1e-6)
    }

    /// The controller's parameters.
    pub fn controller_params(&self) -> RuleControllerParams {
        let c = &self.controller;
        RuleControllerParams {
            beta1: c.beta1,
            beta2: c.beta2,
            alpha_decel_mps2: c.alpha_decel_mps2,
            alpha_accel_mps2: c.alpha_accel_mps2,
            v_target_mps: c.v_target_mps,
            derivative_gain_s: c.derivative_gain_s,
            nominal_dt_s: self.period_s(),
        }
    }

    /// The rear alert's parameters.
    pub fn rear_alert_params(&self) -> RearAlertParams {
        let a = &self.rear_alert;
        RearAlertParams {
            caution_below: a.caution_below,
            danger_below: a.danger_below,
            hysteresis: a.hysteresis,
            min_hold_us: (a.min_hold_ms * 1e3).round() as i64,
            raise_after_us: (a.raise_after_ms * 1e3).round() as i64,
        }
    }

    /// The supervisor's parameters.
    pub fn supervisor_params(&self) -> SupervisorParams {
        let f = &self.fail_safe;
        SupervisorParams {
            sensor_stale_us: (f.sensor_stale_ms * 1e3).round() as i64,
            ego_stale_us: (f.ego_stale_ms * 1e3).round() as i64,
            recovery_ticks: f.recovery_ticks,
            decel_mps2: f.decel_mps2,
            nominal_dt_s: self.period_s(),
        }
    }

    /// Parse TOML text (no validation, no path resolution). `file` names the source in errors.
    /// Keys not given keep the built-in defaults, also inside a partly given table (e.g. a
    /// `[perception.zones]` table keeps the default vehicle geometry).
    pub fn from_toml(text: &str, file: &Path) -> Result<Self, ConfigError> {
        // Pass 1 on the text itself: unknown keys and wrong types, with line numbers.
        let _: Config = toml::from_str(text).map_err(|e| ConfigError::parse(file, text, &e))?;
        // Pass 2: the given keys merged over the full default document.
        let user: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::parse(file, text, &e))?;
        let mut merged = toml::Table::try_from(Config::default())
            .expect("the default config serialises to a TOML table");
        merge_tables(&mut merged, user);
        toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::parse(file, text, &e))
    }

    /// Semantic checks; errors name the field (`section.key`).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |field: &str, reason: String| Err((field.to_string(), reason));
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(self.tick.rate_hz) && self.tick.rate_hz <= 1000.0) {
            return bad(
                "tick.rate_hz",
                format!("{} must be in (0, 1000]", self.tick.rate_hz),
            );
        }
        if !(self.tick.late_threshold_ms.is_finite() && self.tick.late_threshold_ms >= 0.0) {
            return bad("tick.late_threshold_ms", "must be >= 0".into());
        }
        if !(1..=10_000).contains(&self.bus.lcm_queue_messages) {
            return bad("bus.lcm_queue_messages", "must be in 1..=10000".into());
        }
        if !(1..=100_000).contains(&self.tick.input_queue_capacity) {
            return bad("tick.input_queue_capacity", "must be in 1..=100000".into());
        }
        if self.tick.input_queue_max_points < self.tick.max_points_per_cloud {
            return bad(
                "tick.input_queue_max_points",
                "must be >= tick.max_points_per_cloud".into(),
            );
        }
        if !(self.tick.warm_up_lead_ms.is_finite()
            && (0.0..=1000.0).contains(&self.tick.warm_up_lead_ms))
        {
            return bad("tick.warm_up_lead_ms", "must be in [0, 1000]".into());
        }
        if !(self.tick.spin_lead_ms.is_finite() && (0.0..=10.0).contains(&self.tick.spin_lead_ms)) {
            return bad("tick.spin_lead_ms", "must be in [0, 10]".into());
        }
        if !positive(self.tick.replay_max_gap_s) {
            return bad("tick.replay_max_gap_s", "must be > 0".into());
        }
        if !positive(self.tick.future_tolerance_ms) {
            return bad("tick.future_tolerance_ms", "must be > 0".into());
        }
        if !(1..=16_777_216).contains(&self.tick.max_points_per_cloud) {
            return bad(
                "tick.max_points_per_cloud",
                "must be in 1..=16777216".into(),
            );
        }
        let channels = [
            ("bus.sensor_points_channel", &self.bus.sensor_points_channel),
            ("bus.ego_state_channel", &self.bus.ego_state_channel),
            ("bus.acc_command_channel", &self.bus.acc_command_channel),
            ("bus.safety_state_channel", &self.bus.safety_state_channel),
            ("bus.rear_alert_channel", &self.bus.rear_alert_channel),
            ("bus.monitor_stats_channel", &self.bus.monitor_stats_channel),
        ];
        for (i, (field, ch)) in channels.iter().enumerate() {
            if ch.is_empty() || ch.len() > 63 || !ch.bytes().all(channel_name_byte) {
                return bad(
                    field,
                    format!(
                        "{ch:?} is not a valid LCM channel name (1..=63 of A-Z a-z 0-9 _ - / :; \
                         channels are subscribed as regular expressions, so . * + ? [ ] ( ) \
                         {{ }} ^ $ | \\ are refused)"
                    ),
                );
            }
            if channels[..i].iter().any(|(_, other)| other == ch) {
                return bad(field, format!("channel {ch:?} is used twice"));
            }
        }
        if self.sensors.is_empty() {
            return bad("sensors", "at least one sensor must be configured".into());
        }
        for (i, s) in self.sensors.iter().enumerate() {
            if s.id.is_empty() || s.id.len() > MAX_SENSOR_ID_BYTES {
                return bad(
                    "sensors.id",
                    format!("sensor {i}: id must be 1..={MAX_SENSOR_ID_BYTES} bytes"),
                );
            }
            if self.sensors[..i].iter().any(|o| o.id == s.id) {
                return bad("sensors.id", format!("sensor id {:?} is used twice", s.id));
            }
            let e = &s.extrinsics;
            let all = [e.x_m, e.y_m, e.z_m, e.roll_rad, e.pitch_rad, e.yaw_rad];
            if !all.iter().all(|v| v.is_finite()) {
                return bad(
                    "sensors.extrinsics",
                    format!("sensor {:?}: non-finite", s.id),
                );
            }
        }
        let z = &self.perception.zones;
        if !(z.tau_s.is_finite() && z.tau_s > 0.0) {
            return bad("perception.zones.tau_s", format!("{} must be > 0", z.tau_s));
        }
        if !(z.d_min_m.is_finite() && z.d_min_m >= 0.0) {
            return bad(
                "perception.zones.d_min_m",
                format!("{} must be >= 0", z.d_min_m),
            );
        }
        let g = &self.perception.geometry;
        if !(g.front_bumper_x_m > g.rear_bumper_x_m && g.width_m > 0.0 && g.length_m > 0.0) {
            return bad(
                "perception.geometry",
                "front_bumper_x_m must exceed rear_bumper_x_m; sizes > 0".into(),
            );
        }
        if self.models.front_card.as_os_str().is_empty() {
            return bad("models.front_card", "must name a model card".into());
        }
        if self.models.rear_card.as_os_str().is_empty() {
            return bad("models.rear_card", "must name a model card".into());
        }
        self.controller_params()
            .validate()
            .or_else(|e| bad(&format!("controller.{}", e.field), e.reason))?;
        if Self::horizon_index(self.controller.gamma).is_none() {
            return bad("controller.gamma", format!("must be one of {GAMMAS:?}"));
        }
        for (field, v) in [
            ("rear_alert.min_hold_ms", self.rear_alert.min_hold_ms),
            ("rear_alert.raise_after_ms", self.rear_alert.raise_after_ms),
        ] {
            if !v.is_finite() {
                return bad(field, format!("{v} must be finite"));
            }
        }
        self.rear_alert_params()
            .validate()
            .or_else(|e| bad(&format!("rear_alert.{}", e.field), e.reason))?;
        if Self::horizon_index(self.rear_alert.gamma).is_none() {
            return bad("rear_alert.gamma", format!("must be one of {GAMMAS:?}"));
        }
        if !positive(self.fail_safe.sensor_stale_ms) {
            return bad("fail_safe.sensor_stale_ms", "must be > 0".into());
        }
        if !positive(self.fail_safe.ego_stale_ms) {
            return bad("fail_safe.ego_stale_ms", "must be > 0".into());
        }
        if !positive(self.fail_safe.decel_mps2) {
            return bad("fail_safe.decel_mps2", "must be > 0".into());
        }
        if !(self.telemetry.stats_period_s.is_finite() && self.telemetry.stats_period_s >= 0.01) {
            return bad("telemetry.stats_period_s", "must be >= 0.01".into());
        }
        Ok(())
    }

    fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if !p.as_os_str().is_empty() && p.is_relative() {
                *p = base.join(&*p);
            }
        };
        fix(&mut self.models.front_card);
        fix(&mut self.models.rear_card);
        fix(&mut self.models.speed_card);
        fix(&mut self.models.onnxruntime_library);
        fix(&mut self.telemetry.histogram_dir);
    }

    /// Checks that configured files exist (after resolution).
    fn check_paths(&self) -> Result<(), (String, String)> {
        let files = [
            ("models.front_card", &self.models.front_card),
            ("models.rear_card", &self.models.rear_card),
            ("models.speed_card", &self.models.speed_card),
            (
                "models.onnxruntime_library",
                &self.models.onnxruntime_library,
            ),
        ];
        for (field, p) in files {
            if !p.as_os_str().is_empty() && !p.is_file() {
                return Err((field.into(), format!("{} does not exist", p.display())));
            }
        }
        Ok(())
    }
}

/// Deep merge: tables merge key by key, everything else (values, arrays) is replaced.
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The project root for the built-in defaults: `GVF_SAFETY_ROOT` if set, else the first
/// directory containing `models/` found upward from the current directory, then from the
/// executable; else the current directory.
pub fn project_root() -> PathBuf {
    if let Some(root) = std::env::var_os("GVF_SAFETY_ROOT") {
        return PathBuf::from(root);
    }
    let starts = [
        std::env::current_dir().ok(),
        std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(Path::to_path_buf)),
    ];
    for start in starts.into_iter().flatten() {
        for dir in start.ancestors() {
            if dir.join("models").is_dir() && dir.join("Cargo.toml").is_file() {
                return dir.to_path_buf();
            }
        }
    }
    std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."))
}

/// Load `path` (or the built-in defaults when `None`), resolve relative paths, validate, and
/// check that the configured files exist.
pub fn load(path: Option<&Path>) -> Result<LoadedConfig, ConfigError> {
    let (mut config, base, text, file) = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| ConfigError::Read {
                file: p.to_path_buf(),
                reason: e.to_string(),
            })?;
            let config = Config::from_toml(&text, p)?;
            let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
            let dir = if dir.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                dir
            };
            (config, dir, Some(text), p.to_path_buf())
        }
        None => (
            Config::default(),
            project_root(),
            None,
            PathBuf::from("<built-in defaults>"),
        ),
    };
    let invalid = |(field, reason): (String, String)| {
        let line = text.as_deref().and_then(|t| locate_key(t, &field));
        ConfigError::Invalid {
            file: file.clone(),
            line,
            field,
            reason,
        }
    };
    config.validate().map_err(invalid)?;
    config.resolve_paths(&base);
    config.check_paths().map_err(invalid)?;
    Ok(LoadedConfig {
        config,
        source: path.map(Path::to_path_buf),
    })
}

/// Longest configurable sensor id, bytes.
pub const MAX_SENSOR_ID_BYTES: usize = 256;

/// A byte allowed in a configured channel name: nothing that is special in a regular
/// expression (liblcm subscribes by regex), so a name matches exactly itself.
fn channel_name_byte(b: u8) -> bool {
    b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'/' | b':')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_names_with_regex_characters_are_refused() {
        for bad_name in [
            "SENSOR.*",
            "A|B",
            "EGO_STATE$",
            "X[0]",
            "A.B",
            "SENSOR POINTS",
            "",
        ] {
            let mut c = Config::default();
            c.bus.sensor_points_channel = bad_name.into();
            let (field, why) = c.validate().unwrap_err();
            assert_eq!(field, "bus.sensor_points_channel", "{bad_name:?}: {why}");
            assert!(why.contains("regular expressions"), "{why}");
        }
        let mut c = Config::default();
        c.bus.sensor_points_channel = "vehicle/radar:points-1_A".into();
        c.validate().unwrap();
    }

    #[test]
    fn defaults_round_trip_through_toml_and_validate() {
        let c = Config::default();
        c.validate().unwrap();
        let text = c.to_toml();
        let back = Config::from_toml(&text, Path::new("x.toml")).unwrap();
        assert_eq!(back, c);
        assert!(text.contains("beta1"));
        assert!(text.contains("radar_rear"));
    }

    #[test]
    fn spin_lead_is_range_checked_and_at_most_a_quarter_period() {
        let mut c = Config::default();
        assert_eq!(c.spin_lead_us(), 500);
        for bad_ms in [-0.1, 10.5, f64::NAN] {
            c.tick.spin_lead_ms = bad_ms;
            assert_eq!(c.validate().unwrap_err().0, "tick.spin_lead_ms", "{bad_ms}");
        }
        c.tick.spin_lead_ms = 0.5;
        c.tick.rate_hz = 1000.0;
        c.validate().unwrap();
        assert_eq!(c.spin_lead_us(), 250);
        c.tick.spin_lead_ms = 0.0;
        assert_eq!(c.spin_lead_us(), 0);
    }

    #[test]
    fn rear_alert_confirmation_is_range_checked() {
        let mut c = Config::default();
        assert_eq!(c.rear_alert_params().raise_after_us, 50_000);
        for bad_ms in [-1.0, 1000.5, f64::NAN, f64::INFINITY] {
            c.rear_alert.raise_after_ms = bad_ms;
            assert_eq!(
                c.validate().unwrap_err().0,
                "rear_alert.raise_after_ms",
                "{bad_ms}"
            );
        }
        c.rear_alert.raise_after_ms = 0.0;
        c.validate().unwrap();
    }

    #[test]
    fn partial_config_keeps_defaults() {
        let c = Config::from_toml("[controller]\nbeta1 = 0.3\n", Path::new("x.toml")).unwrap();
        assert_eq!(c.controller.beta1, 0.3);
        assert_eq!(c.controller.beta2, 0.8);
        assert_eq!(c.sensors.len(), 2);
        let c =
            Config::from_toml("[perception.zones]\ntau_s = 2.0\n", Path::new("x.toml")).unwrap();
        assert_eq!(c.perception.zones.tau_s, 2.0);
        assert_eq!(c.perception.zones.d_min_m, 4.0);
        assert_eq!(c.perception.geometry, DEFAULT_GEOMETRY);
    }

    #[test]
    fn unknown_key_names_file_line_and_field() {
        let text = "[tick]\nrate_hz = 20.0\n\n[controller]\nbeta1 = 0.4\nbetta2 = 0.9\n";
        let e = Config::from_toml(text, Path::new("/etc/gvf.toml")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("/etc/gvf.toml:6"), "{msg}");
        assert!(msg.contains("betta2"), "{msg}");
    }

    #[test]
    fn wrong_type_names_the_line() {
        let text = "[fail_safe]\nrecovery_ticks = \"four\"\n";
        let msg = Config::from_toml(text, Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("c.toml:2"), "{msg}");
        assert!(msg.contains("recovery_ticks"), "{msg}");
    }

    #[test]
    fn semantic_errors_name_the_field_and_line() {
        let dir = std::env::temp_dir().join(format!("gvf-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bad.toml");
        std::fs::write(&p, "[controller]\nbeta2 = 0.2\nbeta1 = 0.7\n").unwrap();
        let msg = load(Some(&p)).unwrap_err().to_string();
        assert!(msg.contains("controller.beta1"), "{msg}");
        assert!(msg.contains(":3"), "{msg}");
        std::fs::write(&p, "[perception.zones]\ntau_s = -1.0\n").unwrap();
        let msg = load(Some(&p)).unwrap_err().to_string();
        assert!(msg.contains("perception.zones.tau_s"), "{msg}");
        std::fs::write(&p, "[models]\nfront_card = \"nope.card.json\"\n").unwrap();
        let msg = load(Some(&p)).unwrap_err().to_string();
        assert!(
            msg.contains("models.front_card") && msg.contains("does not exist"),
            "{msg}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
