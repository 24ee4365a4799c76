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
//!   ([`ContactGrid::for_each_contact`]). Each such pair is one inter-agent collision; each of
//!   the two vehicles is charged one collision for it. The pairs are found through a spatial
//!   hash on cells at least the collision radius wide (only the 3 x 3 neighbouring cells are
//!   compared), so the cost grows with N, not N^2, at any density the area allows; small teams take the
//!   all-pairs loop ([`for_each_contact`]), which is faster below [`GRID_FROM`] vehicles and
//!   finds the same pairs.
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
    if box_is_free(map, (r0, r1), c0, width) {
        return false;
    }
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

/// Per area cell, which cells of its 3 x 3 neighbourhood are blocked (off the area counts as
/// blocked, a wall), made once per map. A segment between two cells at most one row and one
/// column apart stays in their bounding box, so when none of the box's cells is blocked it meets
/// no blocked interior and no edge: [`Self::enters_blocked_between`]'s fast path, which decides
/// most kinematic steps with one lookup. The buffer is kept between maps (no allocation per
/// layout).
#[derive(Debug, Clone, Default)]
pub struct Neighbourhoods {
    /// Per area cell, row-major: bit `3 (dn + 1) + (de + 1)` is cell `(row + dn, col + de)`
    /// blocked.
    blocked: Vec<u16>,
}

/// Columns of the area whose masks one 32-bit window per neighbour row gives.
const MASK_CHUNK: i32 = 30;

/// For a step of `(dn, de)` rows and columns (each in `-1..=1`), at index `3 (dn + 1) + (de + 1)`:
/// the bits of [`Neighbourhoods`]' masks that its bounding box covers.
const BOX_BITS: [u16; 9] = box_bits();

const fn box_bits() -> [u16; 9] {
    let mut out = [0u16; 9];
    let mut k = 0;
    while k < 9 {
        let (dn, de) = (k as i32 / 3 - 1, k as i32 % 3 - 1);
        let mut bits = 0u16;
        let mut n = 0;
        while n < 3 {
            let mut e = 0;
            while e < 3 {
                let (rn, re) = (n - 1, e - 1);
                // The box's rows are 0 and dn (dn is -1, 0 or 1), its columns 0 and de.
                if (rn == 0 || rn == dn) && (re == 0 || re == de) {
                    bits |= 1 << (n * 3 + e);
                }
                e += 1;
            }
            n += 1;
        }
        out[k] = bits;
        k += 1;
    }
    out
}

impl Neighbourhoods {
    /// The neighbourhoods of `map`'s cells.
    pub fn new(map: &GridMap) -> Self {
        let mut n = Self::default();
        n.rebuild(map);
        n
    }

    /// Recomputes the masks for `map` (a new layout): per row and piece of [`MASK_CHUNK`]
    /// columns, three 32-cell windows of the blocked plane (which reads blocked off the area).
    pub fn rebuild(&mut self, map: &GridMap) {
        let spec = map.spec();
        let (rows, cols) = (i32::from(spec.rows()), i32::from(spec.cols()));
        let plane = map.blocked();
        self.blocked.clear();
        self.blocked.resize(spec.cell_count(), 0);
        for (row, masks) in (0..rows).zip(self.blocked.chunks_exact_mut(cols as usize)) {
            for (c0, piece) in (0..cols)
                .step_by(MASK_CHUNK as usize)
                .zip(masks.chunks_mut(MASK_CHUNK as usize))
            {
                // Window bit k is column c0 - 1 + k; cell c0 + j's neighbours are bits j..j + 3.
                let [south, here, north] =
                    [row - 1, row, row + 1].map(|r| plane.window(r, c0 - 1, MASK_CHUNK as u32 + 2));
                for (j, mask) in piece.iter_mut().enumerate() {
                    let three = |w: u32| ((w >> j) & 0b111) as u16;
                    *mask = three(south) | three(here) << 3 | three(north) << 6;
                }
            }
        }
    }

    /// [`enters_blocked_between`] on `map`, the map these masks were made for: a step to a
    /// neighbouring cell (or within one) whose bounding box holds no blocked cell is decided
    /// without looking at the map.
    #[inline]
    pub fn enters_blocked_between(
        &self,
        map: &GridMap,
        from: [f64; 2],
        to: [f64; 2],
        from_cell: Cell,
        to_cell: Cell,
    ) -> bool {
        // in i64: cells of poses far off the area saturate, and their differences would wrap
        let (dn, de) = (
            i64::from(to_cell.row) - i64::from(from_cell.row),
            i64::from(to_cell.col) - i64::from(from_cell.col),
        );
        if (-1..=1).contains(&dn)
            && (-1..=1).contains(&de)
            && let Some(&mask) = map
                .spec()
                .index(from_cell)
                .and_then(|k| self.blocked.get(k))
            && mask & BOX_BITS[(3 * (dn + 1) + de + 1) as usize] == 0
        {
            return false;
        }
        enters_blocked_between(map, from, to, from_cell, to_cell)
    }
}

/// Whether a segment's bounding box of a decision step (rows `r0..=r1`, `width` columns from
/// `c0`, inside the area) is known to hold no blocked cell: for boxes of up to
/// [`FREE_BOX_ROWS`] rows and 32 columns (every kinematic step) one stack of bit-plane
/// windows says so, and most steps end there. `false` means "look cell by cell".
fn box_is_free(map: &GridMap, (r0, r1): (i32, i32), c0: i32, width: u32) -> bool {
    let height = (r1 - r0 + 1) as usize;
    if height > FREE_BOX_ROWS || width > task::bits::MAX_WINDOW {
        return false;
    }
    let mut rows = [0u32; FREE_BOX_ROWS];
    map.blocked()
        .windows_down(r1, c0, width, &mut rows[..height]);
    // Row by row, not as one vector load of the rows just stored (which would stall on store
    // forwarding).
    rows[..height].iter().fold(0, |any, &w| any | w) == 0
}

/// Rows of the boxes [`box_is_free`] reads at once.
const FREE_BOX_ROWS: usize = 4;

/// Teams from this size find their contacts through the spatial hash (below it the all-pairs
/// loop is faster: `lab bench --scaling` measured the two crossing between 64 and 128).
pub const GRID_FROM: usize = 96;

/// The spatial hash of [`ContactGrid::for_each_contact`], with its buffers kept between calls
/// (no allocation per step once they have grown to the team).
#[derive(Debug, Clone, Default)]
pub struct ContactGrid {
    /// Per cell, where its vehicles start in `members` (one more entry than cells).
    starts: Vec<u32>,
    /// Vehicle indices, grouped by cell.
    members: Vec<u32>,
    /// Each vehicle's cell (`u32::MAX`: a non-finite position, in no cell).
    cell_of: Vec<u32>,
}

impl ContactGrid {
    /// An empty grid.
    pub fn new() -> Self {
        Self::default()
    }

    /// Calls `contact(i, j)` (with `i < j`) for every pair of `vehicles` within `radius_m` of
    /// each other, in no particular order; returns the number of pairs. Vehicles with a
    /// non-finite position touch nobody (as in [`for_each_contact`]); a non-positive or
    /// non-finite radius falls back to the all-pairs loop.
    ///
    /// The vehicles' bounding box is cut into square cells at least `radius_m` wide (wider when
    /// that would make more than about four cells per vehicle), the vehicles are counting-sorted
    /// into them, and each is compared with the vehicles of its 3 x 3 neighbouring cells: O(N)
    /// per call at the densities an area allows.
    pub fn for_each_contact(
        &mut self,
        vehicles: &[VehicleState],
        radius_m: f64,
        mut contact: impl FnMut(usize, usize),
    ) -> u32 {
        if vehicles.len() < GRID_FROM || !(radius_m > 0.0 && radius_m.is_finite()) {
            return for_each_contact(vehicles, radius_m, contact);
        }
        let finite = |v: &VehicleState| v.position_ne_m.iter().all(|x| x.is_finite());
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for v in vehicles.iter().filter(|v| finite(v)) {
            for k in 0..2 {
                lo[k] = lo[k].min(v.position_ne_m[k]);
                hi[k] = hi[k].max(v.position_ne_m[k]);
            }
        }
        if lo[0] > hi[0] {
            return 0; // no finite position
        }
        let (h, w) = (hi[0] - lo[0], hi[1] - lo[1]);
        let cells_max = 4.0 * vehicles.len() as f64 + 16.0;
        let side = radius_m.max((h * w / cells_max).sqrt());
        let dim = |extent: f64| ((extent / side).floor() as usize + 1).min(1 << 15);
        let (rows, cols) = (dim(h), dim(w));
        let cell = |p: [f64; 2]| {
            let r = (((p[0] - lo[0]) / side) as usize).min(rows - 1);
            let c = (((p[1] - lo[1]) / side) as usize).min(cols - 1);
            (r, c)
        };
        self.starts.clear();
        self.starts.resize(rows * cols + 1, 0);
        self.cell_of.clear();
        for v in vehicles {
            let k = if finite(v) {
                let (r, c) = cell(v.position_ne_m);
                let k = r * cols + c;
                self.starts[k + 1] += 1;
                k as u32
            } else {
                u32::MAX
            };
            self.cell_of.push(k);
        }
        for k in 1..self.starts.len() {
            self.starts[k] += self.starts[k - 1];
        }
        self.members.clear();
        self.members.resize(self.starts[rows * cols] as usize, 0);
        {
            // fill each cell from its start, then restore the starts
            let next = &mut self.starts;
            for (i, &k) in self.cell_of.iter().enumerate() {
                if k != u32::MAX {
                    let at = &mut next[k as usize];
                    self.members[*at as usize] = i as u32;
                    *at += 1;
                }
            }
            for k in (1..next.len()).rev() {
                next[k] = next[k - 1];
            }
            next[0] = 0;
        }
        let r2 = radius_m * radius_m;
        let mut pairs = 0;
        for (i, &k) in self.cell_of.iter().enumerate() {
            if k == u32::MAX {
                continue;
            }
            let (r, c) = (k as usize / cols, k as usize % cols);
            let a = vehicles[i].position_ne_m;
            for rr in r.saturating_sub(1)..=(r + 1).min(rows - 1) {
                let row = rr * cols;
                let (c0, c1) = (c.saturating_sub(1), (c + 1).min(cols - 1));
                let span = self.starts[row + c0] as usize..self.starts[row + c1 + 1] as usize;
                for &j in &self.members[span] {
                    if j as usize <= i {
                        continue;
                    }
                    let b = vehicles[j as usize].position_ne_m;
                    let (d_n, d_e) = (a[0] - b[0], a[1] - b[1]);
                    if d_n * d_n + d_e * d_e <= r2 {
                        contact(i, j as usize);
                        pairs += 1;
                    }
                }
            }
        }
        pairs
    }
}

/// Calls `contact(i, j)` (with `i < j`) for every pair within `radius_m` of each other, over
/// all pairs (O(N^2): the small-team path of [`ContactGrid`], and the reference it is tested
/// against); returns the number of pairs.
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
    use rand::{Rng, RngExt, SeedableRng};

    /// The spatial hash finds exactly the all-pairs loop's pairs: sparse and crowded teams,
    /// vehicles on cell borders, negative coordinates, non-finite positions.
    #[test]
    fn the_grid_finds_the_same_pairs_as_all_pairs() {
        let at = |n: f64, e: f64| VehicleState::at_rest([n, e], 0.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        // uniform in [0, 1) from the top 53 bits
        let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let mut grid = ContactGrid::new();
        for (n, side) in [
            (96, 12.0),
            (120, 20.0),
            (200, 100.0),
            (200, 15.0),
            (500, 60.0),
        ] {
            for _ in 0..20 {
                let mut vehicles: Vec<VehicleState> = (0..n)
                    .map(|_| {
                        let (n, e, s) = (unit() * side - side / 2.0, unit() * side, unit());
                        // a tenth on the 2 m cell borders
                        let snap = |x: f64| if s < 0.1 { (x / 2.0).round() * 2.0 } else { x };
                        at(snap(n), snap(e))
                    })
                    .collect();
                vehicles[3].position_ne_m[0] = f64::NAN;
                vehicles[5].position_ne_m[1] = f64::INFINITY;
                let mut want = Vec::new();
                let count = for_each_contact(&vehicles, 2.0, |i, j| want.push((i, j)));
                let mut got = Vec::new();
                assert_eq!(
                    grid.for_each_contact(&vehicles, 2.0, |i, j| got.push((i, j))),
                    count
                );
                got.sort_unstable();
                assert_eq!(got, want, "n = {n}, side = {side}");
            }
        }
    }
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

    /// The masks against the map cell by cell, and the fast path against the full rule on
    /// random maps (one and several mask pieces wide, tiny areas) and random steps of up to
    /// 1.6 cells, some on cell borders, some starting or ending off the area.
    #[test]
    fn the_neighbourhood_fast_path_decides_as_the_full_rule() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut hoods = Neighbourhoods::default();
        for (rows, cols, density) in [
            (20, 20, 0.15),
            (20, 20, 0.4),
            (7, 70, 0.1),
            (1, 1, 0.0),
            (2, 3, 0.3),
        ] {
            let spec = GridSpec::new(rows, cols, 5.0).unwrap();
            for _ in 0..10 {
                let mut map = GridMap::new(spec);
                for cell in spec.cells() {
                    if rng.random::<f64>() < density {
                        map.set(cell, CellKind::Obstacle);
                    }
                }
                hoods.rebuild(&map);
                for cell in spec.cells() {
                    let mask = hoods.blocked[spec.index(cell).unwrap()];
                    for dn in -1..=1 {
                        for de in -1..=1 {
                            let n = cell.offset(dn, de);
                            let blocked = !spec.contains_cell(n) || map.is_blocked(n);
                            let bit = mask >> (3 * (dn + 1) + de + 1) & 1 == 1;
                            assert_eq!(bit, blocked, "{cell:?} + ({dn}, {de})");
                        }
                    }
                }
                let (h, w) = (spec.north_extent_m(), spec.east_extent_m());
                for _ in 0..2000 {
                    let mut from = [
                        rng.random_range(-5.0..h + 5.0),
                        rng.random_range(-5.0..w + 5.0),
                    ];
                    let mut to = [0, 1].map(|k| from[k] + rng.random_range(-8.0..8.0));
                    if rng.random::<f64>() < 0.2 {
                        from = from.map(|x: f64| (x / 5.0).round() * 5.0);
                        to = to.map(|x: f64| (x / 5.0).round() * 5.0);
                    }
                    let (a, b) = (spec.cell_unbounded(from), spec.cell_unbounded(to));
                    assert_eq!(
                        hoods.enters_blocked_between(&map, from, to, a, b),
                        enters_blocked_between(&map, from, to, a, b),
                        "{from:?} -> {to:?}"
                    );
                }
            }
        }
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
