//! The pure conversions to Foxglove's well-known messages: a `point_cloud_t` moved into the
//! vehicle frame as a `foxglove.PointCloud`, the safety boxes and the ego as
//! `foxglove.SceneUpdate` cubes, and the frame tree as `foxglove.FrameTransforms`.

use foxglove::messages::packed_element_field::NumericType;
use foxglove::messages::{
    Color, CubePrimitive, FrameTransform, FrameTransforms, KeyValuePair, PackedElementField,
    PointCloud, Pose, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
};
use gvf_core::geometry::VehicleGeometry;
use gvf_core::zones::{box_half_width_m, ZoneParams};
use gvf_core::SensorKind;
use nalgebra::{Isometry3, Point3, UnitQuaternion};

/// The vehicle frame (REP-103 `base_link`).
pub const VEHICLE_FRAME: &str = "base_link";
/// The fixed frame the ego moves in, dead-reckoned from `ego_state_t`.
pub const ODOM_FRAME: &str = "odom";

/// Bytes per point of the exported clouds: x, y, z, intensity, radial_velocity as f32.
pub const POINT_STRIDE: u32 = 20;

/// What the conversions need to know about the vehicle: the configured sensors' mountings,
/// its body and the safety boxes' cross-section (the daemon's configuration).
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// Configured sensors: id, kind, vehicle_from_sensor.
    pub sensors: Vec<(String, SensorKind, Isometry3<f32>)>,
    /// The ego body in `base_link`.
    pub geometry: VehicleGeometry,
    /// The safety boxes' parameters (width and height; their lengths come from
    /// `safety_state_t`).
    pub zones: ZoneParams,
}

impl Rig {
    /// The mounting of the sensor `id` of `kind` (`None`: not configured).
    pub fn vehicle_from_sensor(&self, id: &str, kind: i8) -> Option<&Isometry3<f32>> {
        self.sensors
            .iter()
            .find(|(i, k, _)| i == id && *k as i8 == kind)
            .map(|(_, _, iso)| iso)
    }
}

/// A Foxglove timestamp from µs since the epoch (negative and out-of-range times clamp).
pub fn timestamp(utime_us: i64) -> Timestamp {
    let ns = log_time_ns(utime_us);
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

/// A log time in ns from µs since the epoch (negative times become 0).
pub fn log_time_ns(utime_us: i64) -> u64 {
    u64::try_from(utime_us).unwrap_or(0).saturating_mul(1000)
}

fn vec3(x: f32, y: f32, z: f32) -> Vector3 {
    Vector3 {
        x: f64::from(x),
        y: f64::from(y),
        z: f64::from(z),
    }
}

fn quat(q: &UnitQuaternion<f32>) -> Quaternion {
    Quaternion {
        x: f64::from(q.i),
        y: f64::from(q.j),
        z: f64::from(q.k),
        w: f64::from(q.w),
    }
}

fn identity_pose() -> Pose {
    Pose {
        position: Some(vec3(0.0, 0.0, 0.0)),
        orientation: Some(quat(&UnitQuaternion::identity())),
    }
}

/// The cloud's points (as many as `num_points` and every array hold) as packed little-endian
/// f32 x, y, z, intensity, radial_velocity, moved by `vehicle_from_sensor` (x, y, z only;
/// `None`: left in the sensor's frame). `data` is cleared first and reused.
pub fn pack_points(
    cloud: &msg_types::PointCloud,
    vehicle_from_sensor: Option<&Isometry3<f32>>,
    data: &mut Vec<u8>,
) -> usize {
    let n = usize::try_from(cloud.num_points)
        .unwrap_or(0)
        .min(cloud.x.len())
        .min(cloud.y.len())
        .min(cloud.z.len())
        .min(cloud.intensity.len())
        .min(cloud.radial_velocity.len());
    data.clear();
    data.reserve(n * POINT_STRIDE as usize);
    for i in 0..n {
        let p = Point3::new(cloud.x[i], cloud.y[i], cloud.z[i]);
        let p = vehicle_from_sensor.map_or(p, |iso| iso * p);
        for v in [p.x, p.y, p.z, cloud.intensity[i], cloud.radial_velocity[i]] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    n
}

/// A `foxglove.PointCloud` of packed points (see [`pack_points`]) in `frame_id`.
pub fn point_cloud(utime_us: i64, frame_id: &str, data: Vec<u8>) -> PointCloud {
    let field = |name: &str, i: u32| PackedElementField {
        name: name.to_string(),
        offset: 4 * i,
        r#type: NumericType::Float32 as i32,
    };
    PointCloud {
        timestamp: Some(timestamp(utime_us)),
        frame_id: frame_id.to_string(),
        pose: Some(identity_pose()),
        point_stride: POINT_STRIDE,
        fields: vec![
            field("x", 0),
            field("y", 1),
            field("z", 2),
            field("intensity", 3),
            field("radial_velocity", 4),
        ],
        data: data.into(),
    }
}

/// A cube entity in the vehicle frame spanning x `[min_x, min_x + length_x]` (the size is
/// `length_x` exactly), y `[-half_width, half_width]`, z `[min_z, max_z]`.
fn cube_entity(
    utime_us: i64,
    id: &str,
    (min_x, length_x): (f32, f32),
    half_width: f32,
    (min_z, max_z): (f32, f32),
    color: Color,
    metadata: Vec<KeyValuePair>,
) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(utime_us)),
        frame_id: VEHICLE_FRAME.to_string(),
        id: id.to_string(),
        frame_locked: true,
        metadata,
        cubes: vec![CubePrimitive {
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: f64::from(min_x) + 0.5 * f64::from(length_x),
                    y: 0.0,
                    z: 0.5 * f64::from(min_z + max_z),
                }),
                orientation: Some(quat(&UnitQuaternion::identity())),
            }),
            size: Some(vec3(length_x, 2.0 * half_width, max_z - min_z)),
            color: Some(color),
        }],
        ..Default::default()
    }
}

/// Translucent green for a safe (unoccupied) box, red for an occupied one.
pub fn occupancy_color(safe: bool) -> Color {
    if safe {
        Color {
            r: 0.1,
            g: 0.8,
            b: 0.2,
            a: 0.3,
        }
    } else {
        Color {
            r: 0.9,
            g: 0.1,
            b: 0.1,
            a: 0.5,
        }
    }
}

fn kv(key: &str, value: impl ToString) -> KeyValuePair {
    KeyValuePair {
        key: key.to_string(),
        value: value.to_string(),
    }
}

/// The front and rear safety boxes of one tick as cubes in `base_link`: the front box from
/// the front bumper forward `front_box_length_m`, the rear one from the rear bumper back
/// `rear_box_length_m`, the width and height of the rig's boxes, coloured by occupancy.
pub fn safety_boxes(rig: &Rig, s: &msg_types::SafetyState) -> SceneUpdate {
    let g = &rig.geometry;
    let hw = box_half_width_m(g, &rig.zones);
    let z = (
        rig.zones.ground_clearance_m,
        g.height_m + rig.zones.height_margin_m,
    );
    let entity = |id: &str, min_x: f32, length_m: f32, safe: i8, points: i32| {
        cube_entity(
            s.utime,
            id,
            (min_x, length_m),
            hw,
            z,
            occupancy_color(safe != 0),
            vec![
                kv("points", points),
                kv("safe", safe),
                kv("length_m", length_m),
            ],
        )
    };
    let front = entity(
        "front_box",
        g.front_bumper_x_m,
        s.front_box_length_m,
        s.front_safe,
        s.front_points,
    );
    let rear = entity(
        "rear_box",
        g.rear_bumper_x_m - s.rear_box_length_m,
        s.rear_box_length_m,
        s.rear_safe,
        s.rear_points,
    );
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![front, rear],
    }
}

/// The ego body as a grey cube in `base_link`.
pub fn ego_body(rig: &Rig, utime_us: i64) -> SceneUpdate {
    let g = &rig.geometry;
    let color = Color {
        r: 0.6,
        g: 0.6,
        b: 0.65,
        a: 0.9,
    };
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![cube_entity(
            utime_us,
            "ego",
            (g.rear_bumper_x_m, g.front_bumper_x_m - g.rear_bumper_x_m),
            0.5 * g.width_m,
            (0.0, g.height_m),
            color,
            Vec::new(),
        )],
    }
}

/// The ego's planar pose in `odom`, integrated from its speed and yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeadReckoning {
    x_m: f64,
    y_m: f64,
    yaw_rad: f64,
    last_utime_us: Option<i64>,
}

impl DeadReckoning {
    /// Advances to `ego`'s time with its speed and yaw rate (a step back in time, or a gap
    /// over 1 s, does not move the ego) and returns the pose.
    pub fn update(&mut self, ego: &msg_types::EgoState) -> Isometry3<f32> {
        if let Some(last) = self.last_utime_us {
            let dt_s = (ego.utime - last) as f64 * 1e-6;
            if dt_s > 0.0 && dt_s <= 1.0 && ego.speed_mps.is_finite() {
                let yaw_rate = if ego.yaw_rate_rps.is_finite() {
                    ego.yaw_rate_rps
                } else {
                    0.0
                };
                let mid = self.yaw_rad + 0.5 * yaw_rate * dt_s;
                self.x_m += ego.speed_mps * dt_s * mid.cos();
                self.y_m += ego.speed_mps * dt_s * mid.sin();
                self.yaw_rad += yaw_rate * dt_s;
            }
        }
        self.last_utime_us = Some(ego.utime);
        Isometry3::new(
            nalgebra::Vector3::new(self.x_m as f32, self.y_m as f32, 0.0),
            nalgebra::Vector3::new(0.0, 0.0, self.yaw_rad as f32),
        )
    }
}

fn transform(utime_us: i64, parent: &str, child: &str, iso: &Isometry3<f32>) -> FrameTransform {
    let t = iso.translation.vector;
    FrameTransform {
        timestamp: Some(timestamp(utime_us)),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(vec3(t.x, t.y, t.z)),
        rotation: Some(quat(&iso.rotation)),
    }
}

/// `odom` → `base_link` (the ego's pose) and `base_link` → each configured sensor.
pub fn frame_transforms(
    rig: &Rig,
    utime_us: i64,
    odom_from_vehicle: &Isometry3<f32>,
) -> FrameTransforms {
    let mut transforms = vec![transform(
        utime_us,
        ODOM_FRAME,
        VEHICLE_FRAME,
        odom_from_vehicle,
    )];
    for (id, _, iso) in &rig.sensors {
        transforms.push(transform(utime_us, VEHICLE_FRAME, id, iso));
    }
    FrameTransforms { transforms }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gvf_core::geometry::PASSENGER_CAR;

    fn rig() -> Rig {
        Rig {
            sensors: vec![(
                "radar_rear".into(),
                SensorKind::Radar,
                Isometry3::new(
                    nalgebra::Vector3::new(-0.95, 0.0, 0.5),
                    nalgebra::Vector3::new(0.0, 0.0, std::f32::consts::PI),
                ),
            )],
            geometry: PASSENGER_CAR,
            zones: ZoneParams::default(),
        }
    }

    #[test]
    fn points_are_moved_into_the_vehicle_frame() {
        let cloud = msg_types::PointCloud {
            num_points: 2,
            x: vec![10.0, 1.0],
            y: vec![0.0, 2.0],
            z: vec![0.0, 0.0],
            intensity: vec![1.0, 2.0],
            radial_velocity: vec![-3.0, 4.0],
            ..Default::default()
        };
        let r = rig();
        let mut data = Vec::new();
        let n = pack_points(&cloud, r.vehicle_from_sensor("radar_rear", 1), &mut data);
        assert_eq!(n, 2);
        assert_eq!(data.len(), 40);
        let f = |i: usize| f32::from_le_bytes(data[4 * i..4 * i + 4].try_into().unwrap());
        // 10 m ahead of a sensor looking backwards at x = -0.95: x = -10.95.
        assert!((f(0) + 10.95).abs() < 1e-5 && f(1).abs() < 1e-5 && (f(2) - 0.5).abs() < 1e-6);
        assert_eq!((f(3), f(4)), (1.0, -3.0));
        assert!((f(5) + 1.95).abs() < 1e-5 && (f(6) + 2.0).abs() < 1e-5);
        assert!(
            r.vehicle_from_sensor("radar_rear", 0).is_none(),
            "kind counts"
        );
    }

    #[test]
    fn a_short_array_limits_the_points() {
        let cloud = msg_types::PointCloud {
            num_points: 3,
            x: vec![1.0; 3],
            y: vec![1.0; 3],
            z: vec![1.0; 2],
            intensity: vec![0.0; 3],
            radial_velocity: vec![0.0; 3],
            ..Default::default()
        };
        let mut data = Vec::new();
        assert_eq!(pack_points(&cloud, None, &mut data), 2);
    }

    #[test]
    fn boxes_have_the_safety_states_lengths_and_occupancy_colours() {
        let s = msg_types::SafetyState {
            front_box_length_m: 30.0,
            rear_box_length_m: 4.0,
            front_safe: 0,
            rear_safe: 1,
            ..Default::default()
        };
        let u = safety_boxes(&rig(), &s);
        let front = &u.entities[0].cubes[0];
        assert_eq!(front.size.as_ref().unwrap().x, 30.0);
        let px = front.pose.as_ref().unwrap().position.as_ref().unwrap().x;
        assert!((px - (3.85 + 15.0)).abs() < 1e-5);
        assert_eq!(front.color, Some(occupancy_color(false)));
        let rear = &u.entities[1].cubes[0];
        assert_eq!(rear.size.as_ref().unwrap().x, 4.0);
        assert_eq!(rear.color, Some(occupancy_color(true)));
    }

    #[test]
    fn dead_reckoning_follows_speed_and_yaw_rate() {
        let mut d = DeadReckoning::default();
        let ego = |utime, yaw_rate_rps| msg_types::EgoState {
            utime,
            speed_mps: 10.0,
            yaw_rate_rps,
            ..Default::default()
        };
        d.update(&ego(0, 0.0));
        let p = d.update(&ego(1_000_000, 0.0));
        assert!((p.translation.x - 10.0).abs() < 1e-4 && p.translation.y.abs() < 1e-6);
        let p = d.update(&ego(1_000_000 + 5_000_000, 0.0));
        assert!((p.translation.x - 10.0).abs() < 1e-4, "a gap does not move");
        assert_eq!(timestamp(1_500_000).total_nanos(), 1_500_000_000);
        assert_eq!(log_time_ns(-5), 0);
    }
}
