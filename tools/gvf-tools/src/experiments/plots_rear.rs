//! The rear-case figure (`--rear-plot`): one traced rear-heavy episode driven by the daemon's
//! controller without (`gvf-rule-target`) and with (`gvf-rule-rear`) its rear-aware mode, side by
//! side: the speeds of the lead, the ego and the rear vehicle over time, and the front and rear
//! gaps; written as `rear-case.png` and `rear-case.svg`.

use std::path::Path;

use anyhow::{anyhow, bail, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::controllers::ControllerKind;
use super::episode::TracePoint;
use super::plots::{register_font, FONT};
use super::record::EpisodeRecord;

type Line = (&'static str, RGBColor, fn(&TracePoint) -> Option<f64>);

const SPEEDS: [Line; 3] = [
    ("lead", RGBColor(44, 160, 44), |p| p.lead.map(|l| l.1)),
    ("ego", RGBColor(31, 119, 180), |p| Some(p.ego_speed_mps)),
    ("rear", RGBColor(214, 39, 40), |p| p.rear.map(|r| r.1)),
];
const GAPS: [Line; 2] = [
    ("front gap (ego to lead)", RGBColor(44, 160, 44), |p| {
        p.lead.map(|l| l.0)
    }),
    ("rear gap (rear to ego)", RGBColor(214, 39, 40), |p| {
        p.rear.map(|r| r.0)
    }),
];

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    y_label: &str,
    trace: &[TracePoint],
    lines: &[Line],
    y_range: (f64, f64),
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let t1 = trace.last().map_or(1.0, |p| p.t_s).max(1.0);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 16))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..t1, y_range.0..y_range.1)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("time s")
        .y_desc(y_label)
        .label_style((FONT, 12))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for &(name, c, y) in lines {
        chart
            .draw_series(LineSeries::new(
                trace.iter().filter_map(|p| y(p).map(|v| (p.t_s, v))),
                c.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?
            .label(name)
            .legend(move |(x, yy)| {
                PathElement::new(vec![(x, yy), (x + 16, yy)], c.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 12))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

fn range(traces: &[&[TracePoint]], lines: &[Line]) -> (f64, f64) {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for t in traces {
        for p in t.iter() {
            for (_, _, y) in lines {
                if let Some(v) = y(p) {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
        }
    }
    (lo, hi + 0.05 * (hi - lo))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    case: &str,
    runs: &[(&EpisodeRecord, &str)],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((2, runs.len()));
    let traces: Vec<&[TracePoint]> = runs.iter().map(|(r, _)| r.trace.as_slice()).collect();
    let (speeds, gaps) = (range(&traces, &SPEEDS), range(&traces, &GAPS));
    for (col, (r, label)) in runs.iter().enumerate() {
        let end = r.metrics.collision.map_or_else(
            || "no collision".to_string(),
            |c| match r.metrics.rear_impact_mps {
                Some(v) => format!("{c} collision at {v:.1} m/s"),
                None => format!("{c} collision"),
            },
        );
        let head = format!("{case} seed {}, {label}: {end}", r.seed);
        panel(
            &areas[col],
            &format!("speeds, {head}"),
            "speed m/s",
            &r.trace,
            &SPEEDS,
            speeds,
        )?;
        panel(
            &areas[runs.len() + col],
            &format!("gaps, {label}"),
            "gap m",
            &r.trace,
            &GAPS,
            gaps,
        )?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Write `rear-case.png` and `rear-case.svg` into `dir` for the first traced (case, seed) that
/// both `gvf-rule-target` and `gvf-rule-rear` drove.
pub fn write_rear_case(dir: &Path, records: &[EpisodeRecord]) -> Result<()> {
    let find = |k: ControllerKind, case: &str, seed: u64| {
        records.iter().find(|r| {
            r.controller == k && r.case.id == case && r.seed == seed && !r.trace.is_empty()
        })
    };
    let Some((without, with)) = records.iter().find_map(|r| {
        (r.controller == ControllerKind::RuleTarget && !r.trace.is_empty())
            .then(|| find(ControllerKind::RuleRear, &r.case.id, r.seed).map(|w| (r, w)))
            .flatten()
    }) else {
        bail!("--rear-plot: no case traced with both gvf-rule-target and gvf-rule-rear");
    };
    register_font()?;
    let runs = [
        (without, "without the rear-aware mode"),
        (with, "with the rear-aware mode"),
    ];
    let case = without.case.id.as_str();
    let png = dir.join("rear-case.png");
    draw(
        BitMapBackend::new(&png, (1500, 900)).into_drawing_area(),
        case,
        &runs,
    )?;
    let svg = dir.join("rear-case.svg");
    draw(
        SVGBackend::new(&svg, (1500, 900)).into_drawing_area(),
        case,
        &runs,
    )?;
    Ok(())
}
