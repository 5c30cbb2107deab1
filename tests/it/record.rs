//! The run's record (`gvf-safetyd run --record FILE`) as a flight recorder, against the real
//! binary on `udpm://` inside private network namespaces: a daemon killed with SIGKILL leaves
//! every event older than `record.flush_interval_ms` plus one tick in its record, and the record
//! replays; a record cut at any byte reads up to its last whole event with the project's reader,
//! Python's `lcm.EventLog` and `lcm-logplayer`, and replays with a warning naming the torn offset.

use std::collections::HashSet;
use std::ffi::OsStr;
use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use gvf_tests::{in_netns, lcm_tool_variants, run_with_timeout, unhex, Bus, PythonPeer, TempDir};
use msg_types::log::{LogEvent, LogReader, HEADER_LEN};
use msg_types::LcmMessage;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::daemon::{differing_keys, outputs_by_tick, read_log, replay_status};
use crate::reliability::{
    base_config, cruising_ego, model_cards, output_bus, radar_cloud, wait_ticking, write_config,
    Daemon, PERIOD_US,
};

/// The record's flush interval in these tests (the default).
const FLUSH_INTERVAL_MS: u64 = 100;
/// What the writer thread and the test's own bus handling may add on a loaded 2-core machine
/// beyond the flush interval and one tick (the writer is an ordinary thread, not real-time).
const SCHEDULING_SLACK_MS: u64 = 50;
/// SIGKILL runs, each at its own moment.
const KILL_RUNS: usize = 5;

/// One event seen by the test: when, on which channel, which bytes.
struct Seen {
    at: Instant,
    channel: String,
    data: Vec<u8>,
}

/// What a fed run left: the inputs the test published and the outputs it heard.
struct Fed {
    inputs: Vec<Seen>,
    outputs: Vec<Seen>,
}

fn epoch_us() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .expect("after the epoch")
        .as_micros() as i64
}

/// The vehicle's inputs at `utime`, encoded: an ego state and both radars (a car 30 m ahead).
fn inputs_at(utime: i64) -> [(&'static str, Vec<u8>); 3] {
    [
        ("EGO_STATE", cruising_ego(utime).encode()),
        ("SENSOR_POINTS", radar_cloud("radar_front", utime).encode()),
        ("SENSOR_POINTS", radar_cloud("radar_rear", utime).encode()),
    ]
}

/// `gvf-safetyd run --config CONFIG --record RECORD`, once it ticks, and a bus hearing its
/// outputs.
fn start_recording(config: &Path, record: &Path) -> (Bus, Daemon) {
    let mut bus = output_bus();
    let mut d = Daemon::start_with(config, &[OsStr::new("--record"), record.as_os_str()]);
    wait_ticking(&mut bus, &mut d);
    (bus, d)
}

/// Feed the running daemon at 20 Hz for `feed`, listening to its outputs on `bus`.
fn feed(bus: &mut Bus, feed: Duration) -> Fed {
    let mut fed = Fed {
        inputs: Vec::new(),
        outputs: Vec::new(),
    };
    bus.inbox.borrow_mut().clear();
    let start = Instant::now();
    let mut next = start;
    while start.elapsed() < feed {
        if Instant::now() >= next {
            for (channel, data) in inputs_at(epoch_us()) {
                bus.publish(channel, &data);
                fed.inputs.push(Seen {
                    at: Instant::now(),
                    channel: channel.into(),
                    data,
                });
            }
            next += Duration::from_micros(PERIOD_US as u64);
        }
        // Small slices: an output's arrival is stamped at most 2 ms late.
        bus.handle_for(Duration::from_millis(2));
        let now = Instant::now();
        for (channel, data) in bus.inbox.borrow_mut().drain(..) {
            fed.outputs.push(Seen {
                at: now,
                channel,
                data,
            });
        }
    }
    fed
}

/// Byte offset just past the last whole event, read with the project's reader.
fn whole_bytes(events: &[LogEvent]) -> u64 {
    events
        .iter()
        .map(|e| (HEADER_LEN + e.channel.len() + e.data.len()) as u64)
        .sum()
}

/// Replay `record` and check it: exit 0, a torn tail named by its offset, and every output of
/// the record reproduced byte for byte.
fn check_replays(record: &Path, config: &Path, dir: &TempDir, what: &str) {
    let mut r = LogReader::open(record).unwrap();
    let events: Vec<LogEvent> = r.by_ref().map(|e| e.expect("read")).collect();
    let stats = r.stats();
    let resim = dir.join("resim.lcmlog");
    let (code, stderr) = replay_status(record, &resim, config);
    assert_eq!(code, Some(0), "{what}: replay failed: {stderr}");
    let torn_at = format!("offset={}", whole_bytes(&events));
    if stats.skipped_bytes > 0 {
        assert!(
            stderr.contains("truncated log") && stderr.contains(&torn_at),
            "{what}: the replay does not name the torn tail at {torn_at}: {stderr}"
        );
    } else {
        assert!(!stderr.contains("truncated log"), "{what}: {stderr}");
    }
    let recorded = outputs_by_tick(&events);
    let again = outputs_by_tick(&read_log(&resim));
    assert!(!recorded.is_empty(), "{what}: no output in the record");
    let differing = differing_keys(&recorded, &again);
    assert!(
        differing.is_empty(),
        "{what}: the replay differs from the record at {differing:?}"
    );
}

#[test]
fn a_record_survives_sigkill_up_to_the_flush_interval() {
    let _g = gvf_tests::heavy();
    in_netns(
        module_path!(),
        "a_record_survives_sigkill_up_to_the_flush_interval",
        || {
            let dir = TempDir::new("record-kill");
            let cards = model_cards(&dir.join("models"));
            let mut cfg = base_config(&dir, &cards);
            cfg.record.flush_interval_ms = FLUSH_INTERVAL_MS;
            let config = write_config(&dir, "gvf.toml", &cfg);
            let bound = Duration::from_millis(FLUSH_INTERVAL_MS + SCHEDULING_SLACK_MS)
                + Duration::from_micros(PERIOD_US as u64);
            let mut rng = StdRng::seed_from_u64(29);
            let mut report = Vec::new();
            for run in 0..KILL_RUNS {
                let kill_after = Duration::from_millis(rng.random_range(800..3000));
                let record = dir.join(format!("record-{run}.lcmlog"));
                let (mut bus, d) = start_recording(&config, &record);
                let fed = feed(&mut bus, kill_after);
                let killed_at = Instant::now();
                let stopped = d.stop(libc::SIGKILL);
                assert_eq!(
                    std::os::unix::process::ExitStatusExt::signal(&stopped.status),
                    Some(libc::SIGKILL),
                    "run {run}: {}",
                    stopped.stderr
                );

                let mut r = LogReader::open(&record).unwrap();
                let events: Vec<LogEvent> = r.by_ref().map(|e| e.expect("read")).collect();
                let torn = r.stats().skipped_bytes;
                let have: HashSet<(&str, &[u8])> = events
                    .iter()
                    .map(|e| (e.channel.as_str(), &e.data[..]))
                    .collect();
                // Lost: outputs the bus carried and inputs published a tick or more before the
                // kill (some tick took them) that the record does not hold.
                let tick = Duration::from_micros(PERIOD_US as u64);
                let missing: Vec<&Seen> = fed
                    .outputs
                    .iter()
                    .chain(
                        fed.inputs
                            .iter()
                            .filter(|s| killed_at.duration_since(s.at) >= tick),
                    )
                    .filter(|s| !have.contains(&(s.channel.as_str(), &s.data[..])))
                    .collect();
                let oldest_missing = missing
                    .iter()
                    .map(|s| killed_at.duration_since(s.at))
                    .max()
                    .unwrap_or_default();
                eprintln!(
                    "run {run}: SIGKILL after {kill_after:?} of feeding: {} events in the record \
                     ({} bytes, torn tail {torn} bytes); {} inputs published, {} outputs heard; \
                     lost {} (the oldest {oldest_missing:?} before the kill)",
                    events.len(),
                    std::fs::metadata(&record).unwrap().len(),
                    fed.inputs.len(),
                    fed.outputs.len(),
                    missing.len()
                );
                assert!(fed.outputs.len() >= 20, "run {run}: too few outputs heard");
                assert!(
                    oldest_missing <= bound,
                    "run {run}: an event {oldest_missing:?} older than the kill is not in the \
                     record (bound {bound:?})"
                );
                check_replays(&record, &config, &dir, &format!("run {run}"));
                report.push((missing.len(), oldest_missing));
            }
            let max_lost = report.iter().map(|r| r.0).max().unwrap_or(0);
            let max_age = report.iter().map(|r| r.1).max().unwrap_or_default();
            eprintln!(
                "{KILL_RUNS} SIGKILL runs: events lost per kill {:?}, max {max_lost}; the oldest \
                 lost event {max_age:?} before its kill",
                report.iter().map(|r| r.0).collect::<Vec<_>>()
            );
        },
    );
}

/// Events of a log read by Python's `lcm.EventLog` (`lcm_peer.py read-log`): (channel, data).
fn python_events(peer: &PythonPeer, log: &Path) -> Vec<(String, Vec<u8>)> {
    peer.run(&["read-log", log.to_str().expect("utf-8 path")])
        .iter()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("read-log JSON");
            (
                v["channel"].as_str().expect("channel").to_string(),
                unhex(v["data"].as_str().expect("data")),
            )
        })
        .collect()
}

/// Events `lcm-logplayer -v` plays from `log` (onto `memq://`, inside its own process): one
/// `(channel, size)` per line it prints.
fn logplayer_events(tool: &Path, log: &Path) -> Vec<(String, usize)> {
    let mut c = std::process::Command::new(tool);
    c.args(["-v", "-s", "1000", "-l", "memq://"]).arg(log);
    let out = run_with_timeout(c, Duration::from_secs(60));
    assert!(
        out.status.success(),
        "{} {}: {:?} {}",
        tool.display(),
        log.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let rest = l.split_once(" Channel ")?.1;
            let (channel, size) = rest.split_once(" size ")?;
            Some((channel.trim().to_string(), size.trim().parse().ok()?))
        })
        .collect()
}

#[test]
fn a_record_cut_at_any_byte_reads_and_replays_up_to_its_last_whole_event() {
    let _g = gvf_tests::heavy();
    in_netns(
        module_path!(),
        "a_record_cut_at_any_byte_reads_and_replays_up_to_its_last_whole_event",
        || {
            let dir = TempDir::new("record-cut");
            let cards = model_cards(&dir.join("models"));
            let cfg = base_config(&dir, &cards);
            let config = write_config(&dir, "gvf.toml", &cfg);
            // A whole record: a run fed for 2 s and stopped with SIGTERM.
            let record = dir.join("record.lcmlog");
            let (mut bus, d) = start_recording(&config, &record);
            feed(&mut bus, Duration::from_secs(2));
            let stopped = d.stop(libc::SIGTERM);
            assert!(stopped.status.success(), "{}", stopped.stderr);
            let bytes = std::fs::read(&record).unwrap();
            let events = read_log(&record);
            // Where each event starts, and the end of the first ACC_COMMAND (a cut before it
            // leaves no tick to replay).
            let mut starts = vec![0u64];
            for e in &events {
                let end =
                    starts.last().unwrap() + (HEADER_LEN + e.channel.len() + e.data.len()) as u64;
                starts.push(end);
            }
            assert_eq!(
                *starts.last().unwrap(),
                bytes.len() as u64,
                "the whole record reads"
            );
            let first_cmd = events
                .iter()
                .position(|e| e.channel == "ACC_COMMAND")
                .expect("an ACC_COMMAND in the record");
            // Inside every part of an event (sync word, header, channel name, data) of a cloud
            // in the middle, at an event boundary, one byte short of the end, and at random.
            let cloud = (events.len() / 2..events.len())
                .find(|&i| events[i].channel == "SENSOR_POINTS")
                .expect("a cloud in the second half");
            let s = starts[cloud];
            let mut cuts = vec![
                s,
                s + 1,
                s + 4,
                s + 20,
                s + HEADER_LEN as u64,
                s + HEADER_LEN as u64 + 3,
                s + HEADER_LEN as u64 + events[cloud].channel.len() as u64 + 9,
                starts[cloud + 1] - 1,
                bytes.len() as u64 - 1,
            ];
            // Random cuts keep at least one output and one input (a record cut before its first
            // input has nothing to replay and is refused; the daemon may publish its start-up
            // tick before the first input arrives).
            let first_input = events
                .iter()
                .position(|e| e.channel == "SENSOR_POINTS" || e.channel == "EGO_STATE")
                .expect("an input in the record");
            let from = starts[first_cmd.max(first_input) + 1];
            let mut rng = StdRng::seed_from_u64(7);
            for _ in 0..6 {
                cuts.push(rng.random_range(from..bytes.len() as u64));
            }
            let peer = PythonPeer::new();
            let players = lcm_tool_variants("lcm-logplayer");
            for cut in cuts {
                let what = format!("cut at byte {cut} of {}", bytes.len());
                let path = dir.join("cut.lcmlog");
                std::fs::write(&path, &bytes[..cut as usize]).unwrap();
                let whole = starts.partition_point(|&b| b <= cut) - 1;
                let want: Vec<(String, Vec<u8>)> = events[..whole]
                    .iter()
                    .map(|e| (e.channel.clone(), e.data.clone()))
                    .collect();
                // The project's reader: the whole events, the rest counted as skipped.
                let mut r = LogReader::open(&path).unwrap();
                let got: Vec<(String, Vec<u8>)> = r
                    .by_ref()
                    .map(|e| e.expect("read"))
                    .map(|e| (e.channel, e.data))
                    .collect();
                assert!(got == want, "{what}: the Rust reader read other events");
                assert_eq!(r.stats().skipped_bytes, cut - starts[whole], "{what}");
                // Python's lcm.EventLog.
                assert!(
                    python_events(&peer, &path) == want,
                    "{what}: lcm.EventLog read other events"
                );
                // lcm-logplayer, each installed one.
                let sizes: Vec<(String, usize)> =
                    want.iter().map(|(c, d)| (c.clone(), d.len())).collect();
                for tool in &players {
                    assert_eq!(
                        logplayer_events(tool, &path),
                        sizes,
                        "{what}: {} played other events",
                        tool.display()
                    );
                }
                check_replays(&path, &config, &dir, &what);
                eprintln!(
                    "{what}: {whole} whole events read by all readers, {} torn bytes; replayed",
                    cut - starts[whole]
                );
            }
        },
    );
}
