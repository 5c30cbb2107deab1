//! Sensor models (front/rear radar, roof LIDAR), the sensor rig and the reusable point clouds.

pub mod cloud;
pub mod lidar;
pub mod radar;
pub mod rig;
pub(crate) mod scene;

pub use cloud::{Cloud, SensorCloud, SensorFrame};
pub(crate) use lidar::LidarModel;
pub use lidar::LidarParams;
pub(crate) use radar::RadarModel;
pub use radar::RadarParams;
pub use rig::{
    default_rig, default_rig_with_lidar, lidar_roof, parse_lidar_resolution, SensorModelSpec,
    SensorSpec,
};
