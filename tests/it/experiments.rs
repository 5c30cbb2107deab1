//! The experiments on a reduced grid (`gvf-tools experiments --reduced`: the paper's two
//! scenarios and follow-and-stop at 50 and 110 km/h with the lead braking at 4.5 and 9 m/s²,
//! attentive rear drivers) on the shipped models: the daemon's GVF rule-based controller and
//! the ACC/CA baseline must not collide on any control case; the run writes its CSV, Markdown
//! and plots.

use std::process::Command;
use std::time::Duration;

use gvf_tests::{run_with_timeout, workspace_bin, workspace_root};

/// Rows of `episodes.csv` as (header → value) maps.
fn read_csv(path: &std::path::Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(path).expect("episodes.csv");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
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
    let _ = std::fs::remove_dir_all(&out);
}
