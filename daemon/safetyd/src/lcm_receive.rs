//! The receive thread's LCM instance on liblcm's C API: subscriptions by channel pattern, each
//! with its own handler (getting the channel name and the message's raw bytes) and its own
//! liblcm queue limit. liblcm's limits are counters: a message arriving increments the counter
//! of every matching subscription that is not over its limit, and is dropped (the newest,
//! uncounted by liblcm; the bus witness, [`crate::lcm_witness`], counts it) if none was; a
//! dispatch calls and decrements every matching subscription whose counter is above 0. So a
//! limit bounds a subscription's backlog only when no other subscription matches the same
//! channels: [`crate::bus::receiver`] makes its two subscriptions disjoint.

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::ptr::NonNull;
use std::time::Duration;

use crate::lcm_ffi::{
    lcm_create, lcm_destroy, lcm_handle_timeout, lcm_subscribe,
    lcm_subscription_set_queue_capacity, lcm_unsubscribe, LcmRecvBuf, LcmSubscriptionT, LcmT,
};

/// What a subscription calls per message: the channel (`None` if it is not UTF-8; liblcm's
/// patterns do not match such names, so this is defensive) and the bytes.
pub type Handler = Box<dyn FnMut(Option<&str>, &[u8])>;

/// liblcm's largest message (`LCM_MAX_MESSAGE_SIZE`, 256 MiB). A receive buffer claiming more
/// is not trusted: the handler gets an empty payload (a decoder counts it truncated).
const MAX_MESSAGE_BYTES: u32 = 1 << 28;

/// A receiving LCM instance with its subscriptions. Not `Send`: the thread that creates it
/// handles its messages.
pub struct LcmReceiver {
    lcm: NonNull<LcmT>,
    /// Each subscription and its handler, owned here; liblcm holds the handler pointer as the
    /// subscription's user data.
    subs: Vec<(NonNull<LcmSubscriptionT>, *mut Handler)>,
}

/// liblcm → `Handler`. A panic in a handler cannot unwind through this `extern "C"` function:
/// Rust aborts the process there (a handler bug is not hidden; systemd restarts the daemon).
unsafe extern "C" fn trampoline(
    rbuf: *const LcmRecvBuf,
    channel: *const c_char,
    user: *mut c_void,
) {
    // SAFETY: `user` is a `*mut Handler` registered in `LcmReceiver::subscribe`, alive until
    // its subscription is removed in `drop`; liblcm calls handlers from `lcm_handle*` on the
    // thread that owns the receiver, so no other reference to it exists during the call. `rbuf`
    // and `channel` are valid for the call (liblcm's contract).
    let handler = unsafe { &mut *user.cast::<Handler>() };
    let rbuf = unsafe { &*rbuf };
    let data: &[u8] =
        if rbuf.data.is_null() || rbuf.data_size == 0 || rbuf.data_size > MAX_MESSAGE_BYTES {
            &[]
        } else {
            unsafe { std::slice::from_raw_parts(rbuf.data.cast::<u8>(), rbuf.data_size as usize) }
        };
    let channel = unsafe { CStr::from_ptr(channel) }.to_str().ok();
    handler(channel, data);
}

impl LcmReceiver {
    /// An instance on `url` (`None`: liblcm's default, `LCM_DEFAULT_URL`), with no
    /// subscription yet.
    pub fn new(url: Option<&str>) -> Result<Self, String> {
        let url_c = url
            .map(CString::new)
            .transpose()
            .map_err(|_| format!("LCM URL {url:?} contains NUL"))?;
        // SAFETY: a null provider asks liblcm for its default; otherwise a valid C string for
        // the call (liblcm copies what it keeps).
        let lcm = unsafe { lcm_create(url_c.as_ref().map_or(std::ptr::null(), |c| c.as_ptr())) };
        let lcm = NonNull::new(lcm).ok_or_else(|| "lcm_create failed".to_string())?;
        Ok(Self {
            lcm,
            subs: Vec::new(),
        })
    }

    /// Subscribe `handler` to the channels matching `pattern` (a regular expression liblcm
    /// anchors at both ends), liblcm holding at most `queue_messages` undelivered messages for
    /// it.
    pub fn subscribe(
        &mut self,
        pattern: &str,
        queue_messages: usize,
        handler: Handler,
    ) -> Result<(), String> {
        let pattern_c =
            CString::new(pattern).map_err(|_| format!("pattern {pattern:?} contains NUL"))?;
        let handler = Box::into_raw(Box::new(handler));
        // SAFETY: `lcm` is live; the pattern is a valid C string for the call; `handler` stays
        // valid until `drop` unsubscribes.
        let sub = unsafe {
            lcm_subscribe(
                self.lcm.as_ptr(),
                pattern_c.as_ptr(),
                trampoline,
                handler.cast(),
            )
        };
        let Some(sub) = NonNull::new(sub) else {
            // SAFETY: never registered with liblcm, so this is the only owner.
            drop(unsafe { Box::from_raw(handler) });
            return Err(format!("lcm_subscribe({pattern:?}) failed"));
        };
        self.subs.push((sub, handler));
        let capacity = c_int::try_from(queue_messages.max(1)).unwrap_or(c_int::MAX);
        // SAFETY: `sub` is a live subscription of `lcm`.
        unsafe { lcm_subscription_set_queue_capacity(sub.as_ptr(), capacity) };
        Ok(())
    }

    /// Wait up to `timeout` for one message and dispatch it: `Ok(true)` if one was handled,
    /// `Ok(false)` on timeout, `Err` on a provider error (or the end of a `file://` log).
    pub fn handle_timeout(&mut self, timeout: Duration) -> Result<bool, String> {
        let ms = c_int::try_from(timeout.as_millis()).unwrap_or(c_int::MAX);
        // SAFETY: `lcm` is live and used only through `&mut self`.
        match unsafe { lcm_handle_timeout(self.lcm.as_ptr(), ms) } {
            rc if rc > 0 => Ok(true),
            0 => Ok(false),
            rc => Err(format!("lcm_handle_timeout failed ({rc})")),
        }
    }

    #[cfg(test)]
    fn publish(&mut self, channel: &CStr, data: &[u8]) {
        // SAFETY: live instance; pointers valid for the call.
        let rc = unsafe {
            crate::lcm_ffi::lcm_publish(
                self.lcm.as_ptr(),
                channel.as_ptr(),
                data.as_ptr().cast(),
                data.len() as std::ffi::c_uint,
            )
        };
        assert_eq!(rc, 0);
    }
}

impl Drop for LcmReceiver {
    fn drop(&mut self) {
        // SAFETY: the subscriptions and the instance were created by this receiver and are
        // released once, subscriptions first; after `lcm_destroy` liblcm no longer refers to
        // any handler, so they are freed last.
        unsafe {
            for (sub, _) in &self.subs {
                lcm_unsubscribe(self.lcm.as_ptr(), sub.as_ptr());
            }
            lcm_destroy(self.lcm.as_ptr());
            for (_, handler) in self.subs.drain(..) {
                drop(Box::from_raw(handler));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;
    use std::rc::Rc;

    type Seen = Rc<RefCell<Vec<(&'static str, Option<String>, Vec<u8>)>>>;

    fn recorder(seen: &Seen, name: &'static str) -> Handler {
        let s = seen.clone();
        Box::new(move |ch, data| {
            s.borrow_mut()
                .push((name, ch.map(str::to_owned), data.to_vec()))
        })
    }

    #[test]
    fn each_subscription_gets_the_channels_it_matches() {
        // memq:// stays in the process; no network involved.
        let seen: Seen = Rc::default();
        let mut r = LcmReceiver::new(Some("memq://")).unwrap();
        r.subscribe("(SENSOR_POINTS|EGO_STATE)", 8, recorder(&seen, "inputs"))
            .unwrap();
        r.subscribe(".*", 8, recorder(&seen, "all")).unwrap();
        r.publish(c"EGO_STATE", &[1, 2, 3]);
        r.publish(c"SENSOR_POINTS_X", &[]);
        let mut handled = 0;
        while r.handle_timeout(Duration::from_millis(10)).unwrap() {
            handled += 1;
        }
        assert_eq!(handled, 2);
        let some = |s: &str| Some(s.to_string());
        assert_eq!(
            *seen.borrow(),
            vec![
                ("inputs", some("EGO_STATE"), vec![1, 2, 3]),
                ("all", some("EGO_STATE"), vec![1, 2, 3]),
                // Anchored: a longer name is not an input channel.
                ("all", some("SENSOR_POINTS_X"), vec![]),
            ]
        );
    }

    #[test]
    fn bad_urls_and_patterns_are_errors() {
        assert!(LcmReceiver::new(Some("nosuch://")).is_err());
        assert!(LcmReceiver::new(Some("memq://\0")).is_err());
        let mut r = LcmReceiver::new(Some("memq://")).unwrap();
        assert!(r.subscribe("A\0B", 8, Box::new(|_, _| {})).is_err());
        assert!(r.subscribe("(unclosed", 8, Box::new(|_, _| {})).is_err());
    }
}
