//! Interop of `msg_types` with stock LCM: fingerprints and byte-identical encodings against
//! lcm-gen's Python classes; in private network namespaces, a Python peer (pip `lcm`)
//! publishing inputs to Rust and receiving outputs from Rust, `lcm-logger` recording a Rust
//! publisher, `lcm-logplayer` playing a Rust-written log; and event logs exchanged with
//! Python's `lcm.EventLog`. Peer: `tests/peer/lcm_peer.py`.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

use gvf_tests::*;
use msg_types::log::{LogEvent, LogReader, LogWriter};
use msg_types::sample::{Sample, Sampler, SeededSampler};
use msg_types::test_types::KitchenSink;
use msg_types::*;
use serde_json::Value;

const TIMEOUT: Duration = Duration::from_secs(30);

type Py = PythonPeer;

/// The short LCM name (`point_cloud_t`) of a type.
fn short_name<M: LcmMessage>() -> &'static str {
    short_type_name::<M>()
}

fn json(s: &str) -> Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("bad JSON {s:?}: {e}"))
}

/// A message described for the Python peer.
struct Described {
    channel: &'static str,
    type_name: &'static str,
    fields: String,
    bytes: Vec<u8>,
}

fn describe<M: LcmMessage>(channel: &'static str, m: &M) -> Described {
    Described {
        channel,
        type_name: short_name::<M>(),
        fields: m.to_json(),
        bytes: m.encode(),
    }
}

/// `count` random messages of `M`: the default (all empty), then a mix of sizes up to
/// `max_len` array elements.
fn random_messages<M: LcmMessage + Sample>(seed: u64, count: usize, max_len: usize) -> Vec<M> {
    let mut v = vec![M::default()];
    for i in 0..count {
        let cap = match i % 4 {
            0 => 0,
            1 => 3,
            2 => max_len / 10,
            _ => max_len,
        };
        v.push(M::sample(
            &mut SeededSampler::new(seed.wrapping_add(i as u64)).with_max_len(cap),
        ));
    }
    v
}

fn all_types_described(seed: u64, per_type: usize, max_len: usize) -> Vec<Described> {
    let mut v = Vec::new();
    v.extend(
        random_messages::<PointCloud>(seed, per_type, max_len)
            .iter()
            .map(|m| describe(channels::SENSOR_POINTS, m)),
    );
    v.extend(
        random_messages::<EgoState>(seed + 1, per_type, max_len)
            .iter()
            .map(|m| describe(channels::EGO_STATE, m)),
    );
    v.extend(
        random_messages::<AccCommand>(seed + 2, per_type, max_len)
            .iter()
            .map(|m| describe(channels::ACC_COMMAND, m)),
    );
    v.extend(
        random_messages::<SafetyState>(seed + 3, per_type, max_len.min(127))
            .iter()
            .map(|m| describe(channels::SAFETY_STATE, m)),
    );
    v.extend(
        random_messages::<RearAlert>(seed + 4, per_type, max_len)
            .iter()
            .map(|m| describe(channels::REAR_ALERT, m)),
    );
    v.extend(
        random_messages::<MonitorStats>(seed + 5, per_type, max_len)
            .iter()
            .map(|m| describe(channels::SAFETY_MONITOR_STATS, m)),
    );
    v.extend(
        random_messages::<SimTruth>(seed + 6, per_type, max_len)
            .iter()
            .map(|m| describe(channels::SIM_TRUTH, m)),
    );
    v.extend(
        random_messages::<GvfQuality>(seed + 7, per_type, max_len)
            .iter()
            .map(|m| describe(channels::GVF_QUALITY, m)),
    );
    v
}

fn publish_lines(msgs: &[Described]) -> Vec<String> {
    msgs.iter()
        .map(|d| {
            format!(
                r#"{{"channel":"{}","type":"{}","fields":{}}}"#,
                d.channel, d.type_name, d.fields
            )
        })
        .collect()
}

#[test]
fn peer_message_line_matches_the_test_format() {
    let m = PointCloud {
        sensor_id: "a\"b".into(),
        ..Default::default()
    };
    let line = peer_message_line(channels::SENSOR_POINTS, &m);
    assert_eq!(
        line,
        publish_lines(&[describe(channels::SENSOR_POINTS, &m)])[0]
    );
    assert_eq!(json(&line)["fields"]["sensor_id"], "a\"b");
}

#[test]
fn fingerprints_match_lcm_gen() {
    let py = Py::new();
    let out = py.run(&["fingerprints"]);
    let got = json(&out[0]);
    let got = got.as_object().expect("object");
    let mut want: Vec<(&str, u64)> = ALL_TYPES.to_vec();
    want.push((KitchenSink::TYPE_NAME, KitchenSink::FINGERPRINT));
    assert_eq!(
        got.len(),
        want.len(),
        "lcm-gen made {} types: {got:?}",
        got.len()
    );
    for (name, fp) in &want {
        let py_fp = got
            .get(*name)
            .and_then(Value::as_str)
            .unwrap_or_else(|| panic!("lcm-gen has no {name}"));
        assert_eq!(py_fp, format!("{fp:016x}"), "fingerprint of {name}");
    }
}

#[test]
fn encodings_match_lcm_gen_python() {
    let py = Py::new();
    let dir = TempDir::new("encode-check");
    let mut msgs = all_types_described(1000, 24, 3000);
    // The largest messages: a 20,000-point cloud (400 KB) and every horizon slot used.
    let mut big = PointCloud::sample(&mut SeededSampler::new(5).with_max_len(0));
    big.num_points = 20_000;
    for (i, v) in [
        &mut big.x,
        &mut big.y,
        &mut big.z,
        &mut big.intensity,
        &mut big.radial_velocity,
    ]
    .into_iter()
    .enumerate()
    {
        *v = (0..20_000)
            .map(|k| (k as f32 * 0.37 + i as f32).sin() * 80.0)
            .collect();
    }
    msgs.push(describe(channels::SENSOR_POINTS, &big));
    let mut full = SafetyState::sample(&mut SeededSampler::new(6).with_max_len(0));
    full.num_horizons = 127;
    full.gammas = (0..127).map(|k| 1.0 - 1.0 / (k as f32 + 2.0)).collect();
    full.front_predictions = full.gammas.iter().map(|g| g * 0.5).collect();
    full.rear_predictions = full.gammas.iter().map(|g| -g).collect();
    msgs.push(describe(channels::SAFETY_STATE, &full));
    // Every construct the generator supports (all primitives, fixed and variable arrays).
    msgs.extend(
        random_messages::<KitchenSink>(3000, 40, 300)
            .iter()
            .map(|m| describe("GVF_TEST", m)),
    );
    let lines: Vec<String> = msgs
        .iter()
        .map(|d| {
            format!(
                r#"{{"type":"{}","fields":{},"hex":"{}"}}"#,
                d.type_name,
                d.fields,
                hex(&d.bytes)
            )
        })
        .collect();
    let path = dir.join("msgs.jsonl");
    write_lines(&path, &lines);
    let out = py.run(&["encode-check", path.to_str().expect("utf-8 path")]);
    assert_eq!(out.len(), msgs.len(), "one answer per message");
    let mut large = 0;
    for (d, line) in msgs.iter().zip(&out) {
        let v = json(line);
        let py_hex = v["hex"].as_str().expect("hex");
        assert!(
            py_hex == hex(&d.bytes),
            "{} encodes differently in Python:\n fields {}\n rust   {}\n python {py_hex}",
            d.type_name,
            d.fields,
            hex(&d.bytes)
        );
        assert_eq!(
            v["decoded_equal"],
            Value::Bool(true),
            "Python decoded Rust's {} to other values: {}",
            d.type_name,
            d.fields
        );
        if d.bytes.len() > 20_000 {
            large += 1;
        }
    }
    assert!(large >= 3, "too few large messages ({large})");
}

/// Lines of `lcm_peer.py read-log` parsed to events.
fn py_events(lines: &[String]) -> Vec<LogEvent> {
    lines
        .iter()
        .map(|l| {
            let v = json(l);
            LogEvent {
                event_number: v["eventnum"].as_i64().expect("eventnum"),
                utime: v["timestamp"].as_i64().expect("timestamp"),
                channel: v["channel"].as_str().expect("channel").to_string(),
                data: unhex(v["data"].as_str().expect("data")),
            }
        })
        .collect()
}

fn write_rust_log(path: &Path, msgs: &[Described], t0: i64, dt: i64) -> Vec<LogEvent> {
    let mut w = LogWriter::create(path).expect("create log");
    let mut evs = Vec::new();
    for (i, d) in msgs.iter().enumerate() {
        let utime = t0 + i as i64 * dt;
        let n = w
            .write_event(utime, d.channel, &d.bytes)
            .expect("write event");
        evs.push(LogEvent {
            event_number: n,
            utime,
            channel: d.channel.to_string(),
            data: d.bytes.clone(),
        });
    }
    w.flush().expect("flush");
    evs
}

#[test]
fn python_eventlog_reads_rust_log() {
    let py = Py::new();
    let dir = TempDir::new("pylog");
    let path = dir.join("rust.lcmlog");
    let evs = write_rust_log(
        &path,
        &all_types_described(77, 3, 500),
        1_700_000_000_000_000,
        50_000,
    );
    let got = py_events(&py.run(&["read-log", path.to_str().expect("utf-8")]));
    assert_eq!(got, evs);
}

#[test]
fn rust_reads_python_eventlog() {
    let py = Py::new();
    let dir = TempDir::new("pylog2");
    let path = dir.join("py.lcmlog");
    let want = py_events(&py.run(&["write-log", path.to_str().expect("utf-8"), "25"]));
    assert_eq!(want.len(), 25);
    let mut r = LogReader::open(&path).expect("open");
    let got: Vec<LogEvent> = r.by_ref().map(|e| e.expect("read")).collect();
    assert_eq!(got, want);
    assert_eq!(r.stats().skipped_bytes, 0);
    for (i, e) in got.iter().enumerate() {
        let m: EgoState = e.decode().expect("decodes");
        assert_eq!(m.utime, e.utime);
        assert_eq!(m.speed_mps, 10.0 + i as f64 / 8.0);
    }
}

/// Input messages small enough for one loopback datagram burst each (< 64 KB).
fn input_messages() -> Vec<Described> {
    let mut v = Vec::new();
    for m in random_messages::<PointCloud>(500, 12, 1500) {
        v.push(describe(channels::SENSOR_POINTS, &m));
    }
    for m in random_messages::<EgoState>(600, 12, 0) {
        v.push(describe(channels::EGO_STATE, &m));
    }
    v
}

fn output_messages() -> Vec<Described> {
    let mut v = Vec::new();
    v.extend(
        random_messages::<AccCommand>(700, 8, 0)
            .iter()
            .map(|m| describe(channels::ACC_COMMAND, m)),
    );
    v.extend(
        random_messages::<SafetyState>(701, 8, 127)
            .iter()
            .map(|m| describe(channels::SAFETY_STATE, m)),
    );
    v.extend(
        random_messages::<RearAlert>(702, 8, 0)
            .iter()
            .map(|m| describe(channels::REAR_ALERT, m)),
    );
    v.extend(
        random_messages::<MonitorStats>(703, 8, 0)
            .iter()
            .map(|m| describe(channels::SAFETY_MONITOR_STATS, m)),
    );
    v.extend(
        random_messages::<SimTruth>(704, 8, 0)
            .iter()
            .map(|m| describe(channels::SIM_TRUTH, m)),
    );
    v.extend(
        random_messages::<GvfQuality>(705, 8, 40)
            .iter()
            .map(|m| describe(channels::GVF_QUALITY, m)),
    );
    v
}

/// Groups (channel, bytes) by channel, keeping order within each channel.
fn by_channel(
    items: impl IntoIterator<Item = (String, Vec<u8>)>,
) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut m: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for (c, d) in items {
        m.entry(c).or_default().push(d);
    }
    m
}

fn check_decodes_exactly(channel: &str, data: &[u8], want: &[u8]) {
    macro_rules! check {
        ($t:ty) => {{
            let got = <$t>::decode(data)
                .unwrap_or_else(|e| panic!("{channel}: Rust cannot decode Python's message: {e}"));
            let want = <$t>::decode(want).expect("own encoding decodes");
            assert_eq!(got, want, "{channel}");
        }};
    }
    match channel {
        channels::SENSOR_POINTS => check!(PointCloud),
        channels::EGO_STATE => check!(EgoState),
        other => panic!("unexpected channel {other}"),
    }
    assert_eq!(data, want, "{channel}: bytes differ");
}

#[test]
fn python_publishes_inputs_rust_decodes() {
    in_netns(
        module_path!(),
        "python_publishes_inputs_rust_decodes",
        || {
            let py = Py::new();
            let dir = TempDir::new("py-pub");
            let msgs = input_messages();
            let path = dir.join("inputs.jsonl");
            write_lines(&path, &publish_lines(&msgs));
            let mut bus = Bus::new();
            bus.subscribe(channels::SENSOR_POINTS);
            bus.subscribe(channels::EGO_STATE);
            // Subscribed before the publisher starts: nothing can be missed.
            let mut cmd = py.command(&["publish", path.to_str().expect("utf-8")]);
            cmd.stdout(Stdio::null());
            let mut publisher = ChildGuard::spawn(cmd);
            let all = bus.handle_until_count(msgs.len(), TIMEOUT);
            let status = publisher.wait_timeout(TIMEOUT).expect("publisher exits");
            assert!(status.success(), "python publisher failed: {status:?}");
            assert!(
                all,
                "received {} of {} messages",
                bus.inbox.borrow().len(),
                msgs.len()
            );
            let got = by_channel(bus.inbox.borrow().iter().cloned());
            let want = by_channel(
                msgs.iter()
                    .map(|d| (d.channel.to_string(), d.bytes.clone())),
            );
            assert_eq!(
                got.keys().collect::<Vec<_>>(),
                want.keys().collect::<Vec<_>>()
            );
            for (ch, w) in &want {
                let g = &got[ch];
                assert_eq!(g.len(), w.len(), "{ch}");
                for (gd, wd) in g.iter().zip(w) {
                    check_decodes_exactly(ch, gd, wd);
                }
            }
        },
    );
}

#[test]
fn rust_publishes_outputs_python_decodes() {
    in_netns(
        module_path!(),
        "rust_publishes_outputs_python_decodes",
        || {
            let py = Py::new();
            let dir = TempDir::new("py-sub");
            let msgs = output_messages();
            let out_path = dir.join("received.jsonl");
            let count = msgs.len().to_string();
            let mut args = vec![
                "subscribe",
                out_path.to_str().expect("utf-8"),
                count.as_str(),
            ];
            let chans = [
                channels::ACC_COMMAND,
                channels::SAFETY_STATE,
                channels::REAR_ALERT,
                channels::SAFETY_MONITOR_STATS,
                channels::SIM_TRUTH,
                channels::GVF_QUALITY,
            ];
            args.extend(chans);
            let mut cmd = py.command(&args);
            cmd.stdout(Stdio::piped());
            let mut sub = ChildGuard::spawn(cmd);
            let lines = sub.stdout_lines();
            wait_for_line(&lines, TIMEOUT, |l| l == "READY")
                .unwrap_or_else(|seen| panic!("python subscriber never got ready: {seen:?}"));
            let mut bus = Bus::new();
            for d in &msgs {
                bus.publish(d.channel, &d.bytes);
                std::thread::sleep(Duration::from_millis(1)); // pacing, not synchronisation
            }
            let status = sub.wait_timeout(TIMEOUT).expect("subscriber exits");
            assert!(
                status.success(),
                "python subscriber got fewer than {} messages ({status:?})",
                msgs.len()
            );
            let text = std::fs::read_to_string(&out_path).expect("subscriber output");
            let got: Vec<Value> = text.lines().map(json).collect();
            assert_eq!(got.len(), msgs.len());
            let mut want_by: BTreeMap<&str, Vec<&Described>> = BTreeMap::new();
            for d in &msgs {
                want_by.entry(d.channel).or_default().push(d);
            }
            let mut got_by: BTreeMap<String, Vec<&Value>> = BTreeMap::new();
            for g in &got {
                got_by
                    .entry(g["channel"].as_str().expect("channel").to_string())
                    .or_default()
                    .push(g);
            }
            for (ch, w) in &want_by {
                let g = got_by.get(*ch).unwrap_or_else(|| panic!("nothing on {ch}"));
                assert_eq!(g.len(), w.len(), "{ch}");
                for (gv, wd) in g.iter().zip(w) {
                    assert_eq!(
                        gv["type"].as_str(),
                        Some(wd.type_name),
                        "{ch}: Python did not recognise the fingerprint"
                    );
                    assert_eq!(
                        gv["data"].as_str().map(unhex).as_deref(),
                        Some(&wd.bytes[..]),
                        "{ch}: bytes changed on the bus"
                    );
                    assert_eq!(
                        gv["fields"],
                        json(&wd.fields),
                        "{ch}: Python decoded other values"
                    );
                }
            }
        },
    );
}

/// Events of `path` (read with the Rust reader) once it has one on `channel`.
fn log_has(path: &Path, channel: &str) -> bool {
    LogReader::open(path)
        .map(|r| r.filter_map(Result::ok).any(|e| e.channel == channel))
        .unwrap_or(false)
}

#[test]
fn lcm_logger_records_rust_publisher() {
    in_netns(module_path!(), "lcm_logger_records_rust_publisher", || {
        let mut bus = Bus::new();
        for (k, tool) in lcm_tool_variants("lcm-logger").into_iter().enumerate() {
            logger_records(&mut bus, &tool, 900 + k as u64);
        }
    });
}

/// `tool` (an lcm-logger) records what `bus` publishes, byte for byte.
fn logger_records(bus: &mut Bus, tool: &Path, seed: u64) {
    let dir = TempDir::new("logger");
    let path = dir.join("logger.lcmlog");
    let mut cmd = std::process::Command::new(tool);
    cmd.args(["-f", "-q", "--flush-interval=10"])
        .arg(&path)
        .stdout(Stdio::null());
    let mut logger = ChildGuard::spawn(cmd);
    let what = tool.display();
    // Handshake: publish probes until the logger has written one.
    let ready = poll_until(TIMEOUT, Duration::from_millis(20), || {
        bus.publish("GVF_PROBE", b"probe");
        log_has(&path, "GVF_PROBE")
    });
    assert!(ready, "{what} never logged a probe");
    let msgs = all_types_described(seed, 4, 1000);
    for d in &msgs {
        bus.publish(d.channel, &d.bytes);
        std::thread::sleep(Duration::from_millis(1));
    }
    let done = poll_until(TIMEOUT, Duration::from_millis(20), || {
        bus.publish("GVF_END", b"end");
        log_has(&path, "GVF_END")
    });
    assert!(done, "{what} never logged the end marker");
    logger.signal(libc::SIGINT);
    assert!(
        logger.wait_timeout(TIMEOUT).is_some(),
        "{what} did not stop on SIGINT"
    );
    // Let the bus drain the probes and markers it looped back to itself (none subscribed).
    bus.handle_for(Duration::from_millis(1));

    let mut r = LogReader::open(&path).expect("open logger's file");
    let evs: Vec<LogEvent> = r.by_ref().map(|e| e.expect("read")).collect();
    assert_eq!(r.stats().skipped_bytes, 0, "damage in {what}'s file");
    for (i, e) in evs.iter().enumerate() {
        assert_eq!(e.event_number, i as i64, "{what} numbers events from 0");
    }
    assert!(
        evs.windows(2).all(|w| w[0].utime <= w[1].utime),
        "utimes go backwards"
    );
    let got: Vec<(String, Vec<u8>)> = evs
        .into_iter()
        .filter(|e| e.channel != "GVF_PROBE" && e.channel != "GVF_END")
        .map(|e| (e.channel, e.data))
        .collect();
    let want: Vec<(String, Vec<u8>)> = msgs
        .iter()
        .map(|d| (d.channel.to_string(), d.bytes.clone()))
        .collect();
    assert_eq!(got.len(), want.len(), "{what}");
    assert!(got == want, "{what}'s file differs from what was published");
}

#[test]
fn lcm_logplayer_plays_rust_log() {
    in_netns(module_path!(), "lcm_logplayer_plays_rust_log", || {
        let dir = TempDir::new("player");
        let path = dir.join("rust.lcmlog");
        let msgs = all_types_described(1234, 4, 1000);
        // 2 ms apart: the whole log plays in a fraction of a second.
        let evs = write_rust_log(&path, &msgs, 1_700_000_000_000_000, 2_000);
        let want: Vec<(String, Vec<u8>)> = evs.into_iter().map(|e| (e.channel, e.data)).collect();
        let mut bus = Bus::new();
        for (ch, _) in channels::ALL {
            bus.subscribe(ch);
        }
        for tool in lcm_tool_variants("lcm-logplayer") {
            let what = tool.display().to_string();
            bus.inbox.borrow_mut().clear();
            let mut cmd = std::process::Command::new(&tool);
            cmd.arg(&path).stdout(Stdio::null());
            let mut player = ChildGuard::spawn(cmd);
            let all = bus.handle_until_count(want.len(), TIMEOUT);
            let status = player
                .wait_timeout(TIMEOUT)
                .unwrap_or_else(|| panic!("{what} does not exit at the end of the log"));
            assert!(status.success(), "{what} failed: {status:?}");
            assert!(
                all,
                "received {} of {} events played by {what}",
                bus.inbox.borrow().len(),
                want.len()
            );
            let got = bus.inbox.borrow().clone();
            assert!(got == want, "events played by {what} differ from the log");
        }
    });
}

/// Clouds that LCM must fragment (100 KB to 1.2 MB) arrive whole with a larger socket
/// receive buffer (the daemon's recommended URL for LIDAR).
#[test]
fn large_point_clouds_cross_the_bus() {
    let url = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304";
    in_netns_with_url(
        module_path!(),
        "large_point_clouds_cross_the_bus",
        Some(url),
        || {
            assert_eq!(std::env::var("LCM_DEFAULT_URL").as_deref(), Ok(url));
            let py = Py::new();
            let dir = TempDir::new("large");
            let mut msgs = Vec::new();
            for (k, n) in [5_000usize, 20_000, 60_000].into_iter().enumerate() {
                let mut pc =
                    PointCloud::sample(&mut SeededSampler::new(40 + k as u64).with_max_len(0));
                pc.num_points = n as i32;
                let mut s = SeededSampler::new(k as u64);
                for v in [
                    &mut pc.x,
                    &mut pc.y,
                    &mut pc.z,
                    &mut pc.intensity,
                    &mut pc.radial_velocity,
                ] {
                    *v = (0..n).map(|_| s.float()).collect();
                }
                msgs.push(describe(channels::SENSOR_POINTS, &pc));
            }
            let path = dir.join("large.jsonl");
            write_lines(&path, &publish_lines(&msgs));
            let mut bus = Bus::new();
            bus.subscribe(channels::SENSOR_POINTS);
            let mut cmd = py.command(&["publish", path.to_str().expect("utf-8")]);
            cmd.stdout(Stdio::null());
            let mut publisher = ChildGuard::spawn(cmd);
            let all = bus.handle_until_count(msgs.len(), TIMEOUT);
            assert!(
                publisher.wait_timeout(TIMEOUT).is_some_and(|s| s.success()),
                "python publisher failed"
            );
            assert!(
                all,
                "received {} of {} large clouds",
                bus.inbox.borrow().len(),
                msgs.len()
            );
            for ((ch, data), d) in bus.inbox.borrow().iter().zip(&msgs) {
                check_decodes_exactly(ch, data, &d.bytes);
            }
        },
    );
}

/// liblcm's own `file://` provider (through the `lcm` crate) reads a Rust-written log.
#[test]
fn liblcm_file_provider_reads_rust_log() {
    let dir = TempDir::new("fileprov");
    let path = dir.join("rust.lcmlog");
    let msgs = all_types_described(4321, 3, 800);
    let evs = write_rust_log(&path, &msgs, 1_700_000_000_000_000, 50_000);
    let want: Vec<(String, Vec<u8>)> = evs.into_iter().map(|e| (e.channel, e.data)).collect();
    let url = lcm_file_read_url(&path);
    // Both runs write the same log (same seeds); the re-run in the namespace reads the outer
    // run's file through the URL, which stays valid because the outer `dir` outlives it.
    in_netns_with_url(
        module_path!(),
        "liblcm_file_provider_reads_rust_log",
        Some(&url),
        || {
            let mut bus = Bus::new();
            for (ch, _) in channels::ALL {
                bus.subscribe(ch);
            }
            assert!(
                bus.handle_until_count(want.len(), TIMEOUT),
                "liblcm delivered {} of {} events",
                bus.inbox.borrow().len(),
                want.len()
            );
            assert!(*bus.inbox.borrow() == want, "liblcm read other events");
        },
    );
}
