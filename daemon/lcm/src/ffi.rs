//! The part of liblcm's public C API (`lcm/lcm.h`, LCM 1.3) this crate calls: instances,
//! publishing, raw subscriptions with their queue limits, handling and the notification
//! descriptor. Linked against the system `liblcm`.

use std::ffi::{c_char, c_int, c_uint, c_void};

/// liblcm's opaque instance (`lcm_t`).
#[repr(C)]
pub struct LcmT {
    _private: [u8; 0],
}

/// liblcm's opaque subscription (`lcm_subscription_t`).
#[repr(C)]
pub struct LcmSubscriptionT {
    _private: [u8; 0],
}

/// A received message as liblcm hands it to a handler (`lcm_recv_buf_t`).
#[repr(C)]
pub struct LcmRecvBuf {
    /// The encoded message (fingerprint first).
    pub data: *const c_void,
    /// Its length in bytes.
    pub data_size: u32,
    /// liblcm's receive time, µs since the epoch.
    pub recv_utime: i64,
    /// The instance that received it.
    pub lcm: *mut LcmT,
}

/// `lcm_msg_handler_t`.
pub type LcmMsgHandler =
    unsafe extern "C" fn(rbuf: *const LcmRecvBuf, channel: *const c_char, user: *mut c_void);

/// liblcm's largest message (`LCM_MAX_MESSAGE_SIZE`, 256 MiB).
pub const LCM_MAX_MESSAGE_SIZE: u32 = 1 << 28;

#[link(name = "lcm")]
extern "C" {
    pub fn lcm_create(provider: *const c_char) -> *mut LcmT;
    pub fn lcm_destroy(lcm: *mut LcmT);
    pub fn lcm_get_fileno(lcm: *mut LcmT) -> c_int;
    pub fn lcm_publish(
        lcm: *mut LcmT,
        channel: *const c_char,
        data: *const c_void,
        len: c_uint,
    ) -> c_int;
    pub fn lcm_subscribe(
        lcm: *mut LcmT,
        channel: *const c_char,
        handler: LcmMsgHandler,
        user: *mut c_void,
    ) -> *mut LcmSubscriptionT;
    pub fn lcm_unsubscribe(lcm: *mut LcmT, sub: *mut LcmSubscriptionT) -> c_int;
    pub fn lcm_subscription_set_queue_capacity(
        sub: *mut LcmSubscriptionT,
        num_messages: c_int,
    ) -> c_int;
    pub fn lcm_handle(lcm: *mut LcmT) -> c_int;
    pub fn lcm_handle_timeout(lcm: *mut LcmT, timeout_millis: c_int) -> c_int;
}
