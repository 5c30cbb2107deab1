//! World-level behaviour: delayed reactions, collisions, determinism, hand-computed physics.

use gvf_sim::scenario::ScenarioSpec;
use gvf_sim::sensors::{default_rig_with_lidar, SensorFrame};
use gvf_sim::world::STEP_US;
use gvf_sim::{CollisionKind, EgoCommand, World};

fn spec(name: &str, kv: &[(&str, &str)]) -> ScenarioSpec {
    let mut s = ScenarioSpec::named(name).unwrap();
    for (k, v) in kv {
        s.set(k, v).unwrap();
    }
    s
}

#[test]
fn rear_vehicle_reacts_to_ego_braking_only_after_its_delay() {
    // No lead; rear driver settled at the IDM equilibrium gap behind the ego at 20 m/s.
    let base = spec(
        "follow-and-stop",
        &[
            ("lead_present", "0"),
            ("ego_speed_mps", "20"),
            ("rear_speed_mps", "20"),
        ],
    );
    let probe = World::new(&base, 4);
    let rear = probe.vehicles().last().unwrap().clone();
    let gap = gvf_sim::idm::equilibrium_gap_m(20.0, &rear.idm);
    let s = spec(
        "follow-and-stop",
        &[
            ("lead_present", "0"),
            ("ego_speed_mps", "20"),
            ("rear_speed_mps", "20"),
            ("rear_gap_m", &gap.to_string()),
        ],
    );
    let mut w = World::new(&s, 4);
    let delay_us = (rear.reaction_delay_s * 1e6) as i64;
    // Cruise for 2 s at exactly 20 m/s (ego without resistance effects: target 20).
    for _ in 0..40 {
        w.step(EgoCommand::TargetSpeed(20.0));
        let a = w.vehicles().last().unwrap().accel_mps2;
        assert!(a.abs() < 1e-6, "not settled: {a}");
    }
    let brake_at = w.time_us();
    let mut first_reaction_us = None;
    while w.time_us() < brake_at + delay_us + 2_000_000 {
        w.step(EgoCommand::ThrottleBrake {
            throttle: 0.0,
            brake: 1.0,
        });
        let a = w.vehicles().last().unwrap().accel_mps2;
        // Any change of its acceleration is a reaction (it sat at exactly ~0 while settled).
        if a.abs() > 1e-6 && first_reaction_us.is_none() {
            first_reaction_us = Some(w.time_us() - brake_at);
        }
    }
    let reaction = first_reaction_us.expect("the rear driver never reacted");
    assert!(
        reaction >= delay_us,
        "reacted after {reaction} µs, delay {delay_us} µs"
    );
    assert!(
        reaction <= delay_us + 2 * STEP_US,
        "reacted late: {reaction} µs vs {delay_us} µs"
    );
    // And it really brakes afterwards.
    assert!(w.vehicles().last().unwrap().accel_mps2 < -1.0);
}

#[test]
fn world_stopping_distance_matches_v2_over_2a() {
    let s = spec(
        "emergency-stop",
        &[
            ("no_traffic", "1"),
            ("ego_speed_mps", "25"),
            ("ego_max_jerk_mps3", "1e9"),
            ("ego_max_decel_mps2", "5"),
        ],
    );
    let mut w = World::new(&s, 1);
    // Target speed 0 with a lag of 0.6 s: demand (0 - v)/0.6 saturates at -5 m/s² until v = 3 m/s,
    // then decays exponentially until v = 0.3 m/s, where the standstill brake (0.5 m/s²) takes over.
    let x0 = w.ego().position_m;
    while w.ego().speed_mps > 0.0 {
        w.step(EgoCommand::TargetSpeed(0.0));
    }
    let d = w.ego().position_m - x0;
    // (625 - 9)/10 = 61.6 m, then 0.6·(3 - 0.3) = 1.62 m, then 0.3²/(2·0.5) = 0.09 m.
    assert!(
        (d - (61.6 + 1.62 + 0.09)).abs() < 0.05,
        "stopping distance {d}"
    );
}

#[test]
fn emergency_stop_without_braking_ends_in_a_front_collision() {
    let mut w = World::new(&spec("emergency-stop", &[]), 3);
    let gap0 = w.truth().lead.unwrap().gap_m;
    let mut steps = 0;
    let r = loop {
        let r = w.step(EgoCommand::TargetSpeed(100.0 / 3.6));
        steps += 1;
        if r.done {
            break r;
        }
    };
    assert_eq!(r.collision, Some(CollisionKind::Front));
    // 150 m at ~27.8 m/s: about 5.4 s.
    let t = steps as f64 * 0.05;
    assert!(
        (t - gap0 / (100.0 / 3.6)).abs() < 0.2,
        "collision after {t} s"
    );
    // Further steps do nothing.
    let before = w.time_us();
    assert!(w.step(EgoCommand::TargetSpeed(0.0)).done);
    assert_eq!(w.time_us(), before);
}

#[test]
fn hard_braking_in_front_of_a_tailgater_can_end_in_a_rear_collision() {
    let s = spec(
        "follow-and-stop",
        &[
            ("lead_present", "0"),
            ("rear_driver", "slow"),
            ("rear_gap_m", "6"),
            ("ego_speed_mps", "27"),
        ],
    );
    let mut w = World::new(&s, 2);
    let r = loop {
        let r = w.step(EgoCommand::ThrottleBrake {
            throttle: 0.0,
            brake: 1.0,
        });
        if r.done {
            break r;
        }
    };
    assert_eq!(r.collision, Some(CollisionKind::Rear));
}

#[test]
fn no_traffic_flag_removes_every_other_vehicle() {
    for name in [
        "emergency-stop",
        "follow-and-stop",
        "rear-approach",
        "stop-and-go",
        "random",
    ] {
        let w = World::new(&spec(name, &[("no_traffic", "1")]), 9);
        assert!(w.vehicles().is_empty());
        assert!(w.truth().lead.is_none() && w.truth().rear.is_none());
    }
    // Every scenario has a rear vehicle by default.
    for name in [
        "emergency-stop",
        "follow-and-stop",
        "rear-approach",
        "stop-and-go",
    ] {
        assert!(
            World::new(&spec(name, &[]), 9).truth().rear.is_some(),
            "{name}"
        );
    }
}

fn trace(seed: u64, lidar: bool) -> (Vec<(i64, u64, u64)>, Vec<f32>) {
    let rig = if lidar {
        default_rig_with_lidar(8, 64)
    } else {
        gvf_sim::sensors::default_rig()
    };
    let mut w = World::with_rig(&spec("random", &[("duration_s", "20")]), seed, rig);
    let mut frame = SensorFrame::default();
    let mut out = Vec::new();
    let mut pts = Vec::new();
    let mut k = 0u64;
    while !w
        .step(EgoCommand::TargetSpeed(15.0 + (k % 40) as f64 * 0.2))
        .done
    {
        k += 1;
        let t = w.truth();
        out.push((
            t.time_us,
            t.ego_position_m.to_bits(),
            t.rear.map_or(0, |r| r.gap_m.to_bits()),
        ));
        w.sense(&mut frame);
        pts.extend_from_slice(&frame.clouds[0].cloud.x);
    }
    (out, pts)
}

#[test]
fn same_seed_same_world_and_sensing_does_not_change_traffic() {
    let (a, pa) = trace(5, false);
    let (b, pb) = trace(5, false);
    assert_eq!(a, b);
    assert_eq!(pa, pb);
    let (c, _) = trace(6, false);
    assert_ne!(a, c);
    // Adding a LIDAR changes neither traffic nor the radar stream.
    let (d, pd) = trace(5, true);
    assert_eq!(a, d);
    assert_eq!(pa, pd);
}

#[test]
fn a_moved_front_sensor_is_mounted_where_the_parameters_say() {
    let mut nominal = World::new(&spec("follow-and-stop", &[]), 1);
    let mut moved = World::new(
        &spec(
            "follow-and-stop",
            &[
                ("front_sensor_raise_m", "0.5"),
                ("front_sensor_pitch_down_deg", "3"),
            ],
        ),
        1,
    );
    let (a, b) = (nominal.rig(), moved.rig());
    assert!((b[0].extrinsics.z_m - a[0].extrinsics.z_m - 0.5).abs() < 1e-6);
    assert!((b[0].extrinsics.pitch_rad - 3f32.to_radians()).abs() < 1e-6);
    // The rear radar is untouched.
    assert_eq!(a[1], b[1]);
    // The lead's returns, in the tilted sensor frame, come from higher up than the nominal
    // mounting sees them: a point ahead at range r lies r·sin(3°) above the sensor's x axis.
    let (mut fa, mut fb) = (SensorFrame::default(), SensorFrame::default());
    nominal.sense(&mut fa);
    moved.sense(&mut fb);
    let mean_z = |f: &SensorFrame| {
        let c = &f.clouds[0].cloud;
        c.z.iter().sum::<f32>() / c.z.len().max(1) as f32
    };
    assert!(!fb.clouds[0].cloud.z.is_empty());
    assert!(
        mean_z(&fb) > mean_z(&fa) + 1.0,
        "{} vs {}",
        mean_z(&fb),
        mean_z(&fa)
    );
    assert!(spec("follow-and-stop", &[])
        .set("front_sensor_pitch_down_deg", "50")
        .is_err());
}

#[test]
fn shifts_take_effect_at_shift_start_s() {
    let shifts = [
        ("no_traffic", "1"),
        ("ego_lag_tau_s", "2.1"),
        ("front_sensor_raise_m", "0.5"),
        ("front_sensor_pitch_down_deg", "3"),
    ];
    let mut nominal = World::new(&spec("follow-and-stop", &[("no_traffic", "1")]), 3);
    let mut later = {
        let mut kv = shifts.to_vec();
        kv.push(("shift_start_s", "2"));
        World::new(&spec("follow-and-stop", &kv), 3)
    };
    let mut at_once = World::new(&spec("follow-and-stop", &shifts), 3);
    let v0 = nominal.ego().speed_mps;
    // Before the shift: the nominal ego and mount, step for step.
    let mut frame = SensorFrame::default();
    for step in 0..40 {
        let cmd = EgoCommand::TargetSpeed(v0 + if step < 20 { 0.0 } else { 1.0 });
        nominal.step(cmd);
        later.step(cmd);
        at_once.step(cmd);
        assert_eq!(nominal.ego().speed_mps, later.ego().speed_mps);
        assert_eq!(nominal.rig(), later.rig());
    }
    // From 2 s: the shifted mount, and the slower speed-control layer.
    let v1 = nominal.ego().speed_mps;
    for _ in 0..40 {
        let cmd = EgoCommand::TargetSpeed(v1 + 4.0);
        nominal.step(cmd);
        later.step(cmd);
    }
    later.sense(&mut frame);
    assert_eq!(later.rig()[0], at_once.rig()[0]);
    assert_eq!(frame.clouds[0].extrinsics, at_once.rig()[0].extrinsics);
    let (gain_nominal, gain_later) = (nominal.ego().speed_mps - v1, later.ego().speed_mps - v1);
    assert!(
        gain_later < 0.8 * gain_nominal,
        "{gain_later} vs {gain_nominal}"
    );
}
