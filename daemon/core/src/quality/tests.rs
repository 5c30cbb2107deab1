//! Tests of the prediction-quality monitor: horizons, hand-computed n-step returns and TD
//! errors, the counting rule, sliding windows and the flag's hysteresis.

use super::*;

/// Gammas with short horizons so returns can be worked out by hand: 0.5 → n = 7
/// (0.5^7 = 0.0078), 0.1 → n = 2 (0.01 is not < 0.01, so 0.001 at n = 3), 0.2 → n = 3.
const G: [f32; NUM_HORIZONS] = [0.1, 0.2, 0.5];

fn params(short: usize, long: usize) -> QualityParams {
    QualityParams {
        gammas: G,
        window_ticks: [short, long],
        spread_mps: 0.3,
        action_range_mps: [0.0, 35.0],
        bound_margin_mps: 0.0,
        factor: [3.0; NUM_MODELS],
        closed_loop_factor: 1.5,
        clear_fraction: 2.0 / 3.0,
        rmse_floor: 0.0,
        min_counted_ticks: 1,
        clear_hold_ticks: 2,
    }
}

fn front_only(card_rmse: f64) -> [ModelSlot; NUM_MODELS] {
    [
        ModelSlot {
            present: true,
            card_rmse: [card_rmse; NUM_HORIZONS],
            ..ModelSlot::default()
        },
        ModelSlot::default(),
        ModelSlot::default(),
    ]
}

fn input(pred: [f32; NUM_HORIZONS], c: f32, action: f32) -> QualityInput {
    QualityInput {
        valid: true,
        action_mps: action,
        predictions: [pred, [f32::NAN; 3], [f32::NAN; 3]],
        cumulants: [c, f32::NAN, f32::NAN],
    }
}

#[test]
fn horizons_are_the_first_n_with_a_tail_below_one_percent() {
    assert_eq!(horizon_ticks(0.5), 7);
    assert_eq!(horizon_ticks(0.1), 3);
    assert_eq!(horizon_ticks(0.2), 3);
    // The project's gammas: ~4.5 s, 9.1 s and 13.5 s at 20 Hz.
    assert_eq!(horizon_ticks(0.95), 90);
    assert_eq!(horizon_ticks(0.975), 182);
    assert_eq!(horizon_ticks(0.983), 269);
    for g in GAMMAS_UNDER_TEST {
        let n = horizon_ticks(g) as i32;
        assert!(f64::from(g).powi(n) < TAIL_WEIGHT);
        assert!(f64::from(g).powi(n - 1) >= TAIL_WEIGHT);
    }
}

const GAMMAS_UNDER_TEST: [f32; 6] = [0.1, 0.5, 0.9, 0.95, 0.975, 0.983];

#[test]
fn the_n_step_return_and_td_error_are_the_hand_computed_ones() {
    // gamma = 0.2, n = 3; one window of 1 tick shows the last sample alone.
    let mut q = QualityMonitor::new(params(1, 1), front_only(0.1)).unwrap();
    let mut out = QualityOutput::default();
    // Tick: prediction (gamma 0.2 column), cumulant observed at the tick.
    let ticks = [(0.9, 1.0), (0.8, 1.0), (0.5, 0.0), (0.4, 1.0), (0.7, 0.0)];
    for (k, &(v, c)) in ticks.iter().enumerate() {
        q.process(&input([0.0, v, 0.0], c, 10.0), &mut out);
        let f = out.figures[0][1][0];
        if k >= 1 {
            // δ_{k-1} = 0.8 c_k + 0.2 v_k − v_{k−1}
            let (vp, _) = ticks[k - 1];
            let td = 0.8 * c + 0.2 * v - vp;
            assert!(
                (f.mean_abs_td_error - td.abs()).abs() < 1e-6,
                "tick {k}: {f:?}"
            );
        }
        if k < 3 {
            assert_eq!(f.matured, 0, "tick {k}");
        }
    }
    // Tick 3 matured v_0 = 0.9: G = 0.8 (c1 + 0.2 c2 + 0.04 c3) + 0.008 v3
    //   = 0.8 (1 + 0 + 0.04) + 0.008 * 0.4 = 0.8352; tick 4 matured v_1 = 0.8:
    //   G = 0.8 (c2 + 0.2 c3 + 0.04 c4) + 0.008 v4 = 0.8 * 0.2 + 0.0056 = 0.1656.
    let f = out.figures[0][1][0];
    assert_eq!((f.matured, f.counted), (1, 1));
    let err = 0.8 - 0.1656;
    assert!((f.bias - err).abs() < 1e-6, "{f:?}");
    assert!((f.rmse - err).abs() < 1e-6);
    // The same two returns through a two-tick window: RMSE and bias of both errors.
    let mut q = QualityMonitor::new(params(2, 2), front_only(0.1)).unwrap();
    for &(v, c) in &ticks {
        q.process(&input([0.0, v, 0.0], c, 10.0), &mut out);
    }
    let (e0, e1) = (0.9f64 - 0.8352, 0.8f64 - 0.1656);
    let f = out.figures[0][1][0];
    assert_eq!(f.matured, 2);
    assert!((f64::from(f.bias) - (e0 + e1) / 2.0).abs() < 1e-6);
    assert!((f64::from(f.rmse) - ((e0 * e0 + e1 * e1) / 2.0).sqrt()).abs() < 1e-6);
}

#[test]
fn a_correct_constant_prediction_has_no_error_and_no_td_error() {
    // Always safe (c = 1) and predicting the true value 1 (the scaled sum of ones).
    let mut q = QualityMonitor::new(params(10, 40), front_only(0.05)).unwrap();
    let mut out = QualityOutput::default();
    for _ in 0..100 {
        q.process(&input([1.0; 3], 1.0, 20.0), &mut out);
    }
    for h in 0..NUM_HORIZONS {
        for w in 0..NUM_WINDOWS {
            let f = out.figures[0][h][w];
            assert_eq!(f.counted, f.matured);
            assert_eq!(f.matured as usize, [10, 40][w]);
            assert!(f.rmse < 1e-6 && f.bias.abs() < 1e-6 && f.mean_abs_td_error < 1e-6);
            assert_eq!(f.counted_fraction(), 1.0);
        }
    }
    assert!(!out.unreliable);
    // The absent models publish nothing.
    assert_eq!(out.figures[1][0][0].matured, 0);
    assert!(out.figures[2][0][0].rmse.is_nan() && out.thresholds[2][0][0][0].is_nan());
}

#[test]
fn the_return_matches_the_monte_carlo_sum_within_the_tail_weight() {
    // A long pseudo-random cumulant sequence with an exact predictor (the realised discounted
    // sum computed backwards, as the trainer's evaluation does): the n-step return
    // bootstrapped with that exact value reproduces it to rounding.
    let len = 600;
    let c: Vec<f32> = (0..len)
        .map(|i| ((i * 7919) % 13 > 3) as u8 as f32)
        .collect();
    let mut truth = vec![[0.0f64; NUM_HORIZONS]; len];
    for (h, &g) in G.iter().enumerate() {
        let g = f64::from(g);
        let mut acc = 0.0;
        for t in (0..len - 1).rev() {
            acc = (1.0 - g) * f64::from(c[t + 1]) + g * acc;
            truth[t][h] = acc;
        }
    }
    let mut q = QualityMonitor::new(params(50, 200), front_only(0.05)).unwrap();
    let mut out = QualityOutput::default();
    for t in 0..len - 20 {
        let pred = truth[t].map(|v| v as f32);
        q.process(&input(pred, c[t], 5.0), &mut out);
    }
    for h in 0..NUM_HORIZONS {
        let f = out.figures[0][h][1];
        assert_eq!(f.counted, 200);
        assert!(f.rmse < 1e-6, "horizon {h}: {f:?}");
    }
}

#[test]
fn only_ticks_that_follow_the_target_policy_count() {
    let mut q = QualityMonitor::new(params(20, 20), front_only(0.05)).unwrap();
    let mut out = QualityOutput::default();
    // gamma 0.5 (n = 7): one jump of the action at tick 10 (beyond the 0.3 m/s spread).
    for k in 0..30u32 {
        let a = if k >= 10 { 11.0 } else { 10.0 };
        q.process(&input([1.0; 3], 1.0, a), &mut out);
        let f = out.figures[0][2][0];
        if k == 16 {
            // Matured so far: predictions 0..=9 (k >= 7 → t = k − 7). t = 0 has no previous
            // action, so tick 0 is off-policy but a prediction at t only needs (t, k]
            // on-policy: predictions 0..=2 (k = 7..=9) count, 3..=9 (k = 10..=16) span the jump.
            assert_eq!((f.matured, f.counted), (10, 3), "{f:?}");
        }
    }
    // From prediction 10 on (matured at 17..=29) everything counts again: 13 of the last 20.
    let f = out.figures[0][2][0];
    assert_eq!((f.matured, f.counted), (20, 13));
    assert!((f.counted_fraction() - 0.65).abs() < 1e-6);
    // An invalid tick breaks every return that includes it, its own prediction too.
    let mut bad = input([1.0; 3], 1.0, 11.0);
    bad.valid = false;
    q.process(&bad, &mut out);
    for _ in 0..8 {
        q.process(&input([1.0; 3], 1.0, 11.0), &mut out);
    }
    // Predictions 23..=30 matured at ticks 30..=37; those at t <= 30 (30 is the invalid tick)
    // did not count. The tick after the invalid one has no previous action (off-policy) but
    // that only matters for predictions before it.
    let f = out.figures[0][2][0];
    assert_eq!(f.matured, 20);
    assert_eq!(f.counted, 12, "{f:?}");
}

#[test]
fn a_steady_ramp_within_the_per_tick_spread_still_leaves_the_policy_over_a_long_return() {
    // 0.15 m/s per tick is inside the 0.3 m/s spread of one tick, but over a return of n ticks
    // the actions must stay within 0.3·√n: n = 3 (gamma 0.1 and 0.2) allows 0.52, the ramp
    // moves 0.45; n = 7 (gamma 0.5) allows 0.79, the ramp moves 1.05.
    let mut q = QualityMonitor::new(params(20, 20), front_only(0.05)).unwrap();
    let mut out = QualityOutput::default();
    for k in 0..40 {
        q.process(&input([1.0; 3], 1.0, 10.0 + 0.15 * k as f32), &mut out);
    }
    let f = |h: usize| out.figures[0][h][0];
    assert_eq!((f(0).matured, f(0).counted), (20, 20));
    assert_eq!((f(1).matured, f(1).counted), (20, 20));
    assert_eq!((f(2).matured, f(2).counted), (20, 0));
}

#[test]
fn a_bad_model_sets_the_flag_and_a_good_one_clears_it_with_hysteresis() {
    // Card RMSE 0.05, factor 3: threshold 0.15, clear below 2/3 of it (0.10), two ticks in a row.
    let mut p = params(10, 20);
    p.min_counted_ticks = 5;
    let mut q = QualityMonitor::new(p, front_only(0.05)).unwrap();
    let mut out = QualityOutput::default();
    let mut first_set = None;
    // Always safe, but the model says 0.7: error 0.3 on every horizon once matured.
    for k in 0..40 {
        q.process(&input([0.7; 3], 1.0, 10.0), &mut out);
        if out.unreliable && first_set.is_none() {
            first_set = Some(k);
        }
    }
    // gamma 0.1 matures first (n = 3); five counted samples are needed: tick 3 + 4 = 7.
    assert_eq!(first_set, Some(7));
    assert!(out.over[0][0][0] && (out.thresholds[0][0][0][0] - 0.15).abs() < 1e-6);
    // Now the model is right again: the flag stays set until no window is above the clear
    // level (the long window has to forget the bad samples), then two more ticks.
    let mut cleared_at = None;
    for k in 0..60 {
        q.process(&input([1.0; 3], 1.0, 10.0), &mut out);
        if !out.unreliable && cleared_at.is_none() {
            cleared_at = Some(k);
        }
    }
    let cleared_at = cleared_at.expect("cleared");
    // The last bad prediction (v = 0.7) of gamma 0.5 matures at tick 6 of this run; the long
    // window (20 ticks) holds 20 samples, and RMSE < 0.10 needs at most 2 of them bad
    // (sqrt(2 * 0.09 / 20) = 0.095; 3 give 0.116): from tick 24 on, cleared on the second.
    assert_eq!(cleared_at, 25);
    assert!(!out.over[0][2][1]);
}

#[test]
fn no_counted_evidence_keeps_the_flag_set() {
    let mut p = params(10, 20);
    p.min_counted_ticks = 5;
    let mut q = QualityMonitor::new(p, front_only(0.05)).unwrap();
    let mut out = QualityOutput::default();
    for _ in 0..20 {
        q.process(&input([0.5; 3], 1.0, 10.0), &mut out);
    }
    assert!(out.unreliable);
    // A controller that leaves the policy every tick: nothing counts, nothing clears.
    for k in 0..100 {
        q.process(&input([1.0; 3], 1.0, 10.0 + k as f32), &mut out);
    }
    assert!(out.unreliable);
    assert_eq!(out.figures[0][0][1].counted, 0);
}

#[test]
fn parameters_are_validated() {
    let ok = params(10, 20);
    ok.validate().unwrap();
    let bad = |f: fn(&mut QualityParams)| {
        let mut p = ok.clone();
        f(&mut p);
        p.validate().unwrap_err().field
    };
    assert_eq!(bad(|p| p.window_ticks = [30, 20]), "short_window_s");
    assert_eq!(bad(|p| p.window_ticks = [0, 20]), "short_window_s");
    assert_eq!(bad(|p| p.spread_mps = f32::NAN), "spread_sigmas");
    assert_eq!(bad(|p| p.factor[0] = 0.0), "factor_front");
    assert_eq!(bad(|p| p.factor[2] = f64::NAN), "factor_speed");
    assert_eq!(bad(|p| p.clear_fraction = 1.5), "clear_fraction");
    assert_eq!(bad(|p| p.rmse_floor = -1.0), "rmse_floor");
    assert_eq!(bad(|p| p.min_counted_ticks = 11), "min_counted_ticks");
    assert_eq!(bad(|p| p.gammas[0] = 1.0), "gammas");
    assert_eq!(bad(|p| p.gammas = [0.5, 0.2, 0.9]), "gammas");
}

#[test]
fn a_closed_loop_reference_judges_rmse_bias_and_td_error() {
    // References: RMSE 1 (never exceeded here), |bias| 0.1, mean |TD| 1; factor 1.5. A model
    // 0.3 too low everywhere has RMSE 0.3 and bias −0.3, |bias| > 0.15: set by the bias alone.
    let mut slots = front_only(f64::NAN);
    slots[0].closed_loop = [[WindowReference {
        rmse: 1.0,
        abs_bias: 0.1,
        mean_abs_td_error: 1.0,
    }; NUM_WINDOWS]; NUM_HORIZONS];
    let mut q = QualityMonitor::new(params(5, 20), slots).unwrap();
    let mut out = QualityOutput::default();
    let mut first_set = None;
    for k in 0..40 {
        q.process(&input([0.7; 3], 1.0, 10.0), &mut out);
        if out.unreliable && first_set.is_none() {
            first_set = Some(k);
        }
    }
    assert_eq!(first_set, Some(3));
    let t = out.thresholds[0][0][0];
    assert!((t[0] - 1.5).abs() < 1e-6 && (t[1] - 0.15).abs() < 1e-6 && (t[2] - 1.5).abs() < 1e-6);
    let f = out.figures[0][0][0];
    assert!(f.rmse < 1.5 && f.mean_abs_td_error < 1.5 && f.bias < -0.15);
    // Without a card RMSE or a reference, a window takes no part.
    assert!(out.thresholds[1][0][0].iter().all(|t| t.is_nan()));
}

#[test]
fn returns_near_the_action_bounds_do_not_count() {
    // Range [0, 35] m/s, margin 0.5 m/s per √tick: γ = 0.1 (n = 3) needs its actions in
    // [0.87, 34.13]. Standing still (action 0) counts nothing; 10 m/s counts.
    let mut p = params(20, 20);
    p.bound_margin_mps = 0.5;
    for (action, counted) in [(0.0, false), (0.5, false), (10.0, true), (34.5, false)] {
        let mut q = QualityMonitor::new(p.clone(), front_only(0.05)).unwrap();
        let mut out = QualityOutput::default();
        for _ in 0..10 {
            q.process(&input([1.0; 3], 1.0, action), &mut out);
        }
        let f = out.figures[0][0][0];
        assert_eq!(f.matured, 7, "{action}");
        assert_eq!(f.counted == f.matured, counted, "{action}: {f:?}");
        assert_eq!(f.counted == 0, !counted, "{action}: {f:?}");
    }
}
