//! `[[sensors]]`: the configured sensors (id, kind, mounting) and the built-in rig, the
//! simulator's front and rear radar on its car.

use gvf_core::geometry::{Extrinsics, PASSENGER_CAR};
use gvf_core::SensorKind;
use serde::{Deserialize, Serialize};

use super::Invalid;

/// Longest configurable sensor id, bytes.
pub const MAX_SENSOR_ID_BYTES: usize = 256;

/// Radar mounting height of the simulator's default rig.
const RADAR_HEIGHT_M: f32 = 0.5;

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
        radar("radar_front", PASSENGER_CAR.front_bumper_x_m, 0.0),
        radar(
            "radar_rear",
            PASSENGER_CAR.rear_bumper_x_m,
            std::f32::consts::PI,
        ),
    ]
}

/// Checks of the sensor list; errors name the field.
pub(super) fn validate(sensors: &[SensorConfig]) -> Result<(), Invalid> {
    if sensors.is_empty() {
        return Invalid::field("sensors", "at least one sensor must be configured");
    }
    for (i, s) in sensors.iter().enumerate() {
        if s.id.is_empty() || s.id.len() > MAX_SENSOR_ID_BYTES {
            return Invalid::field(
                "sensors.id",
                format!("sensor {i}: id must be 1..={MAX_SENSOR_ID_BYTES} bytes"),
            );
        }
        if sensors[..i].iter().any(|o| o.id == s.id) {
            return Invalid::field("sensors.id", format!("sensor id {:?} is used twice", s.id));
        }
        let e = &s.extrinsics;
        let all = [e.x_m, e.y_m, e.z_m, e.roll_rad, e.pitch_rad, e.yaw_rad];
        if !all.iter().all(|v| v.is_finite()) {
            return Invalid::field(
                "sensors.extrinsics",
                format!("sensor {:?}: non-finite", s.id),
            );
        }
    }
    Ok(())
}
