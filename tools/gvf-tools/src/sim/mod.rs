//! `gvf-tools sim`: run a named, seeded scenario of the traffic simulator, either open loop
//! into an LCM log (a built-in driver drives the ego) or closed loop on the LCM bus (the ego
//! follows ACC_COMMAND.target_speed_mps), optionally plotting gaps and speeds.

pub mod bus;
mod plot;

use crate::exit::usage;
use anyhow::{Context, Result};
use bus::{run_closed_loop, ClosedLoopOptions};
use gvf_sim::drivers::DriverKind;
use gvf_sim::record::{record_log, RecordOptions};
use gvf_sim::sensors::parse_lidar_resolution;
use gvf_sim::ScenarioSpec;
use msg_types::log::LogWriter;
use plot::{plot_run, PlotSample};
use std::io::BufWriter;
use std::path::PathBuf;

/// Arguments of `gvf-tools sim`.
#[derive(clap::Args, Debug, Clone)]
pub struct SimArgs {
    /// emergency-stop | follow-and-stop | rear-approach | stop-and-go | random
    #[arg(long)]
    pub scenario: String,
    /// Episode seed: same scenario + seed + options = byte-identical log.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write an LCM event log here (open loop).
    #[arg(long, value_name = "FILE.lcmlog")]
    pub out: Option<PathBuf>,
    /// Simulated duration in seconds (default: the scenario's).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Add the roof LIDAR with this resolution, e.g. 128x1024.
    #[arg(long, value_name = "BEAMSxCOLS")]
    pub lidar: Option<String>,
    /// Open-loop ego driver: acc-ca | idm | target-policy | behaviour.
    #[arg(long, default_value = "idm")]
    pub driver: String,
    /// Override a scenario parameter (repeatable), e.g. --param lead_decel_mps2=6.
    #[arg(long = "param", value_name = "KEY=VALUE")]
    pub params: Vec<String>,
    /// Publish on the LCM bus (LCM_DEFAULT_URL) and apply ACC_COMMAND to the ego.
    #[arg(long)]
    pub closed_loop: bool,
    /// Closed loop: advance one step per ACC_COMMAND answering the step's EGO_STATE (its
    /// `ego_utime`) instead of real time; unanswered steps are published again every 200 ms.
    #[arg(long, requires = "closed_loop")]
    pub lockstep: bool,
    /// Lockstep: give up when no ACC_COMMAND answers a step for this long.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub lockstep_timeout: f64,
    /// Plot gaps and speeds of the run (PNG or SVG by extension).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
}

/// The plot's title: the scenario, the seed and what drove the ego (in closed loop the
/// daemon's ACC_COMMAND, not `--driver`).
fn plot_title(args: &SimArgs) -> String {
    let driver = if args.closed_loop {
        "closed loop: ACC_COMMAND drove".to_string()
    } else {
        format!("driver {}", args.driver)
    };
    format!("{} (seed {}, {driver})", args.scenario, args.seed)
}

fn spec_from(args: &SimArgs) -> Result<ScenarioSpec> {
    let mut spec = ScenarioSpec::named(&args.scenario)
        .map_err(|e| crate::exit::Usage(format!("--scenario {}: {e}", args.scenario)))?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            usage!("--duration must be a positive number of seconds, got {d}");
        }
        spec.set("duration_s", &d.to_string())?;
    }
    for kv in &args.params {
        spec.set_kv(kv)
            .map_err(|e| crate::exit::Usage(format!("--param {kv}: {e}")))?;
    }
    Ok(spec)
}

/// Entry point of the `sim` command.
pub fn run(args: &SimArgs) -> Result<()> {
    let spec = spec_from(args)?;
    let lidar = args
        .lidar
        .as_deref()
        .map(parse_lidar_resolution)
        .transpose()?;
    let mut samples: Vec<PlotSample> = Vec::new();
    match (&args.out, args.closed_loop) {
        (Some(_), true) => usage!("--out and --closed-loop are exclusive"),
        (None, false) => usage!("give --out FILE.lcmlog (open loop) or --closed-loop"),
        (Some(out), false) => {
            let opts = RecordOptions {
                lidar,
                driver: DriverKind::parse(&args.driver)?,
            };
            let file =
                std::fs::File::create(out).with_context(|| format!("create {}", out.display()))?;
            let mut log = LogWriter::new(BufWriter::with_capacity(1 << 20, file));
            let started = std::time::Instant::now();
            let summary = record_log(&spec, args.seed, &opts, &mut log, |t, _| {
                samples.push(PlotSample::from(t))
            })?;
            log.into_inner()?;
            let wall_s = started.elapsed().as_secs_f64();
            println!(
                "sim {} seed {} driver {}: {:.2} s simulated in {:.2} s wall, {} steps, {} events, {} points, {} bytes, collision: {} -> {}",
                args.scenario,
                args.seed,
                opts.driver.name(),
                summary.sim_time_s,
                wall_s,
                summary.steps,
                summary.events,
                summary.points,
                summary.bytes,
                summary.collision.map_or("none", |c| match c {
                    gvf_sim::CollisionKind::Front => "front",
                    gvf_sim::CollisionKind::Rear => "rear",
                }),
                out.display()
            );
        }
        (None, true) => {
            if args.driver != "idm" {
                tracing::warn!("--driver is ignored in closed loop: ACC_COMMAND drives the ego");
            }
            let opts = ClosedLoopOptions {
                lidar,
                lockstep: args.lockstep,
                lockstep_timeout_s: args.lockstep_timeout,
                bus_url: gvf_tests::env_lcm_url(),
            };
            let summary = run_closed_loop(&spec, args.seed, &opts, |t| {
                samples.push(PlotSample::from(t))
            })?;
            let lockstep = if args.lockstep {
                format!(
                    " (lockstep; {} stale commands dropped, {} steps published again)",
                    summary.stale_commands, summary.republished_steps
                )
            } else {
                String::new()
            };
            println!(
                "sim {} seed {} closed loop: {} steps, {} commands received{lockstep}, collision: {:?}",
                args.scenario, args.seed, summary.steps, summary.commands, summary.collision
            );
        }
    }
    if let Some(path) = &args.plot {
        plot_run(path, &plot_title(args), &samples)?;
        println!("plot -> {}", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        sim: SimArgs,
    }

    #[test]
    fn the_plot_title_names_what_drove_the_ego() {
        let open = Cli::parse_from(["sim", "--scenario", "emergency-stop", "--driver", "acc-ca"]);
        assert_eq!(
            plot_title(&open.sim),
            "emergency-stop (seed 0, driver acc-ca)"
        );
        let closed = Cli::parse_from(["sim", "--scenario", "emergency-stop", "--closed-loop"]);
        let title = plot_title(&closed.sim);
        assert!(title.contains("ACC_COMMAND"), "{title}");
        assert!(!title.contains("idm"), "{title}");
    }
}
