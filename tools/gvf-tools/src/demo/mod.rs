//! `gvf-tools demo`: the daemon's pipeline closed loop against the simulator in-process (no
//! network) on the shipped models, one episode per demo scenario; prints each episode's summary
//! and the daemon's latency table. A collision is an error (exit 1), a failure to set up the
//! daemon (config, ONNX Runtime, models) exits 2 as `gvf-safetyd` would.

pub mod episode;
pub mod summary;

use std::path::PathBuf;

use anyhow::bail;
use gvf_safetyd::output::Telemetry;
use gvf_safetyd::setup::prepare;
use gvf_safetyd::DaemonError;

use episode::run_episode;

/// The demo's scenarios.
pub const DEMO_SCENARIOS: [&str; 2] = ["emergency-stop", "follow-and-stop"];

/// `gvf-tools demo` arguments.
#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// The daemon's TOML configuration file (built-in defaults without it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Scenario seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Writes `text` and a newline to stdout. A closed stdout (`gvf-tools demo | head`) is not an
/// error of the run: the write fails quietly instead of panicking like `println!`.
fn say(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout().lock(), "{text}");
}

/// Runs the demo scenarios and prints their summaries, the latency table (`telemetry.print_table`)
/// and the histogram files (`telemetry.histogram_dir`), as the daemon does at the end of a run.
pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let p = prepare(args.config.as_deref())?;
    let cfg = &p.config;
    if cfg.period_us() != gvf_sim::world::STEP_US {
        return Err(DaemonError::Runtime(format!(
            "the demo needs tick.rate_hz = 20 (the simulator's step), got {}",
            cfg.tick.rate_hz
        ))
        .into());
    }
    let mut telemetry = Telemetry::new();
    let mut models = p.models;
    let mut summaries = Vec::new();
    for name in DEMO_SCENARIOS {
        let (s, m) = run_episode(cfg, models, name, args.seed, &mut telemetry)?;
        models = m;
        summaries.push(s);
    }
    say(&format!(
        "gvf-tools demo: closed loop against gvf_sim in-process, shipped models, {} Hz",
        cfg.tick.rate_hz
    ));
    for s in &summaries {
        say(&s.to_string());
    }
    say("");
    if cfg.telemetry.print_table {
        say(&telemetry.table());
    }
    telemetry.write_histograms(&cfg.telemetry.histogram_dir)?;
    if summaries.iter().any(|s| s.collision.is_some()) {
        bail!("a demo scenario ended in a collision");
    }
    Ok(())
}
