//! The replay's first pass over its input log: the tick grid's anchor, what the log holds
//! (events per channel, damage with its byte offsets), and the check that it is a log the
//! daemon can replay at all, made before any output file is opened.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use msg_types::log::{LogEvent, LogReader, HEADER_LEN};
use msg_types::{AccCommand, LcmMessage};

use crate::config::Config;
use crate::error::DaemonError;
use crate::input::{ChannelClass, InputCounters, InputDecoder};

/// Distinct channel names the survey keeps counts for; the rest are summed as "others".
const MAX_CHANNELS: usize = 256;

/// Where the replay's tick grid starts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Anchor {
    /// Time of the first tick, µs.
    pub start_us: i64,
    /// Its tick number.
    pub tick: i64,
    /// Time of the last event of the log, µs.
    pub last_us: i64,
    /// Tick numbers of the log's `ACC_COMMAND`s, ascending (empty: no commands).
    pub ran_ticks: Vec<i64>,
}

impl Anchor {
    /// Whether tick `tick` ran in the recorded run (always, outside its commands' span).
    /// `cursor` walks `ran_ticks` as the replay's ticks ascend.
    pub fn ran(&self, tick: i64, cursor: &mut usize) -> bool {
        let (Some(&first), Some(&last)) = (self.ran_ticks.first(), self.ran_ticks.last()) else {
            return true;
        };
        if tick < first || tick > last {
            return true;
        }
        while self.ran_ticks.get(*cursor).is_some_and(|&t| t < tick) {
            *cursor += 1;
        }
        self.ran_ticks.get(*cursor) == Some(&tick)
    }
}

/// A stretch of bytes the log reader skipped as damage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Damage {
    /// Byte offset where it starts.
    pub offset: u64,
    /// Its length, bytes.
    pub bytes: u64,
}

/// What the first pass found in a log.
#[derive(Debug, Clone, Default)]
pub struct Survey {
    /// The tick grid (`None`: no input event and no `ACC_COMMAND`).
    pub anchor: Option<Anchor>,
    /// File length, bytes.
    pub file_bytes: u64,
    /// Intact events.
    pub events: u64,
    /// Events per channel name (at most `MAX_CHANNELS` names).
    pub channels: BTreeMap<String, u64>,
    /// Events on channels beyond the first `MAX_CHANNELS` names.
    pub other_channel_events: u64,
    /// Events on the configured input channels (sensor points, ego state).
    pub input_events: u64,
    /// Whether at least one of them decodes as its type.
    pub input_decodes: bool,
    /// Damaged stretches between intact events, in file order.
    pub damage: Vec<Damage>,
    /// The log ends inside an event: the offset of the torn tail.
    pub torn_tail: Option<Damage>,
}

impl Survey {
    /// `CH ×N, ...` of the channels found (most events first), for messages.
    pub fn channel_list(&self) -> String {
        let mut v: Vec<(&String, &u64)> = self.channels.iter().collect();
        v.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
        let mut s = v
            .iter()
            .take(8)
            .map(|(c, n)| format!("{c} ×{n}"))
            .collect::<Vec<_>>()
            .join(", ");
        let rest: u64 = v.iter().skip(8).map(|(_, n)| **n).sum::<u64>() + self.other_channel_events;
        if rest > 0 {
            s.push_str(&format!(", {rest} more on other channels"));
        }
        s
    }

    /// Refuse a log the daemon cannot replay: no intact event, no event on the configured
    /// input channels, or none of those that decodes.
    pub fn check(&self, path: &Path, config: &Config) -> Result<(), DaemonError> {
        let unusable = |what: String| DaemonError::UnusableInput {
            path: path.to_path_buf(),
            what,
        };
        let b = &config.bus;
        if self.events == 0 {
            return Err(unusable(format!(
                "no LCM event in its {} bytes: not an LCM event log, or empty",
                self.file_bytes
            )));
        }
        if self.input_events == 0 {
            return Err(unusable(format!(
                "no event on the input channels {} and {} (found {} events: {}); \
                 check bus.sensor_points_channel and bus.ego_state_channel",
                b.sensor_points_channel,
                b.ego_state_channel,
                self.events,
                self.channel_list()
            )));
        }
        if !self.input_decodes {
            return Err(unusable(format!(
                "none of its {} events on {} and {} decodes as point_cloud_t or ego_state_t \
                 (another message type or version on these channels?)",
                self.input_events, b.sensor_points_channel, b.ego_state_channel
            )));
        }
        Ok(())
    }

    /// Log the damage found (a warning each: the replay goes on without those bytes).
    pub fn warn_damage(&self, path: &Path) {
        if let Some(first) = self.damage.first() {
            let bytes: u64 = self.damage.iter().map(|d| d.bytes).sum();
            tracing::warn!(
                file = %path.display(),
                regions = self.damage.len(),
                bytes,
                first_offset = first.offset,
                "damaged log: skipped bytes that are not whole events; the replay resumes at \
                 the next whole event"
            );
        }
        if let Some(t) = self.torn_tail {
            tracing::warn!(
                file = %path.display(),
                offset = t.offset,
                bytes = t.bytes,
                "truncated log: it ends inside an event (a torn tail); replayed up to the last \
                 whole event"
            );
        }
    }
}

/// The first pass over the log at `path` (see the module docs).
pub fn survey(path: &Path, config: &Config) -> Result<Survey, DaemonError> {
    let open_err = |source| DaemonError::OpenInput {
        path: path.to_path_buf(),
        source,
    };
    let file_bytes = std::fs::metadata(path).map_err(open_err)?.len();
    let mut reader = LogReader::open(path).map_err(open_err)?;
    // Its own counters: the survey's decoding is not the replay's input.
    let decoder = InputDecoder::new(config, Arc::new(InputCounters::default()));
    let mut ev = LogEvent::default();
    let mut s = Survey {
        file_bytes,
        ..Survey::default()
    };
    let mut first_input: Option<i64> = None;
    let mut first_cmd: Option<(i64, i64)> = None;
    let mut ran_ticks = Vec::new();
    let mut last_us = i64::MIN;
    // Offset just past the last whole event, and the skipped bytes counted up to it.
    let mut consumed = 0u64;
    let mut skipped_before = 0u64;
    while reader.next_into(&mut ev).map_err(open_err)? {
        let skipped = reader.stats().skipped_bytes;
        if skipped > skipped_before {
            s.damage.push(Damage {
                offset: consumed,
                bytes: skipped - skipped_before,
            });
            consumed += skipped - skipped_before;
            skipped_before = skipped;
        }
        consumed += (HEADER_LEN + ev.channel.len() + ev.data.len()) as u64;
        s.events += 1;
        last_us = last_us.max(ev.utime);
        let known = s.channels.len();
        match s.channels.get_mut(&ev.channel) {
            Some(n) => *n += 1,
            None if known < MAX_CHANNELS => {
                s.channels.insert(ev.channel.clone(), 1);
            }
            None => s.other_channel_events += 1,
        }
        if ev.channel == config.bus.acc_command_channel {
            if let Ok(cmd) = AccCommand::decode(&ev.data) {
                first_cmd.get_or_insert((cmd.utime, cmd.tick));
                ran_ticks.push(cmd.tick);
            }
        }
        let class = decoder.classify(&ev.channel);
        if matches!(class, ChannelClass::SensorPoints | ChannelClass::EgoState) {
            s.input_events += 1;
            first_input.get_or_insert(ev.utime);
            if !s.input_decodes {
                s.input_decodes = decoder.decode_input(class, &ev.data, ev.utime).is_some();
            }
        }
    }
    let skipped = reader.stats().skipped_bytes;
    if skipped > skipped_before {
        s.torn_tail = Some(Damage {
            offset: consumed,
            bytes: skipped - skipped_before,
        });
    }
    s.anchor = match (first_cmd, first_input) {
        (Some((start_us, tick)), _) => {
            ran_ticks.sort_unstable();
            ran_ticks.dedup();
            Some(Anchor {
                start_us,
                tick,
                last_us,
                ran_ticks,
            })
        }
        (None, Some(start_us)) => Some(Anchor {
            start_us,
            tick: 0,
            last_us,
            ran_ticks,
        }),
        (None, None) => None,
    };
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_recorded_ticks_run_inside_the_commands_span() {
        let a = Anchor {
            start_us: 0,
            tick: 5,
            last_us: 0,
            ran_ticks: vec![5, 6, 8, 9],
        };
        let mut cursor = 0;
        let ran: Vec<i64> = (3..12).filter(|&t| a.ran(t, &mut cursor)).collect();
        assert_eq!(ran, vec![3, 4, 5, 6, 8, 9, 10, 11]);
        let none = Anchor {
            ran_ticks: vec![],
            ..a
        };
        assert!((0..4).all(|t| none.ran(t, &mut 0)));
    }
}
