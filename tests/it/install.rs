//! gvf-safetyd outside the source tree: `scripts/install.sh` into a temporary prefix (from the
//! test's own binaries), the installed daemon replaying from another directory on the installed
//! models, the install's config and unit, and a saved `print-config` used from elsewhere.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use gvf_safetyd::find_onnxruntime_library;
use gvf_tests::{record_sim_log, run_with_timeout, workspace_bin, workspace_root, Output, TempDir};

/// The environment variables that would point the daemon at a data directory.
const DATA_DIR_VARS: [&str; 2] = ["GVF_SAFETY_DATA_DIR", "GVF_SAFETY_ROOT"];

/// The ONNX Runtime library the tests use (`ORT_DYLIB_PATH` or the project's `.venv`).
fn onnxruntime_library() -> PathBuf {
    find_onnxruntime_library(None)
        .unwrap_or_else(|e| panic!("{e}"))
        .path
}

/// `scripts/install.sh ARGS` with the binaries of this test's profile.
fn install(args: &[&Path]) -> Output {
    let profile_dir = workspace_bin("gvf-safetyd")
        .parent()
        .expect("a binary has a directory")
        .to_path_buf();
    let mut c = Command::new("bash");
    c.arg(workspace_root().join("scripts/install.sh"))
        .arg("--bin-from")
        .arg(profile_dir)
        .args(args)
        .env_remove("DESTDIR");
    let out = run_with_timeout(c, Duration::from_secs(120));
    assert!(
        out.status.success(),
        "install.sh: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `daemon replay` in `cwd` with no data-directory variables; `ort` sets
/// `ORT_DYLIB_PATH` (or removes it). Returns (success, stdout, stderr).
fn replay_in(
    cwd: &Path,
    daemon: &Path,
    input: &Path,
    output: &Path,
    config: Option<&Path>,
    ort: Option<&Path>,
) -> (bool, String, String) {
    let mut c = Command::new(daemon);
    c.current_dir(cwd)
        .args(["replay", "--in"])
        .arg(input)
        .arg("--out")
        .arg(output);
    if let Some(config) = config {
        c.arg("--config").arg(config);
    }
    for v in DATA_DIR_VARS {
        c.env_remove(v);
    }
    match ort {
        Some(lib) => c.env("ORT_DYLIB_PATH", lib),
        None => c.env_remove("ORT_DYLIB_PATH"),
    };
    let out = run_with_timeout(c, Duration::from_secs(120));
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A 4 s emergency-stop log in `dir` from `tools` (a `gvf-tools` binary).
fn sim_log(tools: &Path, dir: &Path) -> PathBuf {
    let path = dir.join("emergency-stop.lcmlog");
    record_sim_log(tools, &path, "emergency-stop", 3, 4.0, &[]);
    path
}

/// The `models verified` line of a daemon's stderr.
fn models_line(stderr: &str) -> &str {
    stderr
        .lines()
        .find(|l| l.contains("models verified"))
        .unwrap_or_else(|| panic!("no `models verified` line in:\n{stderr}"))
}

#[test]
fn the_installed_daemon_replays_a_short_override_from_another_directory_on_the_installed_models() {
    let root = workspace_root();
    let tmp = TempDir::new("install");
    let prefix = tmp.join("prefix");
    let work = TempDir::new("install-work");
    assert!(!work.path().starts_with(&root) && !prefix.starts_with(&root));
    let ort = onnxruntime_library();
    let out = install(&[Path::new("--onnxruntime"), &ort, &prefix]);
    let etc = prefix.join("etc/gvf-safety/gvf-safetyd.toml");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!("installed {}", etc.display())),
        "{stdout}"
    );
    let bin = |name: &str| prefix.join("bin").join(name);
    let share = prefix.join("share/gvf-safety");
    for f in [
        "models/front_safety.card.json",
        "models/front_safety.onnx",
        "models/rear_safety.card.json",
        "models/speed.onnx",
        "models/README.md",
        "examples/lidar-roof.toml",
        "examples/radar-only.toml",
        "examples/custom-rig.toml",
    ] {
        assert!(share.join(f).is_file(), "{f} not installed");
    }
    let unit = std::fs::read_to_string(prefix.join("lib/systemd/system/gvf-safetyd.service"))
        .expect("the unit is installed");
    let exec = format!(
        "ExecStart={} run --config {}",
        bin("gvf-safetyd").display(),
        etc.display()
    );
    assert!(unit.lines().any(|l| l == exec), "{exec} not in:\n{unit}");

    // A two-line override in a directory outside the source tree, no data-directory variables.
    let input = sim_log(&bin("gvf-tools"), work.path());
    let override_toml = work.join("my.toml");
    std::fs::write(&override_toml, "[controller]\nbeta1 = 0.4\n").unwrap();
    let (ok, _, stderr) = replay_in(
        work.path(),
        &bin("gvf-safetyd"),
        &input,
        &work.join("override.lcmlog"),
        Some(Path::new("my.toml")),
        Some(&ort),
    );
    assert!(
        ok,
        "installed replay with a two-line override failed:\n{stderr}"
    );
    let models = models_line(&stderr);
    let installed_models = share.join("models");
    for name in ["front_safety.onnx", "rear_safety.onnx", "speed.onnx"] {
        let p = installed_models.join(name);
        assert!(
            models.contains(&p.display().to_string()),
            "{p:?} not in {models}"
        );
    }
    assert!(!models.contains(&root.display().to_string()), "{models}");

    // The installed config names the installed models and the copied library: no environment.
    let (ok, _, stderr) = replay_in(
        work.path(),
        &bin("gvf-safetyd"),
        &input,
        &work.join("etc.lcmlog"),
        Some(&etc),
        None,
    );
    assert!(
        ok,
        "installed replay with the installed config failed:\n{stderr}"
    );
    let copied = prefix.join("lib/gvf-safety").join(ort.file_name().unwrap());
    assert!(
        stderr.contains(&copied.display().to_string()),
        "{copied:?} not loaded:\n{stderr}"
    );
    // ... and gives the source tree's outputs of its own shipped config, byte for byte.
    let (ok, _, stderr) = replay_in(
        work.path(),
        &workspace_bin("gvf-safetyd"),
        &input,
        &work.join("tree.lcmlog"),
        Some(&root.join("config/gvf-safetyd.toml")),
        Some(&ort),
    );
    assert!(ok, "source-tree replay failed:\n{stderr}");
    assert_eq!(
        std::fs::read(work.join("etc.lcmlog")).unwrap(),
        std::fs::read(work.join("tree.lcmlog")).unwrap(),
        "the installed daemon and config differ from the source tree's"
    );

    // Idempotent; an edited config is kept and the new one goes beside it.
    let out = install(&[Path::new("--onnxruntime"), &ort, &prefix]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("is up to date"));
    let new = etc.with_extension("toml.new");
    assert!(!new.exists());
    let edited = format!(
        "{}\n# edited\n",
        std::fs::read_to_string(&etc).unwrap().trim_end()
    );
    std::fs::write(&etc, &edited).unwrap();
    let out = install(&[Path::new("--onnxruntime"), &ort, &prefix]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("gvf-safetyd.toml.new"), "{stdout}");
    assert_eq!(std::fs::read_to_string(&etc).unwrap(), edited);
    assert!(new.is_file());
}

#[test]
fn a_saved_print_config_works_from_another_directory() {
    let ort = onnxruntime_library();
    let (a, b, c) = (
        TempDir::new("print-a"),
        TempDir::new("print-b"),
        TempDir::new("print-c"),
    );
    let daemon = workspace_bin("gvf-safetyd");
    // gvf-safetyd print-config > /elsewhere/my.toml, run from yet another directory.
    let mut cmd = Command::new(&daemon);
    cmd.current_dir(a.path()).arg("print-config");
    for v in DATA_DIR_VARS {
        cmd.env_remove(v);
    }
    let out = run_with_timeout(cmd, Duration::from_secs(30));
    assert!(out.status.success());
    let saved = b.join("my.toml");
    std::fs::write(&saved, &out.stdout).unwrap();
    let input = sim_log(&workspace_bin("gvf-tools"), c.path());
    let (ok, _, stderr) = replay_in(
        c.path(),
        &daemon,
        &input,
        &c.join("saved.lcmlog"),
        Some(&saved),
        Some(&ort),
    );
    assert!(ok, "replay with a saved print-config failed:\n{stderr}");
    // The saved file is the built-in configuration: the same outputs as no config at all.
    let (ok, _, stderr) = replay_in(
        c.path(),
        &daemon,
        &input,
        &c.join("defaults.lcmlog"),
        None,
        Some(&ort),
    );
    assert!(ok, "replay on the built-in defaults failed:\n{stderr}");
    assert_eq!(
        std::fs::read(c.join("saved.lcmlog")).unwrap(),
        std::fs::read(c.join("defaults.lcmlog")).unwrap()
    );
}
