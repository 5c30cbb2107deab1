//! The worlds `gvf-tools quality` drives in: the training distribution (`random` traffic) and
//! the three shifts the monitor must catch, as simulator parameters over it.

use anyhow::Result;
use gvf_sim::ScenarioSpec;

/// When the hard-braking lead first brakes, s.
const HARD_BRAKE_AT_S: f64 = 20.0;

/// A world of the quality check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShiftedWorld {
    /// The training distribution.
    Nominal,
    /// The ego's speed-control layer responds 3.5× more slowly than in training.
    SlowSpeedControl,
    /// The front radar sits 0.5 m higher and pitched 3° down; the daemon is not told.
    MovedFrontSensor,
    /// The lead brakes at 12 m/s² (training: 2–9), first at 20 s.
    HardBrakingLead,
}

impl ShiftedWorld {
    /// Every world, nominal first.
    pub const ALL: [ShiftedWorld; 4] = [
        ShiftedWorld::Nominal,
        ShiftedWorld::SlowSpeedControl,
        ShiftedWorld::MovedFrontSensor,
        ShiftedWorld::HardBrakingLead,
    ];

    /// Its `--world` name.
    pub fn name(self) -> &'static str {
        match self {
            ShiftedWorld::Nominal => "nominal",
            ShiftedWorld::SlowSpeedControl => "slow-speed-control",
            ShiftedWorld::MovedFrontSensor => "moved-front-sensor",
            ShiftedWorld::HardBrakingLead => "hard-braking-lead",
        }
    }

    /// The simulator parameters, in words.
    pub fn description(self) -> &'static str {
        match self {
            ShiftedWorld::Nominal => "`random`, as in training",
            ShiftedWorld::SlowSpeedControl => {
                "`random` with `ego_lag_tau_s=2.1` (3.5 × the trained 0.6 s), from the start"
            }
            ShiftedWorld::MovedFrontSensor => {
                "`random` with `front_sensor_raise_m=0.5 front_sensor_pitch_down_deg=3`, the daemon keeps its extrinsics, from the start"
            }
            ShiftedWorld::HardBrakingLead => {
                "`random` with `lead_present=1 lead_decel_mps2=12 lead_brake_time_s=20`: the lead's hard brakes at 12 m/s², the first at 20 s"
            }
        }
    }

    /// When the shift starts, s from the episode start.
    pub fn shift_start_s(self) -> f64 {
        match self {
            ShiftedWorld::HardBrakingLead => HARD_BRAKE_AT_S,
            _ => 0.0,
        }
    }

    /// The scenario.
    pub fn spec(self) -> Result<ScenarioSpec> {
        let overrides: &[(&str, &str)] = match self {
            ShiftedWorld::Nominal => &[],
            ShiftedWorld::SlowSpeedControl => &[("ego_lag_tau_s", "2.1")],
            ShiftedWorld::MovedFrontSensor => &[
                ("front_sensor_raise_m", "0.5"),
                ("front_sensor_pitch_down_deg", "3"),
            ],
            ShiftedWorld::HardBrakingLead => &[
                ("lead_present", "1"),
                ("lead_decel_mps2", "12"),
                ("lead_brake_time_s", "20"),
            ],
        };
        let mut spec = ScenarioSpec::named("random")?;
        for (k, v) in overrides {
            spec.set(k, v)?;
        }
        Ok(spec)
    }
}
