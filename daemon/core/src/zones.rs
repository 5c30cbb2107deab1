//! Safety zones (boxes) of the paper's cumulants and the lane corridor.
//!
//! Front box (Graves et al. 2019, eq. 1–2): x ∈ [front_bumper, front_bumper + h_f],
//! h_f = d_min + v·τ; rear box: x ∈ [rear_bumper − h_r, rear_bumper],
//! h_r = d_min + v_r·τ with v_r the rear vehicle's speed; both |y| ≤ width/2 +
//! lateral margin and z ∈ [ground clearance, height + height margin].
//! **All faces are inclusive** (closed boxes): a point exactly on a face is
//! inside. NaN coordinates are never inside (every comparison is false).

use serde::{Deserialize, Serialize};

use crate::geometry::VehicleGeometry;

/// Parameters of the safety zones and cumulants.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZoneParams {
    /// Desired headway τ, seconds (paper: 3.0).
    pub tau_s: f32,
    /// Stand-still distance d_min, metres (paper: 4.0).
    pub d_min_m: f32,
    /// Front threshold β_f: c_f = 0 if front_points > β_f (paper: 0).
    pub beta_front: u32,
    /// Rear threshold β_r: c_r = 0 if rear_points > β_r.
    pub beta_rear: u32,
    /// Added to each side of the vehicle's half width, metres.
    pub lateral_margin_m: f32,
    /// Boxes start this high above the ground so ground returns do not count, metres.
    pub ground_clearance_m: f32,
    /// Added above the vehicle height, metres.
    pub height_margin_m: f32,
}

impl Default for ZoneParams {
    fn default() -> Self {
        Self {
            tau_s: 3.0,
            d_min_m: 4.0,
            beta_front: 0,
            beta_rear: 0,
            lateral_margin_m: 0.25,
            ground_clearance_m: 0.3,
            height_margin_m: 0.3,
        }
    }
}

impl ZoneParams {
    /// Headway length d_min + max(v, 0)·τ for a speed in m/s (non-finite speed → d_min).
    #[inline]
    pub fn headway_m(&self, speed_mps: f32) -> f32 {
        let v = if speed_mps.is_finite() {
            speed_mps.max(0.0)
        } else {
            0.0
        };
        self.d_min_m + v * self.tau_s
    }
}

/// Lane corridor in which the nearest front and rear objects are searched.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CorridorParams {
    /// |y| ≤ this (inclusive), metres. Default 1.75 (half of a 3.5 m lane).
    pub half_width_m: f32,
    /// Objects farther than this from the bumper are ignored, metres.
    pub max_range_m: f32,
    /// Points whose bumper ranges differ by at most this belong to one object, metres.
    pub cluster_tolerance_m: f32,
    /// An object needs at least this many points within `cluster_tolerance_m`
    /// (single returns are treated as outliers; 1 disables the filter; values above
    /// [`crate::pass::CANDIDATES`] = 8 act as 8).
    pub min_cluster_points: u32,
    /// ... or at least this many radar detections there. Default 1: a radar sees a car
    /// 50 m away as one detection, and the tracker gates radar clutter. Raise it for a
    /// radar that reports several detections per vehicle at every range.
    pub radar_min_cluster_points: u32,
}

impl Default for CorridorParams {
    fn default() -> Self {
        Self {
            half_width_m: 1.75,
            max_range_m: 150.0,
            cluster_tolerance_m: 1.0,
            min_cluster_points: 2,
            radar_min_cluster_points: 1,
        }
    }
}

/// Axis-aligned box in the vehicle frame with inclusive faces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisBox {
    /// Lower x face, metres.
    pub min_x_m: f32,
    /// Upper x face, metres.
    pub max_x_m: f32,
    /// Lower y face, metres.
    pub min_y_m: f32,
    /// Upper y face, metres.
    pub max_y_m: f32,
    /// Lower z face, metres.
    pub min_z_m: f32,
    /// Upper z face, metres.
    pub max_z_m: f32,
}

impl AxisBox {
    /// Inclusive containment test (false for NaN).
    #[inline(always)]
    pub fn contains(&self, x: f32, y: f32, z: f32) -> bool {
        (x >= self.min_x_m)
            & (x <= self.max_x_m)
            & (y >= self.min_y_m)
            & (y <= self.max_y_m)
            & (z >= self.min_z_m)
            & (z <= self.max_z_m)
    }

    /// Length along x, metres.
    pub fn length_x_m(&self) -> f32 {
        self.max_x_m - self.min_x_m
    }
}

/// Lateral half width of both boxes, metres.
pub fn box_half_width_m(g: &VehicleGeometry, p: &ZoneParams) -> f32 {
    0.5 * g.width_m + p.lateral_margin_m
}

/// Front safety box for ego speed `ego_speed_mps` (h_f = d_min + v·τ).
pub fn front_box(g: &VehicleGeometry, p: &ZoneParams, ego_speed_mps: f32) -> AxisBox {
    let hw = box_half_width_m(g, p);
    AxisBox {
        min_x_m: g.front_bumper_x_m,
        max_x_m: g.front_bumper_x_m + p.headway_m(ego_speed_mps),
        min_y_m: -hw,
        max_y_m: hw,
        min_z_m: p.ground_clearance_m,
        max_z_m: g.height_m + p.height_margin_m,
    }
}

/// Rear safety box for the rear vehicle's absolute speed `rear_vehicle_speed_mps`
/// (h_r = d_min + v_r·τ; pass 0 when no rear vehicle is tracked → h_r = d_min).
pub fn rear_box(g: &VehicleGeometry, p: &ZoneParams, rear_vehicle_speed_mps: f32) -> AxisBox {
    let hw = box_half_width_m(g, p);
    AxisBox {
        min_x_m: g.rear_bumper_x_m - p.headway_m(rear_vehicle_speed_mps),
        max_x_m: g.rear_bumper_x_m,
        min_y_m: -hw,
        max_y_m: hw,
        min_z_m: p.ground_clearance_m,
        max_z_m: g.height_m + p.height_margin_m,
    }
}

/// Cumulant c = 1 (safe) unless `points > beta`.
#[inline]
pub fn safe_cumulant(points: u32, beta: u32) -> bool {
    points <= beta
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::geometry::TEST_CAR;

    #[test]
    fn paper_example_20_mps_gives_64_m() {
        let p = ZoneParams::default();
        assert_eq!(p.headway_m(20.0), 64.0);
        let g = TEST_CAR;
        let b = front_box(&g, &p, 20.0);
        assert_eq!(b.min_x_m, 3.7);
        assert!((b.length_x_m() - 64.0).abs() < 1e-4);
        assert_eq!(b.max_y_m, 0.925 + 0.25);
        assert_eq!(b.min_z_m, 0.3);
        assert_eq!(b.max_z_m, 1.8);
    }

    #[test]
    fn rear_box_without_track_is_d_min() {
        let g = TEST_CAR;
        let p = ZoneParams::default();
        let b = rear_box(&g, &p, 0.0);
        assert_eq!(b.max_x_m, -1.0);
        assert_eq!(b.min_x_m, -5.0);
        let b = rear_box(&g, &p, 30.0);
        assert_eq!(b.min_x_m, -1.0 - 94.0);
    }

    #[test]
    fn negative_or_nan_speed_gives_d_min() {
        let p = ZoneParams::default();
        assert_eq!(p.headway_m(-5.0), 4.0);
        assert_eq!(p.headway_m(f32::NAN), 4.0);
    }

    #[test]
    fn faces_are_inclusive_and_nan_is_outside() {
        let b = front_box(&TEST_CAR, &ZoneParams::default(), 0.0);
        assert!(b.contains(b.min_x_m, b.min_y_m, b.min_z_m));
        assert!(b.contains(b.max_x_m, b.max_y_m, b.max_z_m));
        assert!(!b.contains(b.max_x_m + 1e-3, 0.0, 1.0));
        assert!(!b.contains(f32::NAN, 0.0, 1.0));
    }

    #[test]
    fn cumulant_threshold() {
        assert!(safe_cumulant(0, 0));
        assert!(!safe_cumulant(1, 0));
        assert!(safe_cumulant(3, 3));
        assert!(!safe_cumulant(4, 3));
    }
}
