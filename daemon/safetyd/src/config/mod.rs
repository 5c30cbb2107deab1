//! The daemon's configuration: TOML via serde (`deny_unknown_fields` everywhere), one section per
//! file with its built-in defaults (the paper's parameters, the simulator's front and rear radar,
//! the shipped models) and its validation; [`load`] reads a file, resolving the default model paths
//! against the [`data_dir`].

mod bus;
mod control;
mod data_dir;
mod error;
mod load;
mod models;
mod quality;
mod rear_aware;
mod record;
mod sensors;
mod telemetry;
mod tick;

use std::path::Path;

use gvf_core::control::{RearAlertParams, RearAwareParams, RuleControllerParams, SupervisorParams};
use gvf_core::rss::RssParams;
use gvf_core::{PerceptionParams, GAMMAS};
use serde::{Deserialize, Serialize};

pub use bus::BusConfig;
pub use control::{ControllerConfig, FailSafeConfig, RearAlertConfig, RearAlertRule};
pub use data_dir::{data_dir, project_root, DataDir, DataDirSource, DATA_DIR_ENV};
pub use error::ConfigError;
pub use load::{load, print_config, resolved_defaults};
pub use models::ModelsConfig;
pub use quality::QualityConfig;
pub use rear_aware::{RearAwareConfig, RearAwareTrigger};
pub use record::RecordConfig;
pub use sensors::{default_sensors, SensorConfig, MAX_SENSOR_ID_BYTES};
pub use telemetry::TelemetryConfig;
pub use tick::TickConfig;

/// The whole configuration. A key the file does not give keeps its built-in default, also
/// inside a partly given table: every section's defaults come from its own `Default`.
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
    /// The controller's rear-aware mode.
    pub rear_aware: RearAwareConfig,
    /// Fail-safe supervisor.
    pub fail_safe: FailSafeConfig,
    /// The online prediction-quality monitor and its fallback controller.
    pub quality: QualityConfig,
    /// Histograms and `monitor_stats_t`.
    pub telemetry: TelemetryConfig,
    /// The writer of a live run's record (`run --record`).
    pub record: RecordConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            tick: TickConfig::default(),
            bus: BusConfig::default(),
            sensors: default_sensors(),
            perception: PerceptionParams::default(),
            rss: RssParams::default(),
            models: ModelsConfig::default(),
            controller: ControllerConfig::default(),
            rear_alert: RearAlertConfig::default(),
            rear_aware: RearAwareConfig::default(),
            fail_safe: FailSafeConfig::default(),
            quality: QualityConfig::default(),
            telemetry: TelemetryConfig::default(),
            record: RecordConfig::default(),
        }
    }
}

/// A configuration value that fails its check: the field (`section.key`) and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Invalid {
    /// `section.key`.
    pub field: String,
    /// What is wrong.
    pub reason: String,
}

impl Invalid {
    /// `Err` naming `field`.
    fn field<T>(field: &str, reason: impl Into<String>) -> Result<T, Invalid> {
        Err(Invalid {
            field: field.into(),
            reason: reason.into(),
        })
    }
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.reason)
    }
}

impl Config {
    /// Index of `gamma` in the models' horizons.
    pub fn horizon_index(gamma: f32) -> Option<usize> {
        GAMMAS.iter().position(|g| (g - gamma).abs() < 1e-6)
    }

    /// The full configuration as TOML (what `print-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("the config types serialise to TOML")
    }

    /// Parse TOML text (no validation, no path resolution). `file` names the source in errors.
    pub fn from_toml(text: &str, file: &Path) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::parse(file, text, &e))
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

    /// The controller's parameters.
    pub fn controller_params(&self) -> RuleControllerParams {
        self.controller.params(self.period_s())
    }

    /// The rear alert's parameters.
    pub fn rear_alert_params(&self) -> RearAlertParams {
        self.rear_alert.params()
    }

    /// The rear-aware mode's parameters.
    pub fn rear_aware_params(&self) -> RearAwareParams {
        self.rear_aware.params(self)
    }

    /// The supervisor's parameters.
    pub fn supervisor_params(&self) -> SupervisorParams {
        self.fail_safe.params(self.period_s())
    }

    /// Semantic checks, section by section; the error names the field (`section.key`).
    pub fn validate(&self) -> Result<(), Invalid> {
        self.tick.validate()?;
        self.bus.validate()?;
        sensors::validate(&self.sensors)?;
        let z = &self.perception.zones;
        if !(z.tau_s.is_finite() && z.tau_s > 0.0) {
            return Invalid::field("perception.zones.tau_s", format!("{} must be > 0", z.tau_s));
        }
        if !(z.d_min_m.is_finite() && z.d_min_m >= 0.0) {
            return Invalid::field(
                "perception.zones.d_min_m",
                format!("{} must be >= 0", z.d_min_m),
            );
        }
        let g = &self.perception.geometry;
        if !(g.front_bumper_x_m > g.rear_bumper_x_m && g.width_m > 0.0 && g.length_m > 0.0) {
            return Invalid::field(
                "perception.geometry",
                "front_bumper_x_m must exceed rear_bumper_x_m; sizes > 0",
            );
        }
        self.models.validate()?;
        self.controller.validate(self.period_s())?;
        self.rear_alert.validate()?;
        self.rear_aware.validate(self)?;
        self.fail_safe.validate()?;
        self.quality
            .validate(self.period_s(), self.rss, self.controller.v_target_mps)?;
        self.telemetry.validate()?;
        self.record.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gvf_core::control::AlertRule;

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
            let Invalid { field, reason: why } = c.validate().unwrap_err();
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
            assert_eq!(
                c.validate().unwrap_err().field,
                "tick.spin_lead_ms",
                "{bad_ms}"
            );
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
                c.validate().unwrap_err().field,
                "rear_alert.raise_after_ms",
                "{bad_ms}"
            );
        }
        c.rear_alert.raise_after_ms = 0.0;
        c.validate().unwrap();
    }

    #[test]
    fn rear_alert_threat_rule_is_checked() {
        let p = Config::default().rear_alert_params();
        assert_eq!(
            (p.min_closing_mps, p.falling_by, p.falling_window_us),
            (0.5, 0.1, 500_000)
        );
        for bad_ms in [0.0, 2000.5, f64::NAN] {
            let mut c = Config::default();
            c.rear_alert.falling_window_ms = bad_ms;
            assert_eq!(
                c.validate().unwrap_err().field,
                "rear_alert.falling_window_ms",
                "{bad_ms}"
            );
        }
        let mut c = Config::default();
        c.rear_alert.min_closing_mps = f32::NAN;
        assert_eq!(
            c.validate().unwrap_err().field,
            "rear_alert.min_closing_mps"
        );
        c.rear_alert.min_closing_mps = 0.5;
        c.rear_alert.falling_by = 1.5;
        assert_eq!(c.validate().unwrap_err().field, "rear_alert.falling_by");
        c.rear_alert.falling_by = 0.1;
        c.rear_alert.min_rear_speed_mps = -1.0;
        assert_eq!(
            c.validate().unwrap_err().field,
            "rear_alert.min_rear_speed_mps"
        );
        // The rule is named in TOML; a misspelt one is refused.
        let c = Config::from_toml("[rear_alert]\nrule = \"prediction\"\n", Path::new("x.toml"))
            .unwrap();
        assert_eq!(c.rear_alert_params().rule, AlertRule::Prediction);
        assert_eq!(
            Config::default().rear_alert_params().rule,
            AlertRule::Threat
        );
        let e = Config::from_toml("[rear_alert]\nrule = \"paper\"\n", Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("rule"), "{e}");
    }

    #[test]
    fn rear_aware_is_off_by_default_and_its_keys_are_checked() {
        let c = Config::default();
        assert!(!c.rear_aware.enabled);
        let p = c.rear_aware_params();
        assert_eq!(p.front_threshold, c.controller.beta1);
        assert_eq!(p.d_min_m, f64::from(c.perception.zones.d_min_m));
        assert_eq!(p.rss.max_brake_mps2, c.rss.max_brake_mps2);
        for (text, field) in [
            ("candidates = 22", "rear_aware.candidates"),
            ("candidates = 1", "rear_aware.candidates"),
            ("span_mps = 0.0", "rear_aware.span_mps"),
            ("rear_tie = 1.0", "rear_aware.rear_tie"),
            ("response_time_s = -1.0", "rear_aware.response_time_s"),
            ("brake_mps2 = 0.0", "rear_aware.brake_mps2"),
        ] {
            let c = Config::from_toml(
                &format!("[rear_aware]\nenabled = true\n{text}\n"),
                Path::new("x.toml"),
            )
            .unwrap();
            assert_eq!(c.validate().unwrap_err().field, field, "{text}");
        }
        let c = Config::from_toml(
            "[rear_aware]\nenabled = true\ntrigger = \"caution\"\n",
            Path::new("x.toml"),
        )
        .unwrap();
        c.validate().unwrap();
        assert_eq!(
            c.rear_aware_params().trigger,
            gvf_core::control::AlertLevel::Caution
        );
        for bad in ["trigger = \"none\"", "enable = true"] {
            let e = Config::from_toml(&format!("[rear_aware]\n{bad}\n"), Path::new("/etc/g.toml"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("/etc/g.toml:2"), "{e}");
        }
    }

    #[test]
    fn rear_aware_errors_name_the_file_and_field() {
        let dir = std::env::temp_dir().join(format!("gvf-cfg-ra-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bad.toml");
        std::fs::write(&p, "[rear_aware]\nenabled = true\ncandidates = 40\n").unwrap();
        let msg = load(Some(&p)).unwrap_err().to_string();
        assert!(msg.contains("bad.toml:3"), "{msg}");
        assert!(msg.contains("rear_aware.candidates"), "{msg}");
        std::fs::remove_dir_all(&dir).unwrap();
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
        assert_eq!(c.perception.geometry, gvf_core::geometry::PASSENGER_CAR);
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
