//! The sensor rig: ids, kinds, extrinsics and model parameters. `default_rig()` is the
//! contract with the daemon's default configuration.

use super::lidar::LidarParams;
use super::radar::RadarParams;
use crate::error::SimError;
use crate::geometry::{Extrinsics, EGO_GEOMETRY};
use gvf_core::SensorKind;
use std::f32::consts::PI;

/// The model behind a sensor.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorModelSpec {
    /// An automotive radar with these parameters.
    Radar(RadarParams),
    /// A spinning LIDAR with these parameters.
    Lidar(LidarParams),
}

/// One mounted sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorSpec {
    /// Sensor id, as the daemon's configuration and the `point_cloud_t` messages name it.
    pub id: String,
    /// Pose of the sensor frame in the ego vehicle frame.
    pub extrinsics: Extrinsics,
    /// The sensor model and its parameters.
    pub model: SensorModelSpec,
}

impl SensorSpec {
    /// Radar or LIDAR, from the model.
    pub fn kind(&self) -> SensorKind {
        match self.model {
            SensorModelSpec::Radar(_) => SensorKind::Radar,
            SensorModelSpec::Lidar(_) => SensorKind::Lidar,
        }
    }
}

/// Front radar id.
pub const RADAR_FRONT_ID: &str = "radar_front";
/// Rear radar id.
pub const RADAR_REAR_ID: &str = "radar_rear";
/// Roof LIDAR id.
pub const LIDAR_ROOF_ID: &str = "lidar_roof";
/// Radar mounting height above the ground.
pub const RADAR_HEIGHT_M: f32 = 0.5;
/// Roof LIDAR position forward of the rear axle (vehicle frame x).
const LIDAR_X_M: f32 = 1.4;
/// Roof LIDAR height above the ground (vehicle frame z).
const LIDAR_Z_M: f32 = 1.95;

/// The default rig on the default ego car (`geometry::EGO_GEOMETRY`): front radar at the
/// front bumper ("radar_front"), rear radar at the rear bumper yawed π ("radar_rear").
/// The roof LIDAR is optional: see `lidar_roof` and `default_rig_with_lidar`.
pub fn default_rig() -> Vec<SensorSpec> {
    let g = EGO_GEOMETRY;
    vec![
        SensorSpec {
            id: RADAR_FRONT_ID.to_string(),
            extrinsics: Extrinsics {
                x_m: g.front_bumper_x_m,
                z_m: RADAR_HEIGHT_M,
                ..Extrinsics::default()
            },
            model: SensorModelSpec::Radar(RadarParams::default()),
        },
        SensorSpec {
            id: RADAR_REAR_ID.to_string(),
            extrinsics: Extrinsics {
                x_m: g.rear_bumper_x_m,
                z_m: RADAR_HEIGHT_M,
                yaw_rad: PI,
                ..Extrinsics::default()
            },
            model: SensorModelSpec::Radar(RadarParams::default()),
        },
    ]
}

/// The roof LIDAR ("lidar_roof") with `beams` × `columns` rays per scan.
pub fn lidar_roof(beams: usize, columns: usize) -> SensorSpec {
    SensorSpec {
        id: LIDAR_ROOF_ID.to_string(),
        extrinsics: Extrinsics {
            x_m: LIDAR_X_M,
            z_m: LIDAR_Z_M,
            ..Extrinsics::default()
        },
        model: SensorModelSpec::Lidar(LidarParams {
            beams,
            columns,
            ..LidarParams::default()
        }),
    }
}

/// `default_rig()` plus the roof LIDAR.
pub fn default_rig_with_lidar(beams: usize, columns: usize) -> Vec<SensorSpec> {
    let mut rig = default_rig();
    rig.push(lidar_roof(beams, columns));
    rig
}

/// Parse "BEAMSxCOLS" (e.g. "128x1024").
pub fn parse_lidar_resolution(s: &str) -> Result<(usize, usize), SimError> {
    let bad = || SimError::BadLidarResolution(s.to_string());
    let (b, c) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let beams: usize = b.trim().parse().map_err(|_| bad())?;
    let cols: usize = c.trim().parse().map_err(|_| bad())?;
    if !(1..=128).contains(&beams) || !(1..=4096).contains(&cols) {
        return Err(bad());
    }
    Ok((beams, cols))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolution_parsing() {
        assert_eq!(parse_lidar_resolution("128x1024").unwrap(), (128, 1024));
        assert_eq!(parse_lidar_resolution("16X512").unwrap(), (16, 512));
        assert!(parse_lidar_resolution("0x1024").is_err());
        assert!(parse_lidar_resolution("129x1024").is_err());
        assert!(parse_lidar_resolution("16-1024").is_err());
    }

    #[test]
    fn default_rig_ids_and_mounts() {
        let rig = default_rig();
        assert_eq!(rig[0].id, "radar_front");
        assert_eq!(rig[1].id, "radar_rear");
        let rear = rig[1].extrinsics.vehicle_from_sensor();
        // The rear radar looks backwards: its x axis maps to -x of the vehicle.
        let fwd = rear.rotation * nalgebra::Vector3::x();
        assert!((fwd.x + 1.0).abs() < 1e-6);
        assert!((rear.translation.vector.x + 0.95).abs() < 1e-6);
    }
}
