//! Plot of one simulator run: speeds (ego, lead, rear) and gaps (lead, rear) over time, as PNG
//! or SVG (by file extension), on the shared panels of `crate::plot`.

use crate::plot::{write_figure, Panel, Series};
use anyhow::Result;
use gvf_sim::Truth;
use plotters::style::{BLUE, GREEN, RED};
use std::path::Path;

/// One step's values (NaN where a vehicle is absent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlotSample {
    pub t_s: f64,
    pub ego_speed_mps: f64,
    pub lead_speed_mps: f64,
    pub rear_speed_mps: f64,
    pub lead_gap_m: f64,
    pub rear_gap_m: f64,
}

impl From<&Truth> for PlotSample {
    fn from(t: &Truth) -> Self {
        PlotSample {
            t_s: t.time_us as f64 * 1e-6,
            ego_speed_mps: t.ego_speed_mps,
            lead_speed_mps: t.lead.map_or(f64::NAN, |l| l.speed_mps),
            rear_speed_mps: t.rear.map_or(f64::NAN, |r| r.speed_mps),
            lead_gap_m: t.lead.map_or(f64::NAN, |l| l.gap_m),
            rear_gap_m: t.rear.map_or(f64::NAN, |r| r.gap_m),
        }
    }
}

/// Write the plot to `path` (`.svg` → SVG, anything else → PNG): speeds, then gaps.
pub fn plot_run(path: &Path, title: &str, samples: &[PlotSample]) -> Result<()> {
    let panels = [
        Panel {
            caption: format!("{title}: speeds"),
            y_label: "speed (m/s)".into(),
            series: vec![
                Series::new("ego", BLUE, |s: &PlotSample| s.ego_speed_mps),
                Series::new("lead", RED, |s: &PlotSample| s.lead_speed_mps),
                Series::new("rear", GREEN, |s: &PlotSample| s.rear_speed_mps),
            ],
            y_range: None,
        },
        Panel {
            caption: format!("{title}: gaps"),
            y_label: "gap (m)".into(),
            series: vec![
                Series::new("lead gap", RED, |s: &PlotSample| s.lead_gap_m),
                Series::new("rear gap", GREEN, |s: &PlotSample| s.rear_gap_m),
            ],
            y_range: None,
        },
    ];
    write_figure(path, (1000, 700), samples, |s| s.t_s, &panels)
}
