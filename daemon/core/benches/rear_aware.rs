//! Benchmark of the controller's rear-aware mode at danger as the daemon runs it: 21 candidate
//! rows built from the tick's features, one batched native forward pass of the shipped front
//! model and one of the rear model, and the choice; ns per tick over batches of 64 ticks, printed
//! as p50 / p99 / min. Below its trigger the mode costs a comparison.
//!
//! Run: `cargo bench -p gvf_core --bench rear_aware`.

use std::hint::black_box;
use std::time::Instant;

use gvf_core::control::{
    AlertLevel, RearAware, RearAwareDecision, RearAwareInput, RearAwareOutput,
};

#[path = "../tests/support/mlp_candidates.rs"]
mod mlp_candidates;

const BATCH: usize = 64;

fn main() {
    let mut eval = mlp_candidates::MlpCandidates::shipped();
    let mut mode = RearAware::new(mlp_candidates::params()).expect("valid parameters");
    let mut out = RearAwareOutput::default();
    let inputs: Vec<RearAwareInput> = (0..BATCH)
        .map(|k| RearAwareInput {
            alert_level: AlertLevel::Danger,
            rule_target_mps: 10.0 + (k % 10) as f64 * 0.1,
            ego_speed_mps: 10.0,
            lead_gap_m: Some(60.0),
            lead_speed_mps: 8.0,
            front_clear: true,
        })
        .collect();
    for (i, f) in eval.features.front.iter_mut().enumerate() {
        *f = (i as f32 * 0.1).sin();
    }
    for (i, f) in eval.features.rear.iter_mut().enumerate() {
        *f = (i as f32 * 0.07).cos();
    }
    let mut per_tick_ns: Vec<f64> = (0..3000)
        .map(|_| {
            let t = Instant::now();
            for input in &inputs {
                mode.process(black_box(input), &mut eval, &mut out);
            }
            black_box(&out);
            t.elapsed().as_nanos() as f64 / BATCH as f64
        })
        .collect();
    assert_ne!(out.decision, RearAwareDecision::Idle);
    assert_eq!(out.candidates_evaluated, 21);
    per_tick_ns.sort_by(f64::total_cmp);
    let at = |f: f64| per_tick_ns[((per_tick_ns.len() - 1) as f64 * f) as usize];
    println!(
        "rear-aware mode per tick at danger (21 candidates, front + rear native batches): p50 {:.0} ns, p99 {:.0} ns, min {:.0} ns",
        at(0.5),
        at(0.99),
        per_tick_ns[0]
    );
}
