//! `gvf-tools experiments --trace`: one episode's ticks as CSV (true state after each step,
//! the controller's mode and command, the GVF predictions and the rear alert), for reading a
//! collision or a missed warning tick by tick.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::controllers::ControllerKind;
use super::episode::TracePoint;

/// File name of an episode's trace inside the run's `traces/` directory.
pub fn trace_path(dir: &Path, case_id: &str, seed: u64, controller: ControllerKind) -> PathBuf {
    dir.join("traces")
        .join(format!("{case_id}-s{seed}-{}.csv", controller.name()))
}

fn opt(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map(|x| format!("{x:.3}"))
        .unwrap_or_default()
}

/// The CSV text of one trace (empty cells: no such vehicle, or no GVF models).
pub fn trace_csv(points: &[TracePoint]) -> String {
    let mut s = String::from(
        "t_s,ego_speed_mps,ego_accel_mps2,applied_target_mps,mode,lead_gap_m,lead_speed_mps,\
safe_margin_m,rear_gap_m,rear_speed_mps,front_prediction,rear_prediction,rear_alert_level\n",
    );
    for p in points {
        // Writing into a String cannot fail.
        let _ = writeln!(
            s,
            "{:.2},{:.3},{:.3},{:.3},{},{},{},{},{},{},{},{},{}",
            p.t_s,
            p.ego_speed_mps,
            p.ego_accel_mps2,
            p.applied_target_mps,
            p.mode,
            opt(p.lead.map(|l| l.0)),
            opt(p.lead.map(|l| l.1)),
            opt(p.safe_margin_m()),
            opt(p.rear.map(|r| r.0)),
            opt(p.rear.map(|r| r.1)),
            opt(Some(p.front_prediction)),
            opt(Some(p.rear_prediction)),
            p.rear_alert_level,
        );
    }
    s
}

/// Write one episode's trace to [`trace_path`].
pub fn write_trace(
    dir: &Path,
    case_id: &str,
    seed: u64,
    controller: ControllerKind,
    points: &[TracePoint],
) -> Result<()> {
    let path = trace_path(dir, case_id, seed, controller);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    std::fs::write(&path, trace_csv(points)).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_without_lead_or_models_leaves_those_cells_empty() {
        let p = TracePoint {
            t_s: 1.5,
            lead: None,
            rear: Some((12.0, 20.0)),
            ego_speed_mps: 20.0,
            ego_accel_mps2: -1.0,
            applied_target_mps: 19.5,
            mode: "hold",
            front_prediction: f64::NAN,
            rear_prediction: 0.25,
            rear_alert_level: 1,
        };
        let csv = trace_csv(&[p]);
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let row: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(header.len(), row.len());
        assert_eq!(
            row,
            [
                "1.50", "20.000", "-1.000", "19.500", "hold", "", "", "", "12.000", "20.000", "",
                "0.250", "1"
            ]
        );
    }
}
