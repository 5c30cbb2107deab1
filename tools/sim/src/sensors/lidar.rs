//! Spinning LIDAR model: ray casting against vehicle boxes (slab test) and the ground plane
//! (closed form), `beams` × `columns` rays per scan with precomputed directions and per-column
//! azimuth culling of the boxes; range noise; returns beyond range and self-hits dropped.

use super::cloud::Cloud;
use super::scene::Scene;
use crate::geometry::Extrinsics;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::f32::consts::{PI, TAU};

/// LIDAR model parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarParams {
    /// Number of beams (rays per column, stacked in elevation).
    pub beams: usize,
    /// Number of columns per revolution (rays per beam, evenly spaced in azimuth over 360°).
    pub columns: usize,
    /// Elevation of the lowest and highest beam (evenly spaced in between).
    pub elevation_min_deg: f32,
    /// Elevation of the highest beam above the sensor's x-y plane (degrees).
    pub elevation_max_deg: f32,
    /// Hits further than this are dropped (m).
    pub max_range_m: f32,
    /// Hits closer than this are dropped (m).
    pub min_range_m: f32,
    /// Standard deviation of the Gaussian range noise (m).
    pub range_sigma_m: f32,
    /// Probability that a return is lost.
    pub dropout_prob: f32,
}

impl Default for LidarParams {
    fn default() -> Self {
        LidarParams {
            beams: 32,
            columns: 1024,
            elevation_min_deg: -25.0,
            elevation_max_deg: 15.0,
            max_range_m: 120.0,
            min_range_m: 0.5,
            range_sigma_m: 0.02,
            dropout_prob: 0.0,
        }
    }
}

/// A mounted LIDAR with precomputed rays and its own noise stream.
#[derive(Debug, Clone)]
pub(crate) struct LidarModel {
    params: LidarParams,
    /// Sensor origin in the vehicle frame.
    origin_v: [f32; 3],
    /// Ray directions in the sensor frame (output) and vehicle frame (casting), column-major:
    /// index = column * beams + beam.
    dir_s: Vec<[f32; 3]>,
    dir_v: Vec<[f32; 3]>,
    inv_v: Vec<[f32; 3]>,
    /// Vehicle-frame azimuth of each column (of its horizontal projection, mean over beams).
    col_az_v: Vec<f32>,
    /// Half the spread of vehicle-frame azimuths within a column (non-zero for a tilted mount).
    col_az_half_spread: Vec<f32>,
    candidates: Vec<usize>,
    box_az: Vec<(f32, f32, f32, bool)>,
    rng: StdRng,
    unit: Normal<f32>,
}

fn wrap_pi(a: f32) -> f32 {
    let mut a = (a + PI) % TAU;
    if a < 0.0 {
        a += TAU;
    }
    a - PI
}

impl LidarModel {
    pub fn new(params: LidarParams, extrinsics: &Extrinsics, seed: u64) -> Self {
        let iso = extrinsics.vehicle_from_sensor();
        let t = iso.translation.vector;
        let n = params.beams * params.columns;
        let mut dir_s = Vec::with_capacity(n);
        let mut dir_v = Vec::with_capacity(n);
        let mut inv_v = Vec::with_capacity(n);
        let mut col_az_v = Vec::with_capacity(params.columns);
        let mut col_az_half_spread = Vec::with_capacity(params.columns);
        for c in 0..params.columns {
            let az = -PI + TAU * (c as f32 + 0.5) / params.columns as f32;
            let mut az_min = f32::INFINITY;
            let mut az_max = f32::NEG_INFINITY;
            let mut ref_az = None;
            for b in 0..params.beams {
                let el = if params.beams == 1 {
                    0.5 * (params.elevation_min_deg + params.elevation_max_deg)
                } else {
                    params.elevation_min_deg
                        + (params.elevation_max_deg - params.elevation_min_deg) * b as f32
                            / (params.beams - 1) as f32
                }
                .to_radians();
                let ds = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let dv = iso.rotation * ds;
                dir_s.push([ds.x, ds.y, ds.z]);
                dir_v.push([dv.x, dv.y, dv.z]);
                inv_v.push([1.0 / dv.x, 1.0 / dv.y, 1.0 / dv.z]);
                let a = dv.y.atan2(dv.x);
                let r = *ref_az.get_or_insert(a);
                let rel = wrap_pi(a - r);
                az_min = az_min.min(rel);
                az_max = az_max.max(rel);
            }
            let r = ref_az.unwrap_or(0.0);
            col_az_v.push(wrap_pi(r + 0.5 * (az_min + az_max)));
            col_az_half_spread.push(0.5 * (az_max - az_min));
        }
        LidarModel {
            params,
            origin_v: [t.x, t.y, t.z],
            dir_s,
            dir_v,
            inv_v,
            col_az_v,
            col_az_half_spread,
            candidates: Vec::with_capacity(16),
            box_az: Vec::with_capacity(16),
            rng: StdRng::seed_from_u64(seed),
            unit: Normal::new(0.0, 1.0).expect("unit normal"),
        }
    }

    /// Rays per scan.
    pub fn rays(&self) -> usize {
        self.dir_s.len()
    }

    /// Fill `out` (cleared first) with one scan of `scene`, in the sensor frame.
    pub fn scan(&mut self, scene: &Scene, out: &mut Cloud) {
        out.clear();
        out.reserve(self.rays());
        let p = self.params;
        let o = self.origin_v;
        // Azimuth interval of each box as seen from the sensor: (centre, lo, hi, contains origin).
        self.box_az.clear();
        for b in &scene.boxes {
            let inside =
                o[0] >= b.min[0] && o[0] <= b.max[0] && o[1] >= b.min[1] && o[1] <= b.max[1];
            let cx = 0.5 * (b.min[0] + b.max[0]) - o[0];
            let cy = 0.5 * (b.min[1] + b.max[1]) - o[1];
            let centre = cy.atan2(cx);
            let mut lo = 0.0f32;
            let mut hi = 0.0f32;
            for (x, y) in [
                (b.min[0], b.min[1]),
                (b.min[0], b.max[1]),
                (b.max[0], b.min[1]),
                (b.max[0], b.max[1]),
            ] {
                let rel = wrap_pi((y - o[1]).atan2(x - o[0]) - centre);
                lo = lo.min(rel);
                hi = hi.max(rel);
            }
            self.box_az.push((centre, lo, hi, inside));
        }
        let col_margin = PI / p.columns as f32;
        let ground_ok = o[2] > 0.0;
        for c in 0..p.columns {
            self.candidates.clear();
            let az = self.col_az_v[c];
            let spread = self.col_az_half_spread[c] + col_margin;
            for (i, &(centre, lo, hi, inside)) in self.box_az.iter().enumerate() {
                let rel = wrap_pi(az - centre);
                if inside || (rel >= lo - spread && rel <= hi + spread) {
                    self.candidates.push(i);
                }
            }
            let base = c * p.beams;
            for k in base..base + p.beams {
                let dv = self.dir_v[k];
                let mut t_hit = f32::INFINITY;
                let mut hit_box: Option<usize> = None;
                if ground_ok && dv[2] < 0.0 {
                    t_hit = -o[2] / dv[2];
                }
                for &i in &self.candidates {
                    if let Some(t) = scene.boxes[i].ray_entry(o, self.inv_v[k]) {
                        if t < t_hit {
                            t_hit = t;
                            hit_box = Some(i);
                        }
                    }
                }
                if !t_hit.is_finite() || t_hit > p.max_range_m || t_hit < p.min_range_m {
                    continue;
                }
                let intensity = match hit_box {
                    Some(i) if scene.boxes[i].is_ego => continue,
                    Some(_) => 0.6,
                    None => 0.1,
                };
                if p.dropout_prob > 0.0 && self.rng.random::<f32>() < p.dropout_prob {
                    continue;
                }
                let r = t_hit + p.range_sigma_m * self.unit.sample(&mut self.rng);
                let ds = self.dir_s[k];
                out.push(ds[0] * r, ds[1] * r, ds[2] * r, intensity, 0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::rig::lidar_roof;
    use crate::sensors::rig::SensorModelSpec;
    use crate::sensors::scene::SceneBox;
    use nalgebra::Point3;

    fn model(beams: usize, cols: usize, sigma: f32) -> (LidarModel, Extrinsics) {
        let spec = lidar_roof(beams, cols);
        let SensorModelSpec::Lidar(mut p) = spec.model else {
            unreachable!()
        };
        p.range_sigma_m = sigma;
        (LidarModel::new(p, &spec.extrinsics, 11), spec.extrinsics)
    }

    #[test]
    fn ground_returns_lie_on_the_ground_at_the_geometric_range() {
        let (mut lidar, ext) = model(16, 256, 0.0);
        let scene = Scene::default();
        let mut cloud = Cloud::default();
        lidar.scan(&scene, &mut cloud);
        assert!(!cloud.is_empty());
        let h = ext.z_m;
        for k in 0..cloud.len() {
            let ps = Point3::new(cloud.x[k], cloud.y[k], cloud.z[k]);
            let pv = ext.vehicle_from_sensor() * ps;
            assert!(pv.z.abs() < 1e-3, "ground z {}", pv.z);
            // Horizontal distance = h / tan(-elevation).
            let el = (ps.z / ps.coords.norm()).asin();
            let horiz = (ps.x * ps.x + ps.y * ps.y).sqrt();
            assert!((horiz - h / (-el).tan()).abs() < 1e-2 * horiz.max(1.0));
        }
        // Upward beams give nothing without objects: every return is a downward beam.
        assert!(cloud.z.iter().all(|&z| z < 0.0));
    }

    #[test]
    fn vehicle_returns_land_on_the_box_face() {
        let (mut lidar, ext) = model(32, 1024, 0.0);
        let lead = SceneBox {
            min: [20.0, -0.9, 0.0],
            max: [24.5, 0.9, 1.5],
            rel_velocity_x_mps: 0.0,
            is_ego: false,
        };
        let scene = Scene {
            boxes: vec![lead],
            ego_speed_mps: 0.0,
        };
        let mut cloud = Cloud::default();
        lidar.scan(&scene, &mut cloud);
        let mut on_face = 0;
        for k in 0..cloud.len() {
            let pv = ext.vehicle_from_sensor() * Point3::new(cloud.x[k], cloud.y[k], cloud.z[k]);
            if cloud.intensity[k] > 0.5 {
                assert!((pv.x - 20.0).abs() < 1e-3, "vehicle x {}", pv.x);
                assert!(pv.y.abs() <= 0.9 + 1e-3 && pv.z >= -1e-3 && pv.z <= 1.5 + 1e-3);
                on_face += 1;
            } else {
                assert!(pv.z.abs() < 1e-3);
                // No ground return from behind the box (it is shadowed).
                let shadow = pv.x > 20.0 && pv.y.abs() < 0.5 * pv.x / 20.0 * 0.9 && pv.x < 60.0;
                assert!(!shadow, "ground return in the shadow at {pv:?}");
            }
        }
        // Face spans ~5.1° of azimuth at 18.6 m → ~14 columns × several beams.
        assert!(on_face > 30, "{on_face}");
    }

    #[test]
    fn culling_matches_brute_force() {
        let (mut lidar, _) = model(16, 512, 0.0);
        let boxes = vec![
            SceneBox {
                min: [8.0, -0.9, 0.0],
                max: [12.0, 0.9, 1.5],
                rel_velocity_x_mps: 0.0,
                is_ego: false,
            },
            SceneBox {
                min: [-20.0, -0.9, 0.0],
                max: [-15.5, 0.9, 1.6],
                rel_velocity_x_mps: 0.0,
                is_ego: false,
            },
            SceneBox {
                min: [-0.95, -0.925, 0.0],
                max: [3.85, 0.925, 1.5],
                rel_velocity_x_mps: 0.0,
                is_ego: true,
            },
        ];
        let scene = Scene {
            boxes: boxes.clone(),
            ego_speed_mps: 0.0,
        };
        let mut culled = Cloud::default();
        lidar.scan(&scene, &mut culled);
        // Brute force: every ray against every box.
        let mut brute = 0usize;
        for k in 0..lidar.rays() {
            let dv = lidar.dir_v[k];
            let mut t = if dv[2] < 0.0 {
                -lidar.origin_v[2] / dv[2]
            } else {
                f32::INFINITY
            };
            let mut ego = false;
            for b in &boxes {
                if let Some(tb) = b.ray_entry(lidar.origin_v, lidar.inv_v[k]) {
                    if tb < t {
                        t = tb;
                        ego = b.is_ego;
                    }
                }
            }
            if (0.5..=120.0).contains(&t) && !ego {
                brute += 1;
            }
        }
        assert_eq!(culled.len(), brute);
        assert!(culled.intensity.iter().filter(|&&i| i > 0.5).count() > 20);
    }
}
