//! `gvf-tools quality`: the daemon's online prediction-quality monitor closed loop against the
//! simulator on held-out episodes of the training distribution, in the nominal world (how often
//! the flag is set falsely, per simulated hour) and in shifted worlds (how soon it is set, what
//! the controller did, collisions); prints a Markdown report.

mod worlds;

use std::path::PathBuf;

use anyhow::{bail, Result};
use gvf_safetyd::output::{OutputSink, Telemetry};
use gvf_safetyd::setup::prepare;
use gvf_sim::World;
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
    /// The daemon's TOML configuration file (built-in defaults without it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Also write the report to this Markdown file.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Reads an episode's `gvf_quality_t` messages: the first one with the flag set (which rows
/// were over their threshold) and, per row, the largest RMSE / threshold of a window with
/// enough counted ticks to take part in the decision.
struct QualitySink {
    min_counted_ticks: i32,
    first_unreliable: Option<GvfQuality>,
    /// Row name → largest RMSE / threshold.
    worst: Vec<(String, f64)>,
}

impl OutputSink for QualitySink {
    fn publish(&mut self, _utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        if channel != msg_types::channels::GVF_QUALITY {
            return Ok(());
        }
        let q = GvfQuality::decode(data).map_err(std::io::Error::other)?;
        if self.worst.is_empty() {
            self.worst = (0..q.num_rows as usize)
                .map(|r| (row_name(&q, r), 0.0))
                .collect();
        }
        for (r, w) in self.worst.iter_mut().enumerate() {
            let ratio = f64::from(q.rmse[r]) / f64::from(q.threshold_rmse[r]);
            if q.counted_ticks[r] >= self.min_counted_ticks && ratio.is_finite() {
                w.1 = w.1.max(ratio);
            }
        }
        if q.unreliable == 1 && self.first_unreliable.is_none() {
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
    /// Time of the first set, s from the episode start.
    first_set_s: Option<f64>,
    unreliable_s: f64,
    fallback_s: f64,
    /// Mean ego speed while the fallback commanded, m/s.
    fallback_speed_sum_mps: f64,
    /// Rows over their threshold when the flag was first published set.
    over_rows: Vec<String>,
    /// Per row, the largest RMSE / threshold seen.
    worst: Vec<(String, f64)>,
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
    telemetry: &mut Telemetry,
) -> Result<(EpisodeResult, gvf_safetyd::stages::Models)> {
    let dt_s = config.period_s();
    let mut r = EpisodeResult::default();
    let mut was_set = false;
    let mut ticks = 0u64;
    let mut sink = QualitySink {
        min_counted_ticks: config.quality.min_counted_ticks as i32,
        first_unreliable: None,
        worst: Vec::new(),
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
            if set && !was_set {
                r.sets += 1;
                r.first_set_s.get_or_insert(ticks as f64 * dt_s);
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
    r.worst = sink.worst;
    if let Some(q) = &sink.first_unreliable {
        r.over_rows = (0..q.num_rows as usize)
            .filter(|&i| q.over_threshold[i] == 1)
            .map(|i| row_name(q, i))
            .collect();
    }
    Ok((r, models))
}

/// The report's section for one world.
fn section(world: ShiftedWorld, results: &[EpisodeResult]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let hours: f64 = results.iter().map(|r| r.duration_s).sum::<f64>() / 3600.0;
    let sets: u32 = results.iter().map(|r| r.sets).sum();
    let collisions = results.iter().filter(|r| r.collision.is_some()).count();
    let _ = writeln!(s, "### {} ({})\n", world.name(), world.description());
    let _ = writeln!(
        s,
        "{} episodes, {:.2} simulated hours; flag set {} times ({:.2} per hour); {} collisions.\n",
        results.len(),
        hours,
        sets,
        f64::from(sets) / hours.max(1e-9),
        collisions
    );
    // The largest RMSE / threshold per row over all episodes (1 sets the flag).
    let mut worst: Vec<(String, f64)> = Vec::new();
    for r in results {
        for (name, v) in &r.worst {
            match worst.iter_mut().find(|w| &w.0 == name) {
                Some(w) => w.1 = w.1.max(*v),
                None => worst.push((name.clone(), *v)),
            }
        }
    }
    let _ = writeln!(
        s,
        "Largest window RMSE over its threshold (factor × card RMSE), per row: {}.\n",
        worst
            .iter()
            .map(|(n, v)| format!("{n} {v:.2}"))
            .collect::<Vec<_>>()
            .join("; ")
    );
    if world == ShiftedWorld::Nominal {
        return s;
    }
    let _ = writeln!(
        s,
        "| episode | flag set after (s from the shift) | flagged (s) | fallback (s) | mean speed in fallback (m/s) | min gap (m) | collision | rows over threshold when first published |\n|---|---|---|---|---|---|---|---|"
    );
    for (k, r) in results.iter().enumerate() {
        let delay = r
            .first_set_s
            .map(|t| t - world.shift_start_s())
            .map_or("not set".to_string(), |d| format!("{d:.2}"));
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
    let delays: Vec<f64> = results
        .iter()
        .filter_map(|r| r.first_set_s.map(|t| t - world.shift_start_s()))
        .collect();
    if !delays.is_empty() {
        let mut d = delays.clone();
        d.sort_by(f64::total_cmp);
        let _ = writeln!(
            s,
            "\nDetected in {} of {} episodes; delay median {:.2} s, max {:.2} s.",
            delays.len(),
            results.len(),
            d[d.len() / 2],
            d[d.len() - 1]
        );
    } else {
        let _ = writeln!(s, "\nNot detected in any episode.");
    }
    s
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
    let cfg = &p.config;
    if cfg.period_us() != gvf_sim::world::STEP_US {
        bail!(
            "gvf-tools quality needs tick.rate_hz = 20 (the simulator's step), got {}",
            cfg.tick.rate_hz
        );
    }
    let mut models = p.models;
    let mut telemetry = Telemetry::new();
    let mut report = format!(
        "## gvf-tools quality --seed {} (held-out episodes of the simulator's evaluation stream; daemon config {})\n\n",
        args.seed,
        args.config
            .as_ref()
            .map_or("built-in".to_string(), |c| c.display().to_string())
    );
    for world in worlds {
        let spec = world.spec()?;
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
        report.push_str(&section(world, &results));
        report.push('\n');
    }
    print!("{report}");
    if let Some(out) = &args.out {
        std::fs::write(out, &report)?;
    }
    Ok(())
}
