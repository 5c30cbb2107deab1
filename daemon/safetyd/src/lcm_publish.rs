//! The tick thread's LCM publisher: its own `lcm_t` (liblcm's C API, on `LCM_DEFAULT_URL` like
//! the receive side's [`crate::lcm_receive::LcmReceiver`]) publishing already-encoded messages
//! straight from the caller's buffer. The `lcm` crate's `publish` allocates a `CString` for the
//! channel and a copy of the message on every call; here channel names are turned into C
//! strings once (the daemon has four output channels) and the bytes go to `lcm_publish` as they
//! are, so a steady-state tick publishes without touching the heap.

use std::ffi::{c_char, c_uint, CString};
use std::ptr::NonNull;

use crate::lcm_ffi::{lcm_create, lcm_destroy, lcm_publish, LcmT};

/// Channel C strings kept; more distinct channels than this are an error (the daemon has 4).
const MAX_CHANNELS: usize = 16;

/// A publishing LCM instance. Not `Sync`: one thread publishes.
pub struct LcmPublisher {
    lcm: NonNull<LcmT>,
    channels: Vec<(String, CString)>,
}

// SAFETY: an `lcm_t` may be moved to and used from another thread as long as one thread uses
// it at a time (liblcm's publish path takes the instance's own lock); `&mut self` on every use
// guarantees that.
unsafe impl Send for LcmPublisher {}

impl LcmPublisher {
    /// An instance on `LCM_DEFAULT_URL` (liblcm's default when it is unset).
    pub fn new() -> Result<Self, String> {
        // SAFETY: a null provider asks liblcm for its default (`LCM_DEFAULT_URL`).
        Self::from_ptr(unsafe { lcm_create(std::ptr::null()) })
    }

    /// An instance on `url` (e.g. `memq://`).
    pub fn with_url(url: &str) -> Result<Self, String> {
        let c = CString::new(url).map_err(|_| format!("LCM URL {url:?} contains NUL"))?;
        // SAFETY: `c` is a valid C string for the call; liblcm copies what it keeps.
        Self::from_ptr(unsafe { lcm_create(c.as_ptr()) })
    }

    fn from_ptr(ptr: *mut LcmT) -> Result<Self, String> {
        let lcm = NonNull::new(ptr).ok_or_else(|| "lcm_create failed".to_string())?;
        Ok(Self {
            lcm,
            channels: Vec::with_capacity(MAX_CHANNELS),
        })
    }

    fn channel(&mut self, channel: &str) -> std::io::Result<*const c_char> {
        if let Some((_, c)) = self.channels.iter().find(|(s, _)| s == channel) {
            return Ok(c.as_ptr());
        }
        if self.channels.len() == MAX_CHANNELS {
            return Err(std::io::Error::other(format!(
                "more than {MAX_CHANNELS} output channels"
            )));
        }
        let c = CString::new(channel).map_err(|_| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("channel name {channel:?} contains NUL"),
            )
        })?;
        let p = c.as_ptr();
        self.channels.push((channel.to_string(), c));
        Ok(p)
    }

    /// Publish one encoded message (fingerprint first) on `channel`.
    pub fn publish(&mut self, channel: &str, data: &[u8]) -> std::io::Result<()> {
        let len = c_uint::try_from(data.len()).map_err(|_| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{} bytes is too large for LCM", data.len()),
            )
        })?;
        let ch = self.channel(channel)?;
        // SAFETY: `lcm` is a live instance owned by `self`; `ch` points into a CString owned by
        // `self.channels`; `data` is valid for `len` bytes for the call; liblcm copies what it
        // sends and keeps neither pointer.
        let rc = unsafe { lcm_publish(self.lcm.as_ptr(), ch, data.as_ptr().cast(), len) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::other(format!(
                "lcm_publish on {channel} failed ({rc})"
            )))
        }
    }
}

impl Drop for LcmPublisher {
    fn drop(&mut self) {
        // SAFETY: created by `lcm_create`, destroyed once.
        unsafe { lcm_destroy(self.lcm.as_ptr()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn publishes_to_a_memq_instance_and_names_bad_channels() {
        // memq:// stays in the process; no network involved.
        let mut p = LcmPublisher::with_url("memq://").unwrap();
        p.publish("ACC_COMMAND", &[1, 2, 3]).unwrap();
        p.publish("ACC_COMMAND", &[4]).unwrap();
        assert_eq!(p.channels.len(), 1, "a channel's C string is made once");
        let e = p.publish("BAD\0NAME", &[1]).unwrap_err();
        assert!(e.to_string().contains("NUL"), "{e}");
    }
}
