//! `gvf_lcm`: the workspace's one binding of the system liblcm (its C API), used by the daemon, the
//! tools and the tests. It offers [`Lcm`] instances on an explicit URL, raw and typed publish and
//! subscribe, and handling with timeouts that tell a timeout from the end of a `file://` log.

#![deny(unsafe_op_in_unsafe_fn)]

mod error;
mod ffi;
mod instance;
mod subscription;

pub use error::LcmError;
pub use instance::{HandleOutcome, Lcm};
pub use subscription::{Received, Subscription};

/// liblcm's own default URL (what it uses when given none): the multicast group
/// 239.255.76.67, port 7667, TTL 0 (the host only).
pub const DEFAULT_URL: &str = "udpm://239.255.76.67:7667?ttl=0";

#[cfg(test)]
mod tests;
