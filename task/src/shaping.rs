//! Potential-based reward shaping toward the unexplored area (Ng, Harada and Russell 1999), a
//! training signal only: it leaves the optimal policy of the paper's reward unchanged.
//!
//! The potential of UAV `i` is `phi_i = -d_i`, with `d_i` the Chebyshev distance in cells from
//! the UAV's cell to the nearest area cell that is neither explored in a map (the UAV's own or
//! the team's, the caller's choice: `[net] shaping_map`) nor blocked
//! (capped at [`MAX_DISTANCE_CELLS`]; 0 when there is no such cell left: nothing to pull
//! toward). The shaped reward of a step is `r + w (gamma phi(s') - phi(s))`, `w` the weight in
//! reward units per cell (`[net] shaping_unexplored`, 0 = off). Moving one cell toward
//! the nearest unexplored cell earns about `+w`, moving away about `-w`, so the signal is dense
//! where the paper's +1 per new cell is silent: far from any unexplored cell.
//!
//! Blocked cells are excluded so the pull never leads into an obstacle; the lab knows the map,
//! and the potential only has to be a function of the state, not of what the UAV observes.

use crate::explored::ExploredMap;
use crate::grid::{Cell, GridMap};

/// Largest distance the search looks at, cells; farther counts as this.
pub const MAX_DISTANCE_CELLS: i32 = 64;

/// Chebyshev distance from `from` to the nearest in-area cell unexplored in `own` and not
/// blocked in `map`; `None` when every such cell within [`MAX_DISTANCE_CELLS`] is explored.
pub fn nearest_unexplored(own: &ExploredMap, map: &GridMap, from: Cell) -> Option<i32> {
    let spec = map.spec();
    let (rows, cols) = (i32::from(spec.rows()), i32::from(spec.cols()));
    let open = |r: i32, c: i32| {
        r >= 0 && c >= 0 && r < rows && c < cols && {
            let cell = Cell::new(r, c);
            !own.is_explored(cell) && !map.is_blocked(cell)
        }
    };
    if open(from.row, from.col) {
        return Some(0);
    }
    // A cell outside the area still finds the area: its rings reach in.
    for d in 1..=MAX_DISTANCE_CELLS {
        let (r0, r1, c0, c1) = (from.row - d, from.row + d, from.col - d, from.col + d);
        if r1 < 0 && c1 < 0 || r0 >= rows && c0 >= cols {
            break;
        }
        for c in c0..=c1 {
            if open(r0, c) || open(r1, c) {
                return Some(d);
            }
        }
        for r in r0 + 1..r1 {
            if open(r, c0) || open(r, c1) {
                return Some(d);
            }
        }
    }
    None
}

/// The potential `phi = -d` of a UAV at `from` ([`nearest_unexplored`]; 0 when nothing is left).
pub fn potential(own: &ExploredMap, map: &GridMap, from: Cell) -> f32 {
    nearest_unexplored(own, map, from).map_or(0.0, |d| -(d as f32))
}

/// The shaping term `w (gamma phi' - phi)` of one step.
pub fn shaping_term(weight: f32, gamma: f32, phi_before: f32, phi_after: f32) -> f32 {
    weight * (gamma * phi_after - phi_before)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{CellKind, GridSpec};

    fn setup() -> (ExploredMap, GridMap) {
        let spec = GridSpec::new(10, 10, 5.0).unwrap();
        (ExploredMap::new(&spec), GridMap::new(spec))
    }

    #[test]
    fn the_distance_is_to_the_nearest_open_cell_and_skips_obstacles() {
        let (mut own, mut map) = setup();
        assert_eq!(nearest_unexplored(&own, &map, Cell::new(5, 5)), Some(0));
        // explore a 5x5 square around (5, 5): the nearest open cell is 3 away
        for r in 3..=7 {
            for c in 3..=7 {
                own.mark(Cell::new(r, c));
            }
        }
        assert_eq!(nearest_unexplored(&own, &map, Cell::new(5, 5)), Some(3));
        // block the whole ring at distance 3 except one cell: still 3, via that cell
        for r in 2..=8 {
            for c in 2..=8 {
                if (r == 2 || r == 8 || c == 2 || c == 8) && (r, c) != (8, 8) {
                    map.set(Cell::new(r, c), CellKind::Obstacle);
                }
            }
        }
        assert_eq!(nearest_unexplored(&own, &map, Cell::new(5, 5)), Some(3));
        map.set(Cell::new(8, 8), CellKind::Obstacle);
        assert_eq!(nearest_unexplored(&own, &map, Cell::new(5, 5)), Some(4));
        assert_eq!(potential(&own, &map, Cell::new(5, 5)), -4.0);
    }

    #[test]
    fn nothing_left_gives_no_pull_and_outside_cells_find_the_area() {
        let (mut own, map) = setup();
        assert_eq!(nearest_unexplored(&own, &map, Cell::new(-3, 5)), Some(3));
        for r in 0..10 {
            for c in 0..10 {
                own.mark(Cell::new(r, c));
            }
        }
        assert_eq!(nearest_unexplored(&own, &map, Cell::new(5, 5)), None);
        assert_eq!(potential(&own, &map, Cell::new(5, 5)), 0.0);
    }

    #[test]
    fn a_step_toward_the_unexplored_area_is_paid_and_a_step_away_costs() {
        assert_eq!(shaping_term(1.0, 1.0, -3.0, -2.0), 1.0);
        assert_eq!(shaping_term(1.0, 1.0, -2.0, -3.0), -1.0);
        assert!((shaping_term(0.5, 0.95, -2.0, -2.0) - 0.05).abs() < 1e-6);
    }
}
