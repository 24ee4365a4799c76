//! PNG figures: line charts with optional spread bands, drawn with plotters' bitmap backend and
//! the DejaVu Sans font vendored in `lab/assets/` (so figures look the same on every machine,
//! with or without system fonts).

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

/// The vendored font (Bitstream Vera licence, `lab/assets/DejaVuSans.LICENSE`).
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

static REGISTER_FONT: Once = Once::new();

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// plotters failed (usually the output file).
    #[error("drawing {path}: {message}")]
    Draw {
        /// The PNG.
        path: String,
        /// plotters' message.
        message: String,
    },
    /// Nothing to draw.
    #[error("drawing {path}: no finite points")]
    Empty {
        /// The PNG.
        path: String,
    },
}

/// Registers the vendored font as plotters' "sans-serif" once per process.
pub fn register_font() {
    REGISTER_FONT.call_once(|| {
        // the embedded font is valid: failure here would be a build defect, and text would be missing
        if plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            tracing::error!("the embedded font did not load; figures will have no text");
        }
    });
}

/// One line of a chart, with an optional band (low, high) at the same x values.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// `(x, y)` points, in x order.
    pub points: Vec<(f64, f64)>,
    /// `(x, low, high)` of a spread band (e.g. mean +- one standard deviation over seeds).
    pub band: Option<Vec<(f64, f64, f64)>>,
}

/// Axes and title of a chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart<'a> {
    /// Title above the plot.
    pub title: &'a str,
    /// x-axis label.
    pub x_label: &'a str,
    /// y-axis label.
    pub y_label: &'a str,
}

/// A distinct colour per series index.
pub fn color(index: usize) -> RGBColor {
    const PALETTE: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    PALETTE[index % PALETTE.len()]
}

fn draw_err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Writes a line chart of `series` to `path` (PNG, 1000 x 640).
pub fn line_chart(path: &Path, chart: &Chart<'_>, series: &[Series]) -> Result<(), PlotError> {
    register_font();
    let finite = |v: f64| v.is_finite();
    let mut xs = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .filter(|v| finite(*v));
    let first = xs.next().ok_or_else(|| PlotError::Empty {
        path: path.display().to_string(),
    })?;
    let (mut x0, mut x1) = (first, first);
    for x in xs {
        x0 = x0.min(x);
        x1 = x1.max(x);
    }
    let ys = series.iter().flat_map(|s| {
        s.points
            .iter()
            .map(|p| p.1)
            .chain(s.band.iter().flatten().flat_map(|b| [b.1, b.2]))
    });
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for y in ys.filter(|v| finite(*v)) {
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !(y0.is_finite() && y1.is_finite()) {
        return Err(PlotError::Empty {
            path: path.display().to_string(),
        });
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-9);
    let (y0, y1) = (y0 - pad, y1 + pad);

    let root = BitMapBackend::new(path, (1000, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let mut ctx = ChartBuilder::on(&root)
        .caption(chart.title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| draw_err(path, e))?;
    ctx.configure_mesh()
        .x_desc(chart.x_label)
        .y_desc(chart.y_label)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    for (i, s) in series.iter().enumerate() {
        let c = color(i);
        if let Some(band) = &s.band {
            let upper = band.iter().map(|b| (b.0, b.2));
            let lower = band.iter().rev().map(|b| (b.0, b.1));
            let polygon: Vec<(f64, f64)> = upper
                .chain(lower)
                .filter(|p| finite(p.0) && finite(p.1))
                .collect();
            ctx.draw_series(std::iter::once(Polygon::new(polygon, c.mix(0.18))))
                .map_err(|e| draw_err(path, e))?;
        }
        let points: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|p| finite(p.0) && finite(p.1))
            .collect();
        ctx.draw_series(LineSeries::new(points, c.stroke_width(2)))
            .map_err(|e| draw_err(path, e))?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    ctx.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    root.present().map_err(|e| draw_err(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_with_bands_and_rejects_empty_input() {
        let dir = std::env::temp_dir().join(format!("hmaac-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("chart.png");
        let series = vec![
            Series {
                name: "HMAAC".into(),
                points: (0..50)
                    .map(|i| (f64::from(i), f64::from(i).sqrt()))
                    .collect(),
                band: Some(
                    (0..50)
                        .map(|i| {
                            (
                                f64::from(i),
                                f64::from(i).sqrt() - 0.5,
                                f64::from(i).sqrt() + 0.5,
                            )
                        })
                        .collect(),
                ),
            },
            Series {
                name: "MAAC".into(),
                points: vec![(0.0, 1.0), (49.0, f64::NAN), (25.0, 2.0)],
                band: None,
            },
        ];
        let chart = Chart {
            title: "test",
            x_label: "episode",
            y_label: "reward",
        };
        line_chart(&path, &chart, &series).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 5_000);
        assert!(matches!(
            line_chart(&path, &chart, &[]),
            Err(PlotError::Empty { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
