//! `gvf-safetyd`: run (live on LCM), print-config, replay (log → log). Exit codes as
//! `gvf_safetyd::error` documents them: 0 done, 2 the run could not start, 3 an I/O failure
//! during or after it, 1 any other failure.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use clap::{Parser, Subcommand, ValueEnum};
use gvf_safetyd::output::Telemetry;
use gvf_safetyd::run::StopSignal;
use gvf_safetyd::run::{check_bus_policy, run_live, LiveOutputs, RunReport};
use gvf_safetyd::run::{run_replay, ReplayOptions};
use gvf_safetyd::setup::prepare;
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
        /// Serve a live Foxglove view of the run (WebSocket, Foxglove protocol v1) on
        /// ADDR:PORT; without a value on 127.0.0.1:8765. Off by default.
        #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1,
              default_missing_value = gvf_safetyd::output::FOXGLOVE_DEFAULT_ADDR)]
        foxglove: Option<SocketAddr>,
        /// Log lines on stderr as text or one JSON object per line (`RUST_LOG` filters both).
        #[arg(long, value_enum, default_value_t = LogFormat::Text)]
        log_format: LogFormat,
    },
    /// Print the full default configuration as TOML, the model cards as they resolve now.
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
        /// Log lines on stderr as text or one JSON object per line (`RUST_LOG` filters both).
        #[arg(long, value_enum, default_value_t = LogFormat::Text)]
        log_format: LogFormat,
    },
}

/// The form of the log lines on stderr.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum LogFormat {
    /// One line of text per event (no colours unless stderr is a terminal).
    Text,
    /// One JSON object per line (tracing-subscriber's JSON formatter).
    Json,
}

impl Cli {
    fn log_format(&self) -> LogFormat {
        match self.command {
            Command::Run { log_format, .. } | Command::Replay { log_format, .. } => log_format,
            Command::PrintConfig => LogFormat::Text,
        }
    }
}

/// Log to stderr in `format`, filtered by `RUST_LOG` (default `info`).
fn init_logging(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(filter);
    match format {
        LogFormat::Text => builder
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .init(),
        LogFormat::Json => builder.json().init(),
    }
}

fn install_stop_handler() -> Result<Arc<StopSignal>, DaemonError> {
    let stop = Arc::new(StopSignal::new());
    let s = stop.clone();
    ctrlc::set_handler(move || s.request()).map_err(|e| DaemonError::Setup {
        what: format!("cannot install the SIGINT/SIGTERM handler: {e}"),
    })?;
    Ok(stop)
}

/// Writes `text` and a newline to stdout. A closed stdout (`gvf-safetyd print-config | head`) is
/// not an error of the run: the write fails quietly instead of panicking like `println!`.
fn say(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout().lock(), "{text}");
}

/// The run's summary on stdout and its histogram files; a histogram file that cannot be written
/// fails the run with [`DaemonError::WriteOutput`] (exit code 3) after everything else is out.
fn finish(config: &Config, telemetry: &Telemetry, r: &RunReport) -> Result<(), DaemonError> {
    if config.telemetry.print_table {
        say(&telemetry.table());
    }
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
    if let Some(v) = r.foxglove {
        say(&format!(
            "foxglove: {} clients served, {} refused, {} messages sent, {} dropped by the queue, {} dropped for slow clients",
            v.clients_total, v.clients_refused, v.sent, v.queue_dropped, v.client_dropped
        ));
    }
    telemetry.write_histograms(&config.telemetry.histogram_dir)?;
    Ok(())
}

fn run(cli: Cli, stop: Arc<StopSignal>) -> Result<(), DaemonError> {
    match cli.command {
        Command::PrintConfig => {
            say(gvf_safetyd::config::print_config().trim_end());
            Ok(())
        }
        Command::Run {
            config,
            record,
            foxglove,
            ..
        } => {
            let p = prepare(config.as_deref())?;
            let cfg = &p.config;
            let env_url = std::env::var_os("LCM_DEFAULT_URL");
            let url = gvf_safetyd::bus::bus_url(env_url.as_deref(), &cfg.bus.default_url)?;
            check_bus_policy(&url, cfg)?;
            let outputs = LiveOutputs {
                record: record.as_deref(),
                foxglove,
            };
            let report = run_live(cfg, &url, p.models, stop, outputs)?;
            finish(cfg, &report.telemetry, &report)
        }
        Command::Replay {
            input,
            output,
            config,
            speed,
            ..
        } => {
            if !input.is_file() {
                return Err(DaemonError::OpenInput {
                    path: input,
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "no such file (an input log must exist)",
                    ),
                });
            }
            if let Some(s) = speed.filter(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(DaemonError::Argument {
                    arg: "--speed",
                    reason: format!("{s} must be a positive number"),
                });
            }
            let p = prepare(config.as_deref())?;
            let cfg = &p.config;
            let opts = ReplayOptions {
                input,
                output,
                speed,
            };
            let report = run_replay(cfg, p.models, &opts, stop)?;
            tracing::info!(out = %opts.output.display(), ticks = report.ticks.ticks, "replay written");
            finish(cfg, &report.telemetry, &report)
        }
    }
}

fn main() {
    // Before anything else: a SIGINT/SIGTERM while the daemon starts (loading ONNX Runtime and
    // the models takes a while) is a clean stop at the first tick, exit 0, not a kill.
    let stop = match install_stop_handler() {
        Ok(stop) => stop,
        Err(e) => {
            eprintln!("gvf-safetyd: error: {}", e.report());
            exit_now(e.exit_code())
        }
    };
    let cli = Cli::parse();
    init_logging(cli.log_format());
    let code = match run(cli, stop) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("gvf-safetyd: error: {}", e.report());
            e.exit_code()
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
