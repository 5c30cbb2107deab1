//! Named, seeded scenarios and their overridable parameters (`--param key=value`).

use crate::error::SimError;
use crate::traffic::DriverType;
use rand::rngs::StdRng;
use rand::Rng;

/// km/h to m/s.
pub fn kmh(v_kmh: f64) -> f64 {
    v_kmh / 3.6
}

/// The built-in scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScenarioKind {
    /// Ego at 100 km/h approaches a stopped vehicle.
    EmergencyStop,
    /// Lead at 80 km/h, ego target 100 km/h; the lead abruptly brakes to a stop.
    FollowAndStop,
    /// A fast vehicle closes from behind; no lead.
    RearApproach,
    /// The lead repeatedly brakes to a stop and pulls away again.
    StopAndGo,
    /// The training distribution: one of the above with random parameters and random events.
    Random,
}

impl ScenarioKind {
    /// Every scenario, in the order the CLI lists them.
    pub const ALL: [ScenarioKind; 5] = [
        ScenarioKind::EmergencyStop,
        ScenarioKind::FollowAndStop,
        ScenarioKind::RearApproach,
        ScenarioKind::StopAndGo,
        ScenarioKind::Random,
    ];

    /// The scenario's CLI name (`emergency-stop`, `follow-and-stop`, ...).
    pub fn name(self) -> &'static str {
        match self {
            ScenarioKind::EmergencyStop => "emergency-stop",
            ScenarioKind::FollowAndStop => "follow-and-stop",
            ScenarioKind::RearApproach => "rear-approach",
            ScenarioKind::StopAndGo => "stop-and-go",
            ScenarioKind::Random => "random",
        }
    }

    /// The scenario with this CLI name.
    pub fn parse(name: &str) -> Result<ScenarioKind, SimError> {
        ScenarioKind::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| SimError::UnknownScenario(name.to_string()))
    }
}

/// All scenario parameters. Defaults depend on the scenario; any can be overridden by key.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioParams {
    /// Episode length (s); the world is done after it.
    pub duration_s: f64,
    /// No other vehicles at all (the speed GVF trains with none).
    pub no_traffic: bool,
    /// Ego speed at the start (m/s).
    pub ego_speed_mps: f64,
    /// Cruise speed of the built-in ego drivers and the initial target speed.
    pub ego_target_mps: f64,
    /// The ego speed-control layer's acceleration limit (m/s²).
    pub ego_max_accel_mps2: f64,
    /// The ego's largest braking deceleration (m/s², positive).
    pub ego_max_decel_mps2: f64,
    /// The ego's jerk limit (m/s³).
    pub ego_max_jerk_mps3: f64,
    /// Time constant of the ego speed-control layer's first-order lag (s).
    pub ego_lag_tau_s: f64,
    /// Whether there is a lead vehicle ahead of the ego in its lane.
    pub lead_present: bool,
    /// The lead never moves (a stopped vehicle).
    pub lead_parked: bool,
    /// Lead speed at the start and its IDM desired speed (m/s).
    pub lead_speed_mps: f64,
    /// Lead rear bumper to ego front bumper at the start.
    pub lead_gap_m: f64,
    /// Deceleration of the lead's hard brakes (m/s², positive).
    pub lead_decel_mps2: f64,
    /// When the lead's (first) hard brake starts; negative = never.
    pub lead_brake_time_s: f64,
    /// How long the lead stands after each hard brake to a stop (s).
    pub lead_hold_s: f64,
    /// Stop-and-go: the lead brakes every period; ≤ 0 = only once.
    pub stop_go_period_s: f64,
    /// Vehicles ahead of the lead (each followed by the next).
    pub extra_ahead: u32,
    /// Bumper-to-bumper gap between consecutive vehicles ahead of the lead at the start (m).
    pub traffic_gap_m: f64,
    /// Whether there is a vehicle behind the ego in its lane.
    pub rear_present: bool,
    /// Rear vehicle speed at the start (m/s).
    pub rear_speed_mps: f64,
    /// The rear driver's IDM desired speed (m/s).
    pub rear_desired_speed_mps: f64,
    /// Ego rear bumper to rear vehicle front bumper at the start.
    pub rear_gap_m: f64,
    /// Character of the rear vehicle's driver.
    pub rear_driver: DriverType,
    /// Random events per vehicle per minute (hard brakes, slowdowns, accelerations, lapses).
    pub random_events_per_min: f64,
    /// The front radar is mounted this much higher than the rig says (m); the clouds are in
    /// the moved sensor's frame while the daemon keeps its configured extrinsics.
    pub front_sensor_raise_m: f64,
    /// The front radar is pitched down by this much more than the rig says (degrees).
    pub front_sensor_pitch_down_deg: f64,
    /// When the shifts of the ego and its sensors take effect (s from the start): before it the
    /// ego's speed-control layer has the scenario's default lag and the front radar sits where
    /// the rig says; from it `ego_lag_tau_s`, `front_sensor_raise_m` and
    /// `front_sensor_pitch_down_deg` apply. 0: from the start.
    pub shift_start_s: f64,
}

/// The parameter keys accepted by `ScenarioParams::set`.
pub const PARAM_KEYS: &[&str] = &[
    "duration_s",
    "no_traffic",
    "ego_speed_mps",
    "ego_target_mps",
    "ego_max_accel_mps2",
    "ego_max_decel_mps2",
    "ego_max_jerk_mps3",
    "ego_lag_tau_s",
    "lead_present",
    "lead_parked",
    "lead_speed_mps",
    "lead_gap_m",
    "lead_decel_mps2",
    "lead_brake_time_s",
    "lead_hold_s",
    "stop_go_period_s",
    "extra_ahead",
    "traffic_gap_m",
    "rear_present",
    "rear_speed_mps",
    "rear_desired_speed_mps",
    "rear_gap_m",
    "rear_driver",
    "random_events_per_min",
    "front_sensor_raise_m",
    "front_sensor_pitch_down_deg",
    "shift_start_s",
];

fn parse_f64(key: &str, value: &str) -> Result<f64, SimError> {
    let v: f64 = value.trim().parse().map_err(|_| SimError::BadParam {
        key: key.into(),
        value: value.into(),
        reason: "not a number".into(),
    })?;
    if !v.is_finite() {
        return Err(SimError::BadParam {
            key: key.into(),
            value: value.into(),
            reason: "not finite".into(),
        });
    }
    Ok(v)
}

fn parse_bool(key: &str, value: &str) -> Result<bool, SimError> {
    match value.trim() {
        "1" | "true" | "yes" => Ok(true),
        "0" | "false" | "no" => Ok(false),
        _ => Err(SimError::BadParam {
            key: key.into(),
            value: value.into(),
            reason: "expected 0/1/true/false".into(),
        }),
    }
}

fn non_negative(key: &str, value: &str, v: f64) -> Result<f64, SimError> {
    if v < 0.0 {
        Err(SimError::BadParam {
            key: key.into(),
            value: value.into(),
            reason: "must be >= 0".into(),
        })
    } else {
        Ok(v)
    }
}

impl ScenarioParams {
    /// The defaults of a scenario (for `Random`, the follow-and-stop defaults before randomisation).
    pub fn defaults(kind: ScenarioKind) -> ScenarioParams {
        let base = ScenarioParams {
            duration_s: 30.0,
            no_traffic: false,
            ego_speed_mps: kmh(100.0),
            ego_target_mps: kmh(100.0),
            ego_max_accel_mps2: 3.0,
            ego_max_decel_mps2: 8.0,
            ego_max_jerk_mps3: 15.0,
            ego_lag_tau_s: 0.6,
            lead_present: true,
            lead_parked: false,
            lead_speed_mps: kmh(80.0),
            lead_gap_m: 50.0,
            lead_decel_mps2: 7.0,
            lead_brake_time_s: 10.0,
            lead_hold_s: 10.0,
            stop_go_period_s: 0.0,
            extra_ahead: 0,
            traffic_gap_m: 40.0,
            rear_present: true,
            rear_speed_mps: kmh(100.0),
            rear_desired_speed_mps: kmh(105.0),
            rear_gap_m: 30.0,
            rear_driver: DriverType::Attentive,
            random_events_per_min: 0.0,
            front_sensor_raise_m: 0.0,
            front_sensor_pitch_down_deg: 0.0,
            shift_start_s: 0.0,
        };
        match kind {
            ScenarioKind::EmergencyStop => ScenarioParams {
                lead_parked: true,
                lead_speed_mps: 0.0,
                lead_gap_m: 150.0,
                lead_brake_time_s: -1.0,
                ..base
            },
            ScenarioKind::FollowAndStop | ScenarioKind::Random => ScenarioParams {
                ego_speed_mps: kmh(80.0),
                rear_speed_mps: kmh(80.0),
                rear_gap_m: 25.0,
                ..base
            },
            ScenarioKind::RearApproach => ScenarioParams {
                ego_speed_mps: kmh(80.0),
                ego_target_mps: kmh(80.0),
                lead_present: false,
                lead_brake_time_s: -1.0,
                rear_speed_mps: kmh(130.0),
                rear_desired_speed_mps: kmh(130.0),
                // Beyond the rear radar's 150 m range at the start: the monitor sees it arrive
                // and has ~2.7 s before it reaches the 112 m rear box.
                rear_gap_m: 160.0,
                rear_driver: DriverType::Slow,
                ..base
            },
            ScenarioKind::StopAndGo => ScenarioParams {
                duration_s: 120.0,
                ego_speed_mps: kmh(50.0),
                ego_target_mps: kmh(100.0),
                lead_speed_mps: kmh(50.0),
                lead_gap_m: 30.0,
                lead_decel_mps2: 3.0,
                lead_brake_time_s: 8.0,
                lead_hold_s: 4.0,
                stop_go_period_s: 20.0,
                rear_speed_mps: kmh(50.0),
                rear_desired_speed_mps: kmh(60.0),
                rear_gap_m: 20.0,
                ..base
            },
        }
    }

    /// Set one parameter from its text form (what `--param key=value` passes).
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), SimError> {
        let f = || parse_f64(key, value);
        let nn = || parse_f64(key, value).and_then(|v| non_negative(key, value, v));
        let b = || parse_bool(key, value);
        match key {
            "duration_s" => self.duration_s = nn()?,
            "no_traffic" => self.no_traffic = b()?,
            "ego_speed_mps" => self.ego_speed_mps = nn()?,
            "ego_target_mps" => self.ego_target_mps = nn()?,
            "ego_max_accel_mps2" => self.ego_max_accel_mps2 = nn()?,
            "ego_max_decel_mps2" => self.ego_max_decel_mps2 = nn()?,
            "ego_max_jerk_mps3" => self.ego_max_jerk_mps3 = nn()?,
            "ego_lag_tau_s" => self.ego_lag_tau_s = nn()?,
            "lead_present" => self.lead_present = b()?,
            "lead_parked" => self.lead_parked = b()?,
            "lead_speed_mps" => self.lead_speed_mps = nn()?,
            "lead_gap_m" => self.lead_gap_m = nn()?,
            "lead_decel_mps2" => self.lead_decel_mps2 = nn()?,
            "lead_brake_time_s" => self.lead_brake_time_s = f()?,
            "lead_hold_s" => self.lead_hold_s = nn()?,
            "stop_go_period_s" => self.stop_go_period_s = f()?,
            "extra_ahead" => {
                let v = nn()?;
                if v.fract() != 0.0 || v > 20.0 {
                    return Err(SimError::BadParam {
                        key: key.into(),
                        value: value.into(),
                        reason: "an integer 0..=20".into(),
                    });
                }
                self.extra_ahead = v as u32;
            }
            "traffic_gap_m" => self.traffic_gap_m = nn()?,
            "rear_present" => self.rear_present = b()?,
            "rear_speed_mps" => self.rear_speed_mps = nn()?,
            "rear_desired_speed_mps" => self.rear_desired_speed_mps = nn()?,
            "rear_gap_m" => self.rear_gap_m = nn()?,
            "rear_driver" => {
                self.rear_driver =
                    DriverType::parse(value.trim()).ok_or_else(|| SimError::BadParam {
                        key: key.into(),
                        value: value.into(),
                        reason: "expected attentive, slow, tailgating or inattentive".into(),
                    })?
            }
            "random_events_per_min" => self.random_events_per_min = nn()?,
            "front_sensor_raise_m" => self.front_sensor_raise_m = f()?,
            "front_sensor_pitch_down_deg" => {
                let v = f()?;
                if v.abs() > 45.0 {
                    return Err(SimError::BadParam {
                        key: key.into(),
                        value: value.into(),
                        reason: "must be within ±45 degrees".into(),
                    });
                }
                self.front_sensor_pitch_down_deg = v;
            }
            "shift_start_s" => self.shift_start_s = nn()?,
            _ => {
                return Err(SimError::UnknownParam(
                    key.to_string(),
                    PARAM_KEYS.join(", "),
                ))
            }
        }
        Ok(())
    }

    /// Randomise the parameters of the training distribution around `base`'s defaults.
    fn randomise(base: ScenarioKind, rng: &mut StdRng) -> ScenarioParams {
        let mut p = ScenarioParams::defaults(base);
        p.duration_s = 120.0;
        p.random_events_per_min = rng.random_range(0.5..3.0);
        p.ego_target_mps = kmh(rng.random_range(60.0..120.0));
        p.ego_speed_mps = p.ego_target_mps * rng.random_range(0.6..1.0);
        p.lead_speed_mps = if p.lead_parked {
            0.0
        } else {
            kmh(rng.random_range(40.0..110.0))
        };
        p.lead_gap_m = rng.random_range(20.0..150.0);
        p.lead_decel_mps2 = rng.random_range(2.0..9.0);
        p.lead_brake_time_s = if base == ScenarioKind::RearApproach {
            -1.0
        } else {
            rng.random_range(5.0..60.0)
        };
        p.lead_hold_s = rng.random_range(2.0..15.0);
        p.extra_ahead = rng.random_range(0..3);
        p.traffic_gap_m = rng.random_range(20.0..60.0);
        p.rear_present = rng.random::<f64>() < 0.9;
        p.rear_speed_mps = p.ego_speed_mps * rng.random_range(0.8..1.4);
        p.rear_desired_speed_mps = p.ego_target_mps * rng.random_range(0.9..1.4);
        p.rear_gap_m = rng.random_range(8.0..160.0);
        p.rear_driver = [
            DriverType::Attentive,
            DriverType::Slow,
            DriverType::Tailgating,
            DriverType::Inattentive,
        ][rng.random_range(0..4)];
        // Half the stopped-obstacle episodes start slow and near the obstacle, the ego's
        // commanded speed at its speed: the creeping and stopping states a controller ends
        // in, which fast starts reach only after a collision.
        if base == ScenarioKind::EmergencyStop && rng.random::<f64>() < 0.5 {
            p.ego_speed_mps = rng.random_range(0.0..10.0);
            p.ego_target_mps = p.ego_speed_mps;
            p.lead_gap_m = rng.random_range(2.0..40.0);
        }
        p
    }
}

/// A scenario by name plus the parameter overrides to apply on top of its defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioSpec {
    /// The scenario asked for (may be `Random`).
    pub kind: ScenarioKind,
    overrides: Vec<(String, String)>,
}

impl ScenarioSpec {
    /// A scenario with no overrides.
    pub fn new(kind: ScenarioKind) -> ScenarioSpec {
        ScenarioSpec {
            kind,
            overrides: Vec::new(),
        }
    }

    /// A scenario by its CLI name, with no overrides.
    pub fn named(name: &str) -> Result<ScenarioSpec, SimError> {
        Ok(ScenarioSpec::new(ScenarioKind::parse(name)?))
    }

    /// Override a parameter (validated now, applied after defaults and randomisation).
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), SimError> {
        ScenarioParams::defaults(self.kind).set(key, value)?;
        self.overrides.push((key.to_string(), value.to_string()));
        Ok(())
    }

    /// Override from a `key=value` string.
    pub fn set_kv(&mut self, kv: &str) -> Result<(), SimError> {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| SimError::ParamSyntax(kv.to_string()))?;
        self.set(k.trim(), v.trim())
    }

    /// Builder form of `set`.
    pub fn with(mut self, key: &str, value: &str) -> Result<ScenarioSpec, SimError> {
        self.set(key, value)?;
        Ok(self)
    }

    /// The overrides as (key, value) pairs, in the order they were set.
    pub fn overrides(&self) -> &[(String, String)] {
        &self.overrides
    }

    /// The concrete scenario for one episode: the base kind (never `Random`) and its parameters.
    pub fn resolve(&self, rng: &mut StdRng) -> (ScenarioKind, ScenarioParams) {
        let (base, mut params) = if self.kind == ScenarioKind::Random {
            let base = [
                ScenarioKind::EmergencyStop,
                ScenarioKind::FollowAndStop,
                ScenarioKind::RearApproach,
                ScenarioKind::StopAndGo,
            ][rng.random_range(0..4)];
            (base, ScenarioParams::randomise(base, rng))
        } else {
            (self.kind, ScenarioParams::defaults(self.kind))
        };
        for (k, v) in &self.overrides {
            // Validated in `set`; a failure here would be a bug in the defaults table.
            params
                .set(k, v)
                .expect("override validated by ScenarioSpec::set");
        }
        (base, params)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn names_round_trip_and_unknown_fails() {
        for k in ScenarioKind::ALL {
            assert_eq!(ScenarioKind::parse(k.name()).unwrap(), k);
        }
        assert!(matches!(
            ScenarioKind::parse("nope"),
            Err(SimError::UnknownScenario(_))
        ));
    }

    #[test]
    fn overrides_apply_and_bad_ones_fail() {
        let mut s = ScenarioSpec::named("follow-and-stop").unwrap();
        s.set_kv("lead_decel_mps2=5.5").unwrap();
        s.set_kv("rear_driver=tailgating").unwrap();
        assert!(s.set_kv("lead_decel_mps2").is_err());
        assert!(s.set("nope", "1").is_err());
        assert!(s.set("lead_gap_m", "-3").is_err());
        assert!(s.set("rear_driver", "sleepy").is_err());
        let (_, p) = s.resolve(&mut StdRng::seed_from_u64(1));
        assert_eq!(p.lead_decel_mps2, 5.5);
        assert_eq!(p.rear_driver, DriverType::Tailgating);
        // Overrides also win over the randomisation.
        let mut r = ScenarioSpec::named("random").unwrap();
        r.set("rear_gap_m", "12.5").unwrap();
        for seed in 0..20 {
            let (base, p) = r.resolve(&mut StdRng::seed_from_u64(seed));
            assert_ne!(base, ScenarioKind::Random);
            assert_eq!(p.rear_gap_m, 12.5);
        }
    }
}
