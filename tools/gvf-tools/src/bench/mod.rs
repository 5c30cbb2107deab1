//! `gvf-tools bench PART`: the benchmark suite, each stage against its floor (parts `stages`,
//! `loop`, `replay`, `alloc`, `bus`, `report` for the table from the JSON results, `all` for every
//! part then `report`; `pong` is the bus benchmark's plain LCM peer). Results go to `--out-dir`
//! (default `docs/bench`): `results/PART.json`, `.hgrm` files per part, and `RESULTS.md`.

mod bus;
mod common;
mod gemv_rows;
mod replay;
mod stages;
mod tick_loop;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Serialize;
use serde_json::Value;

use common::{init_ort, machine, model_set, write_json, Machine};

/// Which part of the suite.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Everything, then the report.
    All,
    /// Stage benchmarks (box pass vs memcpy, features, inference ORT vs native, control).
    Stages,
    /// Tick loop at each rate on each log, beside cyclictest.
    Loop,
    /// Replay throughput and replay peak RSS.
    Replay,
    /// Heap allocations per steady-state tick (gvf-bench-alloc).
    Alloc,
    /// Bus end-to-end vs LCM ping-pong over udpm in a private namespace.
    Bus,
    /// Write RESULTS.md from the JSON results.
    Report,
    /// The bus benchmark's ponger (internal).
    Pong,
}

/// Arguments of `gvf-tools bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Which part to run.
    #[arg(value_enum)]
    pub part: Part,
    /// Recorded radar-only log (`gvf-tools sim ... --out`).
    #[arg(long, default_value = "target-bench/bench-logs/radar.lcmlog")]
    pub radar_log: PathBuf,
    /// Recorded LIDAR log (`gvf-tools sim ... --lidar BEAMSxCOLS --out`).
    #[arg(long, default_value = "target-bench/bench-logs/lidar.lcmlog")]
    pub lidar_log: PathBuf,
    /// Where results, `.hgrm` files and RESULTS.md go.
    #[arg(long, default_value = "docs/bench")]
    pub out_dir: PathBuf,
    /// Scratch directory (stand-in models, replay outputs).
    #[arg(long, default_value = "target-bench/bench-work")]
    pub work_dir: PathBuf,
    /// A few seconds per loop and bus run, fewer repetitions elsewhere (not for the record).
    #[arg(long)]
    pub quick: bool,
    /// Seconds per loop / bus run (default 60, or 5 with --quick).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Tick rates of the loop benchmark, Hz.
    #[arg(long, value_delimiter = ',', default_value = "20,100,1000")]
    pub rates: Vec<f64>,
    /// Skip cyclictest beside the loop (not for the record).
    #[arg(long)]
    pub no_cyclictest: bool,
    /// Loop: after each run, the same run with the pre-deadline warm-up off
    /// (`tick.warm_up_lead_ms = 0`), for the comparison.
    #[arg(long)]
    pub compare_warm_up: bool,
    /// Loop: after each run, the same run with the pre-deadline busy-wait off
    /// (`tick.spin_lead_ms = 0`), for the comparison.
    #[arg(long)]
    pub compare_spin: bool,
    /// Loop: after each run, the same run with `models.engine = "onnxruntime"`, for the
    /// comparison.
    #[arg(long)]
    pub compare_engine: bool,
    /// Loop: after each run, the same run writing the run's record (into `--work-dir`, deleted
    /// after each run) three ways: flushed only when the writer's 1 MiB buffer is full, flushed
    /// every `record.flush_interval_ms`, and that with an `fdatasync` after every flush.
    #[arg(long)]
    pub compare_record: bool,
    /// Loop: after each run, the same run serving the live Foxglove view (on loopback) to one
    /// subscriber that takes every channel, as `run --foxglove` does.
    #[arg(long)]
    pub compare_foxglove: bool,
    /// Loop: which of the two logs to run (`radar`, `lidar`).
    #[arg(long, value_delimiter = ',', default_value = "radar,lidar")]
    pub loop_logs: Vec<String>,
}

fn sibling_bin(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let p = exe.with_file_name(name);
    if !p.is_file() {
        bail!("{} is missing: build the workspace binaries (cargo build --release --workspace --bins)", p.display());
    }
    Ok(p)
}

fn duration(a: &BenchArgs) -> f64 {
    a.duration.unwrap_or(if a.quick { 5.0 } else { 60.0 })
}

#[derive(Serialize)]
struct Wrapped<T: Serialize> {
    machine: Machine,
    quick: bool,
    command: String,
    result: T,
}

fn save<T: Serialize>(a: &BenchArgs, part: &str, m: Machine, result: T) -> Result<()> {
    let path = a.out_dir.join("results").join(format!("{part}.json"));
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    write_json(
        &path,
        &Wrapped {
            machine: m,
            quick: a.quick,
            command,
            result,
        },
    )?;
    println!("-> {}", path.display());
    Ok(())
}

fn need_logs(a: &BenchArgs) -> Result<()> {
    for l in [&a.radar_log, &a.lidar_log] {
        if !l.is_file() {
            bail!(
                "{} is missing: record it with gvf-tools sim (scripts/bench.sh does)",
                l.display()
            );
        }
    }
    Ok(())
}

fn stages(a: &BenchArgs) -> Result<()> {
    need_logs(a)?;
    let m = machine();
    let root = gvf_safetyd::config::project_root();
    let models = model_set(&root, &a.work_dir.join("models"))?;
    let (env, _) = init_ort()?;
    let r = stages::run(
        &env,
        &models,
        &a.radar_log,
        &a.lidar_log,
        a.quick,
        &a.out_dir,
    )?;
    save(a, "stages", m, r)
}

fn loops(a: &BenchArgs) -> Result<()> {
    need_logs(a)?;
    let m = machine();
    let root = gvf_safetyd::config::project_root();
    let models = model_set(&root, &a.work_dir.join("models"))?;
    let (env, _) = init_ort()?;
    let mut all = Vec::new();
    for (label, log, lidar) in [
        ("radar", &a.radar_log, false),
        ("lidar", &a.lidar_log, true),
    ] {
        if !a.loop_logs.iter().any(|l| l == label) {
            continue;
        }
        for &rate in &a.rates {
            let mut variants = vec![tick_loop::LoopVariant::AsConfigured];
            if a.compare_warm_up {
                variants.push(tick_loop::LoopVariant::NoWarmUp);
            }
            if a.compare_spin {
                variants.push(tick_loop::LoopVariant::NoSpin);
            }
            if a.compare_engine {
                variants.push(tick_loop::LoopVariant::OrtEngine);
            }
            if a.compare_record {
                variants.extend(tick_loop::LoopVariant::RECORDING);
            }
            if a.compare_foxglove {
                variants.push(tick_loop::LoopVariant::Foxglove);
            }
            for variant in variants {
                let o = tick_loop::LoopOptions {
                    log_label: label.into(),
                    log: log.clone(),
                    lidar,
                    rate_hz: rate,
                    duration_s: duration(a),
                    cyclictest: !a.no_cyclictest,
                    variant,
                    work_dir: a.work_dir.clone(),
                };
                all.push(tick_loop::run_one(&env, &models, &o, &a.out_dir)?);
            }
        }
    }
    save(a, "loop", m, all)
}

fn replay(a: &BenchArgs) -> Result<()> {
    need_logs(a)?;
    let m = machine();
    let root = gvf_safetyd::config::project_root();
    let models = model_set(&root, &a.work_dir.join("models"))?;
    let (env, _) = init_ort()?;
    let daemon = sibling_bin("gvf-safetyd")?;
    std::fs::create_dir_all(&a.work_dir)?;
    let r = vec![
        replay::run_one(
            &env,
            &models,
            "radar",
            &a.radar_log,
            false,
            5000.0,
            &daemon,
            &a.work_dir,
        )?,
        replay::run_one(
            &env,
            &models,
            "lidar",
            &a.lidar_log,
            true,
            200.0,
            &daemon,
            &a.work_dir,
        )?,
    ];
    save(a, "replay", m, r)
}

fn alloc(a: &BenchArgs) -> Result<()> {
    need_logs(a)?;
    let m = machine();
    let bin = sibling_bin("gvf-bench-alloc")?;
    let ticks = if a.quick { "100" } else { "400" };
    // Inside a private namespace so that the live LcmSink path (udpm) is counted too.
    let mut cmd = if gvf_tests::in_private_netns() {
        std::process::Command::new(&bin)
    } else {
        let mut c = gvf_tests::netns_command(&bin);
        c.env("LCM_DEFAULT_URL", bus::BUS_URL);
        c
    };
    cmd.arg(&a.radar_log)
        .arg(&a.lidar_log)
        .arg(&a.work_dir)
        .arg(ticks)
        .stderr(std::process::Stdio::inherit());
    let out = cmd.output().context("run gvf-bench-alloc")?;
    if !out.status.success() {
        bail!("gvf-bench-alloc failed ({})", out.status);
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .next_back()
        .context("gvf-bench-alloc printed nothing")?;
    let v: Value = serde_json::from_str(line).context("gvf-bench-alloc output")?;
    save(a, "alloc", m, v)
}

fn bus(a: &BenchArgs) -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Some(status) = bus::ensure_netns(&args)? {
        if !status.success() {
            bail!("bench bus inside scripts/netns-run failed ({status})");
        }
        return Ok(());
    }
    let m = machine();
    let root = gvf_safetyd::config::project_root();
    let models = model_set(&root, &a.work_dir.join("models"))?;
    let daemon = sibling_bin("gvf-safetyd")?;
    let mut r = Vec::new();
    for (label, lidar, points, lead_us) in [
        ("radar", false, stages::RADAR_POINTS, 2_000),
        ("lidar", true, stages::LIDAR_POINTS, 12_000),
    ] {
        let o = bus::BusOptions {
            label: label.into(),
            lidar,
            points,
            duration_s: duration(a),
            lead_us,
            url: gvf_tests::env_lcm_url(),
        };
        r.push(bus::run_one(&models, &daemon, &o, &a.out_dir)?);
    }
    save(a, "bus", m, r)
}

/// Entry point of the `bench` command.
pub fn run(a: &BenchArgs) -> Result<()> {
    // Absolute paths: the daemon resolves config paths relative to the config file.
    let mut abs = a.clone();
    for p in [
        &mut abs.radar_log,
        &mut abs.lidar_log,
        &mut abs.out_dir,
        &mut abs.work_dir,
    ] {
        *p = std::path::absolute(&*p)?;
    }
    let a = &abs;
    match a.part {
        Part::Stages => stages(a),
        Part::Loop => loops(a),
        Part::Replay => replay(a),
        Part::Alloc => alloc(a),
        Part::Bus => bus(a),
        Part::Report => report(&a.out_dir),
        Part::Pong => bus::pong(&gvf_tests::env_lcm_url(), duration(a) + 30.0),
        Part::All => {
            stages(a)?;
            replay(a)?;
            alloc(a)?;
            bus_from_all(a)?;
            loops(a)?;
            report(&a.out_dir)
        }
    }
}

/// `bench all` runs the bus part as its own `gvf-tools bench bus` under netns-run.
fn bus_from_all(a: &BenchArgs) -> Result<()> {
    let exe = std::env::current_exe()?;
    let mut cmd = gvf_tests::netns_command(&exe);
    cmd.arg("bench")
        .arg("bus")
        .arg("--out-dir")
        .arg(&a.out_dir)
        .arg("--work-dir")
        .arg(&a.work_dir)
        .arg("--duration")
        .arg(duration(a).to_string())
        .env("LCM_DEFAULT_URL", bus::BUS_URL);
    if a.quick {
        cmd.arg("--quick");
    }
    let st = cmd.status().context("run bench bus under netns-run")?;
    if !st.success() {
        bail!("bench bus failed ({st})");
    }
    Ok(())
}

fn load(out_dir: &Path, part: &str) -> Option<Value> {
    let p = out_dir.join("results").join(format!("{part}.json"));
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

fn f(v: &Value, path: &[&str]) -> Option<f64> {
    let mut x = v;
    for k in path {
        x = x.get(k)?;
    }
    x.as_f64()
}

fn s(v: &Value, path: &[&str]) -> String {
    let mut x = v;
    for k in path {
        match x.get(k) {
            Some(y) => x = y,
            None => return String::new(),
        }
    }
    x.as_str()
        .map(str::to_string)
        .unwrap_or_else(|| x.to_string())
}

fn verdict(ok: Option<bool>) -> &'static str {
    match ok {
        Some(true) => "met",
        Some(false) => "**MISSED**",
        None => "n/a",
    }
}

fn machine_line(v: &Value) -> String {
    let m = &v["machine"];
    format!(
        "{} cores, kernel {}, {}; load average {} at {}{}",
        s(m, &["cores"]),
        s(m, &["kernel"]),
        s(m, &["cpu"]),
        s(m, &["loadavg"]),
        s(m, &["utc"]),
        if v["quick"].as_bool() == Some(true) {
            " (--quick)"
        } else {
            ""
        }
    )
}

/// Write `RESULTS.md`: the target table, then every part's details, from the JSON results.
pub fn report(out_dir: &Path) -> Result<()> {
    let mut t = String::new();
    let mut d = String::new();
    let _ = writeln!(
        t,
        "# Benchmark results (generated by `gvf-tools bench report`)\n"
    );
    let _ = writeln!(
        t,
        "| # | metric | measured | target | verdict |\n|---|---|---|---|---|"
    );
    let mut n_rows = 0usize;
    let mut row =
        |t: &mut String, metric: String, measured: String, target: &str, ok: Option<bool>| {
            n_rows += 1;
            let _ = writeln!(
                t,
                "| {n_rows} | {metric} | {measured} | {target} | {} |",
                verdict(ok)
            );
        };
    let mut machines = Vec::new();
    if let Some(v) = load(out_dir, "stages") {
        machines.push(("stages", machine_line(&v)));
        let r = &v["result"];
        for q in r["ratios"].as_array().into_iter().flatten() {
            let name = s(q, &["name"]);
            let (p50, p99, min, target) = (
                f(q, &["p50"]).unwrap_or(f64::NAN),
                f(q, &["p99"]).unwrap_or(f64::NAN),
                f(q, &["min"]).unwrap_or(f64::NAN),
                f(q, &["target"]),
            );
            let (target, ok) = match target {
                Some(t) => (format!("≤ {t}× (p50)"), Some(p50 <= t)),
                None => ("(reported)".to_string(), None),
            };
            row(
                &mut t,
                name,
                format!("{p50:.2}× (p50), {p99:.2}× (p99), {min:.2}× (min)"),
                &target,
                ok,
            );
        }
        let _ = writeln!(
            d,
            "\n## Stages (ns per call, one run: {})\n",
            machine_line(&v)
        );
        let _ = writeln!(
            d,
            "Clouds from the recorded logs: LIDAR {} points → 131,072, radar {} points → 64 (trimmed or tiled). Models: {}; front layers {}; max |ORT − native| {}.\n",
            s(r, &["lidar_points_recorded"]),
            s(r, &["radar_points_recorded"]),
            s(r, &["models"]),
            r["front_layers"],
            s(r, &["max_abs_diff_ort_native"])
        );
        let _ = writeln!(d, "| stage | min | p50 | p90 | p99 | p99.9 | max | n |\n|---|---|---|---|---|---|---|---|");
        for st in r["stages"].as_array().into_iter().flatten() {
            let p = &st["ns"];
            let _ = writeln!(
                d,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                s(st, &["name"]),
                s(p, &["min"]),
                s(p, &["p50"]),
                s(p, &["p90"]),
                s(p, &["p99"]),
                s(p, &["p999"]),
                s(p, &["max"]),
                s(p, &["count"])
            );
        }
    }
    if let Some(v) = load(out_dir, "loop") {
        machines.push(("loop", machine_line(&v)));
        let _ = writeln!(
            d,
            "\n## Tick loop beside cyclictest (µs; {})\n",
            machine_line(&v)
        );
        let _ = writeln!(d, "| run | ticks | s | tick p50 | tick p99 | tick p99.9 | tick max | jitter p50 | jitter p99 | jitter p99.9 | jitter max | misses | overruns | cyclictest Min/Avg/Max | cyclictest p99 / p99.9 | overflows |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for l in v["result"].as_array().into_iter().flatten() {
            let label = s(l, &["label"]);
            let lidar = label.starts_with("lidar");
            // A comparison run with one of the daemon's timing aids off is shown, but is no
            // target.
            let is_target = !tick_loop::LoopVariant::is_comparison_label(&label);
            let tc = &l["tick_compute_us"];
            let j = &l["jitter_us"];
            let c = &l["cyclictest"];
            let p99 = f(tc, &["p99"]).unwrap_or(f64::NAN);
            let target_us = if lidar { 1500.0 } else { 300.0 };
            if is_target {
                row(
                    &mut t,
                    format!("tick compute p99, {label}"),
                    format!("{p99:.0} µs"),
                    if lidar { "≤ 1.5 ms" } else { "≤ 0.3 ms" },
                    Some(p99 <= target_us),
                );
                let jp = f(j, &["p999"]).unwrap_or(f64::NAN);
                let cp = f(c, &["p999_us"]);
                row(
                    &mut t,
                    format!("wake-up jitter p99.9, {label}"),
                    format!(
                        "{jp:.0} µs vs cyclictest {}",
                        cp.map_or("n/a".into(), |x| format!("{x:.0} µs"))
                    ),
                    "≤ 2× cyclictest",
                    cp.map(|x| jp <= 2.0 * x.max(1.0)),
                );
            }
            let _ = writeln!(
                d,
                "| {label} | {} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {}/{}/{} | {} / {} | {} |",
                s(l, &["ticks"]),
                f(l, &["duration_s"]).unwrap_or(0.0),
                s(tc, &["p50"]),
                s(tc, &["p99"]),
                s(tc, &["p999"]),
                s(tc, &["max"]),
                s(j, &["p50"]),
                s(j, &["p99"]),
                s(j, &["p999"]),
                s(j, &["max"]),
                s(l, &["deadline_misses"]),
                s(l, &["overruns"]),
                s(c, &["min_us"]),
                s(c, &["avg_us"]),
                s(c, &["max_us"]),
                s(c, &["p99_us"]),
                s(c, &["p999_us"]),
                s(c, &["overflows"])
            );
        }
        let _ = writeln!(d, "\nPer-stage histograms, `tick_compute_us.hgrm`, `wakeup_jitter_us.hgrm` and cyclictest's full output (`cyclictest.txt`, its own layout) are in `loop-LOG-RATEhz/`.");
    }
    if let Some(v) = load(out_dir, "bus") {
        machines.push(("bus", machine_line(&v)));
        let _ = writeln!(
            d,
            "\n## Bus over udpm in a private namespace (µs; {})\n",
            machine_line(&v)
        );
        let _ = writeln!(d, "| case | cloud bytes | cycles | consumed | lead | raw publish→ACC p50/p99 | forward p50/p99 | tick→peer p50/p99 | bus e2e p50/p99/p99.9 | ping-pong p50/p99/p99.9 | daemon peak RSS | URL (rmem_max) |\n|---|---|---|---|---|---|---|---|---|---|---|---|");
        for b in v["result"].as_array().into_iter().flatten() {
            let label = s(b, &["label"]);
            let bus99 = f(b, &["bus_e2e_us", "p99"]).unwrap_or(f64::NAN);
            let pp99 = f(b, &["pingpong_us", "p99"]).unwrap_or(f64::NAN);
            row(
                &mut t,
                format!("bus e2e p99, {label}"),
                format!("{bus99:.0} µs vs ping-pong {pp99:.0} µs"),
                "≤ ping-pong p99 + 300 µs",
                Some(bus99 <= pp99 + 300.0),
            );
            let pp = |k: &str| format!("{}/{}", s(&b[k], &["p50"]), s(&b[k], &["p99"]));
            let _ = writeln!(
                d,
                "| {label} | {} | {} | {} | {} µs | {} | {} | {} | {}/{} | {}/{} | {} KiB | `{}` ({}) |",
                s(b, &["cloud_bytes"]),
                s(b, &["cycles"]),
                s(b, &["consumed"]),
                s(b, &["lead_us"]),
                pp("e2e_raw_us"),
                pp("forward_us"),
                pp("tick_to_peer_us"),
                pp("bus_e2e_us"),
                s(&b["bus_e2e_us"], &["p999"]),
                pp("pingpong_us"),
                s(&b["pingpong_us"], &["p999"]),
                s(b, &["daemon_peak_rss_kib"]),
                s(b, &["url"]),
                s(b, &["rmem_max"])
            );
        }
    }
    if let Some(v) = load(out_dir, "replay") {
        machines.push(("replay", machine_line(&v)));
        let _ = writeln!(d, "\n## Replay ({})\n", machine_line(&v));
        let _ = writeln!(d, "| log | MB | ticks | s | ticks/s | binary peak RSS | binary wall incl. start-up |\n|---|---|---|---|---|---|---|");
        for r in v["result"].as_array().into_iter().flatten() {
            let label = s(r, &["label"]);
            let tps = f(r, &["ticks_per_s"]).unwrap_or(f64::NAN);
            let target = f(r, &["target_ticks_per_s"]).unwrap_or(f64::NAN);
            row(
                &mut t,
                format!("replay throughput, {label}"),
                format!("{tps:.0} ticks/s"),
                &format!("≥ {target:.0} ticks/s"),
                Some(tps >= target),
            );
            let rss = f(r, &["binary_peak_rss_kib"]).unwrap_or(0.0);
            row(
                &mut t,
                format!("peak RSS, gvf-safetyd replay {label}"),
                format!("{:.1} MiB", rss / 1024.0),
                "(reported)",
                None,
            );
            let _ = writeln!(
                d,
                "| {label} | {:.1} | {} | {:.2} | {tps:.0} | {:.1} MiB | {:.2} s |",
                f(r, &["log_bytes"]).unwrap_or(0.0) / 1e6,
                s(r, &["ticks"]),
                f(r, &["wall_s"]).unwrap_or(0.0),
                rss / 1024.0,
                f(r, &["binary_wall_s"]).unwrap_or(0.0)
            );
        }
    }
    if let Some(v) = load(out_dir, "bus") {
        for b in v["result"].as_array().into_iter().flatten() {
            if let Some(rss) = f(b, &["daemon_peak_rss_kib"]) {
                row(
                    &mut t,
                    format!("peak RSS, live gvf-safetyd ({})", s(b, &["label"])),
                    format!("{:.1} MiB", rss / 1024.0),
                    "(reported)",
                    None,
                );
            }
        }
    }
    if let Some(v) = load(out_dir, "alloc") {
        machines.push(("alloc", machine_line(&v)));
        let r = &v["result"];
        let _ = writeln!(
            d,
            "\n## Heap allocations per steady-state tick ({})\n",
            machine_line(&v)
        );
        let _ = writeln!(
            d,
            "Counter self-check (one `vec![0; 100]`): {} allocation(s), of which Rust's global allocator saw {}. Models: {}.\n",
            s(r, &["counter_self_check_allocs"]),
            s(r, &["counter_self_check_rust_allocs"]),
            s(r, &["models"])
        );
        let _ = writeln!(d, "| engine | log | sink | ticks | allocations/tick (mean) | max | ticks with any | of them Rust (mean) | Rust max | frees/tick | bytes/tick |\n|---|---|---|---|---|---|---|---|---|---|---|");
        for c in r["cases"].as_array().into_iter().flatten() {
            let mean = f(c, &["allocs_per_tick_mean"]).unwrap_or(f64::NAN);
            // Absent from results written before the Rust counter existed: no verdict.
            let rust = f(c, &["rust_allocs_per_tick_mean"]);
            // Results written before the engine choice existed ran ONNX Runtime.
            let engine = c["engine"].as_str().unwrap_or("onnxruntime");
            // Results written before the field existed were measured when ONNX Runtime was the
            // default (and, before that, the only engine).
            let default_engine = r["default_engine"].as_str().unwrap_or("onnxruntime") == engine;
            // A case with a sweeping controller after the pipeline names it.
            let sweep = c["sweep"]
                .as_str()
                .map_or(String::new(), |w| format!(" + {w}"));
            let case = format!(
                "{engine} engine{}, {} / {}{sweep}",
                if default_engine { " (the default)" } else { "" },
                s(c, &["log"]),
                s(c, &["sink"])
            );
            row(
                &mut t,
                format!("heap allocations per tick, {case}"),
                format!("{mean:.2} (max {})", s(c, &["allocs_per_tick_max"])),
                "0",
                Some(mean == 0.0),
            );
            row(
                &mut t,
                format!("of them through Rust's allocator (the project's Rust code, `ort`, std), {case}"),
                rust.map_or_else(
                    || "(not measured)".to_string(),
                    |r| format!("{r:.2} (max {})", s(c, &["rust_allocs_per_tick_max"])),
                ),
                "0",
                rust.map(|r| r == 0.0),
            );
            let rust = rust.unwrap_or(f64::NAN);
            let _ = writeln!(
                d,
                "| {engine} | {} | {}{sweep} | {} | {mean:.2} | {} | {} | {rust:.2} | {} | {:.2} | {:.0} |",
                s(c, &["log"]),
                s(c, &["sink"]),
                s(c, &["ticks"]),
                s(c, &["allocs_per_tick_max"]),
                s(c, &["ticks_with_allocs"]),
                s(c, &["rust_allocs_per_tick_max"]),
                f(c, &["frees_per_tick_mean"]).unwrap_or(0.0),
                f(c, &["bytes_per_tick_mean"]).unwrap_or(0.0)
            );
        }
        let _ = writeln!(
            d,
            "\n| component alone | allocations/call | of them Rust | frees/call |\n|---|---|---|---|"
        );
        for p in r["parts"].as_array().into_iter().flatten() {
            let _ = writeln!(
                d,
                "| {} | {:.2} | {:.2} | {:.2} |",
                s(p, &["name"]),
                f(p, &["allocs_per_call"]).unwrap_or(0.0),
                f(p, &["rust_allocs_per_call"]).unwrap_or(0.0),
                f(p, &["frees_per_call"]).unwrap_or(0.0)
            );
        }
    }
    if let Some(v) = load(out_dir, "stages") {
        // Last, so the rows above keep their numbers.
        let quality = v["result"]["stages"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|st| st["name"].as_str() == Some(stages::QUALITY_STAGE));
        if let Some(st) = quality {
            let p50_ns = f(&st["ns"], &["p50"]).unwrap_or(f64::NAN);
            row(
                &mut t,
                "quality monitor per tick p50 (3 models × 3 gammas × 2 windows)".into(),
                format!("{:.2} µs", p50_ns / 1000.0),
                "≤ 2 µs",
                Some(p50_ns <= 2000.0),
            );
        }
    }
    let _ = writeln!(t, "\nMachine and load per part:\n");
    for (part, m) in &machines {
        let _ = writeln!(t, "- {part}: {m}");
    }
    let path = out_dir.join("RESULTS.md");
    std::fs::write(&path, format!("{t}{d}"))
        .with_context(|| format!("write {}", path.display()))?;
    println!("{t}");
    println!("-> {}", path.display());
    Ok(())
}
