//! LCM I/O on [`gvf_lcm`], on the bus URL the daemon was given ([`bus_url`]). Each thread
//! creates its own instance: the receive thread ([`spawn_receiver`]) one with the input
//! subscriptions ([`receiver`]), the tick thread's publisher ([`LcmSink`]) one publishing from
//! the encode buffer without allocating.
//!
//! Receiving ([`receiver`]): the input channels' subscription hands the raw bytes to our
//! decoder (so nothing is dropped silently by a binding), which passes decoded inputs to the
//! tick through the [`HandOver`] queues, which drop the oldest of a stream when full (counted),
//! so the receiver never blocks on the tick; a second subscription counts unknown channels.
//!
//! liblcm's own receive thread reassembles messages and queues them for this thread. A message
//! that finds its subscriptions' queues full is dropped by liblcm: the newest, not the oldest,
//! and liblcm counts nothing (the bus witness, [`crate::bus`], counts it as
//! undelivered). liblcm's default of 30 messages filled whenever this thread was not scheduled
//! for ~50 ms of a 10× flood, so the input channels have a subscription and a queue of their
//! own, `bus.lcm_queue_messages` (256: 4 s of a 20 Hz two-sensor vehicle, 0.4 s of a 10× flood),
//! and all other channels, counted as unknown unless they are the daemon's own outputs, have
//! another ([`receiver`]).

mod socket_drops;
mod witness;

pub use witness::{udpm_endpoint, Witness};

use std::ffi::OsStr;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use gvf_lcm::{HandleOutcome, Lcm, LcmError, Received};

pub use crate::input::HandOver;
use crate::input::{ChannelClass, InputDecoder};
use crate::output::OutputSink;
use crate::run::Clock;
use crate::run::StopSignal;

/// How long one `lcm_handle_timeout` waits for a message: bounds how long the receive thread
/// takes to notice a stop request when the bus is quiet.
pub const RECEIVE_TIMEOUT: Duration = Duration::from_millis(20);

/// How long the receive thread keeps handing on what liblcm still holds after a stop request.
pub const DRAIN_AT_STOP: Duration = Duration::from_millis(20);

/// Why the bus could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// `LCM_DEFAULT_URL` is not text.
    #[error("LCM_DEFAULT_URL {0:?} is not valid UTF-8")]
    UrlNotUtf8(std::ffi::OsString),
    /// An LCM instance or one of its input subscriptions could not be set up (bad URL, no
    /// multicast route, ...).
    #[error("cannot set up LCM")]
    Lcm(#[source] LcmError),
    /// The receive thread could not be started.
    #[error("cannot start the receive thread")]
    Spawn(#[source] std::io::Error),
    /// The receive thread ended before reporting its set-up.
    #[error("the receive thread ended during set-up")]
    SetUpEnded,
}

/// The daemon's bus URL from `LCM_DEFAULT_URL` (`env_url`, as the program read it) and the
/// configuration's `bus.default_url`: the environment variable wins whenever it is set; an
/// empty value (either) stands for liblcm's own default, [`gvf_lcm::DEFAULT_URL`].
pub fn bus_url(env_url: Option<&OsStr>, config_default_url: &str) -> Result<String, BusError> {
    let url = match env_url {
        Some(v) => v
            .to_str()
            .ok_or_else(|| BusError::UrlNotUtf8(v.to_owned()))?,
        None => config_default_url,
    };
    Ok(if url.is_empty() {
        gvf_lcm::DEFAULT_URL
    } else {
        url
    }
    .to_owned())
}

/// Queue of the other channels' subscription, messages (liblcm's default). It only counts
/// unknown channels.
pub const OTHER_QUEUE_MESSAGES: usize = 30;

/// The receive thread's LCM instance (on `url`) with two disjoint subscriptions,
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
    url: &str,
    decoder: &InputDecoder,
    handover: &HandOver,
    clock: &Arc<dyn Clock>,
    keep_raw: bool,
    lcm_queue_messages: usize,
) -> Result<Lcm, BusError> {
    let mut lcm = Lcm::new(url).map_err(BusError::Lcm)?;
    let (d, q, c) = (decoder.clone(), handover.clone(), clock.clone());
    let inputs = move |r: Received<'_>| {
        let (class, data) = (d.classify_name(r.channel), r.data);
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
            ChannelClass::OwnOutput | ChannelClass::Unknown => {
                d.counters().count_unknown_channel(r.channel)
            }
        }
    };
    let [points, ego] = decoder.input_channels();
    let sub = lcm
        .subscribe(&format!("({points}|{ego})"), inputs)
        .map_err(BusError::Lcm)?;
    lcm.set_queue_capacity(&sub, lcm_queue_messages.max(1))
        .map_err(BusError::Lcm)?;
    let known = [points, ego]
        .into_iter()
        .chain(decoder.output_channels().iter().map(String::as_str))
        .collect::<Vec<_>>()
        .join("|");
    let d = decoder.clone();
    let others = move |r: Received<'_>| {
        if d.classify_name(r.channel) == ChannelClass::Unknown {
            d.counters().count_unknown_channel(r.channel);
        }
    };
    match lcm.subscribe(&format!("(?!(?:{known})$).*"), others) {
        Ok(sub) => lcm
            .set_queue_capacity(&sub, OTHER_QUEUE_MESSAGES)
            .map_err(BusError::Lcm)?,
        Err(e) => {
            tracing::warn!(error = %e, "this liblcm has no look-ahead: unknown channels are not counted")
        }
    }
    Ok(lcm)
}

/// Start the receive thread: it creates its own [`receiver`] on `url` (liblcm's queue holding
/// `lcm_queue_messages`) and runs until `stop`, reading the kernel's drop count of the
/// process's UDP sockets but `witness_inode` once a second. It reports set-up success or
/// failure before returning. With `keep_raw` every decoded input keeps its encoded bytes (the
/// daemon records its run, [`crate::output`]).
#[allow(clippy::too_many_arguments)]
pub fn spawn_receiver(
    url: String,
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
            let made = receiver(
                &url,
                &decoder,
                &handover,
                &clock,
                keep_raw,
                lcm_queue_messages,
            );
            let mut lcm = match made {
                Ok(l) => l,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let _ = ready_tx.send(Ok(()));
            let read_drops = || {
                decoder.counters().kernel_dropped.store(
                    crate::bus::socket_drops::udp_drops_of_this_process(witness_inode),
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
                match lcm.handle_timeout(RECEIVE_TIMEOUT) {
                    Ok(HandleOutcome::Handled | HandleOutcome::TimedOut) => {}
                    // A provider error, or the end of a file:// log: do not spin.
                    Ok(HandleOutcome::EndOfLog) | Err(_) => {
                        std::thread::sleep(Duration::from_millis(20))
                    }
                }
            }
            // What liblcm still holds was received: hand it on for at most DRAIN_AT_STOP (the
            // bus may not be quiet, and decoding takes time), then take the final kernel count.
            let drain_until = std::time::Instant::now() + DRAIN_AT_STOP;
            while std::time::Instant::now() < drain_until
                && matches!(
                    lcm.handle_timeout(Duration::ZERO),
                    Ok(HandleOutcome::Handled)
                )
            {}
            read_drops();
        })
        .map_err(BusError::Spawn)?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(_) => {
            let _ = handle.join();
            Err(BusError::SetUpEnded)
        }
    }
}

/// Publishes on LCM: the tick thread's own instance, publishing each encoded output from the
/// caller's buffer (no allocation once the daemon's four output channels have been seen).
pub struct LcmSink {
    lcm: Lcm,
}

impl LcmSink {
    /// A publishing instance on `url`.
    pub fn new(url: &str) -> Result<Self, BusError> {
        let lcm = Lcm::new(url).map_err(BusError::Lcm)?;
        Ok(Self { lcm })
    }
}

impl OutputSink for LcmSink {
    fn publish(&mut self, _utime_us: i64, channel: &str, data: &[u8]) -> std::io::Result<()> {
        self.lcm
            .publish(channel, data)
            .map_err(std::io::Error::other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::input::{InputCounters, InputMsg};
    use crate::run::MockClock;
    use msg_types::{EgoState, LcmMessage};

    #[test]
    fn the_environment_wins_and_empty_means_liblcms_default() {
        fn env(s: &str) -> Option<&OsStr> {
            Some(OsStr::new(s))
        }
        let cfg = "udpm://239.1.2.3:7667?ttl=0";
        assert_eq!(bus_url(None, cfg).unwrap(), cfg);
        assert_eq!(bus_url(env("memq://"), cfg).unwrap(), "memq://");
        assert_eq!(bus_url(env(""), cfg).unwrap(), gvf_lcm::DEFAULT_URL);
        assert_eq!(bus_url(None, "").unwrap(), gvf_lcm::DEFAULT_URL);
        use std::os::unix::ffi::OsStrExt;
        let e = bus_url(Some(OsStr::from_bytes(b"udpm://\xff")), cfg).unwrap_err();
        assert!(matches!(e, BusError::UrlNotUtf8(_)), "{e}");
    }

    /// memq:// delivers within one instance: the receiver's own instance publishes here.
    #[test]
    fn inputs_are_decoded_and_only_foreign_channels_count_as_unknown() {
        let config = Config::default();
        let counters = Arc::new(InputCounters::default());
        let decoder = InputDecoder::new(&config, counters.clone());
        let handover = HandOver::new(config.sensors.len(), 8, 1 << 20);
        let clock: Arc<dyn Clock> = Arc::new(MockClock::new(5_000_000));
        let mut lcm = receiver("memq://", &decoder, &handover, &clock, true, 4).unwrap();
        let ego = EgoState {
            utime: 42,
            ..Default::default()
        }
        .encode();
        lcm.publish(&config.bus.ego_state_channel, &ego).unwrap();
        lcm.publish(&config.bus.acc_command_channel, &[0; 8])
            .unwrap();
        lcm.publish("SOMEONE_ELSES", &[0; 8]).unwrap();
        lcm.publish(&format!("{}_X", config.bus.ego_state_channel), &ego)
            .unwrap();
        let mut handled = 0;
        while lcm.handle_timeout(Duration::from_millis(20)).unwrap() == HandleOutcome::Handled {
            handled += 1;
        }
        // The daemon's own output matches neither subscription: liblcm does not even queue it.
        assert_eq!(handled, 3);
        let c = counters.snapshot();
        assert_eq!((c.received, c.unknown_channel), (1, 2), "{c:?}");
        let got: Vec<_> = handover.drain().collect();
        assert_eq!(got.len(), 1);
        match &got[0] {
            InputMsg::Ego { ego: e, raw, .. } => {
                assert_eq!(e.utime, 42);
                assert_eq!(raw.as_deref(), Some(&ego[..]), "kept raw");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_bad_url_is_a_set_up_error_naming_it() {
        let e = LcmSink::new("nosuch://").err().unwrap();
        let chain = crate::DaemonError::from(e).report();
        assert!(chain.contains("nosuch://"), "{chain}");
    }
}
