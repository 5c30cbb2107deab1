//! Structure-of-arrays point clouds in a sensor's own frame, reused between steps.

use crate::geometry::Extrinsics;
use gvf_core::SensorKind;

/// Points as parallel f32 arrays (x, y, z in m; intensity; radial velocity in m/s, + = receding).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    /// x of each point in the sensor frame (m, along the sensor's boresight).
    pub x: Vec<f32>,
    /// y of each point in the sensor frame (m, to the sensor's left).
    pub y: Vec<f32>,
    /// z of each point in the sensor frame (m, up).
    pub z: Vec<f32>,
    /// Return intensity of each point (radar: RCS in dBsm; LIDAR: reflectivity in [0, 1]).
    pub intensity: Vec<f32>,
    /// Radial velocity of each point (m/s along the ray, + = receding; 0 for LIDAR).
    pub radial_velocity: Vec<f32>,
}

impl Cloud {
    /// Empty the arrays, keeping their capacity.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.intensity.clear();
        self.radial_velocity.clear();
    }

    /// Reserve room for `n` more points in every array.
    pub fn reserve(&mut self, n: usize) {
        self.x.reserve(n);
        self.y.reserve(n);
        self.z.reserve(n);
        self.intensity.reserve(n);
        self.radial_velocity.reserve(n);
    }

    /// Append one point (x, y, z in m in the sensor frame; intensity; radial velocity in m/s).
    #[inline]
    pub fn push(&mut self, x: f32, y: f32, z: f32, intensity: f32, radial_velocity: f32) {
        self.x.push(x);
        self.y.push(y);
        self.z.push(z);
        self.intensity.push(intensity);
        self.radial_velocity.push(radial_velocity);
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// One sensor's latest cloud with what the consumer needs to interpret it.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorCloud {
    /// Id of the sensor that captured the cloud (its `SensorSpec::id`).
    pub sensor_id: String,
    /// Radar or LIDAR.
    pub kind: SensorKind,
    /// Pose of the sensor frame in the ego vehicle frame.
    pub extrinsics: Extrinsics,
    /// The points, in the sensor frame.
    pub cloud: Cloud,
}

/// The clouds of every configured sensor at one capture time; pass the same frame to
/// `World::sense` every step so that the arrays are reused.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorFrame {
    /// Simulation time of the capture (µs since the start of the episode).
    pub time_us: i64,
    /// One cloud per configured sensor, in rig order.
    pub clouds: Vec<SensorCloud>,
}
