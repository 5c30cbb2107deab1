//! Plots like the paper's Fig. 4: safe front distance (gap − h_f, negative
//! inside the front safety zone) and deceleration over time, one line per
//! controller, for `emergency-stop` and `follow-and-stop` (first seed);
//! written as `fig4.png` and `fig4.svg`.

use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::cases::CaseGroup;
use super::controllers::ControllerKind;
use super::episode::TracePoint;
use super::record::EpisodeRecord;

const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
pub(super) const FONT: &str = "sans-serif";

pub(super) fn register_font() -> Result<()> {
    static ONCE: Once = Once::new();
    let mut err = None;
    ONCE.call_once(|| match std::fs::read(FONT_PATH) {
        Ok(bytes) => {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_err() {
                err = Some(anyhow!("{FONT_PATH} is not a usable font"));
            }
        }
        Err(e) => err = Some(anyhow!("reading {FONT_PATH}: {e}")),
    });
    err.map_or(Ok(()), Err)
}

fn color(k: ControllerKind) -> RGBColor {
    match k {
        ControllerKind::RuleTarget => RGBColor(31, 119, 180),
        ControllerKind::RuleRear => RGBColor(23, 190, 207),
        ControllerKind::RuleSpeed => RGBColor(44, 160, 44),
        ControllerKind::Fuzzy => RGBColor(148, 103, 189),
        ControllerKind::AccCa => RGBColor(214, 39, 40),
        ControllerKind::Mpc => RGBColor(255, 127, 14),
    }
}

type Series<'a> = Vec<(ControllerKind, &'a [TracePoint])>;

fn with_lead(trace: &[TracePoint]) -> impl Iterator<Item = &TracePoint> {
    trace.iter().filter(|p| p.lead.is_some())
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    y_label: &str,
    series: &Series<'_>,
    y: fn(&TracePoint) -> f64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    // Only the ticks with a lead ahead (the safe front distance needs one).
    let pts = series.iter().flat_map(|(_, t)| with_lead(t));
    let (mut t1, mut lo, mut hi) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        t1 = t1.max(p.t_s);
        lo = lo.min(y(p));
        hi = hi.max(y(p));
    }
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1.0);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..t1, (lo - pad)..(hi + pad))
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("time s")
        .y_desc(y_label)
        .label_style((FONT, 12))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (k, trace) in series {
        let c = color(*k);
        chart
            .draw_series(LineSeries::new(
                with_lead(trace).map(|p| (p.t_s, y(p))),
                c.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?
            .label(k.name())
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

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, records: &[EpisodeRecord]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((2, 2));
    for (col, scen) in ["emergency-stop", "follow-and-stop"].iter().enumerate() {
        let series: Series<'_> = records
            .iter()
            .filter(|r| {
                r.case.group == CaseGroup::Paper && r.case.id == *scen && !r.trace.is_empty()
            })
            .map(|r| (r.controller, r.trace.as_slice()))
            .collect();
        panel(
            &areas[col],
            &format!("({}) safe front distance, {scen}", ["a", "b"][col]),
            "gap − h_f  m",
            &series,
            |p| p.safe_margin_m().unwrap_or(f64::NAN),
        )?;
        panel(
            &areas[2 + col],
            &format!("({}) deceleration, {scen}", ["c", "d"][col]),
            "deceleration m/s²",
            &series,
            |p| -p.ego_accel_mps2,
        )?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Write `fig4.png` and `fig4.svg` into `dir`.
pub fn write_fig4(dir: &Path, records: &[EpisodeRecord]) -> Result<()> {
    register_font()?;
    let png = dir.join("fig4.png");
    draw(
        BitMapBackend::new(&png, (1400, 900)).into_drawing_area(),
        records,
    )?;
    let svg = dir.join("fig4.svg");
    draw(
        SVGBackend::new(&svg, (1400, 900)).into_drawing_area(),
        records,
    )?;
    Ok(())
}
