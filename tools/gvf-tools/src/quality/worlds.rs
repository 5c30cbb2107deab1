//! The worlds `gvf-tools quality` drives in: the training distribution (`random` traffic) and
//! the three shifts the monitor must catch, as simulator parameters over it, each switched on
//! part-way through the episode.

use anyhow::Result;
use gvf_sim::ScenarioSpec;

/// A world of the quality check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShiftedWorld {
    /// The training distribution.
    Nominal,
    /// The ego's speed-control layer responds more slowly than in training (by default 3.5×).
    SlowSpeedControl,
    /// The front radar sits 0.5 m higher and pitched 3° down; the daemon is not told.
    MovedFrontSensor,
    /// The lead brakes at 12 m/s² (training: 2–9).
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

    /// The simulator parameters, in words (`T`: the shift's start, `L`: the slow lag).
    pub fn description(self) -> &'static str {
        match self {
            ShiftedWorld::Nominal => "`random`, as in training",
            ShiftedWorld::SlowSpeedControl => {
                "`random` with `ego_lag_tau_s=L` (trained: 0.6 s) from `shift_start_s=T`"
            }
            ShiftedWorld::MovedFrontSensor => {
                "`random` with `front_sensor_raise_m=0.5 front_sensor_pitch_down_deg=3` from `shift_start_s=T`, the daemon keeps its extrinsics"
            }
            ShiftedWorld::HardBrakingLead => {
                "`random` with `lead_present=1 lead_decel_mps2=12 lead_brake_time_s=T`: the lead's hard brake to a stop at 12 m/s²"
            }
        }
    }

    /// The scenario, its shift starting `shift_start_s` after the episode's start (the slow
    /// speed-control layer's lag `slow_lag_tau_s`).
    pub fn spec(self, shift_start_s: f64, slow_lag_tau_s: f64) -> Result<ScenarioSpec> {
        let t = shift_start_s.to_string();
        let lag = slow_lag_tau_s.to_string();
        let overrides: Vec<(&str, &str)> = match self {
            ShiftedWorld::Nominal => vec![],
            ShiftedWorld::SlowSpeedControl => vec![("ego_lag_tau_s", &lag), ("shift_start_s", &t)],
            ShiftedWorld::MovedFrontSensor => vec![
                ("front_sensor_raise_m", "0.5"),
                ("front_sensor_pitch_down_deg", "3"),
                ("shift_start_s", &t),
            ],
            ShiftedWorld::HardBrakingLead => vec![
                ("lead_present", "1"),
                ("lead_decel_mps2", "12"),
                ("lead_brake_time_s", &t),
            ],
        };
        let mut spec = ScenarioSpec::named("random")?;
        for (k, v) in overrides {
            spec.set(k, v)?;
        }
        Ok(spec)
    }
}
