//! `gvf-tools export-mcap IN.lcmlog [IN2 ...] --out OUT.mcap`: LCM logs into one MCAP file
//! for Foxglove, through the conversion the daemon's live view uses (`gvf_foxglove::Bridge`),
//! messages merged in log-time order, written under a partial name and renamed at the end.

use std::cell::Cell;
use std::fs::File;
use std::io::{BufWriter, IsTerminal, Read};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;

use anyhow::{Context as _, Result};
use gvf_foxglove::foxglove::{Context, McapWriteOptions, McapWriter};
use gvf_foxglove::Rig;
use gvf_foxglove::{Bridge, Logged};
use gvf_safetyd::output::{refuse_same_file, PartialOutput};
use indicatif::{ProgressBar, ProgressStyle};
use msg_types::log::{LogEvent, LogReader};

use crate::exit::usage;

/// Arguments of `gvf-tools export-mcap`.
#[derive(clap::Args, Debug, Clone)]
pub struct ExportArgs {
    /// LCM event logs; their messages are merged in log-time order.
    #[arg(value_name = "IN.lcmlog", required = true)]
    pub inputs: Vec<PathBuf>,
    /// The MCAP file to write (never one of the inputs).
    #[arg(long, value_name = "OUT.mcap")]
    pub out: PathBuf,
    /// The daemon config whose sensors, geometry and boxes the export uses (default: the
    /// built-in one, as `gvf-safetyd run` without `--config`; its model files need not exist).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// A reader that counts the bytes it has read (for the progress bar).
struct Counted<R> {
    inner: R,
    read: Rc<Cell<u64>>,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read.set(self.read.get() + n as u64);
        Ok(n)
    }
}

/// The configured sensors (mountings), the vehicle geometry and the safety zones of a
/// daemon config, as the Foxglove conversion's rig.
pub fn rig(config: &gvf_safetyd::Config) -> Rig {
    gvf_safetyd::output::rig(config)
}

/// The daemon config at `path` for what it says about the vehicle (sensors, geometry, boxes,
/// thresholds), parsed like the daemon's (unknown keys are errors) but without looking for
/// the model files, which a conversion does not need; `None`: the built-in defaults.
pub fn vehicle_config(path: Option<&Path>) -> Result<gvf_safetyd::Config> {
    let Some(p) = path else {
        return Ok(gvf_safetyd::Config::default());
    };
    let text =
        std::fs::read_to_string(p).map_err(|source| gvf_safetyd::config::ConfigError::Read {
            file: p.to_path_buf(),
            source,
        })?;
    Ok(gvf_safetyd::Config::from_toml(&text, p)?)
}

/// One input: its reader and the event it holds next.
struct Input {
    path: PathBuf,
    reader: LogReader<Counted<File>>,
    next: Option<LogEvent>,
}

impl Input {
    fn advance(&mut self) -> Result<()> {
        let mut ev = self.next.take().unwrap_or_default();
        if self
            .reader
            .next_into(&mut ev)
            .with_context(|| format!("{}: cannot read the input", self.path.display()))?
        {
            self.next = Some(ev);
        }
        Ok(())
    }
}

/// What an export did.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct ExportSummary {
    /// Messages written (each LCM event is one MCAP message; boxes, frames and the ego
    /// body come in addition).
    pub events: u64,
    /// Events carried raw: a foreign type.
    pub foreign: u64,
    /// Events carried raw: a type of ours that does not decode.
    pub undecodable: u64,
    /// First and last log time, µs.
    pub span_us: Option<(i64, i64)>,
    /// Per input with damage: (path, skipped bytes, damaged regions).
    pub skipped: Vec<(PathBuf, u64, u64)>,
    /// Inputs without a single LCM event.
    pub empty: Vec<PathBuf>,
}

/// Merges `inputs` in log-time order (ties: the earlier input first) through a [`Bridge`]
/// into the MCAP `out`.
pub fn export(inputs: &[PathBuf], out: &Path, config: Option<&Path>) -> Result<ExportSummary> {
    for i in inputs {
        refuse_same_file(i, out)?;
    }
    let config = vehicle_config(config)?;
    let read = Rc::new(Cell::new(0u64));
    let mut total = 0u64;
    let mut ins = Vec::new();
    for p in inputs {
        let file = File::open(p).with_context(|| format!("cannot open {}", p.display()))?;
        total += file.metadata().map(|m| m.len()).unwrap_or(0);
        let mut input = Input {
            path: p.clone(),
            reader: LogReader::new(Counted {
                inner: file,
                read: read.clone(),
            }),
            next: None,
        };
        input.advance()?;
        ins.push(input);
    }
    if ins.iter().all(|i| i.next.is_none()) {
        let skipped: u64 = ins.iter().map(|i| i.reader.stats().skipped_bytes).sum();
        usage!("no LCM event in the inputs ({skipped} bytes, none of them a whole event): nothing written");
    }

    let mut partial = PartialOutput::create(out)?;
    let ctx = Context::new();
    let writer = McapWriter::with_options(McapWriteOptions::default())
        .context(&ctx)
        .create(BufWriter::with_capacity(1 << 20, partial.take_file()))
        .with_context(|| format!("cannot write {}", out.display()))?;
    let mut bridge = Bridge::new(&ctx, rig(&config));

    let bar = (std::io::stderr().is_terminal() && total >= 32 << 20).then(|| {
        let b = ProgressBar::new(total);
        b.set_style(
            ProgressStyle::with_template("export-mcap {bar:40} {bytes}/{total_bytes} {eta}")
                .expect("valid template"),
        );
        b
    });
    let mut s = ExportSummary::default();
    // The input whose next event is earliest (inputs are few: a scan).
    let earliest = |ins: &[Input]| {
        (0..ins.len())
            .filter(|&k| ins[k].next.is_some())
            .min_by_key(|&k| ins[k].next.as_ref().map(|e| e.utime))
    };
    while let Some(k) = earliest(&ins) {
        let ev = ins[k].next.as_ref().expect("chosen");
        match bridge
            .log(&ev.channel, &ev.data, ev.utime)
            .with_context(|| format!("cannot write {}", out.display()))?
        {
            Logged::Converted(_) => {}
            Logged::Foreign => s.foreign += 1,
            Logged::Undecodable(_) => s.undecodable += 1,
        }
        s.events += 1;
        s.span_us = Some(match s.span_us {
            None => (ev.utime, ev.utime),
            Some((a, b)) => (a.min(ev.utime), b.max(ev.utime)),
        });
        ins[k].advance()?;
        if let Some(b) = &bar {
            if s.events % 64 == 0 {
                b.set_position(read.get());
            }
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    drop(bridge);
    let buffered = writer
        .close()
        .with_context(|| format!("cannot write {}", out.display()))?;
    let file = buffered
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("cannot write {}", out.display()))?;
    partial.commit(file)?;
    for i in &ins {
        let st = i.reader.stats();
        if st.events == 0 {
            s.empty.push(i.path.clone());
        } else if st.skipped_bytes > 0 {
            s.skipped
                .push((i.path.clone(), st.skipped_bytes, st.damaged_regions));
        }
    }
    Ok(s)
}

/// Runs `gvf-tools export-mcap`.
pub fn run(args: &ExportArgs) -> Result<()> {
    let t0 = Instant::now();
    let s = export(&args.inputs, &args.out, args.config.as_deref())?;
    let wall_s = t0.elapsed().as_secs_f64();
    for p in &s.empty {
        eprintln!(
            "gvf-tools: warning: {}: no LCM event in it (not an LCM event log?): skipped",
            p.display()
        );
    }
    for (p, bytes, regions) in &s.skipped {
        eprintln!(
            "gvf-tools: warning: {}: {bytes} bytes in {regions} damaged regions are not whole events: skipped",
            p.display()
        );
    }
    if s.foreign + s.undecodable > 0 {
        eprintln!(
            "gvf-tools: note: {} messages of foreign types and {} that do not decode are carried raw (base64)",
            s.foreign, s.undecodable
        );
    }
    let span_s = s.span_us.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-6);
    let size = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "export-mcap: {} messages over {span_s:.3} s of log -> {} ({:.1} MB) in {wall_s:.2} s ({:.0}x real time)",
        s.events,
        args.out.display(),
        size as f64 / 1e6,
        if wall_s > 0.0 { span_s / wall_s } else { 0.0 }
    );
    Ok(())
}
