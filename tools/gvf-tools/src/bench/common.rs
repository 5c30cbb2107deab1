//! Shared pieces of `gvf-tools bench` (and of the `gvf-bench-alloc` binary): the GVF models to
//! benchmark (the shipped `models/*.card.json`, else stand-ins exported in the bench with the
//! trainer's exporter, never a checked-in placeholder), daemon configurations for the radar-only
//! and LIDAR logs, ONNX Runtime start-up, histogram helpers (ns and µs), the machine
//! description, and JSON result files.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use gvf_core::geometry::Extrinsics;
use gvf_core::{Cumulant, SensorKind};
use gvf_safetyd::config::SensorConfig;
use gvf_safetyd::Config;
use gvf_train::card::{export_layers, CardInputs};
use gvf_train::net::{GvfNet, MlpSpec};
use gvf_train::observe::schema_for;
use hdrhistogram::Histogram;
use serde::Serialize;

/// Roof LIDAR id and mounting of `gvf_sim`'s rig (`gvf_sim::sensors::rig`).
pub const LIDAR_ID: &str = "lidar_roof";

/// Hidden widths of the stand-in models (the trainer's MLP shape, 64-64).
pub const STANDIN_HIDDEN: [usize; 2] = [64, 64];

/// The three model cards used by a run and where they came from.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSet {
    /// Front, rear, speed cards.
    pub cards: [PathBuf; 3],
    /// "shipped models/*.card.json" or a description of the stand-ins.
    pub source: String,
}

/// The shipped models when all three cards exist under `root/models`, else stand-ins: seeded
/// untrained `F -> 64 -> 64 -> 3` MLPs exported by `gvf_train` into `work` (same graph shape
/// and cost as trained ones; their predictions are meaningless, which timing does not care
/// about).
pub fn model_set(root: &Path, work: &Path) -> Result<ModelSet> {
    let shipped = Cumulant::ALL.map(|c| root.join("models").join(c.card_file_name()));
    if shipped.iter().all(|p| p.is_file()) {
        return Ok(ModelSet {
            cards: shipped,
            source: "shipped models/*.card.json".into(),
        });
    }
    std::fs::create_dir_all(work).with_context(|| format!("create {}", work.display()))?;
    let mut cards = Vec::new();
    for (k, c) in [Cumulant::Front, Cumulant::Rear, Cumulant::Speed]
        .into_iter()
        .enumerate()
    {
        let schema = schema_for(c);
        let spec = MlpSpec {
            inputs: schema.len(),
            hidden: STANDIN_HIDDEN.to_vec(),
            outputs: gvf_core::GAMMAS.len(),
        };
        let seed = 1000 + k as u64;
        let net = GvfNet::new_seeded(spec, seed)?;
        let mut inputs =
            CardInputs::hand_set(c, "gvf-tools bench: untrained stand-in (timing only)");
        inputs.training.seed = seed;
        let path =
            export_layers(work, c.as_str(), &net.weights()?, &inputs).with_context(|| {
                format!("export the {} stand-in into {}", c.as_str(), work.display())
            })?;
        cards.push(path);
    }
    let cards: [PathBuf; 3] = cards.try_into().expect("three cards");
    Ok(ModelSet {
        cards,
        source: format!(
            "stand-ins exported by gvf_train (F-{}-{}-3, untrained; models/ had no cards)",
            STANDIN_HIDDEN[0], STANDIN_HIDDEN[1]
        ),
    })
}

/// The daemon's default configuration with `models`, ticking at `rate_hz`; with `lidar` the
/// simulator's roof LIDAR is configured beside the two radars.
pub fn daemon_config(models: &ModelSet, rate_hz: f64, lidar: bool) -> Config {
    let mut c = Config::default();
    c.models.front_card = models.cards[0].clone();
    c.models.rear_card = models.cards[1].clone();
    c.models.speed_card = models.cards[2].clone();
    c.tick.rate_hz = rate_hz;
    c.telemetry.print_table = false;
    if lidar {
        c.sensors.push(lidar_sensor());
    }
    c
}

/// The roof LIDAR as a daemon sensor (x 1.4 m, z 1.95 m, as `gvf_sim::sensors::lidar_roof`).
pub fn lidar_sensor() -> SensorConfig {
    SensorConfig {
        id: LIDAR_ID.into(),
        kind: SensorKind::Lidar,
        extrinsics: Extrinsics {
            x_m: 1.4,
            z_m: 1.95,
            ..Default::default()
        },
    }
}

/// Start ONNX Runtime the way the daemon does (config key empty → `ORT_DYLIB_PATH`, the
/// project's `.venv`, the system).
pub fn init_ort() -> Result<(ort::environment::Environment, PathBuf)> {
    let (env, lib) = gvf_safetyd::init_onnxruntime(None)?;
    Ok((env, lib.path))
}

/// A ns histogram (1 ns .. 10 s, 3 significant digits).
pub fn ns_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("static bounds")
}

/// A µs histogram (1 µs .. 60 s, 3 significant digits), as the daemon's telemetry.
pub fn us_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000, 3).expect("static bounds")
}

/// Record a value, clamped into the histogram's range.
pub fn record(h: &mut Histogram<u64>, v: i64) {
    let v = (v.max(1) as u64).min(h.high());
    h.saturating_record(v);
}

/// Percentiles of one histogram (same unit as recorded).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Pct {
    /// Samples.
    pub count: u64,
    /// Minimum.
    pub min: u64,
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Maximum.
    pub max: u64,
    /// Mean.
    pub mean: f64,
}

/// Percentiles of `h`.
pub fn pct(h: &Histogram<u64>) -> Pct {
    if h.is_empty() {
        return Pct::default();
    }
    Pct {
        count: h.len(),
        min: h.min(),
        p50: h.value_at_quantile(0.5),
        p90: h.value_at_quantile(0.9),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        max: h.max(),
        mean: h.mean(),
    }
}

/// Write `h` as an HdrHistogram `.hgrm` percentile distribution (the daemon's writer).
pub fn write_hgrm(dir: &Path, name: &str, h: &Histogram<u64>) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let path = dir.join(format!("{name}.hgrm"));
    std::fs::write(&path, gvf_safetyd::output::percentile_distribution(h))
        .with_context(|| format!("write {}", path.display()))?;
    Ok(path)
}

/// One line of a percentile table.
pub fn pct_line(name: &str, unit: &str, p: &Pct) -> String {
    format!(
        "  {name:<34} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  {unit}  (n={})",
        p.min, p.p50, p.p90, p.p99, p.p999, p.max, p.count
    )
}

/// Header for [`pct_line`].
pub fn pct_header() -> String {
    format!(
        "  {:<34} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "", "min", "p50", "p90", "p99", "p99.9", "max"
    )
}

/// Where the benchmarked machine stands.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// Online CPUs.
    pub cores: usize,
    /// `uname -r`.
    pub kernel: String,
    /// CPU model name.
    pub cpu: String,
    /// `/proc/loadavg` (1, 5, 15 min) when the part started.
    pub loadavg: String,
    /// UTC time when the part started.
    pub utc: String,
}

fn read_trim(path: &str) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// The machine now.
pub fn machine() -> Machine {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_default();
    let load = read_trim("/proc/loadavg");
    let loadavg = load
        .split_whitespace()
        .take(3)
        .collect::<Vec<_>>()
        .join(" ");
    let utc = std::process::Command::new("date")
        .args(["-u", "+%Y-%m-%d %H:%M:%S UTC"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    Machine {
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        kernel: read_trim("/proc/sys/kernel/osrelease"),
        cpu,
        loadavg,
        utc,
    }
}

/// Write `value` as pretty JSON to `path`.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    let mut s = serde_json::to_string_pretty(value)?;
    s.push('\n');
    std::fs::write(path, s).with_context(|| format!("write {}", path.display()))
}

/// Peak resident set size of this process so far, KiB (`VmHWM`).
pub fn peak_rss_kib(pid: Option<u32>) -> Option<u64> {
    let path = match pid {
        Some(p) => format!("/proc/{p}/status"),
        None => "/proc/self/status".into(),
    };
    let s = std::fs::read_to_string(path).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;
    use gvf_train::card::{read_card, verify_card};

    #[test]
    fn without_shipped_models_the_stand_ins_are_exported_with_valid_cards() {
        let base = std::env::temp_dir().join(format!("gvf-bench-standins-{}", std::process::id()));
        let (root, work) = (base.join("root"), base.join("work"));
        std::fs::create_dir_all(&root).unwrap();
        let set = model_set(&root, &work).unwrap();
        assert!(set.source.starts_with("stand-ins"), "{}", set.source);
        for (path, c) in set
            .cards
            .iter()
            .zip([Cumulant::Front, Cumulant::Rear, Cumulant::Speed])
        {
            let card = read_card(path).unwrap();
            assert_eq!(card.cumulant, c);
            assert!(card.training.seed >= 1000, "{:?}", card.training);
            verify_card(&card, &work).unwrap();
        }
        std::fs::remove_dir_all(&base).unwrap();
    }
}
