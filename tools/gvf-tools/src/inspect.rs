//! `gvf-tools inspect LOG`: a one-screen summary of an LCM event log (per channel: count,
//! rate, time span, message type by fingerprint, bytes, decode errors; `--json` for scripts)
//! or, with `--dump CHANNEL`, that channel's messages decoded as JSON lines.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use msg_types::log::{LogEvent, LogReader, LogStats};
use msg_types::{decode_json_into, peek_fingerprint, ALL_TYPES};

/// Arguments of `gvf-tools inspect`.
#[derive(clap::Args, Debug, Clone)]
pub struct InspectArgs {
    /// The LCM event log.
    #[arg(value_name = "LOG")]
    pub log: PathBuf,
    /// One JSON object instead of the table.
    #[arg(long, conflicts_with = "dump")]
    pub json: bool,
    /// Print this channel's messages, one JSON object per line (`utime`, `type`, `message`;
    /// `error` for a message that does not decode, `fingerprint` for a foreign one).
    #[arg(long, value_name = "CHANNEL")]
    pub dump: Option<String>,
}

/// What one channel of a log holds.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ChannelSummary {
    /// The LCM channel.
    pub channel: String,
    /// Events on it.
    pub count: u64,
    /// Log time of the first and the last event, µs.
    pub first_utime: i64,
    /// See `first_utime`.
    pub last_utime: i64,
    /// Data bytes (the encoded messages, without event headers).
    pub bytes: u64,
    /// Messages whose fingerprint is one of ours but whose bytes do not decode.
    pub decode_errors: u64,
    /// Events per message type: the LCM type name, or `unknown 0x…` for a foreign
    /// fingerprint (or `short` for data under 8 bytes).
    pub types: BTreeMap<String, u64>,
}

impl ChannelSummary {
    /// last − first, seconds.
    pub fn span_s(&self) -> f64 {
        (self.last_utime - self.first_utime) as f64 * 1e-6
    }

    /// Events per second over the span ((count − 1) / span; 0 for fewer than 2 events).
    pub fn rate_hz(&self) -> f64 {
        if self.count < 2 || self.last_utime <= self.first_utime {
            0.0
        } else {
            (self.count - 1) as f64 / self.span_s()
        }
    }
}

/// The summary of a whole log.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LogSummary {
    /// Channels in name order.
    pub channels: Vec<ChannelSummary>,
    /// What the reader skipped.
    pub stats: LogStats,
}

/// The type name a fingerprint stands for, or `unknown 0x…`.
pub fn type_label(data: &[u8]) -> String {
    match peek_fingerprint(data) {
        None => "short".to_string(),
        Some(fp) => ALL_TYPES
            .iter()
            .find(|(_, f)| *f == fp)
            .map(|(n, _)| n.to_string())
            .unwrap_or_else(|| format!("unknown {fp:#018x}")),
    }
}

/// Reads the whole log at `path` and summarises it.
pub fn summarize(path: &std::path::Path) -> Result<LogSummary> {
    let mut reader =
        LogReader::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut ev = LogEvent::default();
    let mut by_channel: BTreeMap<String, ChannelSummary> = BTreeMap::new();
    let mut json = String::new();
    while reader
        .next_into(&mut ev)
        .with_context(|| format!("cannot read {}", path.display()))?
    {
        let c = by_channel
            .entry(ev.channel.clone())
            .or_insert_with(|| ChannelSummary {
                channel: ev.channel.clone(),
                first_utime: ev.utime,
                last_utime: ev.utime,
                ..Default::default()
            });
        c.count += 1;
        c.first_utime = c.first_utime.min(ev.utime);
        c.last_utime = c.last_utime.max(ev.utime);
        c.bytes += ev.data.len() as u64;
        *c.types.entry(type_label(&ev.data)).or_default() += 1;
        json.clear();
        if let Some(Err(_)) = decode_json_into(&ev.data, &mut json) {
            c.decode_errors += 1;
        }
    }
    Ok(LogSummary {
        channels: by_channel.into_values().collect(),
        stats: reader.stats(),
    })
}

fn print_table(path: &std::path::Path, s: &LogSummary, out: &mut impl Write) -> Result<()> {
    let events: u64 = s.channels.iter().map(|c| c.count).sum();
    let first = s.channels.iter().map(|c| c.first_utime).min().unwrap_or(0);
    let last = s.channels.iter().map(|c| c.last_utime).max().unwrap_or(0);
    writeln!(
        out,
        "{}: {events} events on {} channels over {:.3} s (utime {first} .. {last}); skipped {} bytes in {} damaged regions",
        path.display(),
        s.channels.len(),
        (last - first) as f64 * 1e-6,
        s.stats.skipped_bytes,
        s.stats.damaged_regions
    )?;
    writeln!(
        out,
        "{:<24} {:>8} {:>9} {:>9} {:>12} {:>7}  type",
        "channel", "count", "rate_hz", "span_s", "bytes", "errors"
    )?;
    for c in &s.channels {
        let types: Vec<String> = if c.types.len() == 1 {
            c.types.keys().cloned().collect()
        } else {
            c.types.iter().map(|(t, n)| format!("{t} ({n})")).collect()
        };
        writeln!(
            out,
            "{:<24} {:>8} {:>9.2} {:>9.3} {:>12} {:>7}  {}",
            c.channel,
            c.count,
            c.rate_hz(),
            c.span_s(),
            c.bytes,
            c.decode_errors,
            types.join(", ")
        )?;
    }
    Ok(())
}

fn print_json(path: &std::path::Path, s: &LogSummary, out: &mut impl Write) -> Result<()> {
    let channels: Vec<serde_json::Value> = s
        .channels
        .iter()
        .map(|c| {
            let mut v = serde_json::to_value(c).expect("plain data");
            v["rate_hz"] = c.rate_hz().into();
            v["span_s"] = c.span_s().into();
            v
        })
        .collect();
    let v = serde_json::json!({
        "file": path.display().to_string(),
        "events": s.stats.events,
        "skipped_bytes": s.stats.skipped_bytes,
        "damaged_regions": s.stats.damaged_regions,
        "channels": channels,
    });
    writeln!(out, "{v}")?;
    Ok(())
}

/// Prints every message on `channel` as one JSON line; returns how many.
fn dump(path: &std::path::Path, channel: &str, out: &mut impl Write) -> Result<u64> {
    let mut reader =
        LogReader::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut ev = LogEvent::default();
    let mut json = String::new();
    let mut n = 0;
    while reader
        .next_into(&mut ev)
        .with_context(|| format!("cannot read {}", path.display()))?
    {
        if ev.channel != channel {
            continue;
        }
        n += 1;
        json.clear();
        let line = match decode_json_into(&ev.data, &mut json) {
            Some(Ok(ty)) => format!(
                "{{\"utime\":{},\"type\":\"{ty}\",\"message\":{json}}}",
                ev.utime
            ),
            Some(Err(e)) => serde_json::json!({
                "utime": ev.utime, "type": type_label(&ev.data), "error": e.to_string(),
            })
            .to_string(),
            None => serde_json::json!({
                "utime": ev.utime, "type": type_label(&ev.data), "bytes": ev.data.len(),
            })
            .to_string(),
        };
        writeln!(out, "{line}")?;
    }
    Ok(n)
}

/// Runs `gvf-tools inspect`. A closed standard output (`| head`) ends it quietly.
pub fn run(args: &InspectArgs) -> Result<()> {
    match print(args) {
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            Ok(())
        }
        r => r,
    }
}

fn print(args: &InspectArgs) -> Result<()> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    if let Some(ch) = &args.dump {
        if dump(&args.log, ch, &mut out)? == 0 {
            eprintln!(
                "gvf-tools: {}: no event on channel {ch}",
                args.log.display()
            );
        }
    } else {
        let s = summarize(&args.log)?;
        if args.json {
            print_json(&args.log, &s, &mut out)?;
        } else {
            print_table(&args.log, &s, &mut out)?;
        }
    }
    out.flush()?;
    Ok(())
}
