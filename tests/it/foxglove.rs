//! Looking at logs: `gvf-tools inspect` against the log it summarises, and `gvf-tools
//! export-mcap` read back by an independent reader (the PyPI `mcap` package with
//! google.protobuf, `tests/peer/mcap_reader.py`): every channel has a schema, message counts
//! equal the LCM logs', point clouds have their points in the vehicle frame, the boxes the
//! safety state's lengths; bad inputs export what is valid. The daemon's live view against
//! an independent Foxglove WebSocket client.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use gvf_tests::{
    in_netns, netns_command, peer_script, poll_until, record_sim_log, run_with_timeout,
    venv_python, workspace_bin, workspace_root, ChildGuard, Output, TempDir,
};
use msg_types::log::{LogEvent, LogReader};
use msg_types::{LcmMessage, PointCloud, SafetyState};
use serde_json::Value;

fn events(path: &Path) -> Vec<LogEvent> {
    let mut r = LogReader::open(path).unwrap();
    let mut out = Vec::new();
    let mut ev = LogEvent::default();
    while r.next_into(&mut ev).unwrap() {
        out.push(ev.clone());
    }
    out
}

fn tools(args: &[&str], paths: &[&Path]) -> Output {
    let mut c = Command::new(workspace_bin("gvf-tools"));
    c.args(args).args(paths);
    run_with_timeout(c, Duration::from_secs(300))
}

/// A 3 s emergency stop with a small roof LIDAR, and the daemon's replay of it with the
/// LIDAR rig: (input log, replay output, config).
fn sim_and_replay(dir: &TempDir) -> (PathBuf, PathBuf, PathBuf) {
    let input = dir.join("in.lcmlog");
    record_sim_log(
        &workspace_bin("gvf-tools"),
        &input,
        "emergency-stop",
        3,
        3.0,
        &["--lidar", "16x256"],
    );
    let config = workspace_root().join("config/examples/lidar-roof.toml");
    let out = dir.join("out.lcmlog");
    replay(&input, &out, Some(&config));
    (input, out, config)
}

/// `gvf-safetyd replay --in INPUT --out OUT [--config CONFIG]`, which must succeed.
fn replay(input: &Path, out: &Path, config: Option<&Path>) {
    let mut c = Command::new(workspace_bin("gvf-safetyd"));
    c.args(["replay", "--in"]).arg(input).arg("--out").arg(out);
    if let Some(config) = config {
        c.arg("--config").arg(config);
    }
    let r = run_with_timeout(c, Duration::from_secs(120));
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

fn read_mcap(path: &Path) -> Value {
    let mut c = Command::new(venv_python());
    c.arg(peer_script("mcap_reader.py")).arg(path);
    let r = run_with_timeout(c, Duration::from_secs(300));
    assert!(
        r.status.success(),
        "mcap_reader.py: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    serde_json::from_slice(&r.stdout).expect("one JSON object")
}

#[test]
fn inspect_counts_what_the_log_holds_and_dumps_json_lines() {
    let dir = TempDir::new("inspect");
    let log = dir.join("in.lcmlog");
    record_sim_log(
        &workspace_bin("gvf-tools"),
        &log,
        "follow-and-stop",
        1,
        2.0,
        &[],
    );
    let evs = events(&log);
    let r = tools(&["inspect", "--json"], &[&log]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["events"], evs.len() as u64);
    let mut want: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    for e in &evs {
        let w = want.entry(e.channel.clone()).or_default();
        w.0 += 1;
        w.1 += e.data.len() as u64;
    }
    let chans = v["channels"].as_array().unwrap();
    assert_eq!(chans.len(), want.len());
    for c in chans {
        let (count, bytes) = want[c["channel"].as_str().unwrap()];
        assert_eq!(c["count"], count);
        assert_eq!(c["bytes"], bytes);
        assert_eq!(c["decode_errors"], 0);
        assert_eq!(c["types"].as_object().unwrap().len(), 1);
    }
    let ego = chans.iter().find(|c| c["channel"] == "EGO_STATE").unwrap();
    assert!((ego["rate_hz"].as_f64().unwrap() - 20.0).abs() < 0.1);
    assert_eq!(ego["types"]["gvfsafety.ego_state_t"], want["EGO_STATE"].0);

    let r = tools(&["inspect", "--dump", "EGO_STATE"], &[&log]);
    assert!(r.status.success());
    let lines: Vec<Value> = String::from_utf8(r.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, want["EGO_STATE"].0);
    let first = evs.iter().find(|e| e.channel == "EGO_STATE").unwrap();
    let ego0: msg_types::EgoState = first.decode().unwrap();
    assert_eq!(lines[0]["utime"], first.utime);
    assert_eq!(lines[0]["message"]["speed_mps"], ego0.speed_mps);

    // A damaged log: the skipped bytes are reported, what is whole is counted.
    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.join("cut.lcmlog");
    std::fs::write(&cut, &bytes[..bytes.len() - 10]).unwrap();
    let r = tools(&["inspect", "--json"], &[&cut]);
    let v: Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["events"], evs.len() as u64 - 1);
    assert!(v["skipped_bytes"].as_u64().unwrap() > 0);
}

#[test]
fn export_mcap_is_read_back_by_the_mcap_package() {
    let _heavy = gvf_tests::heavy();
    let dir = TempDir::new("export-mcap");
    let (input, replayed, config) = sim_and_replay(&dir);
    let mcap = dir.join("run.mcap");
    let r = tools(
        &["export-mcap", "--config", config.to_str().unwrap(), "--out"],
        &[&mcap, &input, &replayed],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = read_mcap(&mcap);
    assert_eq!(v["json_errors"], 0);

    // Every channel has a schema; per LCM channel, as many messages as the logs hold.
    let mut want: BTreeMap<String, u64> = BTreeMap::new();
    let all: Vec<LogEvent> = [&input, &replayed].iter().flat_map(|p| events(p)).collect();
    for e in &all {
        *want.entry(e.channel.clone()).or_default() += 1;
    }
    let mut got: BTreeMap<String, u64> = BTreeMap::new();
    for (topic, c) in v["channels"].as_object().unwrap() {
        assert!(c["schema"].is_string(), "{topic} has no schema: {c}");
        assert!(
            !c["schema_encoding"].as_str().unwrap().is_empty(),
            "{topic}"
        );
        if let Some(ch) = c["metadata"]["lcm_channel"].as_str() {
            *got.entry(ch.to_string()).or_default() += c["count"].as_u64().unwrap();
        }
    }
    assert_eq!(got, want);
    assert_eq!(
        v["channels"]["SAFETY_STATE"]["schema"],
        "gvfsafety.safety_state_t"
    );
    assert_eq!(
        v["channels"]["SAFETY_STATE"]["schema_encoding"],
        "jsonschema"
    );

    // The clouds: as many points as sent, in the vehicle frame by the config's extrinsics.
    let cfg = gvf_safetyd::config::load(Some(&config)).unwrap();
    let clouds: Vec<PointCloud> = all
        .iter()
        .filter(|e| e.channel == "SENSOR_POINTS")
        .map(|e| e.decode().unwrap())
        .collect();
    let got_clouds = v["clouds"].as_array().unwrap();
    assert_eq!(got_clouds.len(), clouds.len());
    let mut per_sensor: BTreeMap<String, Vec<&Value>> = BTreeMap::new();
    for c in got_clouds {
        per_sensor
            .entry(c["topic"].as_str().unwrap().to_string())
            .or_default()
            .push(c);
    }
    let mut lidar_checked = false;
    for (topic, got) in &per_sensor {
        let sensor = topic.strip_prefix("SENSOR_POINTS/").unwrap();
        let sent: Vec<&PointCloud> = clouds.iter().filter(|c| c.sensor_id == sensor).collect();
        assert_eq!(got.len(), sent.len(), "{topic}");
        let iso = cfg
            .sensors
            .iter()
            .find(|s| s.id == sensor)
            .unwrap()
            .extrinsics
            .vehicle_from_sensor();
        for (g, s) in got.iter().zip(&sent) {
            assert_eq!(g["points"], s.num_points as u64, "{topic}");
            assert_eq!(g["frame_id"], "base_link");
            for (i, p) in g["xyz"].as_array().unwrap().iter().enumerate() {
                let want = iso * nalgebra::Point3::new(s.x[i], s.y[i], s.z[i]);
                for (k, w) in [want.x, want.y, want.z].into_iter().enumerate() {
                    let x = p[k].as_f64().unwrap();
                    assert!((x - f64::from(w)).abs() < 1e-4, "{topic}: {x} vs {w}");
                }
            }
            lidar_checked |= sensor == "lidar_roof" && s.num_points > 100;
        }
    }
    assert!(lidar_checked, "the LIDAR's clouds were compared");

    // The boxes: one update per safety state, sized by its box lengths.
    let states: Vec<SafetyState> = all
        .iter()
        .filter(|e| e.channel == "SAFETY_STATE")
        .map(|e| e.decode().unwrap())
        .collect();
    let boxes = v["boxes"].as_array().unwrap();
    assert_eq!(boxes.len(), states.len());
    assert!(!states.is_empty());
    for (b, s) in boxes.iter().zip(&states) {
        assert_eq!(b["log_time"], s.utime as u64 * 1000);
        assert_eq!(b["sizes"]["front_box"][0], f64::from(s.front_box_length_m));
        assert_eq!(b["sizes"]["rear_box"][0], f64::from(s.rear_box_length_m));
    }
    assert_eq!(
        SafetyState::TYPE_NAME,
        v["channels"]["SAFETY_STATE"]["schema"]
    );
}

#[test]
fn export_mcap_keeps_what_is_valid_and_never_overwrites_an_input() {
    let dir = TempDir::new("export-bad");
    let log = dir.join("in.lcmlog");
    record_sim_log(
        &workspace_bin("gvf-tools"),
        &log,
        "emergency-stop",
        1,
        1.0,
        &[],
    );
    let n = events(&log).len() as u64;
    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.join("cut.lcmlog");
    std::fs::write(&cut, &bytes[..bytes.len() - 7]).unwrap();
    let foreign = dir.join("foreign.bin");
    std::fs::write(&foreign, b"this is not an LCM log at all, just text").unwrap();

    // A torn tail and a foreign file: the whole events are exported, the rest is named.
    let mcap = dir.join("out.mcap");
    let r = tools(&["export-mcap", "--out"], &[&mcap, &cut, &foreign]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("cut.lcmlog") && err.contains("damaged"),
        "{err}"
    );
    assert!(
        err.contains("foreign.bin") && err.contains("no LCM event"),
        "{err}"
    );
    let v = read_mcap(&mcap);
    let total: u64 = v["channels"]
        .as_object()
        .unwrap()
        .values()
        .filter(|c| c["metadata"]["lcm_channel"].is_string())
        .map(|c| c["count"].as_u64().unwrap())
        .sum();
    assert_eq!(total, n - 1);

    // The conversion needs no model files: a data directory without them does not matter.
    let mut c = Command::new(workspace_bin("gvf-tools"));
    c.args(["export-mcap", "--out"])
        .arg(dir.join("no-models.mcap"))
        .arg(&log)
        .env("GVF_SAFETY_DATA_DIR", dir.path());
    let r = run_with_timeout(c, Duration::from_secs(120));
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));

    // Only a foreign file: exit 2, nothing written.
    let none = dir.join("none.mcap");
    let r = tools(&["export-mcap", "--out"], &[&none, &foreign]);
    assert_eq!(r.status.code(), Some(2));
    assert!(!none.exists());

    // The output is an input (through a link): exit 2, the input untouched.
    std::os::unix::fs::symlink(&log, dir.join("link.mcap")).unwrap();
    let r = tools(&["export-mcap", "--out"], &[&dir.join("link.mcap"), &log]);
    assert_eq!(r.status.code(), Some(2));
    assert_eq!(std::fs::read(&log).unwrap(), bytes);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "no partial file is left");
}

#[test]
fn plot_replay_draws_a_replay_and_refuses_a_log_without_outputs() {
    let dir = TempDir::new("plot-replay");
    let input = dir.join("in.lcmlog");
    record_sim_log(
        &workspace_bin("gvf-tools"),
        &input,
        "emergency-stop",
        1,
        2.0,
        &[],
    );
    let out = dir.join("out.lcmlog");
    replay(&input, &out, None);
    let png = dir.join("fig.png");
    let r = tools(&["plot-replay", "--out"], &[&png, &input, &out]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let ticks = events(&out)
        .iter()
        .filter(|e| e.channel == "ACC_COMMAND")
        .count();
    assert!(
        String::from_utf8_lossy(&r.stdout).contains(&format!("{ticks} ticks")),
        "{}",
        String::from_utf8_lossy(&r.stdout)
    );
    assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    let svg = dir.join("fig.svg");
    let r = tools(&["plot-replay", "--out"], &[&svg, &out]);
    assert!(r.status.success());
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg"));
    // The input log alone holds no output of the daemon.
    let r = tools(&["plot-replay", "--out"], &[&dir.join("no.png"), &input]);
    assert_eq!(r.status.code(), Some(2));
    assert!(!dir.join("no.png").exists());
}

/// The live view end to end, inside a private network namespace: the daemon runs live on
/// udpm with `--foxglove` (its default address, loopback), the simulator drives it closed
/// loop, and an independent client (PyPI `websockets` + `protobuf`,
/// `tests/peer/foxglove_client.py`) subscribes to every advertised channel and decodes what
/// it receives while the daemon ticks.
#[test]
fn the_live_view_serves_every_channel_to_a_foxglove_client_while_the_daemon_ticks() {
    let _g = gvf_tests::heavy();
    in_netns(
        module_path!(),
        "the_live_view_serves_every_channel_to_a_foxglove_client_while_the_daemon_ticks",
        || {
            let mut dcmd = netns_command(workspace_bin("gvf-safetyd"));
            dcmd.args(["run", "--foxglove"])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            let mut d = ChildGuard::spawn(dcmd);
            let d_out = d.take_stdout_reader().unwrap();
            let d_err = d.take_stderr_reader().unwrap();
            let listening = poll_until(Duration::from_secs(30), Duration::from_millis(50), || {
                std::net::TcpStream::connect("127.0.0.1:8765").is_ok()
            });
            assert!(listening, "the live view never listened on 127.0.0.1:8765");

            let topics = [
                "SENSOR_POINTS/radar_front",
                "SENSOR_POINTS/radar_rear",
                "EGO_STATE",
                "ACC_COMMAND",
                "SAFETY_STATE",
                "REAR_ALERT",
                "SAFETY_MONITOR_STATS",
                "GVF_QUALITY",
                "/safety_boxes",
                "/ego",
                "/tf",
            ];
            let mut ccmd = Command::new(venv_python());
            ccmd.arg(peer_script("foxglove_client.py"))
                .args(["ws://127.0.0.1:8765", "60"])
                .args(topics)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            let mut client = ChildGuard::spawn(ccmd);
            let c_out = client.take_stdout_reader().unwrap();
            let c_err = client.take_stderr_reader().unwrap();

            let mut scmd = Command::new(workspace_bin("gvf-tools"));
            scmd.args([
                "sim",
                "--scenario",
                "emergency-stop",
                "--seed",
                "3",
                "--duration",
                "8",
                "--closed-loop",
                "--lockstep",
            ]);
            let sim = run_with_timeout(scmd, Duration::from_secs(200));
            assert!(
                sim.status.success(),
                "sim: {}",
                String::from_utf8_lossy(&sim.stderr)
            );
            let status = client
                .wait_timeout(Duration::from_secs(90))
                .expect("the client ends");
            let out = String::from_utf8(c_out.join().unwrap()).unwrap();
            let err = String::from_utf8_lossy(&c_err.join().unwrap()).to_string();
            assert!(status.success(), "client: {out}\n{err}");
            let v: Value =
                serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
            assert_eq!(v["server"], "gvf-safetyd", "{out}");
            for t in topics {
                assert!(
                    v["topics"][t]["count"].as_u64().unwrap_or(0) >= 3,
                    "{t}: {out}"
                );
            }
            let cloud = &v["topics"]["SENSOR_POINTS/radar_front"];
            assert_eq!(cloud["schema"], "foxglove.PointCloud", "{out}");
            assert_eq!(
                cloud["last"]["frame_id"],
                gvf_foxglove::VEHICLE_FRAME,
                "{out}"
            );
            assert_eq!(
                v["topics"]["/safety_boxes"]["schema"],
                "foxglove.SceneUpdate"
            );
            assert!(v["boxes_compared"].as_u64().unwrap() >= 1, "{out}");
            let stats = &v["topics"]["SAFETY_MONITOR_STATS"]["last"]["json"];
            assert_eq!(stats["foxglove_queue_dropped"], 0, "{out}");
            assert_eq!(stats["foxglove_client_dropped"], 0, "{out}");

            d.signal(libc::SIGTERM);
            let st = d
                .wait_timeout(Duration::from_secs(5))
                .expect("daemon stops");
            let stdout = String::from_utf8(d_out.join().unwrap()).unwrap();
            let stderr = String::from_utf8_lossy(&d_err.join().unwrap()).to_string();
            assert!(st.success(), "{stderr}");
            // The probes of the port above hung up before their handshake: refused.
            assert!(stdout.contains("foxglove: 1 clients served, "), "{stdout}");
            assert!(
                stdout.contains(", 0 dropped by the queue, 0 dropped for slow clients"),
                "{stdout}"
            );
        },
    );
}
