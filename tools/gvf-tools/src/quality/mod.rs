//! `gvf-tools quality`: the daemon's online prediction-quality monitor closed loop against the
//! simulator on held-out episodes of the training distribution, in the nominal world (how often
//! the flag is set falsely, per simulated hour) and in shifted worlds (how soon after the
//! shift it is set, what the controller did, collisions); prints a Markdown report. With
//! `--calibrate` it records the nominal windows' largest figures in the model cards as their
//! closed-loop reference.

mod worlds;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use gvf_core::model_card::ModelCard;
use gvf_core::quality::{closed_loop_key, STATISTICS};
use gvf_safetyd::output::{OutputSink, Telemetry};
use gvf_safetyd::setup::prepare;
use gvf_sim::World;
use gvf_train::card::write_card;
use gvf_train::sim_env::{episode_seed, EVAL_STREAM};
use msg_types::{AccCommand, GvfQuality, LcmMessage, SafetyState};

use crate::demo::episode::run_world;
use worlds::ShiftedWorld;

/// `gvf-tools quality` arguments.
#[derive(clap::Args, Debug)]
pub struct QualityArgs {
    /// Which world: `nominal`, one of the shifted ones, or `all`.
    #[arg(long, default_value = "all")]
    pub world: String,
    /// Simulated hours of nominal traffic (episodes until their simulated time reaches it).
    #[arg(long, default_value_t = 5.0)]
    pub hours: f64,
    /// Episodes per shifted world.
    #[arg(long, default_value_t = 10)]
    pub episodes: u64,
    /// Run seed: episode k is the simulator's held-out evaluation stream's episode k.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// When the shifted worlds' shift starts, s from the episode's start.
    #[arg(long, default_value_t = 30.0)]
    pub shift_start_s: f64,
    /// The slow-speed-control world's speed-control lag, s (training: 0.6).
    #[arg(long, default_value_t = 2.1)]
    pub slow_lag_tau_s: f64,
    /// Run the nominal world for `--hours` with the fallback off and write its windows'
    /// largest RMSE, |bias| and mean |TD error| per model, gamma and window into the model
    /// cards the config names (`quality.closed_loop.*`): the daemon's closed-loop reference.
    /// Use a seed the evaluation does not use.
    #[arg(long)]
    pub calibrate: bool,
    /// The daemon's TOML configuration file (built-in defaults without it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Also write the report to this Markdown file.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// One row of `gvf_quality_t` (model, gamma, window): its largest RMSE, |bias| and mean |TD
/// error| (the order of `STATISTICS`) and its largest figure over threshold, over the
/// windows with enough counted ticks to take part in the decision.
#[derive(Debug, Clone)]
struct RowMax {
    name: String,
    cumulant: i8,
    gamma: f32,
    window_s: f32,
    values: [f64; 3],
    /// Sums of the figures over the windows that took part, and how many.
    sums: [f64; 3],
    windows: u64,
    /// Largest figure / its threshold (1 sets the flag; 0 when none had a threshold).
    ratio: f64,
}

impl RowMax {
    fn merge(rows: &mut Vec<RowMax>, other: &[RowMax]) {
        for o in other {
            match rows.iter_mut().find(|r| r.name == o.name) {
                Some(r) => {
                    for (a, b) in r.values.iter_mut().zip(o.values) {
                        *a = a.max(b);
                    }
                    for (a, b) in r.sums.iter_mut().zip(o.sums) {
                        *a += b;
                    }
                    r.windows += o.windows;
                    r.ratio = r.ratio.max(o.ratio);
                }
                None => rows.push(o.clone()),
            }
        }
    }
}

/// Reads an episode's `gvf_quality_t` messages: the first one with the flag set (which rows
/// were over their threshold) and, per row, the largest figures from tick `from_tick` on.
struct QualitySink {
    min_counted_ticks: i32,
    from_tick: i64,
    first_unreliable: Option<GvfQuality>,
    rows: Vec<RowMax>,
}

impl OutputSink for QualitySink {
    fn publish(&mut self, _utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        if channel != msg_types::channels::GVF_QUALITY {
            return Ok(());
        }
        let q = GvfQuality::decode(data).map_err(std::io::Error::other)?;
        if self.rows.is_empty() {
            self.rows = (0..q.num_rows as usize)
                .map(|r| RowMax {
                    name: row_name(&q, r),
                    cumulant: q.cumulant[r],
                    gamma: q.gamma[r],
                    window_s: q.window_s[r],
                    values: [0.0; 3],
                    sums: [0.0; 3],
                    windows: 0,
                    ratio: 0.0,
                })
                .collect();
        }
        if q.tick >= self.from_tick {
            for (r, row) in self.rows.iter_mut().enumerate() {
                if q.counted_ticks[r] < self.min_counted_ticks {
                    continue;
                }
                let values = [q.rmse[r], q.bias[r].abs(), q.mean_abs_td_error[r]].map(f64::from);
                let thresholds = [
                    q.threshold_rmse[r],
                    q.threshold_abs_bias[r],
                    q.threshold_mean_abs_td_error[r],
                ];
                row.windows += 1;
                for (((m, sum), v), t) in row
                    .values
                    .iter_mut()
                    .zip(row.sums.iter_mut())
                    .zip(values)
                    .zip(thresholds)
                {
                    *m = m.max(v);
                    *sum += v;
                    let ratio = v / f64::from(t);
                    if ratio.is_finite() {
                        row.ratio = row.ratio.max(ratio);
                    }
                }
            }
        }
        if q.unreliable == 1 && self.first_unreliable.is_none() && q.tick >= self.from_tick {
            self.first_unreliable = Some(q);
        }
        Ok(())
    }
}

/// What one episode showed.
#[derive(Debug, Clone, Default)]
struct EpisodeResult {
    duration_s: f64,
    /// Times the flag went from clear to set.
    sets: u32,
    /// Of those, before the shift started.
    sets_before_shift: u32,
    /// The flag was set when the shift started.
    set_at_shift: bool,
    /// The episode reached the shift's start.
    reached_shift: bool,
    /// Time of the first set at or after the shift's start, s from the episode start.
    first_set_s: Option<f64>,
    unreliable_s: f64,
    fallback_s: f64,
    /// Mean ego speed while the fallback commanded, m/s.
    fallback_speed_sum_mps: f64,
    /// Rows over their threshold when the flag was first published set after the shift.
    over_rows: Vec<String>,
    /// Per row, the largest figures after the shift.
    rows: Vec<RowMax>,
    collision: Option<String>,
    min_gap_m: Option<f64>,
}

fn row_name(q: &GvfQuality, r: usize) -> String {
    let model = match q.cumulant[r] {
        GvfQuality::CUMULANT_FRONT => "front",
        GvfQuality::CUMULANT_REAR => "rear",
        _ => "speed",
    };
    format!("{model} γ={} {} s", q.gamma[r], q.window_s[r])
}

fn run_one(
    config: &gvf_safetyd::config::Config,
    models: gvf_safetyd::stages::Models,
    world: World,
    label: (&str, u64),
    shift_start_s: f64,
    telemetry: &mut Telemetry,
) -> Result<(EpisodeResult, gvf_safetyd::stages::Models)> {
    let dt_s = config.period_s();
    let mut r = EpisodeResult::default();
    let mut was_set = false;
    let mut ticks = 0u64;
    let shift_tick = (shift_start_s / dt_s).round() as u64;
    let mut sink = QualitySink {
        min_counted_ticks: config.quality.min_counted_ticks as i32,
        from_tick: shift_tick as i64,
        first_unreliable: None,
        rows: Vec::new(),
    };
    let (summary, models) = run_world(
        config,
        models,
        world,
        label,
        telemetry,
        &mut sink,
        &mut |w, out| {
            let set = out.safety.status_flags & SafetyState::STATUS_PREDICTIONS_UNRELIABLE != 0;
            if ticks == shift_tick {
                r.reached_shift = true;
                r.set_at_shift = was_set;
            }
            if set && !was_set {
                r.sets += 1;
                if ticks < shift_tick {
                    r.sets_before_shift += 1;
                } else {
                    r.first_set_s.get_or_insert(ticks as f64 * dt_s);
                }
            }
            was_set = set;
            if set {
                r.unreliable_s += dt_s;
            }
            if out.acc.mode == AccCommand::MODE_FALLBACK {
                r.fallback_s += dt_s;
                r.fallback_speed_sum_mps += w.ego().speed_mps * dt_s;
            }
            ticks += 1;
        },
    )?;
    r.duration_s = ticks as f64 * dt_s;
    r.collision = summary.collision;
    r.min_gap_m = summary.min_gap_m;
    r.rows = sink.rows;
    if let Some(q) = &sink.first_unreliable {
        r.over_rows = (0..q.num_rows as usize)
            .filter(|&i| q.over_threshold[i] == 1)
            .map(|i| row_name(q, i))
            .collect();
    }
    Ok((r, models))
}

/// The per-row table of the largest window figures.
fn rows_table(rows: &[RowMax]) -> String {
    use std::fmt::Write as _;
    let mut s = String::from(
        "| row | RMSE: largest (mean) | \\|bias\\|: largest (mean) | mean \\|TD error\\|: largest (mean) | largest figure / threshold |\n|---|---|---|---|---|\n",
    );
    for r in rows {
        let mean = |i: usize| r.sums[i] / (r.windows.max(1) as f64);
        let _ = writeln!(
            s,
            "| {} | {:.4} ({:.4}) | {:.4} ({:.4}) | {:.5} ({:.5}) | {:.2} |",
            r.name,
            r.values[0],
            mean(0),
            r.values[1],
            mean(1),
            r.values[2],
            mean(2),
            r.ratio
        );
    }
    s
}

/// The report's section for one world.
fn section(
    world: ShiftedWorld,
    shift_start_s: f64,
    args: &QualityArgs,
    results: &[EpisodeResult],
) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let hours: f64 = results.iter().map(|r| r.duration_s).sum::<f64>() / 3600.0;
    let sets: u32 = results.iter().map(|r| r.sets).sum();
    let collisions = results.iter().filter(|r| r.collision.is_some()).count();
    let _ = writeln!(
        s,
        "### {} ({})\n",
        world.name(),
        world
            .description()
            .replace("=T", &format!("={shift_start_s}"))
            .replace("=L", &format!("={}", args.slow_lag_tau_s))
    );
    let _ = writeln!(
        s,
        "{} episodes, {:.2} simulated hours; flag set {} times ({:.2} per hour); {} collisions.\n",
        results.len(),
        hours,
        sets,
        f64::from(sets) / hours.max(1e-9),
        collisions
    );
    let mut rows: Vec<RowMax> = Vec::new();
    for r in results {
        RowMax::merge(&mut rows, &r.rows);
    }
    let _ = writeln!(
        s,
        "Per row, over the windows with enough counted ticks{}:\n\n{}",
        if world == ShiftedWorld::Nominal {
            String::new()
        } else {
            format!(" from the shift on ({shift_start_s} s)")
        },
        rows_table(&rows)
    );
    if world == ShiftedWorld::Nominal {
        return s;
    }
    let before: u32 = results.iter().map(|r| r.sets_before_shift).sum();
    let _ = writeln!(
        s,
        "Before the shift: flag set {before} times.\n\n| episode | flag set after (s from the shift) | flagged (s) | fallback (s) | mean speed in fallback (m/s) | min gap (m) | collision | rows over threshold when first published |\n|---|---|---|---|---|---|---|---|"
    );
    for (k, r) in results.iter().enumerate() {
        let delay = if !r.reached_shift {
            "ended before the shift".to_string()
        } else if r.set_at_shift {
            "set before the shift".to_string()
        } else {
            r.first_set_s
                .map(|t| t - shift_start_s)
                .map_or("not set".to_string(), |d| format!("{d:.2}"))
        };
        let speed = if r.fallback_s > 0.0 {
            format!("{:.1}", r.fallback_speed_sum_mps / r.fallback_s)
        } else {
            "-".into()
        };
        let _ = writeln!(
            s,
            "| {k} | {delay} | {:.1} | {:.1} | {speed} | {} | {} | {} |",
            r.unreliable_s,
            r.fallback_s,
            r.min_gap_m.map_or("-".into(), |g| format!("{g:.1}")),
            r.collision.as_deref().unwrap_or("none"),
            if r.over_rows.is_empty() {
                "-".to_string()
            } else {
                r.over_rows.join(", ")
            }
        );
    }
    let reached: Vec<&EpisodeResult> = results
        .iter()
        .filter(|r| r.reached_shift && !r.set_at_shift)
        .collect();
    let mut d: Vec<f64> = reached
        .iter()
        .filter_map(|r| r.first_set_s.map(|t| t - shift_start_s))
        .collect();
    d.sort_by(f64::total_cmp);
    let within = d.iter().filter(|&&x| x <= 30.0).count();
    if d.is_empty() {
        let _ = writeln!(
            s,
            "\nNot detected in any of the {} episodes that reached the shift with the flag clear.",
            reached.len()
        );
    } else {
        let _ = writeln!(
            s,
            "\nOf the {} episodes that reached the shift with the flag clear: detected in {} ({} within 30 s); delay median {:.2} s, max {:.2} s.",
            reached.len(),
            d.len(),
            within,
            d[d.len() / 2],
            d[d.len() - 1]
        );
    }
    s
}

/// Write the nominal windows' largest figures into the cards as their closed-loop reference.
fn write_reference(
    config: &gvf_safetyd::config::Config,
    rows: &[RowMax],
    provenance: [(&str, f64); 3],
) -> Result<Vec<PathBuf>> {
    let m = &config.models;
    let mut written = Vec::new();
    for (code, path) in [
        (GvfQuality::CUMULANT_FRONT, &m.front_card),
        (GvfQuality::CUMULANT_REAR, &m.rear_card),
        (GvfQuality::CUMULANT_SPEED, &m.speed_card),
    ] {
        let mine: Vec<&RowMax> = rows.iter().filter(|r| r.cumulant == code).collect();
        if mine.is_empty() || path.as_os_str().is_empty() {
            continue;
        }
        let mut card = read_card(path)?;
        card.metrics
            .retain(|k, _| !k.starts_with("quality.closed_loop."));
        for r in mine {
            for (stat, v) in STATISTICS.iter().zip(r.values) {
                if !(v.is_finite() && v > 0.0) {
                    bail!(
                        "{}: no counted window for {} ({stat} {v}): calibrate on more hours",
                        path.display(),
                        r.name
                    );
                }
                card.metrics
                    .insert(closed_loop_key(r.gamma, r.window_s, stat), v);
            }
        }
        for (k, v) in provenance {
            card.metrics.insert(format!("quality.closed_loop.{k}"), v);
        }
        write_card(path, &card)?;
        written.push(path.clone());
    }
    Ok(written)
}

fn read_card(path: &Path) -> Result<ModelCard> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a model card", path.display()))
}

/// Entry point of the `quality` command.
pub fn run(args: &QualityArgs) -> Result<()> {
    let worlds = match args.world.as_str() {
        "all" => ShiftedWorld::ALL.to_vec(),
        name => match ShiftedWorld::ALL.iter().find(|w| w.name() == name) {
            Some(w) => vec![*w],
            None => bail!(
                "unknown --world {name}: one of all, {}",
                ShiftedWorld::ALL.map(|w| w.name()).join(", ")
            ),
        },
    };
    let p = prepare(args.config.as_deref())?;
    let mut cfg = p.config.clone();
    if args.calibrate {
        // The reference is the daemon's own controller's: no fallback while calibrating.
        cfg.quality.fallback = false;
    }
    let cfg = &cfg;
    if args.calibrate && args.world != "nominal" {
        bail!("--calibrate runs the nominal world only (--world nominal)");
    }
    if cfg.period_us() != gvf_sim::world::STEP_US {
        bail!(
            "gvf-tools quality needs tick.rate_hz = 20 (the simulator's step), got {}",
            cfg.tick.rate_hz
        );
    }
    let mut models = p.models;
    let mut telemetry = Telemetry::new();
    let mut report = format!(
        "## gvf-tools quality {}--seed {} (held-out episodes of the simulator's evaluation stream; daemon config {})\n\n",
        if args.calibrate { "--calibrate " } else { "" },
        args.seed,
        args.config
            .as_ref()
            .map_or("built-in".to_string(), |c| c.display().to_string())
    );
    for world in worlds {
        let spec = world.spec(args.shift_start_s, args.slow_lag_tau_s)?;
        let shift_start_s = if world == ShiftedWorld::Nominal {
            0.0
        } else {
            args.shift_start_s
        };
        let mut results: Vec<EpisodeResult> = Vec::new();
        // Nominal: until the simulated time (episodes end early at a collision) reaches
        // `--hours`; shifted worlds: `--episodes`.
        let enough = |results: &[EpisodeResult]| match world {
            ShiftedWorld::Nominal => {
                results.iter().map(|r| r.duration_s).sum::<f64>() >= args.hours * 3600.0
            }
            _ => results.len() as u64 >= args.episodes,
        };
        for k in 0.. {
            if enough(&results) {
                break;
            }
            let seed = episode_seed(args.seed, EVAL_STREAM, k);
            let (r, m) = run_one(
                cfg,
                models,
                World::new(&spec, seed),
                (world.name(), seed),
                shift_start_s,
                &mut telemetry,
            )?;
            models = m;
            eprintln!(
                "quality: {} episode {k}: flag set {} times, first at {:?} s ({}), fallback {:.1} s, collision {}",
                world.name(),
                r.sets,
                r.first_set_s,
                r.over_rows.join(", "),
                r.fallback_s,
                r.collision.as_deref().unwrap_or("none")
            );
            results.push(r);
        }
        report.push_str(&section(world, shift_start_s, args, &results));
        report.push('\n');
        if args.calibrate {
            let mut rows: Vec<RowMax> = Vec::new();
            for r in &results {
                RowMax::merge(&mut rows, &r.rows);
            }
            let hours = results.iter().map(|r| r.duration_s).sum::<f64>() / 3600.0;
            let written = write_reference(
                cfg,
                &rows,
                [
                    ("hours", hours),
                    ("episodes", results.len() as f64),
                    ("seed", args.seed as f64),
                ],
            )?;
            report.push_str(&format!(
                "Closed-loop reference written to {}.\n",
                written
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    }
    print!("{report}");
    if let Some(out) = &args.out {
        std::fs::write(out, &report)?;
    }
    Ok(())
}
