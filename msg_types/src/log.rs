//! LCM event-log files (the format of `lcm-logger`, `lcm-logplayer` and Python's
//! `lcm.EventLog`): per event a 28-byte big-endian header (u32 sync word `0xEDA1DA01`, i64
//! event number, i64 utime, i32 channel length, i32 data length), then the channel name (no
//! NUL), then the data (an encoded message: fingerprint + body).
//!
//! [`LogWriter`] writes whole events, one `write_all` each. [`LogReader`] reads them back and
//! survives damage: it reads up to a corrupt or truncated spot, resynchronises on the next
//! sync word, and counts what it skipped ([`LogReader::stats`]). Header lengths are
//! sanity-checked before anything is allocated.

use std::fs::File;
use std::io::{self, Read, Write};
use std::path::Path;

use crate::LcmMessage;

/// The sync word that starts every event.
pub const SYNC_WORD: u32 = 0xEDA1_DA01;
/// Size of an event header in bytes.
pub const HEADER_LEN: usize = 28;
/// LCM's longest channel name.
pub const MAX_CHANNEL_LEN: usize = 63;
/// Default cap on one event's data (64 MiB); larger lengths are treated as damage.
pub const DEFAULT_MAX_DATA_LEN: usize = 64 << 20;

/// One event of a log.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct LogEvent {
    /// Event number from the header ([`LogWriter`] counts them from 0).
    pub event_number: i64,
    /// Receive time, microseconds since the epoch.
    pub utime: i64,
    /// The LCM channel the message was published on.
    pub channel: String,
    /// The encoded message (fingerprint + body).
    pub data: Vec<u8>,
}

impl LogEvent {
    /// Decodes the data as message type `M`.
    pub fn decode<M: LcmMessage>(&self) -> Result<M, crate::DecodeError> {
        M::decode(&self.data)
    }
}

/// Writes LCM event logs. Event numbers count from 0.
#[derive(Debug)]
pub struct LogWriter<W: Write> {
    inner: W,
    next_event: i64,
    buf: Vec<u8>,
}

impl LogWriter<File> {
    /// Creates (truncates) a log file.
    pub fn create(path: impl AsRef<Path>) -> io::Result<Self> {
        Ok(LogWriter::new(File::create(path)?))
    }
}

impl<W: Write> LogWriter<W> {
    /// A writer that appends events to `inner`, numbering them from 0.
    pub fn new(inner: W) -> Self {
        LogWriter {
            inner,
            next_event: 0,
            buf: Vec::new(),
        }
    }

    /// The number the next event will get.
    pub fn next_event_number(&self) -> i64 {
        self.next_event
    }

    /// Writes one event (header, channel and data in a single `write_all`) and returns its
    /// event number. Fails with `InvalidInput` for an empty channel, one longer than
    /// [`MAX_CHANNEL_LEN`] bytes, or data longer than `i32::MAX` bytes.
    pub fn write_event(&mut self, utime: i64, channel: &str, data: &[u8]) -> io::Result<i64> {
        if channel.is_empty() || channel.len() > MAX_CHANNEL_LEN {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("channel name must be 1..={MAX_CHANNEL_LEN} bytes: {channel:?}"),
            ));
        }
        let data_len = i32::try_from(data.len()).map_err(|_| {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                "event data longer than i32::MAX bytes",
            )
        })?;
        let n = self.next_event;
        self.buf.clear();
        self.buf.reserve(HEADER_LEN + channel.len() + data.len());
        self.buf.extend_from_slice(&SYNC_WORD.to_be_bytes());
        self.buf.extend_from_slice(&n.to_be_bytes());
        self.buf.extend_from_slice(&utime.to_be_bytes());
        self.buf
            .extend_from_slice(&(channel.len() as i32).to_be_bytes());
        self.buf.extend_from_slice(&data_len.to_be_bytes());
        self.buf.extend_from_slice(channel.as_bytes());
        self.buf.extend_from_slice(data);
        self.inner.write_all(&self.buf)?;
        self.next_event += 1;
        Ok(n)
    }

    /// Encodes `msg` and writes it as one event.
    pub fn write_message<M: LcmMessage>(
        &mut self,
        utime: i64,
        channel: &str,
        msg: &M,
    ) -> io::Result<i64> {
        let data = msg.encode();
        self.write_event(utime, channel, &data)
    }

    /// Flushes the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }

    /// The underlying writer.
    pub fn get_ref(&self) -> &W {
        &self.inner
    }

    /// Flushes and returns the writer.
    pub fn into_inner(mut self) -> io::Result<W> {
        self.inner.flush()?;
        Ok(self.inner)
    }
}

/// Limits applied to event headers; an event beyond them counts as damage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogLimits {
    /// Longest accepted channel name (default [`MAX_CHANNEL_LEN`]).
    pub max_channel_len: usize,
    /// Longest accepted event data (default [`DEFAULT_MAX_DATA_LEN`]).
    pub max_data_len: usize,
}

impl Default for LogLimits {
    fn default() -> Self {
        LogLimits {
            max_channel_len: MAX_CHANNEL_LEN,
            max_data_len: DEFAULT_MAX_DATA_LEN,
        }
    }
}

/// What a [`LogReader`] has seen so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LogStats {
    /// Intact events returned.
    pub events: u64,
    /// Bytes skipped as damage (garbage, corrupt headers, a truncated last event).
    pub skipped_bytes: u64,
    /// Damaged stretches: each run of skipped bytes between two intact events (or before
    /// the end) counts once.
    pub damaged_regions: u64,
}

/// Reads LCM event logs, resynchronising after damage. Buffers internally (no need for a
/// `BufReader`).
#[derive(Debug)]
pub struct LogReader<R: Read> {
    inner: R,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    eof: bool,
    limits: LogLimits,
    stats: LogStats,
    /// Skipping bytes since the last intact event (so a damaged stretch counts once).
    in_damage: bool,
}

impl LogReader<File> {
    /// Opens a log file for reading with the default [`LogLimits`].
    pub fn open(path: impl AsRef<Path>) -> io::Result<Self> {
        Ok(LogReader::new(File::open(path)?))
    }
}

const CHUNK: usize = 64 << 10;

impl<R: Read> LogReader<R> {
    /// A reader of `inner` with the default [`LogLimits`].
    pub fn new(inner: R) -> Self {
        Self::with_limits(inner, LogLimits::default())
    }

    /// A reader of `inner` that treats events beyond `limits` as damage.
    pub fn with_limits(inner: R, limits: LogLimits) -> Self {
        LogReader {
            inner,
            buf: Vec::new(),
            start: 0,
            end: 0,
            eof: false,
            limits,
            stats: LogStats::default(),
            in_damage: false,
        }
    }

    /// Events read and damage skipped so far.
    pub fn stats(&self) -> LogStats {
        self.stats
    }

    fn available(&self) -> usize {
        self.end - self.start
    }

    /// Makes at least `n` bytes available unless the input ends first. Returns whether it did.
    fn fill(&mut self, n: usize) -> io::Result<bool> {
        while self.available() < n && !self.eof {
            if self.start > 0
                && (self.start >= self.buf.len() / 2 || self.buf.len() - self.end < CHUNK)
            {
                self.buf.copy_within(self.start..self.end, 0);
                self.end -= self.start;
                self.start = 0;
            }
            let want = (n - self.available()).max(CHUNK);
            if self.buf.len() < self.end + want {
                self.buf.resize(self.end + want, 0);
            }
            match self.inner.read(&mut self.buf[self.end..]) {
                Ok(0) => self.eof = true,
                Ok(k) => self.end += k,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(self.available() >= n)
    }

    fn skip(&mut self, n: usize) {
        self.start += n;
        self.stats.skipped_bytes += n as u64;
        if !self.in_damage {
            self.in_damage = true;
            self.stats.damaged_regions += 1;
        }
    }

    /// Skips ahead to the next sync word after the current position (or to the end).
    fn resync(&mut self) -> io::Result<()> {
        self.skip(1);
        loop {
            let window = &self.buf[self.start..self.end];
            let sync = SYNC_WORD.to_be_bytes();
            if let Some(p) = window.windows(4).position(|w| w == sync) {
                self.skip(p);
                return Ok(());
            }
            // Keep the last 3 bytes: they may be the start of a sync word.
            let keep = window.len().min(3);
            let drop = window.len() - keep;
            self.skip(drop);
            if self.eof {
                return Ok(());
            }
            let have = self.available();
            self.fill(have + 1)?;
            if self.available() == have {
                return Ok(());
            }
        }
    }

    /// Reads the next intact event into `ev`, reusing its capacity. Returns `Ok(false)` at the
    /// end of the input (a truncated last event is skipped and counted).
    pub fn next_into(&mut self, ev: &mut LogEvent) -> io::Result<bool> {
        loop {
            if !self.fill(HEADER_LEN)? {
                let left = self.available();
                if left > 0 {
                    self.skip(left);
                }
                return Ok(false);
            }
            let h = &self.buf[self.start..self.start + HEADER_LEN];
            let be32 = |i: usize| u32::from_be_bytes(h[i..i + 4].try_into().expect("4 bytes"));
            let be64 = |i: usize| i64::from_be_bytes(h[i..i + 8].try_into().expect("8 bytes"));
            if be32(0) != SYNC_WORD {
                self.resync()?;
                continue;
            }
            let event_number = be64(4);
            let utime = be64(12);
            let clen = be32(20) as i32;
            let dlen = be32(24) as i32;
            let header_ok = clen > 0
                && clen as usize <= self.limits.max_channel_len
                && dlen >= 0
                && dlen as usize <= self.limits.max_data_len;
            if !header_ok {
                self.resync()?;
                continue;
            }
            let (clen, dlen) = (clen as usize, dlen as usize);
            let total = HEADER_LEN + clen + dlen;
            if !self.fill(total)? {
                // Truncated (or a corrupt length): look for a later event inside.
                self.resync()?;
                continue;
            }
            let body = &self.buf[self.start + HEADER_LEN..self.start + total];
            let Ok(channel) = std::str::from_utf8(&body[..clen]) else {
                self.resync()?;
                continue;
            };
            ev.event_number = event_number;
            ev.utime = utime;
            ev.channel.clear();
            ev.channel.push_str(channel);
            ev.data.clear();
            ev.data.extend_from_slice(&body[clen..]);
            self.start += total;
            self.in_damage = false;
            self.stats.events += 1;
            return Ok(true);
        }
    }
}

impl<R: Read> Iterator for LogReader<R> {
    type Item = io::Result<LogEvent>;

    fn next(&mut self) -> Option<Self::Item> {
        let mut ev = LogEvent::default();
        match self.next_into(&mut ev) {
            Ok(true) => Some(Ok(ev)),
            Ok(false) => None,
            Err(e) => Some(Err(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_header_layout() {
        let mut w = LogWriter::new(Vec::new());
        assert_eq!(w.write_event(5, "A", &[1, 2, 3]).unwrap(), 0);
        assert_eq!(w.write_event(6, "BC", &[]).unwrap(), 1);
        let bytes = w.into_inner().unwrap();
        assert_eq!(&bytes[..4], &[0xED, 0xA1, 0xDA, 0x01]);
        assert_eq!(bytes.len(), 28 + 1 + 3 + 28 + 2);
        let evs: Vec<LogEvent> = LogReader::new(&bytes[..]).map(Result::unwrap).collect();
        assert_eq!(
            evs[0],
            LogEvent {
                event_number: 0,
                utime: 5,
                channel: "A".into(),
                data: vec![1, 2, 3]
            }
        );
        assert_eq!(
            evs[1],
            LogEvent {
                event_number: 1,
                utime: 6,
                channel: "BC".into(),
                data: vec![]
            }
        );
    }

    #[test]
    fn writer_rejects_bad_channels() {
        let mut w = LogWriter::new(Vec::new());
        assert!(w.write_event(0, "", &[]).is_err());
        assert!(w.write_event(0, &"x".repeat(64), &[]).is_err());
        assert_eq!(w.next_event_number(), 0);
    }

    #[test]
    fn huge_length_is_damage_not_allocation() {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&SYNC_WORD.to_be_bytes());
        bytes.extend_from_slice(&0i64.to_be_bytes());
        bytes.extend_from_slice(&0i64.to_be_bytes());
        bytes.extend_from_slice(&1i32.to_be_bytes());
        bytes.extend_from_slice(&i32::MAX.to_be_bytes());
        bytes.push(b'A');
        let mut r = LogReader::new(&bytes[..]);
        assert!(r.next().is_none());
        assert_eq!(
            r.stats(),
            LogStats {
                events: 0,
                skipped_bytes: bytes.len() as u64,
                damaged_regions: 1
            }
        );
    }
}
