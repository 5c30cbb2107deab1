//! gvf-safetyd: the deterministic fixed-rate GVF safety monitor (library).
//!
//! A receive thread takes every LCM message raw, decodes and counts it ([`input`]) and hands it
//! over a bounded queue (oldest dropped when full) to the tick thread. The tick thread runs the
//! [`pipeline`] on absolute deadlines ([`schedule`], [`clock`]): latch → perception → features
//! → GVF inference ([`model`]: `gvf_core::mlp` by default, checked against ONNX Runtime via
//! `ort` at load; ONNX Runtime itself with `engine = onnxruntime`) → supervisor and controller
//! → rear alert → publish. Only the tick time feeds the outputs; timing goes to [`telemetry`] and
//! `monitor_stats_t`. Modes: [`live`] (LCM), [`replay`] (log in, log out, byte-identical);
//! `gvf-tools demo` drives the same pipeline closed loop against the simulator in-process.

pub mod bus;
pub mod clock;
pub mod config;
pub mod config_error;
pub mod error;
pub mod handover;
pub mod input;
pub mod latch;
pub mod lcm_ffi;
pub mod lcm_publish;
pub mod lcm_receive;
pub mod lcm_witness;
pub mod live;
pub mod model;
pub mod monitor;
pub mod ort_lib;
pub mod pipeline;
pub mod record;
pub mod recycle;
pub mod replay;
pub mod schedule;
pub mod setup;
pub mod sink;
pub mod socket_drops;
pub mod stop;
pub mod telemetry;

pub use config::Config;
pub use error::DaemonError;
pub use ort_lib::{find_onnxruntime_library, init_onnxruntime, OrtLibError, OrtLibrary};

#[cfg(test)]
mod pipeline_tests;
