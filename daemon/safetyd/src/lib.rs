//! gvf-safetyd: the deterministic fixed-rate GVF safety monitor (library), in rooms that follow
//! one tick's data: [`bus`] (LCM in and out) → [`input`] (decode, count, hand over) → [`run`]
//! (the tick loop on its schedule, live or from a log) → [`stages`] (latch, perception,
//! features, GVF inference with [`model`], control, rear alert, RSS) → [`output`] (sinks,
//! record, telemetry); [`config`] and [`setup`] are what happens before the first tick.
//! `gvf-tools demo` drives the same pipeline closed loop against the simulator in-process.

pub mod bus;
pub mod config;
pub mod error;
pub mod input;
pub mod model;
pub mod output;
pub mod run;
pub mod setup;
pub mod stages;

pub use config::Config;
pub use error::DaemonError;
pub use model::{find_onnxruntime_library, init_onnxruntime, OrtLibError, OrtLibrary};
