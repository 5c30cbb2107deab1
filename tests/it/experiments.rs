//! The experiments on a reduced grid (`gvf-tools experiments --reduced`: the paper's two
//! scenarios and follow-and-stop at 50 and 110 km/h with the lead braking at 4.5 and 9 m/s²,
//! attentive rear drivers) on the shipped models: the daemon's GVF rule-based controller and
//! the ACC/CA baseline must not collide on any control case; the run writes its CSV, Markdown,
//! plots and per-episode traces. `--case` refuses an id that is not a case.

use std::process::Command;
use std::time::Duration;

use gvf_tests::{run_with_timeout, workspace_bin, workspace_root};

/// Rows of a CSV file (`episodes.csv`, a trace) as (header → value) maps.
fn read_csv(path: &std::path::Path) -> Vec<std::collections::HashMap<String, String>> {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            let fields: Vec<&str> = l.split(',').collect();
            assert_eq!(
                fields.len(),
                header.len(),
                "{}: a row with {} fields under a header of {}: {l}",
                path.display(),
                fields.len(),
                header.len()
            );
            header
                .iter()
                .cloned()
                .zip(fields.into_iter().map(str::to_string))
                .collect()
        })
        .collect()
}

#[test]
fn reduced_grid_has_no_collisions_for_gvf_rule_and_acc_ca() {
    let root = workspace_root();
    let out = std::env::temp_dir().join(format!("gvf-exp-it-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut cmd = Command::new(workspace_bin("gvf-tools"));
    cmd.current_dir(&root).args([
        "experiments",
        "--reduced",
        "--seeds",
        "1",
        "--models",
        root.join("models").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--trace",
    ]);
    let o = run_with_timeout(cmd, Duration::from_secs(900));
    assert!(
        o.status.success(),
        "experiments failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in ["episodes.csv", "results.md", "fig4.png", "fig4.svg"] {
        assert!(out.join(f).is_file(), "{f} not written");
    }
    let rows = read_csv(&out.join("episodes.csv"));
    for controller in ["gvf-rule-target", "acc-ca"] {
        let mine: Vec<_> = rows
            .iter()
            .filter(|r| {
                r["controller"] == controller && (r["group"] == "paper" || r["group"] == "grid")
            })
            .collect();
        assert!(
            mine.len() >= 4,
            "{controller}: only {} control episodes",
            mine.len()
        );
        for r in mine {
            assert_eq!(
                r["collision"], "none",
                "{controller} collided on {} seed {}",
                r["case"], r["seed"]
            );
            let min_gap: f64 = r["min_gap_m"].parse().unwrap();
            assert!(
                min_gap > 0.0,
                "{controller} on {}: min gap {min_gap}",
                r["case"]
            );
        }
    }
    // `--trace`: one CSV per episode, a row per tick, readable by the same CSV reader.
    for r in &rows {
        let path = out.join("traces").join(format!(
            "{}-s{}-{}.csv",
            r["case"], r["seed"], r["controller"]
        ));
        let ticks = read_csv(&path);
        let duration_s: f64 = r["duration_s"].parse().unwrap();
        // Every tick of the episode, the last one at its end (state after each 50 ms step).
        assert_eq!(
            ticks.len(),
            (duration_s / 0.05).round() as usize,
            "{}: ticks for {duration_s} s",
            path.display()
        );
        let last_t: f64 = ticks[ticks.len() - 1]["t_s"].parse().unwrap();
        assert!(
            (last_t - duration_s).abs() < 1e-6,
            "{}: last tick at {last_t} s, episode {duration_s} s",
            path.display()
        );
        if r["controller"].starts_with("gvf-") {
            let p: f64 = ticks[0]["front_prediction"].parse().unwrap();
            assert!((0.0..=1.0).contains(&p), "{}: {p}", path.display());
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn an_unknown_case_id_is_refused_by_name_before_anything_runs() {
    let out = std::env::temp_dir().join(format!("gvf-exp-it-case-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = Command::new(workspace_bin("gvf-tools"))
        .current_dir(workspace_root())
        .args(["experiments", "--case", "grid-131kmh-2mps2-slow", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--case grid-131kmh-2mps2-slow: no such case"),
        "{err}"
    );
    assert!(!out.exists(), "the run created {}", out.display());
}
