//! LCM I/O. Each thread creates its own instance on liblcm's C API: the receive thread
//! ([`spawn_receiver`]) an [`LcmReceiver`], the tick thread's publisher ([`LcmSink`]) an
//! [`LcmPublisher`] (publishing from the encode buffer without allocating).
//!
//! Receiving ([`receiver`]): the input channels' subscription hands the raw bytes to our
//! decoder (so nothing is dropped silently by a binding), which passes decoded inputs to the
//! tick through the [`HandOver`] queues, which drop the oldest of a stream when full (counted),
//! so the receiver never blocks on the tick; a second subscription counts unknown channels.
//!
//! liblcm's own receive thread reassembles messages and queues them for this thread. A message
//! that finds its subscriptions' queues full is dropped by liblcm: the newest, not the oldest,
//! and liblcm counts nothing (the bus witness, [`crate::lcm_witness`], counts it as
//! undelivered). liblcm's default of 30 messages filled whenever this thread was not scheduled
//! for ~50 ms of a 10× flood, so the input channels have a subscription and a queue of their
//! own, `bus.lcm_queue_messages` (256: 4 s of a 20 Hz two-sensor vehicle, 0.4 s of a 10× flood),
//! and all other channels, counted as unknown unless they are the daemon's own outputs, have
//! another ([`receiver`]).

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crate::clock::Clock;
pub use crate::handover::HandOver;
use crate::input::{ChannelClass, InputDecoder};
use crate::lcm_publish::LcmPublisher;
pub use crate::lcm_receive::LcmReceiver;
use crate::sink::OutputSink;
use crate::stop::StopSignal;

/// How long one `lcm_handle_timeout` waits for a message: bounds how long the receive thread
/// takes to notice a stop request when the bus is quiet.
pub const RECEIVE_TIMEOUT: Duration = Duration::from_millis(20);

/// How long the receive thread keeps handing on what liblcm still holds after a stop request.
pub const DRAIN_AT_STOP: Duration = Duration::from_millis(20);

/// Why the bus could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// `lcm_create` failed (bad URL, no multicast route, ...).
    #[error("cannot create the LCM instance for {url:?}: {reason}")]
    Create {
        /// LCM_DEFAULT_URL.
        url: String,
        /// Why.
        reason: String,
    },
    /// A thread could not be started.
    #[error("cannot start the receive thread: {0}")]
    Thread(String),
}

/// The URL liblcm will use (`LCM_DEFAULT_URL`; empty: liblcm's default, `udpm://`).
pub fn current_url() -> String {
    std::env::var("LCM_DEFAULT_URL").unwrap_or_default()
}

/// Queue of the other channels' subscription, messages (liblcm's default). It only counts
/// unknown channels.
pub const OTHER_QUEUE_MESSAGES: usize = 30;

/// The receive thread's LCM instance (on `LCM_DEFAULT_URL`) with two disjoint subscriptions,
/// so that every message matches exactly one:
/// - the input channels (`(POINTS|EGO)`; configured names contain no regex characters), with
///   `lcm_queue_messages` places: decoded into `handover`, which drops the oldest of a stream
///   when full (counted);
/// - every other channel (`(?!(?:POINTS|EGO|outputs…)$).*`), with [`OTHER_QUEUE_MESSAGES`]:
///   counts those that are not the daemon's own outputs as unknown.
///
/// Disjoint matters: liblcm's queue limits are counters per subscription, and a dispatch
/// decrements every matching subscription whose counter is above 0, whichever accepted the
/// message. A catch-all that also matched the inputs let input messages be kept on its count,
/// so under overload the backlog of raw inputs had no bound. So the daemon's own outputs
/// (heard over multicast loopback) and other traffic never take the inputs' places, and
/// liblcm holds at most `lcm_queue_messages` + 1 inputs and 31 others. While the receive
/// thread is not scheduled, unknown-channel messages beyond those 31 are not counted.
///
/// The second pattern needs a look-ahead, which liblcm's GRegex (PCRE) has; a liblcm built on
/// POSIX regular expressions refuses it, and the daemon then runs without counting unknown
/// channels (logged).
pub fn receiver(
    decoder: &InputDecoder,
    handover: &HandOver,
    clock: &Arc<dyn Clock>,
    keep_raw: bool,
    lcm_queue_messages: usize,
) -> Result<LcmReceiver, BusError> {
    let create = |reason: String| BusError::Create {
        url: current_url(),
        reason,
    };
    let mut lcm = LcmReceiver::new(None).map_err(create)?;
    let (d, q, c) = (decoder.clone(), handover.clone(), clock.clone());
    let inputs = move |channel: Option<&str>, data: &[u8]| {
        let class = d.classify_name(channel);
        match class {
            ChannelClass::SensorPoints | ChannelClass::EgoState => {
                if let Some(mut msg) = d.decode_input(class, data, c.now_us()) {
                    if keep_raw {
                        msg.set_raw(data.to_vec());
                    }
                    for _ in 0..q.push(msg) {
                        d.counters().count_dropped();
                    }
                }
            }
            // Not an input after all (PCRE's `$` also matches before a trailing newline).
            ChannelClass::OwnOutput | ChannelClass::Unknown => d.counters().count_unknown_channel(),
        }
    };
    let [points, ego] = decoder.input_channels();
    lcm.subscribe(
        &format!("({points}|{ego})"),
        lcm_queue_messages,
        Box::new(inputs),
    )
    .map_err(create)?;
    let known = [points, ego]
        .into_iter()
        .chain(decoder.output_channels().iter().map(String::as_str))
        .collect::<Vec<_>>()
        .join("|");
    let d = decoder.clone();
    let others = move |channel: Option<&str>, _: &[u8]| {
        if d.classify_name(channel) == ChannelClass::Unknown {
            d.counters().count_unknown_channel();
        }
    };
    if let Err(e) = lcm.subscribe(
        &format!("(?!(?:{known})$).*"),
        OTHER_QUEUE_MESSAGES,
        Box::new(others),
    ) {
        tracing::warn!(error = %e, "this liblcm has no look-ahead: unknown channels are not counted");
    }
    Ok(lcm)
}

/// Start the receive thread: it creates its own [`receiver`] (liblcm's queue holding
/// `lcm_queue_messages`) and runs until `stop`, reading the kernel's drop count of the
/// process's UDP sockets but `witness_inode` once a second. It reports set-up success or
/// failure before returning. With `keep_raw` every decoded input keeps its encoded bytes (the
/// daemon records its run, [`crate::record`]).
pub fn spawn_receiver(
    decoder: InputDecoder,
    handover: HandOver,
    clock: Arc<dyn Clock>,
    stop: Arc<StopSignal>,
    keep_raw: bool,
    lcm_queue_messages: usize,
    witness_inode: Option<u64>,
) -> Result<JoinHandle<()>, BusError> {
    let (ready_tx, ready_rx) = crossbeam_channel::bounded::<Result<(), BusError>>(1);
    let handle = std::thread::Builder::new()
        .name("gvf-recv".into())
        .spawn(move || {
            let mut lcm = match receiver(&decoder, &handover, &clock, keep_raw, lcm_queue_messages)
            {
                Ok(l) => l,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let _ = ready_tx.send(Ok(()));
            let read_drops = || {
                decoder.counters().kernel_dropped.store(
                    crate::socket_drops::udp_drops_of_this_process(witness_inode),
                    Ordering::Relaxed,
                );
            };
            let mut next_drops_us = clock.now_us();
            while !stop.is_requested() {
                let now_us = clock.now_us();
                if now_us >= next_drops_us {
                    next_drops_us = now_us + 1_000_000;
                    read_drops();
                }
                if lcm.handle_timeout(RECEIVE_TIMEOUT).is_err() {
                    // A provider error (or the end of a file:// log): do not spin.
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
            // What liblcm still holds was received: hand it on for at most DRAIN_AT_STOP (the
            // bus may not be quiet, and decoding takes time), then take the final kernel count.
            let drain_until = std::time::Instant::now() + DRAIN_AT_STOP;
            while std::time::Instant::now() < drain_until
                && matches!(lcm.handle_timeout(Duration::ZERO), Ok(true))
            {}
            read_drops();
        })
        .map_err(|e| BusError::Thread(e.to_string()))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(_) => {
            let _ = handle.join();
            Err(BusError::Thread(
                "receive thread ended during set-up".into(),
            ))
        }
    }
}

/// Publishes on LCM (an instance owned by the publishing thread).
pub struct LcmSink {
    lcm: LcmPublisher,
}

impl LcmSink {
    /// Create a publishing instance on `LCM_DEFAULT_URL` (call on the publishing thread).
    pub fn new() -> Result<Self, BusError> {
        let lcm = LcmPublisher::new().map_err(|reason| BusError::Create {
            url: current_url(),
            reason,
        })?;
        Ok(Self { lcm })
    }
}

impl OutputSink for LcmSink {
    fn publish(&mut self, _utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        self.lcm.publish(channel, data)
    }
}
