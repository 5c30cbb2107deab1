//! `gvf-safetyd`: run (live on LCM), print-config, replay (log → log). Exit code 2 for anything
//! that fails before the first tick (config, ONNX Runtime, models, bus set-up), 1 for a failure
//! while running.

use std::path::PathBuf;
use std::sync::Arc;

use clap::{Parser, Subcommand};
use gvf_safetyd::live::{check_bus_policy, run_live, RunReport};
use gvf_safetyd::replay::{run_replay, ReplayOptions};
use gvf_safetyd::setup::prepare;
use gvf_safetyd::stop::StopSignal;
use gvf_safetyd::telemetry::Telemetry;
use gvf_safetyd::{Config, DaemonError};

#[derive(Parser, Debug)]
#[command(
    name = "gvf-safetyd",
    version,
    about = "Deterministic fixed-rate GVF safety monitor on the LCM bus"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run live on the bus given by LCM_DEFAULT_URL (built-in defaults without --config).
    Run {
        /// TOML configuration file.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Record the run: every input the ticks took (with the receive stamps they used) and
        /// every output, as an LCM log; `replay --in` it to reproduce the run byte for byte.
        #[arg(long, value_name = "FILE.lcmlog")]
        record: Option<PathBuf>,
    },
    /// Print the full default configuration as TOML.
    PrintConfig,
    /// Replay an LCM log: ticks from log time, outputs written to OUT (deterministic).
    Replay {
        /// Input LCM log.
        #[arg(long = "in", value_name = "IN.lcmlog")]
        input: PathBuf,
        /// Output LCM log.
        #[arg(long = "out", value_name = "OUT.lcmlog")]
        output: PathBuf,
        /// TOML configuration file.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Pace at X times real time (default: as fast as possible).
        #[arg(long, value_name = "X")]
        speed: Option<f64>,
    },
}

fn install_stop_handler() -> Result<Arc<StopSignal>, DaemonError> {
    let stop = Arc::new(StopSignal::new());
    let s = stop.clone();
    ctrlc::set_handler(move || s.request()).map_err(|e| {
        DaemonError::Runtime(format!("cannot install the SIGINT/SIGTERM handler: {e}"))
    })?;
    Ok(stop)
}

/// Writes `text` and a newline to stdout. A closed stdout (`gvf-safetyd print-config | head`) is
/// not an error of the run: the write fails quietly instead of panicking like `println!`.
fn say(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout().lock(), "{text}");
}

fn finish(config: &Config, telemetry: &Telemetry, report: Option<&RunReport>) {
    if config.telemetry.print_table {
        say(&telemetry.table());
    }
    if let Some(r) = report {
        say(&format!(
            "ticks {}  deadline misses {}  received {}  malformed {}  unknown channel {}  unknown sensor {}  stale {}  future {}  dropped {}  kernel-dropped datagrams {}  undelivered {}  witnessed {}  witness drops {}  fail-safe entries {}",
            r.ticks.ticks,
            r.deadline_misses,
            r.input.received,
            r.input.malformed(),
            r.input.unknown_channel,
            r.input.unknown_sensor,
            r.ticks.latch.stale,
            r.ticks.latch.future,
            r.input.dropped + r.ticks.latch_dropped,
            r.input.kernel_dropped,
            r.input.undelivered(),
            r.input.witnessed,
            r.input.witness_dropped,
            r.ticks.fail_safe_entries
        ));
        if let Some(rec) = r.record {
            say(&format!(
                "record: {} events written, {} dropped",
                rec.events, rec.dropped
            ));
        }
    }
    let dir = &config.telemetry.histogram_dir;
    if !dir.as_os_str().is_empty() {
        match telemetry.write_hgrm_files(dir) {
            Ok(paths) => {
                tracing::info!(dir = %dir.display(), files = paths.len(), "histograms written")
            }
            Err(e) => tracing::error!(dir = %dir.display(), "cannot write histograms: {e}"),
        }
    }
}

fn run(cli: Cli) -> Result<(), DaemonError> {
    match cli.command {
        Command::PrintConfig => {
            say(Config::default().to_toml().trim_end());
            Ok(())
        }
        Command::Run { config, record } => {
            let p = prepare(config.as_deref())?;
            let cfg = &p.config.config;
            if std::env::var_os("LCM_DEFAULT_URL").is_none() {
                // Single-threaded here: no other thread reads the environment yet.
                std::env::set_var("LCM_DEFAULT_URL", &cfg.bus.default_url);
            }
            check_bus_policy(&gvf_safetyd::bus::current_url(), cfg)?;
            let stop = install_stop_handler()?;
            let report = run_live(cfg, p.models, stop, record.as_deref())?;
            finish(cfg, &report.telemetry, Some(&report));
            Ok(())
        }
        Command::Replay {
            input,
            output,
            config,
            speed,
        } => {
            if !input.is_file() {
                return Err(DaemonError::File {
                    path: input.display().to_string(),
                    reason: "input log does not exist".into(),
                });
            }
            if let Some(s) = speed.filter(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(DaemonError::File {
                    path: "--speed".into(),
                    reason: format!("{s} must be a positive number"),
                });
            }
            let p = prepare(config.as_deref())?;
            let cfg = &p.config.config;
            let stop = install_stop_handler()?;
            let opts = ReplayOptions {
                input,
                output,
                speed,
            };
            let report = run_replay(cfg, p.models, &opts, stop)?;
            tracing::info!(out = %opts.output.display(), ticks = report.ticks.ticks, "replay written");
            finish(cfg, &report.telemetry, Some(&report));
            Ok(())
        }
    }
}

fn main() {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let code = match run(cli) {
        Ok(()) => 0,
        Err(e) => {
            let err: anyhow::Error = e.into();
            eprintln!("gvf-safetyd: error: {err:#}");
            err.downcast_ref::<DaemonError>()
                .map_or(1, DaemonError::exit_code)
        }
    };
    exit_now(code)
}

/// Leave without the `atexit` teardown of the loaded C/C++ libraries (libonnxruntime, liblcm).
/// Everything of ours is done by now (`run` returned: output logs flushed and closed,
/// histograms written, the tick side's LCM instance destroyed; a receive thread still busy at
/// stop is left to the kernel); only the stdio buffers are left, flushed here. Under a 10×
/// 131k-point flood, `exit` after `run` took 20–75 ms of the 200 ms stop budget; `_exit` 4–22 ms.
fn exit_now(code: i32) -> ! {
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    // SAFETY: `_exit` ends the process at once; nothing of ours is left to run or flush.
    unsafe { libc::_exit(code) }
}
