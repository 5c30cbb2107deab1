//! Replay throughput and memory of `gvf-tools bench replay`: ticks/s of
//! `gvf_safetyd::run::run_replay` in-process and peak RSS of the `gvf-safetyd replay` binary, on
//! the radar-only and LIDAR logs.

use gvf_safetyd::run::StopSignal;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use gvf_safetyd::run::{run_replay, ReplayOptions};
use gvf_safetyd::stages::Models;
use serde::Serialize;

use super::common::{daemon_config, ModelSet};

/// One replay measurement.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayResult {
    /// "radar" or "lidar".
    pub label: String,
    /// Input log.
    pub log: PathBuf,
    /// Log size, bytes.
    pub log_bytes: u64,
    /// Ticks replayed.
    pub ticks: u64,
    /// Wall time of `run_replay`, s.
    pub wall_s: f64,
    /// Ticks per second.
    pub ticks_per_s: f64,
    /// Target, ticks/s.
    pub target_ticks_per_s: f64,
    /// Peak RSS of the `gvf-safetyd replay` child, KiB.
    pub binary_peak_rss_kib: u64,
    /// Wall time of the child including start-up (ORT, models), s.
    pub binary_wall_s: f64,
}

/// Run `cmd` and return (exit ok, peak RSS KiB, wall s) from `wait4`.
fn run_with_rusage(mut cmd: Command) -> Result<(bool, u64, f64)> {
    let t = Instant::now();
    let child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .context("start gvf-safetyd")?;
    let pid = child.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: `rusage` is a C struct of integers, for which all-zero bytes are a valid value.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `status` and `ru` are live, writable locals of the types wait4 writes, and `pid`
    // is our own unreaped child (spawned above, not waited on by anything else).
    let rc = unsafe { libc::wait4(pid, &mut status, 0, &mut ru) };
    let wall = t.elapsed().as_secs_f64();
    if rc != pid {
        bail!("wait4 failed: {}", std::io::Error::last_os_error());
    }
    let ok = libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0;
    Ok((ok, ru.ru_maxrss as u64, wall))
}

/// Read `log` once, discarding the bytes, so that the timed replay finds it in the page cache.
fn warm_page_cache(log: &Path) -> Result<()> {
    let mut f = std::fs::File::open(log).with_context(|| format!("opening {}", log.display()))?;
    std::io::copy(&mut f, &mut std::io::sink())
        .with_context(|| format!("reading {}", log.display()))?;
    Ok(())
}

/// Replay `log` in-process and with the binary.
///
/// The in-process replay (anchor pass, decode, tick, write OUT) runs as fast as possible; the log
/// is read through once before the clock starts, so that the figure is the replay's and not the
/// disk's. The binary's peak RSS is the `wait4` rusage of the child. (Live peak RSS is taken from
/// the bus benchmark's daemon, `VmHWM` before it stops.)
#[allow(clippy::too_many_arguments)]
pub fn run_one(
    env: &ort::environment::Environment,
    models: &ModelSet,
    label: &str,
    log: &Path,
    lidar: bool,
    target: f64,
    daemon_bin: &Path,
    work: &Path,
) -> Result<ReplayResult> {
    let config = daemon_config(models, 20.0, lidar);
    let out = work.join(format!("replay-{label}.out.lcmlog"));
    let loaded = Models::load(env, &config)?;
    let opts = ReplayOptions {
        input: log.to_path_buf(),
        output: out.clone(),
        speed: None,
    };
    warm_page_cache(log)?;
    let t = Instant::now();
    let report = run_replay(&config, loaded, &opts, Arc::new(StopSignal::new()))?;
    let wall_s = t.elapsed().as_secs_f64();
    let ticks = report.ticks.ticks;

    let cfg_path = work.join(format!("replay-{label}.toml"));
    std::fs::write(&cfg_path, config.to_toml())?;
    let mut cmd = Command::new(daemon_bin);
    cmd.arg("replay")
        .arg("--in")
        .arg(log)
        .arg("--out")
        .arg(work.join(format!("replay-{label}.bin.lcmlog")))
        .arg("--config")
        .arg(&cfg_path)
        .env("RUST_LOG", "warn");
    let (ok, rss, bin_wall) = run_with_rusage(cmd)?;
    if !ok {
        bail!(
            "{} replay on {} failed",
            daemon_bin.display(),
            log.display()
        );
    }
    let _ = std::fs::remove_file(&out);
    let _ = std::fs::remove_file(work.join(format!("replay-{label}.bin.lcmlog")));
    let r = ReplayResult {
        label: label.into(),
        log: log.to_path_buf(),
        log_bytes: std::fs::metadata(log).map(|m| m.len()).unwrap_or(0),
        ticks,
        wall_s,
        ticks_per_s: ticks as f64 / wall_s.max(1e-9),
        target_ticks_per_s: target,
        binary_peak_rss_kib: rss,
        binary_wall_s: bin_wall,
    };
    println!(
        "replay {}: {} ticks in {:.2} s = {:.0} ticks/s (target >= {}), log {:.1} MB; gvf-safetyd replay binary: peak RSS {:.1} MiB, {:.2} s wall incl. start-up",
        r.label,
        r.ticks,
        r.wall_s,
        r.ticks_per_s,
        r.target_ticks_per_s,
        r.log_bytes as f64 / 1e6,
        r.binary_peak_rss_kib as f64 / 1024.0,
        r.binary_wall_s
    );
    Ok(r)
}
