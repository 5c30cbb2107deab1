//! `monitor_stats_t`: counters of both sides plus the timing summaries of the last interval.
//! The only output with wall-clock timing in it (excluded from replay determinism).

use msg_types::MonitorStats;

use crate::input::InputCounts;
use crate::output::{Summary, ViewDrops};
use crate::stages::TickCounts;

fn c(v: u64) -> i64 {
    v.min(i64::MAX as u64) as i64
}

/// Fill `out` for tick time `utime_us`.
pub fn fill_monitor_stats(
    utime_us: i64,
    input: &InputCounts,
    tick: &TickCounts,
    deadline_misses: u64,
    view: ViewDrops,
    [compute, jitter, latency]: [Summary; 3],
    out: &mut MonitorStats,
) {
    *out = MonitorStats {
        utime: utime_us,
        ticks: c(tick.ticks),
        deadline_misses: c(deadline_misses),
        msgs_received: c(input.received),
        msgs_malformed: c(input.malformed()),
        msgs_bad_fingerprint: c(input.bad_fingerprint),
        msgs_truncated: c(input.truncated),
        msgs_inconsistent: c(input.inconsistent),
        msgs_unknown_channel: c(input.unknown_channel),
        msgs_unknown_sensor: c(input.unknown_sensor),
        msgs_stale: c(tick.latch.stale),
        msgs_future: c(tick.latch.future),
        msgs_dropped: c(input.dropped + tick.latch_dropped),
        udp_datagrams_dropped: c(input.kernel_dropped),
        msgs_undelivered: c(input.undelivered()),
        points_nonfinite: c(tick.latch.points_nonfinite),
        fail_safe_entries: c(tick.fail_safe_entries),
        foxglove_queue_dropped: c(view.queue),
        foxglove_client_dropped: c(view.clients),
        tick_compute_p50_us: compute.p50_us,
        tick_compute_p99_us: compute.p99_us,
        tick_compute_p999_us: compute.p999_us,
        tick_compute_max_us: compute.max_us,
        jitter_p50_us: jitter.p50_us,
        jitter_p99_us: jitter.p99_us,
        jitter_p999_us: jitter.p999_us,
        jitter_max_us: jitter.max_us,
        latency_p50_us: latency.p50_us,
        latency_p99_us: latency.p99_us,
        latency_p999_us: latency.p999_us,
        latency_max_us: latency.max_us,
    };
}
