//! Allocation test (own binary: installs a counting global allocator): after
//! warm-up, a full tick — lidar + radar pass, trackers, features, RSS, policy
//! samples — and a tick of the rear-aware mode at danger (21 candidates on the
//! shipped models) perform zero heap allocations.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use gvf_baselines::policy::{BehaviourPolicy, TargetPolicy};
use gvf_core::cloud::{CloudView, SensorKind};
use gvf_core::features::{EgoInput, FeatureBuilder, Features};
use gvf_core::geometry::Extrinsics;
use gvf_core::perception::{Perception, PerceptionParams, PerceptionPipeline};
use gvf_core::policy_params::{BehaviourPolicyParams, TargetPolicyParams};
use gvf_core::rss::{rss_distances, RssParams};
use rand::rngs::StdRng;
use rand::SeedableRng;

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNT_HERE: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNT_HERE.try_with(|c| c.get()).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so the
// `GlobalAlloc` contract holds as it holds for `System`; counting touches no allocation.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: the caller's `layout` obligations are passed on to `System` unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: as in `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Counts allocations made by `f` on this thread.
fn count<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = ALLOCS.load(Ordering::Relaxed);
    COUNT_HERE.with(|c| c.set(true));
    let r = f();
    COUNT_HERE.with(|c| c.set(false));
    (r, ALLOCS.load(Ordering::Relaxed) - before)
}

#[test]
fn counter_sees_allocations() {
    let (v, n) = count(|| vec![1u8; 100]);
    assert_eq!(v.len(), 100);
    assert!(n >= 1, "the counting allocator must see a Vec allocation");
}

#[test]
fn steady_state_tick_does_not_allocate() {
    let lidar_iso = Extrinsics {
        x_m: 1.5,
        z_m: 1.6,
        pitch_rad: 0.02,
        ..Default::default()
    }
    .vehicle_from_sensor();
    let radar_iso = Extrinsics {
        x_m: -1.0,
        z_m: 0.5,
        yaw_rad: std::f32::consts::PI,
        ..Default::default()
    }
    .vehicle_from_sensor();
    // Lidar: 131,072 points on a ring pattern with a lead vehicle; radar: 64 detections.
    let n = 131_072;
    let (mut lx, mut ly, mut lz) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    for i in 0..n {
        let a = i as f32 * 0.001;
        let r = 5.0 + (i % 997) as f32 * 0.1;
        lx[i] = r * a.cos();
        ly[i] = r * a.sin();
        lz[i] = -1.5 + (i % 13) as f32 * 0.2;
    }
    lx[7] = f32::NAN;
    let (mut rx, mut ry, mut rz, mut rv) = (
        vec![0f32; 64],
        vec![0f32; 64],
        vec![0f32; 64],
        vec![0f32; 64],
    );
    for i in 0..64 {
        rx[i] = 8.0 + i as f32 * 0.5;
        ry[i] = (i as f32 - 32.0) * 0.05;
        rz[i] = 0.3;
        rv[i] = -2.0;
    }
    let mut pipeline = PerceptionPipeline::new(PerceptionParams::default());
    let mut builder = FeatureBuilder::new();
    let mut perception = Perception::default();
    let mut features = Features::default();
    let rss = RssParams::default();
    let pi = TargetPolicy::new(TargetPolicyParams::default());
    let mut mu = BehaviourPolicy::new(BehaviourPolicyParams::default(), 20.0);
    let mut rng = StdRng::seed_from_u64(42);

    let mut tick = |k: i64, lx: &mut [f32]| {
        // The lead vehicle moves a little each tick so the trackers keep working.
        for x in lx.iter_mut().take(64).skip(8) {
            *x = 30.0 - k as f32 * 0.05;
        }
        let clouds = [
            CloudView::new(SensorKind::Lidar, &lidar_iso, lx, &ly, &lz, &[]).unwrap(),
            CloudView::new(SensorKind::Radar, &radar_iso, &rx, &ry, &rz, &rv).unwrap(),
        ];
        pipeline
            .process(k * 50_000, 20.0, &clouds, &mut perception)
            .unwrap();
        let ego = EgoInput {
            speed_mps: 20.0,
            accel_mps2: 0.1,
        };
        let a = mu.sample(&mut rng);
        builder.process(&perception, &ego, a, &mut features);
        for c in 0..8 {
            features.set_action(pi.sample(a, &mut rng) + c as f32);
        }
        let d = rss_distances(&perception, &rss);
        std::hint::black_box((&features, d));
    };
    for k in 0..5 {
        tick(k, &mut lx);
    }
    let ((), allocs) = count(|| {
        for k in 5..105 {
            tick(k, &mut lx);
        }
    });
    assert_eq!(allocs, 0, "allocations in 100 steady-state ticks");
    assert!(perception.front_range_m.is_some(), "{perception:?}");
    assert!(perception.rear_range_m.is_some(), "{perception:?}");
    assert_eq!(perception.nonfinite_points, 1);
    assert!(perception.front_points > 0);
}

#[path = "support/mlp_candidates.rs"]
mod mlp_candidates;

#[test]
fn the_rear_aware_mode_does_not_allocate() {
    use gvf_core::control::{
        AlertLevel, RearAware, RearAwareDecision, RearAwareInput, RearAwareOutput,
    };
    let mut eval = mlp_candidates::MlpCandidates::shipped();
    let mut mode = RearAware::new(mlp_candidates::params()).unwrap();
    let mut out = RearAwareOutput::default();
    let mut step = |k: usize, eval: &mut mlp_candidates::MlpCandidates| {
        for (i, f) in eval.features.front.iter_mut().enumerate() {
            *f = ((k + i) as f32 * 0.1).sin();
        }
        for (i, f) in eval.features.rear.iter_mut().enumerate() {
            *f = ((k + 3 * i) as f32 * 0.07).cos();
        }
        let input = RearAwareInput {
            alert_level: AlertLevel::Danger,
            rule_target_mps: 10.0 + (k % 10) as f64 * 0.1,
            ego_speed_mps: 10.0,
            lead_gap_m: Some(60.0),
            lead_speed_mps: 8.0,
            front_clear: true,
        };
        mode.process(&input, eval, &mut out);
        out.decision
    };
    step(0, &mut eval);
    let (decisions, allocs) = count(|| {
        (1..101)
            .map(|k| u32::from(step(k, &mut eval) as u8))
            .sum::<u32>()
    });
    assert_eq!(allocs, 0, "allocations in 100 ticks of the mode at danger");
    // Every tick evaluated its candidates (the sum over decisions is not that of idle ticks).
    assert!(decisions > 0);
    assert_ne!(out.decision, RearAwareDecision::Idle);
    assert_eq!(out.candidates_evaluated, 21);
}
