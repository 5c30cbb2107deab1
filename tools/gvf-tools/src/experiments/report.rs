//! Results of an experiments run as CSV (one row per episode) and Markdown
//! (per-controller summary, paper scenarios, grid breakdown, rear warnings,
//! the rear-aware section, and the targets marked met / missed).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use super::cases::{CaseGroup, GRID_SPEEDS_KMH};
use super::controllers::ControllerKind;
use super::metrics::{RearMetrics, RULES, THREAT_CLOSING_MPS};

/// Names of the rear-alert rules, in the order of `metrics::RULES`.
const RULE_NAMES: [&str; RULES] = ["threat", "prediction"];
use super::rear_report::{write_rear_section, OracleRecord};
use super::record::EpisodeRecord;

/// What the run was.
#[derive(Debug, Clone)]
pub struct RunInfo {
    pub command: String,
    pub reduced: bool,
    pub seeds: u64,
    pub first_seed: u64,
    pub threads: usize,
    pub wall_s: f64,
    pub models: Vec<String>,
    pub mpc_model: String,
    pub gvf: bool,
}

fn f(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        String::new()
    }
}

/// One row per episode.
pub fn write_csv(path: &Path, records: &[EpisodeRecord]) -> Result<()> {
    let mut s = format!(
        "case,group,scenario,ego_kmh,lead_decel_mps2,rear_driver,controller,seed,collision,\
min_gap_m,front_zone_time_s,max_decel_mps2,rms_jerk_mps3,stop_gap_m,standing_gap_m,predictions_per_step,\
model_rows_per_step,compute_us_mean,compute_us_p99,nothing_closes_ticks,{},{},duration_s,rear_impact_mps,\
predictions_max\n",
        rear_csv_header("threat_rule"),
        rear_csv_header("prediction_rule"),
    );
    for r in records {
        let m = &r.metrics;
        writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.case.id,
            r.case.group.name(),
            r.case.scenario,
            f(r.case.ego_kmh),
            f(r.case.lead_decel_mps2),
            r.case.rear_driver,
            r.controller.name(),
            r.seed,
            m.collision.unwrap_or("none"),
            f(m.min_gap_m),
            f(m.front_zone_time_s),
            f(m.max_decel_mps2),
            f(m.rms_jerk_mps3),
            m.stop_gap_m.map(f).unwrap_or_default(),
            m.standing_gap_m.map(f).unwrap_or_default(),
            f(m.predictions_per_step),
            f(m.model_rows_per_step),
            f(m.compute_us_mean),
            f(m.compute_us_p99),
            m.nothing_closes_ticks,
            rear_csv_fields(&m.rear[0]),
            rear_csv_fields(&m.rear[1]),
            f(m.duration_s),
            m.rear_impact_mps.map(f).unwrap_or_default(),
            m.predictions_max,
        )?;
    }
    std::fs::write(path, s)?;
    Ok(())
}

fn rear_csv_header(rule: &str) -> String {
    [
        "rear_threats",
        "rear_threats_warned_1p5s",
        "rear_zone_entries",
        "rear_zone_entries_warned_1p5s",
        "alert_onsets",
        "false_warnings",
        "danger_while_nothing_closes_ticks",
    ]
    .map(|c| format!("{c}_{rule}"))
    .join(",")
}

fn rear_csv_fields(r: &RearMetrics) -> String {
    let warned = |l: &[f64]| l.iter().filter(|&&t| t >= 1.5).count();
    format!(
        "{},{},{},{},{},{},{}",
        r.threat_lead_times_s.len(),
        warned(&r.threat_lead_times_s),
        r.zone_lead_times_s.len(),
        warned(&r.zone_lead_times_s),
        r.alert_onsets,
        r.false_warnings,
        r.danger_while_nothing_closes_ticks
    )
}

/// Aggregates of one controller over the control cases (paper + grid).
#[derive(Debug, Clone, Default)]
pub struct ControlSummary {
    pub episodes: usize,
    pub front_collisions: usize,
    pub rear_collisions: usize,
    /// Cases (a grid cell or paper scenario, all its seeds) in which ACC/CA had no collision
    /// on any seed and this controller ran.
    pub acc_clean_cases: usize,
    /// This controller's collisions in those cases: the issue's "0 collisions on every case
    /// where ACC/CA has none".
    pub collisions_in_acc_clean_cases: usize,
    /// Stricter, per seed: episodes with a collision whose (case, seed) ACC/CA drove without
    /// one, whatever ACC/CA did on the case's other seeds.
    pub collisions_acc_clean: usize,
    /// The other way round: episodes in which ACC/CA collided and this controller, on the
    /// same (case, seed), did not.
    pub acc_collisions_self_clean: usize,
    pub zone_time_s: f64,
    pub zone_time_vs_acc: f64,
    pub rms_jerk: f64,
    pub jerk_vs_acc: f64,
    pub max_decel: f64,
    pub min_gap: f64,
    /// Mean closest gap to the standing lead (the stop distance).
    pub standing_gap: f64,
    /// Episodes with a standing lead, and those in which the ego came to rest behind it.
    pub standing_episodes: usize,
    pub rested_episodes: usize,
    /// Mean gap at rest, over the episodes that came to rest.
    pub stop_gap: f64,
    pub predictions: f64,
    pub model_rows: f64,
    pub compute_mean_us: f64,
    pub compute_p99_us: f64,
}

pub(super) fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

fn is_control(r: &EpisodeRecord) -> bool {
    matches!(r.case.group, CaseGroup::Paper | CaseGroup::Grid)
}

/// Per-controller summary over the paper and grid cases.
pub fn control_summary(records: &[EpisodeRecord]) -> BTreeMap<ControllerKind, ControlSummary> {
    let acc: BTreeMap<(&str, u64), &EpisodeRecord> = records
        .iter()
        .filter(|r| is_control(r) && r.controller == ControllerKind::AccCa)
        .map(|r| ((r.case.id.as_str(), r.seed), r))
        .collect();
    // Per case: did ACC/CA collide on any of its seeds?
    let mut acc_case_collided: BTreeMap<&str, bool> = BTreeMap::new();
    for ((case, _), r) in &acc {
        *acc_case_collided.entry(case).or_default() |= r.metrics.collision.is_some();
    }
    let mut out = BTreeMap::new();
    for kind in ControllerKind::ALL {
        let mine: Vec<&EpisodeRecord> = records
            .iter()
            .filter(|r| is_control(r) && r.controller == kind)
            .collect();
        if mine.is_empty() {
            continue;
        }
        let mut s = ControlSummary {
            episodes: mine.len(),
            ..Default::default()
        };
        let (mut zone_me, mut zone_acc, mut jerk_me, mut jerk_acc) = (0.0, 0.0, 0.0, 0.0);
        let mut clean_cases = std::collections::BTreeSet::new();
        for r in &mine {
            let m = &r.metrics;
            if acc_case_collided.get(r.case.id.as_str()) == Some(&false) {
                clean_cases.insert(r.case.id.as_str());
                if m.collision.is_some() {
                    s.collisions_in_acc_clean_cases += 1;
                }
            }
            match m.collision {
                Some("front") => s.front_collisions += 1,
                Some(_) => s.rear_collisions += 1,
                None => {}
            }
            if let Some(a) = acc.get(&(r.case.id.as_str(), r.seed)) {
                match (m.collision.is_some(), a.metrics.collision.is_some()) {
                    (true, false) => s.collisions_acc_clean += 1,
                    (false, true) => s.acc_collisions_self_clean += 1,
                    _ => {}
                }
                zone_me += m.front_zone_time_s;
                zone_acc += a.metrics.front_zone_time_s;
                jerk_me += m.rms_jerk_mps3;
                jerk_acc += a.metrics.rms_jerk_mps3;
            }
        }
        s.acc_clean_cases = clean_cases.len();
        s.zone_time_vs_acc = zone_me / zone_acc;
        s.jerk_vs_acc = jerk_me / jerk_acc;
        s.zone_time_s = mean(mine.iter().map(|r| r.metrics.front_zone_time_s));
        s.rms_jerk = mean(mine.iter().map(|r| r.metrics.rms_jerk_mps3));
        s.max_decel = mean(mine.iter().map(|r| r.metrics.max_decel_mps2));
        s.min_gap = mean(mine.iter().map(|r| r.metrics.min_gap_m));
        s.stop_gap = mean(mine.iter().filter_map(|r| r.metrics.stop_gap_m));
        s.standing_gap = mean(mine.iter().filter_map(|r| r.metrics.standing_gap_m));
        s.standing_episodes = mine
            .iter()
            .filter(|r| r.metrics.standing_gap_m.is_some())
            .count();
        s.rested_episodes = mine
            .iter()
            .filter(|r| r.metrics.stop_gap_m.is_some())
            .count();
        s.predictions = mean(mine.iter().map(|r| r.metrics.predictions_per_step));
        s.model_rows = mean(mine.iter().map(|r| r.metrics.model_rows_per_step));
        s.compute_mean_us = mean(mine.iter().map(|r| r.metrics.compute_us_mean));
        s.compute_p99_us = mine
            .iter()
            .map(|r| r.metrics.compute_us_p99)
            .fold(0.0, f64::max);
        out.insert(kind, s);
    }
    out
}

/// Rear-alert aggregates of one rule (the alert is the daemon's; it runs whatever drives).
#[derive(Debug, Clone, Default)]
pub struct RearSummary {
    /// Rear threats (a car in the rear zone closing), warned ≥ 1.5 s ahead, missed, median lead.
    pub events: usize,
    pub warned_1p5s: usize,
    pub missed: usize,
    pub median_lead_s: f64,
    /// Rear-zone entries (the paper's event) and those warned ≥ 1.5 s ahead.
    pub zone_entries: usize,
    pub zone_entries_warned_1p5s: usize,
    pub false_warnings: u32,
    pub hours: f64,
    /// Ticks of every group with nothing closing from behind, and those with the alert at danger.
    pub nothing_closes_ticks: u64,
    pub danger_while_nothing_closes_ticks: u64,
}

impl RearSummary {
    /// Share of the nothing-closes ticks with the alert at danger, %.
    pub fn danger_while_nothing_closes_pct(&self) -> f64 {
        100.0 * self.danger_while_nothing_closes_ticks as f64
            / self.nothing_closes_ticks.max(1) as f64
    }
}

/// Rear summary of rule `rule` over all episodes driven by `kind`: events and danger while
/// nothing closes from every group, false warnings from the stop-and-go and random drives.
pub fn rear_summary(records: &[EpisodeRecord], kind: ControllerKind, rule: usize) -> RearSummary {
    let mut s = RearSummary::default();
    let mut leads = Vec::new();
    for r in records.iter().filter(|r| r.controller == kind) {
        let m = &r.metrics.rear[rule];
        leads.extend(m.threat_lead_times_s.iter().copied());
        s.zone_entries += m.zone_lead_times_s.len();
        s.zone_entries_warned_1p5s += m.zone_lead_times_s.iter().filter(|&&t| t >= 1.5).count();
        s.nothing_closes_ticks += u64::from(r.metrics.nothing_closes_ticks);
        s.danger_while_nothing_closes_ticks += u64::from(m.danger_while_nothing_closes_ticks);
        if r.case.group == CaseGroup::FalseWarning {
            s.false_warnings += m.false_warnings;
            s.hours += r.metrics.duration_s / 3600.0;
        }
    }
    s.events = leads.len();
    s.warned_1p5s = leads.iter().filter(|&&t| t >= 1.5).count();
    s.missed = leads.iter().filter(|t| t.is_nan()).count();
    let mut finite: Vec<f64> = leads.iter().copied().filter(|t| t.is_finite()).collect();
    finite.sort_by(f64::total_cmp);
    s.median_lead_s = finite.get(finite.len() / 2).copied().unwrap_or(f64::NAN);
    s
}

/// A mean with one decimal, or "–" when there was nothing to average.
fn or_dash(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.1}")
    } else {
        "–".to_string()
    }
}

fn met(ok: bool) -> &'static str {
    if ok {
        "**met**"
    } else {
        "**missed**"
    }
}

/// The Markdown report.
pub fn write_markdown(
    path: &Path,
    records: &[EpisodeRecord],
    oracle: &[OracleRecord],
    info: &RunInfo,
) -> Result<()> {
    let mut s = String::new();
    let sum = control_summary(records);
    writeln!(s, "# Experiment results\n")?;
    writeln!(s, "- command: `{}`", info.command)?;
    writeln!(
        s,
        "- episodes: {} ({} seeds per case, from {}{}), {} worker threads, {:.0} s wall",
        records.len(),
        info.seeds,
        info.first_seed,
        if info.reduced { ", reduced grid" } else { "" },
        info.threads,
        info.wall_s
    )?;
    if info.gvf {
        writeln!(s, "- GVF models: {}", info.models.join(", "))?;
    } else {
        writeln!(
            s,
            "- GVF models: not used (`--no-gvf`): GVF controllers and the rear alert did not run"
        )?;
    }
    writeln!(s, "- MPC next-state model: {}\n", info.mpc_model)?;

    writeln!(
        s,
        "## Control: paper scenarios and grid ({} control episodes per controller)\n",
        sum.values().next().map_or(0, |c| c.episodes)
    )?;
    writeln!(s, "| controller | front coll. | rear coll. | coll. in cases where ACC/CA had none (cases) | per seed: coll. where ACC/CA had none / ACC/CA's where this had none | front-zone time s (mean) | zone time / ACC/CA | RMS jerk m/s³ | jerk / ACC/CA | max decel m/s² | min gap m | stop distance m | came to rest | gap at rest m | predictions/step | model rows/step | compute µs mean | compute µs p99 (max) |")?;
    writeln!(
        s,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for (k, c) in &sum {
        writeln!(
            s,
            "| {} | {} | {} | {} ({}) | {} / {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {} | {}/{} | {} | {:.0} | {:.0} | {:.1} | {:.1} |",
            k.name(), c.front_collisions, c.rear_collisions, c.collisions_in_acc_clean_cases,
            c.acc_clean_cases, c.collisions_acc_clean, c.acc_collisions_self_clean, c.zone_time_s,
            c.zone_time_vs_acc, c.rms_jerk, c.jerk_vs_acc, c.max_decel, c.min_gap,
            or_dash(c.standing_gap), c.rested_episodes, c.standing_episodes, or_dash(c.stop_gap),
            c.predictions, c.model_rows, c.compute_mean_us, c.compute_p99_us
        )?;
    }
    writeln!(
        s,
        "\nStop distance: the closest gap to the lead while it stood (< 0.1 m/s), mean over the \
         episodes with a standing lead; came to rest: those in which the ego fell below 0.1 m/s \
         behind it (the others were still rolling slowly towards it when it drove off or the \
         episode ended); gap at rest: mean over those. Collisions in cases where ACC/CA had \
         none: over the cases (all seeds) without an ACC/CA collision, their number in \
         brackets; per seed: the same (case, seed) compared, both ways."
    )?;

    writeln!(
        s,
        "\n## Paper scenarios (100 km/h target, rear vehicle; mean over seeds)\n"
    )?;
    writeln!(s, "| scenario | controller | collisions | min gap m | stop distance m | came to rest | max decel m/s² | front-zone time s | RMS jerk m/s³ |")?;
    writeln!(s, "|---|---|---|---|---|---|---|---|---|")?;
    for scen in ["emergency-stop", "follow-and-stop"] {
        for k in ControllerKind::ALL {
            let v: Vec<&EpisodeRecord> = records
                .iter()
                .filter(|r| {
                    r.case.group == CaseGroup::Paper && r.case.id == scen && r.controller == k
                })
                .collect();
            if v.is_empty() {
                continue;
            }
            writeln!(
                s,
                "| {scen} | {} | {}/{} | {:.1} | {} | {}/{} | {:.2} | {:.2} | {:.2} |",
                k.name(),
                v.iter().filter(|r| r.metrics.collision.is_some()).count(),
                v.len(),
                mean(v.iter().map(|r| r.metrics.min_gap_m)),
                or_dash(mean(v.iter().filter_map(|r| r.metrics.standing_gap_m))),
                v.iter().filter(|r| r.metrics.stop_gap_m.is_some()).count(),
                v.len(),
                mean(v.iter().map(|r| r.metrics.max_decel_mps2)),
                mean(v.iter().map(|r| r.metrics.front_zone_time_s)),
                mean(v.iter().map(|r| r.metrics.rms_jerk_mps3)),
            )?;
        }
    }

    writeln!(s, "\n## Grid: collisions / episodes by initial ego speed\n")?;
    let kinds: Vec<ControllerKind> = sum.keys().copied().collect();
    write!(s, "| ego km/h |")?;
    for k in &kinds {
        write!(s, " {} |", k.name())?;
    }
    writeln!(s)?;
    writeln!(s, "|---|{}", "---|".repeat(kinds.len()))?;
    for v in GRID_SPEEDS_KMH {
        let row: Vec<&EpisodeRecord> = records
            .iter()
            .filter(|r| r.case.group == CaseGroup::Grid && r.case.ego_kmh == v)
            .collect();
        if row.is_empty() {
            continue;
        }
        write!(s, "| {v:.0} |")?;
        for k in &kinds {
            let e: Vec<_> = row.iter().filter(|r| r.controller == *k).collect();
            let c = e.iter().filter(|r| r.metrics.collision.is_some()).count();
            write!(s, " {c}/{} |", e.len())?;
        }
        writeln!(s)?;
    }

    let gvf_kinds: Vec<ControllerKind> = kinds.clone();
    if info.gvf {
        writeln!(
            s,
            "\n## Rear alert (the daemon's alert on the rear GVF, whichever controller drives)\n"
        )?;
        writeln!(s, "A rear threat is a vehicle inside the rear zone (d_min + τ·v_rear) closing faster than {THREAT_CLOSING_MPS} m/s, after ≥ 1 s without one; a rear-zone entry is the zone occupied after ≥ 1 s clear, closing or not (the paper's event). A warning is false when no vehicle enters the rear zone within 5 s. The threat rule is the daemon's default (`rear_alert.rule`); the prediction rule is the paper's alert, run beside it on the same ticks.\n")?;
        writeln!(s, "| driving controller | rule | rear threats | warned ≥ 1.5 s ahead | missed | median lead s | rear-zone entries warned ≥ 1.5 s ahead | false warnings | simulated h (stop-and-go + random) | false warnings / h | danger while nothing closes (ticks) |")?;
        writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|")?;
        for k in &gvf_kinds {
            for (rule, rule_name) in RULE_NAMES.iter().enumerate() {
                let r = rear_summary(records, *k, rule);
                writeln!(
                    s,
                    "| {} | {} | {} | {} ({:.0}%) | {} | {:.2} | {} of {} ({:.0}%) | {} | {:.2} | {:.2} | {:.2}% ({} of {}) |",
                    k.name(),
                    rule_name,
                    r.events,
                    r.warned_1p5s,
                    100.0 * r.warned_1p5s as f64 / r.events.max(1) as f64,
                    r.missed,
                    r.median_lead_s,
                    r.zone_entries_warned_1p5s,
                    r.zone_entries,
                    100.0 * r.zone_entries_warned_1p5s as f64 / r.zone_entries.max(1) as f64,
                    r.false_warnings,
                    r.hours,
                    r.false_warnings as f64 / r.hours.max(1e-9),
                    r.danger_while_nothing_closes_pct(),
                    r.danger_while_nothing_closes_ticks,
                    r.nothing_closes_ticks
                )?;
            }
        }
    }

    write_rear_section(&mut s, records, oracle)?;

    writeln!(s, "\n## Targets\n")?;
    let acc = sum.get(&ControllerKind::AccCa);
    let mpc_pred = sum
        .get(&ControllerKind::Mpc)
        .map_or(f64::NAN, |c| c.predictions);
    for k in [
        ControllerKind::RuleTarget,
        ControllerKind::RuleSpeed,
        ControllerKind::Fuzzy,
    ] {
        let Some(c) = sum.get(&k) else {
            writeln!(s, "- {}: not run", k.name())?;
            continue;
        };
        writeln!(
            s,
            "- {}: 0 collisions on every case where ACC/CA has none — {} ({} in the {} cases where ACC/CA had none on any seed; per seed, stricter: {} episode(s) with a collision where ACC/CA's same seed had none, {} the other way round); front-zone time ≤ 1.2× ACC/CA — {} ({:.2}×); RMS jerk ≤ ACC/CA — {} ({:.2}×)",
            k.name(),
            met(c.acc_clean_cases > 0 && c.collisions_in_acc_clean_cases == 0),
            c.collisions_in_acc_clean_cases,
            c.acc_clean_cases,
            c.collisions_acc_clean,
            c.acc_collisions_self_clean,
            met(c.zone_time_vs_acc <= 1.2),
            c.zone_time_vs_acc,
            met(c.jerk_vs_acc <= 1.0),
            c.jerk_vs_acc
        )?;
    }
    if let Some(c) = sum.get(&ControllerKind::Fuzzy) {
        writeln!(
            s,
            "- fuzzy ≤ 21 predictions/step against the MPC's — {} ({:.0} vs {:.0})",
            met(c.predictions <= 21.0),
            c.predictions,
            mpc_pred
        )?;
    }
    if info.gvf {
        // The alert runs whichever controller drives: checked with each GVF controller and
        // with ACC/CA driving.
        for k in [
            ControllerKind::RuleTarget,
            ControllerKind::RuleSpeed,
            ControllerKind::Fuzzy,
            ControllerKind::AccCa,
        ] {
            let r = rear_summary(records, k, 0);
            if r.events == 0 && r.hours == 0.0 {
                continue;
            }
            let frac = r.warned_1p5s as f64 / r.events.max(1) as f64;
            let per_h = r.false_warnings as f64 / r.hours.max(1e-9);
            writeln!(
                s,
                "- rear warning ≥ 1.5 s ahead in ≥ 95% of rear threats ({} driving, threat rule) — {} ({:.0}% of {}); ≤ 1 false warning/h — {} ({:.2}/h over {:.2} h); no danger while nothing closes — {} ({:.2}% of {} ticks)",
                k.name(),
                met(r.events > 0 && frac >= 0.95),
                100.0 * frac,
                r.events,
                met(r.hours > 0.0 && per_h <= 1.0),
                per_h,
                r.hours,
                met(r.danger_while_nothing_closes_ticks == 0),
                r.danger_while_nothing_closes_pct(),
                r.nothing_closes_ticks
            )?;
        }
    }
    if acc.is_none() {
        writeln!(s, "- ACC/CA did not run: no baseline for the ratios")?;
    }
    std::fs::write(path, s)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::cases::build_cases;
    use crate::experiments::metrics::EpisodeMetrics;

    fn record(case: &str, seed: u64, k: ControllerKind, collision: bool) -> EpisodeRecord {
        let mut c = build_cases(true, 1, 1)
            .into_iter()
            .find(|c| c.group == CaseGroup::Grid)
            .unwrap();
        c.id = case.to_string();
        EpisodeRecord {
            case: c,
            seed,
            controller: k,
            metrics: EpisodeMetrics {
                collision: collision.then_some("rear"),
                front_zone_time_s: 1.0,
                rms_jerk_mps3: 1.0,
                ..Default::default()
            },
            trace: Vec::new(),
        }
    }

    #[test]
    fn collisions_are_scored_per_case_and_per_seed() {
        use ControllerKind::{AccCa, RuleTarget};
        let records = vec![
            // Case a: ACC/CA clean on both seeds, the rule hit once: counts per case and per seed.
            record("a", 1, AccCa, false),
            record("a", 2, AccCa, false),
            record("a", 1, RuleTarget, false),
            record("a", 2, RuleTarget, true),
            // Case b: ACC/CA hit on seed 1 only, the rule on seed 2 only: per seed only.
            record("b", 1, AccCa, true),
            record("b", 2, AccCa, false),
            record("b", 1, RuleTarget, false),
            record("b", 2, RuleTarget, true),
            // Case c: both clean.
            record("c", 1, AccCa, false),
            record("c", 1, RuleTarget, false),
        ];
        let sum = control_summary(&records);
        let rule = &sum[&RuleTarget];
        assert_eq!(rule.acc_clean_cases, 2);
        assert_eq!(rule.collisions_in_acc_clean_cases, 1);
        assert_eq!(rule.collisions_acc_clean, 2);
        assert_eq!(rule.acc_collisions_self_clean, 1);
        let acc = &sum[&AccCa];
        assert_eq!(
            (acc.acc_clean_cases, acc.collisions_in_acc_clean_cases),
            (2, 0)
        );
    }
}
