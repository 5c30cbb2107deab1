//! [`LcmError`]: what can go wrong in the binding, each variant naming the liblcm operation and
//! the instance's URL (and the channel or pattern where there is one).

use std::ffi::NulError;

/// A failed liblcm operation.
#[derive(Debug, thiserror::Error)]
pub enum LcmError {
    /// An empty URL: liblcm would fall back to `LCM_DEFAULT_URL` from the environment, and the
    /// URL is always explicit here.
    #[error("empty LCM URL (give one explicitly, e.g. udpm://239.255.76.67:7667?ttl=0)")]
    EmptyUrl,
    /// The URL cannot be a C string.
    #[error("LCM URL {url:?} contains a NUL byte")]
    UrlNul {
        /// The URL.
        url: String,
        /// Where the NUL is.
        #[source]
        source: NulError,
    },
    /// `lcm_create` returned no instance: unknown provider, bad option, no multicast route,
    /// unreadable log (liblcm prints the reason on stderr).
    #[error("lcm_create({url:?}) failed (liblcm printed the reason on stderr)")]
    Create {
        /// The URL.
        url: String,
    },
    /// A channel name or subscription pattern cannot be a C string.
    #[error("LCM channel {channel:?} on {url:?} contains a NUL byte")]
    ChannelNul {
        /// The instance's URL.
        url: String,
        /// The channel or pattern.
        channel: String,
        /// Where the NUL is.
        #[source]
        source: NulError,
    },
    /// A message longer than `lcm_publish` can take.
    #[error("lcm_publish on {channel:?} ({url:?}): {bytes} bytes is too large for LCM")]
    TooLarge {
        /// The instance's URL.
        url: String,
        /// The channel.
        channel: String,
        /// The message length.
        bytes: usize,
    },
    /// `lcm_publish` failed.
    #[error("lcm_publish on {channel:?} ({url:?}) failed ({code})")]
    Publish {
        /// The instance's URL.
        url: String,
        /// The channel.
        channel: String,
        /// liblcm's return code.
        code: i32,
    },
    /// `lcm_subscribe` failed (typically a pattern liblcm's regular expressions refuse).
    #[error("lcm_subscribe({pattern:?}) on {url:?} failed")]
    Subscribe {
        /// The instance's URL.
        url: String,
        /// The pattern.
        pattern: String,
    },
    /// `lcm_subscription_set_queue_capacity` failed.
    #[error(
        "lcm_subscription_set_queue_capacity({pattern:?}, {messages}) on {url:?} failed ({code})"
    )]
    QueueCapacity {
        /// The instance's URL.
        url: String,
        /// The subscription's pattern.
        pattern: String,
        /// The capacity asked for.
        messages: usize,
        /// liblcm's return code.
        code: i32,
    },
    /// `lcm_unsubscribe` failed.
    #[error("lcm_unsubscribe({pattern:?}) on {url:?} failed ({code})")]
    Unsubscribe {
        /// The instance's URL.
        url: String,
        /// The subscription's pattern.
        pattern: String,
        /// liblcm's return code.
        code: i32,
    },
    /// A [`crate::Subscription`] of another instance, or one already removed.
    #[error("no such subscription on {url:?}")]
    NotSubscribed {
        /// The instance's URL.
        url: String,
    },
    /// `lcm_handle` or `lcm_handle_timeout` reported an error.
    #[error("{operation} on {url:?} failed ({code})")]
    Handle {
        /// `lcm_handle` or `lcm_handle_timeout`.
        operation: &'static str,
        /// The instance's URL.
        url: String,
        /// liblcm's return code.
        code: i32,
    },
    /// `lcm_get_fileno` gave no descriptor.
    #[error("lcm_get_fileno on {url:?} failed ({code})")]
    Fileno {
        /// The instance's URL.
        url: String,
        /// liblcm's return code.
        code: i32,
    },
}
