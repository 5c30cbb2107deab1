//! Running the pipeline: the one tick driver ([`TickLoop`]) on its schedule and clock, fed
//! live from the bus ([`run_live`]) or from a log ([`run_replay`], after the log's survey),
//! its state changes logged by the [`EventLog`].

mod clock;
mod event_log;
mod live;
mod replay;
mod schedule;
mod stop;
mod survey;
mod tick_loop;

pub use clock::{Clock, MockClock, MonotonicClock};
pub use event_log::{
    BurstKind, Cause, Event, EventLog, FirstNames, Health, Observed, BURST_LOG_INTERVAL_US,
};
pub use live::{
    check_bus_policy, run_live, HandOverSource, LiveOutputs, RunReport, RECEIVER_JOIN_TIMEOUT,
};
pub use replay::{run_replay, ReplayOptions};
pub use schedule::{Schedule, TickStart};
pub use stop::StopSignal;
pub use survey::{survey, Anchor, Damage, Survey};
pub use tick_loop::{InputSource, LoopTotals, RealTime, Slot, TickLoop};
