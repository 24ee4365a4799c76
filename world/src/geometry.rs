//! Exact segment / rectangle tests, shared by the shadow zones and the obstacle collisions.
//!
//! Both ask whether a straight segment passes through the *interior* of an axis-aligned
//! rectangle: grazing a corner or running along an edge does not count (a radio path that only
//! touches a building's corner is not blocked; a UAV flying along the edge of an obstacle cell
//! does not hit it), and a segment with an end strictly inside does. The test is the
//! separating-axis theorem, with comparisons and one cross product per corner: no division, no
//! sampling along the segment.

use task::grid::{Cell, GridSpec};

/// An axis-aligned rectangle in local NED metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RectNe {
    /// Southern edge, m.
    pub north_min: f64,
    /// Northern edge, m.
    pub north_max: f64,
    /// Western edge, m.
    pub east_min: f64,
    /// Eastern edge, m.
    pub east_max: f64,
}

impl RectNe {
    /// The rectangle covering `rows x cols` cells from `origin` (its south-west cell).
    pub fn from_cells(spec: &GridSpec, origin: Cell, rows: u32, cols: u32) -> Self {
        let [n, e] = spec.cell_origin(origin);
        let c = spec.cell_m();
        Self {
            north_min: n,
            north_max: n + f64::from(rows) * c,
            east_min: e,
            east_max: e + f64::from(cols) * c,
        }
    }

    /// Whether the point lies strictly inside.
    pub fn contains_interior(&self, p: [f64; 2]) -> bool {
        p[0] > self.north_min
            && p[0] < self.north_max
            && p[1] > self.east_min
            && p[1] < self.east_max
    }

    /// Whether the closed segment `a`-`b` meets the open interior.
    pub fn crossed_by(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        segment_crosses_interior(a, b, self)
    }
}

/// Whether the closed segment `a`-`b` meets the open interior of `rect`. Non-finite input is
/// never a crossing.
pub fn segment_crosses_interior(a: [f64; 2], b: [f64; 2], rect: &RectNe) -> bool {
    if !(a.iter().chain(&b).all(|x| x.is_finite())) {
        return false;
    }
    if a == b {
        return rect.contains_interior(a);
    }
    // Axis n and axis e: separated when the segment's extent ends at or before an edge.
    let (n_lo, n_hi) = (a[0].min(b[0]), a[0].max(b[0]));
    let (e_lo, e_hi) = (a[1].min(b[1]), a[1].max(b[1]));
    if n_hi <= rect.north_min
        || n_lo >= rect.north_max
        || e_hi <= rect.east_min
        || e_lo >= rect.east_max
    {
        return false;
    }
    // The segment's normal: separated when every corner lies on one closed side of its line.
    let d = [b[0] - a[0], b[1] - a[1]];
    let side = |n: f64, e: f64| d[0] * (e - a[1]) - d[1] * (n - a[0]);
    let s = [
        side(rect.north_min, rect.east_min),
        side(rect.north_min, rect.east_max),
        side(rect.north_max, rect.east_min),
        side(rect.north_max, rect.east_max),
    ];
    let all_ge = s.iter().all(|&v| v >= 0.0);
    let all_le = s.iter().all(|&v| v <= 0.0);
    !(all_ge || all_le)
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: RectNe = RectNe {
        north_min: 10.0,
        north_max: 20.0,
        east_min: 30.0,
        east_max: 40.0,
    };

    #[test]
    fn crossing_and_missing() {
        // Straight through.
        assert!(segment_crosses_interior([0.0, 35.0], [30.0, 35.0], &R));
        // Diagonal through.
        assert!(segment_crosses_interior([5.0, 25.0], [25.0, 45.0], &R));
        // Beside it.
        assert!(!segment_crosses_interior([0.0, 41.0], [30.0, 41.0], &R));
        // Stops short of it.
        assert!(!segment_crosses_interior([0.0, 35.0], [9.9, 35.0], &R));
        // Its line would cross, the segment does not reach.
        assert!(!segment_crosses_interior([0.0, 0.0], [5.0, 15.0], &R));
    }

    #[test]
    fn touching_is_not_crossing() {
        // Through the south-west corner only (the line n + e = 40).
        assert!(!segment_crosses_interior([0.0, 40.0], [20.0, 20.0], &R));
        // Along the eastern edge.
        assert!(!segment_crosses_interior([0.0, 40.0], [30.0, 40.0], &R));
        // Ending on the southern edge.
        assert!(!segment_crosses_interior([0.0, 35.0], [10.0, 35.0], &R));
        // A hair inside the corner is a crossing.
        assert!(segment_crosses_interior([0.0, 40.1], [20.0, 20.1], &R));
    }

    #[test]
    fn ends_inside() {
        assert!(segment_crosses_interior([15.0, 35.0], [100.0, 100.0], &R));
        assert!(
            segment_crosses_interior([15.0, 35.0], [15.0, 35.0], &R),
            "a point inside"
        );
        assert!(
            !segment_crosses_interior([10.0, 35.0], [10.0, 35.0], &R),
            "a point on the edge"
        );
        assert!(!segment_crosses_interior(
            [f64::NAN, 35.0],
            [15.0, 35.0],
            &R
        ));
    }

    #[test]
    fn rectangles_from_cells() {
        let spec = GridSpec::DEFAULT;
        let r = RectNe::from_cells(&spec, Cell::new(2, 3), 2, 4);
        assert_eq!(
            r,
            RectNe {
                north_min: 10.0,
                north_max: 20.0,
                east_min: 15.0,
                east_max: 35.0
            }
        );
    }
}
