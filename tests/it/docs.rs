//! The docs check: every command in a fenced `sh` block of the README, `docs/*.md` and
//! `models/README.md` is classified in [`CHECKS`] and checked as written — run in a scratch
//! directory, its arguments checked by the program, or found in CI's script; a new or changed
//! command fails here until it is classified.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use gvf_tests::{heavy, run_with_timeout, workspace_bin, workspace_root, TempDir};

/// How a documented command is checked.
#[derive(Debug, Clone, Copy)]
enum Check {
    /// Run by bash exactly as written, in a scratch directory that has the repository's
    /// `config/`, `models/` and `scripts/`, an empty `docs/img/`, and `target/release/` holding
    /// this test's binaries, which are also first on `PATH` (as after an install).
    Run,
    /// Run exactly as written with `GVF_CHECK_ARGS=1`: the program parses its arguments and
    /// exits (for commands that take minutes to hours, e.g. training).
    Args,
    /// `cargo build`: every `-p NAME` is a package of the workspace.
    CargoPackages,
    /// A line of `.ci/run` (with or without a leading `bash `) is this command.
    Ci,
    /// Not run here, for the reason given (root, systemd, the benchmark suite); a script it
    /// names must exist and pass `bash -n`.
    ByHand(&'static str),
}

/// Every documented command and its check.
const CHECKS: &[(&str, Check)] = &[
    // README.md
    ("bash scripts/demo.sh", Check::Ci),
    ("bash scripts/test.sh", Check::Ci),
    // docs/operators.md
    ("scripts/setup.sh", Check::Ci),
    ("cargo build --release -p gvf_safetyd", Check::CargoPackages),
    ("target/release/gvf-safetyd print-config > my.toml", Check::Run),
    ("cargo build --release -p gvf_safetyd -p gvf-tools", Check::Ci),
    (
        "sudo scripts/install.sh --bin-from target/release --onnxruntime \"$(ls .venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.* | head -n1)\"",
        Check::ByHand("needs root; tests/it/install.rs installs into a temporary prefix"),
    ),
    (
        "sudo useradd --system --home /var/lib/gvf-safety --shell /usr/sbin/nologin gvf-safety",
        Check::ByHand("needs root"),
    ),
    (
        "sudo scripts/install.sh --bin-from target/release --onnxruntime /path/to/libonnxruntime.so.1.31.1",
        Check::ByHand("needs root; tests/it/install.rs installs into a temporary prefix"),
    ),
    (
        "sudoedit /etc/gvf-safety/gvf-safetyd.toml",
        Check::ByHand("needs root"),
    ),
    (
        "sudo systemctl daemon-reload && sudo systemctl enable --now gvf-safetyd",
        Check::ByHand("needs root and systemd"),
    ),
    ("journalctl -u gvf-safetyd -f", Check::ByHand("needs systemd")),
    (
        "gvf-tools sim --scenario emergency-stop --seed 1 --out in.lcmlog",
        Check::Run,
    ),
    ("gvf-safetyd replay --in in.lcmlog --out out.lcmlog", Check::Run),
    (
        "gvf-tools plot-replay in.lcmlog out.lcmlog --out run.png",
        Check::Run,
    ),
    (
        "gvf-tools export-mcap in.lcmlog out.lcmlog --out run.mcap",
        Check::Run,
    ),
    // docs/simulator.md
    (
        "gvf-tools sim --scenario follow-and-stop --seed 1 --out /tmp/fas.lcmlog --plot docs/img/sim-follow-and-stop.png",
        Check::Run,
    ),
    (
        "gvf-tools sim --scenario emergency-stop --seed 1 --out /tmp/es.lcmlog --driver acc-ca",
        Check::Run,
    ),
    (
        "gvf-tools sim --scenario random --seed 7 --out /tmp/r.lcmlog --driver target-policy",
        Check::Run,
    ),
    (
        "gvf-tools sim --scenario random --seed 7 --out /tmp/lidar.lcmlog --lidar 128x1024 --duration 10",
        Check::Run,
    ),
    (
        "gvf-tools sim --scenario follow-and-stop --seed 2 --out /tmp/g.lcmlog --param lead_decel_mps2=8 --param rear_driver=tailgating",
        Check::Run,
    ),
    (
        "scripts/netns-run sh -c 'gvf-safetyd run & d=$!; gvf-tools sim --scenario emergency-stop --seed 1 --closed-loop --lockstep; kill $d; wait $d'",
        Check::Run,
    ),
    // docs/BENCHMARKS.md
    (
        "scripts/bench.sh",
        Check::ByHand("the recorded benchmark run, about 15 minutes on a quiet machine"),
    ),
    (
        "scripts/bench.sh --quick",
        Check::ByHand("builds a second release tree and installs rt-tests"),
    ),
    (
        "cargo build --release -p gvf-tools -p gvf_safetyd --bins",
        Check::CargoPackages,
    ),
    (
        "gvf-tools sim --scenario stop-and-go --seed 1 --duration 65 --out target-bench/bench-logs/radar.lcmlog",
        Check::Args,
    ),
    (
        "gvf-tools sim --scenario stop-and-go --seed 1 --duration 65 --lidar 128x2404 --out target-bench/bench-logs/lidar.lcmlog",
        Check::Args,
    ),
    (
        "gvf-tools bench stages --quick --out-dir docs/bench/batch",
        Check::Args,
    ),
    (
        "gvf-tools bench alloc --quick --out-dir docs/bench/batch",
        Check::Args,
    ),
    (
        "gvf-tools bench report --out-dir docs/bench/batch",
        Check::Args,
    ),
    ("cargo bench -p gvf_core --bench quality", Check::CargoPackages),
    ("cargo bench -p gvf_core --bench rear_aware", Check::CargoPackages),
    (
        "gvf-tools sim --scenario stop-and-go --seed 1 --duration 65 --out radar.lcmlog",
        Check::Run,
    ),
    (
        "gvf-safetyd replay --in radar.lcmlog --out radar-out.lcmlog",
        Check::Run,
    ),
    (
        "gvf-tools export-mcap radar.lcmlog radar-out.lcmlog --out radar.mcap",
        Check::Run,
    ),
    (
        "gvf-tools sim --scenario stop-and-go --seed 1 --duration 10 --lidar 128x2404 --out lidar.lcmlog",
        Check::Args,
    ),
    (
        "gvf-tools export-mcap lidar.lcmlog --config config/examples/lidar-roof.toml --out lidar.mcap",
        Check::Args,
    ),
    // models/README.md
    (
        "gvf-tools train --cumulant front --out models/front_safety.onnx --steps 300000 --seed 1 --hidden 64,64 --batch 256 --replay 300000 --lr 0.0005 --target-tau 0.005 --sigma 0.5 --target-sigma 0.1 --reset-prob 0.01 --max-action 35 --validation-episodes 12 --eval-every 20000",
        Check::Args,
    ),
    (
        "gvf-tools train --cumulant rear --out models/rear_safety.onnx --steps 300000 --seed 1 --hidden 64,64 --batch 256 --replay 300000 --lr 0.0005 --target-tau 0.005 --sigma 0.5 --target-sigma 0.1 --reset-prob 0.01 --max-action 35 --validation-episodes 12 --eval-every 20000",
        Check::Args,
    ),
    (
        "gvf-tools train --cumulant speed --out models/speed.onnx --steps 60000 --seed 1 --hidden 64,64 --batch 256 --replay 200000 --lr 0.001 --target-tau 0.005 --sigma 0.5 --target-sigma 0.1 --reset-prob 0.01 --max-action 35 --validation-episodes 12 --eval-every 10000",
        Check::Args,
    ),
];

/// The documents whose `sh` blocks are checked.
fn documents() -> Vec<PathBuf> {
    let root = workspace_root();
    let mut docs = vec![root.join("README.md"), root.join("models/README.md")];
    let mut more: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/ is readable")
        .map(|e| e.expect("a docs/ entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    more.sort();
    docs.extend(more);
    docs
}

/// The commands of the fenced `sh`/`bash`/`shell` blocks of `text`: comments dropped,
/// backslash continuations joined, one command per line.
fn shell_commands(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_block = false;
    let mut pending = String::new();
    for line in text.lines() {
        let t = line.trim_start();
        if let Some(info) = t.strip_prefix("```") {
            in_block = !in_block && matches!(info.trim(), "sh" | "bash" | "shell");
            continue;
        }
        if !in_block {
            continue;
        }
        let code = strip_comment(line).trim();
        if code.is_empty() {
            continue;
        }
        if let Some(head) = code.strip_suffix('\\') {
            pending.push_str(head.trim_end());
            pending.push(' ');
            continue;
        }
        pending.push_str(code);
        out.push(std::mem::take(&mut pending));
    }
    out
}

/// `line` without a trailing `# comment` (a `#` outside quotes that starts a word).
fn strip_comment(line: &str) -> &str {
    let (mut single, mut double) = (false, false);
    let mut prev = ' ';
    for (i, c) in line.char_indices() {
        match c {
            '\'' if !double => single = !single,
            '"' if !single => double = !double,
            '#' if !single && !double && prev.is_whitespace() => return &line[..i],
            _ => {}
        }
        prev = c;
    }
    line
}

fn check_of(cmd: &str) -> Option<Check> {
    CHECKS.iter().find(|(c, _)| *c == cmd).map(|(_, k)| *k)
}

#[test]
fn comments_and_continuations_are_parsed_like_a_shell() {
    let text = "x\n```sh\n# a comment\na --b \\\n  c   # why\nd 'e # f' \"g # h\" i#j\n```\n```text\nnot run\n```\n";
    assert_eq!(shell_commands(text), ["a --b c", "d 'e # f' \"g # h\" i#j"]);
}

#[test]
fn every_documented_command_is_classified() {
    let mut unclassified = Vec::new();
    let mut seen = BTreeSet::new();
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).expect("a document is readable");
        for cmd in shell_commands(&text) {
            if check_of(&cmd).is_none() {
                unclassified.push(format!("{}: {cmd}", doc.display()));
            }
            seen.insert(cmd);
        }
    }
    assert!(
        unclassified.is_empty(),
        "documented commands with no check in tests/it/docs.rs (add them to CHECKS):\n{}",
        unclassified.join("\n")
    );
    let stale: Vec<&str> = CHECKS
        .iter()
        .map(|(c, _)| *c)
        .filter(|c| !seen.contains(*c))
        .collect();
    assert!(
        stale.is_empty(),
        "CHECKS lists commands no document has any more:\n{}",
        stale.join("\n")
    );
}

/// A scratch directory laid out as described at [`Check::Run`].
fn scratch() -> (TempDir, PathBuf) {
    let dir = TempDir::new("docs-check");
    let root = workspace_root();
    let bin_dir = workspace_bin("gvf-safetyd")
        .parent()
        .expect("a binary has a directory")
        .to_path_buf();
    for name in ["config", "models", "scripts"] {
        std::os::unix::fs::symlink(root.join(name), dir.path().join(name)).expect("symlink");
    }
    std::fs::create_dir_all(dir.path().join("docs/img")).expect("docs/img");
    std::fs::create_dir_all(dir.path().join("target")).expect("target");
    std::os::unix::fs::symlink(&bin_dir, dir.path().join("target/release")).expect("symlink");
    (dir, bin_dir)
}

fn bash(cmd: &str, cwd: &Path, bin_dir: &Path, check_args: bool, timeout: Duration) {
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut c = Command::new("bash");
    c.arg("-c").arg(cmd).current_dir(cwd).env("PATH", path);
    if check_args {
        c.env("GVF_CHECK_ARGS", "1");
    }
    let out = run_with_timeout(c, timeout);
    assert!(
        out.status.success(),
        "documented command failed ({}): {cmd}\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn documented_commands_work_as_written() {
    let _g = heavy();
    let root = workspace_root();
    let (dir, bin_dir) = scratch();
    let ci = std::fs::read_to_string(root.join(".ci/run")).expect(".ci/run is readable");
    let workspace_packages = workspace_packages();
    for (cmd, check) in CHECKS {
        match check {
            Check::Run => bash(cmd, dir.path(), &bin_dir, false, Duration::from_secs(600)),
            Check::Args => bash(cmd, dir.path(), &bin_dir, true, Duration::from_secs(60)),
            Check::CargoPackages => {
                let words: Vec<&str> = cmd.split_whitespace().collect();
                for pair in words.windows(2).filter(|w| w[0] == "-p") {
                    assert!(
                        workspace_packages.contains(pair[1]),
                        "{cmd}: {} is not a workspace package ({workspace_packages:?})",
                        pair[1]
                    );
                }
            }
            Check::Ci => assert!(
                ci.lines()
                    .map(str::trim)
                    .any(|l| l == *cmd || l.strip_prefix("bash ") == Some(cmd)),
                "{cmd}: not a line of .ci/run"
            ),
            Check::ByHand(reason) => {
                for word in cmd.split_whitespace().filter(|w| w.starts_with("scripts/")) {
                    let script = root.join(word);
                    assert!(
                        script.is_file(),
                        "{cmd} (not run: {reason}): {word} does not exist"
                    );
                    let ok = Command::new("bash")
                        .arg("-n")
                        .arg(&script)
                        .status()
                        .expect("bash runs");
                    assert!(ok.success(), "{cmd}: bash -n {word} failed");
                }
            }
        }
    }
    // What the run commands wrote: the saved configuration loads, the plot exists.
    let saved = dir.path().join("my.toml");
    if let Err(e) = gvf_safetyd::config::load(Some(&saved)) {
        panic!("the saved print-config does not load: {e}");
    }
    assert!(dir
        .path()
        .join("docs/img/sim-follow-and-stop.png")
        .is_file());
}

#[test]
fn argument_check_refuses_bad_arguments() {
    // The Args check is not a pass-through: a misspelt option fails it.
    let (dir, bin_dir) = scratch();
    let mut c = Command::new("bash");
    c.arg("-c")
        .arg("gvf-tools train --cumulant front --out x.onnx --stpes 3")
        .current_dir(dir.path())
        .env(
            "PATH",
            format!("{}:/usr/bin:/bin", bin_dir.to_string_lossy()),
        )
        .env("GVF_CHECK_ARGS", "1");
    let out = run_with_timeout(c, Duration::from_secs(60));
    assert!(!out.status.success());
    assert!(!dir.path().join("x.onnx").exists());
}

/// Names of the workspace's packages (`cargo metadata`).
fn workspace_packages() -> BTreeSet<String> {
    let out = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args([
            "metadata",
            "--no-deps",
            "--format-version",
            "1",
            "--offline",
        ])
        .current_dir(workspace_root())
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata failed");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata JSON");
    v["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .filter_map(|p| p["name"].as_str().map(String::from))
        .collect()
}
