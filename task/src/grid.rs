//! The area: [`GridSpec`] (geometry, metres <-> cells), [`Cell`], [`CellKind`] and the static
//! map [`GridMap`].
//!
//! # Frames and indices
//!
//! Positions are local NED, horizontal part only, as `[north_m, east_m]` (altitude is held by
//! the autopilot and plays no part in the task). The area is the closed rectangle
//! `[0, rows * cell_m] x [0, cols * cell_m]`; cell `(row, col)` covers
//! `north in [row * cell_m, (row + 1) * cell_m)`, `east in [col * cell_m, (col + 1) * cell_m)`,
//! so `row` is the north index (row 0 is the southern edge) and `col` the east index (col 0 is
//! the western edge). The far edges (`north = rows * cell_m`, `east = cols * cell_m`) belong to the
//! last row / column. Cells outside the area keep their (possibly negative) indices: a vehicle
//! flown off the map by the physics still has a cell, it just is not [`GridSpec::contains_cell`].

use crate::bits::PaddedBits;

/// Largest number of rows or columns: the wire carries cell indices in `-1000..=1000`.
pub const MAX_CELLS_PER_SIDE: u16 = 1000;

/// Bound on the normalised position terms of the observation (the wire accepts `-4..=4`).
pub const NORMALIZED_BOUND: f32 = 4.0;

/// One cell of the area grid: `row` is the north index, `col` the east index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Cell {
    /// North index (row 0 is the southern edge).
    pub row: i32,
    /// East index (column 0 is the western edge).
    pub col: i32,
}

impl Cell {
    /// The cell `(row, col)`.
    #[inline]
    pub const fn new(row: i32, col: i32) -> Self {
        Self { row, col }
    }

    /// The cell `dn` rows north and `de` columns east of this one.
    #[inline]
    pub fn offset(self, dn: i32, de: i32) -> Self {
        Self::new(self.row.saturating_add(dn), self.col.saturating_add(de))
    }

    /// Chebyshev (king-move) distance in cells.
    #[inline]
    pub fn chebyshev(self, other: Cell) -> u32 {
        self.row
            .abs_diff(other.row)
            .max(self.col.abs_diff(other.col))
    }
}

/// What occupies a cell of the static map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CellKind {
    /// Open ground: flyable, may hold a victim.
    #[default]
    Free,
    /// A tree or rubble: flying into it is a collision.
    Obstacle,
    /// Part of a building: flying into it is a collision, and it blocks the radio.
    Building,
}

impl CellKind {
    /// Obstacles and buildings block flight.
    #[inline]
    pub fn is_blocked(self) -> bool {
        !matches!(self, CellKind::Free)
    }
}

/// Area geometry: `rows x cols` square cells of `cell_m` metres. Default: 20 x 20 cells of
/// 5 m, the paper's 100 m x 100 m area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    rows: u16,
    cols: u16,
    cell_m: f64,
}

impl Default for GridSpec {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl GridSpec {
    /// 20 x 20 cells of 5 m.
    pub const DEFAULT: GridSpec = GridSpec {
        rows: 20,
        cols: 20,
        cell_m: 5.0,
    };

    /// `None` unless `rows` and `cols` are in `1..=1000` and `cell_m` is finite and positive.
    pub fn new(rows: u16, cols: u16, cell_m: f64) -> Option<Self> {
        let ok = (1..=MAX_CELLS_PER_SIDE).contains(&rows)
            && (1..=MAX_CELLS_PER_SIDE).contains(&cols)
            && cell_m.is_finite()
            && cell_m > 0.0;
        ok.then_some(Self { rows, cols, cell_m })
    }

    /// Number of rows (north extent in cells).
    #[inline]
    pub fn rows(&self) -> u16 {
        self.rows
    }

    /// Number of columns (east extent in cells).
    #[inline]
    pub fn cols(&self) -> u16 {
        self.cols
    }

    /// Side of one cell, m.
    #[inline]
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// `rows * cols`.
    pub fn cell_count(&self) -> usize {
        usize::from(self.rows) * usize::from(self.cols)
    }

    /// North extent, m.
    #[inline]
    pub fn north_extent_m(&self) -> f64 {
        f64::from(self.rows) * self.cell_m
    }

    /// East extent, m.
    #[inline]
    pub fn east_extent_m(&self) -> f64 {
        f64::from(self.cols) * self.cell_m
    }

    /// Whether the point lies in the closed area rectangle.
    #[inline]
    pub fn contains_point(&self, ne_m: [f64; 2]) -> bool {
        (0.0..=self.north_extent_m()).contains(&ne_m[0])
            && (0.0..=self.east_extent_m()).contains(&ne_m[1])
    }

    /// Whether the cell is part of the area.
    #[inline]
    pub fn contains_cell(&self, cell: Cell) -> bool {
        cell.row >= 0
            && cell.col >= 0
            && cell.row < i32::from(self.rows)
            && cell.col < i32::from(self.cols)
    }

    /// The cell holding a point of the area; `None` outside it (or for NaN).
    #[inline]
    pub fn cell_at(&self, ne_m: [f64; 2]) -> Option<Cell> {
        self.contains_point(ne_m).then(|| {
            let cell = self.cell_unbounded(ne_m);
            Cell::new(
                cell.row.min(i32::from(self.rows) - 1),
                cell.col.min(i32::from(self.cols) - 1),
            )
        })
    }

    /// The cell holding any point, inside the area or not (`floor(position / cell_m)`; the far
    /// area edges map to the last row / column as in [`Self::cell_at`]). Saturates at the `i32`
    /// range; NaN maps to index 0.
    #[inline]
    pub fn cell_unbounded(&self, ne_m: [f64; 2]) -> Cell {
        let index = |x: f64, extent: f64, count: u16| {
            if x == extent {
                i32::from(count) - 1
            } else {
                floor_to_i32(x / self.cell_m)
            }
        };
        Cell::new(
            index(ne_m[0], self.north_extent_m(), self.rows),
            index(ne_m[1], self.east_extent_m(), self.cols),
        )
    }

    /// Centre of a cell, `[north_m, east_m]` (also for cells outside the area).
    #[inline]
    pub fn cell_center(&self, cell: Cell) -> [f64; 2] {
        [
            (f64::from(cell.row) + 0.5) * self.cell_m,
            (f64::from(cell.col) + 0.5) * self.cell_m,
        ]
    }

    /// South-west corner of a cell (its smallest north and east), m.
    #[inline]
    pub fn cell_origin(&self, cell: Cell) -> [f64; 2] {
        [
            f64::from(cell.row) * self.cell_m,
            f64::from(cell.col) * self.cell_m,
        ]
    }

    /// Row-major index `row * cols + col` of a cell of the area.
    #[inline]
    pub fn index(&self, cell: Cell) -> Option<usize> {
        self.contains_cell(cell)
            .then(|| cell.row as usize * usize::from(self.cols) + cell.col as usize)
    }

    /// The cell with row-major index `index` (which should be below [`Self::cell_count`]).
    pub fn cell_of_index(&self, index: usize) -> Cell {
        let cols = usize::from(self.cols);
        Cell::new((index / cols) as i32, (index % cols) as i32)
    }

    /// Every cell of the area, row-major (row by row: no division per cell, as
    /// [`Self::cell_of_index`] would need).
    pub fn cells(&self) -> impl Iterator<Item = Cell> + '_ {
        let cols = i32::from(self.cols);
        (0..i32::from(self.rows)).flat_map(move |row| (0..cols).map(move |col| Cell::new(row, col)))
    }

    /// The position in the observation's normalised form: `2 * x / extent - 1` per axis, so the
    /// area spans `-1..=1`; clamped to `-4..=4` (the wire range), NaN becomes 0.
    #[inline]
    pub fn normalized(&self, ne_m: [f64; 2]) -> [f32; 2] {
        let norm = |x: f64, extent: f64| {
            let v = (2.0 * x / extent - 1.0) as f32;
            if v.is_nan() {
                0.0
            } else {
                v.clamp(-NORMALIZED_BOUND, NORMALIZED_BOUND)
            }
        };
        [
            norm(ne_m[0], self.north_extent_m()),
            norm(ne_m[1], self.east_extent_m()),
        ]
    }
}

/// `floor(x)` as `i32`, saturating, NaN to 0, without a libm call (`f64::floor` is one on
/// baseline x86-64, and this runs for every vehicle every step).
#[inline]
pub fn floor_to_i32(x: f64) -> i32 {
    let t = x as i32; // truncates toward zero, saturates, NaN -> 0
    // saturating: below i32::MIN the truncation is already i32::MIN, and one less would wrap
    if f64::from(t) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Cells of a square camera footprint of `radius` cells around `center` (radius 0: the cell
/// below), row-major, inside the area or not.
pub fn footprint_cells(center: Cell, radius: u8) -> impl Iterator<Item = Cell> {
    let r = i32::from(radius);
    (-r..=r).flat_map(move |dn| (-r..=r).map(move |de| center.offset(dn, de)))
}

/// The static map: what occupies each cell, plus a bit plane of the blocked cells (obstacles
/// and buildings; everything off the area reads as blocked there) for fast windows.
#[derive(Debug, Clone, PartialEq)]
pub struct GridMap {
    spec: GridSpec,
    kinds: Vec<CellKind>,
    blocked: PaddedBits,
}

impl GridMap {
    /// An all-free map.
    pub fn new(spec: GridSpec) -> Self {
        Self {
            spec,
            kinds: vec![CellKind::Free; spec.cell_count()],
            blocked: PaddedBits::new(spec.rows().into(), spec.cols().into(), true),
        }
    }

    /// The geometry.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// What occupies `cell`; `None` outside the area.
    #[inline]
    pub fn kind(&self, cell: Cell) -> Option<CellKind> {
        self.spec.index(cell).map(|i| self.kinds[i])
    }

    /// Sets what occupies `cell`; returns `false` (and changes nothing) outside the area.
    pub fn set(&mut self, cell: Cell, kind: CellKind) -> bool {
        let Some(i) = self.spec.index(cell) else {
            return false;
        };
        self.kinds[i] = kind;
        self.blocked.set(cell.row, cell.col, kind.is_blocked());
        true
    }

    /// Every cell's kind, row-major ([`GridSpec::index`] order).
    #[inline]
    pub fn kinds(&self) -> &[CellKind] {
        &self.kinds
    }

    /// Whether `cell` holds an obstacle or a building (`false` outside the area).
    #[inline]
    pub fn is_blocked(&self, cell: Cell) -> bool {
        self.kind(cell).is_some_and(CellKind::is_blocked)
    }

    /// Bit plane of the blocked cells; off the area every cell reads as blocked (a wall).
    #[inline]
    pub fn blocked(&self) -> &PaddedBits {
        &self.blocked
    }

    /// Number of cells of `kind`.
    pub fn count(&self, kind: CellKind) -> usize {
        self.kinds.iter().filter(|&&k| k == kind).count()
    }

    /// Resets every cell to free.
    pub fn clear(&mut self) {
        self.kinds.fill(CellKind::Free);
        self.blocked.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_saturates_at_both_ends_and_maps_nan_to_zero() {
        for (x, want) in [
            (2.5, 2),
            (-2.5, -3),
            (-3.0, -3),
            (-0.0, 0),
            (1e300, i32::MAX),
            (-1e300, i32::MIN),
            (-2147483648.5, i32::MIN),
            (f64::INFINITY, i32::MAX),
            (f64::NEG_INFINITY, i32::MIN),
            (f64::NAN, 0),
        ] {
            assert_eq!(floor_to_i32(x), want, "{x}");
        }
        let spec = GridSpec::DEFAULT;
        assert_eq!(
            spec.cell_unbounded([-1e12, 1e12]),
            Cell::new(i32::MIN, i32::MAX)
        );
    }

    #[test]
    fn metres_to_cells_and_back() {
        let spec = GridSpec::DEFAULT;
        assert_eq!(spec.north_extent_m(), 100.0);
        assert_eq!(spec.cell_at([0.0, 0.0]), Some(Cell::new(0, 0)));
        assert_eq!(spec.cell_at([4.999, 5.0]), Some(Cell::new(0, 1)));
        assert_eq!(spec.cell_at([100.0, 100.0]), Some(Cell::new(19, 19)));
        assert_eq!(spec.cell_at([100.01, 50.0]), None);
        assert_eq!(spec.cell_at([-0.01, 50.0]), None);
        assert_eq!(spec.cell_at([f64::NAN, 50.0]), None);
        assert_eq!(spec.cell_unbounded([-0.01, 50.0]), Cell::new(-1, 10));
        assert_eq!(spec.cell_unbounded([107.0, -12.0]), Cell::new(21, -3));
        assert_eq!(spec.cell_center(Cell::new(2, 3)), [12.5, 17.5]);
        assert_eq!(
            spec.cell_at(spec.cell_center(Cell::new(19, 0))),
            Some(Cell::new(19, 0))
        );
        assert_eq!(spec.index(Cell::new(1, 2)), Some(22));
        assert_eq!(spec.cell_of_index(22), Cell::new(1, 2));
        assert_eq!(spec.index(Cell::new(0, 20)), None);
        assert_eq!(spec.cells().count(), 400);
    }

    #[test]
    fn normalized_spans_minus_one_to_one_and_is_clamped() {
        let spec = GridSpec::DEFAULT;
        assert_eq!(spec.normalized([0.0, 100.0]), [-1.0, 1.0]);
        assert_eq!(spec.normalized([50.0, 25.0]), [0.0, -0.5]);
        assert_eq!(spec.normalized([1e6, -1e6]), [4.0, -4.0]);
        assert_eq!(spec.normalized([f64::NAN, f64::INFINITY]), [0.0, 4.0]);
    }

    #[test]
    fn spec_rejects_bad_geometry() {
        assert!(GridSpec::new(0, 20, 5.0).is_none());
        assert!(GridSpec::new(20, 1001, 5.0).is_none());
        assert!(GridSpec::new(20, 20, 0.0).is_none());
        assert!(GridSpec::new(20, 20, f64::NAN).is_none());
        assert_eq!(GridSpec::new(20, 20, 5.0), Some(GridSpec::DEFAULT));
    }

    #[test]
    fn map_tracks_kinds_and_blocked_bits() {
        let mut map = GridMap::new(GridSpec::DEFAULT);
        assert!(map.set(Cell::new(3, 4), CellKind::Obstacle));
        assert!(map.set(Cell::new(3, 5), CellKind::Building));
        assert!(!map.set(Cell::new(-1, 0), CellKind::Obstacle));
        assert!(map.is_blocked(Cell::new(3, 4)) && map.is_blocked(Cell::new(3, 5)));
        assert!(
            !map.is_blocked(Cell::new(-1, 0)),
            "outside is not an obstacle"
        );
        assert!(
            map.blocked().get(-1, 0),
            "but reads as a wall in the bit plane"
        );
        assert_eq!(map.blocked().count_inside(), 2);
        assert!(map.set(Cell::new(3, 4), CellKind::Free));
        assert_eq!(map.blocked().count_inside(), 1);
        assert_eq!(map.count(CellKind::Building), 1);
        assert_eq!(map.count(CellKind::Free), 399);
    }

    #[test]
    fn footprints_are_squares_around_the_centre() {
        let c = Cell::new(5, 5);
        assert_eq!(footprint_cells(c, 0).collect::<Vec<_>>(), vec![c]);
        let cells: Vec<_> = footprint_cells(c, 1).collect();
        assert_eq!(cells.len(), 9);
        assert!(cells.iter().all(|x| x.chebyshev(c) <= 1));
    }
}
