//! `gvf-tools experiments --out DIR`: every controller on the paper's two
//! scenarios, the speed × lead-deceleration × rear-driver grid, rear-approach
//! runs and long stop-and-go / random drives, and the constant-deceleration
//! oracle on the grid; writes `episodes.csv`, `oracle.csv`, `results.md`, the
//! Fig. 4 plots (`fig4.png`, `fig4.svg`) and with `--rear-plot` the rear-case
//! figure. `--case` runs only the named cases; `--trace` writes every episode's
//! ticks to `traces/`.

mod cases;
mod controllers;
mod episode;
mod metrics;
mod oracle;
mod plots;
mod plots_rear;
mod predictor;
mod rear_report;
mod record;
mod report;
mod trace;

use crate::exit::usage;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use cases::{build_cases, CaseGroup};
use controllers::{fit_mpc_model, ControllerKind};
use episode::run_episode;
use plots::write_fig4;
use predictor::GvfPredictor;
use rear_report::OracleRecord;
use record::EpisodeRecord;
use report::{write_csv, write_markdown, RunInfo};
use trace::write_trace;

/// Command-line arguments of `experiments`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExperimentsArgs {
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    /// A few cases only (CI).
    #[arg(long)]
    pub reduced: bool,
    /// Seeds per case.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// First seed: cases run seeds first..first+seeds−1 (the long drives 3× as many, a
    /// disjoint block per block of control seeds), e.g. a held-out set after tuning on 1..12.
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// Directory with front/rear/speed `.card.json` + `.onnx`.
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
    /// Worker threads (at most 2).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Run without the GVF models (only ACC/CA and MPC; no rear alert).
    #[arg(long)]
    pub no_gvf: bool,
    /// Run only the case with this id (repeatable), e.g. `grid-130kmh-2mps2-slow`.
    #[arg(long = "case", value_name = "ID")]
    pub cases: Vec<String>,
    /// Write every episode's ticks to `OUT/traces/<case>-s<seed>-<controller>.csv`.
    #[arg(long)]
    pub trace: bool,
    /// Skip the constant-deceleration oracle on the grid.
    #[arg(long)]
    pub no_oracle: bool,
    /// Trace every episode and plot the first (case, seed) without and with the rear-aware
    /// mode as `OUT/rear-case.png` / `.svg` (run it with `--case ID --seeds 1`).
    #[arg(long)]
    pub rear_plot: bool,
}

struct Job {
    case: usize,
    seed: u64,
    controller: ControllerKind,
}

/// Run the experiments.
pub fn run(args: &ExperimentsArgs) -> Result<()> {
    let started = Instant::now();
    let mut cases = build_cases(args.reduced, args.first_seed, args.seeds);
    if !args.cases.is_empty() {
        if let Some(unknown) = args
            .cases
            .iter()
            .find(|id| !cases.iter().any(|c| &c.id == *id))
        {
            usage!(
                "--case {unknown}: no such case{} (ids look like `emergency-stop`, \
                 `grid-130kmh-2mps2-slow`, `rear-approach-slow`, `random-drive`)",
                if args.reduced {
                    " in the reduced grid"
                } else {
                    ""
                }
            );
        }
        cases.retain(|c| args.cases.contains(&c.id));
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let threads = args.threads.clamp(1, 2);
    let use_gvf = !args.no_gvf;
    let env = if use_gvf {
        if !args.models.join("front_safety.card.json").exists() {
            usage!(
                "no GVF models in {} (front_safety.card.json missing); train them or pass --no-gvf",
                args.models.display()
            );
        }
        let (env, _lib) = gvf_safetyd::model::init_onnxruntime(None)?;
        Some(env)
    } else {
        None
    };
    let mut predictors: Vec<Option<GvfPredictor>> = Vec::new();
    for _ in 0..threads {
        predictors.push(match &env {
            // ONNX Runtime, as the recorded results were made.
            Some(e) => Some(GvfPredictor::load(
                e,
                &args.models,
                gvf_safetyd::model::InferenceEngine::Onnxruntime,
            )?),
            None => None,
        });
    }
    let model_cards: Vec<String> = predictors
        .first()
        .and_then(|p| p.as_ref())
        .map(|p| {
            p.cards()
                .iter()
                .map(|c| format!("{} ({}…)", c.onnx_file, &c.onnx_sha256[..12]))
                .collect()
        })
        .unwrap_or_default();
    eprintln!("fitting the MPC next-state model on simulator transitions…");
    let mpc_model = fit_mpc_model(7, if args.reduced { 120.0 } else { 600.0 })?;
    let kinds: Vec<ControllerKind> = ControllerKind::ALL
        .into_iter()
        .filter(|k| use_gvf || !k.needs_gvf())
        .collect();
    let mut jobs = Vec::new();
    for (ci, c) in cases.iter().enumerate() {
        for &seed in &c.seeds {
            for &k in &kinds {
                jobs.push(Job {
                    case: ci,
                    seed,
                    controller: k,
                });
            }
        }
    }
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({eta} left) {msg}",
        )?
        .progress_chars("=> "),
    );
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<EpisodeRecord>> = Mutex::new(Vec::with_capacity(jobs.len()));
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|s| {
        for pred in predictors.iter_mut() {
            let (jobs, cases, next, results, bar, first_error, mpc_model) = (
                &jobs,
                &cases,
                &next,
                &results,
                &bar,
                &first_error,
                &mpc_model,
            );
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                let case = &cases[job.case];
                // The first seed of the paper scenarios feeds the Fig. 4 plots.
                let plot =
                    (case.group == CaseGroup::Paper && job.seed == case.seeds[0]) || args.rear_plot;
                let r = run_episode(
                    case,
                    job.seed,
                    job.controller,
                    mpc_model,
                    pred.as_mut(),
                    plot || args.trace,
                )
                .and_then(|mut out| {
                    if args.trace {
                        write_trace(&args.out, &case.id, job.seed, job.controller, &out.trace)?;
                    }
                    if !plot {
                        out.trace = Vec::new();
                    }
                    Ok(out)
                });
                match r {
                    Ok(out) => {
                        if out.metrics.collision.is_some() {
                            bar.set_message(format!(
                                "collision: {} {} seed {}",
                                job.controller.name(),
                                case.id,
                                job.seed
                            ));
                        }
                        results.lock().unwrap().push(EpisodeRecord {
                            case: case.clone(),
                            seed: job.seed,
                            controller: job.controller,
                            metrics: out.metrics,
                            trace: out.trace,
                        });
                    }
                    Err(e) => {
                        let e = e.context(format!(
                            "{} on {} seed {}",
                            job.controller.name(),
                            case.id,
                            job.seed
                        ));
                        first_error.lock().unwrap().get_or_insert(e);
                        next.store(jobs.len(), Ordering::Relaxed);
                        break;
                    }
                }
                bar.inc(1);
            });
        }
    });
    bar.finish();
    if let Some(e) = first_error.into_inner().unwrap() {
        return Err(e);
    }
    let mut records = results.into_inner().unwrap();
    records.sort_by(|a, b| {
        (a.case.id.as_str(), a.seed, a.controller).cmp(&(b.case.id.as_str(), b.seed, b.controller))
    });
    let info = RunInfo {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        reduced: args.reduced,
        seeds: args.seeds,
        first_seed: args.first_seed,
        threads,
        wall_s: started.elapsed().as_secs_f64(),
        models: model_cards,
        mpc_model: format!(
            "linear least squares on {:.0} s of empty-road transitions, step {:.2} s, RMS residual speed {:.3} m/s, accel {:.3} m/s²",
            if args.reduced { 120.0 } else { 600.0 },
            mpc_model.step_s,
            mpc_model.rms_residual[0],
            mpc_model.rms_residual[1]
        ),
        gvf: use_gvf,
    };
    let oracle = if args.no_oracle {
        Vec::new()
    } else {
        eprintln!("the constant-deceleration oracle on the grid…");
        run_oracle(&cases, threads)?
    };
    write_csv(&args.out.join("episodes.csv"), &records)?;
    if !oracle.is_empty() {
        rear_report::write_oracle_csv(&args.out.join("oracle.csv"), &oracle)?;
    }
    write_markdown(&args.out.join("results.md"), &records, &oracle, &info)?;
    write_fig4(&args.out, &records)?;
    if args.rear_plot {
        plots_rear::write_rear_case(&args.out, &records)?;
    }
    eprintln!(
        "wrote {} episodes to {} in {:.0} s",
        records.len(),
        args.out.display(),
        info.wall_s
    );
    Ok(())
}

/// The oracle on every grid (case, seed), on `threads` threads, in case and seed order.
fn run_oracle(cases: &[cases::Case], threads: usize) -> Result<Vec<OracleRecord>> {
    let jobs: Vec<(&cases::Case, u64)> = cases
        .iter()
        .filter(|c| c.group == CaseGroup::Grid)
        .flat_map(|c| c.seeds.iter().map(move |&s| (c, s)))
        .collect();
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<(usize, Result<OracleRecord>)>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(case, seed)) = jobs.get(i) else {
                    break;
                };
                let r = oracle::oracle(case, seed).map(|outcome| OracleRecord {
                    case_id: case.id.clone(),
                    rear_driver: case.rear_driver,
                    seed,
                    outcome,
                });
                out.lock().unwrap().push((i, r));
            });
        }
    });
    let mut out = out.into_inner().unwrap();
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, r)| r).collect()
}
