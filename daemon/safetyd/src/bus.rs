//! LCM I/O. Each thread creates its own instance: the receive thread ([`spawn_receiver`]) an
//! `lcm::Lcm` of the `lcm` crate, the tick thread's publisher ([`LcmSink`]) an
//! [`LcmPublisher`] on liblcm's C API (publishing from the encode buffer without allocating).
//!
//! Receiving: every input channel is subscribed with [`RawBytes`], whose `decode_with_hash`
//! takes the raw bytes (so nothing is dropped silently by the crate); decoding is ours. A last
//! catch-all subscription (`.*`, [`AnyMsg`], which copies nothing) sees every message; LCM
//! dispatches to subscriptions in subscription order, so when no input or own-output handler
//! ran before it, the message was on an unknown channel and is counted. Decoded inputs go to the
//! tick through the [`HandOver`] queues, which drop the oldest of a stream when full (counted),
//! so the receiver never blocks on the tick.

use std::cell::Cell;
use std::io::{Read, Write};
use std::rc::Rc;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crate::clock::Clock;
pub use crate::handover::HandOver;
use crate::input::{ChannelClass, InputDecoder};
use crate::lcm_publish::LcmPublisher;
use crate::sink::OutputSink;
use crate::stop::StopSignal;

/// How long one `lcm_handle_timeout` waits for a message: bounds how long the receive thread
/// takes to notice a stop request when the bus is quiet.
pub const RECEIVE_TIMEOUT: Duration = Duration::from_millis(20);

/// A message's raw bytes (fingerprint + body).
#[derive(Debug, Clone, Default)]
pub struct RawBytes(pub Vec<u8>);

impl lcm::Message for RawBytes {
    fn encode_with_hash(&self) -> std::io::Result<Vec<u8>> {
        Ok(self.0.clone())
    }
    fn decode_with_hash(buffer: &mut dyn Read) -> std::io::Result<Self> {
        let mut v = Vec::new();
        buffer.read_to_end(&mut v)?;
        Ok(RawBytes(v))
    }
    fn encode(&self, buffer: &mut dyn Write) -> std::io::Result<()> {
        buffer.write_all(&self.0)
    }
    fn decode(buffer: &mut dyn Read) -> std::io::Result<Self> {
        Self::decode_with_hash(buffer)
    }
    fn size(&self) -> usize {
        self.0.len()
    }
}

/// Any message, contents ignored (for the catch-all subscription; copies nothing).
#[derive(Debug, Clone, Copy, Default)]
pub struct AnyMsg;

impl lcm::Message for AnyMsg {
    fn decode_with_hash(_buffer: &mut dyn Read) -> std::io::Result<Self> {
        Ok(AnyMsg)
    }
    fn encode(&self, _buffer: &mut dyn Write) -> std::io::Result<()> {
        Ok(())
    }
    fn decode(_buffer: &mut dyn Read) -> std::io::Result<Self> {
        Ok(AnyMsg)
    }
    fn size(&self) -> usize {
        0
    }
}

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

/// The URL the `lcm` crate will use (it reads `LCM_DEFAULT_URL`).
pub fn current_url() -> String {
    std::env::var("LCM_DEFAULT_URL").unwrap_or_default()
}

fn new_lcm() -> Result<lcm::Lcm, BusError> {
    lcm::Lcm::new().map_err(|e| BusError::Create {
        url: current_url(),
        reason: e.to_string(),
    })
}

/// Start the receive thread: it creates its own `Lcm`, subscribes, and runs until `stop`.
/// It reports set-up success or failure before returning. With `keep_raw` every decoded input
/// keeps its encoded bytes (the daemon records its run, [`crate::record`]).
pub fn spawn_receiver(
    decoder: InputDecoder,
    handover: HandOver,
    clock: Arc<dyn Clock>,
    stop: Arc<StopSignal>,
    keep_raw: bool,
) -> Result<JoinHandle<()>, BusError> {
    let (ready_tx, ready_rx) = crossbeam_channel::bounded::<Result<(), BusError>>(1);
    let handle = std::thread::Builder::new()
        .name("gvf-recv".into())
        .spawn(move || {
            let mut lcm = match new_lcm() {
                Ok(l) => l,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let handled = Rc::new(Cell::new(false));
            let [points, ego] = decoder.input_channels();
            let inputs = [
                (points.to_string(), ChannelClass::SensorPoints),
                (ego.to_string(), ChannelClass::EgoState),
            ];
            for (channel, class) in inputs {
                let (d, h, q, c) = (
                    decoder.clone(),
                    handled.clone(),
                    handover.clone(),
                    clock.clone(),
                );
                // LCM's own per-subscription queue keeps its default (30 messages): the
                // catch-all below has the same, so both see the same messages.
                lcm.subscribe(&channel, move |raw: RawBytes| {
                    h.set(true);
                    if let Some(mut msg) = d.decode_input(class, &raw.0, c.now_us()) {
                        if keep_raw {
                            msg.set_raw(raw.0);
                        }
                        for _ in 0..q.push(msg) {
                            d.counters().count_dropped();
                        }
                    }
                });
            }
            for channel in decoder.output_channels().clone() {
                let h = handled.clone();
                lcm.subscribe(&channel, move |_: AnyMsg| h.set(true));
            }
            let (d, h) = (decoder.clone(), handled.clone());
            lcm.subscribe(".*", move |_: AnyMsg| {
                if !h.replace(false) {
                    d.counters().count_unknown_channel();
                }
            });
            let _ = ready_tx.send(Ok(()));
            let mut next_drops_us = clock.now_us();
            while !stop.is_requested() {
                let now_us = clock.now_us();
                if now_us >= next_drops_us {
                    next_drops_us = now_us + 1_000_000;
                    decoder.counters().kernel_dropped.store(
                        crate::socket_drops::udp_drops_of_this_process(),
                        Ordering::Relaxed,
                    );
                }
                if let Err(e) = lcm.handle_timeout(RECEIVE_TIMEOUT) {
                    if !e.to_string().contains("Timeout") {
                        // A provider error (or the end of a file:// log): do not spin.
                        std::thread::sleep(Duration::from_millis(20));
                    }
                }
            }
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
