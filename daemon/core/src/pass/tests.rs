//! Tests of the point pass: box counts, non-finite points, corridor candidates and their
//! clustering, radar doppler, and the agreement of the scalar and AVX2 scans.

use super::*;

use crate::geometry::TEST_CAR;
use nalgebra::Isometry3;

fn pass() -> PointPass {
    PointPass::new(TEST_CAR, ZoneParams::default(), CorridorParams::default())
}

fn run(p: &mut PointPass, kind: SensorKind, pts: &[(f32, f32, f32)], rv: &[f32]) -> PassResult {
    let iso = Isometry3::identity();
    let x: Vec<f32> = pts.iter().map(|p| p.0).collect();
    let y: Vec<f32> = pts.iter().map(|p| p.1).collect();
    let z: Vec<f32> = pts.iter().map(|p| p.2).collect();
    p.add_cloud(&CloudView::new(kind, &iso, &x, &y, &z, rv).unwrap())
        .unwrap();
    p.result()
}

#[test]
fn counts_boxes_and_nonfinite() {
    let mut p = pass();
    p.begin(20.0, 0.0); // front box x ∈ [3.7, 67.7], rear x ∈ [-5, -1]
    let r = run(
        &mut p,
        SensorKind::Lidar,
        &[
            (10.0, 0.0, 1.0),
            (67.7, 0.0, 1.0),
            (67.8, 0.0, 1.0),
            (10.0, 0.0, 0.1), // ground
            (-3.0, 0.5, 1.0),
            (f32::NAN, 0.0, 1.0),
            (1.0, f32::INFINITY, 1.0),
            (0.0, 0.0, 0.0), // inside the car footprint: neither box
        ],
        &[],
    );
    assert_eq!(r.front_points, 2);
    assert_eq!(r.rear_points, 1);
    assert_eq!(r.nonfinite_points, 2);
    assert_eq!(r.total_points, 8);
}

#[test]
fn single_outlier_is_skipped() {
    let mut p = pass();
    p.begin(10.0, 0.0);
    let r = run(
        &mut p,
        SensorKind::Lidar,
        &[
            (8.0, 0.0, 1.0),
            (33.7, 0.2, 1.0),
            (33.9, -0.3, 1.2),
            (34.0, 0.0, 0.9),
        ],
        &[],
    );
    let n = r.front_nearest.unwrap();
    assert!((n.range_m - 30.0).abs() < 1e-4, "{n:?}");
    assert_eq!(n.points, 3);
    assert_eq!(n.range_rate_mps, None);
    assert!(r.rear_nearest.is_none());
}

#[test]
fn lone_point_is_no_object_unless_filter_disabled() {
    let mut p = pass();
    p.begin(10.0, 0.0);
    let r = run(&mut p, SensorKind::Lidar, &[(20.0, 0.0, 1.0)], &[]);
    assert!(r.front_nearest.is_none());
    let c = CorridorParams {
        min_cluster_points: 1,
        ..Default::default()
    };
    let mut p = PointPass::new(TEST_CAR, ZoneParams::default(), c);
    p.begin(10.0, 0.0);
    let r = run(&mut p, SensorKind::Lidar, &[(20.0, 0.0, 1.0)], &[]);
    assert!((r.front_nearest.unwrap().range_m - 16.3).abs() < 1e-4);
}

#[test]
fn a_lone_radar_detection_is_an_object_by_default() {
    // A car 50 m ahead seen by radar as one detection with its doppler.
    let mut p = pass();
    p.begin(10.0, 0.0);
    let r = run(&mut p, SensorKind::Radar, &[(50.0, 0.0, 0.5)], &[-10.0]);
    let n = r.front_nearest.expect("one radar detection is an object");
    assert!((n.range_m - 46.3).abs() < 1e-4, "{n:?}");
    assert_eq!(n.points, 1);
    assert!((n.range_rate_mps.unwrap() + 10.0).abs() < 1e-3);
    // A lone LIDAR return nearer than it is still an outlier, the radar car is kept.
    let mut p = pass();
    p.begin(10.0, 0.0);
    run(&mut p, SensorKind::Lidar, &[(20.0, 0.0, 1.0)], &[]);
    let r = run(&mut p, SensorKind::Radar, &[(50.0, 0.0, 0.5)], &[-10.0]);
    assert!((r.front_nearest.unwrap().range_m - 46.3).abs() < 1e-4);
    // Radar that reports several detections per car can ask for two.
    let c = CorridorParams {
        radar_min_cluster_points: 2,
        ..Default::default()
    };
    let mut p = PointPass::new(TEST_CAR, ZoneParams::default(), c);
    p.begin(10.0, 0.0);
    let r = run(&mut p, SensorKind::Radar, &[(50.0, 0.0, 0.5)], &[-10.0]);
    assert!(r.front_nearest.is_none());
    let r = run(&mut p, SensorKind::Radar, &[(50.4, 0.1, 0.6)], &[-10.0]);
    assert_eq!(r.front_nearest.unwrap().points, 2);
}

#[test]
fn outside_corridor_or_too_high_is_ignored() {
    let mut p = pass();
    p.begin(10.0, 0.0);
    let r = run(
        &mut p,
        SensorKind::Lidar,
        &[
            (20.0, 2.0, 1.0),
            (20.0, 2.0, 1.0),
            (20.0, 0.0, 5.0),
            (20.0, 0.0, 5.0),
        ],
        &[],
    );
    assert!(r.front_nearest.is_none());
}

#[test]
fn radar_doppler_gives_range_rate_front_and_rear() {
    let mut p = pass();
    p.begin(10.0, 0.0);
    // Front: two detections closing at 5 m/s, on axis.
    // Rear: radar at the origin also sees two points behind, doppler −3 (approaching)
    // → rear vehicle range shrinking: rate −3.
    let r = run(
        &mut p,
        SensorKind::Radar,
        &[
            (25.0, 0.0, 1.0),
            (25.5, 0.0, 1.0),
            (-11.0, 0.0, 1.0),
            (-11.2, 0.0, 1.0),
        ],
        &[-5.0, -5.0, -3.0, -3.0],
    );
    let f = r.front_nearest.unwrap();
    assert!((f.range_m - 21.3).abs() < 1e-4);
    // The points are slightly above the sensor, so cos < 1 and |rate| ≥ 5.
    let rate = f.range_rate_mps.unwrap();
    assert!(rate < -5.0 && rate > -5.01, "{rate}");
    let b = r.rear_nearest.unwrap();
    assert!((b.range_m - 10.0).abs() < 1e-4);
    let rate = b.range_rate_mps.unwrap();
    assert!(rate < -3.0 && rate > -3.03, "{rate}");
}

#[test]
fn candidates_merge_across_clouds_and_chunks() {
    let mut p = pass();
    p.begin(10.0, 0.0);
    // 1000 far points, then (in a later chunk and a second cloud) a near pair.
    let far: Vec<(f32, f32, f32)> = (0..1000)
        .map(|i| (60.0 + i as f32 * 0.01, 0.0, 1.0))
        .collect();
    run(&mut p, SensorKind::Lidar, &far, &[]);
    assert!((p.result().front_nearest.unwrap().range_m - 56.3).abs() < 1e-3);
    let r = run(
        &mut p,
        SensorKind::Lidar,
        &[(15.0, 0.0, 1.0), (15.2, 0.0, 1.0)],
        &[],
    );
    assert!((r.front_nearest.unwrap().range_m - 11.3).abs() < 1e-4);
    assert_eq!(r.total_points, 1002);
}

/// The dispatched scan (AVX2 on most x86-64 machines) and the baseline build give
/// identical counts and block lists; returns the counts and the front list's length.
fn assert_scans_agree(k: &Kernel, x: &[f32], y: &[f32], z: &[f32]) -> (CloudCounts, usize) {
    let (mut fa, mut ra, mut fb, mut rb) = (
        BlockList::new(),
        BlockList::new(),
        BlockList::new(),
        BlockList::new(),
    );
    let lim = (u32::MAX, u32::MAX);
    let a = scan_cloud(k, x, y, z, lim, (&mut fa, &mut ra));
    let b = scan_cloud_baseline(k, x, y, z, lim, (&mut fb, &mut rb));
    assert_eq!((a.front, a.rear, a.bad), (b.front, b.rear, b.bad));
    assert_eq!((fa.items, fa.len), (fb.items, fb.len));
    assert_eq!((ra.items, ra.len), (rb.items, rb.len));
    (a, fa.len)
}

#[test]
fn baseline_and_dispatched_scans_agree() {
    // The dispatched scan (AVX2 on most x86-64 machines) and the baseline build of
    // the same loop must give identical counts and block lists.
    let mut p = pass();
    p.begin(25.0, 12.0);
    let iso = crate::geometry::Extrinsics {
        x_m: 1.2,
        z_m: 1.7,
        pitch_rad: 0.05,
        yaw_rad: 0.3,
        ..Default::default()
    }
    .vehicle_from_sensor();
    let n = 5000;
    let f = |i: usize, a: f32| ((i as f32 * a).sin() * 43758.547).fract();
    let x: Vec<f32> = (0..n)
        .map(|i| -80.0 + 200.0 * f(i, 12.9898).abs())
        .collect();
    let mut y: Vec<f32> = (0..n).map(|i| 4.0 * f(i, 78.233)).collect();
    let z: Vec<f32> = (0..n).map(|i| -2.0 + 2.0 * f(i, 39.425).abs()).collect();
    y[17] = f32::NAN;
    y[4000] = f32::INFINITY;
    let c = CloudView::new(SensorKind::Lidar, &iso, &x, &y, &z, &[]).unwrap();
    let k = p.kernel(&c);
    let (a, front_blocks) = assert_scans_agree(&k, &x, &y, &z);
    assert_eq!(a.bad, 2);
    assert!(a.front > 0 && a.rear > 0, "{a:?}");
    assert_eq!(front_blocks, CANDIDATES);
    // The small-cloud scan, every length up to one sub-block (tails of 0–7 points
    // after the 8-point steps), keys point by point.
    for n in 0..=SUB {
        let (xs, ys, zs) = (&x[..n], &y[16..16 + n], &z[..n]);
        let (mut ka, mut kb) = (
            SmallKeys {
                front: [0; SUB],
                rear: [0; SUB],
            },
            SmallKeys {
                front: [1; SUB],
                rear: [1; SUB],
            },
        );
        let a = scan_small(&k, xs, ys, zs, &mut ka);
        let b = scan_small_baseline(&k, xs, ys, zs, &mut kb);
        assert_eq!(
            (a.front, a.rear, a.bad),
            (b.front, b.rear, b.bad),
            "n = {n}"
        );
        assert_eq!(ka.front[..n], kb.front[..n], "n = {n}");
        assert_eq!(ka.rear[..n], kb.rear[..n], "n = {n}");
    }
}

#[test]
fn dispatched_scan_agrees_on_faces_and_non_finite_values() {
    // Points exactly on every face, just inside and outside, and NaN / ±∞ in each
    // coordinate: the AVX2 comparisons must treat them as the scalar ones do.
    let mut p = pass();
    p.begin(20.0, 10.0);
    let iso = nalgebra::Isometry3::identity();
    let probe = CloudView::new(SensorKind::Lidar, &iso, &[0.0], &[0.0], &[0.0], &[]).unwrap();
    let k = p.kernel(&probe);
    let xs_faces = [
        k.front_x_m,
        k.front_box_hi_x_m,
        k.front_corr_hi_x_m,
        k.rear_x_m,
        k.rear_box_lo_x_m,
        k.rear_corr_lo_x_m,
        10.0,
        -3.0,
    ];
    let ys_faces = [0.0, k.box_hw_m, -k.box_hw_m, k.corr_hw_m, -k.corr_hw_m];
    let zs_faces = [k.z_lo_m, k.z_hi_m, 1.0];
    let odd = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0];
    let (mut x, mut y, mut z) = (Vec::new(), Vec::new(), Vec::new());
    for &fx in &xs_faces {
        for dx in [-1e-3f32, 0.0, 1e-3] {
            for &fy in &ys_faces {
                for &fz in &zs_faces {
                    x.push(fx + dx);
                    y.push(fy);
                    z.push(fz);
                }
            }
        }
    }
    for &v in &odd {
        for c in 0..3 {
            let mut q = [10.0f32, 0.0, 1.0];
            q[c] = v;
            x.push(q[0]);
            y.push(q[1]);
            z.push(q[2]);
        }
    }
    let (a, _) = assert_scans_agree(&k, &x, &y, &z);
    assert!(a.front > 0 && a.rear > 0 && a.bad == 9, "{a:?}");
    // The small-cloud scans (keys stored) on the same points, a sub-block at a time.
    for ((xs, ys), zs) in x.chunks(SUB).zip(y.chunks(SUB)).zip(z.chunks(SUB)) {
        let mut ka = SmallKeys {
            front: [0; SUB],
            rear: [0; SUB],
        };
        let mut kb = ka.clone();
        let a = scan_small(&k, xs, ys, zs, &mut ka);
        let b = scan_small_baseline(&k, xs, ys, zs, &mut kb);
        let n = xs.len();
        assert_eq!((a.front, a.rear, a.bad), (b.front, b.rear, b.bad));
        assert_eq!(ka.front[..n], kb.front[..n]);
        assert_eq!(ka.rear[..n], kb.rear[..n]);
    }
}

#[test]
fn a_negative_zero_range_is_a_candidate_on_every_path() {
    // A sensor at the front bumper's x (so the bumper is at x = +0 in the loop's
    // frame) and a point whose transformed x is −0: its range is 0, not −0, on the
    // small-cloud path (AVX2 and baseline keys) and the sub-block path alike.
    let g = TEST_CAR;
    let iso = nalgebra::Isometry3::translation(g.front_bumper_x_m, 0.0, 1.5);
    // (−0·1 + (−1)·0) + (−1)·0 = −0.
    let (x, y, z) = ([-0.0f32], [-1.0f32], [-1.0f32]);
    let cloud = CloudView::new(SensorKind::Radar, &iso, &x, &y, &z, &[]).unwrap();
    let k = pass().kernel(&cloud);
    assert_eq!(k.front_x_m.to_bits(), 0.0f32.to_bits());
    assert_eq!(
        k.transform(x[0], y[0], z[0]).0.to_bits(),
        (-0.0f32).to_bits()
    );
    let mut results = Vec::new();
    for small in [true, false] {
        let mut p = pass();
        p.begin(10.0, 0.0);
        p.add_cloud_via(&cloud, small).unwrap();
        results.push(p.result());
    }
    assert_eq!(results[0], results[1]);
    let nearest = results[0]
        .front_nearest
        .expect("the point is a radar object");
    assert_eq!(nearest.range_m.to_bits(), 0.0f32.to_bits());
    let mut keys = SmallKeys {
        front: [1; SUB],
        rear: [1; SUB],
    };
    scan_small_baseline(&k, &x, &y, &z, &mut keys);
    assert_eq!(keys.front[0], 0);
    scan_small(&k, &x, &y, &z, &mut keys);
    assert_eq!(keys.front[0], 0);
}

#[test]
fn small_cloud_path_equals_sub_block_path() {
    // Clouds of up to one sub-block take the key-buffer path; it must give exactly
    // what the sub-block scan and re-scan give, across clouds of one tick (radar with
    // doppler, ties, non-finite points, candidates carried over from a first cloud).
    let iso = crate::geometry::Extrinsics {
        x_m: 3.6,
        z_m: 0.5,
        yaw_rad: 0.02,
        ..Default::default()
    }
    .vehicle_from_sensor();
    let f = |i: usize, a: f32| ((i as f32 * a).sin() * 43758.547).fract();
    for n in [0usize, 1, 7, 64, 127, SUB] {
        let x: Vec<f32> = (0..n)
            .map(|i| -90.0 + 200.0 * f(i, 12.9898).abs())
            .collect();
        let mut y: Vec<f32> = (0..n).map(|i| 3.0 * f(i, 78.233)).collect();
        let z: Vec<f32> = (0..n).map(|i| 1.0 * f(i, 39.425).abs()).collect();
        let v: Vec<f32> = (0..n).map(|i| 10.0 * f(i, 3.17)).collect();
        let mut x = x;
        if n > 5 {
            y[3] = f32::NAN;
            // Points 4 and 5: the same place ahead (a tie among the nearest
            // candidates, kept in point order), different doppler.
            (x[4], y[4], x[5], y[5]) = (5.0, 0.0, 5.0, 0.0);
        }
        let cloud = CloudView::new(SensorKind::Radar, &iso, &x, &y, &z, &v).unwrap();
        let first = CloudView::new(SensorKind::Lidar, &iso, &x, &z, &y, &[]).unwrap();
        let (mut a, mut b) = (pass(), pass());
        for p in [&mut a, &mut b] {
            p.begin(22.0, 9.0);
            p.add_cloud_via(&first, false).unwrap();
        }
        a.add_cloud_via(&cloud, true).unwrap();
        b.add_cloud_via(&cloud, false).unwrap();
        assert_eq!(a.result(), b.result(), "n = {n}");
        // Bit patterns: a lidar candidate's rate is NaN.
        let bits = |c: &Candidates| -> Vec<(u32, u32, bool)> {
            c.items[..c.len]
                .iter()
                .map(|c| (c.range_m.to_bits(), c.rate_mps.to_bits(), c.radar))
                .collect()
        };
        assert_eq!(bits(&a.front), bits(&b.front), "n = {n}");
        assert_eq!(bits(&a.rear), bits(&b.rear), "n = {n}");
        if n >= 64 {
            assert!(
                a.front.len > 0 && a.rear.len > 0,
                "n = {n}: the test must see candidates"
            );
        }
    }
}

#[test]
fn candidate_list_stays_sorted() {
    let mut c = Candidates::new();
    for r in [5.0, 3.0, 9.0, 1.0, 7.0, 2.0, 8.0, 4.0, 6.0, 0.5, 10.0] {
        c.insert(Candidate {
            range_m: r,
            rate_mps: f32::NAN,
            radar: false,
        });
    }
    let got: Vec<f32> = c.items[..c.len].iter().map(|c| c.range_m).collect();
    assert_eq!(got, vec![0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
}
