//! [`Lcm`]: one liblcm instance (`lcm_t`) on an explicit URL, with publishing (raw bytes or
//! typed messages, allocation-free once a channel has been seen), handling and its
//! notification descriptor. Subscriptions are in [`crate::subscription`].

use std::ffi::{c_int, c_uint, CStr, CString};
use std::os::fd::BorrowedFd;
use std::ptr::NonNull;
use std::time::Duration;

use msg_types::LcmMessage;

use crate::error::LcmError;
use crate::ffi::{
    lcm_create, lcm_destroy, lcm_get_fileno, lcm_handle, lcm_handle_timeout, lcm_publish,
    lcm_unsubscribe, LcmT,
};
use crate::subscription::SubEntry;

/// Channel names kept as C strings for publishing; further channels are converted on every
/// publish (one allocation each).
const MAX_CACHED_CHANNELS: usize = 32;

/// What one [`Lcm::handle`] or [`Lcm::handle_timeout`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandleOutcome {
    /// A message was dispatched to the subscriptions matching its channel (possibly none).
    Handled,
    /// Nothing arrived within the timeout.
    TimedOut,
    /// An instance reading a `file://` log is past its last event (every further call says so
    /// again at once).
    EndOfLog,
}

/// One liblcm instance. Every message it receives is dispatched, on the thread calling
/// [`handle`](Self::handle) or [`handle_timeout`](Self::handle_timeout), to the handlers of
/// the subscriptions whose pattern matches its channel.
///
/// `Send`: an `lcm_t` has no thread affinity (liblcm's own threads and locks are internal to
/// it), so an instance and its handlers (which must be `Send`) may move to another thread.
/// Not `Sync`: liblcm does not allow `lcm_handle` to run on one instance from two threads at
/// once, nor from inside a handler; every operation here takes `&mut self`, so one thread at a
/// time uses an instance and handlers cannot reach it.
///
/// Dropping it unsubscribes every subscription, destroys the instance, then frees the handlers.
///
/// The URL is always the caller's: the crate never reads `LCM_DEFAULT_URL` (the programs read it
/// once, as their documented default). `udpm://` multicast reaches the network: the project's tests
/// use it only inside private network namespaces.
///
/// ```
/// use gvf_lcm::{HandleOutcome, Lcm};
/// use msg_types::{AccCommand, LcmMessage};
/// use std::sync::mpsc;
/// use std::time::Duration;
///
/// // memq:// delivers within one instance, in the process.
/// let mut lcm = Lcm::new("memq://").unwrap();
/// let (tx, rx) = mpsc::channel();
/// lcm.subscribe_message("ACC_COMMAND", move |_, msg: Result<&AccCommand, _>| {
///     let _ = tx.send(msg.cloned());
/// })
/// .unwrap();
/// let cmd = AccCommand { utime: 7, ..Default::default() };
/// lcm.publish_message("ACC_COMMAND", &cmd).unwrap();
/// assert_eq!(lcm.handle_timeout(Duration::from_millis(100)).unwrap(), HandleOutcome::Handled);
/// assert_eq!(rx.try_recv().unwrap(), Ok(cmd));
/// ```
pub struct Lcm {
    pub(crate) raw: NonNull<LcmT>,
    pub(crate) url: String,
    /// A `file://` provider in read mode: liblcm's −1 from handling means the end of the log.
    reads_log: bool,
    pub(crate) subs: Vec<SubEntry>,
    channels: Vec<(String, CString)>,
    encode_buf: Vec<u8>,
}

// SAFETY: an `lcm_t` may be used from any thread as long as one thread uses it at a time, which
// `&mut self` on every operation guarantees; the handlers it owns are `Send` (required by
// `subscribe`), and the C strings and buffers are plain owned data.
unsafe impl Send for Lcm {}

impl Lcm {
    /// An instance on `url` (e.g. `udpm://239.255.76.67:7667?ttl=0`, `memq://`,
    /// `file:///path/run.lcmlog?speed=0`). The URL must not be empty: liblcm would then read
    /// `LCM_DEFAULT_URL` from the environment, and the callers decide the URL.
    pub fn new(url: &str) -> Result<Self, LcmError> {
        if url.is_empty() {
            return Err(LcmError::EmptyUrl);
        }
        let url_c = CString::new(url).map_err(|source| LcmError::UrlNul {
            url: url.to_owned(),
            source,
        })?;
        // SAFETY: `url_c` is a valid C string for the call; liblcm copies what it keeps.
        let raw = unsafe { lcm_create(url_c.as_ptr()) };
        let raw = NonNull::new(raw).ok_or_else(|| LcmError::Create {
            url: url.to_owned(),
        })?;
        Ok(Self {
            raw,
            url: url.to_owned(),
            reads_log: reads_log(url),
            subs: Vec::new(),
            channels: Vec::with_capacity(MAX_CACHED_CHANNELS),
            encode_buf: Vec::new(),
        })
    }

    /// The URL the instance was created on.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Publish one encoded message (fingerprint first) on `channel`, straight from `data`
    /// (liblcm copies what it sends). No allocation once the channel has been published on,
    /// for the first 32 channels.
    pub fn publish(&mut self, channel: &str, data: &[u8]) -> Result<(), LcmError> {
        let len = c_uint::try_from(data.len()).map_err(|_| LcmError::TooLarge {
            url: self.url.clone(),
            channel: channel.to_owned(),
            bytes: data.len(),
        })?;
        let uncached: CString;
        let channel_c: &CStr = match self.channels.iter().position(|(s, _)| s == channel) {
            Some(i) => &self.channels[i].1,
            None => {
                let c = CString::new(channel).map_err(|source| LcmError::ChannelNul {
                    url: self.url.clone(),
                    channel: channel.to_owned(),
                    source,
                })?;
                if self.channels.len() < MAX_CACHED_CHANNELS {
                    self.channels.push((channel.to_owned(), c));
                    &self.channels[self.channels.len() - 1].1
                } else {
                    uncached = c;
                    &uncached
                }
            }
        };
        // SAFETY: `raw` is a live instance owned by `self`; `channel_c` is a valid C string and
        // `data` is valid for `len` bytes for the call; liblcm keeps neither pointer.
        let rc = unsafe {
            lcm_publish(
                self.raw.as_ptr(),
                channel_c.as_ptr(),
                data.as_ptr().cast(),
                len,
            )
        };
        if rc == 0 {
            Ok(())
        } else {
            Err(LcmError::Publish {
                url: self.url.clone(),
                channel: channel.to_owned(),
                code: rc,
            })
        }
    }

    /// Encode `msg` (into a buffer the instance reuses) and publish it on `channel`.
    pub fn publish_message<M: LcmMessage>(
        &mut self,
        channel: &str,
        msg: &M,
    ) -> Result<(), LcmError> {
        let mut buf = std::mem::take(&mut self.encode_buf);
        buf.clear();
        msg.encode_into(&mut buf);
        let result = self.publish(channel, &buf);
        self.encode_buf = buf;
        result
    }

    /// Wait for one message and dispatch it (blocks until one arrives; never
    /// [`HandleOutcome::TimedOut`]).
    pub fn handle(&mut self) -> Result<HandleOutcome, LcmError> {
        // SAFETY: `raw` is live; `&mut self` makes this the only use of the instance, and
        // handlers cannot reach it, so liblcm's handling is neither concurrent nor recursive.
        let rc = unsafe { lcm_handle(self.raw.as_ptr()) };
        if rc == 0 {
            Ok(HandleOutcome::Handled)
        } else {
            self.handle_failed("lcm_handle", rc)
        }
    }

    /// Wait up to `timeout` (whole milliseconds, rounded down; zero: only what is ready) for
    /// one message and dispatch it.
    pub fn handle_timeout(&mut self, timeout: Duration) -> Result<HandleOutcome, LcmError> {
        let ms = c_int::try_from(timeout.as_millis()).unwrap_or(c_int::MAX);
        // SAFETY: as in `handle`; `ms` is not negative.
        let rc = unsafe { lcm_handle_timeout(self.raw.as_ptr(), ms) };
        match rc {
            rc if rc > 0 => Ok(HandleOutcome::Handled),
            0 => Ok(HandleOutcome::TimedOut),
            rc => self.handle_failed("lcm_handle_timeout", rc),
        }
    }

    /// liblcm reports the end of a `file://` log as an error (−1), as it does a provider
    /// failure; on a log-reading instance it is the end of the log.
    fn handle_failed(
        &self,
        operation: &'static str,
        code: c_int,
    ) -> Result<HandleOutcome, LcmError> {
        if self.reads_log {
            Ok(HandleOutcome::EndOfLog)
        } else {
            Err(LcmError::Handle {
                operation,
                url: self.url.clone(),
                code,
            })
        }
    }

    /// The descriptor that becomes readable when a message is ready for [`handle`](Self::handle)
    /// (for `poll`/`select` alongside other descriptors).
    pub fn fileno(&self) -> Result<BorrowedFd<'_>, LcmError> {
        // SAFETY: `raw` is live; liblcm only returns its provider's descriptor.
        let fd = unsafe { lcm_get_fileno(self.raw.as_ptr()) };
        if fd < 0 {
            return Err(LcmError::Fileno {
                url: self.url.clone(),
                code: fd,
            });
        }
        // SAFETY: the descriptor belongs to the instance and stays open until `lcm_destroy`
        // in `drop`, which the borrow of `self` outlives.
        Ok(unsafe { BorrowedFd::borrow_raw(fd) })
    }
}

impl Drop for Lcm {
    fn drop(&mut self) {
        // SAFETY: the subscriptions and the instance were created by this value and are
        // released once, subscriptions first; after `lcm_destroy` liblcm no longer refers to
        // any handler, so they are freed last.
        unsafe {
            for s in &self.subs {
                lcm_unsubscribe(self.raw.as_ptr(), s.raw.as_ptr());
            }
            lcm_destroy(self.raw.as_ptr());
        }
        for s in self.subs.drain(..) {
            // SAFETY: liblcm holds no reference to the handler any more (above).
            unsafe { s.free_handler() };
        }
    }
}

/// Whether `url` reads a log: the `file` provider in mode `r` (its default; liblcm takes the
/// last of repeated options).
pub(crate) fn reads_log(url: &str) -> bool {
    let Some(rest) = url.strip_prefix("file://") else {
        return false;
    };
    let mode = rest
        .split_once('?')
        .map_or("", |(_, query)| query)
        .split('&')
        .filter_map(|kv| kv.strip_prefix("mode="))
        .next_back();
    matches!(mode, None | Some("r"))
}
