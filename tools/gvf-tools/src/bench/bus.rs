//! Bus benchmark of `gvf-tools bench bus`: the real `gvf-safetyd run` over `udpm://` against a
//! plain LCM ping-pong, only inside a private network namespace (`scripts/netns-run`,
//! `udpm://…?ttl=0`; outside one the command re-runs itself under it).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use gvf_lcm::Lcm;
use gvf_safetyd::run::{Clock, MonotonicClock};
use gvf_safetyd::Config;
use gvf_tests::ChildGuard;
use msg_types::{channels, EgoState, LcmMessage, PointCloud, SafetyState};
use serde::Serialize;

use super::common::{
    daemon_config, lidar_sensor, pct, pct_header, pct_line, peak_rss_kib, record, us_histogram,
    write_hgrm, ModelSet, Pct,
};

/// The bus URL: ttl 0, and a 32 MiB receive buffer request (the kernel grants up to
/// `net.core.rmem_max`) so that fragmented 2.6 MB clouds are not dropped.
pub const BUS_URL: &str = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=33554432";
/// Ping channel.
pub const PING: &str = "BENCH_PING";
/// Pong channel.
pub const PONG: &str = "BENCH_PONG";
/// Size of the pong: an encoded `acc_command_t` (8-byte fingerprint + 37 bytes).
pub const PONG_BYTES: usize = 45;

fn be_i64(b: &[u8], at: usize) -> Option<i64> {
    b.get(at..at + 8)
        .map(|s| i64::from_be_bytes(s.try_into().expect("8 bytes")))
}

fn check_network_rule(url: &str) -> Result<()> {
    if !gvf_tests::in_private_netns() || !url.starts_with("udpm://") || !url.contains("ttl=0") {
        bail!("udpm only inside scripts/netns-run with ttl=0 (LCM_DEFAULT_URL={url:?})");
    }
    Ok(())
}

/// `gvf-tools bench pong`: answer every ping on `url` with a small pong until `duration_s`
/// passes.
pub fn pong(url: &str, duration_s: f64) -> Result<()> {
    check_network_rule(url)?;
    let mut lcm = Lcm::new(url)?;
    let (tx, rx) = mpsc::channel::<Vec<u8>>();
    lcm.subscribe(PING, move |m| {
        let _ = tx.send(m.data.to_vec());
    })?;
    let deadline = Instant::now() + Duration::from_secs_f64(duration_s);
    let mut reply = vec![0u8; PONG_BYTES];
    println!("READY");
    while Instant::now() < deadline {
        let _ = lcm.handle_timeout(Duration::from_millis(50));
        for ping in rx.try_iter() {
            reply[..8].copy_from_slice(&ping[..8.min(ping.len())]);
            lcm.publish(PONG, &reply)?;
        }
    }
    Ok(())
}

/// What the receive thread saw.
enum Seen {
    Acc { utime: i64, at: i64 },
    Safety { utime: i64, front_points: i32 },
    OwnCloud { utime: i64, at: i64 },
    Pong { seq: i64, at: i64 },
}

fn spawn_receiver(
    url: String,
    clock: MonotonicClock,
    stop: Arc<AtomicBool>,
    tx: mpsc::Sender<Seen>,
) -> Result<std::thread::JoinHandle<Result<()>>> {
    let (ready_tx, ready_rx) = mpsc::channel::<Result<()>>();
    let h = std::thread::Builder::new()
        .name("bench-bus-rx".into())
        .spawn(move || -> Result<()> {
            let mut lcm = match subscribed(&url, clock, tx) {
                Ok(l) => l,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return Ok(());
                }
            };
            let _ = ready_tx.send(Ok(()));
            while !stop.load(Ordering::Relaxed) {
                let _ = lcm.handle_timeout(Duration::from_millis(20));
            }
            Ok(())
        })?;
    ready_rx
        .recv()
        .context("bus receiver ended during set-up")??;
    Ok(h)
}

/// The receive thread's instance on `url`, its subscriptions reporting to `tx`.
fn subscribed(url: &str, clock: MonotonicClock, tx: mpsc::Sender<Seen>) -> Result<Lcm> {
    let mut lcm = Lcm::new(url)?;
    let t = tx.clone();
    lcm.subscribe(channels::ACC_COMMAND, move |m| {
        let at = clock.now_us();
        if let Some(utime) = be_i64(m.data, 8) {
            let _ = t.send(Seen::Acc { utime, at });
        }
    })?;
    let t = tx.clone();
    lcm.subscribe_message(
        channels::SAFETY_STATE,
        move |_, m: Result<&SafetyState, _>| {
            if let Ok(s) = m {
                let _ = t.send(Seen::Safety {
                    utime: s.utime,
                    front_points: s.front_points,
                });
            }
        },
    )?;
    let t = tx.clone();
    lcm.subscribe(channels::SENSOR_POINTS, move |m| {
        let at = clock.now_us();
        if let Some(utime) = be_i64(m.data, 8) {
            let _ = t.send(Seen::OwnCloud { utime, at });
        }
    })?;
    let t = tx;
    lcm.subscribe(PONG, move |m| {
        let at = clock.now_us();
        if let Some(seq) = be_i64(m.data, 0) {
            let _ = t.send(Seen::Pong { seq, at });
        }
    })?;
    Ok(lcm)
}

/// The cloud of cycle `k`: `k mod 7 + 1` points in the front box, the rest well outside.
fn cloud(lidar: bool, points: usize, k: i64, utime: i64) -> PointCloud {
    let inside = (k.rem_euclid(7) + 1) as usize;
    let (mut x, mut y, mut z) = (
        Vec::with_capacity(points),
        Vec::with_capacity(points),
        Vec::with_capacity(points),
    );
    for i in 0..points {
        if i < inside {
            // Sensor frame: radar at the front bumper (z 0.5), lidar on the roof (x 1.4, z 1.95).
            if lidar {
                x.push(4.0 + 0.1 * i as f32);
                y.push(0.0);
                z.push(-1.2);
            } else {
                x.push(1.5 + 0.1 * i as f32);
                y.push(0.0);
                z.push(0.0);
            }
        } else {
            let a = i as f32 / points as f32 * std::f32::consts::TAU;
            let r = 30.0 + (i % 50) as f32;
            let mut yy = r * a.sin();
            if yy.abs() < 8.0 {
                yy += 16.0_f32.copysign(yy);
            }
            x.push(r * a.cos());
            y.push(yy);
            z.push(if lidar { -1.5 } else { 0.2 });
        }
    }
    PointCloud {
        utime,
        sensor_id: if lidar { "lidar_roof" } else { "radar_front" }.into(),
        sensor_kind: if lidar {
            PointCloud::KIND_LIDAR
        } else {
            PointCloud::KIND_RADAR
        },
        num_points: points as i32,
        x,
        y,
        z,
        intensity: vec![0.5; points],
        radial_velocity: vec![0.0; points],
    }
}

/// Options of one bus run.
#[derive(Debug, Clone)]
pub struct BusOptions {
    /// "radar" or "lidar".
    pub label: String,
    /// 131,072-point LIDAR clouds instead of radar-sized ones.
    pub lidar: bool,
    /// Points per cloud.
    pub points: usize,
    /// Measured cycles (one per tick at 20 Hz).
    pub duration_s: f64,
    /// Publish lead before the tick, µs.
    pub lead_us: i64,
    /// The LCM URL (udpm with ttl 0, inside the run's namespace).
    pub url: String,
}

/// One bus run's result.
#[derive(Debug, Clone, Serialize)]
pub struct BusResult {
    /// "radar" or "lidar".
    pub label: String,
    /// Points per cloud.
    pub points: usize,
    /// Encoded cloud, bytes.
    pub cloud_bytes: usize,
    /// LCM URL.
    pub url: String,
    /// `net.core.rmem_max` in the namespace (what the kernel grants at most), bytes.
    pub rmem_max: u64,
    /// Lead of the cloud before the tick, µs.
    pub lead_us: i64,
    /// Cycles published.
    pub cycles: u64,
    /// Cycles whose cloud was used by the intended tick (proved by SAFETY_STATE).
    pub consumed: u64,
    /// Cycles with no ACC_COMMAND for the intended tick.
    pub missing_command: u64,
    /// Pings answered.
    pub pongs: u64,
    /// Raw publish → ACC_COMMAND, µs (includes the lead).
    pub e2e_raw_us: Pct,
    /// Publish → own copy of the cloud, µs.
    pub forward_us: Pct,
    /// Tick start → ACC_COMMAND at the peer, µs.
    pub tick_to_peer_us: Pct,
    /// Forward + tick→peer, µs: the bus end-to-end without the schedule's hold.
    pub bus_e2e_us: Pct,
    /// Ping-pong round trip, µs (the floor).
    pub pingpong_us: Pct,
    /// Peak RSS of the live daemon, KiB.
    pub daemon_peak_rss_kib: Option<u64>,
    /// Clock anchoring drift (wall − monotonic) over the run, µs.
    pub clock_offset_drift_us: i64,
    /// Where the `.hgrm` files are.
    pub hgrm_dir: PathBuf,
}

fn self_exe() -> Result<PathBuf> {
    std::env::current_exe().context("current executable")
}

/// Re-run `gvf-tools bench bus ARGS` under `scripts/netns-run` when outside a namespace.
pub fn ensure_netns(args: &[String]) -> Result<Option<std::process::ExitStatus>> {
    if gvf_tests::in_private_netns() {
        return Ok(None);
    }
    let mut cmd = gvf_tests::netns_command(self_exe()?);
    cmd.args(args).env("LCM_DEFAULT_URL", BUS_URL);
    let status = cmd.status().context("run scripts/netns-run")?;
    Ok(Some(status))
}

/// One bus run inside the namespace.
///
/// It holds three processes: the real `gvf-safetyd run` (20 Hz, one configured sensor), a plain LCM
/// ponger (`gvf-tools bench pong`) and this peer. Every 50 ms the peer
/// 1. publishes `ego_state_t` and a `point_cloud_t` (radar-sized or 131,072 points) a lead `L`
///    before the daemon's next tick (the tick grid is `k · period` on the daemon's epoch-anchored
///    CLOCK_MONOTONIC, which the peer shares), and takes the `ACC_COMMAND` and `SAFETY_STATE` of
///    that tick; the cloud holds `k mod 7 + 1` points inside the front safety box, so
///    `SAFETY_STATE.front_points` proves which cloud the tick used;
/// 2. half a period later publishes a ping of the same size to the ponger, which answers with an
///    `acc_command_t`-sized message: the floor, same traffic shape, same run.
///
/// A fixed-rate daemon holds each input until its next tick by design; that wait is the lead `L`.
/// Reported per cycle (µs): raw `publish → ACC_COMMAND` (includes `L`); forward transport
/// (`publish →` the peer's own copy of the multicast cloud); `tick start → ACC_COMMAND at the peer`
/// (wake-up, tick compute, encode, publish, return transport); and their sum, the bus end-to-end
/// compared with the ping-pong round trip.
pub fn run_one(
    models: &ModelSet,
    daemon_bin: &Path,
    o: &BusOptions,
    out_dir: &Path,
) -> Result<BusResult> {
    check_network_rule(&o.url)?;
    let dir = out_dir.join(format!("bus-{}", o.label));
    std::fs::create_dir_all(&dir)?;
    let mut config: Config = daemon_config(models, 20.0, false);
    config.sensors = if o.lidar {
        vec![lidar_sensor()]
    } else {
        gvf_safetyd::config::default_sensors()
            .into_iter()
            .filter(|s| s.id == "radar_front")
            .collect()
    };
    config.telemetry.print_table = true;
    config.telemetry.histogram_dir = dir.join("daemon");
    let period_us = config.period_us();
    let cfg_path = dir.join("daemon.toml");
    std::fs::write(&cfg_path, config.to_toml())?;

    let mut daemon_cmd = Command::new(daemon_bin);
    daemon_cmd
        .arg("run")
        .arg("--config")
        .arg(&cfg_path)
        .env("LCM_DEFAULT_URL", &o.url)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join("daemon.stdout.txt"))?)
        .stderr(std::fs::File::create(dir.join("daemon.stderr.txt"))?);
    let mut daemon = ChildGuard::spawn(daemon_cmd);
    let mut pong_cmd = Command::new(self_exe()?);
    pong_cmd
        .args(["bench", "pong", "--duration"])
        .arg(format!("{}", o.duration_s + 30.0))
        .env("LCM_DEFAULT_URL", &o.url)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("pong.stderr.txt"))?);
    let _ponger = ChildGuard::spawn(pong_cmd);

    let clock = MonotonicClock::new();
    let offset0 = wall_minus_mono();
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = mpsc::channel();
    let receiver = spawn_receiver(o.url.clone(), clock, stop.clone(), tx)?;
    let mut lcm = Lcm::new(&o.url)?;

    // Wait for the daemon's first command (models loaded, ticking).
    let ready = Instant::now();
    let mut early = Vec::new();
    loop {
        if let Ok(s) = rx.recv_timeout(Duration::from_millis(100)) {
            if matches!(s, Seen::Acc { .. }) {
                break;
            }
            early.push(s);
        }
        if let Some(st) = daemon.wait_timeout(Duration::ZERO) {
            bail!("gvf-safetyd exited early ({st}); see {}", dir.display());
        }
        if ready.elapsed() > Duration::from_secs(30) {
            bail!("no ACC_COMMAND from gvf-safetyd within 30 s");
        }
    }
    drop(early);

    let cycles = (o.duration_s * 1e6 / period_us as f64).ceil() as i64;
    let mut plan: Vec<(i64, i64, i64)> = Vec::with_capacity(cycles as usize); // (T, t_pub, t_ping)
    let mut ego = EgoState {
        speed_mps: 20.0,
        applied_target_speed_mps: 20.0,
        ..Default::default()
    };
    let mut ego_buf = Vec::new();
    let mut cloud_bytes = 0;
    let mut ping = Vec::new();
    for k in 0..cycles {
        let tick_us = ((clock.now_us() + o.lead_us + 2_000) / period_us + 1) * period_us;
        let bytes = cloud(o.lidar, o.points, k, tick_us).encode();
        cloud_bytes = bytes.len();
        ping.clear();
        ping.extend_from_slice(&k.to_be_bytes());
        ping.resize(bytes.len(), 0);
        ego.utime = tick_us - o.lead_us;
        ego_buf.clear();
        ego.encode_into(&mut ego_buf);
        clock.sleep_until_us(tick_us - o.lead_us);
        lcm.publish(channels::EGO_STATE, &ego_buf)?;
        let t_pub = clock.now_us();
        lcm.publish(channels::SENSOR_POINTS, &bytes)?;
        clock.sleep_until_us(tick_us + period_us / 2);
        let t_ping = clock.now_us();
        lcm.publish(PING, &ping)?;
        plan.push((tick_us, t_pub, t_ping));
    }
    std::thread::sleep(Duration::from_millis(300));
    let rss = peak_rss_kib(Some(daemon.pid() as u32));
    daemon.signal(libc::SIGINT);
    let _ = daemon.wait_timeout(Duration::from_secs(5));
    stop.store(true, Ordering::Relaxed);
    receiver
        .join()
        .map_err(|_| anyhow::anyhow!("receiver panicked"))??;
    let drift = wall_minus_mono() - offset0;

    use std::collections::HashMap;
    let (mut acc, mut safety, mut own, mut pongs) = (
        HashMap::new(),
        HashMap::new(),
        HashMap::new(),
        HashMap::new(),
    );
    for s in rx.try_iter() {
        match s {
            Seen::Acc { utime, at } => {
                acc.entry(utime).or_insert(at);
            }
            Seen::Safety {
                utime,
                front_points,
            } => {
                safety.insert(utime, front_points);
            }
            Seen::OwnCloud { utime, at } => {
                own.entry(utime).or_insert(at);
            }
            Seen::Pong { seq, at } => {
                pongs.entry(seq).or_insert(at);
            }
        }
    }
    let (mut h_raw, mut h_fwd, mut h_t2p, mut h_bus, mut h_pp) = (
        us_histogram(),
        us_histogram(),
        us_histogram(),
        us_histogram(),
        us_histogram(),
    );
    let (mut consumed, mut missing) = (0u64, 0u64);
    for (k, &(tick_us, t_pub, t_ping)) in plan.iter().enumerate() {
        if let Some(&at) = pongs.get(&(k as i64)) {
            record(&mut h_pp, at - t_ping);
        }
        let Some(&t_acc) = acc.get(&tick_us) else {
            missing += 1;
            continue;
        };
        let expected = (k as i64).rem_euclid(7) as i32 + 1;
        if safety.get(&tick_us) != Some(&expected) {
            continue;
        }
        consumed += 1;
        record(&mut h_raw, t_acc - t_pub);
        record(&mut h_t2p, t_acc - tick_us);
        if let Some(&t_own) = own.get(&tick_us) {
            record(&mut h_fwd, t_own - t_pub);
            record(&mut h_bus, (t_own - t_pub) + (t_acc - tick_us));
        }
    }
    write_hgrm(&dir, "e2e_raw_us", &h_raw)?;
    write_hgrm(&dir, "forward_us", &h_fwd)?;
    write_hgrm(&dir, "tick_to_peer_us", &h_t2p)?;
    write_hgrm(&dir, "bus_e2e_us", &h_bus)?;
    write_hgrm(&dir, "pingpong_rtt_us", &h_pp)?;
    let r = BusResult {
        label: o.label.clone(),
        points: o.points,
        cloud_bytes,
        url: o.url.clone(),
        rmem_max: std::fs::read_to_string("/proc/sys/net/core/rmem_max")
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(0),
        lead_us: o.lead_us,
        cycles: plan.len() as u64,
        consumed,
        missing_command: missing,
        pongs: h_pp.len(),
        e2e_raw_us: pct(&h_raw),
        forward_us: pct(&h_fwd),
        tick_to_peer_us: pct(&h_t2p),
        bus_e2e_us: pct(&h_bus),
        pingpong_us: pct(&h_pp),
        daemon_peak_rss_kib: rss,
        clock_offset_drift_us: drift,
        hgrm_dir: dir,
    };
    print(&r);
    Ok(r)
}

fn wall_minus_mono() -> i64 {
    let now = |id| {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: valid timespec, existing clock ids.
        unsafe { libc::clock_gettime(id, &mut ts) };
        ts.tv_sec * 1_000_000 + ts.tv_nsec / 1_000
    };
    now(libc::CLOCK_REALTIME) - now(libc::CLOCK_MONOTONIC)
}

fn print(r: &BusResult) {
    println!(
        "bus {} ({} pts, {} B/cloud, lead {} µs, {}; rmem_max {}): {} cycles, {} consumed by the intended tick, {} without command, {} pongs; daemon peak RSS {:?} KiB; clock drift {} µs",
        r.label,
        r.points,
        r.cloud_bytes,
        r.lead_us,
        r.url,
        r.rmem_max,
        r.cycles,
        r.consumed,
        r.missing_command,
        r.pongs,
        r.daemon_peak_rss_kib,
        r.clock_offset_drift_us
    );
    println!("{}", pct_header());
    println!(
        "{}",
        pct_line(
            "publish -> ACC_COMMAND (raw, incl. lead)",
            "µs",
            &r.e2e_raw_us
        )
    );
    println!(
        "{}",
        pct_line("forward (publish -> own copy)", "µs", &r.forward_us)
    );
    println!(
        "{}",
        pct_line(
            "tick start -> ACC_COMMAND at peer",
            "µs",
            &r.tick_to_peer_us
        )
    );
    println!(
        "{}",
        pct_line("bus e2e (forward + tick->peer)", "µs", &r.bus_e2e_us)
    );
    println!(
        "{}",
        pct_line("ping-pong RTT (floor)", "µs", &r.pingpong_us)
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pong_is_acc_command_sized() {
        use msg_types::{AccCommand, LcmMessage};
        assert_eq!(PONG_BYTES, AccCommand::default().encode().len());
    }
}
