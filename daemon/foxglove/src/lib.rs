//! `gvf_foxglove`: gvf-safety's LCM messages as Foxglove channels, the conversion behind
//! `gvf-tools export-mcap` (an MCAP file) and the daemon's live view (`gvf-safetyd run
//! --foxglove`, a WebSocket server), both written against the Foxglove SDK's context.
//!
//! - [`scene`]: the pure conversions (points into the vehicle frame, boxes, ego, frames).
//! - [`Bridge`]: one SDK context's channels; `log(channel, bytes, utime)` per message.
//! - [`live`]: the WebSocket server of the live view and the tick's feed into it.

pub mod bridge;
pub mod live;
pub mod scene;

pub use bridge::{Bridge, Logged, BOXES_TOPIC, EGO_TOPIC, RAW_SCHEMA_NAME, TF_TOPIC};
pub use foxglove;
pub use scene::{Rig, ODOM_FRAME, VEHICLE_FRAME};

/// The SDK's error (a channel, a sink or the server).
pub type FoxgloveError = foxglove::FoxgloveError;
