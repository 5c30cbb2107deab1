//! Timing telemetry: HdrHistograms per stage, tick compute, wake-up jitter and
//! input-to-output latency (µs), the percentile table printed at shutdown and `.hgrm`
//! percentile-distribution files. Telemetry never feeds an output other than `monitor_stats_t`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;

use crate::error::DaemonError;

/// Highest value tracked, µs (60 s); larger values are clamped.
const MAX_US: u64 = 60_000_000;

/// Names of the pipeline stages, in order; index = [`Stage`] as usize.
pub const STAGE_NAMES: [&str; 9] = [
    "latch",
    "perception",
    "features",
    "inference",
    "quality",
    "control",
    "rear_alert",
    "rss",
    "publish",
];

/// A pipeline stage, for per-stage timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Draining the hand-over queue and latching the latest inputs.
    Latch = 0,
    /// Zones, cumulants, nearest objects.
    Perception = 1,
    /// Feature vectors.
    Features = 2,
    /// GVF inference (all models).
    Inference = 3,
    /// The online prediction-quality monitor.
    Quality = 4,
    /// Supervisor and controller.
    Control = 5,
    /// Rear alert.
    RearAlert = 6,
    /// RSS safe distances (published beside the predictions).
    Rss = 7,
    /// Filling, encoding and publishing the outputs.
    Publish = 8,
}

fn new_histogram() -> Histogram<u64> {
    // 3 significant digits over 1 µs .. 60 s: fixed size, no allocation when recording.
    Histogram::new_with_bounds(1, MAX_US, 3).expect("static histogram bounds are valid")
}

/// One named histogram of µs values.
#[derive(Debug, Clone)]
pub struct NamedHistogram {
    /// File and table name.
    pub name: &'static str,
    /// The values, µs.
    pub hist: Histogram<u64>,
}

impl NamedHistogram {
    fn new(name: &'static str) -> Self {
        Self {
            name,
            hist: new_histogram(),
        }
    }

    /// Record one value, µs (negative values count as 0, huge ones are clamped).
    pub fn record_us(&mut self, value_us: i64) {
        let v = value_us.clamp(0, MAX_US as i64) as u64;
        self.hist.saturating_record(v.max(1));
    }
}

/// p50 / p99 / p99.9 / max of a histogram, µs (0 when empty).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Summary {
    /// Median.
    pub p50_us: i64,
    /// 99th percentile.
    pub p99_us: i64,
    /// 99.9th percentile.
    pub p999_us: i64,
    /// Maximum.
    pub max_us: i64,
}

/// Summary of one histogram.
pub fn summarize(h: &Histogram<u64>) -> Summary {
    if h.is_empty() {
        return Summary::default();
    }
    Summary {
        p50_us: h.value_at_quantile(0.5) as i64,
        p99_us: h.value_at_quantile(0.99) as i64,
        p999_us: h.value_at_quantile(0.999) as i64,
        max_us: h.max() as i64,
    }
}

/// All the daemon's histograms.
#[derive(Debug, Clone)]
pub struct Telemetry {
    /// One per stage, in [`STAGE_NAMES`] order.
    pub stages: Vec<NamedHistogram>,
    /// Whole tick compute (wake-up to publish done).
    pub tick_compute: NamedHistogram,
    /// Actual − scheduled tick start.
    pub jitter: NamedHistogram,
    /// Message receive → publish of the tick that used it.
    pub latency: NamedHistogram,
    /// The same three, reset after every `monitor_stats_t`.
    interval: [NamedHistogram; 3],
}

impl Default for Telemetry {
    fn default() -> Self {
        Self::new()
    }
}

impl Telemetry {
    /// Empty histograms.
    pub fn new() -> Self {
        Self {
            stages: STAGE_NAMES.iter().map(|n| NamedHistogram::new(n)).collect(),
            tick_compute: NamedHistogram::new("tick_compute"),
            jitter: NamedHistogram::new("wakeup_jitter"),
            latency: NamedHistogram::new("input_to_output"),
            interval: [
                NamedHistogram::new("tick_compute"),
                NamedHistogram::new("wakeup_jitter"),
                NamedHistogram::new("input_to_output"),
            ],
        }
    }

    /// Record a stage's duration.
    pub fn record_stage(&mut self, stage: Stage, us: i64) {
        self.stages[stage as usize].record_us(us);
    }

    /// Record a tick's compute time.
    pub fn record_tick_compute(&mut self, us: i64) {
        self.tick_compute.record_us(us);
        self.interval[0].record_us(us);
    }

    /// Record a tick's wake-up jitter.
    pub fn record_jitter(&mut self, us: i64) {
        self.jitter.record_us(us);
        self.interval[1].record_us(us);
    }

    /// Record one input-to-output latency.
    pub fn record_latency(&mut self, us: i64) {
        self.latency.record_us(us);
        self.interval[2].record_us(us);
    }

    /// Summaries of (tick compute, jitter, latency) since the last call, then reset them.
    pub fn take_interval(&mut self) -> [Summary; 3] {
        let out = [
            summarize(&self.interval[0].hist),
            summarize(&self.interval[1].hist),
            summarize(&self.interval[2].hist),
        ];
        for h in &mut self.interval {
            h.hist.reset();
        }
        out
    }

    /// Every cumulative histogram: stages, then tick compute, jitter, latency.
    pub fn all(&self) -> impl Iterator<Item = &NamedHistogram> {
        self.stages
            .iter()
            .chain([&self.tick_compute, &self.jitter, &self.latency])
    }

    /// The percentile table (µs): p50, p90, p99, p99.9, max, count per histogram.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "histogram (µs)", "p50", "p90", "p99", "p99.9", "max", "count"
        );
        for h in self.all() {
            let q = |x: f64| {
                if h.hist.is_empty() {
                    0
                } else {
                    h.hist.value_at_quantile(x)
                }
            };
            let _ = writeln!(
                s,
                "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
                h.name,
                q(0.5),
                q(0.9),
                q(0.99),
                q(0.999),
                h.hist.max(),
                h.hist.len()
            );
        }
        s
    }

    /// Write the `.hgrm` files to `dir` if it is not empty (`telemetry.histogram_dir`), after a
    /// run: a file that cannot be written is [`DaemonError::WriteOutput`].
    pub fn write_histograms(&self, dir: &Path) -> Result<(), DaemonError> {
        if dir.as_os_str().is_empty() {
            return Ok(());
        }
        let paths = self
            .write_hgrm_files(dir)
            .map_err(|source| DaemonError::WriteOutput {
                path: dir.to_path_buf(),
                source,
            })?;
        tracing::info!(dir = %dir.display(), files = paths.len(), "histograms written");
        Ok(())
    }

    /// Write one `NAME.hgrm` per histogram into `dir` (created if needed); returns the paths.
    pub fn write_hgrm_files(&self, dir: &Path) -> std::io::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir)?;
        let mut paths = Vec::new();
        for h in self.all() {
            let path = dir.join(format!("{}.hgrm", h.name));
            let tmp = dir.join(format!(".{}.hgrm.tmp", h.name));
            std::fs::write(&tmp, percentile_distribution(&h.hist))?;
            std::fs::rename(&tmp, &path)?;
            paths.push(path);
        }
        Ok(paths)
    }
}

/// HdrHistogram's text percentile distribution (the `.hgrm` format of
/// `outputPercentileDistribution`, 5 ticks per half distance, values in µs).
pub fn percentile_distribution(h: &Histogram<u64>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    if !h.is_empty() {
        let mut total = 0u64;
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let inv = if q < 1.0 {
                format!("{:>14.2}", 1.0 / (1.0 - q))
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "{:>12.3} {:>14.12} {:>10} {}",
                h.highest_equivalent(v.value_iterated_to()) as f64,
                q,
                total,
                inv
            );
        }
    }
    let _ = writeln!(
        s,
        "#[Mean    = {:>12.3}, StdDeviation   = {:>12.3}]",
        h.mean(),
        h.stdev()
    );
    let _ = writeln!(
        s,
        "#[Max     = {:>12.3}, Total count    = {:>12}]",
        h.max() as f64,
        h.len()
    );
    let _ = writeln!(
        s,
        "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
        h.buckets(),
        h.distinct_values()
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_summarises_and_resets_the_interval() {
        let mut t = Telemetry::new();
        for v in 1..=1000 {
            t.record_tick_compute(v);
        }
        t.record_jitter(-5);
        let [compute, jitter, latency] = t.take_interval();
        assert!((495..=505).contains(&compute.p50_us), "{compute:?}");
        assert!((985..=1000).contains(&compute.p99_us));
        assert_eq!(compute.max_us, 1000);
        assert_eq!(jitter.max_us, 1);
        assert_eq!(latency, Summary::default());
        assert_eq!(t.take_interval()[0], Summary::default());
        // The cumulative histogram keeps everything.
        assert_eq!(t.tick_compute.hist.len(), 1000);
    }

    #[test]
    fn table_and_hgrm_files() {
        let mut t = Telemetry::new();
        t.record_stage(Stage::Inference, 12);
        t.record_latency(300);
        let table = t.table();
        assert!(table.contains("inference"));
        assert!(table.contains("input_to_output"));
        let dir = std::env::temp_dir().join(format!("gvf-hgrm-{}", std::process::id()));
        let paths = t.write_hgrm_files(&dir).unwrap();
        assert_eq!(paths.len(), STAGE_NAMES.len() + 3);
        let text = std::fs::read_to_string(dir.join("inference.hgrm")).unwrap();
        assert!(text.contains("Percentile"));
        assert!(text.contains("Total count    =            1"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
