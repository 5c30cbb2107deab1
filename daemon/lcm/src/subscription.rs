//! Subscriptions of an [`Lcm`]: raw handlers that get each message's channel, bytes and
//! liblcm's receive time, typed ones that decode into a `msg_types` message first (failures
//! reported to the handler), liblcm's per-subscription queue limit, and unsubscribing.

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU64, Ordering};

use msg_types::{DecodeError, LcmMessage};

use crate::error::LcmError;
use crate::ffi::{
    lcm_subscribe, lcm_subscription_set_queue_capacity, lcm_unsubscribe, LcmRecvBuf,
    LcmSubscriptionT, LCM_MAX_MESSAGE_SIZE,
};
use crate::Lcm;

/// One message as a handler sees it, valid for the call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received<'a> {
    /// The channel; `None` if it is not UTF-8 (liblcm's patterns do not match such names, so
    /// this is defensive).
    pub channel: Option<&'a str>,
    /// The encoded message (fingerprint first). Empty if liblcm's buffer claimed more than
    /// LCM's largest message (256 MiB), which is not trusted.
    pub data: &'a [u8],
    /// liblcm's receive time, µs since the epoch (for a `file://` log: the wall-clock time of
    /// its playback, not the logged time).
    pub recv_utime_us: i64,
}

/// A subscription of one [`Lcm`] instance, for [`Lcm::set_queue_capacity`] and
/// [`Lcm::unsubscribe`]. Subscriptions last as long as their instance unless removed.
#[derive(Debug, PartialEq, Eq, Hash)]
pub struct Subscription {
    id: u64,
}

/// Subscription ids, unique in the process (so one instance's id never names another's).
static NEXT_ID: AtomicU64 = AtomicU64::new(1);

type Handler = Box<dyn FnMut(Received<'_>) + Send>;

/// A subscription as its instance keeps it.
pub(crate) struct SubEntry {
    id: u64,
    pattern: String,
    pub(crate) raw: NonNull<LcmSubscriptionT>,
    /// Owned here; liblcm holds it as the subscription's user data.
    handler: *mut Handler,
}

impl SubEntry {
    /// Free the handler.
    ///
    /// # Safety
    /// liblcm must no longer refer to it (the subscription removed or the instance destroyed),
    /// and it is freed once.
    pub(crate) unsafe fn free_handler(self) {
        // SAFETY: made by `Box::into_raw` in `subscribe`; the caller guarantees liblcm is done
        // with it and that this is the only release.
        drop(unsafe { Box::from_raw(self.handler) });
    }
}

/// liblcm → [`Handler`]. A panic in a handler cannot unwind through this `extern "C"`
/// function: Rust aborts the process there (a handler bug is not hidden).
unsafe extern "C" fn trampoline(
    rbuf: *const LcmRecvBuf,
    channel: *const c_char,
    user: *mut c_void,
) {
    // SAFETY: `user` is the `*mut Handler` registered in `Lcm::subscribe`, alive until the
    // subscription is removed; liblcm calls handlers from `lcm_handle*` on the thread that
    // holds `&mut Lcm`, so no other reference to it exists during the call.
    let handler = unsafe { &mut *user.cast::<Handler>() };
    // SAFETY: `rbuf` is valid for the call (liblcm's contract).
    let rbuf = unsafe { &*rbuf };
    let data: &[u8] =
        if rbuf.data.is_null() || rbuf.data_size == 0 || rbuf.data_size > LCM_MAX_MESSAGE_SIZE {
            &[]
        } else {
            // SAFETY: liblcm's buffer holds `data_size` bytes for the call.
            unsafe { std::slice::from_raw_parts(rbuf.data.cast::<u8>(), rbuf.data_size as usize) }
        };
    // SAFETY: `channel` is a NUL-terminated string valid for the call (liblcm's contract).
    let channel = unsafe { CStr::from_ptr(channel) }.to_str().ok();
    handler(Received {
        channel,
        data,
        recv_utime_us: rbuf.recv_utime,
    });
}

impl Lcm {
    /// Call `handler` for every message on a channel matching `pattern` (a regular expression
    /// liblcm anchors at both ends: `EGO_STATE` matches only that channel, `SENSOR_.*` all
    /// that start so). liblcm queues at most 30 undelivered messages for it by default
    /// ([`set_queue_capacity`](Self::set_queue_capacity)).
    pub fn subscribe<F>(&mut self, pattern: &str, handler: F) -> Result<Subscription, LcmError>
    where
        F: FnMut(Received<'_>) + Send + 'static,
    {
        let pattern_c = CString::new(pattern).map_err(|source| LcmError::ChannelNul {
            url: self.url.clone(),
            channel: pattern.to_owned(),
            source,
        })?;
        let handler: *mut Handler = Box::into_raw(Box::new(Box::new(handler)));
        // SAFETY: `raw` is live; the pattern is a valid C string for the call (liblcm copies
        // it); `handler` stays valid until the subscription is removed (`unsubscribe`, drop).
        let sub = unsafe {
            lcm_subscribe(
                self.raw.as_ptr(),
                pattern_c.as_ptr(),
                trampoline,
                handler.cast(),
            )
        };
        let Some(raw) = NonNull::new(sub) else {
            // SAFETY: never registered with liblcm, so this is its only owner.
            drop(unsafe { Box::from_raw(handler) });
            return Err(LcmError::Subscribe {
                url: self.url.clone(),
                pattern: pattern.to_owned(),
            });
        };
        let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
        self.subs.push(SubEntry {
            id,
            pattern: pattern.to_owned(),
            raw,
            handler,
        });
        Ok(Subscription { id })
    }

    /// Like [`subscribe`](Self::subscribe), decoding each message as `M` first (into one
    /// message reused from call to call): `handler` gets the decoded message, or why the bytes
    /// did not decode as `M`.
    pub fn subscribe_message<M, F>(
        &mut self,
        pattern: &str,
        mut handler: F,
    ) -> Result<Subscription, LcmError>
    where
        M: LcmMessage + Send + 'static,
        F: FnMut(Received<'_>, Result<&M, DecodeError>) + Send + 'static,
    {
        let mut msg = M::default();
        self.subscribe(pattern, move |r: Received<'_>| {
            let decoded = msg.decode_into(r.data).map(|()| &msg);
            handler(r, decoded)
        })
    }

    /// Let liblcm hold at most `messages` undelivered messages for `sub` (0: no limit). liblcm's
    /// limit is a counter per subscription: a message that arrives is kept if any matching
    /// subscription is under its limit, and the newest is dropped, uncounted, otherwise; so a
    /// limit bounds a backlog only when no other subscription matches the same channels.
    pub fn set_queue_capacity(
        &mut self,
        sub: &Subscription,
        messages: usize,
    ) -> Result<(), LcmError> {
        let entry = self.entry(sub)?;
        let capacity = c_int::try_from(messages).unwrap_or(c_int::MAX);
        // SAFETY: `entry.raw` is a live subscription of this instance.
        let rc = unsafe { lcm_subscription_set_queue_capacity(entry.raw.as_ptr(), capacity) };
        if rc == 0 {
            Ok(())
        } else {
            Err(LcmError::QueueCapacity {
                url: self.url.clone(),
                pattern: entry.pattern.clone(),
                messages,
                code: rc,
            })
        }
    }

    /// Remove `sub`: its handler is not called again and is dropped.
    pub fn unsubscribe(&mut self, sub: Subscription) -> Result<(), LcmError> {
        let i = self.index_of(&sub)?;
        let entry = self.subs.swap_remove(i);
        // SAFETY: `raw` and `entry.raw` are live; `&mut self` means no handler is running.
        let rc = unsafe { lcm_unsubscribe(self.raw.as_ptr(), entry.raw.as_ptr()) };
        if rc != 0 {
            let err = LcmError::Unsubscribe {
                url: self.url.clone(),
                pattern: entry.pattern.clone(),
                code: rc,
            };
            // liblcm may still call the handler: keep it (freed with the instance).
            self.subs.push(entry);
            return Err(err);
        }
        // SAFETY: liblcm removed the subscription, so it no longer refers to the handler.
        unsafe { entry.free_handler() };
        Ok(())
    }

    fn index_of(&self, sub: &Subscription) -> Result<usize, LcmError> {
        self.subs
            .iter()
            .position(|s| s.id == sub.id)
            .ok_or_else(|| LcmError::NotSubscribed {
                url: self.url.clone(),
            })
    }

    fn entry(&self, sub: &Subscription) -> Result<&SubEntry, LcmError> {
        self.index_of(sub).map(|i| &self.subs[i])
    }
}
