//! `gvf-tools train`: train one GVF (front safety, rear safety or speed) with TD(0) on the
//! simulator (or offline on LCM logs), export `models/NAME.onnx` and its model card.

use crate::exit::usage;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use gvf_core::cumulant::Cumulant;
use gvf_core::policy_params::{BehaviourPolicyParams, TargetPolicyParams};
use gvf_core::PerceptionParams;
use gvf_safetyd::config::Config;
use gvf_train::log_source::Rig;
use gvf_train::run::{default_config, train_and_export, RunOptions};
use gvf_train::trainer::{Progress, ProgressSink};
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments of `gvf-tools train`.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Which cumulant: front | rear | speed.
    #[arg(long)]
    pub cumulant: String,
    /// Train offline on these LCM logs (SENSOR_POINTS + EGO_STATE) instead of the simulator.
    #[arg(long = "from-log", value_name = "FILE", num_args = 1..)]
    pub from_log: Vec<PathBuf>,
    /// Output model (the card goes beside it as NAME.card.json).
    #[arg(long, value_name = "models/NAME.onnx")]
    pub out: PathBuf,
    /// Gradient updates (default: 200000 for safety, 100000 for speed).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed of the initialisation, the policies, the minibatches and the episodes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Hidden layer widths, comma-separated.
    #[arg(long, default_value = "64,64", value_delimiter = ',')]
    pub hidden: Vec<usize>,
    /// Minibatch size m.
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Replay capacity n.
    #[arg(long, default_value_t = 200_000)]
    pub replay: usize,
    /// AdamW learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Polyak rate of the target network (1 = no target network).
    #[arg(long, default_value_t = 0.005)]
    pub target_tau: f64,
    /// Behaviour policy sigma: the Wiener walk's step, m/s per step (and the target policy's,
    /// unless `--target-sigma` is given).
    #[arg(long, default_value_t = 0.5)]
    pub sigma: f32,
    /// Target policy sigma, m/s per step: the question's "keep doing what I'm doing" spread
    /// (default: `--sigma`). The TD target samples `a' ~ N(a, target_sigma^2)`, so the
    /// behaviour may explore more widely than the question asks.
    #[arg(long)]
    pub target_sigma: Option<f32>,
    /// Behaviour policy: probability per step of a uniform random action.
    #[arg(long, default_value_t = 0.01)]
    pub reset_prob: f32,
    /// With `--from-log`: the daemon config of the vehicle the logs were recorded on; its
    /// `[[sensors]]` extrinsics and `[perception]` (car geometry, boxes, trackers) are used to
    /// perceive the logs, as that daemon would. Default: the simulator's rig and car.
    #[arg(long, value_name = "FILE", requires = "from_log")]
    pub config: Option<PathBuf>,
    /// Largest action (target speed), m/s.
    #[arg(long, default_value_t = 35.0)]
    pub max_action: f32,
    /// Held-out target-policy episodes for the Monte-Carlo error.
    #[arg(long, default_value_t = 12)]
    pub validation_episodes: u64,
    /// Measure the Monte-Carlo error every this many updates.
    #[arg(long, default_value_t = 10_000)]
    pub eval_every: u64,
}

/// Parse `front | rear | speed`.
pub fn parse_cumulant(s: &str) -> Result<Cumulant> {
    Ok(match s {
        "front" => Cumulant::Front,
        "rear" => Cumulant::Rear,
        "speed" => Cumulant::Speed,
        _ => usage!("--cumulant must be front, rear or speed, got {s:?}"),
    })
}

struct Bar(ProgressBar);

impl ProgressSink for Bar {
    fn report(&mut self, p: &Progress) {
        self.0.set_length(p.total);
        self.0.set_position(p.update);
        let mc = p.mc_rmse.as_ref().map_or_else(String::new, |v| {
            let parts: Vec<String> = v.iter().map(|x| format!("{x:.3}")).collect();
            format!(" mc_rmse [{}]", parts.join(" "))
        });
        self.0.set_message(format!(
            "loss {:.2e} |td| {:.4}{mc} data {} ep {}",
            p.loss, p.td_abs, p.transitions, p.episodes
        ));
    }
}

fn command_line(a: &TrainArgs, steps: u64) -> String {
    let mut s = format!(
        "gvf-tools train --cumulant {} --out {} --steps {steps} --seed {} --hidden {} --batch {} \
         --replay {} --lr {} --target-tau {} --sigma {}{} --reset-prob {} --max-action {} \
         --validation-episodes {} --eval-every {}",
        a.cumulant,
        a.out.display(),
        a.seed,
        a.hidden
            .iter()
            .map(|h| h.to_string())
            .collect::<Vec<_>>()
            .join(","),
        a.batch,
        a.replay,
        a.lr,
        a.target_tau,
        a.sigma,
        a.target_sigma
            .map_or_else(String::new, |t| format!(" --target-sigma {t}")),
        a.reset_prob,
        a.max_action,
        a.validation_episodes,
        a.eval_every
    );
    if let Some(c) = &a.config {
        s.push_str(&format!(" --config {}", c.display()));
    }
    if !a.from_log.is_empty() {
        s.push_str(" --from-log");
        for p in &a.from_log {
            s.push(' ');
            s.push_str(&p.display().to_string());
        }
    }
    s
}

/// The rig and perception of the vehicle whose daemon config is at `path`.
fn log_vehicle(path: &Path) -> Result<(Rig, PerceptionParams)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading --config {}", path.display()))?;
    let config = Config::from_toml(&text, path)?;
    if let Err(gvf_safetyd::config::Invalid { field, reason }) = config.validate() {
        usage!("{}: {field}: {reason}", path.display());
    }
    let rig = Rig::new(
        config
            .sensors
            .iter()
            .map(|s| (s.id.clone(), s.kind, s.extrinsics)),
    );
    Ok((rig, config.perception))
}

/// Entry point of the `train` command.
pub fn run(a: &TrainArgs) -> Result<()> {
    gvf_train::single_threaded_candle();
    let cumulant = parse_cumulant(&a.cumulant)?;
    let mut cfg = default_config(cumulant, a.seed);
    if let Some(s) = a.steps {
        cfg.steps = s;
    }
    cfg.hidden = a.hidden.clone();
    cfg.batch_size = a.batch;
    cfg.replay_capacity = a.replay;
    cfg.td.learning_rate = a.lr;
    cfg.td.target_tau = a.target_tau;
    cfg.eval_every = a.eval_every;
    cfg.warmup = cfg.warmup.min(cfg.replay_capacity);
    let target = TargetPolicyParams {
        sigma_mps: a.target_sigma.unwrap_or(a.sigma),
        min_action_mps: 0.0,
        max_action_mps: a.max_action,
    };
    let behaviour = BehaviourPolicyParams {
        sigma_mps: a.sigma,
        reset_probability: a.reset_prob,
        min_action_mps: 0.0,
        max_action_mps: a.max_action,
    };
    // Name the command-line flag of a bad policy parameter.
    let flag = |field: &str, target: bool| match field {
        "sigma_mps" if target && a.target_sigma.is_some() => "--target-sigma",
        "sigma_mps" => "--sigma",
        "reset_probability" => "--reset-prob",
        _ => "--max-action",
    };
    if let Err(e) = target.validate() {
        usage!("{}: {}", flag(e.field, true), e.reason);
    }
    if let Err(e) = behaviour.validate() {
        usage!("{}: {}", flag(e.field, false), e.reason);
    }
    let opts = RunOptions {
        cumulant,
        command: command_line(a, cfg.steps),
        train: cfg,
        target,
        behaviour,
        validation_episodes: a.validation_episodes,
        from_logs: a.from_log.clone(),
        log_vehicle: a.config.as_deref().map(log_vehicle).transpose()?,
        out: a.out.clone(),
    };
    let bar = ProgressBar::new(opts.train.steps);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .context("progress template")?
            .progress_chars("=> "),
    );
    let mut sink = Bar(bar);
    let res = train_and_export(&opts, &mut sink)
        .with_context(|| format!("training the {} GVF", cumulant.as_str()))?;
    sink.0.finish();
    if let Some(l) = &res.logs {
        eprintln!(
            "logs: {} ticks, {} transitions, {} episodes, {} terminations, {} clouds of unknown sensors",
            l.ticks, l.transitions, l.episodes, l.terminations, l.unknown_sensor_clouds
        );
    }
    println!("learning curve (updates: RMSE vs Monte-Carlo returns per gamma, mean |TD error|):");
    for p in &res.curve {
        let r: Vec<String> = p.mc_rmse.iter().map(|x| format!("{x:.4}")).collect();
        println!("  {:>8}: [{}] |td| {:.4}", p.update, r.join(", "), p.td_abs);
    }
    println!(
        "wrote {} and {} ({} updates, {} transitions, {:.1} s)",
        res.onnx_path.display(),
        res.card_path.display(),
        res.card.training.steps,
        res.card.training.transitions,
        res.wall_s
    );
    Ok(())
}
