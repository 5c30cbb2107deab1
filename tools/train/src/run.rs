//! One complete training run as the `train` command does it: experience from the simulator
//! (online, Algorithm 1) or from LCM logs (offline), validation against Monte-Carlo returns of
//! held-out target-policy episodes, ONNX export and the model card.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use gvf_core::cumulant::{Cumulant, GAMMAS};
use gvf_core::model_card::{ModelCard, TrainingInfo};
use gvf_core::policy_params::{BehaviourPolicyParams, TargetPolicyParams};
use gvf_core::PerceptionParams;

use crate::card::{build_card, card_path_for, write_card, CardInputs};
use crate::error::{Result, TrainError};
use crate::log_source::{load_logs, LogSummary, Rig};
use crate::observe::{schema_for, training_perception};
use crate::onnx_export::write_onnx;
use crate::policies::CorePolicies;
use crate::replay::ReplayBuffer;
use crate::rollout::{rollout_target_policy, McSet};
use crate::sim_env::{training_scenario, SimEnv, TRAIN_STREAM, VALIDATION_STREAM};
use crate::td::TdConfig;
use crate::trainer::{train_offline, train_online, CurvePoint, ProgressSink, TrainConfig};

/// Largest weight of the unknown tail for a validation return to count as known.
pub const TAIL_TOLERANCE: f32 = 0.05;

/// The default hyper-parameters of the shipped models.
pub fn default_config(cumulant: Cumulant, seed: u64) -> TrainConfig {
    TrainConfig {
        hidden: vec![64, 64],
        td: TdConfig {
            gammas: GAMMAS.to_vec(),
            learning_rate: 1e-3,
            weight_decay: 1e-4,
            target_tau: 0.005,
        },
        batch_size: 256,
        replay_capacity: 200_000,
        warmup: 5_000,
        steps: match cumulant {
            Cumulant::Speed => 100_000,
            _ => 200_000,
        },
        updates_per_env_step: 1,
        seed,
        eval_every: 10_000,
    }
}

/// Everything a run needs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Which GVF.
    pub cumulant: Cumulant,
    /// Learner hyper-parameters.
    pub train: TrainConfig,
    /// Target policy pi.
    pub target: TargetPolicyParams,
    /// Behaviour policy mu.
    pub behaviour: BehaviourPolicyParams,
    /// Held-out target-policy episodes for the Monte-Carlo error.
    pub validation_episodes: u64,
    /// Train offline on these logs instead of the simulator.
    pub from_logs: Vec<PathBuf>,
    /// The vehicle the logs were recorded on: its sensor rig and perception (geometry, boxes,
    /// trackers), e.g. from its daemon config. `None`: the simulator's rig and car.
    pub log_vehicle: Option<(Rig, PerceptionParams)>,
    /// Output ONNX path (`models/NAME.onnx`); the card goes beside it.
    pub out: PathBuf,
    /// The command line recorded in the card.
    pub command: String,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The ONNX file written.
    pub onnx_path: PathBuf,
    /// The card written.
    pub card_path: PathBuf,
    /// The card.
    pub card: ModelCard,
    /// Learning curve.
    pub curve: Vec<CurvePoint>,
    /// Wall time of the training loop, seconds.
    pub wall_s: f64,
    /// Log statistics when trained from logs.
    pub logs: Option<LogSummary>,
}

/// Held-out target-policy episodes of the training distribution and their returns.
pub fn validation_set(
    cumulant: Cumulant,
    seed: u64,
    episodes: u64,
    target: TargetPolicyParams,
    behaviour: BehaviourPolicyParams,
) -> Result<McSet> {
    let mut env = SimEnv::new(
        cumulant,
        training_scenario(cumulant)?,
        None,
        seed,
        VALIDATION_STREAM,
    );
    let mut pol = CorePolicies::new(behaviour, target, seed ^ VALIDATION_STREAM);
    let eps = (0..episodes)
        .map(|k| rollout_target_policy(&mut env, &mut pol, k, 1_000_000))
        .collect::<Result<Vec<_>>>()?;
    Ok(McSet::new(&eps, &GAMMAS, TAIL_TOLERANCE))
}

fn metadata(opts: &RunOptions) -> Result<Vec<(&'static str, String)>> {
    let schema = schema_for(opts.cumulant);
    Ok(vec![
        ("gvf.cumulant", opts.cumulant.as_str().to_string()),
        (
            "gvf.feature_schema",
            format!("{}/{}", schema.id, schema.version),
        ),
        ("gvf.gammas", serde_json::to_string(&GAMMAS.to_vec())?),
        ("gvf.train_config", serde_json::to_string(&opts.train)?),
        ("gvf.training_command", opts.command.clone()),
    ])
}

/// Train, export and write the card.
pub fn train_and_export<S: ProgressSink>(opts: &RunOptions, sink: &mut S) -> Result<RunResult> {
    let cfg = &opts.train;
    if cfg.td.gammas != GAMMAS {
        return Err(TrainError::Config(format!(
            "gammas {:?} differ from gvf_core's {:?}",
            cfg.td.gammas, GAMMAS
        )));
    }
    let val = validation_set(
        opts.cumulant,
        cfg.seed,
        opts.validation_episodes,
        opts.target,
        opts.behaviour,
    )?;
    let mut policies = CorePolicies::new(opts.behaviour, opts.target, cfg.seed ^ TRAIN_STREAM);
    let (outcome, logs) = if opts.from_logs.is_empty() {
        let mut env = SimEnv::new(
            opts.cumulant,
            training_scenario(opts.cumulant)?,
            None,
            cfg.seed,
            TRAIN_STREAM,
        );
        let o = train_online(cfg, &mut env, &mut policies, 0, Some(&val), sink)?;
        (o, None)
    } else {
        let mut buffer = ReplayBuffer::new(cfg.replay_capacity, schema_for(opts.cumulant).len())?;
        let (rig, perception) = match &opts.log_vehicle {
            Some((rig, perception)) => (rig.clone(), *perception),
            None => (Rig::simulator_default(), training_perception()),
        };
        let summary = load_logs(
            opts.cumulant,
            &rig,
            &perception,
            &opts.from_logs,
            &mut policies,
            &mut buffer,
        )?;
        let o = train_offline(cfg, &buffer, summary.episodes, Some(&val), sink)?;
        (o, Some(summary))
    };
    if let Some(dir) = opts.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    }
    let bytes = write_onnx(&outcome.net, &opts.out, &metadata(opts)?)?;
    let mut metrics = BTreeMap::new();
    if let Some(last) = outcome.curve.last() {
        for (g, r) in GAMMAS.iter().zip(&last.mc_rmse) {
            metrics.insert(format!("train.validation_mc_rmse.gamma_{g}"), *r);
        }
    }
    if let Some(first) = outcome.curve.first() {
        for (g, r) in GAMMAS.iter().zip(&first.mc_rmse) {
            metrics.insert(format!("train.untrained_mc_rmse.gamma_{g}"), *r);
        }
    }
    metrics.insert("train.validation_steps".into(), val.len() as f64);
    metrics.insert("train.episodes".into(), outcome.episodes as f64);
    metrics.insert("train.terminations".into(), outcome.terminations as f64);
    metrics.insert("train.wall_s".into(), outcome.wall_s);
    metrics.insert("train.target_network_tau".into(), cfg.td.target_tau);
    let file_name = opts
        .out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| {
            TrainError::Config(format!("output {} has no file name", opts.out.display()))
        })?;
    let card = build_card(
        &file_name,
        &bytes,
        &CardInputs {
            cumulant: opts.cumulant,
            target_policy: opts.target,
            behaviour_policy: opts.behaviour,
            training: TrainingInfo {
                command: opts.command.clone(),
                seed: cfg.seed,
                steps: outcome.updates,
                transitions: outcome.transitions,
            },
            metrics,
        },
    );
    let card_path = card_path_for(&opts.out);
    write_card(&card_path, &card)?;
    Ok(RunResult {
        onnx_path: opts.out.clone(),
        card_path,
        card,
        curve: outcome.curve,
        wall_s: outcome.wall_s,
        logs,
    })
}

/// `models/NAME.card.json` files in `dir`, sorted.
pub fn cards_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| TrainError::io(dir, e))? {
        let p = e.map_err(|e| TrainError::io(dir, e))?.path();
        if p.to_string_lossy().ends_with(".card.json") {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}
