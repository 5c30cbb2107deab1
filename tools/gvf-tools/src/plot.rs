//! Time-series panels on plotters shared by `sim --plot` and `plot-replay`: one chart of
//! named series over time (gaps where a value is absent, NaN), PNG or SVG by file extension,
//! with DejaVu Sans text when the font is installed.

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// The Debian `fonts-dejavu-core` font (installed by scripts/setup.sh).
const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Register DejaVu Sans as "sans-serif"; false when the font is not available.
pub fn register_font() -> bool {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *REGISTERED.get_or_init(|| match std::fs::read(FONT_PATH) {
        Ok(bytes) => {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        }
        Err(_) => false,
    })
}

/// One line of a panel: its legend, colour and value of a sample (NaN: absent).
pub struct Series<'a, T> {
    /// Legend text.
    pub name: String,
    /// Line colour.
    pub color: RGBColor,
    /// The value at a sample.
    pub value: Box<dyn Fn(&T) -> f64 + 'a>,
}

impl<'a, T> Series<'a, T> {
    /// A series named `name`.
    pub fn new(name: impl Into<String>, color: RGBColor, value: impl Fn(&T) -> f64 + 'a) -> Self {
        Self {
            name: name.into(),
            color,
            value: Box::new(value),
        }
    }
}

/// What a panel shows.
pub struct Panel<'a, T> {
    /// Title above the chart.
    pub caption: String,
    /// The y axis' label.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series<'a, T>>,
    /// A fixed y range (default: from the data, from 0 or below, at least up to 1).
    pub y_range: Option<(f64, f64)>,
}

/// Draws `p` over `samples` (time of a sample by `time_s`) into `area`; `text`: captions,
/// axes and legend (false when no font could be registered).
pub fn draw_panel<DB: DrawingBackend, T>(
    area: &DrawingArea<DB, Shift>,
    samples: &[T],
    time_s: fn(&T) -> f64,
    p: &Panel<'_, T>,
    text: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let t_min = samples.first().map_or(0.0, time_s).min(0.0);
    let t_max = samples.last().map_or(1.0, time_s).max(t_min + 1e-3);
    let values = || {
        samples
            .iter()
            .flat_map(|s| p.series.iter().map(move |se| (se.value)(s)))
            .filter(|v| v.is_finite())
    };
    let (y_min, y_max) = p.y_range.unwrap_or_else(|| {
        (
            values().fold(0.0f64, f64::min),
            values().fold(1.0f64, f64::max) * 1.05,
        )
    });
    let mut b = ChartBuilder::on(area);
    b.margin(10);
    if text {
        b.caption(&p.caption, ("sans-serif", 18))
            .x_label_area_size(35)
            .y_label_area_size(50);
    }
    let mut chart = b
        .build_cartesian_2d(t_min..t_max, y_min..y_max)
        .map_err(|e| anyhow!("{e:?}"))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("time (s)")
            .y_desc(&p.y_label)
            .label_style(("sans-serif", 13));
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw().map_err(|e| anyhow!("{e:?}"))?;
    for se in &p.series {
        // Split into runs where the value exists.
        let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for s in samples {
            let v = (se.value)(s);
            if v.is_finite() {
                runs.last_mut().expect("non-empty").push((time_s(s), v));
            } else if !runs.last().expect("non-empty").is_empty() {
                runs.push(Vec::new());
            }
        }
        let color = se.color;
        let mut first = true;
        for run in runs.into_iter().filter(|r| !r.is_empty()) {
            let drawn = chart
                .draw_series(LineSeries::new(run, color.stroke_width(2)))
                .map_err(|e| anyhow!("{e:?}"))?;
            if first && text {
                drawn.label(se.name.as_str()).legend(move |(x, y)| {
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

fn draw_all<DB: DrawingBackend, T>(
    root: DrawingArea<DB, Shift>,
    samples: &[T],
    time_s: fn(&T) -> f64,
    panels: &[Panel<'_, T>],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let text = register_font();
    root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
    for (area, p) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
        draw_panel(area, samples, time_s, p, text)?;
    }
    root.present().map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}

/// Writes `panels` stacked vertically to `path` (`.svg` → SVG, anything else → PNG) at
/// `size` pixels.
pub fn write_figure<T>(
    path: &Path,
    size: (u32, u32),
    samples: &[T],
    time_s: fn(&T) -> f64,
    panels: &[Panel<'_, T>],
) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"))
    {
        draw_all(
            SVGBackend::new(path, size).into_drawing_area(),
            samples,
            time_s,
            panels,
        )
    } else {
        draw_all(
            BitMapBackend::new(path, size).into_drawing_area(),
            samples,
            time_s,
            panels,
        )
    }
}
