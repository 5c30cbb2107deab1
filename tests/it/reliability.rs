//! Reliability and security of gvf-safetyd: bad input, faults, load and shutdown,
//! against the real binary. The udpm tests run inside private network namespaces
//! ([`in_netns_with_url`]) with the hostile Python peer `tests/peer/adversary.py` (pip `lcm`,
//! lcm-gen'd classes) as the vehicle's inputs and the attacker; the Rust side listens to the
//! daemon's outputs with [`Bus`].
//!
//! - [`adversarial_inputs_are_counted_exactly_and_outputs_stay_valid`]: every kind of damaged,
//!   misleading or misplaced message, each counted exactly in `monitor_stats_t`, no panic,
//!   the tick rate held, every output valid.
//! - [`sensor_ego_dropout_and_publisher_restart_fail_safe_within_two_ticks`]: fail-safe entry
//!   within 2 ticks of the staleness limit, recovery only after the hysteresis, both in
//!   `status_flags` and `fail_safe_entries`.
//! - [`flood_drops_the_oldest_never_the_newest`]: 10× the message rate into a tiny hand-over
//!   queue; drops counted, and every tick uses the newest cloud (the short CI variant of
//!   `scripts/flood.sh`, which records the 60 s run with 131k-point clouds).
//! - [`sigint_and_sigterm_under_load_stop_within_200_ms`]: both signals during a flood.
//! - [`replay_stopped_by_signals_leaves_whole_events`]: SIGINT/SIGTERM during a paced replay;
//!   the output log has no torn final event.
//! - [`startup_refusals_in_run_mode_exit_2_before_any_tick`]: configuration, path and model
//!   refusals not covered by `daemon::bad_config_models_and_library_exit_2_before_any_tick`
//!   (run mode, missing ONNX file, path traversal in a card, a non-library ONNX Runtime, a
//!   non-zero multicast TTL), each exit code 2 naming the file and field, nothing ticked.
//!
//! Models: the shipped `models/*.card.json` when all three exist, else models written in the
//! test with the trainer's ONNX exporter (`gvf_train::onnx_export`), never checked-in files.
//! The heavy tests take a module-wide lock so their timing is not disturbed by each other.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use gvf_core::features::{FRONT_SCHEMA, REAR_SCHEMA, SPEED_SCHEMA};
use gvf_core::model_card::ModelCard;
use gvf_core::{Cumulant, FeatureSchema, GAMMAS};
use gvf_safetyd::Config;
use gvf_tests::{
    in_netns_with_url, netns_command, peer_script, python_command, run_with_timeout, workspace_bin,
    workspace_root, Bus, ChildGuard, PythonPeer, TempDir,
};
use gvf_train::card::{export_layers, CardInputs};
use msg_types::log::{LogReader, LogWriter};
use msg_types::{
    AccCommand, EgoState, LcmMessage, MonitorStats, PointCloud, RearAlert, SafetyState,
};
use sha2::{Digest, Sha256};

/// A bus URL whose receive buffer takes the 1 MB and 2.6 MB messages LCM fragments.
const BIG_URL: &str = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304";
pub(crate) const PERIOD_US: i64 = 50_000;
pub(crate) const OUTPUTS: [&str; 4] = [
    "ACC_COMMAND",
    "SAFETY_STATE",
    "REAR_ALERT",
    "SAFETY_MONITOR_STATS",
];

use gvf_tests::heavy;

/// The daemon under test: `GVF_SAFETYD_BIN` (the recorded runs use a release build), else the
/// binary beside this test binary.
pub(crate) fn daemon_bin() -> PathBuf {
    std::env::var_os("GVF_SAFETYD_BIN").map_or_else(|| workspace_bin("gvf-safetyd"), PathBuf::from)
}

/// `gvf-tools`: `GVF_TOOLS_BIN`, else the binary beside this test binary.
fn tools_bin() -> PathBuf {
    std::env::var_os("GVF_TOOLS_BIN").map_or_else(|| workspace_bin("gvf-tools"), PathBuf::from)
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A model from the trainer's exporter: one Gemm + Sigmoid with logit k·raw[column].
fn export_model(
    dir: &Path,
    cumulant: Cumulant,
    schema: &FeatureSchema,
    column: Option<&str>,
) -> PathBuf {
    let (f, h) = (schema.len(), GAMMAS.len());
    let mut weight = vec![0.0f32; h * f];
    if let Some(col) = column {
        let i = schema.column(col).expect("schema column");
        for o in 0..h {
            weight[o * f + i] = 0.4 * schema.scale[i];
        }
    }
    let layers = [gvf_train::net::LayerWeights {
        in_dim: f,
        out_dim: h,
        weight,
        bias: vec![0.0; h],
    }];
    let inputs = CardInputs::hand_set(cumulant, "exported in tests/it/reliability.rs");
    export_layers(dir, cumulant.as_str(), &layers, &inputs).expect("export")
}

/// The three model cards, copied into `dir` (so tests may damage them): the shipped models
/// when all three exist, else freshly exported ones.
pub(crate) fn model_cards(dir: &Path) -> [PathBuf; 3] {
    std::fs::create_dir_all(dir).unwrap();
    let shipped = Cumulant::ALL.map(|c| workspace_root().join("models").join(c.card_file_name()));
    if shipped.iter().all(|p| p.exists()) {
        return Cumulant::ALL.map(|c| {
            let n = c.as_str();
            let card_src = workspace_root().join("models").join(c.card_file_name());
            let card: ModelCard =
                serde_json::from_str(&std::fs::read_to_string(&card_src).unwrap()).unwrap();
            let onnx_src = workspace_root().join("models").join(&card.onnx_file);
            std::fs::copy(&onnx_src, dir.join(&card.onnx_file)).unwrap();
            let dst = dir.join(format!("{n}.card.json"));
            std::fs::copy(&card_src, &dst).unwrap();
            dst
        });
    }
    [
        export_model(
            dir,
            Cumulant::Front,
            &FRONT_SCHEMA,
            Some("front_gap_minus_box_m"),
        ),
        export_model(
            dir,
            Cumulant::Rear,
            &REAR_SCHEMA,
            Some("rear_gap_minus_box_m"),
        ),
        export_model(dir, Cumulant::Speed, &SPEED_SCHEMA, None),
    ]
}

/// The default config with the given model cards, histograms into `dir/hgrm`.
pub(crate) fn base_config(dir: &TempDir, cards: &[PathBuf; 3]) -> Config {
    let mut c = Config::default();
    c.models.front_card = cards[0].clone();
    c.models.rear_card = cards[1].clone();
    c.models.speed_card = cards[2].clone();
    c.telemetry.histogram_dir = dir.join("hgrm");
    c
}

pub(crate) fn write_config(dir: &TempDir, name: &str, c: &Config) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, c.to_toml()).unwrap();
    p
}

/// A running `gvf-safetyd run`, its output collected.
pub(crate) struct Daemon {
    guard: ChildGuard,
    out: Option<std::thread::JoinHandle<Vec<u8>>>,
    err: Option<std::thread::JoinHandle<Vec<u8>>>,
}

pub(crate) struct Stopped {
    pub(crate) status: ExitStatus,
    pub(crate) stop_ms: f64,
    pub(crate) stdout: String,
    pub(crate) stderr: String,
}

impl Daemon {
    pub(crate) fn start(config: &Path) -> Self {
        Self::start_with(config, &[])
    }

    /// `gvf-safetyd run --config CONFIG ARGS...`.
    pub(crate) fn start_with(config: &Path, args: &[&std::ffi::OsStr]) -> Self {
        let mut c = netns_command(daemon_bin());
        c.args(["run", "--config"]).arg(config).args(args);
        c.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .stdin(Stdio::null());
        let mut guard = ChildGuard::spawn(c);
        let out = guard.take_stdout_reader();
        let err = guard.take_stderr_reader();
        Daemon { guard, out, err }
    }

    pub(crate) fn pid(&self) -> i32 {
        self.guard.pid()
    }

    pub(crate) fn running(&mut self) -> bool {
        self.guard.wait_timeout(Duration::ZERO).is_none()
    }

    /// Sends `sig` and waits (5 s at most); returns the exit and the time it took.
    pub(crate) fn stop(mut self, sig: i32) -> Stopped {
        let t = Instant::now();
        // SAFETY: plain syscall on our own child.
        unsafe {
            libc::kill(self.guard.pid(), sig);
        }
        let status = self.guard.wait_timeout(Duration::from_secs(5));
        let stop_ms = t.elapsed().as_secs_f64() * 1e3;
        let status =
            status.unwrap_or_else(|| panic!("gvf-safetyd did not stop within 5 s of signal {sig}"));
        let text = |h: Option<std::thread::JoinHandle<Vec<u8>>>| {
            h.map(|h| String::from_utf8_lossy(&h.join().unwrap_or_default()).into_owned())
                .unwrap_or_default()
        };
        Stopped {
            status,
            stop_ms,
            stdout: text(self.out.take()),
            stderr: text(self.err.take()),
        }
    }
}

/// Resident set size of `pid` in KiB.
fn rss_kib(pid: i32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// A bus listening to the daemon's outputs.
pub(crate) fn output_bus() -> Bus {
    let mut bus = Bus::new();
    for ch in OUTPUTS {
        bus.subscribe(ch);
    }
    bus
}

pub(crate) fn wait_ticking(bus: &mut Bus, d: &mut Daemon) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        bus.handle_for(Duration::from_millis(100));
        if bus.inbox.borrow().iter().any(|(c, _)| c == "SAFETY_STATE") {
            return;
        }
        assert!(d.running(), "gvf-safetyd exited during start-up");
    }
    panic!("gvf-safetyd never published SAFETY_STATE");
}

/// Runs the adversary (`adversary.py run ARGS`) while handling the bus; returns its summary.
fn run_adversary(
    peer: &PythonPeer,
    bus: &mut Bus,
    args: &[&str],
    timeout: Duration,
) -> serde_json::Value {
    let mut c = python_command(&peer.pythonpath, &peer_script("adversary.py"));
    c.arg("run")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut g = ChildGuard::spawn(c);
    let err = g.take_stderr_reader();
    let lines = g.stdout_lines();
    let deadline = Instant::now() + timeout;
    let mut got = Vec::new();
    loop {
        bus.handle_for(Duration::from_millis(20));
        while let Ok(l) = lines.try_recv() {
            got.push(l);
        }
        if let Some(st) = g.wait_timeout(Duration::ZERO) {
            bus.handle_for(Duration::from_millis(50));
            while let Ok(l) = lines.recv_timeout(Duration::from_millis(200)) {
                got.push(l);
            }
            let stderr =
                err.map(|h| String::from_utf8_lossy(&h.join().unwrap_or_default()).into_owned());
            assert!(st.success(), "adversary.py {args:?} failed: {stderr:?}");
            break;
        }
        assert!(Instant::now() < deadline, "adversary.py {args:?} timed out");
    }
    let last = got
        .iter()
        .rev()
        .find(|l| l.starts_with('{'))
        .expect("adversary summary line");
    serde_json::from_str(last).expect("summary JSON")
}

/// Decoded outputs from a bus inbox.
#[derive(Default)]
struct Outputs {
    safety: Vec<SafetyState>,
    acc: Vec<AccCommand>,
    alerts: Vec<RearAlert>,
    stats: Vec<MonitorStats>,
}

fn decode_outputs(bus: &Bus) -> Outputs {
    let mut o = Outputs::default();
    for (ch, data) in bus.inbox.borrow().iter() {
        match ch.as_str() {
            "SAFETY_STATE" => o
                .safety
                .push(SafetyState::decode(data).expect("SAFETY_STATE decodes")),
            "ACC_COMMAND" => o
                .acc
                .push(AccCommand::decode(data).expect("ACC_COMMAND decodes")),
            "REAR_ALERT" => o
                .alerts
                .push(RearAlert::decode(data).expect("REAR_ALERT decodes")),
            "SAFETY_MONITOR_STATS" => o
                .stats
                .push(MonitorStats::decode(data).expect("monitor_stats_t decodes")),
            _ => {}
        }
    }
    o
}

/// Every output is well formed: finite, in range, known enums and bits.
fn assert_outputs_valid(o: &Outputs, v_target: f64) {
    const KNOWN_BITS: i32 = 1 | 2 | 4 | 8 | 16 | 32 | 64;
    for s in &o.safety {
        assert_eq!(s.num_horizons, 3, "{s:?}");
        assert_eq!(s.gammas, GAMMAS.to_vec());
        for p in s.front_predictions.iter().chain(&s.rear_predictions) {
            assert!(
                p.is_finite() && (0.0..=1.0).contains(p),
                "prediction {p} in {s:?}"
            );
        }
        for v in [
            s.front_box_length_m,
            s.rear_box_length_m,
            s.front_range_m,
            s.rear_range_m,
            s.rear_vehicle_speed_mps,
            s.speed_prediction_mps,
            s.front_rss_distance_m,
            s.rear_rss_distance_m,
        ] {
            assert!(v.is_finite(), "non-finite field in {s:?}");
        }
        assert!(s.front_points >= 0 && s.rear_points >= 0);
        assert_eq!(s.status_flags & !KNOWN_BITS, 0, "unknown status bits {s:?}");
    }
    for a in &o.acc {
        assert!(
            a.target_speed_mps.is_finite() && (0.0..=v_target + 1e-9).contains(&a.target_speed_mps),
            "{a:?}"
        );
        assert!((0..=3).contains(&a.mode), "{a:?}");
        assert!(a.front_prediction.is_finite(), "{a:?}");
    }
    for r in &o.alerts {
        assert!((0..=2).contains(&r.level), "{r:?}");
        assert!(
            r.rear_prediction.is_finite()
                && r.rear_range_m.is_finite()
                && r.closing_speed_mps.is_finite()
        );
    }
}

fn counter(stats: &MonitorStats, name: &str) -> i64 {
    match name {
        "msgs_received" => stats.msgs_received,
        "msgs_malformed" => stats.msgs_malformed,
        "msgs_bad_fingerprint" => stats.msgs_bad_fingerprint,
        "msgs_truncated" => stats.msgs_truncated,
        "msgs_inconsistent" => stats.msgs_inconsistent,
        "msgs_unknown_channel" => stats.msgs_unknown_channel,
        "msgs_unknown_sensor" => stats.msgs_unknown_sensor,
        "msgs_stale" => stats.msgs_stale,
        "msgs_future" => stats.msgs_future,
        "msgs_dropped" => stats.msgs_dropped,
        "points_nonfinite" => stats.points_nonfinite,
        "fail_safe_entries" => stats.fail_safe_entries,
        other => panic!("unknown counter {other}"),
    }
}

const BAD_INPUT_COUNTERS: [&str; 9] = [
    "msgs_bad_fingerprint",
    "msgs_truncated",
    "msgs_inconsistent",
    "msgs_unknown_channel",
    "msgs_unknown_sensor",
    "msgs_stale",
    "msgs_future",
    "msgs_dropped",
    "points_nonfinite",
];

#[test]
fn adversarial_inputs_are_counted_exactly_and_outputs_stay_valid() {
    let _g = heavy();
    in_netns_with_url(
        module_path!(),
        "adversarial_inputs_are_counted_exactly_and_outputs_stay_valid",
        Some(BIG_URL),
        || {
            let dir = TempDir::new("rel-adversary");
            let cards = model_cards(&dir.join("models"));
            let mut cfg = base_config(&dir, &cards);
            cfg.telemetry.stats_period_s = 0.5;
            let config = write_config(&dir, "gvf.toml", &cfg);
            let peer = PythonPeer::new();
            let mut bus = output_bus();
            let mut d = Daemon::start(&config);
            wait_ticking(&mut bus, &mut d);
            bus.inbox.borrow_mut().clear();

            let summary = run_adversary(
                &peer,
                &mut bus,
                &["--duration", "5", "--attack-at", "1.0"],
                Duration::from_secs(120),
            );
            // Two stats periods after the last attack, so every message is counted.
            bus.handle_for(Duration::from_millis(1200));
            assert!(d.running(), "gvf-safetyd died under attack");
            let stopped = d.stop(libc::SIGINT);
            eprintln!("adversary: {summary}");
            assert!(
                stopped.status.success(),
                "exit {:?}: {}",
                stopped.status,
                stopped.stderr
            );
            assert!(!stopped.stderr.contains("panicked"), "{}", stopped.stderr);
            // The bus witness saw every input message the decoder got, and no other.
            let input_msgs = summary["input_msgs"].as_i64().unwrap();
            assert_eq!(
                exit_summary_count(&stopped.stdout, "witnessed"),
                input_msgs,
                "{}",
                stopped.stdout
            );
            assert_eq!(exit_summary_count(&stopped.stdout, "undelivered"), 0);

            let left = summary["cases_left"].as_array().unwrap();
            assert!(
                left.is_empty(),
                "attack cases not run (duration too short): {left:?}"
            );
            let o = decode_outputs(&bus);
            let last = o.stats.last().expect("monitor_stats_t received").clone();
            eprintln!("final monitor_stats_t: {last:?}");
            let expect = summary["expect"].as_object().unwrap();
            for (k, v) in expect {
                assert!(
                    BAD_INPUT_COUNTERS.contains(&k.as_str()),
                    "unexpected counter {k}"
                );
                assert!(v.as_i64().unwrap() > 0);
            }
            let mut mismatches = Vec::new();
            for name in BAD_INPUT_COUNTERS {
                let want = expect.get(name).and_then(|v| v.as_i64()).unwrap_or(0);
                let got = counter(&last, name);
                if got != want {
                    mismatches.push(format!("{name}: counted {got}, sent {want}"));
                }
            }
            let want_received = summary["input_msgs"].as_i64().unwrap();
            if last.msgs_received != want_received {
                mismatches.push(format!(
                    "msgs_received: counted {}, sent {want_received}",
                    last.msgs_received
                ));
            }
            if last.msgs_undelivered != 0 {
                mismatches.push(format!("msgs_undelivered: {}", last.msgs_undelivered));
            }
            let malformed: i64 = [
                "msgs_bad_fingerprint",
                "msgs_truncated",
                "msgs_inconsistent",
            ]
            .iter()
            .map(|n| counter(&last, n))
            .sum();
            if last.msgs_malformed != malformed {
                mismatches.push(format!(
                    "msgs_malformed {} != sum of its kinds {malformed}",
                    last.msgs_malformed
                ));
            }
            assert!(
                mismatches.is_empty(),
                "counters differ from what was sent:\n{}",
                mismatches.join("\n")
            );
            // Every kind was exercised (the peer cannot silently skip a class of attack).
            for name in &BAD_INPUT_COUNTERS[..7] {
                assert!(
                    counter(&last, name) >= 2,
                    "{name} exercised fewer than twice"
                );
            }

            // Outputs: valid throughout, the legit target still seen, no fail-safe, ticks held.
            assert_outputs_valid(&o, cfg.controller.v_target_mps);
            let (t0, t1) = (
                summary["attack_start_us"].as_i64().unwrap(),
                summary["attack_end_us"].as_i64().unwrap(),
            );
            let during: Vec<&SafetyState> = o
                .safety
                .iter()
                .filter(|s| s.utime >= t0 && s.utime <= t1)
                .collect();
            let expected_ticks = (t1 - t0) / PERIOD_US;
            eprintln!(
                "attack window {:.2} s: {} SAFETY_STATE (expected {expected_ticks}), deadline misses {} of {} ticks",
                (t1 - t0) as f64 * 1e-6,
                during.len(),
                last.deadline_misses,
                last.ticks
            );
            assert!(
                during.len() as i64 * 100 >= expected_ticks * 95,
                "tick rate not held: {} of {expected_ticks}",
                during.len()
            );
            for w in during.windows(2) {
                assert!(w[1].tick > w[0].tick && (w[1].utime - w[0].utime) % PERIOD_US == 0);
            }
            let fail_safe: Vec<i64> = during
                .iter()
                .filter(|s| s.status_flags & SafetyState::STATUS_FAIL_SAFE != 0)
                .map(|s| s.tick)
                .collect();
            assert!(
                fail_safe.is_empty(),
                "the attack forced fail-safe at ticks {fail_safe:?}"
            );
            assert!(
                during
                    .iter()
                    .any(|s| s.status_flags & SafetyState::STATUS_BAD_POINTS != 0),
                "no tick flagged the non-finite points"
            );
            let seen = during
                .iter()
                .filter(|s| (29.0..=31.5).contains(&s.front_range_m))
                .count();
            assert!(
                seen * 10 >= during.len() * 9,
                "the legit target at 30 m was lost ({seen} of {})",
                during.len()
            );
        },
    );
}

/// First tick at or after `from_us` satisfying `pred`.
fn first_tick(
    safety: &[SafetyState],
    from_us: i64,
    pred: impl Fn(&SafetyState) -> bool,
) -> Option<&SafetyState> {
    safety.iter().find(|s| s.utime >= from_us && pred(s))
}

fn is_fail_safe(s: &SafetyState) -> bool {
    s.status_flags & SafetyState::STATUS_FAIL_SAFE != 0
}

/// Checks one outage: `last_us` the last message before it, `resume_us` the first after.
fn check_outage(
    name: &str,
    safety: &[SafetyState],
    last_us: i64,
    resume_us: i64,
    flag: i32,
    cfg: &Config,
) {
    let stale_us = (cfg.fail_safe.sensor_stale_ms * 1e3) as i64;
    let recovery = i64::from(cfg.fail_safe.recovery_ticks);
    // No fail-safe before the data is actually stale.
    let early = safety
        .iter()
        .find(|s| s.utime > last_us && s.utime < last_us + stale_us && is_fail_safe(s));
    assert!(
        early.is_none(),
        "{name}: fail-safe before the {stale_us} µs staleness limit: {early:?}"
    );
    let entry = first_tick(safety, last_us, is_fail_safe)
        .unwrap_or_else(|| panic!("{name}: never fail-safe"));
    assert!(
        entry.status_flags & flag != 0,
        "{name}: fail-safe without flag {flag}: {entry:?}"
    );
    let after_limit_us = entry.utime - (last_us + stale_us);
    eprintln!(
        "{name}: fail-safe {:.1} ms after the last message ({:.1} ms after the staleness limit)",
        (entry.utime - last_us) as f64 * 1e-3,
        after_limit_us as f64 * 1e-3
    );
    // Within 2 ticks of the limit (+5 ms for the receive stamp behind the send time).
    assert!(
        after_limit_us <= 2 * PERIOD_US + 5_000,
        "{name}: fail-safe {after_limit_us} µs after the limit"
    );
    // Recovery: RECOVERING for recovery_ticks − 1 ticks, then clear; never before that.
    let clear = first_tick(safety, resume_us, |s| !is_fail_safe(s))
        .unwrap_or_else(|| panic!("{name}: no recovery"));
    let recovering: Vec<&SafetyState> = safety
        .iter()
        .filter(|s| {
            s.utime >= resume_us
                && s.utime < clear.utime
                && s.status_flags & SafetyState::STATUS_RECOVERING != 0
        })
        .collect();
    eprintln!(
        "{name}: recovered {:.1} ms after data returned, {} RECOVERING ticks",
        (clear.utime - resume_us) as f64 * 1e-3,
        recovering.len()
    );
    assert_eq!(
        recovering.len() as i64,
        recovery - 1,
        "{name}: hysteresis ticks"
    );
    assert!(
        clear.utime - resume_us <= (recovery + 2) * PERIOD_US,
        "{name}: slow recovery"
    );
}

#[test]
fn sensor_ego_dropout_and_publisher_restart_fail_safe_within_two_ticks() {
    let _g = heavy();
    in_netns_with_url(
        module_path!(),
        "sensor_ego_dropout_and_publisher_restart_fail_safe_within_two_ticks",
        None,
        || {
            let dir = TempDir::new("rel-faults");
            let cards = model_cards(&dir.join("models"));
            let mut cfg = base_config(&dir, &cards);
            cfg.telemetry.stats_period_s = 0.5;
            let config = write_config(&dir, "gvf.toml", &cfg);
            let peer = PythonPeer::new();
            let mut bus = output_bus();
            let mut d = Daemon::start(&config);
            wait_ticking(&mut bus, &mut d);

            // Publisher A: radar_front silent 1.5–2.5 s, the ego state 3.5–4.5 s.
            let a = run_adversary(
                &peer,
                &mut bus,
                &[
                    "--duration",
                    "6",
                    "--drop",
                    "radar_front:1.5:2.5",
                    "--drop",
                    "ego:3.5:4.5",
                ],
                Duration::from_secs(60),
            );
            let entries_before_restart = decode_outputs(&bus)
                .stats
                .last()
                .map(|s| s.fail_safe_entries);
            // Publisher restart: A has exited (its LCM instance gone); B starts 0.6 s later.
            let a_end = a["end_us"].as_i64().unwrap();
            bus.handle_for(Duration::from_millis(600));
            let b = run_adversary(
                &peer,
                &mut bus,
                &["--duration", "2"],
                Duration::from_secs(60),
            );
            bus.handle_for(Duration::from_millis(1200));
            assert!(d.running());
            let stopped = d.stop(libc::SIGTERM);
            assert!(stopped.status.success(), "{}", stopped.stderr);

            let o = decode_outputs(&bus);
            assert_outputs_valid(&o, cfg.controller.v_target_mps);
            let drops = a["drops"].as_array().unwrap();
            let outage = |name: &str| {
                let d = drops
                    .iter()
                    .find(|d| d[0] == name)
                    .unwrap_or_else(|| panic!("no drop {name}"));
                (d[1].as_i64().unwrap(), d[2].as_i64().unwrap())
            };
            let (l, r) = outage("radar_front");
            check_outage(
                "radar_front dropout",
                &o.safety,
                l,
                r,
                SafetyState::STATUS_STALE_SENSOR,
                &cfg,
            );
            let (l, r) = outage("ego");
            check_outage(
                "ego dropout",
                &o.safety,
                l,
                r,
                SafetyState::STATUS_NO_EGO_STATE,
                &cfg,
            );
            let b_start = b["start_us"].as_i64().unwrap();
            check_outage(
                "publisher restart",
                &o.safety,
                a_end,
                b_start,
                SafetyState::STATUS_STALE_SENSOR | SafetyState::STATUS_NO_EGO_STATE,
                &cfg,
            );
            // Counted: one fail-safe entry per outage (the start-up one, before any data, is earlier).
            let first = o
                .stats
                .iter()
                .find(|s| s.utime > a["start_us"].as_i64().unwrap() + 1_000_000)
                .unwrap();
            let last = o.stats.last().unwrap();
            eprintln!(
                "fail_safe_entries: {} after warm-up, {entries_before_restart:?} before the restart, {} at the end",
                first.fail_safe_entries, last.fail_safe_entries
            );
            // Three outages, plus the end of publisher B's feed before the daemon is stopped.
            assert_eq!(last.fail_safe_entries - first.fail_safe_entries, 4);
            assert_eq!(last.msgs_malformed, 0);
        },
    );
}

/// Runs a flood (`adversary.py` with `args`) against a daemon with `cfg`; returns the outputs,
/// the adversary's summary, the daemon's RSS samples (KiB, one per second) and its stop.
fn flood(
    cfg: &Config,
    dir: &TempDir,
    args: &[&str],
    stop_signal: i32,
) -> (Outputs, serde_json::Value, Vec<u64>, Stopped) {
    let config = write_config(dir, "flood.toml", cfg);
    let peer = PythonPeer::new();
    let mut bus = output_bus();
    let mut d = Daemon::start(&config);
    wait_ticking(&mut bus, &mut d);
    let pid = d.pid();
    let sampler = std::thread::spawn(move || {
        let mut v = Vec::new();
        while let Some(kib) = rss_kib(pid) {
            v.push(kib);
            std::thread::sleep(Duration::from_secs(1));
        }
        v
    });
    let summary = run_adversary(&peer, &mut bus, args, Duration::from_secs(600));
    bus.handle_for(Duration::from_millis(600));
    assert!(d.running(), "gvf-safetyd died in the flood");
    let stopped = d.stop(stop_signal);
    let rss = sampler.join().unwrap();
    (decode_outputs(&bus), summary, rss, stopped)
}

#[test]
fn flood_drops_the_oldest_never_the_newest() {
    let _g = heavy();
    in_netns_with_url(
        module_path!(),
        "flood_drops_the_oldest_never_the_newest",
        Some(BIG_URL),
        || {
            let dir = TempDir::new("rel-flood");
            let cards = model_cards(&dir.join("models"));
            let mut cfg = base_config(&dir, &cards);
            // Small hand-over queues: 10× the rate (10 messages per stream and tick) must
            // overflow them. Eight messages of a stream still cover ~35 ms of wake-up lateness
            // (a loaded CI machine showed 20 ms at p99; four messages, 15 ms, were not enough).
            cfg.tick.input_queue_capacity = 8;
            cfg.telemetry.stats_period_s = 0.5;
            let (o, summary, rss, stopped) = flood(
                &cfg,
                &dir,
                &["--duration", "4", "--factor", "10", "--seq-points"],
                libc::SIGINT,
            );
            assert!(stopped.status.success(), "{}", stopped.stderr);
            assert_outputs_valid(&o, cfg.controller.v_target_mps);
            let last = o.stats.last().unwrap();
            eprintln!("flood: {last:?}\nRSS KiB {rss:?}");
            assert!(
                last.msgs_dropped > 0,
                "nothing dropped from a 4-message queue at 10× rate"
            );
            assert_eq!(last.msgs_malformed, 0);
            assert_eq!(last.msgs_received, summary["input_msgs"].as_i64().unwrap());
            // Which radar_front message did each tick latch? Message k has k % 40 + 1 box points.
            let seq: Vec<(i64, i32)> = summary["seq"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| (p[0].as_i64().unwrap(), p[1].as_i64().unwrap() as i32))
                .collect();
            let (t0, t1) = (seq[40].0, seq.last().unwrap().0);
            let mut lags = Vec::new();
            for s in o.safety.iter().filter(|s| s.utime > t0 && s.utime < t1) {
                // The newest message sent before the tick's stamp (its scheduled deadline), and
                // how far back the latched one is. The latch runs a little after the deadline
                // (wake-up jitter), so a message sent in between is newer still: a negative lag.
                // Message patterns repeat every 40, so a window of -4..8 is unambiguous.
                let newest = seq.partition_point(|&(u, _)| u <= s.utime) as i64;
                let back = (-4i64..8).find(|&b| {
                    let i = newest - 1 - b;
                    i >= 0 && (i as usize) < seq.len() && seq[i as usize].1 == s.front_points
                });
                lags.push(back);
            }
            let n = lags.len();
            let fresh = lags.iter().filter(|b| matches!(b, Some(-4..=2))).count();
            eprintln!("{n} ticks: latched message was the newest (or up to 2 behind) in {fresh}; lags {lags:?}");
            assert!(n >= 40, "too few ticks in the flood window");
            // Dropping the newest would latch what was queued first after the previous tick,
            // ~26 messages back, in nearly every tick; a loaded machine delays a few ticks.
            assert!(
                fresh * 10 >= n * 8,
                "ticks used old data: the queue dropped the newest ({fresh} of {n} fresh)"
            );
        },
    );
}

#[test]
fn sigint_and_sigterm_under_load_stop_within_200_ms() {
    let _g = heavy();
    in_netns_with_url(
        module_path!(),
        "sigint_and_sigterm_under_load_stop_within_200_ms",
        Some(BIG_URL),
        || {
            let dir = TempDir::new("rel-signals");
            let cards = model_cards(&dir.join("models"));
            let cfg = base_config(&dir, &cards);
            let mut times = Vec::new();
            for (sig, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
                let config = write_config(&dir, "sig.toml", &cfg);
                let peer = PythonPeer::new();
                let mut bus = output_bus();
                let mut d = Daemon::start(&config);
                wait_ticking(&mut bus, &mut d);
                // Load: 10× rate with 131k-point clouds from radar_front, signal in the middle.
                let mut c = python_command(&peer.pythonpath, &peer_script("adversary.py"));
                c.args([
                    "run",
                    "--duration",
                    "30",
                    "--factor",
                    "10",
                    "--big-points",
                    "131072",
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::null());
                let load = ChildGuard::spawn(c);
                bus.handle_for(Duration::from_secs(2));
                let stopped = d.stop(sig);
                drop(load);
                eprintln!(
                    "{name} under load: exit {:?} in {:.1} ms",
                    stopped.status, stopped.stop_ms
                );
                assert!(
                    stopped.status.success(),
                    "{name}: {:?} {}",
                    stopped.status,
                    stopped.stderr
                );
                assert!(
                    stopped.stdout.contains("p99.9"),
                    "{name}: no percentile table: {}",
                    stopped.stdout
                );
                assert!(cfg
                    .telemetry
                    .histogram_dir
                    .join("tick_compute.hgrm")
                    .exists());
                times.push((name, stopped.stop_ms));
            }
            for (name, ms) in times {
                assert!(ms <= 200.0, "{name}: stopped in {ms:.1} ms");
            }
        },
    );
}

/// The ego state of [`input_log`] at `utime`: cruising at 20 m/s.
pub(crate) fn cruising_ego(utime: i64) -> EgoState {
    EgoState {
        utime,
        speed_mps: 20.0,
        applied_target_speed_mps: 20.0,
        ..Default::default()
    }
}

/// The cloud of radar `id` in [`input_log`] at `utime`: a car 30 m ahead seen by
/// `radar_front` (3 points), nothing by the others.
pub(crate) fn radar_cloud(id: &str, utime: i64) -> PointCloud {
    let n = if id == "radar_front" { 3 } else { 0 };
    PointCloud {
        utime,
        sensor_id: id.into(),
        sensor_kind: PointCloud::KIND_RADAR,
        num_points: n as i32,
        x: vec![30.0; n],
        y: (0..n).map(|i| i as f32 * 0.3 - 0.3).collect(),
        z: vec![0.5; n],
        intensity: vec![10.0; n],
        radial_velocity: vec![0.0; n],
    }
}

/// An input log of `seconds` at 20 Hz: ego state and both radars, a car 30 m ahead.
fn input_log(path: &Path, seconds: i64) {
    input_log_with_gap(path, seconds, "", 0..0);
}

/// [`input_log`] with sensor `silent` not reporting in the 20 Hz steps `gap`.
fn input_log_with_gap(path: &Path, seconds: i64, silent: &str, gap: std::ops::Range<i64>) {
    let mut w = LogWriter::create(path).unwrap();
    let t0 = 1_700_000_000_000_000i64;
    for k in 0..seconds * 20 {
        let u = t0 + k * PERIOD_US;
        w.write_message(u, "EGO_STATE", &cruising_ego(u)).unwrap();
        for (i, id) in ["radar_front", "radar_rear"].into_iter().enumerate() {
            if !(id == silent && gap.contains(&k)) {
                w.write_message(u + 1 + i as i64, "SENSOR_POINTS", &radar_cloud(id, u))
                    .unwrap();
            }
        }
    }
    w.into_inner().unwrap();
}

#[test]
fn replay_stopped_by_signals_leaves_whole_events() {
    let _g = heavy();
    let dir = TempDir::new("rel-replay-stop");
    let cards = model_cards(&dir.join("models"));
    let cfg = base_config(&dir, &cards);
    let config = write_config(&dir, "replay.toml", &cfg);
    let input = dir.join("in.lcmlog");
    input_log(&input, 60);
    for (sig, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
        let out = dir.join(format!("out-{name}.lcmlog"));
        let mut c = Command::new(daemon_bin());
        c.args(["replay", "--speed", "1", "--in"])
            .arg(&input)
            .arg("--out")
            .arg(&out)
            .arg("--config")
            .arg(&config)
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let mut g = ChildGuard::spawn(c);
        let err = g.take_stderr_reader();
        // Let it tick for a while (model loading takes up to a few seconds). The output is
        // written under a hidden partial name and renamed at the end.
        let partial_prefix = format!(".out-{name}.lcmlog.partial-");
        let started =
            gvf_tests::poll_until(Duration::from_secs(60), Duration::from_millis(20), || {
                std::fs::read_dir(dir.path()).is_ok_and(|entries| {
                    entries.flatten().any(|e| {
                        e.file_name().to_string_lossy().starts_with(&partial_prefix)
                            && e.metadata().is_ok_and(|m| m.len() > 0)
                    })
                })
            });
        assert!(started, "{name}: the replay never wrote output");
        assert!(
            !out.exists(),
            "{name}: the final name appears only at the end"
        );
        std::thread::sleep(Duration::from_millis(1500));
        let t = Instant::now();
        g.signal(sig);
        let st = g
            .wait_timeout(Duration::from_secs(5))
            .expect("replay stops");
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let stderr =
            err.map(|h| String::from_utf8_lossy(&h.join().unwrap_or_default()).into_owned());
        assert!(st.success(), "{name}: {st:?} {stderr:?}");
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&partial_prefix))
            .collect();
        assert!(left.is_empty(), "{name}: partial file left: {left:?}");
        let mut r = LogReader::open(&out).unwrap();
        // Per-tick outputs (three per tick) and the once-a-second gvf_quality_t.
        let mut n = 0usize;
        for ev in r.by_ref() {
            let ev = ev.unwrap();
            match ev.channel.as_str() {
                "ACC_COMMAND" => drop(AccCommand::decode(&ev.data).expect("whole ACC_COMMAND")),
                "SAFETY_STATE" => drop(SafetyState::decode(&ev.data).expect("whole SAFETY_STATE")),
                "REAR_ALERT" => drop(RearAlert::decode(&ev.data).expect("whole REAR_ALERT")),
                "GVF_QUALITY" => {
                    drop(msg_types::GvfQuality::decode(&ev.data).expect("whole GVF_QUALITY"));
                    continue;
                }
                other => panic!("unexpected channel {other} in the replay output"),
            }
            n += 1;
        }
        let s = r.stats();
        eprintln!("replay {name}: stopped in {ms:.1} ms, {n} whole events, {s:?}");
        assert!(
            n >= 3 * 20,
            "{name}: only {n} events after 1.5 s at real time"
        );
        assert_eq!(
            (s.skipped_bytes, s.damaged_regions),
            (0, 0),
            "{name}: torn output log"
        );
        assert_eq!(n % 3, 0, "{name}: a tick's outputs were cut in the middle");
        assert!(ms <= 200.0, "{name}: replay stopped in {ms:.1} ms");
    }
}

/// The event log in a replay: a radar silent for 1 s gives its stale line, the fail-safe
/// line naming it, its fresh line and the recovery, in that order, as text and as one JSON
/// object per line; a message on a foreign channel is named. The outputs do not depend on the
/// log format.
#[test]
fn replay_logs_a_silent_sensor_its_fail_safe_and_the_recovery() {
    let dir = TempDir::new("rel-replay-events");
    let cards = model_cards(&dir.join("models"));
    let config = write_config(&dir, "replay.toml", &base_config(&dir, &cards));
    let input = dir.join("in.lcmlog");
    input_log_with_gap(&input, 6, "radar_rear", 40..60);
    {
        let mut events: Vec<_> = LogReader::open(&input)
            .unwrap()
            .map(Result::unwrap)
            .collect();
        let mut w = LogWriter::create(&input).unwrap();
        events[10].channel = "ROGUE_CHANNEL".into();
        for e in &events {
            w.write_event(e.utime, &e.channel, &e.data).unwrap();
        }
        w.into_inner().unwrap();
    }
    let replay = |format: &str| {
        let out = dir.join(format!("out-{format}.lcmlog"));
        let mut c = Command::new(daemon_bin());
        c.args(["replay", "--log-format", format, "--in"])
            .arg(&input)
            .arg("--out")
            .arg(&out)
            .arg("--config")
            .arg(&config)
            .env("RUST_LOG", "info");
        let o = run_with_timeout(c, Duration::from_secs(120));
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{format}: {stderr}");
        (stderr, std::fs::read(&out).unwrap())
    };
    let (text, out_text) = replay("text");
    let (json, out_json) = replay("json");
    assert!(out_text == out_json, "the log format changed the outputs");

    let position = |needle: &str, from: usize| {
        text[from..]
            .find(needle)
            .map(|i| i + from)
            .unwrap_or_else(|| panic!("no {needle:?} after byte {from} in:\n{text}"))
    };
    let stale = position("sensor stale", 0);
    assert!(text[stale..].starts_with("sensor stale utime="), "{text}");
    assert!(text[stale..]
        .lines()
        .next()
        .unwrap()
        .contains("sensor=\"radar_rear\""));
    let entered = position("fail-safe entered", stale);
    assert!(
        text[entered..]
            .lines()
            .next()
            .unwrap()
            .contains("cause=sensor radar_rear stale"),
        "{text}"
    );
    let fresh = position("sensor fresh again", entered);
    let left = position("fail-safe left: recovered", fresh);
    assert!(text[left..]
        .lines()
        .next()
        .unwrap()
        .contains("healthy_ticks=4"));
    assert!(text.contains("first_channel=\"ROGUE_CHANNEL\""), "{text}");
    assert_eq!(text.matches("fail-safe entered").count(), 1, "{text}");

    let mut messages = Vec::new();
    for line in json.lines() {
        let v: serde_json::Value = serde_json::from_str(line)
            .unwrap_or_else(|e| panic!("not one JSON object per line ({e}): {line:?}"));
        let fields = &v["fields"];
        let message = fields["message"].as_str().unwrap_or_default().to_owned();
        if message == "fail-safe entered" {
            assert_eq!(fields["cause"], "sensor radar_rear stale", "{line}");
            assert_eq!(v["target"], "gvf_safetyd::events", "{line}");
        }
        messages.push(message);
    }
    let order: Vec<&str> = messages
        .iter()
        .map(String::as_str)
        .filter(|m| {
            [
                "sensor stale",
                "fail-safe entered",
                "sensor fresh again",
                "fail-safe left: recovered",
            ]
            .contains(m)
        })
        .collect();
    assert_eq!(
        order,
        [
            "fail-safe left: recovered",
            "sensor stale",
            "fail-safe entered",
            "sensor fresh again",
            "fail-safe left: recovered"
        ],
        "{json}"
    );
}

/// `gvf-safetyd run --config CONFIG` on memq (no network): exit code 2, every needle in
/// stderr, and no tick (the loop's "ticking" log line never printed).
fn expect_run_exit_2(config: &Path, env: &[(&str, &str)], needles: &[&str]) {
    let mut c = Command::new(daemon_bin());
    c.args(["run", "--config"])
        .arg(config)
        .env("LCM_DEFAULT_URL", "memq://");
    for (k, v) in env {
        c.env(k, v);
    }
    let out = run_with_timeout(c, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{}: {stderr}", config.display());
    for n in needles {
        assert!(
            stderr.contains(n),
            "{}: stderr lacks {n:?}:\n{stderr}",
            config.display()
        );
    }
    assert!(
        !stderr.contains("ticking"),
        "{}: ticked before refusing:\n{stderr}",
        config.display()
    );
}

#[test]
fn sigterm_during_start_up_is_a_clean_stop() {
    let dir = TempDir::new("rel-early-term");
    let cards = model_cards(&dir.join("models"));
    let config = write_config(&dir, "run.toml", &base_config(&dir, &cards));
    // The first delay lands while ONNX Runtime and the models load (a few hundred ms).
    for delay_ms in [40u64, 400] {
        let mut c = Command::new(daemon_bin());
        c.args(["run", "--config"])
            .arg(&config)
            .env("LCM_DEFAULT_URL", "memq://")
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        let mut g = ChildGuard::spawn(c);
        std::thread::sleep(Duration::from_millis(delay_ms));
        g.signal(libc::SIGTERM);
        let st = g
            .wait_timeout(Duration::from_secs(30))
            .expect("the daemon stops");
        assert_eq!(
            st.code(),
            Some(0),
            "SIGTERM {delay_ms} ms after start: {st:?}"
        );
    }
}

#[test]
fn startup_refusals_in_run_mode_exit_2_before_any_tick() {
    let dir = TempDir::new("rel-refusals");
    let models = dir.join("models");
    let cards = model_cards(&models);
    let good = base_config(&dir, &cards);
    let text = |name: &str, body: &str| {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        p
    };
    // Configuration: unknown key, wrong type, out of range, inconsistent, non-finite.
    let p = text(
        "unknown.toml",
        "[fail_safe]\nsensor_stale_ms = 200.0\nrecovery = 4\n",
    );
    expect_run_exit_2(&p, &[], &["unknown.toml:3", "recovery"]);
    let p = text("type.toml", "[tick]\ninput_queue_capacity = -4\n");
    expect_run_exit_2(&p, &[], &["type.toml:2", "input_queue_capacity"]);
    let p = text("betas.toml", "[controller]\nbeta2 = 0.3\nbeta1 = 0.6\n");
    expect_run_exit_2(&p, &[], &["betas.toml:3", "controller.beta1"]);
    let p = text("tau.toml", "[perception.zones]\ntau_s = -0.5\n");
    expect_run_exit_2(&p, &[], &["tau.toml:2", "perception.zones.tau_s"]);
    let p = text("nan.toml", "[perception.zones]\ntau_s = nan\n");
    expect_run_exit_2(&p, &[], &["nan.toml:2", "perception.zones.tau_s"]);
    let p = text("rate.toml", "[tick]\nrate_hz = 0.0\n");
    expect_run_exit_2(&p, &[], &["rate.toml:2", "tick.rate_hz"]);
    let p = text("stale.toml", "[fail_safe]\nsensor_stale_ms = -1.0\n");
    expect_run_exit_2(&p, &[], &["stale.toml:2", "fail_safe.sensor_stale_ms"]);
    let p = text("queue.toml", "[tick]\ninput_queue_capacity = 0\n");
    expect_run_exit_2(&p, &[], &["queue.toml:2", "tick.input_queue_capacity"]);
    let p = text("dup.toml", "[bus]\nego_state_channel = \"SENSOR_POINTS\"\n");
    expect_run_exit_2(&p, &[], &["dup.toml:2", "bus.ego_state_channel"]);

    // A multicast TTL above 0 is refused unless the config allows it.
    let cfg = write_config(&dir, "good.toml", &good);
    let mut c = Command::new(daemon_bin());
    c.args(["run", "--config"])
        .arg(&cfg)
        .env("LCM_DEFAULT_URL", "udpm://239.255.76.67:7667?ttl=1");
    let out = run_with_timeout(c, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("ttl=1") && stderr.contains("allow_nonzero_ttl"),
        "{stderr}"
    );

    // ONNX Runtime: configured path missing; a file that is not a library.
    let mut c = good.clone();
    c.models.onnxruntime_library = dir.join("no/libonnxruntime.so");
    let p = write_config(&dir, "ort-missing.toml", &c);
    expect_run_exit_2(
        &p,
        &[],
        &["models.onnxruntime_library", "libonnxruntime.so"],
    );
    let fake = dir.join("libonnxruntime.so.1.31.1");
    std::fs::write(&fake, b"not a shared library").unwrap();
    c.models.onnxruntime_library = fake.clone();
    let p = write_config(&dir, "ort-fake.toml", &c);
    expect_run_exit_2(&p, &[], &[&fake.display().to_string(), "scripts/setup.sh"]);

    // Models: the ONNX file a card names is missing; a card naming a file outside its
    // directory (path traversal, absolute); a card in the wrong slot; a truncated card.
    let front_card: ModelCard =
        serde_json::from_str(&std::fs::read_to_string(&cards[0]).unwrap()).unwrap();
    let front_onnx = models.join(&front_card.onnx_file);
    let saved = std::fs::read(&front_onnx).unwrap();
    std::fs::remove_file(&front_onnx).unwrap();
    expect_run_exit_2(&cfg, &[], &[&front_onnx.display().to_string()]);
    std::fs::write(&front_onnx, &saved).unwrap();

    let outside = dir.join("outside.onnx");
    std::fs::write(&outside, &saved).unwrap();
    for (tag, name) in [
        ("dotdot", "../outside.onnx".to_string()),
        ("absolute", outside.display().to_string()),
    ] {
        let mut card = front_card.clone();
        card.onnx_file = name;
        let card_path = models.join(format!("front-{tag}.card.json"));
        std::fs::write(&card_path, serde_json::to_string(&card).unwrap()).unwrap();
        let mut c = good.clone();
        c.models.front_card = card_path.clone();
        let p = write_config(&dir, &format!("{tag}.toml"), &c);
        expect_run_exit_2(&p, &[], &[&card_path.display().to_string(), "onnx_file"]);
    }
    let mut c = good.clone();
    c.models.front_card = cards[1].clone();
    let p = write_config(&dir, "slot.toml", &c);
    expect_run_exit_2(&p, &[], &[&cards[1].display().to_string(), "cumulant"]);
    let card_text = std::fs::read_to_string(&cards[0]).unwrap();
    let cut = models.join("front-cut.card.json");
    std::fs::write(&cut, &card_text[..card_text.len() / 2]).unwrap();
    let mut c = good.clone();
    c.models.front_card = cut.clone();
    let p = write_config(&dir, "cut.toml", &c);
    expect_run_exit_2(&p, &[], &[&cut.display().to_string()]);
    // An empty ONNX file whose card has its sha256: ONNX Runtime refuses it.
    let mut card = front_card.clone();
    card.onnx_file = "empty.onnx".into();
    card.onnx_sha256 = sha256_hex(b"");
    std::fs::write(models.join("empty.onnx"), b"").unwrap();
    let empty_card = models.join("front-empty.card.json");
    std::fs::write(&empty_card, serde_json::to_string(&card).unwrap()).unwrap();
    let mut c = good.clone();
    c.models.front_card = empty_card;
    let p = write_config(&dir, "empty.toml", &c);
    expect_run_exit_2(&p, &[], &["empty.onnx"]);
}

fn env_secs(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The number after `key` on the daemon's exit summary line (`ticks N  deadline misses N
/// received N ... kernel-dropped datagrams N ...`).
fn exit_summary_count(stdout: &str, key: &str) -> i64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("ticks "))
        .unwrap_or_else(|| panic!("no exit summary in:\n{stdout}"));
    let mut words = line.split_whitespace();
    words
        .find(|w| *w == key)
        .and_then(|_| words.next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no {key:?} count in {line:?}"))
}

fn median(v: &mut [u64]) -> u64 {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

/// The recorded flood: `GVF_FLOOD_SECONDS` (default 60) at 10× the message rate with
/// 131k-point clouds from radar_front at 20 Hz, default queue. Run by `scripts/flood.sh`
/// (release build); prints the figures and checks the limits: RSS growth ≤ 5 MB after a 5 s
/// warm-up, deadline misses ≤ 0.1%, every message counted, ticks on the newest data, a clean
/// SIGTERM stop within 200 ms.
#[test]
#[ignore = "recorded run: scripts/flood.sh (60 s)"]
fn flood_recorded_run() {
    let secs = env_secs("GVF_FLOOD_SECONDS", 60);
    in_netns_with_url(module_path!(), "flood_recorded_run", Some(BIG_URL), || {
        let dir = TempDir::new("rel-flood-run");
        let cards = model_cards(&dir.join("models"));
        let cfg = base_config(&dir, &cards);
        let secs_s = secs.to_string();
        let (o, summary, rss, stopped) = flood(
            &cfg,
            &dir,
            &[
                "--duration",
                &secs_s,
                "--factor",
                "10",
                "--big-points",
                "131072",
                "--seq-points",
            ],
            libc::SIGTERM,
        );
        let last = o.stats.last().expect("monitor_stats_t").clone();
        let seq: Vec<(i64, i32)> = summary["seq"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p[0].as_i64().unwrap(), p[1].as_i64().unwrap() as i32))
            .collect();
        let (t0, t1) = (seq[0].0 + 1_000_000, seq.last().unwrap().0);
        let mut fresh = 0;
        let mut n = 0;
        for s in o.safety.iter().filter(|s| s.utime > t0 && s.utime < t1) {
            let newest = seq.partition_point(|&(u, _)| u <= s.utime);
            n += 1;
            if (0..3).any(|b| newest > b && seq[newest - 1 - b].1 == s.front_points) {
                fresh += 1;
            }
        }
        // RSS: the samples after the 5 s warm-up (one per second).
        let warm = rss.get(5).copied().unwrap_or(0);
        let peak_after = rss.iter().skip(5).copied().max().unwrap_or(0);
        let end = rss.last().copied().unwrap_or(0);
        let growth_kib = peak_after.saturating_sub(warm);
        let mut lat: Vec<u64> = o
            .stats
            .iter()
            .map(|s| s.latency_p99_us.max(0) as u64)
            .collect();
        let miss_ppm = last.deadline_misses * 1_000_000 / last.ticks.max(1);
        println!("FLOOD RESULT ({secs} s, 10x rate, 131072-point clouds at 20 Hz)");
        println!(
            "  sent: {} input messages, legit {:?}",
            summary["input_msgs"], summary["legit"]
        );
        println!(
            "  daemon: ticks {} deadline misses {} ({:.4}%) received {} dropped {} malformed {} stale {}",
            last.ticks,
            last.deadline_misses,
            miss_ppm as f64 / 1e4,
            last.msgs_received,
            last.msgs_dropped,
            last.msgs_malformed,
            last.msgs_stale
        );
        println!(
            "  tick compute p99 {} µs max {} µs (last interval); median per-second input-to-output p99 {} µs",
            last.tick_compute_p99_us,
            last.tick_compute_max_us,
            median(&mut lat)
        );
        println!(
            "  RSS KiB: at 5 s {warm}, peak after {peak_after}, end {end}, growth {growth_kib} KiB; samples {rss:?}"
        );
        println!("  newest-data ticks: {fresh} of {n}");
        println!(
            "  SIGTERM stop: {:.1} ms, exit {:?}",
            stopped.stop_ms, stopped.status
        );
        // Every message sent was received, or lost below the daemon and counted: seen by the bus
        // witness but never decoded (inside liblcm), or with a datagram dropped by the kernel.
        // The daemon's exit summary has the final counts (the last monitor_stats_t can predate
        // the flood's last messages).
        let received = exit_summary_count(&stopped.stdout, "received");
        let kernel_dropped = exit_summary_count(&stopped.stdout, "datagrams");
        let undelivered = exit_summary_count(&stopped.stdout, "undelivered");
        let witnessed = exit_summary_count(&stopped.stdout, "witnessed");
        let witness_drops = exit_summary_count(&stopped.stdout, "drops");
        let lost = summary["input_msgs"].as_i64().unwrap() - received;
        println!(
            "  lost below the daemon: {lost} messages (exit summary: received {received}); \
             undelivered (seen by the bus witness, never decoded) {undelivered}; \
             kernel-dropped datagrams {kernel_dropped}; witnessed {witnessed}, witness drops \
             {witness_drops}"
        );
        println!("{}", stopped.stdout);
        assert!(stopped.status.success(), "{}", stopped.stderr);
        assert!(growth_kib <= 5 * 1024, "RSS grew {growth_kib} KiB");
        assert!(
            miss_ppm <= 1000,
            "deadline misses {} of {}",
            last.deadline_misses,
            last.ticks
        );
        assert!(
            lost >= 0 && lost <= undelivered + kernel_dropped,
            "messages lost uncounted: {lost} lost, {undelivered} undelivered and \
             {kernel_dropped} datagrams counted"
        );
        assert!(fresh * 10 >= n * 9, "ticks on old data: {fresh} of {n}");
        assert!(
            stopped.stop_ms <= 200.0,
            "stop took {:.1} ms",
            stopped.stop_ms
        );
    });
}

/// The soak: `GVF_SOAK_SECONDS` (default 3600) at 20 Hz with `gvf-tools sim
/// --closed-loop` (scenario `GVF_SOAK_SCENARIO`, default `random`), one episode after another
/// (seeds 1, 2, …; an episode ends at a collision or its time limit, and the next simulator
/// process starts at once, as a restarted publisher) until the time is up. Run by `scripts/soak.sh`
/// inside a private namespace; prints RSS over time, schedule drift against the wall clock,
/// tick gaps, deadline misses and the daemon's histograms (kept in `GVF_SOAK_OUT` if set).
#[test]
#[ignore = "recorded run: scripts/soak.sh (one hour)"]
fn soak_recorded_run() {
    let secs = env_secs("GVF_SOAK_SECONDS", 3600);
    let scenario = std::env::var("GVF_SOAK_SCENARIO").unwrap_or_else(|_| "random".into());
    assert!(
        gvf_tests::in_private_netns(),
        "run through scripts/soak.sh (a private namespace)"
    );
    let dir = TempDir::new("rel-soak");
    let cards = model_cards(&dir.join("models"));
    let mut cfg = base_config(&dir, &cards);
    if let Some(out) = std::env::var_os("GVF_SOAK_OUT") {
        cfg.telemetry.histogram_dir = PathBuf::from(out).join("hgrm");
    }
    let config = write_config(&dir, "soak.toml", &cfg);
    let mut bus = output_bus();
    let mut d = Daemon::start(&config);
    wait_ticking(&mut bus, &mut d);
    bus.inbox.borrow_mut().clear();
    // The simulator in closed loop, or (GVF_SOAK_FEED=python) the open-loop Python feed.
    let python_feed = std::env::var("GVF_SOAK_FEED").is_ok_and(|v| v == "python");
    let peer = python_feed.then(PythonPeer::new);
    let wall0 = Instant::now();
    let spawn_feed = |seed: u64, remaining_s: u64| {
        let mut c = match &peer {
            Some(peer) => {
                let mut c = python_command(&peer.pythonpath, &peer_script("adversary.py"));
                c.args(["run", "--duration", &remaining_s.to_string()]);
                c
            }
            None => {
                let mut c = Command::new(tools_bin());
                c.args([
                    "sim",
                    "--scenario",
                    &scenario,
                    "--seed",
                    &seed.to_string(),
                    "--duration",
                    &remaining_s.to_string(),
                    "--closed-loop",
                ]);
                c
            }
        };
        c.stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut sim = ChildGuard::spawn(c);
        let out = sim.take_stdout_reader();
        let err = sim.take_stderr_reader();
        (sim, out, err)
    };
    let text = |h: Option<std::thread::JoinHandle<Vec<u8>>>| {
        h.map(|h| String::from_utf8_lossy(&h.join().unwrap_or_default()).into_owned())
            .unwrap_or_default()
    };
    let mut seed = 1u64;
    let (mut sim, mut sim_out, mut sim_err) = spawn_feed(seed, secs);
    // One line per finished episode: the simulator's summary.
    let mut episodes: Vec<String> = Vec::new();
    let mut first: Option<(i64, i64, Instant)> = None; // (tick, utime, wall) of the first tick seen
    let mut last_tick: Option<(i64, i64, Instant)> = None;
    let (mut ticks_seen, mut gaps, mut fail_safe_ticks) = (0u64, 0i64, 0u64);
    let mut rss = Vec::new();
    let mut last_stats: Option<MonitorStats> = None;
    let mut next_rss = Instant::now();
    loop {
        bus.handle_for(Duration::from_millis(200));
        for (ch, data) in bus.inbox.borrow_mut().drain(..) {
            match ch.as_str() {
                "SAFETY_STATE" => {
                    let s = SafetyState::decode(&data).expect("SAFETY_STATE decodes");
                    let now = Instant::now();
                    if let Some((t, _, _)) = last_tick {
                        gaps += (s.tick - t - 1).max(0);
                    }
                    first.get_or_insert((s.tick, s.utime, now));
                    last_tick = Some((s.tick, s.utime, now));
                    ticks_seen += 1;
                    if is_fail_safe(&s) {
                        fail_safe_ticks += 1;
                    }
                }
                "SAFETY_MONITOR_STATS" => last_stats = MonitorStats::decode(&data).ok(),
                _ => {}
            }
        }
        if Instant::now() >= next_rss {
            rss.push((wall0.elapsed().as_secs(), rss_kib(d.pid()).unwrap_or(0)));
            next_rss += Duration::from_secs(10);
        }
        assert!(d.running(), "gvf-safetyd died during the soak");
        if sim.wait_timeout(Duration::ZERO).is_some() {
            let (o, e) = (text(sim_out.take()), text(sim_err.take()));
            assert!(!e.contains("panicked"), "simulator seed {seed}: {e}");
            episodes.push(format!("seed {seed}: {}", o.trim()));
            let elapsed = wall0.elapsed().as_secs();
            if python_feed || elapsed + 1 >= secs {
                break;
            }
            seed += 1;
            (sim, sim_out, sim_err) = spawn_feed(seed, secs - elapsed);
        }
        assert!(
            wall0.elapsed() < Duration::from_secs(secs + 120),
            "the simulator did not finish"
        );
    }
    let stopped = d.stop(libc::SIGTERM);
    let (f, l) = (first.expect("ticks seen"), last_tick.unwrap());
    let grid_us = (l.1 - f.1) - (l.0 - f.0) * PERIOD_US;
    let wall_us = l.2.duration_since(f.2).as_micros() as i64;
    let drift_us = (l.1 - f.1) - wall_us;
    let warm = rss.iter().find(|(t, _)| *t >= 60).map_or(0, |r| r.1);
    let peak = rss
        .iter()
        .filter(|(t, _)| *t >= 60)
        .map(|r| r.1)
        .max()
        .unwrap_or(0);
    let stats = last_stats.expect("monitor_stats_t");
    let feed = if python_feed {
        "open-loop Python feed (adversary.py run)".to_string()
    } else {
        format!("gvf-tools sim --scenario {scenario} --closed-loop")
    };
    println!("SOAK RESULT ({secs} s at 20 Hz, {feed})");
    let collisions = episodes
        .iter()
        .filter(|e| !e.contains("collision: None"))
        .count();
    println!(
        "  simulator: {} episodes ({collisions} ended by a collision)",
        episodes.len()
    );
    for e in &episodes {
        println!("    {e}");
    }
    println!(
        "  ticks seen {ticks_seen}, gaps {gaps}, fail-safe ticks {fail_safe_ticks}; daemon ticks {} deadline misses {} fail-safe entries {}",
        stats.ticks, stats.deadline_misses, stats.fail_safe_entries
    );
    println!(
        "  schedule: off-grid {grid_us} µs; tick time vs wall clock over {:.1} s: {drift_us} µs (receive-side jitter included)",
        wall_us as f64 * 1e-6
    );
    println!(
        "  RSS KiB at 60 s {warm}, peak after {peak}, growth {} KiB",
        peak.saturating_sub(warm)
    );
    println!("  RSS samples (s, KiB): {rss:?}");
    println!(
        "  received {} malformed {} stale {} dropped {}",
        stats.msgs_received, stats.msgs_malformed, stats.msgs_stale, stats.msgs_dropped
    );
    println!(
        "  SIGTERM stop {:.1} ms\n{}",
        stopped.stop_ms, stopped.stdout
    );
    assert!(stopped.status.success(), "{}", stopped.stderr);
    assert_eq!(grid_us, 0, "ticks left the grid");
    // The wall times are taken when a 200 ms batch of bus messages is drained, so this
    // comparison resolves 200 ms at best; the grid check above is the exact one.
    assert!(
        drift_us.abs() < 250_000,
        "schedule drifted {drift_us} µs against the wall clock"
    );
    assert!(peak.saturating_sub(warm) <= 5 * 1024, "RSS grew");
    assert!(
        gaps * 1000 <= ticks_seen as i64,
        "{gaps} ticks missing of {ticks_seen}"
    );
}

/// One forged radar_front cloud stamped 400 ms ahead (inside the default 500 ms future
/// tolerance) should not hide the real radar: the latch keeps it because it is "newer", then
/// rejected every genuine cloud as stale until their stamps passed it, so the forged (empty)
/// cloud masked the target and, once its receive time was 200 ms old, forced fail-safe.
/// Regression test (fixed in `latch.rs`).
#[test]
fn future_stamped_forgery_does_not_mask_the_sensor() {
    let _g = heavy();
    in_netns_with_url(
        module_path!(),
        "future_stamped_forgery_does_not_mask_the_sensor",
        None,
        || {
            let dir = TempDir::new("rel-future-spoof");
            let cards = model_cards(&dir.join("models"));
            let cfg = base_config(&dir, &cards);
            let config = write_config(&dir, "spoof.toml", &cfg);
            let peer = PythonPeer::new();
            let mut bus = output_bus();
            let mut d = Daemon::start(&config);
            wait_ticking(&mut bus, &mut d);
            let summary = run_adversary(
                &peer,
                &mut bus,
                &[
                    "--duration",
                    "3",
                    "--attack-at",
                    "1.5",
                    "--spoof-future",
                    "400",
                ],
                Duration::from_secs(60),
            );
            bus.handle_for(Duration::from_millis(300));
            let _ = d.stop(libc::SIGINT);
            let spoof_us = summary["spoof_us"].as_i64().unwrap();
            let o = decode_outputs(&bus);
            let after: Vec<&SafetyState> = o
                .safety
                .iter()
                .filter(|s| s.utime > spoof_us + PERIOD_US && s.utime < spoof_us + 1_000_000)
                .collect();
            let masked = after
                .iter()
                .filter(|s| !(29.0..=31.5).contains(&s.front_range_m))
                .count();
            let fail_safe = after.iter().filter(|s| is_fail_safe(s)).count();
            assert!(
                masked == 0 && fail_safe == 0,
                "one forged message: target lost in {masked} ticks, fail-safe in {fail_safe} of {}",
                after.len()
            );
        },
    );
}

/// A log whose last event carries a far-future stamp (a bit flip in a header, a bogus clock)
/// must not make `replay` tick through the gap (it used to tick at 20 Hz up to that stamp:
/// here ~11.6 days, 2·10⁷ ticks, gigabytes of output). Regression test; fixed by
/// `tick.replay_max_gap_s`.
#[test]
fn replay_of_a_log_with_a_far_future_stamp_stays_bounded() {
    let dir = TempDir::new("rel-replay-gap");
    let cards = model_cards(&dir.join("models"));
    let cfg = base_config(&dir, &cards);
    let config = write_config(&dir, "gap.toml", &cfg);
    let input = dir.join("gap.lcmlog");
    input_log(&input, 2);
    let mut bytes = std::fs::read(&input).unwrap();
    let mut w = LogWriter::new(Vec::new());
    w.write_event(1_700_000_000_000_000 + 1_000_000_000_000, "GVF_NOISE", &[0])
        .unwrap();
    bytes.extend_from_slice(&w.into_inner().unwrap());
    std::fs::write(&input, &bytes).unwrap();
    let out = dir.join("out.lcmlog");
    let mut c = Command::new(daemon_bin());
    c.args(["replay", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .arg("--config")
        .arg(&config);
    c.stdout(Stdio::null()).stderr(Stdio::null());
    let mut g = ChildGuard::spawn(c);
    let done = g.wait_timeout(Duration::from_secs(60));
    let size = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
    let status = done.unwrap_or_else(|| {
        panic!("replay of 2 s of data still running after 60 s, output {size} bytes")
    });
    assert!(status.success(), "replay failed: {status:?}");
    assert!(size > 0, "replay wrote nothing");
    assert!(size < 1 << 20, "replay of 2 s of data wrote {size} bytes");
}

/// liblcm (Debian 1.3.4 and pip 1.5.3 alike, checked with strace: `IP_MULTICAST_TTL` 1) takes
/// the last of repeated URL options; the daemon's TTL policy reads the first, so
/// `?ttl=0&ttl=1` passed the check and multicast with TTL 1. Regression test (the policy
/// now reads the last one).
#[test]
fn ttl_policy_sees_the_ttl_liblcm_uses() {
    let c = Config::default();
    for url in [
        "udpm://239.255.76.67:7667?ttl=0&ttl=1",
        "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=65536&ttl=3",
    ] {
        assert!(
            gvf_safetyd::run::check_bus_policy(url, &c).is_err(),
            "{url} passes the TTL 0 policy"
        );
    }
}

/// The daemon needs no privilege: a replay runs as `nobody` (uid/gid 65534, no groups, no
/// capabilities, `no_new_privs`) when the test runs as root, else as the current user.
#[test]
fn daemon_runs_unprivileged() {
    let dir = TempDir::new("rel-unprivileged");
    let cards = model_cards(&dir.join("models"));
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o777)).unwrap();
    let mut cfg = base_config(&dir, &cards);
    cfg.telemetry.histogram_dir = out.join("hgrm");
    let config = write_config(&dir, "nobody.toml", &cfg);
    let input = dir.join("in.lcmlog");
    input_log(&input, 2);
    let out_log = out.join("out.lcmlog");
    // SAFETY: plain syscall.
    let root = unsafe { libc::geteuid() } == 0;
    let mut c = if root {
        let mut c = Command::new("setpriv");
        c.args([
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            "--inh-caps=-all",
            "--bounding-set=-all",
            "--no-new-privs",
        ])
        .arg(daemon_bin());
        c
    } else {
        Command::new(daemon_bin())
    };
    c.args(["replay", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(&out_log)
        .arg("--config")
        .arg(&config);
    let o = run_with_timeout(c, Duration::from_secs(120));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "unprivileged replay failed ({}): {stderr}",
        if root { "nobody" } else { "user" }
    );
    let events = LogReader::open(&out_log).unwrap().count();
    assert!(events >= 3 * 30, "only {events} output events");
    if root {
        use std::os::unix::fs::MetadataExt;
        assert_eq!(
            std::fs::metadata(&out_log).unwrap().uid(),
            65534,
            "output not written by nobody"
        );
    }
}

/// Receive `n` ego states published while the receive side handles nothing (the receive thread
/// not scheduled), then handle them all: the counts (with the bus witness's), and the newest
/// queued message.
fn starved_receive(
    lcm_queue_messages: usize,
    n: i64,
) -> (gvf_safetyd::input::InputCounts, Option<i64>) {
    starved_receive_with(lcm_queue_messages, n, 0)
}

/// [`starved_receive`], with `unknown` messages on a channel the daemon does not consume
/// published after the ego states.
fn starved_receive_with(
    lcm_queue_messages: usize,
    n: i64,
    unknown: usize,
) -> (gvf_safetyd::input::InputCounts, Option<i64>) {
    use gvf_safetyd::input::{InputCounters, InputDecoder, InputMsg};
    use gvf_safetyd::run::{Clock, MockClock};
    use std::sync::Arc;

    let config = Config::default();
    let counters = Arc::new(InputCounters::default());
    let decoder = InputDecoder::new(&config, counters.clone());
    let handover = gvf_safetyd::bus::HandOver::new(config.sensors.len(), 64, 1 << 20);
    let clock: Arc<dyn Clock> = Arc::new(MockClock::new(1_000_000));
    let mut lcm = gvf_safetyd::bus::receiver(
        BIG_URL,
        &decoder,
        &handover,
        &clock,
        false,
        lcm_queue_messages,
    )
    .unwrap();
    let (group, port) = gvf_safetyd::bus::udpm_endpoint(BIG_URL).unwrap();
    let stop = Arc::new(gvf_safetyd::run::StopSignal::default());
    let witness = gvf_safetyd::bus::Witness::open(group, port)
        .unwrap()
        .spawn(decoder.clone(), stop.clone())
        .unwrap();
    let mut publisher = gvf_lcm::Lcm::new(BIG_URL).unwrap();
    for k in 1..=n {
        let ego = EgoState {
            utime: k,
            ..Default::default()
        };
        publisher.publish("EGO_STATE", &ego.encode()).unwrap();
    }
    for _ in 0..unknown {
        publisher.publish("SOMEONE_ELSES", &[0; 16]).unwrap();
    }
    // Wait until the witness has seen them all, then give liblcm's own thread as long again
    // to read them off its socket, before handling anything.
    let t0 = Instant::now();
    while counters.snapshot().witnessed < n as u64 && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(t0.elapsed() + Duration::from_millis(200));
    while lcm.handle_timeout(Duration::from_millis(200)).unwrap() == gvf_lcm::HandleOutcome::Handled
    {
    }
    let newest = handover.drain().last().map(|m| match m {
        InputMsg::Ego { ego, .. } => ego.utime,
        InputMsg::Cloud { .. } => -1,
    });
    stop.request();
    witness.join().unwrap();
    (counters.snapshot(), newest)
}

/// The input channels and the rest have disjoint liblcm subscriptions, each with its own limit:
/// 100 ego states then 100 messages on another channel, published while nothing is handled,
/// give all 100 inputs and one queue's worth (liblcm keeps limit + 1) of unknown-channel
/// messages. With a catch-all that also matched the inputs, the inputs would have used up its
/// limit and no unknown message would have been kept; such an overlap also let the raw-input
/// backlog grow without bound under overload (liblcm's limits are per-subscription counters).
#[test]
fn inputs_and_other_channels_have_separate_liblcm_queues() {
    in_netns_with_url(
        module_path!(),
        "inputs_and_other_channels_have_separate_liblcm_queues",
        Some(BIG_URL),
        || {
            let (c, newest) = starved_receive_with(256, 100, 100);
            eprintln!("{c:?}");
            assert_eq!(c.received, 100);
            assert_eq!(newest, Some(100));
            let limit = gvf_safetyd::bus::OTHER_QUEUE_MESSAGES as u64;
            assert!(
                (limit..=limit + 1).contains(&c.unknown_channel),
                "unknown channel counted {}, expected the other queue's {limit} (+1)",
                c.unknown_channel
            );
        },
    );
}

/// S10: liblcm drops the newest message, uncounted, when the subscription's queue is full, which
/// happens when the receive thread is not scheduled for a while. With the daemon's queue size
/// (`bus.lcm_queue_messages`, 256) 200 messages published meanwhile all reach the decoder, the
/// hand-over queue (64) keeps the newest and counts the rest as dropped; with liblcm's default
/// of 30 most are lost before the daemon sees them, the newest among them.
#[test]
fn a_starved_receive_thread_loses_nothing_inside_liblcm() {
    in_netns_with_url(
        module_path!(),
        "a_starved_receive_thread_loses_nothing_inside_liblcm",
        Some(BIG_URL),
        || {
            let (c, newest) = starved_receive(Config::default().bus.lcm_queue_messages, 200);
            assert_eq!(c.received, 200, "messages lost inside liblcm");
            assert_eq!(c.dropped, 200 - 64, "hand-over drops not counted");
            assert_eq!(newest, Some(200), "the newest message was not kept");
            assert_eq!((c.witnessed, c.undelivered()), (200, 0));
            // liblcm's default queue loses most of them, the newest among them; the witness
            // counts every one that never reached the decoder.
            let (c, newest) = starved_receive(30, 200);
            eprintln!("liblcm's default queue: {c:?}, newest {newest:?}");
            assert!(c.received < 200, "liblcm's default queue kept everything");
            assert!(
                newest < Some(200),
                "liblcm kept the newest with a full queue"
            );
            assert_eq!(c.witnessed, 200);
            assert_eq!(c.undelivered(), 200 - c.received);
        },
    );
}
