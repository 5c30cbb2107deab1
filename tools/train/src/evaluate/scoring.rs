//! Scoring a network on held-out episodes, per gamma: RMSE and correlation against the realised
//! returns, ROC AUC of `prediction < beta` for "unsafe within the horizon" (labelled once from
//! the measured cumulant and once from the simulator's true gaps), and the alarm lead time
//! before a box is first occupied (after the start-up second, [`LEAD_WARMUP_STEPS`]).

use gvf_core::cumulant::Cumulant;

use super::rollout::{EvalEpisode, HZ};
use crate::error::Result;
use crate::metrics::{alarm_lead_steps, pearson, rmse, roc_auc, unsafe_within};
use crate::net::GvfNet;
use crate::returns::discounted_returns;

/// Lead-time events are counted from this step on (1 s: tracker start-up).
pub const LEAD_WARMUP_STEPS: usize = 20;

/// A network's predictions on an episode: `[T, H]` row-major.
pub fn predict_episode(net: &GvfNet, ep: &EvalEpisode, cumulant: Cumulant) -> Result<Vec<f32>> {
    if ep.steps.is_empty() {
        return Ok(Vec::new());
    }
    net.predict(&ep.rows(cumulant))
}

/// Per-gamma statistics pooled over a set of episodes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GammaStats {
    /// Discount.
    pub gamma: f32,
    /// Steps with a known return.
    pub n: usize,
    /// RMSE against the realised return.
    pub rmse: Option<f64>,
    /// Pearson correlation with the realised return.
    pub corr: Option<f64>,
    /// ROC AUC of `1 - prediction` for "unsafe within the horizon" (all labelled steps).
    pub auc: Option<f64>,
    /// Same, only over steps that are safe now (anticipation proper).
    pub auc_safe_now: Option<f64>,
    /// As `auc`, with "unsafe" meaning a vehicle truly inside the box
    /// ([`EvalEpisode::truth_cumulants`]): the measured labels also count single scans of
    /// clutter or ghosts in the box, which no prediction can anticipate.
    pub auc_true_gap: Option<f64>,
    /// Mean lead time of `prediction < beta` before the box is first occupied, seconds.
    pub lead_s: Option<f64>,
    /// Episodes that contributed a lead time.
    pub lead_events: usize,
}

/// Accumulates the samples behind [`GammaStats`].
#[derive(Debug, Clone, Default)]
struct Pool {
    pred: Vec<f32>,
    ret: Vec<f32>,
    score: Vec<f32>,
    label: Vec<bool>,
    score_safe: Vec<f32>,
    label_safe: Vec<bool>,
    score_truth: Vec<f32>,
    label_truth: Vec<bool>,
    leads: Vec<f64>,
}

/// Horizon in steps used for "unsafe within the horizon": `round(1 / (1 - gamma))`.
pub fn horizon_steps(gamma: f32) -> usize {
    (1.0 / (1.0 - gamma as f64)).round() as usize
}

/// Score `net` (predicting `cumulant`) on `episodes`, per gamma.
pub fn score(
    net: &GvfNet,
    cumulant: Cumulant,
    gammas: &[f32],
    episodes: &[EvalEpisode],
    beta: f32,
    tail_tolerance: f32,
) -> Result<Vec<GammaStats>> {
    let h = gammas.len();
    let mut pools = vec![Pool::default(); h];
    let safety = cumulant != Cumulant::Speed;
    for ep in episodes {
        if ep.steps.is_empty() {
            continue;
        }
        let pred = predict_episode(net, ep, cumulant)?;
        let c = ep.cumulants(cumulant);
        let cont = ep.continuations();
        // Labels for `auc_true_gap` (safety cumulants only).
        let truth = ep.truth_cumulants(cumulant);
        for (k, &g) in gammas.iter().enumerate() {
            let pk: Vec<f32> = pred.iter().skip(k).step_by(h).copied().collect();
            let r = discounted_returns(&c, &cont, g, tail_tolerance);
            let pool = &mut pools[k];
            for ((p, &known), &g) in pk.iter().zip(&r.known).zip(&r.value) {
                if known {
                    pool.pred.push(*p);
                    pool.ret.push(g);
                }
            }
            if safety {
                let labels_truth = unsafe_within(&truth, horizon_steps(g), ep.terminated);
                for (t, l) in labels_truth.iter().enumerate() {
                    if let Some(l) = l {
                        pool.score_truth.push(1.0 - pk[t]);
                        pool.label_truth.push(*l);
                    }
                }
                let labels = unsafe_within(&c, horizon_steps(g), ep.terminated);
                for (t, l) in labels.iter().enumerate() {
                    if let Some(l) = l {
                        pool.score.push(1.0 - pk[t]);
                        pool.label.push(*l);
                        let safe_now = match cumulant {
                            Cumulant::Front => ep.steps[t].front_safe_now,
                            _ => ep.steps[t].rear_safe_now,
                        };
                        if safe_now > 0.5 {
                            pool.score_safe.push(1.0 - pk[t]);
                            pool.label_safe.push(*l);
                        }
                    }
                }
                let now: Vec<f32> = ep
                    .steps
                    .iter()
                    .map(|s| match cumulant {
                        Cumulant::Front => s.front_safe_now,
                        _ => s.rear_safe_now,
                    })
                    .collect();
                // The first occupation after a safe start: c_{t+1} = 0 with the box empty at
                // the end of the start-up second (the rear box only takes the rear vehicle's
                // speed once its track is confirmed, so occupations in that second are
                // start-up transients, not events).
                if now.get(LEAD_WARMUP_STEPS).is_some_and(|&v| v > 0.5) {
                    if let Some(steps) = alarm_lead_steps(&pk, &c, beta, LEAD_WARMUP_STEPS) {
                        pool.leads.push(steps as f64 / HZ as f64);
                    }
                }
            }
        }
    }
    Ok(gammas
        .iter()
        .zip(pools)
        .map(|(&g, p)| GammaStats {
            gamma: g,
            n: p.pred.len(),
            rmse: rmse(&p.pred, &p.ret),
            corr: pearson(&p.pred, &p.ret),
            auc: roc_auc(&p.score, &p.label),
            auc_safe_now: roc_auc(&p.score_safe, &p.label_safe),
            auc_true_gap: roc_auc(&p.score_truth, &p.label_truth),
            lead_s: (!p.leads.is_empty())
                .then(|| p.leads.iter().sum::<f64>() / p.leads.len() as f64),
            lead_events: p.leads.len(),
        })
        .collect())
}
