//! Sensor models (front/rear radar, roof LIDAR), the sensor rig and the reusable point clouds.

pub mod cloud;
pub mod lidar;
pub mod radar;
pub mod rig;
pub mod scene;

pub use cloud::{Cloud, SensorCloud, SensorFrame};
pub use lidar::{LidarModel, LidarParams};
pub use radar::{RadarModel, RadarParams};
pub use rig::{
    default_rig, default_rig_with_lidar, lidar_roof, parse_lidar_resolution, SensorModelSpec,
    SensorSpec,
};
pub use scene::{Scene, SceneBox};
