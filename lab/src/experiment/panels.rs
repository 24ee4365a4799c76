//! Multi-panel PNG figures, the paper's layout of Figs. 4-8 ("(a) p = 0, (b) p = 0.3, ..."): one
//! row of line charts with spread bands, each with its axes and legend, under a common title.
//! Same font and colours as [`crate::plot`].

use std::path::Path;

use plotters::prelude::*;

use crate::plot::{PlotError, Series, color, register_font};

/// One chart of a figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Title above the chart ("(a) p = 0").
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The lines, in legend order.
    pub series: Vec<Series>,
    /// Palette index of each series (so a method keeps its colour across figures); a series
    /// past the end takes its position.
    pub colors: Vec<usize>,
    /// Start the y axis at 0 (counts), not at the smallest value.
    pub y_from_zero: bool,
}

fn draw_err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The x and y ranges of a panel's finite points and bands (y padded by 5 %).
fn ranges(series: &[Series]) -> Option<((f64, f64), (f64, f64))> {
    let xs = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .filter(|v| v.is_finite());
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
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
    for y in ys.filter(|v| v.is_finite()) {
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !(x0.is_finite() && y0.is_finite()) {
        return None;
    }
    if x1 <= x0 {
        (x0, x1) = (x0 - 0.5, x0 + 0.5);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6 * y0.abs().max(1.0));
    Some(((x0, x1), (y0 - pad, y1 + pad)))
}

/// A tick label: as many decimals as an axis spanning `span` needs (none when `whole`, an axis
/// of counts such as team sizes).
pub fn tick(value: f64, span: f64, whole: bool) -> String {
    let decimals = if whole || span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    };
    format!("{value:.decimals$}")
}

/// Writes `panels` side by side (480 px wide each, 520 px high) to `path`.
pub fn draw(path: &Path, title: &str, panels: &[Panel]) -> Result<(), PlotError> {
    register_font();
    if panels.is_empty() || panels.iter().all(|p| ranges(&p.series).is_none()) {
        return Err(PlotError::Empty {
            path: path.display().to_string(),
        });
    }
    let width = 480 * panels.len() as u32;
    let root = BitMapBackend::new(path, (width, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| draw_err(path, e))?;
    let areas = root.split_evenly((1, panels.len()));
    for (panel, area) in panels.iter().zip(&areas) {
        let Some(((x0, x1), (mut y0, y1))) = ranges(&panel.series) else {
            area.titled(&format!("{} (no data)", panel.title), ("sans-serif", 16))
                .map_err(|e| draw_err(path, e))?;
            continue;
        };
        if panel.y_from_zero {
            y0 = y0.min(0.0);
        }
        let mut ctx = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 17))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| draw_err(path, e))?;
        let whole_x = panel
            .series
            .iter()
            .flat_map(|s| &s.points)
            .all(|p| !p.0.is_finite() || p.0.fract() == 0.0);
        let x_fmt = move |v: &f64| tick(*v, x1 - x0, whole_x);
        let y_fmt = move |v: &f64| tick(*v, y1 - y0, false);
        ctx.configure_mesh()
            .x_labels(if whole_x && x1 - x0 <= 12.0 {
                (x1 - x0) as usize + 1
            } else {
                10
            })
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .light_line_style(BLACK.mix(0.04))
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| draw_err(path, e))?;
        for (i, s) in panel.series.iter().enumerate() {
            let c = color(panel.colors.get(i).copied().unwrap_or(i));
            if let Some(band) = &s.band {
                let polygon: Vec<(f64, f64)> = band
                    .iter()
                    .map(|b| (b.0, b.2))
                    .chain(band.iter().rev().map(|b| (b.0, b.1)))
                    .filter(|p| p.0.is_finite() && p.1.is_finite())
                    .collect();
                ctx.draw_series(std::iter::once(Polygon::new(polygon, c.mix(0.15))))
                    .map_err(|e| draw_err(path, e))?;
            }
            let points: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .collect();
            let marks = points.len() <= 20;
            ctx.draw_series(LineSeries::new(points.clone(), c.stroke_width(2)))
                .map_err(|e| draw_err(path, e))?
                .label(s.name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            if marks {
                ctx.draw_series(points.iter().map(|&p| Circle::new(p, 3, c.filled())))
                    .map_err(|e| draw_err(path, e))?;
            }
        }
        ctx.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(|e| draw_err(path, e))?;
    }
    root.present().map_err(|e| draw_err(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_two_panels_and_refuses_nothing() {
        let dir = std::env::temp_dir().join(format!("hmaac-panels-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("fig.png");
        let series = |k: f64| Series {
            name: format!("m{k}"),
            points: vec![(2.0, k), (3.0, k + 1.0)],
            band: Some(vec![(2.0, k - 0.5, k + 0.5), (3.0, k + 0.5, k + 1.5)]),
        };
        let panel = |t: &str| Panel {
            title: t.into(),
            x_label: "agents".into(),
            y_label: "cells".into(),
            series: vec![series(1.0), series(2.0)],
            colors: vec![3],
            y_from_zero: true,
        };
        draw(&path, "test", &[panel("(a)"), panel("(b)")]).unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[1..4], b"PNG");
        assert!(draw(&path, "x", &[]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tick_labels_carry_the_decimals_their_axis_needs() {
        assert_eq!(tick(6.0, 6.0, true), "6");
        assert_eq!(tick(250.0, 300.0, false), "250");
        assert_eq!(tick(2.5, 4.0, false), "2.5");
        assert_eq!(tick(0.25, 0.6, false), "0.25");
    }
}
