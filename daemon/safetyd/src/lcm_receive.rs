//! The receive thread's LCM instance on liblcm's C API: one subscription to every channel
//! (`.*`) whose handler gets the channel name and the message's raw bytes, with liblcm's queue
//! for it sized by the caller. One subscription means one liblcm queue: a message is kept
//! while that queue has room and dropped by liblcm (uncounted, the newest) only when it is full,
//! and the handler, not liblcm's regex matching, decides what a channel is ([`crate::bus`]).

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::AssertUnwindSafe;
use std::ptr::NonNull;
use std::time::Duration;

use crate::lcm_ffi::{
    lcm_create, lcm_destroy, lcm_handle_timeout, lcm_subscribe,
    lcm_subscription_set_queue_capacity, lcm_unsubscribe, LcmRecvBuf, LcmSubscriptionT, LcmT,
};

/// What the receiver calls per message: the channel (`None` if it is not UTF-8; liblcm's
/// subscription pattern does not match such names, so this is defensive) and the bytes.
pub type Handler = Box<dyn FnMut(Option<&str>, &[u8])>;

/// A receiving LCM instance with its one subscription. Not `Send`: the thread that creates it
/// handles its messages.
pub struct LcmReceiver {
    lcm: NonNull<LcmT>,
    sub: NonNull<LcmSubscriptionT>,
    /// Owned here; liblcm holds a pointer to it as the subscription's user data.
    handler: *mut Handler,
}

/// liblcm → `Handler`. A panic in the handler is caught here: it must not unwind into C.
unsafe extern "C" fn trampoline(
    rbuf: *const LcmRecvBuf,
    channel: *const c_char,
    user: *mut c_void,
) {
    // SAFETY: `user` is the `*mut Handler` registered in `LcmReceiver::new`, alive until the
    // subscription is removed in `drop`; liblcm calls handlers from `lcm_handle*` on the thread
    // that owns the receiver, so no other reference to it exists during the call. `rbuf` and
    // `channel` are valid for the call (liblcm's contract).
    let handler = unsafe { &mut *user.cast::<Handler>() };
    let rbuf = unsafe { &*rbuf };
    let data: &[u8] = if rbuf.data.is_null() || rbuf.data_size == 0 {
        &[]
    } else {
        unsafe { std::slice::from_raw_parts(rbuf.data.cast::<u8>(), rbuf.data_size as usize) }
    };
    let channel = unsafe { CStr::from_ptr(channel) }.to_str().ok();
    let _ = std::panic::catch_unwind(AssertUnwindSafe(|| handler(channel, data)));
}

impl LcmReceiver {
    /// An instance on `url` (`None`: liblcm's default, `LCM_DEFAULT_URL`) subscribed to every
    /// channel, liblcm holding at most `queue_messages` undelivered messages for it.
    pub fn new(url: Option<&str>, queue_messages: usize, handler: Handler) -> Result<Self, String> {
        let url_c = url
            .map(CString::new)
            .transpose()
            .map_err(|_| format!("LCM URL {url:?} contains NUL"))?;
        // SAFETY: a null provider asks liblcm for its default; otherwise a valid C string for
        // the call (liblcm copies what it keeps).
        let lcm = unsafe { lcm_create(url_c.as_ref().map_or(std::ptr::null(), |c| c.as_ptr())) };
        let lcm = NonNull::new(lcm).ok_or_else(|| "lcm_create failed".to_string())?;
        let handler = Box::into_raw(Box::new(handler));
        // SAFETY: `lcm` is live; the pattern is a valid C string; `handler` stays valid until
        // `drop` unsubscribes.
        let sub =
            unsafe { lcm_subscribe(lcm.as_ptr(), c".*".as_ptr(), trampoline, handler.cast()) };
        let Some(sub) = NonNull::new(sub) else {
            // SAFETY: created above, destroyed once; the handler was never registered.
            unsafe {
                lcm_destroy(lcm.as_ptr());
                drop(Box::from_raw(handler));
            }
            return Err("lcm_subscribe failed".into());
        };
        let capacity = c_int::try_from(queue_messages.max(1)).unwrap_or(c_int::MAX);
        // SAFETY: `sub` is a live subscription of `lcm`.
        unsafe { lcm_subscription_set_queue_capacity(sub.as_ptr(), capacity) };
        Ok(Self { lcm, sub, handler })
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
        // SAFETY: the subscription and instance were created in `new` and are released once,
        // subscription first; after that liblcm no longer refers to `handler`.
        unsafe {
            lcm_unsubscribe(self.lcm.as_ptr(), self.sub.as_ptr());
            lcm_destroy(self.lcm.as_ptr());
            drop(Box::from_raw(self.handler));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;
    use std::rc::Rc;

    #[test]
    fn every_channel_reaches_the_handler_with_its_bytes() {
        // memq:// stays in the process; no network involved.
        let seen = Rc::new(RefCell::new(Vec::new()));
        let s = seen.clone();
        let mut r = LcmReceiver::new(
            Some("memq://"),
            8,
            Box::new(move |ch, data| s.borrow_mut().push((ch.map(str::to_owned), data.to_vec()))),
        )
        .unwrap();
        r.publish(c"EGO_STATE", &[1, 2, 3]);
        r.publish(c"SOMETHING_ELSE", &[]);
        let mut handled = 0;
        while r.handle_timeout(Duration::from_millis(10)).unwrap() {
            handled += 1;
        }
        assert_eq!(handled, 2);
        assert_eq!(
            *seen.borrow(),
            vec![
                (Some("EGO_STATE".to_string()), vec![1, 2, 3]),
                (Some("SOMETHING_ELSE".to_string()), vec![]),
            ]
        );
    }

    #[test]
    fn a_panicking_handler_does_not_unwind_into_liblcm() {
        let mut r =
            LcmReceiver::new(Some("memq://"), 8, Box::new(|_, _| panic!("handler bug"))).unwrap();
        r.publish(c"X", &[1]);
        assert!(r.handle_timeout(Duration::from_millis(10)).unwrap());
    }

    #[test]
    fn a_bad_url_is_an_error() {
        assert!(LcmReceiver::new(Some("nosuch://"), 8, Box::new(|_, _| {})).is_err());
        assert!(LcmReceiver::new(Some("memq://\0"), 8, Box::new(|_, _| {})).is_err());
    }
}
