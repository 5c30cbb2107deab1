//! Point-cloud input view: one sensor's points, structure-of-arrays, borrowed.
//!
//! The daemon builds a [`CloudView`] over decoded `point_cloud_t` arrays; the
//! simulator builds one over its own buffers (no LCM encoding needed). The
//! per-tick pass over the points lives in [`crate::pass`].

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Kind of sensor that produced a cloud (values match `point_cloud_t.sensor_kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorKind {
    /// LIDAR: raw returns, no doppler (`radial_velocity` ignored).
    Lidar = 0,
    /// Radar: detections with doppler radial velocity (positive = receding).
    Radar = 1,
}

impl SensorKind {
    /// From the LCM `sensor_kind` byte (0 lidar, 1 radar).
    pub fn from_i8(v: i8) -> Option<Self> {
        match v {
            0 => Some(Self::Lidar),
            1 => Some(Self::Radar),
            _ => None,
        }
    }

    /// The LCM `sensor_kind` byte (0 lidar, 1 radar).
    pub fn code(self) -> i8 {
        self as i8
    }
}

/// Errors for malformed cloud views.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CloudError {
    /// x, y and z have different lengths.
    #[error("point cloud coordinate arrays differ in length: x {x}, y {y}, z {z}")]
    LengthMismatch {
        /// Length of `x`.
        x: usize,
        /// Length of `y`.
        y: usize,
        /// Length of `z`.
        z: usize,
    },
    /// `radial_velocity` is neither empty nor as long as `x`.
    #[error("radial_velocity has {got} entries, expected 0 or {expected}")]
    DopplerLength {
        /// Length of `radial_velocity`.
        got: usize,
        /// Number of points.
        expected: usize,
    },
}

/// Borrowed view of one sensor's points in the sensor frame (metres, m/s).
#[derive(Debug, Clone, Copy)]
pub struct CloudView<'a> {
    /// Which sensor kind produced the points.
    pub sensor_kind: SensorKind,
    /// Sensor extrinsics: `p_vehicle = vehicle_from_sensor * p_sensor`.
    pub vehicle_from_sensor: &'a Isometry3<f32>,
    /// x coordinates, sensor frame, metres.
    pub x: &'a [f32],
    /// y coordinates, sensor frame, metres.
    pub y: &'a [f32],
    /// z coordinates, sensor frame, metres.
    pub z: &'a [f32],
    /// Radar doppler (m/s, positive = receding), empty or one per point; ignored for lidar.
    pub radial_velocity: &'a [f32],
}

impl<'a> CloudView<'a> {
    /// Builds a view, checking the array lengths.
    pub fn new(
        sensor_kind: SensorKind,
        vehicle_from_sensor: &'a Isometry3<f32>,
        x: &'a [f32],
        y: &'a [f32],
        z: &'a [f32],
        radial_velocity: &'a [f32],
    ) -> Result<Self, CloudError> {
        let v = Self {
            sensor_kind,
            vehicle_from_sensor,
            x,
            y,
            z,
            radial_velocity,
        };
        v.validate()?;
        Ok(v)
    }

    /// Checks that the arrays have consistent lengths.
    pub fn validate(&self) -> Result<(), CloudError> {
        let (x, y, z) = (self.x.len(), self.y.len(), self.z.len());
        if x != y || x != z {
            return Err(CloudError::LengthMismatch { x, y, z });
        }
        let d = self.radial_velocity.len();
        if d != 0 && d != x {
            return Err(CloudError::DopplerLength {
                got: d,
                expected: x,
            });
        }
        Ok(())
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_kind_codes_are_the_lcm_bytes() {
        for (kind, code) in [(SensorKind::Lidar, 0), (SensorKind::Radar, 1)] {
            assert_eq!(kind.code(), code);
            assert_eq!(SensorKind::from_i8(code), Some(kind));
        }
        assert_eq!(SensorKind::from_i8(2), None);
    }

    #[test]
    fn validates_lengths() {
        let iso = Isometry3::identity();
        let a = [0.0f32; 3];
        let b = [0.0f32; 2];
        assert!(CloudView::new(SensorKind::Lidar, &iso, &a, &a, &a, &[]).is_ok());
        assert!(CloudView::new(SensorKind::Radar, &iso, &a, &a, &a, &a).is_ok());
        assert_eq!(
            CloudView::new(SensorKind::Lidar, &iso, &a, &b, &a, &[]).unwrap_err(),
            CloudError::LengthMismatch { x: 3, y: 2, z: 3 }
        );
        assert_eq!(
            CloudView::new(SensorKind::Radar, &iso, &a, &a, &a, &b).unwrap_err(),
            CloudError::DopplerLength {
                got: 2,
                expected: 3
            }
        );
    }

    #[test]
    fn sensor_kind_from_lcm_byte() {
        assert_eq!(SensorKind::from_i8(0), Some(SensorKind::Lidar));
        assert_eq!(SensorKind::from_i8(1), Some(SensorKind::Radar));
        assert_eq!(SensorKind::from_i8(2), None);
    }
}
