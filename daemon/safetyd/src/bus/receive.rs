//! The receive thread: its own LCM instance with the input subscriptions, decoding into the
//! hand-over queues until the stop request.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use gvf_lcm::{HandleOutcome, Lcm, Received};

use super::BusError;
use crate::input::{ChannelClass, HandOver, InputDecoder};
use crate::run::{Clock, StopSignal};

/// How long one `lcm_handle_timeout` waits for a message: bounds how long the receive thread
/// takes to notice a stop request when the bus is quiet.
pub const RECEIVE_TIMEOUT: Duration = Duration::from_millis(20);

/// How long the receive thread keeps handing on what liblcm still holds after a stop request.
pub const DRAIN_AT_STOP: Duration = Duration::from_millis(20);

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
///
/// The input subscription hands the raw bytes to our decoder (so no binding drops anything
/// silently), which passes decoded inputs to the tick through the [`HandOver`] queues; they drop
/// the oldest of a stream when full (counted), so the receiver never blocks on the tick.
///
/// liblcm's own receive thread reassembles messages and queues them for this thread. A message that
/// finds its subscriptions' queues full is dropped by liblcm, the newest rather than the oldest,
/// and liblcm counts nothing (the bus witness, [`super::Witness`], counts it as undelivered). Hence the
/// input channels' queue of their own, `lcm_queue_messages` (256 by default: 4 s of a 20 Hz
/// two-sensor vehicle, 0.4 s of a 10× flood) instead of liblcm's default of 30.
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
