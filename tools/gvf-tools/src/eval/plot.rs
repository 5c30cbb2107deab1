//! Figure-3-style plots of an evaluation episode (paper, Fig. 3): front-safety predictions per
//! gamma against the actual front safety signal, the same for rear safety, and the perceived
//! ranges against the safety-box lengths; PNG or SVG by file extension, DejaVu Sans text.

use std::path::Path;

use anyhow::{anyhow, bail, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

/// The Debian `fonts-dejavu-core` font (installed by scripts/setup.sh).
const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Register DejaVu Sans as "sans-serif" (once).
fn register_font() -> Result<()> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| match std::fs::read(FONT_PATH) {
        Ok(bytes) => {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        }
        Err(_) => false,
    });
    if !ok {
        bail!("cannot register {FONT_PATH} (apt-get install fonts-dejavu-core)");
    }
    Ok(())
}

/// One line: name, colour, (t, value) points (non-finite values break the line).
pub struct Line {
    /// Legend entry.
    pub name: String,
    /// Colour.
    pub color: RGBColor,
    /// Points.
    pub points: Vec<(f64, f64)>,
}

/// One panel.
pub struct Panel {
    /// Caption.
    pub caption: String,
    /// Y axis label.
    pub y_label: String,
    /// Y range, or `None` for the data range.
    pub y_range: Option<(f64, f64)>,
    /// Lines.
    pub lines: Vec<Line>,
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let finite = || {
        p.lines
            .iter()
            .flat_map(|l| l.points.iter())
            .filter(|(_, v)| v.is_finite())
    };
    let t_max = finite().map(|(t, _)| *t).fold(1e-3, f64::max);
    let (y_min, y_max) = p.y_range.unwrap_or_else(|| {
        let hi = finite().map(|(_, v)| *v).fold(1.0, f64::max) * 1.05;
        let lo = finite().map(|(_, v)| *v).fold(0.0, f64::min);
        (lo, hi)
    });
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .caption(&p.caption, ("sans-serif", 17))
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..t_max, y_min..y_max)
        .map_err(|e| anyhow!("{e:?}"))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(p.y_label.as_str())
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| anyhow!("{e:?}"))?;
    for line in &p.lines {
        let color = line.color;
        let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for &(t, v) in &line.points {
            if v.is_finite() {
                runs.last_mut().expect("non-empty").push((t, v));
            } else if !runs.last().expect("non-empty").is_empty() {
                runs.push(Vec::new());
            }
        }
        let mut first = true;
        for run in runs.into_iter().filter(|r| !r.is_empty()) {
            let drawn = chart
                .draw_series(LineSeries::new(run, color.stroke_width(2)))
                .map_err(|e| anyhow!("{e:?}"))?;
            if first {
                drawn.label(line.name.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
            first = false;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, panels: &[Panel]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (a, p) in areas.iter().zip(panels) {
        draw_panel(a, p)?;
    }
    root.present().map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}

/// Write `panels` side by side to `path` (`.svg` -> SVG, else PNG).
pub fn plot_panels(path: &Path, panels: &[Panel]) -> Result<()> {
    register_font()?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let size = (560 * panels.len().max(1) as u32, 420);
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"))
    {
        draw(SVGBackend::new(path, size).into_drawing_area(), panels)
    } else {
        draw(BitMapBackend::new(path, size).into_drawing_area(), panels)
    }
}
