//! Automotive radar model: points on the visible face of each vehicle inside the field of view
//! and range, with range/azimuth noise, dropouts, occasional stationary clutter and multipath
//! ghosts, and doppler radial velocity (range rate along the ray, + = receding).

use super::cloud::Cloud;
use super::scene::Scene;
use crate::geometry::Extrinsics;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Radar model parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadarParams {
    /// Full horizontal field of view.
    pub fov_deg: f32,
    /// Full vertical field of view.
    pub vfov_deg: f32,
    /// Points further than this are not reported (m).
    pub max_range_m: f32,
    /// Points closer than this are not reported (m).
    pub min_range_m: f32,
    /// Standard deviation of the Gaussian range noise (m).
    pub range_sigma_m: f32,
    /// Standard deviation of the Gaussian azimuth noise (degrees).
    pub azimuth_sigma_deg: f32,
    /// Standard deviation of the Gaussian radial-velocity noise (m/s).
    pub doppler_sigma_mps: f32,
    /// Probability that a target in view yields no detection at all in a scan (1 − the
    /// radar's per-target detection probability).
    pub miss_prob: f64,
    /// Probability that each further face point of a detected target is not reported.
    pub dropout_prob: f64,
    /// Probability per scan of 1–3 clutter points (stationary world returns).
    pub clutter_prob: f64,
    /// Fraction of clutter points from the road surface (manhole covers, joints, debris:
    /// z ≈ 0 in the vehicle frame); the rest come from any height in the beam (guard rails,
    /// signs, bridges).
    pub clutter_ground_fraction: f64,
    /// Probability per reported point of an extra multipath ghost at twice the range.
    pub ghost_prob: f64,
    /// Points per vehicle face at 10 m (fewer further away, at least 1).
    pub points_at_10m: u32,
    /// Upper bound on the points per vehicle face, however close it is.
    pub max_points_per_target: u32,
    /// Mean RCS reported as intensity (dBsm).
    pub rcs_dbsm: f32,
    /// Height band on the vehicle face that reflects (m above ground): bumper to beltline,
    /// where a car's strong radar returns come from.
    pub face_z_min_m: f32,
    /// Top of the reflecting band on the vehicle face (m above ground).
    pub face_z_max_m: f32,
}

impl Default for RadarParams {
    fn default() -> Self {
        RadarParams {
            fov_deg: 60.0,
            vfov_deg: 40.0,
            max_range_m: 150.0,
            min_range_m: 0.3,
            range_sigma_m: 0.10,
            azimuth_sigma_deg: 0.15,
            doppler_sigma_mps: 0.1,
            miss_prob: 0.003,
            dropout_prob: 0.1,
            clutter_prob: 0.1,
            clutter_ground_fraction: 0.8,
            ghost_prob: 0.02,
            points_at_10m: 8,
            max_points_per_target: 10,
            rcs_dbsm: 10.0,
            face_z_min_m: 0.4,
            face_z_max_m: 1.2,
        }
    }
}

/// A mounted radar with its own noise stream.
#[derive(Debug, Clone)]
pub(crate) struct RadarModel {
    params: RadarParams,
    sensor_from_vehicle: Isometry3<f32>,
    origin_v: Point3<f32>,
    rng: StdRng,
    unit: Normal<f32>,
}

impl RadarModel {
    pub fn new(params: RadarParams, extrinsics: &Extrinsics, seed: u64) -> Self {
        RadarModel {
            params,
            sensor_from_vehicle: extrinsics.vehicle_from_sensor().inverse(),
            origin_v: Point3::new(extrinsics.x_m, extrinsics.y_m, extrinsics.z_m),
            rng: StdRng::seed_from_u64(seed),
            unit: Normal::new(0.0, 1.0).expect("unit normal"),
        }
    }

    /// The radar moved to `extrinsics` (its noise stream goes on).
    pub fn remount(&mut self, extrinsics: &Extrinsics) {
        self.sensor_from_vehicle = extrinsics.vehicle_from_sensor().inverse();
        self.origin_v = Point3::new(extrinsics.x_m, extrinsics.y_m, extrinsics.z_m);
    }

    fn n(&mut self) -> f32 {
        self.unit.sample(&mut self.rng)
    }

    /// Fill `out` (cleared first) with one scan of `scene`, in the sensor frame.
    pub fn scan(&mut self, scene: &Scene, out: &mut Cloud) {
        out.clear();
        let p = self.params;
        let half_fov = p.fov_deg.to_radians() * 0.5;
        let half_vfov = p.vfov_deg.to_radians() * 0.5;
        let o = self.origin_v;
        for (i, b) in scene.boxes.iter().enumerate() {
            if b.is_ego {
                continue;
            }
            let face_x = if b.min[0] > o.x {
                b.min[0]
            } else if b.max[0] < o.x {
                b.max[0]
            } else {
                continue;
            };
            let centre = Point3::new(
                face_x,
                0.5 * (b.min[1] + b.max[1]),
                0.5 * (p.face_z_min_m + p.face_z_max_m),
            );
            let r_centre = (centre - o).norm();
            if r_centre > p.max_range_m + 5.0 {
                continue;
            }
            let n_max = ((p.points_at_10m as f32 * 10.0 / r_centre.max(1.0)).round() as u32)
                .clamp(1, p.max_points_per_target);
            let n = self.rng.random_range(1..=n_max);
            let rel_v_s =
                self.sensor_from_vehicle.rotation * Vector3::new(b.rel_velocity_x_mps, 0.0, 0.0);
            let z_hi = p.face_z_max_m.min(b.max[2]);
            if self.rng.random::<f64>() < p.miss_prob {
                continue;
            }
            let mut reported_any = false;
            let (y_mid, half_w) = (0.5 * (b.min[1] + b.max[1]), 0.5 * (b.max[1] - b.min[1]));
            for k in 0..n {
                // The first return is the face's dominant scatterer (plate, bumper beam, axle),
                // near its centre; further returns spread across the whole face.
                let y = if k == 0 {
                    y_mid + (half_w / 3.0 * self.n()).clamp(-half_w, half_w)
                } else {
                    self.rng.random_range(b.min[1]..=b.max[1])
                };
                let z = self.rng.random_range(p.face_z_min_m.min(z_hi)..=z_hi);
                let pv = Point3::new(face_x, y, z);
                let ps = self.sensor_from_vehicle * pv;
                let r = ps.coords.norm();
                if r < p.min_range_m || r > p.max_range_m {
                    continue;
                }
                let az = ps.y.atan2(ps.x);
                let el = (ps.z / r).asin();
                if az.abs() > half_fov || el.abs() > half_vfov {
                    continue;
                }
                if occluded(scene, i, o, pv) {
                    continue;
                }
                // A detected target reports its first visible point; the rest are further
                // returns from the same face, each of which may drop out.
                if reported_any && self.rng.random::<f64>() < p.dropout_prob {
                    continue;
                }
                reported_any = true;
                let rn = r + p.range_sigma_m * self.n();
                let azn = az + p.azimuth_sigma_deg.to_radians() * self.n();
                let rv = rel_v_s.dot(&(ps.coords / r)) + p.doppler_sigma_mps * self.n();
                let intensity = p.rcs_dbsm + 2.0 * self.n();
                let (x, y, z) = polar(rn, azn, el);
                out.push(x, y, z, intensity, rv);
                if self.rng.random::<f64>() < p.ghost_prob && 2.0 * rn <= p.max_range_m {
                    let (gx, gy, gz) = polar(2.0 * rn, azn, el);
                    out.push(gx, gy, gz, intensity - 10.0, 2.0 * rv);
                }
            }
        }
        if self.rng.random::<f64>() < p.clutter_prob {
            let k = self.rng.random_range(1..=3);
            let stationary_s =
                self.sensor_from_vehicle.rotation * Vector3::new(-scene.ego_speed_mps, 0.0, 0.0);
            for _ in 0..k {
                let r = self.rng.random_range(p.min_range_m.max(2.0)..p.max_range_m);
                let az = self.rng.random_range(-half_fov..half_fov);
                let el = if self.rng.random::<f64>() < p.clutter_ground_fraction {
                    // The road under the beam, ± 5 cm.
                    let dz = 0.05 * self.n();
                    self.ground_elevation(r, az, dz)
                } else {
                    self.rng.random_range(-0.05f32..0.05)
                };
                let (x, y, z) = polar(r, az, el);
                let dir = Vector3::new(x, y, z) / r;
                let rv = stationary_s.dot(&dir) + p.doppler_sigma_mps * self.n();
                out.push(x, y, z, p.rcs_dbsm - 15.0 + 3.0 * self.n(), rv);
            }
        }
    }
}

impl RadarModel {
    /// Elevation (sensor frame) at which the ray of range `r` and azimuth `az` meets the road
    /// at height `dz` (vehicle frame), wherever the radar is mounted: a level mount sees the
    /// road at −mount height, a pitched or rolled one on a tilted plane.
    fn ground_elevation(&self, r: f32, az: f32, dz: f32) -> f32 {
        // The vehicle's up axis in the sensor frame.
        let up = self.sensor_from_vehicle.rotation * Vector3::z();
        let c = -self.origin_v.z + dz;
        if up.x == 0.0 && up.y == 0.0 && up.z == 1.0 {
            return (c / r).clamp(-1.0, 1.0).asin();
        }
        // r (up.z sin el + (up.x cos az + up.y sin az) cos el) = c.
        let (a, b) = (up.z, up.x * az.cos() + up.y * az.sin());
        let norm = a.hypot(b);
        (c / (r * norm)).clamp(-1.0, 1.0).asin() - b.atan2(a)
    }
}

fn polar(r: f32, az: f32, el: f32) -> (f32, f32, f32) {
    (
        r * el.cos() * az.cos(),
        r * el.cos() * az.sin(),
        r * el.sin(),
    )
}

/// Whether another (non-ego) box blocks the segment from `o` to the face point `pv` of box `skip`.
fn occluded(scene: &Scene, skip: usize, o: Point3<f32>, pv: Point3<f32>) -> bool {
    let d = pv - o;
    let dist = d.norm();
    let dir = d / dist;
    let o3 = [o.x, o.y, o.z];
    let inv = [1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z];
    scene.boxes.iter().enumerate().any(|(j, b)| {
        j != skip && !b.is_ego && b.ray_entry(o3, inv).is_some_and(|t| t < dist - 0.05)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::rig::default_rig;
    use crate::sensors::scene::SceneBox;

    fn quiet() -> RadarParams {
        RadarParams {
            miss_prob: 0.0,
            dropout_prob: 0.0,
            clutter_prob: 0.0,
            ghost_prob: 0.0,
            ..RadarParams::default()
        }
    }

    fn lead_box(x0: f32, rel_v: f32) -> SceneBox {
        SceneBox {
            min: [x0, -0.9, 0.0],
            max: [x0 + 4.5, 0.9, 1.5],
            rel_velocity_x_mps: rel_v,
            is_ego: false,
        }
    }

    #[test]
    fn front_points_lie_on_the_lead_face_within_noise() {
        let rig = default_rig();
        let ext = rig[0].extrinsics;
        let mut radar = RadarModel::new(quiet(), &ext, 7);
        let scene = Scene {
            boxes: vec![lead_box(30.0, -5.0)],
            ego_speed_mps: 20.0,
        };
        let mut cloud = Cloud::default();
        let mut total = 0;
        for _ in 0..50 {
            radar.scan(&scene, &mut cloud);
            assert!(!cloud.is_empty());
            for k in 0..cloud.len() {
                let pv =
                    ext.vehicle_from_sensor() * Point3::new(cloud.x[k], cloud.y[k], cloud.z[k]);
                // 5 sigma of range noise, azimuth noise lateral at ~26 m.
                assert!((pv.x - 30.0).abs() < 0.5, "x {}", pv.x);
                assert!(
                    pv.y.abs() < 0.9 + 26.2 * 5.0 * 0.3f32.to_radians(),
                    "y {}",
                    pv.y
                );
                assert!(pv.z > 0.15 && pv.z < 1.25, "z {}", pv.z);
                // Closing at 5 m/s along an almost straight ray: doppler about -5 (approaching).
                assert!(
                    (cloud.radial_velocity[k] + 5.0).abs() < 0.6,
                    "rv {}",
                    cloud.radial_velocity[k]
                );
                total += 1;
            }
        }
        assert!(total > 100);
    }

    #[test]
    fn rear_radar_sees_the_follower_face_and_not_the_lead() {
        let rig = default_rig();
        let ext = rig[1].extrinsics;
        let mut radar = RadarModel::new(quiet(), &ext, 3);
        let follower = SceneBox {
            min: [-0.95 - 15.0 - 4.5, -0.9, 0.0],
            max: [-0.95 - 15.0, 0.9, 1.5],
            rel_velocity_x_mps: 3.0, // faster than ego: closing from behind
            is_ego: false,
        };
        let scene = Scene {
            boxes: vec![lead_box(30.0, 0.0), follower],
            ego_speed_mps: 20.0,
        };
        let mut cloud = Cloud::default();
        radar.scan(&scene, &mut cloud);
        assert!(!cloud.is_empty());
        for k in 0..cloud.len() {
            // In the rear radar's own frame the follower is ahead (+x) at ~15 m.
            assert!((cloud.x[k] - 15.0).abs() < 0.6, "x {}", cloud.x[k]);
            assert!((cloud.radial_velocity[k] + 3.0).abs() < 0.6);
        }
    }

    #[test]
    fn nearer_vehicle_occludes_the_one_behind_it() {
        let ext = default_rig()[0].extrinsics;
        let mut radar = RadarModel::new(quiet(), &ext, 1);
        let scene = Scene {
            boxes: vec![lead_box(60.0, 0.0), lead_box(20.0, 0.0)],
            ego_speed_mps: 0.0,
        };
        let mut cloud = Cloud::default();
        for _ in 0..20 {
            radar.scan(&scene, &mut cloud);
            for k in 0..cloud.len() {
                assert!(
                    cloud.x[k] < 20.0,
                    "point behind the occluder at x {}",
                    cloud.x[k]
                );
            }
        }
    }

    #[test]
    fn a_distant_target_is_detected_at_the_detection_probability() {
        // At 90 m the face yields one point: per-point dropout must not decide detection.
        let ext = default_rig()[0].extrinsics;
        let params = RadarParams {
            clutter_prob: 0.0,
            ghost_prob: 0.0,
            ..RadarParams::default()
        };
        let mut radar = RadarModel::new(params, &ext, 11);
        let scene = Scene {
            boxes: vec![lead_box(90.0, 0.0)],
            ego_speed_mps: 25.0,
        };
        let mut cloud = Cloud::default();
        let scans = 4000;
        let mut missed = 0;
        for _ in 0..scans {
            radar.scan(&scene, &mut cloud);
            missed += usize::from(cloud.is_empty());
        }
        let rate = missed as f64 / scans as f64;
        // Binomial(4000, 0.003): mean 12, sd 3.5.
        assert!(rate < 0.008, "missed {missed} of {scans} scans");
        assert!(missed > 0, "miss_prob never applied");
    }

    #[test]
    fn clutter_and_ghosts_appear_when_enabled() {
        let ext = default_rig()[0].extrinsics;
        let params = RadarParams {
            clutter_prob: 1.0,
            ghost_prob: 1.0,
            dropout_prob: 0.0,
            ..RadarParams::default()
        };
        let mut radar = RadarModel::new(params, &ext, 5);
        let scene = Scene {
            boxes: vec![lead_box(20.0, 0.0)],
            ego_speed_mps: 10.0,
        };
        let mut cloud = Cloud::default();
        radar.scan(&scene, &mut cloud);
        let ghosts = (0..cloud.len())
            .filter(|&k| (cloud.x[k] - 2.0 * 16.15).abs() < 1.0)
            .count();
        assert!(ghosts >= 1);
        let off_face = (0..cloud.len())
            .filter(|&k| (cloud.x[k] - 16.15).abs() > 1.0)
            .count();
        assert!(off_face > ghosts, "no clutter");
    }

    /// Ground clutter lies on the road in the vehicle frame however the radar is mounted; a
    /// daemon that assumes the rig's level mount sees the road of a pitched-down radar rise
    /// ahead of it.
    #[test]
    fn ground_clutter_lies_on_the_road_for_a_pitched_down_radar() {
        let rig_ext = default_rig()[0].extrinsics;
        let moved = Extrinsics {
            z_m: rig_ext.z_m + 0.5,
            pitch_rad: 3f32.to_radians(),
            ..rig_ext
        };
        let params = RadarParams {
            clutter_prob: 1.0,
            clutter_ground_fraction: 1.0,
            ..RadarParams::default()
        };
        let scene = Scene {
            boxes: vec![],
            ego_speed_mps: 10.0,
        };
        let (mut risen, mut points) = (0, 0);
        for (ext, rises) in [(rig_ext, false), (moved, true)] {
            let mut radar = RadarModel::new(params, &ext, 9);
            let true_from_sensor = ext.vehicle_from_sensor();
            let assumed_from_sensor = rig_ext.vehicle_from_sensor();
            let mut cloud = Cloud::default();
            for _ in 0..200 {
                radar.scan(&scene, &mut cloud);
                for k in 0..cloud.len() {
                    let ps = Point3::new(cloud.x[k], cloud.y[k], cloud.z[k]);
                    let truth = true_from_sensor * ps;
                    assert!(truth.z.abs() < 0.3, "ground return at z {} m", truth.z);
                    let assumed = assumed_from_sensor * ps;
                    if rises {
                        points += 1;
                        // Beyond 19 m (mount 1 m, 3° down) the road appears above the ground.
                        if assumed.x > 30.0 {
                            assert!(assumed.z > 0.5, "{assumed:?}");
                            risen += 1;
                        }
                    } else {
                        assert!(assumed.z.abs() < 0.3);
                    }
                }
            }
        }
        assert!(points > 200 && risen > 100, "{points} {risen}");
    }
}
