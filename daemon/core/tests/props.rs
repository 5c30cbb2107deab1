//! Property and reference tests of `gvf_core`'s per-tick algorithms: box faces,
//! rotated extrinsics, empty and non-finite clouds, the one-pass kernel against a
//! brute-force reference, RSS against step-by-step integration, features and trackers.

use gvf_core::cloud::{CloudView, SensorKind};
use gvf_core::features::{
    EgoInput, FeatureBuilder, Features, FEATURE_CLIP, FRONT_SCHEMA, REAR_SCHEMA, SPEED_SCHEMA,
};
use gvf_core::geometry::{Extrinsics, VehicleGeometry};
use gvf_core::pass::{PassResult, PointPass, CANDIDATES};
use gvf_core::perception::{Perception, PerceptionParams, PerceptionPipeline};
use gvf_core::rss::{min_safe_distance_m, RssParams};
use gvf_core::tracker::{RangeMeasurement, RangeTracker, TrackerParams};
use gvf_core::zones::{front_box, rear_box, AxisBox, CorridorParams, ZoneParams};
use nalgebra::{Isometry3, Point3};
use proptest::prelude::*;

fn run_pass(
    p: &mut PointPass,
    iso: &Isometry3<f32>,
    x: &[f32],
    y: &[f32],
    z: &[f32],
) -> PassResult {
    let c = CloudView::new(SensorKind::Lidar, iso, x, y, z, &[]).unwrap();
    p.add_cloud(&c).unwrap();
    p.result()
}

fn default_pass(corridor: CorridorParams) -> PointPass {
    PointPass::new(VehicleGeometry::default(), ZoneParams::default(), corridor)
}

/// Smallest f32 greater than `v` (finite `v`).
fn up(v: f32) -> f32 {
    if v == 0.0 {
        f32::from_bits(1)
    } else if v > 0.0 {
        f32::from_bits(v.to_bits() + 1)
    } else {
        f32::from_bits(v.to_bits() - 1)
    }
}

/// Largest f32 smaller than `v` (finite `v`).
fn down(v: f32) -> f32 {
    -up(-v)
}

/// Distance of a point to the nearest face plane of `b` (for keeping random points
/// away from faces where f32 rounding of different transform routes may differ).
fn face_distance(b: &AxisBox, p: &Point3<f32>) -> f32 {
    [
        (p.x - b.min_x_m).abs(),
        (p.x - b.max_x_m).abs(),
        (p.y - b.min_y_m).abs(),
        (p.y - b.max_y_m).abs(),
        (p.z - b.min_z_m).abs(),
        (p.z - b.max_z_m).abs(),
    ]
    .into_iter()
    .fold(f32::INFINITY, f32::min)
}

fn extrinsics() -> impl Strategy<Value = Extrinsics> {
    (
        -5.0f32..5.0,
        -2.0f32..2.0,
        0.0f32..3.0,
        -3.2f32..3.2,
        -1.6f32..1.6,
        -3.2f32..3.2,
    )
        .prop_map(|(x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad)| Extrinsics {
            x_m,
            y_m,
            z_m,
            roll_rad,
            pitch_rad,
            yaw_rad,
        })
}

/// Reference nearest-object rule: all corridor ranges sorted, first K kept, first
/// candidate with enough neighbours within the tolerance.
fn reference_nearest(ranges: &mut [f32], c: &CorridorParams) -> Option<f32> {
    ranges.sort_by(f32::total_cmp);
    let kept = &ranges[..ranges.len().min(CANDIDATES)];
    let need = (c.min_cluster_points.max(1) as usize).min(CANDIDATES);
    (0..kept.len()).find_map(|i| {
        let n = kept[i..]
            .iter()
            .take_while(|&&r| r - kept[i] <= c.cluster_tolerance_m)
            .count();
        (n >= need).then_some(kept[i])
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Faces are inclusive: a point exactly on any face of either box is inside; one
    /// ulp outside is outside (identity extrinsics, so coordinates are exact).
    #[test]
    fn box_faces_are_inclusive(
        v in 0.0f32..45.0,
        vr in 0.0f32..45.0,
        u in 0.0f32..1.0,
        w in 0.0f32..1.0,
        face in 0usize..6,
        rear in any::<bool>(),
    ) {
        let g = VehicleGeometry::default();
        let zp = ZoneParams::default();
        let b = if rear { rear_box(&g, &zp, vr) } else { front_box(&g, &zp, v) };
        let lerp = |a: f32, b: f32, t: f32| (a + (b - a) * t).clamp(a, b);
        let mut on = [
            lerp(b.min_x_m, b.max_x_m, u),
            lerp(b.min_y_m, b.max_y_m, w),
            lerp(b.min_z_m, b.max_z_m, u * w),
        ];
        let mut off = on;
        let (axis, is_max) = (face / 2, face % 2 == 1);
        let (lo, hi) = [(b.min_x_m, b.max_x_m), (b.min_y_m, b.max_y_m), (b.min_z_m, b.max_z_m)][axis];
        on[axis] = if is_max { hi } else { lo };
        off[axis] = if is_max { up(hi) } else { down(lo) };
        let iso = Isometry3::identity();
        let mut p = default_pass(CorridorParams::default());
        p.begin(v, vr);
        let r = run_pass(&mut p, &iso, &[on[0], off[0]], &[on[1], off[1]], &[on[2], off[2]]);
        let (n, other) = if rear { (r.rear_points, r.front_points) } else { (r.front_points, r.rear_points) };
        prop_assert_eq!(n, 1, "on {:?} off {:?} box {:?}", on, off, b);
        prop_assert_eq!(other, 0);
        prop_assert_eq!(r.nonfinite_points, 0);
    }

    /// A vehicle-frame point moved into a rotated/translated sensor frame and passed
    /// with that sensor's extrinsics lands in the same box, and its corridor range
    /// is preserved.
    #[test]
    fn rotated_extrinsics_preserve_boxes_and_ranges(
        e in extrinsics(),
        v in 0.0f32..40.0,
        pts in prop::collection::vec((-60.0f32..80.0, -3.0f32..3.0, -0.5f32..3.0), 1..40),
    ) {
        let iso = e.vehicle_from_sensor();
        let inv = iso.inverse();
        let corridor = CorridorParams { min_cluster_points: 1, ..Default::default() };
        let mut p = default_pass(corridor);
        p.begin(v, 0.0);
        let fb = front_box(&VehicleGeometry::default(), &ZoneParams::default(), v);
        let rb = rear_box(&VehicleGeometry::default(), &ZoneParams::default(), 0.0);
        let pts: Vec<Point3<f32>> = pts
            .into_iter()
            .map(|(x, y, z)| Point3::new(x, y, z))
            .filter(|q| face_distance(&fb, q) > 1e-3 && face_distance(&rb, q) > 1e-3)
            .filter(|q| (q.y.abs() - corridor.half_width_m).abs() > 1e-3)
            .collect();
        let sensor: Vec<Point3<f32>> = pts.iter().map(|q| inv * q).collect();
        let xs: Vec<f32> = sensor.iter().map(|q| q.x).collect();
        let ys: Vec<f32> = sensor.iter().map(|q| q.y).collect();
        let zs: Vec<f32> = sensor.iter().map(|q| q.z).collect();
        let r = run_pass(&mut p, &iso, &xs, &ys, &zs);
        let ef = pts.iter().filter(|q| fb.contains(q.x, q.y, q.z)).count() as u32;
        let er = pts.iter().filter(|q| rb.contains(q.x, q.y, q.z)).count() as u32;
        prop_assert_eq!(r.front_points, ef);
        prop_assert_eq!(r.rear_points, er);
        let g = VehicleGeometry::default();
        let in_corr = |q: &Point3<f32>| q.y.abs() <= corridor.half_width_m && q.z >= fb.min_z_m && q.z <= fb.max_z_m;
        let near_front = pts.iter().filter(|q| in_corr(q) && q.x >= g.front_bumper_x_m + 1e-3)
            .map(|q| q.x - g.front_bumper_x_m).fold(f32::INFINITY, f32::min);
        match r.front_nearest {
            Some(n) => prop_assert!((n.range_m - near_front).abs() < 1e-3, "{:?} vs {}", n, near_front),
            None => prop_assert!(near_front.is_infinite()),
        }
        let near_rear = pts.iter().filter(|q| in_corr(q) && q.x <= g.rear_bumper_x_m - 1e-3)
            .map(|q| g.rear_bumper_x_m - q.x).fold(f32::INFINITY, f32::min);
        match r.rear_nearest {
            Some(n) => prop_assert!((n.range_m - near_rear).abs() < 1e-3, "{:?} vs {}", n, near_rear),
            None => prop_assert!(near_rear.is_infinite()),
        }
    }

    /// Empty clouds (any number of them) give zero counts, safe cumulants, no objects.
    #[test]
    fn empty_clouds_are_safe(v in -5.0f32..60.0, n in 0usize..4) {
        let iso = Isometry3::identity();
        let clouds: Vec<CloudView<'_>> = (0..n)
            .map(|_| CloudView::new(SensorKind::Radar, &iso, &[], &[], &[], &[]).unwrap())
            .collect();
        let mut pp = PerceptionPipeline::new(PerceptionParams::default());
        let mut out = Perception::default();
        pp.process(1_000, v, &clouds, &mut out).unwrap();
        prop_assert_eq!(out.front_points, 0);
        prop_assert_eq!(out.rear_points, 0);
        prop_assert_eq!(out.total_points, 0);
        prop_assert_eq!(out.clouds, n as u32);
        prop_assert!(out.front_safe && out.rear_safe);
        prop_assert!(out.front_range_m.is_none() && out.rear_range_m.is_none());
        prop_assert_eq!(out.front_box_length_m, 4.0 + v.max(0.0) * 3.0);
    }

    /// NaN/Inf points are counted and ignored: the result equals that of the cloud
    /// with those points removed.
    #[test]
    fn nonfinite_points_are_counted_and_ignored(
        e in extrinsics(),
        pts in prop::collection::vec((-30.0f32..60.0, -2.5f32..2.5, 0.0f32..2.5, 0u8..8), 0..600),
    ) {
        let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
        let iso = e.vehicle_from_sensor();
        let (mut x, mut y, mut z) = (vec![], vec![], vec![]);
        let (mut cx, mut cy, mut cz) = (vec![], vec![], vec![]);
        let mut expected_bad = 0;
        for (px, py, pz, k) in pts {
            let (mut a, mut b, mut c) = (px, py, pz);
            match k {
                0 => a = bad[(px.to_bits() % 3) as usize],
                1 => b = bad[(py.to_bits() % 3) as usize],
                2 => { c = f32::NAN; a = f32::INFINITY; }
                _ => { cx.push(px); cy.push(py); cz.push(pz); }
            }
            expected_bad += (k < 3) as u32;
            x.push(a); y.push(b); z.push(c);
        }
        let mut p1 = default_pass(CorridorParams::default());
        p1.begin(15.0, 5.0);
        let r1 = run_pass(&mut p1, &iso, &x, &y, &z);
        let mut p2 = default_pass(CorridorParams::default());
        p2.begin(15.0, 5.0);
        let r2 = run_pass(&mut p2, &iso, &cx, &cy, &cz);
        prop_assert_eq!(r1.nonfinite_points, expected_bad);
        prop_assert_eq!(r2.nonfinite_points, 0);
        prop_assert_eq!(r1.front_points, r2.front_points);
        prop_assert_eq!(r1.rear_points, r2.rear_points);
        prop_assert_eq!(r1.front_nearest, r2.front_nearest);
        prop_assert_eq!(r1.rear_nearest, r2.rear_nearest);
        prop_assert_eq!(r1.total_points, x.len() as u32);
    }

}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The vectorised chunked pass equals a brute-force per-point reference (counts,
    /// nearest objects with the outlier rule), across chunk boundaries and clouds.
    #[test]
    fn pass_matches_brute_force(
        e in extrinsics(),
        v in 0.0f32..40.0,
        vr in 0.0f32..40.0,
        min_pts in 1u32..4,
        split in 0usize..2000,
        pts in prop::collection::vec((-120.0f32..160.0, -4.0f32..4.0, -1.0f32..3.0), 0..2000),
    ) {
        let g = VehicleGeometry::default();
        let zp = ZoneParams::default();
        let corridor = CorridorParams { min_cluster_points: min_pts, ..Default::default() };
        let iso = e.vehicle_from_sensor();
        let inv = iso.inverse();
        let fb = front_box(&g, &zp, v);
        let rb = rear_box(&g, &zp, vr);
        let veh: Vec<Point3<f32>> = pts
            .into_iter()
            .map(|(x, y, z)| Point3::new(x, y, z))
            .filter(|q| face_distance(&fb, q) > 1e-3 && face_distance(&rb, q) > 1e-3)
            .filter(|q| (q.y.abs() - corridor.half_width_m).abs() > 1e-3)
            .filter(|q| (q.x - (g.front_bumper_x_m + corridor.max_range_m)).abs() > 1e-3)
            .filter(|q| (q.x - (g.rear_bumper_x_m - corridor.max_range_m)).abs() > 1e-3)
            .collect();
        let s: Vec<Point3<f32>> = veh.iter().map(|q| inv * q).collect();
        let split = split.min(s.len());
        let mut p = PointPass::new(g, zp, corridor);
        p.begin(v, vr);
        for part in [&s[..split], &s[split..]] {
            let xs: Vec<f32> = part.iter().map(|q| q.x).collect();
            let ys: Vec<f32> = part.iter().map(|q| q.y).collect();
            let zs: Vec<f32> = part.iter().map(|q| q.z).collect();
            run_pass(&mut p, &iso, &xs, &ys, &zs);
        }
        let r = p.result();
        prop_assert_eq!(r.front_points, veh.iter().filter(|q| fb.contains(q.x, q.y, q.z)).count() as u32);
        prop_assert_eq!(r.rear_points, veh.iter().filter(|q| rb.contains(q.x, q.y, q.z)).count() as u32);
        let in_corr = |q: &&Point3<f32>| q.y.abs() <= corridor.half_width_m && q.z >= fb.min_z_m && q.z <= fb.max_z_m;
        let mut fr: Vec<f32> = veh.iter().filter(in_corr)
            .filter(|q| q.x >= g.front_bumper_x_m && q.x <= g.front_bumper_x_m + corridor.max_range_m)
            .map(|q| q.x - g.front_bumper_x_m).collect();
        let mut rr: Vec<f32> = veh.iter().filter(in_corr)
            .filter(|q| q.x <= g.rear_bumper_x_m && q.x >= g.rear_bumper_x_m - corridor.max_range_m)
            .map(|q| g.rear_bumper_x_m - q.x).collect();
        // Ranges within rounding of the cluster tolerance could flip the rule; the
        // reference uses the same f32 values, so allow only tiny range differences.
        let ef = reference_nearest(&mut fr, &corridor);
        let er = reference_nearest(&mut rr, &corridor);
        let close = |a: Option<f32>, b: Option<f32>| match (a, b) {
            (Some(a), Some(b)) => (a - b).abs() < 2e-3,
            (None, None) => true,
            _ => false,
        };
        prop_assert!(close(r.front_nearest.map(|n| n.range_m), ef), "{:?} vs {:?}", r.front_nearest, ef);
        prop_assert!(close(r.rear_nearest.map(|n| n.range_m), er), "{:?} vs {:?}", r.rear_nearest, er);
    }

    /// Features are finite and clipped for any perception (including NaN), and
    /// overwriting the action changes exactly the declared column.
    #[test]
    fn features_are_bounded_and_action_is_one_column(
        fr in prop::option::of(-10.0f32..400.0),
        rate in prop::num::f32::ANY,
        speed in prop::num::f32::ANY,
        accel in -20.0f32..20.0,
        a0 in 0.0f32..40.0,
        a1 in -100.0f32..100.0,
    ) {
        let per = Perception {
            front_range_m: fr,
            front_range_rate_mps: rate,
            rear_range_m: fr.map(|r| r * 0.5),
            rear_range_rate_mps: -rate,
            rear_vehicle_speed_mps: speed,
            front_box_length_m: 4.0 + 3.0 * speed.clamp(0.0, 50.0),
            rear_box_length_m: 4.0,
            ..Default::default()
        };
        let mut b = FeatureBuilder::new();
        let mut f = Features::default();
        let ego = EgoInput { speed_mps: speed, accel_mps2: accel };
        b.process(&per, &ego, a0, &mut f);
        b.process(&per, &ego, a0, &mut f);
        for v in f.front.iter().chain(&f.rear).chain(&f.speed) {
            prop_assert!(v.is_finite() && v.abs() <= FEATURE_CLIP, "{:?}", f);
        }
        let before = f;
        f.set_action(a1);
        for (s, now, was) in [
            (&FRONT_SCHEMA, &f.front[..], &before.front[..]),
            (&REAR_SCHEMA, &f.rear[..], &before.rear[..]),
            (&SPEED_SCHEMA, &f.speed[..], &before.speed[..]),
        ] {
            for i in 0..s.len() {
                if i == s.action_index {
                    prop_assert_eq!(now[i], s.normalise_action(a1));
                } else {
                    prop_assert_eq!(now[i].to_bits(), was[i].to_bits());
                }
            }
        }
    }

    /// Trackers stay finite under arbitrary clutter and dropouts, and a track never
    /// outlives `max_coast_s` without an accepted measurement.
    #[test]
    fn tracker_is_finite_and_respects_coast_limit(
        seq in prop::collection::vec(prop::option::of((0.0f32..150.0, prop::option::of(-40.0f32..40.0))), 1..200),
    ) {
        let params = TrackerParams::default();
        let mut t = RangeTracker::new(params);
        let mut last_accept_us: Option<i64> = None;
        for (k, m) in seq.iter().enumerate() {
            let now = k as i64 * 50_000;
            let meas = m.map(|(r, rr)| RangeMeasurement { range_m: r, range_rate_mps: rr });
            let e = t.process(now, meas.as_ref());
            if let Some(e) = e {
                prop_assert!(e.range_m.is_finite() && e.range_rate_mps.is_finite());
                prop_assert!(e.range_std_m.is_finite() && e.range_std_m >= 0.0);
                if !e.coasting { last_accept_us = Some(now); }
                let since = (now - last_accept_us.unwrap()) as f32 * 1e-6;
                prop_assert!(since <= params.max_coast_s + 1e-6);
                prop_assert!((e.since_update_s - since).abs() < 1e-4);
            }
        }
    }
}

/// Reference RSS distance: integrate both cars step by step (exact kinematics per
/// step, f64) — the rear car accelerates for ρ, then brakes at b_min to a stop; the
/// front car brakes at b_max to a stop; the distance is the difference of the
/// distances travelled.
fn rss_by_integration(vr: f64, vf: f64, p: &RssParams) -> f64 {
    let dt: f64 = 1e-2;
    let rho = p.response_time_s as f64;
    let (mut t, mut xr, mut v) = (0.0f64, 0.0f64, vr);
    loop {
        let a = if t < rho - 1e-12 {
            p.max_accel_mps2 as f64
        } else {
            -(p.min_brake_mps2 as f64)
        };
        if a < 0.0 && v <= 0.0 {
            break;
        }
        let h = if t < rho - 1e-12 {
            dt.min(rho - t)
        } else if a < 0.0 {
            dt.min(v / -a)
        } else {
            dt
        };
        xr += v * h + 0.5 * a * h * h;
        v += a * h;
        t += h;
    }
    let (mut xf, mut w) = (0.0f64, vf);
    let b = p.max_brake_mps2 as f64;
    while w > 0.0 {
        let h = dt.min(w / b);
        xf += w * h - 0.5 * b * h * h;
        w -= b * h;
    }
    (xr - xf).max(0.0)
}

#[test]
fn rss_matches_integration_over_grid() {
    let mut checked = 0;
    for &rho in &[0.2f32, 0.5, 1.0, 2.0] {
        for &amax in &[0.5f32, 2.0, 3.5] {
            for &bmin in &[2.0f32, 4.0, 6.0] {
                for &bmax in &[6.0f32, 8.0, 10.0] {
                    let p = RssParams {
                        response_time_s: rho,
                        max_accel_mps2: amax,
                        min_brake_mps2: bmin,
                        max_brake_mps2: bmax,
                    };
                    for vr in (0..=40).step_by(5) {
                        for vf in (0..=40).step_by(5) {
                            let d = min_safe_distance_m(vr as f32, vf as f32, &p) as f64;
                            let r = rss_by_integration(vr as f64, vf as f64, &p);
                            assert!((d - r).abs() <= 1e-3 * r.max(1.0), "rho {rho} a {amax} bmin {bmin} bmax {bmax} vr {vr} vf {vf}: {d} vs {r}");
                            checked += 1;
                        }
                    }
                }
            }
        }
    }
    assert_eq!(checked, 4 * 3 * 3 * 3 * 81);
}

/// Hand-computed scenario through the whole pipeline: ego at 20 m/s, a vehicle
/// 30 m ahead (lidar points on its back), 10 m behind a car closing at 5 m/s seen by
/// a rear-facing radar.
#[test]
fn hand_computed_pipeline_example() {
    let lidar = Extrinsics {
        x_m: 1.5,
        z_m: 1.6,
        ..Default::default()
    }
    .vehicle_from_sensor();
    let radar = Extrinsics {
        x_m: -1.0,
        z_m: 0.5,
        yaw_rad: std::f32::consts::PI,
        ..Default::default()
    }
    .vehicle_from_sensor();
    // Lead vehicle back at x = 3.7 + 30 = 33.7 (vehicle frame) → sensor x = 32.2, z from 0.4..1.4 → sensor z −1.2..−0.2.
    let lx = [32.2f32, 32.2, 32.25, 32.3, 10.0];
    let ly = [-0.5f32, 0.0, 0.5, 0.2, 0.0];
    let lz = [-1.2f32, -0.7, -0.2, -1.0, -1.59]; // last: ground return at z = 0.01
                                                 // Rear car front at x = −1 − 10 = −11 → radar sensor x = 10 (facing backwards).
    let rx = [10.0f32, 10.2];
    let ry = [0.3f32, -0.3];
    let rz = [0.3f32, 0.4];
    let rv = [-5.0f32, -5.0];
    // The car the positions above assume: front bumper at +3.7 m, rear bumper at −1.0 m.
    let geometry = VehicleGeometry {
        length_m: 4.7,
        width_m: 1.85,
        height_m: 1.5,
        front_bumper_x_m: 3.7,
        rear_bumper_x_m: -1.0,
    };
    let mut pp = PerceptionPipeline::new(PerceptionParams {
        geometry,
        ..PerceptionParams::default()
    });
    let mut out = Perception::default();
    // One tick at `t_us`: the same lidar scan, the rear car's radar returns at `rx`.
    let mut scan = |t_us: i64, rx: &[f32], out: &mut Perception| {
        let clouds = [
            CloudView::new(SensorKind::Lidar, &lidar, &lx, &ly, &lz, &[]).unwrap(),
            CloudView::new(SensorKind::Radar, &radar, rx, &ry, &rz, &rv).unwrap(),
        ];
        pp.process(t_us, 20.0, &clouds, out).unwrap();
    };
    scan(0, &rx, &mut out);
    assert_eq!(out.front_box_length_m, 64.0);
    assert_eq!(out.front_points, 4); // the ground return is below the clearance
    assert!(!out.front_safe);
    // First sight of both objects: their tracks are tentative (confirm_hits = 2), not reported.
    assert_eq!(out.front_range_m, None);
    assert_eq!(out.rear_range_m, None);
    // No rear track existed when the rear box was sized: h_r = d_min = 4 m, the car
    // at 10 m is outside it.
    assert!(!out.rear_tracked);
    assert_eq!(out.rear_box_length_m, 4.0);
    assert_eq!(out.rear_points, 0);
    // Second scan, 50 ms later: both tracks confirmed. The rear car closed 0.25 m.
    let rx2 = [9.75f32, 9.95];
    scan(50_000, &rx2, &mut out);
    assert!((out.front_range_m.unwrap() - 30.0).abs() < 1e-4);
    assert!((out.rear_range_m.unwrap() - 9.75).abs() < 0.05, "{out:?}");
    assert!((out.rear_range_rate_mps + 5.0).abs() < 0.05, "{out:?}");
    assert!((out.rear_closing_speed_mps - 5.0).abs() < 0.05);
    assert!((out.rear_vehicle_speed_mps - 25.0).abs() < 0.05);
    // The rear box was sized before this scan's update, from the then tentative track.
    assert_eq!(out.rear_box_length_m, 4.0);
    // Third scan: the rear box is sized from v_r ≈ 25 m/s: h_r ≈ 79 m.
    let rx3 = [9.5f32, 9.7];
    scan(100_000, &rx3, &mut out);
    assert!(out.rear_tracked);
    assert!((out.rear_box_length_m - 79.0).abs() < 0.2, "{out:?}");
    assert_eq!(out.rear_points, 2);
    assert!(!out.rear_safe);
}
