//! gvf-tools: the project's command line. A thin dispatcher: each command lives in its own
//! `cmd_*.rs` file.

mod bench_bus;
mod bench_common;
mod bench_loop;
mod bench_replay;
mod bench_stages;
mod cmd_bench;
mod cmd_eval;
mod cmd_experiments;
mod cmd_sim;
mod cmd_train;
mod demo;
mod eval_plot;
mod eval_report;
mod experiments_cases;
mod experiments_controllers;
mod experiments_episode;
mod experiments_metrics;
mod experiments_plots;
mod experiments_predictor;
mod experiments_report;
mod experiments_trace;
mod sim_bus;
mod sim_plot;

use clap::Parser;

/// gvf-safety tools.
#[derive(Parser)]
#[command(name = "gvf-tools", version)]
enum Command {
    /// The daemon's pipeline closed loop against the simulator in-process, on the shipped models:
    /// emergency-stop and follow-and-stop.
    Demo(demo::DemoArgs),
    /// Run the traffic simulator: open loop into an LCM log, or closed loop on the bus.
    Sim(cmd_sim::SimArgs),
    /// The paper's experiments and the grid.
    Experiments(cmd_experiments::ExperimentsArgs),
    /// The benchmark suite: stages, tick loop, bus, replay, memory.
    Bench(cmd_bench::BenchArgs),
    /// Train one GVF (front | rear | speed) with TD(0) and export ONNX + model card.
    Train(cmd_train::TrainArgs),
    /// Evaluate the GVFs against realised returns on held-out scenarios; tables and plots.
    EvalPredictions(cmd_eval::EvalArgs),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match Command::parse() {
        Command::Demo(a) => {
            if let Err(e) = demo::run(&a) {
                eprintln!("gvf-tools: error: {e:#}");
                std::process::exit(demo::exit_code(&e));
            }
            Ok(())
        }
        Command::Sim(a) => cmd_sim::run(&a),
        Command::Experiments(a) => cmd_experiments::run(&a),
        Command::Bench(a) => cmd_bench::run(&a),
        Command::Train(a) => cmd_train::run(&a),
        Command::EvalPredictions(a) => cmd_eval::run(&a),
    }
}
