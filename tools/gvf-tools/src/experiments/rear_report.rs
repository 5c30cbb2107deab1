//! The report's rear-aware section: rear-end collisions on the grid by rear driver, mean rear
//! impact speed, front collisions and gaps, front-zone time and predictions per step of every
//! controller, the constant-deceleration oracle beside them, and the rear-aware mode's targets.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use anyhow::Result;

use super::cases::{CaseGroup, REAR_DRIVERS};
use super::controllers::ControllerKind;
use super::oracle::OracleOutcome;
use super::record::EpisodeRecord;
use super::report::{control_summary, mean};

/// The oracle on one grid (case, seed).
#[derive(Debug, Clone)]
pub struct OracleRecord {
    pub case_id: String,
    pub rear_driver: &'static str,
    pub seed: u64,
    pub outcome: OracleOutcome,
}

/// The oracle's outcomes, one row per (case, seed).
pub fn write_oracle_csv(path: &std::path::Path, oracle: &[OracleRecord]) -> Result<()> {
    let mut s = String::from("case,rear_driver,seed,decel_mps2,collision,rear_impact_mps\n");
    for o in oracle {
        let c = &o.outcome;
        writeln!(
            s,
            "{},{},{},{:.2},{},{}",
            o.case_id,
            o.rear_driver,
            o.seed,
            c.decel_mps2,
            if c.front_collision {
                "front"
            } else if c.rear_collision {
                "rear"
            } else {
                "none"
            },
            c.rear_impact_mps
                .map(|v| format!("{v:.3}"))
                .unwrap_or_default()
        )?;
    }
    std::fs::write(path, s)?;
    Ok(())
}

/// Rear figures of one controller (or the oracle) on the grid.
#[derive(Debug, Clone, Default)]
struct RearFigures {
    episodes: usize,
    /// Rear-end collisions: all, then per [`REAR_DRIVERS`].
    rear: usize,
    rear_by_driver: [usize; REAR_DRIVERS.len()],
    impact_mean_mps: f64,
    front: usize,
}

fn driver_index(d: &str) -> Option<usize> {
    REAR_DRIVERS.iter().position(|x| *x == d)
}

fn figures(records: &[EpisodeRecord], kind: ControllerKind) -> RearFigures {
    let grid: Vec<&EpisodeRecord> = records
        .iter()
        .filter(|r| r.case.group == CaseGroup::Grid && r.controller == kind)
        .collect();
    let mut f = RearFigures {
        episodes: grid.len(),
        ..Default::default()
    };
    for r in &grid {
        match r.metrics.collision {
            Some("rear") => {
                f.rear += 1;
                if let Some(i) = driver_index(r.case.rear_driver) {
                    f.rear_by_driver[i] += 1;
                }
            }
            Some(_) => f.front += 1,
            None => {}
        }
    }
    f.impact_mean_mps = mean(grid.iter().filter_map(|r| r.metrics.rear_impact_mps));
    f
}

fn oracle_figures(oracle: &[OracleRecord]) -> RearFigures {
    let mut f = RearFigures {
        episodes: oracle.len(),
        ..Default::default()
    };
    for o in oracle {
        if o.outcome.rear_collision {
            f.rear += 1;
            if let Some(i) = driver_index(o.rear_driver) {
                f.rear_by_driver[i] += 1;
            }
        }
        f.front += usize::from(o.outcome.front_collision);
    }
    f.impact_mean_mps = mean(oracle.iter().filter_map(|o| o.outcome.rear_impact_mps));
    f
}

fn met(ok: bool) -> &'static str {
    if ok {
        "**met**"
    } else {
        "**missed**"
    }
}

/// Append the section to `s`.
pub fn write_rear_section(
    s: &mut String,
    records: &[EpisodeRecord],
    oracle: &[OracleRecord],
) -> Result<()> {
    let sum = control_summary(records);
    let kinds: Vec<ControllerKind> = sum.keys().copied().collect();
    let by_kind: BTreeMap<ControllerKind, RearFigures> =
        kinds.iter().map(|&k| (k, figures(records, k))).collect();
    writeln!(
        s,
        "\n## Rear-end collisions and the rear-aware mode (grid)\n"
    )?;
    writeln!(
        s,
        "`gvf-rule-rear` is `gvf-rule-target` with the daemon's rear-aware mode on \
         (`[rear_aware]`). The oracle brakes at one constant deceleration from the lead's \
         braking onset, chosen per (case, seed) with the simulator's truth: the gentlest of \
         0.25–9 m/s² without a collision, else the front-safe one with the slowest rear impact. \
         Impact speed: rear vehicle speed minus ego speed at the collision. Front min gap: mean \
         over the control episodes (paper and grid) of each episode's closest gap, and the \
         closest of all.\n"
    )?;
    write!(
        s,
        "| controller | grid episodes | rear coll. | {} | mean rear impact m/s | front coll. (all control) | front min gap m mean (min) | front-zone time / ACC/CA | predictions/step mean (max) | model rows/step max |\n|---|---|---|{}---|---|---|---|---|---|\n",
        REAR_DRIVERS
            .iter()
            .map(|d| format!("rear coll. {d}"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(REAR_DRIVERS.len())
    )?;
    for (k, f) in &by_kind {
        let c = &sum[k];
        let control: Vec<&EpisodeRecord> = records
            .iter()
            .filter(|r| {
                r.controller == *k && matches!(r.case.group, CaseGroup::Grid | CaseGroup::Paper)
            })
            .collect();
        let min_gap = control
            .iter()
            .map(|r| r.metrics.min_gap_m)
            .filter(|g| g.is_finite())
            .fold(f64::INFINITY, f64::min);
        let pred_max = control
            .iter()
            .map(|r| r.metrics.predictions_max)
            .max()
            .unwrap_or(0);
        let rows_max = control
            .iter()
            .map(|r| r.metrics.model_rows_max)
            .max()
            .unwrap_or(0);
        writeln!(
            s,
            "| {} | {} | {} | {} | {:.2} | {} | {:.1} ({:.2}) | {:.2} | {:.2} ({}) | {} |",
            k.name(),
            f.episodes,
            f.rear,
            f.rear_by_driver
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(" | "),
            f.impact_mean_mps,
            c.front_collisions,
            c.min_gap,
            min_gap,
            c.zone_time_vs_acc,
            c.predictions,
            pred_max,
            rows_max
        )?;
    }
    if !oracle.is_empty() {
        let o = oracle_figures(oracle);
        writeln!(
            s,
            "| oracle (truth, constant deceleration) | {} | {} | {} | {:.2} | {} | – | – | – | – |",
            o.episodes,
            o.rear,
            o.rear_by_driver
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(" | "),
            o.impact_mean_mps,
            o.front
        )?;
    }

    let (Some(acc), Some(me)) = (
        by_kind.get(&ControllerKind::AccCa),
        by_kind.get(&ControllerKind::RuleRear),
    ) else {
        return Ok(());
    };
    let acc_sum = &sum[&ControllerKind::AccCa];
    let me_sum = &sum[&ControllerKind::RuleRear];
    writeln!(
        s,
        "\n### Rear-aware targets (gvf-rule-rear against ACC/CA)\n"
    )?;
    let half = 0.5 * acc.rear as f64;
    let bound = (!oracle.is_empty()).then(|| oracle_figures(oracle).rear as f64);
    let (limit, against) = match bound {
        Some(b) if b > half => (1.2 * b, format!("1.2× the oracle's {b:.0}")),
        _ => (half, format!("0.5× ACC/CA's {}", acc.rear)),
    };
    writeln!(
        s,
        "- rear-end collisions on the grid ≤ {against} = {limit:.0} — {} ({}; {:.2}× ACC/CA)",
        met(me.rear as f64 <= limit),
        me.rear,
        me.rear as f64 / acc.rear.max(1) as f64
    )?;
    writeln!(
        s,
        "- mean rear impact speed ≤ 0.5× ACC/CA's {:.2} m/s — {} ({:.2} m/s, {:.2}×)",
        acc.impact_mean_mps,
        met(me.impact_mean_mps <= 0.5 * acc.impact_mean_mps),
        me.impact_mean_mps,
        me.impact_mean_mps / acc.impact_mean_mps
    )?;
    let front_where_acc_clean = front_collisions_where_acc_has_none(records);
    writeln!(
        s,
        "- 0 front collisions in every case where ACC/CA has none — {} ({} front collisions in those cases; ACC/CA {} front collisions in all)",
        met(front_where_acc_clean == 0),
        front_where_acc_clean,
        acc_sum.front_collisions
    )?;
    writeln!(
        s,
        "- front-zone time ≤ 1.2× ACC/CA's — {} ({:.2}×)",
        met(me_sum.zone_time_vs_acc <= 1.2),
        me_sum.zone_time_vs_acc
    )?;
    let pred_max = records
        .iter()
        .filter(|r| r.controller == ControllerKind::RuleRear)
        .map(|r| r.metrics.predictions_max)
        .max()
        .unwrap_or(0);
    writeln!(
        s,
        "- predictions per step ≤ 2 × 21 — {} (at most {pred_max}, mean {:.2})",
        met(pred_max <= 42),
        me_sum.predictions
    )?;
    Ok(())
}

/// gvf-rule-rear's front collisions in the control cases where ACC/CA had no front collision on
/// any seed.
fn front_collisions_where_acc_has_none(records: &[EpisodeRecord]) -> usize {
    let control = |r: &&EpisodeRecord| matches!(r.case.group, CaseGroup::Grid | CaseGroup::Paper);
    let mut acc_front: BTreeMap<&str, bool> = BTreeMap::new();
    for r in records
        .iter()
        .filter(control)
        .filter(|r| r.controller == ControllerKind::AccCa)
    {
        *acc_front.entry(r.case.id.as_str()).or_default() |= r.metrics.collision == Some("front");
    }
    records
        .iter()
        .filter(control)
        .filter(|r| r.controller == ControllerKind::RuleRear)
        .filter(|r| r.metrics.collision == Some("front"))
        .filter(|r| acc_front.get(r.case.id.as_str()) == Some(&false))
        .count()
}
