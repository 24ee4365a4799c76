//! Collision rules, counted and never avoided (the paper disables collision avoidance to count
//! them). Both rules look only at poses, so the kinematic model and the quadrotor physics share
//! them exactly:
//!
//! - **UAV-obstacle:** the straight segment from the vehicle's position at the previous
//!   evaluation to its position now passes through the interior of an obstacle or building
//!   cell, or either end lies outside the search area: the area's edge is a wall
//!   ([`enters_blocked`]). That is what the observation says (cells outside the area read as
//!   obstacles), so a learner is never told "obstacle" about a place it may fly into freely. Sweeping the segment catches a diagonal move that clips an
//!   obstacle's corner between two free cells; grazing an edge or corner does not count. At
//!   most one obstacle collision per vehicle per step, however many cells the segment crosses.
//! - **UAV-UAV:** two vehicles whose horizontal distance now is at most the collision radius
//!   ([`for_each_contact`]). Each such pair is one inter-agent collision; each of the two
//!   vehicles is charged one collision for it. O(N^2), fine for N <= 200.
//!
//! What happens to a vehicle that collided is the motion model's business (see
//! `World::step`); these functions only decide.

use task::grid::{Cell, GridMap};

use super::geometry::{RectNe, segment_crosses_interior};
use super::motion::VehicleState;

/// Whether the segment `from`-`to` passes through the interior of a blocked cell of `map`.
/// Non-finite input never collides.
pub fn enters_blocked(map: &GridMap, from: [f64; 2], to: [f64; 2]) -> bool {
    if !from.iter().chain(&to).all(|x| x.is_finite()) {
        return false;
    }
    let spec = map.spec();
    enters_blocked_between(
        map,
        from,
        to,
        spec.cell_unbounded(from),
        spec.cell_unbounded(to),
    )
}

/// [`enters_blocked`] for a caller that already knows the cells of both ends
/// (`GridSpec::cell_unbounded` of each; finite input).
pub fn enters_blocked_between(
    map: &GridMap,
    from: [f64; 2],
    to: [f64; 2],
    from_cell: Cell,
    to_cell: Cell,
) -> bool {
    let spec = map.spec();
    if !spec.contains_cell(from_cell) || !spec.contains_cell(to_cell) {
        // The area's edge is a wall (the area is convex, so a segment with both ends inside
        // stays inside).
        return true;
    }
    if from_cell == to_cell {
        // A segment inside one cell's closed square can only meet that cell's interior.
        return map.is_blocked(from_cell)
            && segment_crosses_interior(from, to, &RectNe::from_cells(spec, from_cell, 1, 1));
    }
    let last_row = i32::from(spec.rows()) - 1;
    let last_col = i32::from(spec.cols()) - 1;
    // Cells of the segment's bounding box (both ends are inside the area).
    let (r0, r1) = (
        from_cell.row.min(to_cell.row).max(0),
        from_cell.row.max(to_cell.row).min(last_row),
    );
    let (c0, c1) = (
        from_cell.col.min(to_cell.col).max(0),
        from_cell.col.max(to_cell.col).min(last_col),
    );
    if r0 > r1 || c0 > c1 {
        return false;
    }
    let width = (c1 - c0 + 1) as u32;
    for row in r0..=r1 {
        // Blocked cells of this row inside the box, a word at a time (the box is usually 1-2
        // cells wide, never near 32 for a decision step; wider boxes are read in 32-cell pieces).
        let mut col0 = c0;
        while col0 <= c1 {
            let w = width.min(32).min((c1 - col0 + 1) as u32);
            let mut blocked = map.blocked().window(row, col0, w);
            while blocked != 0 {
                let col = col0 + blocked.trailing_zeros() as i32;
                blocked &= blocked - 1;
                let rect = RectNe::from_cells(spec, Cell::new(row, col), 1, 1);
                if segment_crosses_interior(from, to, &rect) {
                    return true;
                }
            }
            col0 += w as i32;
        }
    }
    false
}

/// Calls `contact(i, j)` (with `i < j`) for every pair within `radius_m` of each other;
/// returns the number of pairs.
pub fn for_each_contact(
    vehicles: &[VehicleState],
    radius_m: f64,
    mut contact: impl FnMut(usize, usize),
) -> u32 {
    let r2 = radius_m * radius_m;
    let mut pairs = 0;
    for (i, a) in vehicles.iter().enumerate() {
        for (j, b) in vehicles.iter().enumerate().skip(i + 1) {
            let dn = a.position_ne_m[0] - b.position_ne_m[0];
            let de = a.position_ne_m[1] - b.position_ne_m[1];
            if dn * dn + de * de <= r2 {
                contact(i, j);
                pairs += 1;
            }
        }
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;
    use task::grid::{CellKind, GridSpec};

    fn map_with_obstacle() -> GridMap {
        // Obstacle cell (2, 2): north 10..15, east 10..15.
        let mut map = GridMap::new(GridSpec::DEFAULT);
        map.set(Cell::new(2, 2), CellKind::Obstacle);
        map.set(Cell::new(6, 6), CellKind::Building);
        map
    }

    #[test]
    fn entering_an_obstacle_cell_collides() {
        let map = map_with_obstacle();
        assert!(
            enters_blocked(&map, [7.5, 12.5], [12.5, 12.5]),
            "from the south"
        );
        assert!(
            enters_blocked(&map, [32.5, 32.5], [31.0, 31.0]),
            "into a building"
        );
        assert!(
            enters_blocked(&map, [12.5, 12.5], [12.5, 12.5]),
            "hovering inside"
        );
        assert!(
            !enters_blocked(&map, [7.5, 7.5], [7.5, 12.5]),
            "south of it"
        );
    }

    #[test]
    fn clipping_a_corner_collides_grazing_does_not() {
        let map = map_with_obstacle();
        // (1,1) -> (2,3)-ish: the diagonal cuts through the obstacle's south-west part.
        assert!(enters_blocked(&map, [7.5, 7.5], [12.5, 17.5]));
        // Exactly through the obstacle's south-west corner (10, 10) from (7.5, 12.5) to
        // (12.5, 7.5): touches only that corner.
        assert!(!enters_blocked(&map, [7.5, 12.5], [12.5, 7.5]));
        // Along its southern edge.
        assert!(!enters_blocked(&map, [10.0, 5.0], [10.0, 20.0]));
        // The area's edge is a wall: leaving it, or being outside, collides.
        assert!(
            enters_blocked(&map, [2.5, 2.5], [-0.5, 2.5]),
            "across the south edge"
        );
        assert!(
            enters_blocked(&map, [97.5, 50.0], [100.5, 50.0]),
            "across the north edge"
        );
        assert!(
            enters_blocked(&map, [-10.0, -10.0], [-20.0, 300.0]),
            "outside"
        );
        assert!(
            !enters_blocked(&map, [0.5, 0.5], [0.5, 99.5]),
            "inside, along the south edge"
        );
        assert!(!enters_blocked(&map, [f64::NAN, 12.5], [12.5, 12.5]));
    }

    #[test]
    fn pairs_within_the_radius_are_contacts() {
        let at = |n: f64, e: f64| VehicleState::at_rest([n, e], 0.0);
        let vehicles = [at(0.0, 0.0), at(0.0, 1.5), at(0.0, 3.5), at(50.0, 50.0)];
        let mut seen = Vec::new();
        let pairs = for_each_contact(&vehicles, 2.0, |i, j| seen.push((i, j)));
        assert_eq!(pairs, 2);
        assert_eq!(seen, vec![(0, 1), (1, 2)]);
        // Exactly at the radius counts.
        assert_eq!(
            for_each_contact(&[at(0.0, 0.0), at(0.0, 2.0)], 2.0, |_, _| {}),
            1
        );
        assert_eq!(
            for_each_contact(&[at(0.0, 0.0), at(0.0, 2.001)], 2.0, |_, _| {}),
            0
        );
    }
}
