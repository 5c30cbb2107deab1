//! Plot of one simulator run: speeds (ego, lead, rear) and gaps (lead, rear) over time, as PNG
//! or SVG (by file extension), with DejaVu Sans text when the font is installed.

use anyhow::{anyhow, Result};
use gvf_sim::Truth;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// The Debian `fonts-dejavu-core` font (installed by scripts/setup.sh).
const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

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

/// Register DejaVu Sans as "sans-serif"; false when the font is not available.
fn register_font() -> bool {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *REGISTERED.get_or_init(|| match std::fs::read(FONT_PATH) {
        Ok(bytes) => {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        }
        Err(_) => false,
    })
}

type Series<'a> = (&'a str, RGBColor, fn(&PlotSample) -> f64);

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    samples: &[PlotSample],
    caption: &str,
    y_label: &str,
    series: &[Series],
    text: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let t_max = samples.last().map_or(1.0, |s| s.t_s).max(1e-3);
    let y_max = samples
        .iter()
        .flat_map(|s| series.iter().map(move |(_, _, f)| f(s)))
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        * 1.05;
    let y_min = samples
        .iter()
        .flat_map(|s| series.iter().map(move |(_, _, f)| f(s)))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::min);
    let mut b = ChartBuilder::on(area);
    b.margin(10);
    if text {
        b.caption(caption, ("sans-serif", 18))
            .x_label_area_size(35)
            .y_label_area_size(50);
    }
    let mut chart = b
        .build_cartesian_2d(0.0..t_max, y_min..y_max)
        .map_err(|e| anyhow!("{e:?}"))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("time (s)")
            .y_desc(y_label)
            .label_style(("sans-serif", 13));
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw().map_err(|e| anyhow!("{e:?}"))?;
    for &(name, color, f) in series {
        // Split into runs where the value exists (a vehicle can be absent).
        let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for s in samples {
            let v = f(s);
            if v.is_finite() {
                runs.last_mut().expect("non-empty").push((s.t_s, v));
            } else if !runs.last().expect("non-empty").is_empty() {
                runs.push(Vec::new());
            }
        }
        let mut first = true;
        for run in runs.into_iter().filter(|r| !r.is_empty()) {
            let drawn = chart
                .draw_series(LineSeries::new(run, color.stroke_width(2)))
                .map_err(|e| anyhow!("{e:?}"))?;
            if first && text {
                drawn.label(name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
            first = false;
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| anyhow!("{e:?}"))?;
    }
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    samples: &[PlotSample],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let text = register_font();
    root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
    let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 / 2);
    panel(
        &top,
        samples,
        &format!("{title}: speeds"),
        "speed (m/s)",
        &[
            ("ego", BLUE, |s| s.ego_speed_mps),
            ("lead", RED, |s| s.lead_speed_mps),
            ("rear", GREEN, |s| s.rear_speed_mps),
        ],
        text,
    )?;
    panel(
        &bottom,
        samples,
        &format!("{title}: gaps"),
        "gap (m)",
        &[
            ("lead gap", RED, |s| s.lead_gap_m),
            ("rear gap", GREEN, |s| s.rear_gap_m),
        ],
        text,
    )?;
    root.present().map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}

/// Write the plot to `path` (`.svg` → SVG, anything else → PNG).
pub fn plot_run(path: &Path, title: &str, samples: &[PlotSample]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let size = (1000, 700);
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"))
    {
        draw(
            SVGBackend::new(path, size).into_drawing_area(),
            title,
            samples,
        )
    } else {
        draw(
            BitMapBackend::new(path, size).into_drawing_area(),
            title,
            samples,
        )
    }
}
