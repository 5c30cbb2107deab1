//! Where the tick's results go: the output sinks (bus, log, memory), the run's record, the
//! live Foxglove view, the output files, `monitor_stats_t` and the timing telemetry.

mod file;
mod live_view;
mod monitor;
mod record;
mod sink;
mod telemetry;

pub use file::{refuse_same_file, PartialOutput};
pub use live_view::{rig, LiveViewSink, DEFAULT_ADDR as FOXGLOVE_DEFAULT_ADDR};
pub use monitor::fill_monitor_stats;
pub use record::{FlushPolicy, RecordSummary, RecordingSink};
pub use sink::{Collected, LogSink, OutputSink, VecSink, ViewDrops};
pub use telemetry::{
    percentile_distribution, summarize, NamedHistogram, Stage, Summary, Telemetry, STAGE_NAMES,
};
