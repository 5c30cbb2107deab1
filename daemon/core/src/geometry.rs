//! Vehicle geometry and sensor extrinsics in the vehicle frame.
//!
//! The vehicle frame is REP-103 `base_link`: origin on the ground below the
//! rear-axle centre, x forward, y left, z up. Sensors report points in their
//! own frame; [`Extrinsics`] (serde-friendly, for config files) builds the
//! `vehicle_from_sensor` [`Isometry3`] that [`crate::cloud::CloudView`] uses.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Ego vehicle body dimensions, in the vehicle frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleGeometry {
    /// Overall length (bumper to bumper), metres.
    pub length_m: f32,
    /// Overall width (without mirrors), metres.
    pub width_m: f32,
    /// Overall height above the ground, metres.
    pub height_m: f32,
    /// x of the front bumper (positive), metres.
    pub front_bumper_x_m: f32,
    /// x of the rear bumper (negative: behind the rear axle), metres.
    pub rear_bumper_x_m: f32,
}

/// A mid-size passenger car (wheelbase 2.85 m): 4.8 × 1.85 × 1.5 m, front bumper 3.85 m ahead
/// of the rear axle, rear bumper 0.95 m behind it. The simulator's ego car, the car the shipped
/// models were trained on, and the daemon's default.
pub const PASSENGER_CAR: VehicleGeometry = VehicleGeometry {
    length_m: 4.8,
    width_m: 1.85,
    height_m: 1.5,
    front_bumper_x_m: 3.85,
    rear_bumper_x_m: -0.95,
};

/// The car of the unit tests' hand-computed positions: front bumper at +3.7 m, rear bumper at
/// −1.0 m.
#[cfg(test)]
pub(crate) const TEST_CAR: VehicleGeometry = VehicleGeometry {
    length_m: 4.7,
    width_m: 1.85,
    height_m: 1.5,
    front_bumper_x_m: 3.7,
    rear_bumper_x_m: -1.0,
};

impl Default for VehicleGeometry {
    /// [`PASSENGER_CAR`].
    fn default() -> Self {
        PASSENGER_CAR
    }
}

/// Sensor mounting pose (vehicle_from_sensor) as translation plus roll/pitch/yaw.
///
/// Rotation convention: intrinsic Z-Y'-X'' (yaw, then pitch, then roll), i.e.
/// `R = Rz(yaw) · Ry(pitch) · Rx(roll)`, the same as nalgebra's
/// `UnitQuaternion::from_euler_angles(roll, pitch, yaw)` and ROS `tf` RPY.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Extrinsics {
    /// Sensor origin x in the vehicle frame, metres.
    pub x_m: f32,
    /// Sensor origin y in the vehicle frame, metres.
    pub y_m: f32,
    /// Sensor origin z in the vehicle frame, metres.
    pub z_m: f32,
    /// Rotation about x, radians.
    pub roll_rad: f32,
    /// Rotation about y, radians.
    pub pitch_rad: f32,
    /// Rotation about z, radians (π for a rear-facing sensor).
    pub yaw_rad: f32,
}

impl Extrinsics {
    /// The `vehicle_from_sensor` transform: `p_vehicle = iso * p_sensor`.
    pub fn vehicle_from_sensor(&self) -> Isometry3<f32> {
        Isometry3::from_parts(
            Translation3::new(self.x_m, self.y_m, self.z_m),
            UnitQuaternion::from_euler_angles(self.roll_rad, self.pitch_rad, self.yaw_rad),
        )
    }
}

impl From<&Extrinsics> for Isometry3<f32> {
    fn from(e: &Extrinsics) -> Self {
        e.vehicle_from_sensor()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn default_vehicle_is_consistent() {
        let g = VehicleGeometry::default();
        assert!((g.front_bumper_x_m - g.rear_bumper_x_m - g.length_m).abs() < 1e-6);
    }

    #[test]
    fn rear_facing_sensor_maps_forward_to_backward() {
        let e = Extrinsics {
            x_m: -1.0,
            z_m: 0.5,
            yaw_rad: std::f32::consts::PI,
            ..Default::default()
        };
        let p = e.vehicle_from_sensor() * Point3::new(10.0, 1.0, 0.0);
        assert!((p.x - -11.0).abs() < 1e-5, "{p}");
        assert!((p.y - -1.0).abs() < 1e-5, "{p}");
        assert!((p.z - 0.5).abs() < 1e-6, "{p}");
    }

    #[test]
    fn pitch_down_lowers_forward_points() {
        // Positive pitch about +y turns +x towards −z (right-hand rule).
        let e = Extrinsics {
            pitch_rad: 0.1,
            ..Default::default()
        };
        let p = e.vehicle_from_sensor() * Point3::new(10.0, 0.0, 0.0);
        assert!(p.z < -0.9 && p.z > -1.1, "{p}");
    }
}
