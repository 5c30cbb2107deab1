//! Tables, target checks, the model README and the Figure-3 plots of `eval-predictions`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use gvf_core::cumulant::{Cumulant, GAMMAS};
use gvf_train::evaluate::{predict_episode, EvalEpisode, GammaStats};
use gvf_train::net::GvfNet;
use plotters::style::RGBColor;

use super::inputs::{EvalArgs, Loaded};
use super::plot::{plot_panels, Line, Panel};

/// One (model, case) line of results.
pub struct Row {
    /// Model.
    pub cumulant: Cumulant,
    /// Case name (`all` = pooled).
    pub case: String,
    /// Episodes.
    pub episodes: usize,
    /// Per gamma.
    pub stats: Vec<GammaStats>,
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}

impl Row {
    /// A row.
    pub fn new(cumulant: Cumulant, case: &str, episodes: usize, stats: Vec<GammaStats>) -> Self {
        Row {
            cumulant,
            case: case.into(),
            episodes,
            stats,
        }
    }

    /// Add this row's numbers to a card's metrics map as `eval.CASE.gamma_G.NAME`.
    pub fn insert_metrics(&self, m: &mut BTreeMap<String, f64>) {
        for s in &self.stats {
            let k = |name: &str| format!("eval.{}.gamma_{}.{name}", self.case, s.gamma);
            for (name, v) in [
                ("rmse", s.rmse),
                ("corr", s.corr),
                ("auc", s.auc),
                ("auc_safe_now", s.auc_safe_now),
                ("auc_true_gap", s.auc_true_gap),
                ("lead_s", s.lead_s),
            ] {
                if let Some(v) = v {
                    m.insert(k(name), v);
                }
            }
            m.insert(k("n"), s.n as f64);
        }
    }
}

/// The longest alarm lead a perfect predictor can give at threshold `beta`, seconds at
/// `hz`: with the box occupied from step k on, the return is 1 − γ^k, below β only while
/// k < ln(1 − β) / ln γ.
fn ideal_lead_s(gamma: f64, beta: f64, hz: f64) -> f64 {
    (1.0 - beta).ln() / gamma.ln() / hz
}

/// The outcome of one target check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    Met,
    Missed,
    /// Not attainable by any predictor at this gamma and beta (a rear lead time whose
    /// perfect-predictor bound is below the target): reported, not judged.
    Bounded,
}

impl Verdict {
    fn of(ok: bool) -> Self {
        if ok {
            Verdict::Met
        } else {
            Verdict::Missed
        }
    }
}

/// Target checks as (description, value, verdict).
fn targets(rows: &[Row], beta: f64) -> Vec<(String, String, Verdict)> {
    let mut out = Vec::new();
    for r in rows.iter().filter(|r| r.case == "all") {
        let name = r.cumulant.model_stem();
        for s in &r.stats {
            let limit = if s.gamma == GAMMAS[0] {
                Some(0.08)
            } else if s.gamma == GAMMAS[2] {
                Some(0.12)
            } else {
                None
            };
            if let (Some(l), Some(v)) = (limit, s.rmse) {
                out.push((
                    format!("{name} RMSE at gamma {} <= {l}", s.gamma),
                    format!("{v:.4}"),
                    Verdict::of(v <= l),
                ));
            }
            if r.cumulant != Cumulant::Speed {
                // "Unsafe within the horizon" means a vehicle inside the box (the simulator's
                // true gap); the AUC against the measured cumulant, which also counts single
                // scans of clutter in the box, is shown beside it.
                if let Some(a) = s.auc_true_gap {
                    let measured = s.auc.map_or(String::new(), |v| {
                        format!(" (labels from the measured cumulant: {v:.4})")
                    });
                    out.push((
                        format!(
                            "{name} AUC (vehicle in the box) at gamma {} >= 0.95",
                            s.gamma
                        ),
                        format!("{a:.4}{measured}"),
                        Verdict::of(a >= 0.95),
                    ));
                }
            }
        }
    }
    for r in rows.iter().filter(|r| {
        r.cumulant == Cumulant::Rear && (r.case == "rear-approach" || r.case == "hard-brake")
    }) {
        for s in &r.stats {
            let v = s.lead_s.unwrap_or(0.0);
            let ideal = ideal_lead_s(s.gamma as f64, beta, gvf_train::evaluate::HZ as f64);
            out.push((
                format!("rear lead time in {} at gamma {} >= 1.5 s", r.case, s.gamma),
                format!(
                    "{v:.2} s ({} events; a perfect predictor: {ideal:.2} s at beta {beta})",
                    s.lead_events
                ),
                if ideal < 1.5 {
                    Verdict::Bounded
                } else {
                    Verdict::of(v >= 1.5 && s.lead_events > 0)
                },
            ));
        }
    }
    out
}

fn markdown_table(rows: &[Row]) -> String {
    let mut s = String::new();
    s.push_str("| model | case | episodes | gamma | n | RMSE | corr | AUC | AUC (safe now) | AUC (true gap) | lead (s) | events |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        for g in &r.stats {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.cumulant.model_stem(),
                r.case,
                r.episodes,
                g.gamma,
                g.n,
                opt(g.rmse, 4),
                opt(g.corr, 3),
                opt(g.auc, 3),
                opt(g.auc_safe_now, 3),
                opt(g.auc_true_gap, 3),
                opt(g.lead_s, 2),
                g.lead_events
            );
        }
    }
    s
}

fn targets_markdown(rows: &[Row], beta: f64) -> String {
    let mut s = String::from("| target | value | met |\n|---|---|---|\n");
    for (d, v, verdict) in targets(rows, beta) {
        let mark = match verdict {
            Verdict::Met => "yes",
            Verdict::Missed => "**no**",
            Verdict::Bounded => "n/a: below the perfect-predictor bound",
        };
        let _ = writeln!(s, "| {d} | {v} | {mark} |");
    }
    s
}

/// Write `eval.csv` and `eval.md` into `out`; returns the text table for the terminal.
pub fn write_reports(out: &Path, rows: &[Row], args: &EvalArgs) -> Result<String> {
    let mut csv = String::from(
        "model,case,episodes,gamma,n,rmse,corr,auc,auc_safe_now,auc_true_gap,lead_s,lead_events\n",
    );
    let mut text = String::new();
    let _ = writeln!(
        text,
        "{:<13} {:<16} {:>6} {:>7} {:>8} {:>6} {:>6} {:>6} {:>8} {:>6}",
        "model", "case", "gamma", "n", "RMSE", "corr", "AUC", "AUCsafe", "lead(s)", "events"
    );
    for r in rows {
        for g in &r.stats {
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{},{},{},{},{},{}",
                r.cumulant.model_stem(),
                r.case,
                r.episodes,
                g.gamma,
                g.n,
                g.rmse.map_or(String::new(), |v| v.to_string()),
                g.corr.map_or(String::new(), |v| v.to_string()),
                g.auc.map_or(String::new(), |v| v.to_string()),
                g.auc_safe_now.map_or(String::new(), |v| v.to_string()),
                g.auc_true_gap.map_or(String::new(), |v| v.to_string()),
                g.lead_s.map_or(String::new(), |v| v.to_string()),
                g.lead_events
            );
            let _ = writeln!(
                text,
                "{:<13} {:<16} {:>6} {:>7} {:>8} {:>6} {:>6} {:>6} {:>8} {:>6}",
                r.cumulant.model_stem(),
                r.case,
                g.gamma,
                g.n,
                opt(g.rmse, 4),
                opt(g.corr, 3),
                opt(g.auc, 3),
                opt(g.auc_safe_now, 3),
                opt(g.lead_s, 2),
                g.lead_events
            );
        }
    }
    text.push_str("\ntargets:\n");
    for (d, v, verdict) in targets(rows, args.beta as f64) {
        let mark = match verdict {
            Verdict::Met => "met",
            Verdict::Missed => "MISSED",
            Verdict::Bounded => "n/a",
        };
        let _ = writeln!(text, "  [{mark}] {d}: {v}");
    }
    std::fs::write(out.join("eval.csv"), csv)?;
    let md = format!(
        "# GVF prediction evaluation\n\nHeld-out seeds (seed {}), {} episodes per case, ego following the target policy; beta = {}.\n\n{}\n## Targets\n\n{}",
        args.seed,
        args.episodes,
        args.beta,
        markdown_table(rows),
        targets_markdown(rows, args.beta as f64)
    );
    std::fs::write(out.join("eval.md"), md)?;
    Ok(text)
}

/// The model README: what each model is, how it was trained, its metrics, the date.
pub fn write_readme(path: &Path, rows: &[Row], models: &[Loaded], args: &EvalArgs) -> Result<()> {
    let mut s = String::from("# Shipped GVF models\n\n");
    s.push_str("Trained by `gvf-tools train` (TD(0) with experience replay, paper Algorithm 1) in the project's own simulator; evaluated by `gvf-tools eval-predictions`. Each `NAME.onnx` (ir 8, opset 17, input `features` [N, F], output `predictions` [N, 3] for gamma 0.95, 0.975, 0.983) has its card `NAME.card.json` (schema, sha256, policies, training command, metrics).\n\n");
    let _ = writeln!(s, "Evaluated {} (UTC) with `gvf-tools eval-predictions --models {} --out {} --episodes {} --seed {} --beta {} --readme {}`.\n", utc_now(), args.models.display(), args.out.display(), args.episodes, args.seed, args.beta, path.display());
    s.push_str("## Models\n\nThe behaviour policy mu (a Wiener walk on the commanded speed with uniform resets) collects the data; the target policy pi = N(a, sigma^2) is the question each GVF answers (\"what if I keep doing what I'm doing?\"): the TD target samples a' ~ pi, so pi may spread less than mu explores. The held-out evaluation drives with pi. Sigmas are m/s per step.\n\n| model | feature schema | steps | transitions | seed | train wall (s) | mu sigma | mu reset probability | pi sigma |\n|---|---|---|---|---|---|---|---|---|\n");
    for m in models {
        let c = &m.card;
        let _ = writeln!(
            s,
            "| {} | {} v{} ({} columns) | {} | {} | {} | {} | {} | {} | {} |",
            c.onnx_file,
            c.feature_schema.id,
            c.feature_schema.version,
            c.feature_schema.names.len(),
            c.training.steps,
            c.training.transitions,
            c.training.seed,
            c.metrics
                .get("train.wall_s")
                .map_or("-".into(), |v| format!("{v:.0}")),
            c.behaviour_policy.sigma_mps,
            c.behaviour_policy.reset_probability,
            c.target_policy.sigma_mps
        );
    }
    s.push_str("\n## Training commands\n\n");
    for m in models {
        let _ = writeln!(s, "```\n{}\n```\n", m.card.training.command);
    }
    s.push_str("## Targets\n\n");
    s.push_str("\"Unsafe within the horizon\" (the AUC's label) is a vehicle inside the box within round(1/(1-gamma)) steps, from the simulator's true gaps; the AUC against labels from the measured cumulant, which also counts single radar scans of clutter or ghosts in the box that no prediction can anticipate, is shown beside it. The RMSE is against the realised return of the measured cumulant. A lead time at threshold beta is bounded by what a perfect predictor gives (shown): below 1.5 s at gamma 0.95 and 0.975 with beta 0.5.\n\n");
    s.push_str(&targets_markdown(rows, args.beta as f64));
    s.push_str("\n## All metrics\n\n");
    s.push_str(&markdown_table(rows));
    std::fs::write(path, s)?;
    Ok(())
}

fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let days = secs / 86_400;
    let (h, m) = ((secs % 86_400) / 3600, (secs % 3600) / 60);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let mo = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(mo <= 2);
    format!("{y:04}-{mo:02}-{d:02} {h:02}:{m:02}")
}

const GAMMA_COLORS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
];

/// Figure 3 for one episode driven by `driver` (named in the captions): `eval-CASE.png` and
/// `.svg` in `out`; returns the files written.
pub fn fig3(
    out: &Path,
    case: &str,
    driver: &str,
    ep: &EvalEpisode,
    front: &GvfNet,
    rear: &GvfNet,
) -> Result<Vec<PathBuf>> {
    let h = GAMMAS.len();
    let pf = predict_episode(front, ep, Cumulant::Front)?;
    let pr = predict_episode(rear, ep, Cumulant::Rear)?;
    let t: Vec<f64> = ep.steps.iter().map(|s| s.t_s as f64).collect();
    let series = |pred: &[f32], k: usize| -> Vec<(f64, f64)> {
        t.iter()
            .enumerate()
            .map(|(i, &ti)| (ti, pred[i * h + k] as f64))
            .collect()
    };
    let signal = |f: &dyn Fn(usize) -> f32| -> Vec<(f64, f64)> {
        t.iter()
            .enumerate()
            .map(|(i, &ti)| (ti, f(i) as f64))
            .collect()
    };
    let mut front_lines: Vec<Line> = (0..h)
        .map(|k| Line {
            name: format!("gamma {}", GAMMAS[k]),
            color: GAMMA_COLORS[k],
            points: series(&pf, k),
        })
        .collect();
    front_lines.push(Line {
        name: "front safe c_f".into(),
        color: RGBColor(0, 0, 0),
        points: signal(&|i| ep.steps[i].front_safe_now),
    });
    let mut rear_lines: Vec<Line> = (0..h)
        .map(|k| Line {
            name: format!("gamma {}", GAMMAS[k]),
            color: GAMMA_COLORS[k],
            points: series(&pr, k),
        })
        .collect();
    rear_lines.push(Line {
        name: "rear safe c_r".into(),
        color: RGBColor(0, 0, 0),
        points: signal(&|i| ep.steps[i].rear_safe_now),
    });
    let dist = vec![
        Line {
            name: "front range".into(),
            color: RGBColor(214, 39, 40),
            points: signal(&|i| ep.steps[i].front_range_m),
        },
        Line {
            name: "front box h_f".into(),
            color: RGBColor(255, 152, 150),
            points: signal(&|i| ep.steps[i].front_box_m),
        },
        Line {
            name: "rear range".into(),
            color: RGBColor(31, 119, 180),
            points: signal(&|i| ep.steps[i].rear_range_m),
        },
        Line {
            name: "rear box h_r".into(),
            color: RGBColor(174, 199, 232),
            points: signal(&|i| ep.steps[i].rear_box_m),
        },
    ];
    let panels = [
        Panel {
            caption: format!("{case}, {driver} driving: front safety predictions"),
            y_label: "prediction".into(),
            y_range: Some((-0.02, 1.05)),
            lines: front_lines,
        },
        Panel {
            caption: format!("{case}, {driver} driving: rear safety predictions"),
            y_label: "prediction".into(),
            y_range: Some((-0.02, 1.05)),
            lines: rear_lines,
        },
        Panel {
            caption: format!("{case}, {driver} driving: ranges and safety boxes"),
            y_label: "distance (m)".into(),
            y_range: None,
            lines: dist,
        },
    ];
    let mut files = Vec::new();
    for ext in ["png", "svg"] {
        let p = out.join(format!("eval-{case}.{ext}"));
        plot_panels(&p, &panels)?;
        files.push(p);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lead_rows_below_the_perfect_predictor_bound_are_not_judged() {
        let stat = |gamma: f32, lead: f64| GammaStats {
            gamma,
            lead_s: Some(lead),
            lead_events: 8,
            ..GammaStats::default()
        };
        let rows = [Row::new(
            Cumulant::Rear,
            "rear-approach",
            8,
            vec![stat(0.95, 0.7), stat(0.983, 1.4)],
        )];
        let t = targets(&rows, 0.5);
        assert_eq!(t.len(), 2);
        // gamma 0.95 at beta 0.5: a perfect predictor gives 0.68 s < 1.5 s.
        assert_eq!(t[0].2, Verdict::Bounded);
        // gamma 0.983: 2.02 s is attainable, so 1.4 s is a miss.
        assert_eq!(t[1].2, Verdict::Missed);
        let rows = [Row::new(
            Cumulant::Rear,
            "hard-brake",
            8,
            vec![stat(0.983, 1.6)],
        )];
        assert_eq!(targets(&rows, 0.5)[0].2, Verdict::Met);
    }

    #[test]
    fn ideal_lead_matches_the_discounted_return() {
        // gamma 0.95 at 20 Hz, beta 0.5: 1 - 0.95^13 = 0.487 < 0.5 <= 1 - 0.95^14 = 0.512.
        let l = ideal_lead_s(0.95, 0.5, 20.0);
        assert!(l > 13.0 / 20.0 && l < 14.0 / 20.0, "{l}");
        assert!((ideal_lead_s(0.983, 0.5, 20.0) - 2.02).abs() < 0.01);
    }
}
