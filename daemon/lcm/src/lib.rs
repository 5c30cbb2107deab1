//! `gvf_lcm`: the workspace's one binding of the system liblcm (its C API), used by the daemon,
//! the tools and the tests: [`Lcm`] instances on an explicit URL, raw and typed publish and
//! subscribe, handling with timeouts that tell a timeout from the end of a `file://` log.
//!
//! The URL is always given by the caller (the crate never reads `LCM_DEFAULT_URL`; the
//! programs read it once, as their documented default). `udpm://` multicast reaches the
//! network: the project's tests use it only inside private network namespaces.
//!
//! ```
//! use gvf_lcm::{HandleOutcome, Lcm};
//! use msg_types::{AccCommand, LcmMessage};
//! use std::sync::mpsc;
//! use std::time::Duration;
//!
//! // memq:// delivers within one instance, in the process.
//! let mut lcm = Lcm::new("memq://").unwrap();
//! let (tx, rx) = mpsc::channel();
//! lcm.subscribe_message("ACC_COMMAND", move |_, msg: Result<&AccCommand, _>| {
//!     let _ = tx.send(msg.cloned());
//! })
//! .unwrap();
//! let cmd = AccCommand { utime: 7, ..Default::default() };
//! lcm.publish_message("ACC_COMMAND", &cmd).unwrap();
//! assert_eq!(lcm.handle_timeout(Duration::from_millis(100)).unwrap(), HandleOutcome::Handled);
//! assert_eq!(rx.try_recv().unwrap(), Ok(cmd));
//! ```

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
