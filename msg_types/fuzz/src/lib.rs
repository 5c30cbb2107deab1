//! Checks shared by the `msg_types` fuzz targets (`fuzz_targets/*.rs`) and the seed-corpus
//! generator (`examples/seed_corpus.rs`).
//!
//! Inputs start with a selector byte: `selector % TYPE_COUNT` picks the message type
//! ([`TYPE_NAMES`]), the higher bits pick target-specific options. Each check asserts
//! properties that must hold for *any* bytes, so a panic is a bug in `msg_types`:
//!
//! - [`check_decode`]: decoding never panics; an error's kind matches what is wrong (a short
//!   buffer is `Truncated`, a wrong first 8 bytes `BadFingerprint`); a decoded message
//!   re-encodes to exactly the input (types without `boolean` members) or to a canonical
//!   encoding that decodes again to itself; `encoded_len` agrees with `encode`; every
//!   strict prefix of a valid message is `Truncated`; a trailing byte is `Inconsistent`.
//! - [`check_decode_into`]: `decode_into` on a message already filled with other content
//!   (sampled from the input, or decoded from it) gives the same result as a fresh `decode`,
//!   error for error; the target stays usable afterwards.
//! - [`check_log_reader`]: the log reader never panics and accounts for every input byte
//!   (intact events plus skipped bytes equal the input length); events respect the limits;
//!   events written back with `LogWriter` read back identically with no damage.

use std::io::{self, Read};

use msg_types::log::{LogEvent, LogLimits, LogReader, LogWriter, HEADER_LEN};
use msg_types::sample::{ByteSampler, FloatMode, Sample};
use msg_types::test_types::KitchenSink;
use msg_types::{
    AccCommand, DecodeErrorKind, EgoState, GvfQuality, LcmMessage, MonitorStats, PointCloud,
    RearAlert, SafetyState, SimTruth,
};

/// Number of message types the selector byte chooses from.
pub const TYPE_COUNT: u8 = 9;

/// LCM type names in selector order (`selector % TYPE_COUNT`).
pub const TYPE_NAMES: [&str; TYPE_COUNT as usize] = [
    PointCloud::TYPE_NAME,
    EgoState::TYPE_NAME,
    AccCommand::TYPE_NAME,
    SafetyState::TYPE_NAME,
    RearAlert::TYPE_NAME,
    MonitorStats::TYPE_NAME,
    SimTruth::TYPE_NAME,
    KitchenSink::TYPE_NAME,
    GvfQuality::TYPE_NAME,
];

/// Runs `$body` with the type alias `$T` bound to the message type chosen by `$sel`.
#[macro_export]
macro_rules! with_type {
    ($sel:expr, $T:ident => $body:expr) => {{
        match $sel % $crate::TYPE_COUNT {
            0 => {
                type $T = msg_types::PointCloud;
                $body
            }
            1 => {
                type $T = msg_types::EgoState;
                $body
            }
            2 => {
                type $T = msg_types::AccCommand;
                $body
            }
            3 => {
                type $T = msg_types::SafetyState;
                $body
            }
            4 => {
                type $T = msg_types::RearAlert;
                $body
            }
            5 => {
                type $T = msg_types::MonitorStats;
                $body
            }
            6 => {
                type $T = msg_types::SimTruth;
                $body
            }
            7 => {
                type $T = msg_types::test_types::KitchenSink;
                $body
            }
            _ => {
                type $T = msg_types::GvfQuality;
                $body
            }
        }
    }};
}

/// Whether type `T`'s encoding is canonical (decode → encode gives back the same bytes).
/// Only `boolean` members break this: any non-zero byte decodes to `true`, which encodes
/// as 1. Of our types only the test-only kitchen sink has booleans.
pub fn canonical<T: LcmMessage>() -> bool {
    T::TYPE_NAME != KitchenSink::TYPE_NAME
}

/// The decode target's check for one type (see the crate docs).
pub fn check_decode<T: LcmMessage>(bytes: &[u8]) {
    match T::decode(bytes) {
        Ok(m) => {
            let enc = m.encode();
            assert_eq!(
                enc.len(),
                m.encoded_len(),
                "encoded_len disagrees with encode"
            );
            assert_eq!(
                enc.len(),
                bytes.len(),
                "decoded message re-encodes to another size"
            );
            if canonical::<T>() {
                assert_eq!(enc, bytes, "decode → encode is not the identity");
            }
            let again = T::decode(&enc).expect("a re-encoded message decodes");
            assert_eq!(again.encode(), enc, "re-encoding is not stable");
            let _ = m.to_json();
            // Strict prefixes are truncated messages; one byte more is trailing garbage.
            for cut in [0, 7, 8, bytes.len() / 2, bytes.len() - 1] {
                if cut < bytes.len() {
                    let e = T::decode(&bytes[..cut]).expect_err("a strict prefix decoded");
                    assert_eq!(e.kind(), DecodeErrorKind::Truncated, "prefix {cut}: {e}");
                }
            }
            let mut longer = bytes.to_vec();
            longer.push(0);
            let e = T::decode(&longer).expect_err("a trailing byte was accepted");
            assert_eq!(e.kind(), DecodeErrorKind::Inconsistent, "{e}");
        }
        Err(e) => {
            let _ = e.to_string();
            match msg_types::peek_fingerprint(bytes) {
                None => assert_eq!(e.kind(), DecodeErrorKind::Truncated, "{e}"),
                Some(fp) if fp != T::FINGERPRINT => {
                    assert_eq!(e.kind(), DecodeErrorKind::BadFingerprint, "{e}")
                }
                Some(_) => assert_ne!(e.kind(), DecodeErrorKind::BadFingerprint, "{e}"),
            }
        }
    }
}

/// The decode_into target's check. `mode` bit 0: fill the target by decoding `first`
/// (possibly failing half-way) instead of sampling it from `first`'s bytes; bit 1: sample
/// with any float bit patterns.
pub fn check_decode_into<T: LcmMessage + Sample>(mode: u8, first: &[u8], second: &[u8]) {
    let floats = if mode & 2 != 0 {
        FloatMode::AnyBits
    } else {
        FloatMode::Finite
    };
    let prefill = T::sample(&mut ByteSampler::new(first, 64, floats));
    let prefill_bytes = prefill.encode();
    let mut target = prefill.clone();
    if mode & 1 != 0 {
        // A target left in whatever state a (maybe failed) decode leaves it.
        let _ = target.decode_into(first);
    }
    let reused = target.decode_into(second);
    let fresh = T::decode(second);
    match (&reused, &fresh) {
        (Ok(()), Ok(f)) => assert_eq!(
            target.encode(),
            f.encode(),
            "decode_into into a used message differs from a fresh decode"
        ),
        (Err(a), Err(b)) => assert_eq!(a, b, "decode_into and decode fail differently"),
        _ => panic!(
            "decode_into gave {reused:?}, decode gave {:?}",
            fresh.map(|_| ())
        ),
    }
    // The target stays usable whatever happened.
    target
        .decode_into(&prefill_bytes)
        .expect("a used target decodes a valid message");
    assert_eq!(
        target.encode(),
        prefill_bytes,
        "reused target decodes wrongly"
    );
}

/// Serves a byte slice in reads of at most `chunk` bytes, optionally returning
/// `Interrupted` before every other read (as a signal would), to exercise the reader's
/// buffering.
struct Chunked<'a> {
    data: &'a [u8],
    chunk: usize,
    interrupt: bool,
    flip: bool,
}

impl Read for Chunked<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.interrupt {
            self.flip = !self.flip;
            if self.flip {
                return Err(io::ErrorKind::Interrupted.into());
            }
        }
        let n = self.data.len().min(self.chunk).min(buf.len());
        buf[..n].copy_from_slice(&self.data[..n]);
        self.data = &self.data[n..];
        Ok(n)
    }
}

/// Reads every event of `log` with `LogReader` (reads of at most `chunk` bytes) and checks
/// the invariants; returns the events.
fn read_all_checked(log: &[u8], limits: LogLimits, chunk: usize, interrupt: bool) -> Vec<LogEvent> {
    let src = Chunked {
        data: log,
        chunk,
        interrupt,
        flip: false,
    };
    let mut r = LogReader::with_limits(src, limits);
    let mut events = Vec::new();
    let mut ev = LogEvent::default();
    let mut intact_bytes = 0u64;
    while r
        .next_into(&mut ev)
        .expect("reading from memory does not fail")
    {
        assert!(!ev.channel.is_empty() && ev.channel.len() <= limits.max_channel_len);
        assert!(ev.data.len() <= limits.max_data_len);
        intact_bytes += (HEADER_LEN + ev.channel.len() + ev.data.len()) as u64;
        events.push(ev.clone());
    }
    // Further calls at the end keep returning false and change nothing.
    let at_end = r.stats();
    assert!(!r.next_into(&mut ev).expect("end of input"));
    assert_eq!(r.stats(), at_end);
    let s = r.stats();
    assert_eq!(s.events, events.len() as u64);
    assert_eq!(
        intact_bytes + s.skipped_bytes,
        log.len() as u64,
        "bytes neither returned nor counted as skipped: {s:?}"
    );
    assert_eq!(s.skipped_bytes == 0, s.damaged_regions == 0, "{s:?}");
    assert!(s.damaged_regions <= s.events + 1, "{s:?}");
    events
}

/// The log_reader target's check. `ctrl` bits 0-1 choose the read size (1, 7, 4096 or
/// unlimited bytes per read), bit 2 interrupted reads; bits 3-5 all set pick LCM's channel
/// limit (63 bytes) and 1 MiB of data, anything else small limits (channel 16, data 4096).
/// The default 64 MiB data limit is not fuzzed: a header claiming tens of MiB makes the
/// reader allocate that much before it finds the bytes missing (bounded by the limit, and
/// slow enough to dominate a run); the code path is the same at 1 MiB, and msg_types' own
/// `huge_length_is_damage_not_allocation` test covers the default.
pub fn check_log_reader(ctrl: u8, log: &[u8]) {
    let chunk = [1, 7, 4096, usize::MAX][usize::from(ctrl & 3)];
    let limits = if ctrl & 0x38 == 0x38 {
        LogLimits {
            max_channel_len: msg_types::log::MAX_CHANNEL_LEN,
            max_data_len: 1 << 20,
        }
    } else {
        LogLimits {
            max_channel_len: 16,
            max_data_len: 4096,
        }
    };
    let events = read_all_checked(log, limits, chunk, ctrl & 4 != 0);
    // What was read writes back whole and reads back the same, with no damage.
    let mut w = LogWriter::new(Vec::new());
    for e in &events {
        w.write_event(e.utime, &e.channel, &e.data)
            .expect("an event the reader accepted can be written");
    }
    let rewritten = w.into_inner().expect("writing to memory");
    let back = read_all_checked(&rewritten, limits, usize::MAX, false);
    assert_eq!(back.len(), events.len());
    for (i, (a, b)) in events.iter().zip(&back).enumerate() {
        assert_eq!(b.event_number, i as i64);
        assert_eq!(
            (a.utime, &a.channel, &a.data),
            (b.utime, &b.channel, &b.data)
        );
    }
}
