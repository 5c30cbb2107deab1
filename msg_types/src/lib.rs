//! `msg_types`: the gvf-safety bus contract. The LCM message types of package `gvfsafety`
//! are generated at build time (`build.rs`) from `msg_types/lcm/*.lcm`; their encoding is
//! byte-identical to lcm-gen's (big-endian, lcm-gen's type fingerprints). Also the default
//! channel names ([`channels`]) and LCM event-log reading and writing ([`log`]).
//!
//! Leaf crate: no liblcm, no threads, no ONNX. Decoding never panics and never allocates more
//! than the input could hold, so the daemon can feed it whatever arrives on the bus.
//!
//! - Types: [`PointCloud`], [`EgoState`] (inputs), [`AccCommand`], [`SafetyState`],
//!   [`RearAlert`], [`MonitorStats`], [`GvfQuality`] (daemon outputs), [`SimTruth`]
//!   (simulator). Fields as
//!   in the `.lcm` files; variable arrays are `Vec`s whose length member (e.g.
//!   `num_points`) is a separate field that goes on the wire as given. LCM consts are
//!   associated consts (`PointCloud::KIND_RADAR`, `SafetyState::STATUS_FAIL_SAFE`).
//!   [`ALL_TYPES`] lists (type name, fingerprint), [`JSON_SCHEMAS`] (type name, JSON Schema
//!   of its `to_json`); [`decode_json_into`] decodes whatever type a fingerprint names.
//! - [`LcmMessage`]: `encode`, `encode_into`, `encoded_len`, `decode`, `decode_into`
//!   (allocation-free once capacities suffice), `to_json`; errors are [`DecodeError`] with
//!   [`DecodeError::kind`] for counting; [`peek_fingerprint`] for dispatch on raw bytes.
//! - [`log`]: [`log::LogWriter`], [`log::LogReader`] (resynchronises after damage,
//!   [`log::LogReader::stats`]), [`log::LogEvent`].
//! - [`sample`]: random messages for tests ([`sample::Sample`], [`sample::SeededSampler`],
//!   [`sample::ByteSampler`] for proptest).
//!
//! Adding or changing a message: edit `msg_types/lcm/*.lcm` (the grammar subset is listed
//! in `build.rs`); the interop tests (`cargo test -p gvf-tests interop`) check the result
//! against stock lcm-gen.
//!
//! ```
//! use msg_types::{AccCommand, LcmMessage};
//! let cmd = AccCommand { utime: 1, mode: AccCommand::MODE_HOLD, ..Default::default() };
//! let bytes = cmd.encode();
//! assert_eq!(&bytes[..8], &AccCommand::FINGERPRINT.to_be_bytes());
//! assert_eq!(AccCommand::decode(&bytes).unwrap(), cmd);
//! ```

pub mod channels;
mod generated;
pub mod json;
pub mod log;
pub mod sample;
#[doc(hidden)]
pub mod wire;

pub use generated::*;

/// An LCM message type: encoding and decoding with lcm-gen's wire format.
pub trait LcmMessage: Sized + Default + Clone + PartialEq + std::fmt::Debug {
    /// Full LCM type name, e.g. `"gvfsafety.point_cloud_t"`.
    const TYPE_NAME: &'static str;
    /// The 8-byte fingerprint that starts every encoded message (lcm-gen's base hash
    /// rotated left by one), what lcm-gen's Python `_get_packed_fingerprint()` returns.
    const FINGERPRINT: u64;

    /// Encoded size in bytes, including the 8-byte fingerprint.
    fn encoded_len(&self) -> usize;

    /// Appends the fingerprint and the body to `out`. Never fails: a variable-length array
    /// is written with as many elements as its length member says (missing ones as zeros,
    /// surplus ones dropped; see the generated `lengths_consistent()`).
    fn encode_into(&self, out: &mut Vec<u8>);

    /// Decodes in place, reusing the capacity of `self`'s `Vec`s and `String`s (no allocation
    /// when it suffices). Checks the fingerprint, every length against the bytes left, string
    /// terminators and UTF-8, and that no bytes follow the message. On error `self` holds a
    /// valid but unspecified mix of old and new values.
    fn decode_into(&mut self, buf: &[u8]) -> Result<(), DecodeError>;

    /// Writes the message as one JSON object (field names as in the `.lcm` file; floats as
    /// exact decimal values, non-finite ones as the strings `"NaN"`, `"Infinity"`,
    /// `"-Infinity"`). For logs, tools and the interop tests.
    fn write_json(&self, out: &mut String);

    /// Encodes into a new buffer of exactly [`encoded_len`](Self::encoded_len) bytes.
    fn encode(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(self.encoded_len());
        self.encode_into(&mut v);
        v
    }

    /// Decodes a whole buffer (fingerprint + body, nothing after it).
    fn decode(buf: &[u8]) -> Result<Self, DecodeError> {
        let mut m = Self::default();
        m.decode_into(buf)?;
        Ok(m)
    }

    /// The message as a JSON object (see [`write_json`](Self::write_json)).
    fn to_json(&self) -> String {
        let mut s = String::new();
        self.write_json(&mut s);
        s
    }
}

/// The kind of a [`DecodeError`], as the daemon counts them (`monitor_stats_t`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DecodeErrorKind {
    /// Wrong type fingerprint: another type, or not an LCM message of ours.
    BadFingerprint,
    /// The payload is shorter than its fields say.
    Truncated,
    /// Self-contradicting content: negative lengths, bad strings, trailing bytes.
    Inconsistent,
}

/// Why a buffer did not decode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The first 8 bytes are not this type's fingerprint.
    #[error("bad fingerprint: expected {expected:#018x}, found {found:#018x}")]
    BadFingerprint {
        /// This type's fingerprint ([`LcmMessage::FINGERPRINT`]).
        expected: u64,
        /// The first 8 bytes of the buffer, big-endian.
        found: u64,
    },
    /// Not enough bytes left for `field`.
    #[error("truncated at {field}: needed {needed} bytes, {available} available")]
    Truncated {
        /// The member being read, as `type_t.member` (or `fingerprint`).
        field: &'static str,
        /// Bytes the member needs.
        needed: usize,
        /// Bytes left in the buffer.
        available: usize,
    },
    /// The bytes contradict themselves at `field`.
    #[error("inconsistent {field}: {reason}")]
    Inconsistent {
        /// The member being read, as `type_t.member` (or the type name for trailing bytes).
        field: &'static str,
        /// What is wrong, e.g. `"negative array length"`.
        reason: &'static str,
    },
}

impl DecodeError {
    /// The kind, for counting.
    pub fn kind(&self) -> DecodeErrorKind {
        match self {
            DecodeError::BadFingerprint { .. } => DecodeErrorKind::BadFingerprint,
            DecodeError::Truncated { .. } => DecodeErrorKind::Truncated,
            DecodeError::Inconsistent { .. } => DecodeErrorKind::Inconsistent,
        }
    }
}

/// The fingerprint at the start of an encoded message, if it has 8 bytes; for dispatching
/// raw bytes by type.
pub fn peek_fingerprint(buf: &[u8]) -> Option<u64> {
    buf.get(..8)
        .map(|b| u64::from_be_bytes(b.try_into().expect("8 bytes")))
}
