//! Benchmark of the online prediction-quality monitor as the daemon runs it (three models,
//! every horizon, both windows, 10 s and 60 s at 20 Hz, every ring full): ns per tick over
//! batches of 256 ticks, printed as p50 / p99 / min (target p50 ≤ 2 µs). `gvf-tools bench
//! stages` times the same stage in the project's benchmark report.
//!
//! Run: `cargo bench -p gvf_core --bench quality`.

use std::hint::black_box;
use std::time::Instant;

use gvf_core::cumulant::{GAMMAS, NUM_HORIZONS};
use gvf_core::quality::QualityParams;
use gvf_core::quality::{
    ModelSlot, QualityInput, QualityMonitor, QualityOutput, WindowReference, NUM_MODELS,
    NUM_WINDOWS,
};

const BATCH: usize = 256;

fn input(k: usize) -> QualityInput {
    let x = k as f32;
    let p = (x * 0.013).sin() * 0.4 + 0.5;
    QualityInput {
        valid: true,
        action_mps: 20.0 + 0.02 * (x * 0.05).sin(),
        predictions: [[p, p * 0.9, p * 0.8]; NUM_MODELS],
        cumulants: [(k % 97 > 5) as u8 as f32, 1.0, 0.5],
    }
}

fn main() {
    let params = QualityParams {
        gammas: GAMMAS,
        window_ticks: [200, 1200],
        spread_mps: 0.3,
        action_range_mps: [0.0, 35.0],
        bound_margin_mps: 0.2,
        factor: [12.0, 9.0, 3.0],
        closed_loop_factor: 1.5,
        clear_fraction: 0.67,
        rmse_floor: 0.02,
        min_counted_ticks: 100,
        clear_hold_ticks: 100,
    };
    let slot = ModelSlot {
        present: true,
        card_rmse: [0.05; NUM_HORIZONS],
        closed_loop: [[WindowReference {
            rmse: 0.2,
            abs_bias: 0.1,
            mean_abs_td_error: 0.01,
        }; NUM_WINDOWS]; NUM_HORIZONS],
    };
    let mut q = QualityMonitor::new(params, [slot; NUM_MODELS]).expect("valid parameters");
    let mut out = QualityOutput::default();
    for k in 0..1500 {
        q.process(&input(k), &mut out);
    }
    let inputs: Vec<QualityInput> = (0..BATCH).map(|i| input(1500 + i)).collect();
    let mut per_tick_ns: Vec<f64> = (0..2000)
        .map(|_| {
            let t = Instant::now();
            for i in &inputs {
                q.process(black_box(i), &mut out);
            }
            black_box(&out);
            t.elapsed().as_nanos() as f64 / BATCH as f64
        })
        .collect();
    per_tick_ns.sort_by(f64::total_cmp);
    let at = |f: f64| per_tick_ns[((per_tick_ns.len() - 1) as f64 * f) as usize];
    assert!(
        out.figures[0][2][1].counted > 0,
        "the bench's returns count"
    );
    println!(
        "quality monitor per tick (3 models x 3 gammas x 2 windows): p50 {:.0} ns, p99 {:.0} ns, min {:.0} ns (target p50 <= 2000 ns)",
        at(0.5),
        at(0.99),
        per_tick_ns[0]
    );
}
