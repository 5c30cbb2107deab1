//! gvf-safetyd end to end: the binary's start-up refusals (exit code 2 before any tick),
//! replay determinism, the in-process demo of its pipeline (`gvf-tools demo`), and the closed
//! loop with the simulator in lockstep over real `udpm://` inside a private network namespace,
//! checked by an independent Python LCM peer and recorded by `lcm-logger` (record == resim).
//!
//! Models: the shipped `models/*.card.json` when all three exist; otherwise hand-built models
//! written in the test with the trainer's ONNX exporter (one Gemm + Sigmoid whose logit is
//! `0.4 · (gap − box length)`), never a checked-in placeholder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use gvf_core::features::{FRONT_SCHEMA, REAR_SCHEMA, SPEED_SCHEMA};
use gvf_core::model_card::ModelCard;
use gvf_core::{Cumulant, FeatureSchema, GAMMAS};
use gvf_safetyd::Config;
use gvf_tests::{
    in_netns, lcm_tool, netns_command, peer_script, poll_until, python_command, record_sim_log,
    run_with_timeout, workspace_bin, workspace_root, ChildGuard, PythonPeer, TempDir,
};
use gvf_train::card::{export_layers, CardInputs};
use msg_types::log::{LogEvent, LogReader, LogWriter};
use msg_types::{AccCommand, LcmMessage, SimTruth};
use onnx_protobuf::Message as _;
use sha2::{Digest, Sha256};

const D_MIN_M: f64 = 4.0;

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A hand-built model: logit = k · raw[column] (schema scale undone), all horizons alike.
fn write_model(
    dir: &Path,
    cumulant: Cumulant,
    schema: &FeatureSchema,
    column: Option<(&str, f32)>,
) -> PathBuf {
    let (f, h) = (schema.len(), GAMMAS.len());
    let mut weight = vec![0.0f32; h * f];
    let mut bias = vec![0.0f32; h];
    for o in 0..h {
        match column {
            Some((col, k)) => {
                let i = schema.column(col).expect("column");
                weight[o * f + i] = k * schema.scale[i];
            }
            None => bias[o] = 0.0,
        }
    }
    let layers = [gvf_train::net::LayerWeights {
        in_dim: f,
        out_dim: h,
        weight,
        bias,
    }];
    let inputs = CardInputs::hand_set(cumulant, "hand-built test model (tests/it/daemon.rs)");
    export_layers(dir, cumulant.as_str(), &layers, &inputs).expect("export")
}

/// The three model cards to use: shipped, or hand-built into `dir`.
fn model_cards(dir: &Path) -> ([PathBuf; 3], &'static str) {
    let shipped = Cumulant::ALL.map(|c| workspace_root().join("models").join(c.card_file_name()));
    if shipped.iter().all(|p| p.exists()) {
        return (shipped, "shipped models");
    }
    std::fs::create_dir_all(dir).unwrap();
    (
        [
            write_model(
                dir,
                Cumulant::Front,
                &FRONT_SCHEMA,
                Some(("front_gap_minus_box_m", 0.4)),
            ),
            write_model(
                dir,
                Cumulant::Rear,
                &REAR_SCHEMA,
                Some(("rear_gap_minus_box_m", 0.4)),
            ),
            write_model(dir, Cumulant::Speed, &SPEED_SCHEMA, None),
        ],
        "hand-built models",
    )
}

/// The default config using `cards`.
fn config_with(cards: &[PathBuf; 3]) -> Config {
    let mut c = Config::default();
    c.models.front_card = cards[0].clone();
    c.models.rear_card = cards[1].clone();
    c.models.speed_card = cards[2].clone();
    c
}

/// A config file using `cards`, plus `extra` TOML appended.
fn write_config(path: &Path, cards: &[PathBuf; 3], extra: &str) {
    std::fs::write(path, format!("{}\n{extra}", config_with(cards).to_toml())).unwrap();
}

fn daemon() -> PathBuf {
    workspace_bin("gvf-safetyd")
}

pub(crate) fn read_log(path: &Path) -> Vec<LogEvent> {
    LogReader::open(path)
        .unwrap_or_else(|e| panic!("open {}: {e}", path.display()))
        .map(|e| e.expect("read event"))
        .collect()
}

/// (tick, channel) → data of the daemon's three per-tick outputs and its once-a-second
/// `gvf_quality_t` in a log.
pub(crate) fn outputs_by_tick(events: &[LogEvent]) -> BTreeMap<(i64, String), Vec<u8>> {
    let mut m = BTreeMap::new();
    for e in events {
        let tick = match e.channel.as_str() {
            "ACC_COMMAND" => AccCommand::decode(&e.data).map(|a| a.tick),
            "SAFETY_STATE" => msg_types::SafetyState::decode(&e.data).map(|s| s.tick),
            "REAR_ALERT" => msg_types::RearAlert::decode(&e.data).map(|r| r.tick),
            "GVF_QUALITY" => msg_types::GvfQuality::decode(&e.data).map(|q| q.tick),
            _ => continue,
        }
        .expect("daemon outputs decode");
        m.insert((tick, e.channel.clone()), e.data.clone());
    }
    m
}

/// Up to five keys of `a` whose output is missing from `b` or differs there.
pub(crate) fn differing_keys<'a>(
    a: &'a BTreeMap<(i64, String), Vec<u8>>,
    b: &BTreeMap<(i64, String), Vec<u8>>,
) -> Vec<&'a (i64, String)> {
    a.iter()
        .filter(|(k, v)| b.get(*k) != Some(*v))
        .map(|(k, _)| k)
        .take(5)
        .collect()
}

#[test]
fn print_config_prints_the_full_default_config() {
    let out = run_with_timeout(
        {
            let mut c = Command::new(daemon());
            c.arg("print-config");
            c
        },
        Duration::from_secs(30),
    );
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let mut parsed = Config::from_toml(&text, Path::new("print-config")).expect("parses back");
    // The model cards as they resolve now (absolute: the shipped models of this tree), the
    // rest the built-in default.
    let m = &parsed.models;
    let shipped = workspace_root().join("models").canonicalize().unwrap();
    for (card, name) in [
        (&m.front_card, "front_safety.card.json"),
        (&m.rear_card, "rear_safety.card.json"),
        (&m.speed_card, "speed.card.json"),
    ] {
        assert!(card.is_absolute(), "{card:?}");
        assert_eq!(card.canonicalize().unwrap(), shipped.join(name));
    }
    parsed.models = Config::default().models;
    assert_eq!(parsed, Config::default());
    for section in [
        "[tick]",
        "[bus]",
        "[[sensors]]",
        "[perception.zones]",
        "[controller]",
        "[rear_alert]",
        "[fail_safe]",
        "[quality]",
        "[models]",
    ] {
        assert!(text.contains(section), "missing {section}");
    }
}

/// `config`'s sensors are `rig` (ids, kinds, mountings, in order) on the simulator's car.
fn assert_matches_rig(label: &str, config: &Config, rig: &[gvf_sim::sensors::SensorSpec]) {
    let ids: Vec<&str> = config.sensors.iter().map(|s| s.id.as_str()).collect();
    let sim_ids: Vec<&str> = rig.iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids, sim_ids, "{label}");
    for (s, r) in config.sensors.iter().zip(rig) {
        assert_eq!(s.kind, r.kind(), "{label}: {}", s.id);
        let a = s.extrinsics.vehicle_from_sensor();
        let b = r.extrinsics.vehicle_from_sensor();
        assert!(
            (a.translation.vector - b.translation.vector).norm() < 1e-5,
            "{label}: {}",
            s.id
        );
        assert!(a.rotation.angle_to(&b.rotation) < 1e-5, "{label}: {}", s.id);
    }
    assert_eq!(config.perception.geometry, gvf_sim::EGO_GEOMETRY, "{label}");
}

#[test]
fn default_config_matches_the_simulator_rig() {
    let rig = gvf_sim::sensors::default_rig();
    assert_matches_rig("built-in default", &Config::default(), &rig);
}

/// `config/examples/NAME`, loaded by the daemon's loader.
fn example(name: &str) -> Config {
    let p = workspace_root().join("config/examples").join(name);
    gvf_safetyd::config::load(Some(&p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn the_simulator_rigs_match_the_shipped_examples() {
    let radar = gvf_sim::sensors::default_rig();
    assert_matches_rig("radar-only.toml", &example("radar-only.toml"), &radar);
    let lidar = gvf_sim::sensors::default_rig_with_lidar(128, 1024);
    assert_matches_rig("lidar-roof.toml", &example("lidar-roof.toml"), &lidar);
}

/// The `unknown sensor N` count of a replay's summary line.
fn unknown_sensor_count(stdout: &str) -> u64 {
    let (_, rest) = stdout
        .split_once("unknown sensor ")
        .unwrap_or_else(|| panic!("no summary in:\n{stdout}"));
    rest.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn the_lidar_example_uses_the_simulators_lidar_that_the_default_rig_ignores() {
    let dir = TempDir::new("daemon-lidar-example");
    let input = dir.join("lidar.lcmlog");
    let tools = workspace_bin("gvf-tools");
    record_sim_log(
        &tools,
        &input,
        "emergency-stop",
        1,
        3.0,
        &["--lidar", "16x256"],
    );
    let replay_stdout = |config: &Path| {
        let mut c = Command::new(daemon());
        c.args(["replay", "--in"])
            .arg(&input)
            .arg("--out")
            .arg(dir.join("out.lcmlog"))
            .arg("--config")
            .arg(config);
        let out = run_with_timeout(c, Duration::from_secs(120));
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{config:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        stdout
    };
    let examples = workspace_root().join("config/examples");
    let radar_only = replay_stdout(&examples.join("radar-only.toml"));
    assert!(unknown_sensor_count(&radar_only) > 0, "{radar_only}");
    let lidar = replay_stdout(&examples.join("lidar-roof.toml"));
    assert_eq!(unknown_sensor_count(&lidar), 0, "{lidar}");
}

/// Runs `gvf-safetyd replay` with `config` (and extra env) and expects exit code 2 with all of
/// `needles` in stderr and no output file (nothing ticked).
fn expect_exit_2(dir: &TempDir, config: &Path, env: &[(&str, &str)], needles: &[&str]) {
    let input = dir.join("empty.lcmlog");
    std::fs::write(&input, b"").unwrap();
    let out_path = dir.join("never.lcmlog");
    let _ = std::fs::remove_file(&out_path);
    let mut c = Command::new(daemon());
    c.args(["replay", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(&out_path)
        .arg("--config")
        .arg(config);
    for (k, v) in env {
        c.env(k, v);
    }
    let out = run_with_timeout(c, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{config:?}: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "stderr lacks {n:?}: {stderr}");
    }
    assert!(!out_path.exists(), "no tick may run: {stderr}");
}

#[test]
fn bad_config_models_and_library_exit_2_before_any_tick() {
    let dir = TempDir::new("daemon-exit2");
    let models = dir.join("models");
    std::fs::create_dir_all(&models).unwrap();
    let cards = [
        write_model(
            &models,
            Cumulant::Front,
            &FRONT_SCHEMA,
            Some(("front_gap_minus_box_m", 0.4)),
        ),
        write_model(
            &models,
            Cumulant::Rear,
            &REAR_SCHEMA,
            Some(("rear_gap_minus_box_m", 0.4)),
        ),
        write_model(&models, Cumulant::Speed, &SPEED_SCHEMA, None),
    ];
    let cfg = |name: &str, extra: &str| {
        let p = dir.join(name);
        write_config(&p, &cards, extra);
        p
    };
    let p = dir.join("unknown-key.toml");
    std::fs::write(&p, "[controller]\nbeta1 = 0.4\nbeta_2 = 0.9\n").unwrap();
    expect_exit_2(&dir, &p, &[], &["unknown-key.toml:3", "beta_2"]);
    let p = dir.join("wrong-type.toml");
    std::fs::write(&p, "[tick]\nrate_hz = \"fast\"\n").unwrap();
    expect_exit_2(&dir, &p, &[], &["wrong-type.toml:2", "rate_hz"]);
    let p = dir.join("betas.toml");
    std::fs::write(&p, "[controller]\nbeta1 = 0.9\nbeta2 = 0.5\n").unwrap();
    expect_exit_2(&dir, &p, &[], &["betas.toml:2", "controller.beta1"]);
    let p = dir.join("tau.toml");
    std::fs::write(&p, "[perception.zones]\ntau_s = -3.0\n").unwrap();
    expect_exit_2(&dir, &p, &[], &["tau.toml:2", "perception.zones.tau_s"]);
    let p = dir.join("engine.toml");
    std::fs::write(&p, "[models]\nengine = \"tensorrt\"\n").unwrap();
    expect_exit_2(&dir, &p, &[], &["engine.toml:2", "engine", "native"]);

    // Models: all good first (a replay runs and writes its OUT).
    let good = cfg("good.toml", "");
    let out_path = dir.join("ok.lcmlog");
    let mut c = Command::new(daemon());
    let input = sim_log(&dir, "emergency-stop", 3);
    c.args(["replay", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(&out_path)
        .arg("--config")
        .arg(&good);
    let out = run_with_timeout(c, Duration::from_secs(60));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out_path.exists());

    // Missing ONNX Runtime library.
    expect_exit_2(
        &dir,
        &good,
        &[("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")],
        &["ORT_DYLIB_PATH", "scripts/setup.sh"],
    );

    // sha256 differs from the card.
    let onnx = models.join("front.onnx");
    let original = std::fs::read(&onnx).unwrap();
    let mut tampered = original.clone();
    let last = tampered.len() - 1;
    tampered[last] ^= 1;
    std::fs::write(&onnx, &tampered).unwrap();
    expect_exit_2(&dir, &good, &[], &["front.onnx", "sha256"]);
    // Truncated ONNX with a matching sha256: ONNX Runtime refuses it.
    let truncated = &original[..original.len() / 2];
    std::fs::write(&onnx, truncated).unwrap();
    let mut card: ModelCard =
        serde_json::from_str(&std::fs::read_to_string(&cards[0]).unwrap()).unwrap();
    let good_card = card.clone();
    card.onnx_sha256 = sha256_hex(truncated);
    std::fs::write(&cards[0], serde_json::to_string(&card).unwrap()).unwrap();
    expect_exit_2(&dir, &good, &[], &["front.onnx"]);
    // Wrong shape: a model with F+1 inputs under a correct card.
    let f = FRONT_SCHEMA.len() + 1;
    let layers = [gvf_train::net::LayerWeights {
        in_dim: f,
        out_dim: 3,
        weight: vec![0.0; 3 * f],
        bias: vec![0.0; 3],
    }];
    let bytes = gvf_train::onnx_export::build_model(&layers, &[])
        .unwrap()
        .write_to_bytes()
        .unwrap();
    std::fs::write(&onnx, &bytes).unwrap();
    card.onnx_sha256 = sha256_hex(&bytes);
    std::fs::write(&cards[0], serde_json::to_string(&card).unwrap()).unwrap();
    expect_exit_2(&dir, &good, &[], &["front.onnx", "test prediction"]);
    // Feature schema mismatch.
    std::fs::write(&onnx, &original).unwrap();
    let mut card = good_card.clone();
    card.feature_schema.version += 1;
    std::fs::write(&cards[0], serde_json::to_string(&card).unwrap()).unwrap();
    expect_exit_2(&dir, &good, &[], &["front.card.json", "version"]);
    // Missing card.
    std::fs::remove_file(&cards[0]).unwrap();
    expect_exit_2(&dir, &good, &[], &["models.front_card", "does not exist"]);
}

/// An open-loop simulator log (no network): the daemon's replay input.
fn sim_log(dir: &TempDir, scenario: &str, seed: u64) -> PathBuf {
    let path = dir.join(format!("{scenario}-{seed}.lcmlog"));
    record_sim_log(
        &workspace_bin("gvf-tools"),
        &path,
        scenario,
        seed,
        12.0,
        &[],
    );
    path
}

fn replay(input: &Path, output: &Path, config: &Path) {
    let (code, stderr) = replay_status(input, output, config);
    assert_eq!(code, Some(0), "replay: {stderr}");
}

#[test]
fn an_output_that_cannot_be_written_exits_3_and_a_bad_argument_exits_2() {
    let dir = TempDir::new("daemon-exit-codes");
    let (cards, _) = model_cards(&dir.join("models"));
    let config = dir.join("gvf.toml");
    write_config(&config, &cards, "");
    let input = sim_log(&dir, "emergency-stop", 1);
    // /dev/full opens, then every write fails (ENOSPC): an I/O failure during the run.
    let mut c = Command::new(daemon());
    c.args(["replay", "--in"])
        .arg(&input)
        .args(["--out", "/dev/full", "--config"])
        .arg(&config);
    let out = run_with_timeout(c, Duration::from_secs(120));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("/dev/full: cannot write the output: "),
        "the error names the file and its cause: {stderr}"
    );
    let mut c = Command::new(daemon());
    c.args(["replay", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(dir.join("never.lcmlog"))
        .args(["--speed", "0", "--config"])
        .arg(&config);
    let out = run_with_timeout(c, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--speed: 0 must be a positive number"),
        "{stderr}"
    );
    assert!(!dir.join("never.lcmlog").exists());
}

#[test]
fn gvf_tools_follows_the_daemons_exit_codes() {
    let run = |args: &[&str]| {
        let mut c = Command::new(workspace_bin("gvf-tools"));
        c.args(args);
        let out = run_with_timeout(c, Duration::from_secs(60));
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, stderr) = run(&["sim", "--scenario", "nosuch", "--out", "/tmp/never.lcmlog"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--scenario nosuch"), "{stderr}");
    let (code, stderr) = run(&["sim", "--scenario", "emergency-stop"]);
    assert_eq!(code, Some(2), "neither --out nor --closed-loop: {stderr}");
    let (code, stderr) = run(&["sim", "--scenario", "emergency-stop", "--out", "/dev/full"]);
    assert_eq!(code, Some(3), "a log that cannot be written: {stderr}");
}

/// `gvf-safetyd replay --in INPUT --out OUTPUT`: its exit code and stderr.
pub(crate) fn replay_status(input: &Path, output: &Path, config: &Path) -> (Option<i32>, String) {
    let mut c = Command::new(daemon());
    c.args(["replay", "--in"])
        .arg(input)
        .arg("--out")
        .arg(output)
        .arg("--config")
        .arg(config);
    let out = run_with_timeout(c, Duration::from_secs(120));
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn replay_never_overwrites_its_input_and_refuses_logs_it_cannot_replay() {
    let dir = TempDir::new("daemon-replay-mistakes");
    let (cards, _) = model_cards(&dir.join("models"));
    let config = dir.join("gvf.toml");
    write_config(&config, &cards, "");
    let input = sim_log(&dir, "emergency-stop", 2);
    let original = std::fs::read(&input).unwrap();
    // The same file as output: directly, through a symbolic link and through a hard link.
    std::os::unix::fs::symlink(&input, dir.join("link.lcmlog")).unwrap();
    std::fs::hard_link(&input, dir.join("hard.lcmlog")).unwrap();
    for out in [
        input.clone(),
        dir.join("link.lcmlog"),
        dir.join("hard.lcmlog"),
    ] {
        let (code, stderr) = replay_status(&input, &out, &config);
        assert_eq!(code, Some(2), "{}: {stderr}", out.display());
        assert!(stderr.contains("the same file"), "{stderr}");
        assert_eq!(
            std::fs::read(&input).unwrap(),
            original,
            "the input is untouched"
        );
    }
    // Logs with nothing to replay: exit 2 naming the file and what it holds, no output.
    let out = dir.join("out.lcmlog");
    let empty = dir.join("empty.lcmlog");
    std::fs::write(&empty, b"").unwrap();
    let random = dir.join("random.lcmlog");
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let bytes: Vec<u8> = (0..50_000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    std::fs::write(&random, bytes).unwrap();
    let foreign = dir.join("foreign.lcmlog");
    let mut w = msg_types::log::LogWriter::create(&foreign).unwrap();
    for k in 0..10 {
        w.write_event(1_000 + k, "POSE", b"12345678payload")
            .unwrap();
    }
    w.into_inner().unwrap();
    let replayed = dir.join("replayed.lcmlog");
    replay(&input, &replayed, &config);
    for (log, needle) in [
        (&empty, "no LCM event in its 0 bytes"),
        (&random, "no LCM event in its 50000 bytes"),
        (&foreign, "POSE ×10"),
        (&replayed, "ACC_COMMAND ×"),
    ] {
        let (code, stderr) = replay_status(log, &out, &config);
        assert_eq!(code, Some(2), "{}: {stderr}", log.display());
        assert!(stderr.contains(needle), "{}: {stderr}", log.display());
        assert!(!out.exists(), "no output for {}", log.display());
    }
    // A torn tail: a warning naming the offset, and the whole events replay.
    let torn = dir.join("torn.lcmlog");
    std::fs::write(&torn, &original[..original.len() - 10]).unwrap();
    let (code, stderr) = replay_status(&torn, &out, &config);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("truncated log"), "{stderr}");
    let last_whole: u64 = {
        let mut r = msg_types::log::LogReader::open(&torn).unwrap();
        let mut end = 0u64;
        for ev in r.by_ref() {
            let ev = ev.unwrap();
            end += (msg_types::log::HEADER_LEN + ev.channel.len() + ev.data.len()) as u64;
        }
        end
    };
    assert!(stderr.contains(&format!("offset={last_whole}")), "{stderr}");
    assert!(out.exists());
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        !names.iter().any(|n| n.contains(".partial-")),
        "no partial file is left: {names:?}"
    );
}

#[test]
fn replay_of_the_same_log_is_byte_identical() {
    let dir = TempDir::new("daemon-replay");
    let (cards, which) = model_cards(&dir.join("models"));
    eprintln!("replay test with {which}");
    let config = dir.join("gvf.toml");
    write_config(&config, &cards, "");
    let input = sim_log(&dir, "follow-and-stop", 3);
    let (a, b) = (dir.join("a.lcmlog"), dir.join("b.lcmlog"));
    replay(&input, &a, &config);
    replay(&input, &b, &config);
    let (ba, bb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(!ba.is_empty());
    assert!(ba == bb, "two replays differ");
    let events = read_log(&a);
    let by_tick = outputs_by_tick(&events);
    let ticks: std::collections::BTreeSet<i64> = by_tick.keys().map(|k| k.0).collect();
    // 12 s at 20 Hz: ~240 ticks, each with the three outputs, stamped with the tick time, and
    // gvf_quality_t once a second (the first tick, then every 20th).
    assert!(ticks.len() >= 230, "{} ticks", ticks.len());
    let quality: Vec<i64> = by_tick
        .keys()
        .filter(|k| k.1 == "GVF_QUALITY")
        .map(|k| k.0)
        .collect();
    assert_eq!(by_tick.len(), ticks.len() * 3 + quality.len());
    assert!(quality.len() >= 11, "{quality:?}");
    assert!(quality.windows(2).all(|w| w[1] - w[0] == 20), "{quality:?}");
    let last = msg_types::GvfQuality::decode(
        &by_tick[&(quality[quality.len() - 1], "GVF_QUALITY".into())],
    )
    .unwrap();
    assert_eq!(last.num_rows, 18);
    assert!(last.matured_ticks[0] > 0, "{last:?}");
    assert!(events.iter().all(|e| e.channel != "SAFETY_MONITOR_STATS"));
    for e in events.iter().filter(|e| e.channel == "ACC_COMMAND") {
        assert_eq!(AccCommand::decode(&e.data).unwrap().utime, e.utime);
    }

    // A recorded run that skipped a slot (a deadline miss): the input with A's outputs minus
    // tick 100's ACC_COMMAND. Its replay skips tick 100 again and matches A before it.
    let skip = 100;
    let mut merged = read_log(&input);
    merged.extend(
        events
            .iter()
            .filter(|e| {
                e.channel != "ACC_COMMAND" || AccCommand::decode(&e.data).unwrap().tick != skip
            })
            .cloned(),
    );
    merged.sort_by_key(|e| e.utime);
    let skipped = dir.join("skipped.lcmlog");
    let mut w = LogWriter::new(std::fs::File::create(&skipped).unwrap());
    for e in &merged {
        w.write_event(e.utime, &e.channel, &e.data).unwrap();
    }
    w.flush().unwrap();
    let c = dir.join("c.lcmlog");
    replay(&skipped, &c, &config);
    let again = outputs_by_tick(&read_log(&c));
    let ran: std::collections::BTreeSet<i64> = again.keys().map(|k| k.0).collect();
    assert!(!ran.contains(&skip), "the skipped slot ran");
    assert!(ran.contains(&(skip - 1)) && ran.contains(&(skip + 1)));
    assert_eq!(ran.len(), ticks.len() - 1);
    for (k, v) in by_tick.range(..(skip, String::new())) {
        assert_eq!(again.get(k), Some(v), "tick {k:?} before the skip differs");
    }

    // `engine = onnxruntime`: its replays are byte-identical too, on the same ticks, and
    // command what the default native engine commands (the two engines' predictions differ by
    // rounding only).
    let mut c = config_with(&cards);
    assert_eq!(c.models.engine, gvf_safetyd::model::InferenceEngine::Native);
    c.models.engine = gvf_safetyd::model::InferenceEngine::Onnxruntime;
    let ort_config = dir.join("ort.toml");
    std::fs::write(&ort_config, c.to_toml()).unwrap();
    let (oa, ob) = (dir.join("oa.lcmlog"), dir.join("ob.lcmlog"));
    replay(&input, &oa, &ort_config);
    replay(&input, &ob, &ort_config);
    let boa = std::fs::read(&oa).unwrap();
    assert!(
        boa == std::fs::read(&ob).unwrap(),
        "two ONNX Runtime replays differ"
    );
    let ort_by_tick = outputs_by_tick(&read_log(&oa));
    assert_eq!(
        ort_by_tick.keys().collect::<Vec<_>>(),
        by_tick.keys().collect::<Vec<_>>()
    );
    for ((k, nat), ort) in by_tick.iter().zip(ort_by_tick.values()) {
        match k.1.as_str() {
            "ACC_COMMAND" => {
                let (o, n) = (
                    AccCommand::decode(ort).unwrap(),
                    AccCommand::decode(nat).unwrap(),
                );
                assert_eq!(o.mode, n.mode, "tick {}: mode", k.0);
                assert!(
                    (o.target_speed_mps - n.target_speed_mps).abs() < 1e-3
                        && (o.front_prediction - n.front_prediction).abs() < 1e-4,
                    "tick {}: ONNX Runtime {o:?} vs native {n:?}",
                    k.0
                );
            }
            "REAR_ALERT" => {
                let (o, n) = (
                    msg_types::RearAlert::decode(ort).unwrap(),
                    msg_types::RearAlert::decode(nat).unwrap(),
                );
                assert_eq!(o.level, n.level, "tick {}: rear alert level", k.0);
            }
            "SAFETY_STATE" => {
                let (o, n) = (
                    msg_types::SafetyState::decode(ort).unwrap(),
                    msg_types::SafetyState::decode(nat).unwrap(),
                );
                assert_eq!(o.status_flags, n.status_flags, "tick {}: status", k.0);
            }
            "GVF_QUALITY" => {
                let (o, n) = (
                    msg_types::GvfQuality::decode(ort).unwrap(),
                    msg_types::GvfQuality::decode(nat).unwrap(),
                );
                assert_eq!(o.unreliable, n.unreliable, "tick {}: unreliable", k.0);
                assert_eq!(o.counted_ticks, n.counted_ticks, "tick {}: counted", k.0);
                for (a, b) in o.rmse.iter().zip(&n.rmse) {
                    assert!(
                        (a.is_nan() && b.is_nan()) || (a - b).abs() < 1e-3,
                        "tick {}: RMSE {a} vs {b}",
                        k.0
                    );
                }
            }
            other => panic!("unexpected output channel {other}"),
        }
    }
}

#[test]
fn demo_runs_both_scenarios_closed_loop() {
    let dir = TempDir::new("daemon-demo");
    let (cards, which) = model_cards(&dir.join("models"));
    let config = dir.join("gvf.toml");
    write_config(&config, &cards, "");
    let mut c = Command::new(workspace_bin("gvf-tools"));
    c.args(["demo", "--config"]).arg(&config);
    let out = run_with_timeout(c, Duration::from_secs(300));
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!(
        "demo with {which}:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success());
    for name in ["emergency-stop", "follow-and-stop"] {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no {name} summary"));
        assert!(line.contains("collision none"), "{line}");
    }
    assert!(stdout.contains("p99.9") && stdout.contains("inference"));
}

#[test]
fn demo_set_up_failures_exit_2_like_the_daemon() {
    let dir = TempDir::new("daemon-demo-refusal");
    let mut c = Command::new(workspace_bin("gvf-tools"));
    c.args(["demo", "--config"]).arg(dir.join("missing.toml"));
    let out = run_with_timeout(c, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("missing.toml"), "{stderr}");
}

/// SIM_TRUTH of a log: (final gap to the lead, final ego speed, any collision).
fn truth_outcome(events: &[LogEvent]) -> (f64, f64, bool) {
    let truths: Vec<SimTruth> = events
        .iter()
        .filter(|e| e.channel == "SIM_TRUTH")
        .map(|e| SimTruth::decode(&e.data).unwrap())
        .collect();
    let last = truths.last().expect("SIM_TRUTH recorded");
    (
        last.lead_gap_m,
        last.ego_speed_mps,
        truths.iter().any(|t| t.collision != 0),
    )
}

#[test]
fn closed_loop_emergency_stop_over_udpm_with_python_peer_and_record_replay() {
    // Taken here, in the parent: the body runs in a child process inside the namespace.
    let _g = gvf_tests::heavy();
    in_netns(
        module_path!(),
        "closed_loop_emergency_stop_over_udpm_with_python_peer_and_record_replay",
        || {
            let dir = TempDir::new("daemon-live");
            let (cards, which) = model_cards(&dir.join("models"));
            eprintln!("closed loop with {which}");
            let config = dir.join("gvf.toml");
            let hgrm = dir.join("hgrm");
            write_config(&config, &cards, "");
            let text = std::fs::read_to_string(&config).unwrap();
            std::fs::write(
                &config,
                text.replace(
                    "histogram_dir = \"\"",
                    &format!("histogram_dir = {:?}", hgrm.display().to_string()),
                ),
            )
            .unwrap();

            // Recorder first, then the daemon, the Python peer, and last the simulator.
            let live_log = dir.join("live.lcmlog");
            let mut logger_cmd = Command::new(lcm_tool("lcm-logger"));
            logger_cmd
                .args(["-q", "--flush-interval=10"])
                .arg(&live_log)
                .stdout(Stdio::null());
            let mut logger = ChildGuard::spawn(logger_cmd);

            // The daemon records its own run too: the inputs its ticks took and its outputs.
            let record = dir.join("record.lcmlog");
            let mut dcmd = netns_command(daemon());
            dcmd.args(["run", "--config"])
                .arg(&config)
                .arg("--record")
                .arg(&record)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            let mut d = ChildGuard::spawn(dcmd);
            let d_out = d.take_stdout_reader().unwrap();
            let d_err = d.take_stderr_reader().unwrap();
            // Wait until the daemon ticks (its ACC_COMMANDs reach the logger).
            let ticking = poll_until(Duration::from_secs(30), Duration::from_millis(50), || {
                LogReader::open(&live_log)
                    .map(|r| r.filter_map(Result::ok).any(|e| e.channel == "ACC_COMMAND"))
                    .unwrap_or(false)
            });
            assert!(ticking, "the daemon never published ACC_COMMAND");

            let peer = PythonPeer::new();
            let mut pcmd = python_command(&peer.pythonpath, &peer_script("daemon_peer.py"));
            pcmd.args(["40", "200"])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            let mut p = ChildGuard::spawn(pcmd);
            let p_lines = p.stdout_lines();
            assert_eq!(
                p_lines
                    .recv_timeout(Duration::from_secs(30))
                    .ok()
                    .as_deref(),
                Some("READY")
            );

            let mut scmd = Command::new(workspace_bin("gvf-tools"));
            scmd.args([
                "sim",
                "--scenario",
                "emergency-stop",
                "--seed",
                "1",
                "--duration",
                "25",
                "--closed-loop",
                "--lockstep",
            ]);
            let sim = run_with_timeout(scmd, Duration::from_secs(200));
            let sim_out = String::from_utf8_lossy(&sim.stdout);
            assert!(
                sim.status.success(),
                "sim: {sim_out} {}",
                String::from_utf8_lossy(&sim.stderr)
            );
            eprintln!("{sim_out}");

            // The peer's verdict.
            let summary = p_lines
                .recv_timeout(Duration::from_secs(60))
                .expect("peer summary");
            let status = p.wait_timeout(Duration::from_secs(10)).expect("peer exits");
            eprintln!("python peer: {summary}");
            assert!(status.success(), "python peer checks failed: {summary}");
            let v: serde_json::Value = serde_json::from_str(&summary).unwrap();
            assert!(v["common_ticks"].as_u64().unwrap() >= 200, "{summary}");
            // gvf_quality_t once a second over those >= 10 s.
            assert!(v["quality"].as_u64().unwrap() >= 10, "{summary}");

            // SIGTERM: the daemon stops within 200 ms and prints its table.
            std::thread::sleep(Duration::from_millis(300));
            let t = Instant::now();
            d.signal(libc::SIGTERM);
            let st = d
                .wait_timeout(Duration::from_secs(5))
                .expect("daemon stops");
            let stop_ms = t.elapsed().as_millis();
            let stdout = String::from_utf8(d_out.join().unwrap()).unwrap();
            let stderr = String::from_utf8_lossy(&d_err.join().unwrap()).to_string();
            eprintln!("daemon stopped in {stop_ms} ms:\n{stdout}");
            assert!(st.success(), "{stderr}");
            assert!(stop_ms < 200, "stop took {stop_ms} ms");
            assert!(
                stdout.contains("p99.9") && stdout.contains("input_to_output"),
                "{stdout}"
            );
            assert!(hgrm.join("tick_compute.hgrm").exists());
            assert!(hgrm.join("input_to_output.hgrm").exists());

            std::thread::sleep(Duration::from_millis(100));
            logger.signal(libc::SIGINT);
            logger
                .wait_timeout(Duration::from_secs(5))
                .expect("logger stops");

            // The closed-loop outcome from the simulator's ground truth.
            let events = read_log(&live_log);
            let (gap, speed, collided) = truth_outcome(&events);
            eprintln!("emergency-stop: final gap {gap:.2} m, final speed {speed:.3} m/s, collision {collided}");
            assert!(!collided, "collision");
            assert!(speed < 0.1, "ego stopped: {speed} m/s");
            assert!(
                gap >= D_MIN_M,
                "stopped {gap:.2} m short of the stopped car, need >= {D_MIN_M}"
            );
            let modes: Vec<i8> = events
                .iter()
                .filter(|e| e.channel == "ACC_COMMAND")
                .map(|e| AccCommand::decode(&e.data).unwrap().mode)
                .collect();
            assert!(modes.contains(&AccCommand::MODE_SAFETY_DECELERATE));

            // The record holds what went out on the bus: every output lcm-logger heard is in
            // it, byte for byte.
            let recorded = outputs_by_tick(&read_log(&record));
            let on_bus = outputs_by_tick(&events);
            assert!(
                on_bus.len() >= 3 * 400,
                "{} outputs on the bus",
                on_bus.len()
            );
            let not_recorded = differing_keys(&on_bus, &recorded);
            assert!(
                not_recorded.is_empty(),
                "bus outputs missing from the record: {not_recorded:?}"
            );
            assert!(stdout.contains("events written, 0 dropped"), "{stdout}");

            // Record == resim: replaying the daemon's record reproduces every output of the
            // run, tick for tick, byte for byte.
            let resim = dir.join("resim.lcmlog");
            replay(&record, &resim, &config);
            let again = outputs_by_tick(&read_log(&resim));
            assert_eq!(
                again.keys().collect::<Vec<_>>(),
                recorded.keys().collect::<Vec<_>>(),
                "the replay ran other ticks than the live run"
            );
            let differing = differing_keys(&recorded, &again);
            assert!(
                differing.is_empty(),
                "replay differs from the live run at {differing:?}"
            );
        },
    );
}

/// The daemon's online quality monitor, on a replayed log whose ego follows the target policy,
/// agrees with the scoring of `gvf-tools eval-predictions` on the same episode within 0.01: the
/// daemon's own published predictions and cumulants (`SAFETY_STATE`) scored as
/// `gvf_train::evaluate::score` scores an episode (Monte-Carlo returns from
/// `gvf_train::returns::discounted_returns`, known where the missing tail weighs at most
/// `TAIL_TOLERANCE`, RMSE by `gvf_train::metrics::rmse`) over the steps the monitor had scored,
/// against the RMSE of the long window in the replay's last `GVF_QUALITY` (n-step returns
/// bootstrapped with the current prediction).
#[test]
fn the_quality_monitor_agrees_with_eval_predictions_on_a_replayed_log() {
    use gvf_core::quality::horizon_ticks;
    use gvf_train::metrics::rmse;
    use gvf_train::returns::discounted_returns;
    use gvf_train::run::TAIL_TOLERANCE;
    use msg_types::{GvfQuality, SafetyState};

    let dir = TempDir::new("daemon-quality");
    let (cards, which) = model_cards(&dir.join("models"));
    eprintln!("quality agreement with {which}");
    // One long window over the whole episode. The simulator's `target-policy` driver walks
    // with the default σ of 0.5 m/s per step, not the cards' 0.1: a spread wide enough for it
    // counts its ticks (both sides then score the same predictions against the same returns),
    // and since the ego is driven by the target policy itself, returns near its action bounds
    // count too.
    let mut c = config_with(&cards);
    c.quality.long_window_s = 3600.0;
    c.quality.spread_sigmas = 30.0;
    c.quality.bound_sigmas = 0.0;
    let config = dir.join("gvf.toml");
    std::fs::write(&config, c.to_toml()).unwrap();
    let input = dir.join("pi.lcmlog");
    record_sim_log(
        &workspace_bin("gvf-tools"),
        &input,
        // 60 s without a collision, with traffic ahead and behind.
        "random",
        12,
        60.0,
        &["--driver", "target-policy"],
    );
    let out = dir.join("out.lcmlog");
    replay(&input, &out, &config);
    let events = read_log(&out);
    let states: Vec<SafetyState> = events
        .iter()
        .filter(|e| e.channel == "SAFETY_STATE")
        .map(|e| SafetyState::decode(&e.data).unwrap())
        .collect();
    let quality = events
        .iter()
        .filter(|e| e.channel == "GVF_QUALITY")
        .map(|e| GvfQuality::decode(&e.data).unwrap())
        .next_back()
        .expect("gvf_quality_t");
    assert!(
        states.windows(2).all(|w| w[1].tick == w[0].tick + 1),
        "no skipped tick"
    );
    let first = states[0].tick;
    for (cumulant, code) in [
        (Cumulant::Front, GvfQuality::CUMULANT_FRONT),
        (Cumulant::Rear, GvfQuality::CUMULANT_REAR),
    ] {
        for (h, &gamma) in GAMMAS.iter().enumerate() {
            let (pred, now): (Vec<f32>, Vec<f32>) = states
                .iter()
                .map(|s| match cumulant {
                    Cumulant::Front => (s.front_predictions[h], f32::from(s.front_safe)),
                    _ => (s.rear_predictions[h], f32::from(s.rear_safe)),
                })
                .unzip();
            // Prediction t against c_{t+1}, c_{t+2}, ...: the cumulant of the next tick on.
            let next = &now[1..];
            let ret = discounted_returns(next, &vec![1.0; next.len()], gamma, TAIL_TOLERANCE);
            // The predictions the monitor had scored by its last message: those at least n
            // ticks older than it (their Monte-Carlo returns run on to the end of the log).
            let scored = (quality.tick - first) as usize + 1 - horizon_ticks(gamma);
            let (p, g): (Vec<f32>, Vec<f32>) = pred
                .iter()
                .zip(ret.value.iter().zip(&ret.known))
                .take(scored)
                .filter(|(_, (_, &k))| k)
                .map(|(&p, (&g, _))| (p, g))
                .unzip();
            assert_eq!(p.len(), scored, "every scored step has a known return");
            let eval = rmse(&p, &g).expect("known returns");
            let row = (0..quality.num_rows as usize)
                .find(|&r| {
                    quality.cumulant[r] == code
                        && quality.gamma[r] == gamma
                        && quality.window_s[r] == 3600.0
                })
                .expect("the long-window row");
            let monitor = f64::from(quality.rmse[row]);
            eprintln!(
                "{} gamma {gamma}: eval-predictions RMSE {eval:.4} over {} steps, monitor {monitor:.4} over {} counted of {} ({:.3})",
                cumulant.as_str(),
                p.len(),
                quality.counted_ticks[row],
                quality.matured_ticks[row],
                quality.counted_fraction[row]
            );
            assert!(quality.counted_fraction[row] > 0.9, "{quality:?}");
            assert!(
                (eval - monitor).abs() < 0.01,
                "{} gamma {gamma}: eval {eval} vs monitor {monitor}",
                cumulant.as_str()
            );
        }
    }
}

/// `gvf-tools quality --calibrate` writes every model's closed-loop reference (three γ × two
/// windows × RMSE, |bias|, mean |TD error|, plus where it came from) into the cards the config
/// names; the daemon's pipeline then judges against it, and a card whose reference is broken
/// is refused at start-up naming the card and the key.
#[test]
fn calibration_writes_a_reference_the_daemon_loads_and_checks() {
    use gvf_core::quality::{closed_loop_key, STATISTICS};

    let dir = TempDir::new("daemon-calibrate");
    let models = dir.join("models");
    std::fs::create_dir_all(&models).unwrap();
    let (cards, which) = model_cards(&dir.join("built"));
    let cards = cards.map(|c| {
        for f in [c.clone(), c.with_file_name(card_onnx(&c))] {
            std::fs::copy(&f, models.join(f.file_name().unwrap())).unwrap();
        }
        models.join(c.file_name().unwrap())
    });
    eprintln!("calibration with {which}");
    let config = dir.join("gvf.toml");
    write_config(&config, &cards, "");
    let quality = |args: &[&str]| {
        let mut c = Command::new(workspace_bin("gvf-tools"));
        c.arg("quality").arg("--config").arg(&config).args(args);
        let out = run_with_timeout(c, Duration::from_secs(600));
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, out, err) = quality(&[
        "--calibrate",
        "--world",
        "nominal",
        "--hours",
        "0.3",
        "--seed",
        "7",
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("Closed-loop reference written to"), "{out}");
    for card in &cards {
        let c: ModelCard = serde_json::from_str(&std::fs::read_to_string(card).unwrap()).unwrap();
        for g in GAMMAS {
            for w in [10.0, 60.0] {
                for stat in STATISTICS {
                    let key = closed_loop_key(g, w, stat);
                    let v = c.metrics.get(&key).copied();
                    assert!(
                        v.is_some_and(|v| v > 0.0),
                        "{}: {key} = {v:?}",
                        card.display()
                    );
                }
            }
        }
        assert_eq!(c.metrics["quality.closed_loop.seed"], 7.0);
        assert!(c.metrics["quality.closed_loop.hours"] >= 0.3);
    }
    // The calibration's own traffic against its reference (the largest published windows,
    // the threshold twice that): the flag is never set.
    let (code, out, err) = quality(&["--world", "nominal", "--hours", "0.3", "--seed", "7"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("flag set 0 times"), "{out}");
    // A broken reference: refused, naming the card's key, its file and the metric.
    let mut c: ModelCard =
        serde_json::from_str(&std::fs::read_to_string(&cards[1]).unwrap()).unwrap();
    let key = closed_loop_key(GAMMAS[1], 60.0, "abs_bias");
    c.metrics.remove(&key);
    std::fs::write(&cards[1], serde_json::to_string_pretty(&c).unwrap()).unwrap();
    let (code, _, err) = quality(&["--world", "nominal", "--hours", "0.01"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("models.rear_card")
            && err.contains(&*cards[1].file_name().unwrap().to_string_lossy())
            && err.contains(&key),
        "{err}"
    );
}

/// The ONNX file a card names.
fn card_onnx(card: &Path) -> String {
    let c: ModelCard = serde_json::from_str(&std::fs::read_to_string(card).unwrap()).unwrap();
    c.onnx_file
}
