//! Structure-of-arrays point clouds in a sensor's own frame, reused between steps.

use crate::geometry::Extrinsics;
use gvf_core::SensorKind;

/// Points as parallel f32 arrays (x, y, z in m; intensity; radial velocity in m/s, + = receding).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub z: Vec<f32>,
    pub intensity: Vec<f32>,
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

    pub fn reserve(&mut self, n: usize) {
        self.x.reserve(n);
        self.y.reserve(n);
        self.z.reserve(n);
        self.intensity.reserve(n);
        self.radial_velocity.reserve(n);
    }

    #[inline]
    pub fn push(&mut self, x: f32, y: f32, z: f32, intensity: f32, radial_velocity: f32) {
        self.x.push(x);
        self.y.push(y);
        self.z.push(z);
        self.intensity.push(intensity);
        self.radial_velocity.push(radial_velocity);
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// One sensor's latest cloud with what the consumer needs to interpret it.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorCloud {
    pub sensor_id: String,
    pub kind: SensorKind,
    pub extrinsics: Extrinsics,
    pub cloud: Cloud,
}

/// The clouds of every configured sensor at one capture time; pass the same frame to
/// `World::sense` every step so that the arrays are reused.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorFrame {
    /// Simulation time of the capture (µs since the start of the episode).
    pub time_us: i64,
    pub clouds: Vec<SensorCloud>,
}
