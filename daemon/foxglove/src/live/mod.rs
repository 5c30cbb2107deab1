//! The live view: a Foxglove WebSocket server (protocol v1) on its own thread, showing the
//! same topics as the MCAP export while the daemon runs; fed from the tick through a bounded
//! queue that drops and counts rather than wait.

pub mod client;
mod protocol;
mod server;
pub mod ws;

pub use server::{LiveCounters, LiveError, LiveFeed, LiveOptions, LiveServer, LiveStats};
