//! A picture of one episode: the area with obstacles and buildings, the shadow zones the
//! buildings cast from the Coordination Point, the CP, every UAV's trajectory, and the victims
//! found and missed. East is right, north is up, axes in metres.
//!
//! The figure is described by [`EpisodeFigure`], plain data, so the drawing does not depend on
//! how the episode was produced (lab kinematic world, or positions logged from sitl).

use std::path::Path;

use plotters::prelude::*;

use crate::plot::{PlotError, color, register_font};

/// What a cell holds, for drawing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellFill {
    /// Nothing.
    Free,
    /// A static obstacle (trees, rubble).
    Obstacle,
    /// A building (casts shadow zones).
    Building,
}

/// Everything drawn in an episode figure.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeFigure {
    /// Title.
    pub title: String,
    /// Cells per side north and east.
    pub rows: usize,
    /// Cells per side east.
    pub cols: usize,
    /// Cell size, m.
    pub cell_m: f64,
    /// `rows * cols` cells, row-major, row 0 at the south edge (north index 0).
    pub cells: Vec<CellFill>,
    /// `rows * cols` flags: the cell is in a shadow zone (no link to the CP).
    pub shadow: Vec<bool>,
    /// The CP, (north, east) m.
    pub cp_ne_m: [f64; 2],
    /// Per UAV, its positions (north, east) m over the episode.
    pub trajectories: Vec<Vec<[f64; 2]>>,
    /// Victims: position (north, east) m and whether the team found it.
    pub victims: Vec<([f64; 2], bool)>,
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Draws `figure` to `path` as a PNG (900 x 900 plus the legend band).
pub fn draw(path: &Path, figure: &EpisodeFigure) -> Result<(), PlotError> {
    register_font();
    let (h, w) = (
        figure.rows as f64 * figure.cell_m,
        figure.cols as f64 * figure.cell_m,
    );
    let margin = figure.cell_m * 3.0;
    let xs = figure
        .trajectories
        .iter()
        .flatten()
        .map(|p| p[1])
        .chain([figure.cp_ne_m[1], 0.0, w]);
    let ys = figure
        .trajectories
        .iter()
        .flatten()
        .map(|p| p[0])
        .chain([figure.cp_ne_m[0], 0.0, h]);
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    let (x0, x1, y0, y1) = (x0 - margin, x1 + margin, y0 - margin, y1 + margin);

    let root = BitMapBackend::new(path, (960, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let (plot_area, legend_area) = root.split_vertically(920);
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(&figure.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("east (m)")
        .y_desc("north (m)")
        .disable_mesh()
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err(path, e))?;

    let cell = |r: usize, c: usize| {
        let (n, e) = (r as f64 * figure.cell_m, c as f64 * figure.cell_m);
        [(e, n), (e + figure.cell_m, n + figure.cell_m)]
    };
    // area outline, shadow zones, obstacles, buildings (in that order, so buildings stay on top)
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (w, h)],
            RGBColor(245, 245, 240).filled(),
        )))
        .map_err(|e| err(path, e))?;
    let shadow = RGBColor(150, 170, 220).mix(0.45);
    let mut rects = Vec::new();
    for r in 0..figure.rows {
        for c in 0..figure.cols {
            let i = r * figure.cols + c;
            if figure.shadow.get(i).copied().unwrap_or(false) {
                rects.push(Rectangle::new(cell(r, c), shadow.filled()));
            }
            match figure.cells.get(i) {
                Some(CellFill::Obstacle) => {
                    rects.push(Rectangle::new(cell(r, c), RGBColor(110, 140, 90).filled()))
                }
                Some(CellFill::Building) => {
                    rects.push(Rectangle::new(cell(r, c), RGBColor(70, 70, 80).filled()))
                }
                _ => {}
            }
        }
    }
    chart.draw_series(rects).map_err(|e| err(path, e))?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (w, h)],
            BLACK.stroke_width(1),
        )))
        .map_err(|e| err(path, e))?;

    for (i, trajectory) in figure.trajectories.iter().enumerate() {
        let c = color(i);
        let points: Vec<(f64, f64)> = trajectory.iter().map(|p| (p[1], p[0])).collect();
        // one path per segment: plotters' thick LineSeries draws stray joins (plotters#549)
        chart
            .draw_series(
                points
                    .windows(2)
                    .map(|w| PathElement::new(vec![w[0], w[1]], c.stroke_width(2))),
            )
            .map_err(|e| err(path, e))?;
        if let (Some(first), Some(last)) = (points.first(), points.last()) {
            chart
                .draw_series([
                    Circle::new(*first, 4, c.filled()),
                    Circle::new(*last, 6, c.stroke_width(2)),
                ])
                .map_err(|e| err(path, e))?;
        }
    }
    for (p, found) in &figure.victims {
        let style = if *found {
            RGBColor(20, 160, 60)
        } else {
            RGBColor(220, 30, 30)
        };
        chart
            .draw_series(std::iter::once(Cross::new(
                (p[1], p[0]),
                7,
                style.stroke_width(3),
            )))
            .map_err(|e| err(path, e))?;
    }
    let cp = (figure.cp_ne_m[1], figure.cp_ne_m[0]);
    chart
        .draw_series(std::iter::once(TriangleMarker::new(cp, 12, BLACK.filled())))
        .map_err(|e| err(path, e))?;

    let found = figure.victims.iter().filter(|v| v.1).count();
    let legend = format!(
        "triangle: CP   grey: buildings   green: obstacles   blue shade: shadow zones   dot/ring: UAV start/end   \
         crosses: victims found {found} (green) / missed {} (red)",
        figure.victims.len() - found
    );
    legend_area
        .draw_text(
            &legend,
            &("sans-serif", 14).into_text_style(&legend_area),
            (14, 40),
        )
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_hand_built_episode() {
        let (rows, cols) = (20, 20);
        let mut cells = vec![CellFill::Free; rows * cols];
        cells[5 * cols + 5] = CellFill::Building;
        cells[12 * cols + 3] = CellFill::Obstacle;
        let mut shadow = vec![false; rows * cols];
        shadow[5 * cols + 6] = true;
        let figure = EpisodeFigure {
            title: "hand-built".into(),
            rows,
            cols,
            cell_m: 5.0,
            cells,
            shadow,
            cp_ne_m: [50.0, -10.0],
            trajectories: vec![
                vec![[50.0, 0.0], [60.0, 20.0], [80.0, 40.0]],
                vec![[45.0, 0.0], [30.0, 30.0]],
            ],
            victims: vec![([20.0, 20.0], true), ([90.0, 90.0], false)],
        };
        let path = std::env::temp_dir().join(format!("hmaac-render-{}.png", std::process::id()));
        draw(&path, &figure).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_file(&path).unwrap();
    }
}
