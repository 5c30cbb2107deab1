//! gvf-tools: the project's command line. A thin dispatcher: each command lives in its own
//! module (`demo/`, `sim/`, `train.rs`, `eval/`, `experiments/`, `quality/`, `bench/`, `inspect.rs`,
//! `export.rs`, `plot_replay.rs`; `plot.rs` the shared figure panels).

mod bench;
mod demo;
mod eval;
mod exit;
mod experiments;
mod export;
mod inspect;
mod plot;
mod plot_replay;
mod quality;
mod sim;
mod train;

use clap::Parser;

/// gvf-safety tools.
#[derive(Parser)]
#[command(name = "gvf-tools", version)]
enum Command {
    /// The daemon's pipeline closed loop against the simulator in-process, on the shipped models:
    /// emergency-stop and follow-and-stop.
    Demo(demo::DemoArgs),
    /// Run the traffic simulator: open loop into an LCM log, or closed loop on the bus.
    Sim(sim::SimArgs),
    /// The paper's experiments and the grid.
    Experiments(experiments::ExperimentsArgs),
    /// The benchmark suite: stages, tick loop, bus, replay, memory.
    Bench(bench::BenchArgs),
    /// Train one GVF (front | rear | speed) with TD(0) and export ONNX + model card.
    Train(train::TrainArgs),
    /// Evaluate the GVFs against realised returns on held-out scenarios; tables and plots.
    EvalPredictions(eval::EvalArgs),
    /// The daemon's prediction-quality monitor closed loop: false sets on nominal traffic,
    /// detection and fallback in shifted worlds.
    Quality(quality::QualityArgs),
    /// Summarise an LCM event log per channel, or dump a channel's messages as JSON lines.
    Inspect(inspect::InspectArgs),
    /// Convert LCM logs into one MCAP file for Foxglove (point clouds, safety boxes, frames,
    /// every message as JSON).
    ExportMcap(export::ExportArgs),
    /// A time-series figure of one run of the daemon from its output log (PNG or SVG).
    PlotReplay(plot_replay::PlotReplayArgs),
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let command = Command::parse();
    // The docs check runs long documented commands (training, benchmarks) this way: parsed,
    // not run.
    if std::env::var_os("GVF_CHECK_ARGS").is_some_and(|v| v == "1") {
        eprintln!("gvf-tools: arguments accepted (GVF_CHECK_ARGS=1: not run)");
        return;
    }
    let result = match command {
        Command::Demo(a) => demo::run(&a),
        Command::Sim(a) => sim::run(&a),
        Command::Experiments(a) => experiments::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Train(a) => train::run(&a),
        Command::EvalPredictions(a) => eval::run(&a),
        Command::Quality(a) => quality::run(&a),
        Command::Inspect(a) => inspect::run(&a),
        Command::ExportMcap(a) => export::run(&a),
        Command::PlotReplay(a) => plot_replay::run(&a),
    };
    if let Err(e) = result {
        eprintln!("gvf-tools: error: {e:#}");
        std::process::exit(exit::exit_code(&e));
    }
}
