//! Bit planes over the area, the storage of every map in this crate.
//!
//! - [`BitGrid`]: a plain row-major plane. Each row starts on a fresh `u64` word, so a window of
//!   up to 32 neighbouring cells of one row is one or two word reads and a shift
//!   ([`BitGrid::window`]); the observation builder reads a 7-cell grid row that way instead of
//!   cell by cell.
//! - [`PaddedBits`]: an area plane inside a margin of [`MARGIN`] cells that all hold the
//!   "outside" value, so an ego window that hangs over the area's edge is still one shift (the
//!   common case: on the default 20 x 20 area half the cells are within 3 of an edge).

/// Widest window [`BitGrid::window`] returns (bits of a `u32`).
pub const MAX_WINDOW: u32 = 32;

/// A `rows x cols` plane of bits; cell `(row, col)` is bit `col % 64` of word
/// `row * words_per_row + col / 64`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BitGrid {
    rows: u32,
    cols: u32,
    words_per_row: usize,
    words: Vec<u64>,
}

impl BitGrid {
    /// An all-zero plane.
    pub fn new(rows: u32, cols: u32) -> Self {
        let words_per_row = (cols as usize).div_ceil(64);
        Self {
            rows,
            cols,
            words_per_row,
            words: vec![0; rows as usize * words_per_row],
        }
    }

    /// Number of rows.
    pub fn rows(&self) -> u32 {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> u32 {
        self.cols
    }

    #[inline]
    fn slot(&self, row: i32, col: i32) -> Option<(usize, u32)> {
        let inside = row >= 0 && col >= 0 && (row as u32) < self.rows && (col as u32) < self.cols;
        inside.then(|| {
            let word = row as usize * self.words_per_row + col as usize / 64;
            (word, col as u32 % 64)
        })
    }

    /// The bit of `(row, col)`; `None` outside the plane.
    #[inline]
    pub fn get(&self, row: i32, col: i32) -> Option<bool> {
        self.slot(row, col)
            .map(|(w, b)| self.words[w] >> b & 1 == 1)
    }

    /// Sets `(row, col)` to `value`; returns whether the bit changed (`false` outside).
    #[inline]
    pub fn set(&mut self, row: i32, col: i32, value: bool) -> bool {
        let Some((w, b)) = self.slot(row, col) else {
            return false;
        };
        let before = self.words[w];
        if value {
            self.words[w] |= 1 << b;
        } else {
            self.words[w] &= !(1 << b);
        }
        self.words[w] != before
    }

    /// Clears every bit.
    pub fn clear(&mut self) {
        self.words.fill(0);
    }

    /// `out[i] = self.window(top - i, col0, width, outside)` for every `i` of `out`: a stack of
    /// windows going south (down the rows) from row `top`, as ego grids are read.
    ///
    /// When every row of the stack lies in the plane and every window in one word (always, for
    /// an ego window of a [`PaddedBits`] centred on an area cell), the word index and the shift
    /// are the same for each row, so each window is one strided read and a shift; otherwise
    /// each row goes through [`Self::window`].
    #[inline]
    pub fn windows_down(&self, top: i32, col0: i32, width: u32, outside: bool, out: &mut [u32]) {
        let width = width.min(MAX_WINDOW);
        let rows = out.len() as i64;
        let bottom = i64::from(top) - rows + 1;
        let fits = rows > 0
            && bottom >= 0
            && i64::from(top) < i64::from(self.rows)
            && col0 >= 0
            && col0 as u32 + width <= self.cols
            && col0 as u32 % 64 + width <= 64;
        if !fits {
            for (i, w) in out.iter_mut().enumerate() {
                *w = self.window(top - i as i32, col0, width, outside);
            }
            return;
        }
        let (word, shift) = ((col0 as u32 / 64) as usize, col0 as u32 % 64);
        let full = low_mask(width);
        let top_word = top as usize * self.words_per_row + word;
        for (i, w) in out.iter_mut().enumerate() {
            *w = (self.words[top_word - i * self.words_per_row] >> shift) as u32 & full;
        }
    }

    /// Sets every bit set in `other`; `false` (nothing changes) when the shapes differ.
    pub fn or_assign(&mut self, other: &BitGrid) -> bool {
        if (self.rows, self.cols) != (other.rows, other.cols) {
            return false;
        }
        for (a, b) in self.words.iter_mut().zip(&other.words) {
            *a |= b;
        }
        true
    }

    /// Sets columns `c0..c1` of `row` (clipped to the plane), a word at a time.
    pub fn fill_range(&mut self, row: u32, c0: u32, c1: u32) {
        self.update_range(row, c0, c1, |word, mask| *word |= mask);
    }

    /// Clears columns `c0..c1` of `row` (clipped to the plane), a word at a time.
    pub fn clear_range(&mut self, row: u32, c0: u32, c1: u32) {
        self.update_range(row, c0, c1, |word, mask| *word &= !mask);
    }

    /// `update(word, mask)` for each word of `row` holding columns of `c0..c1` (clipped to
    /// the plane), `mask` the bits of those columns in it.
    #[inline]
    fn update_range(&mut self, row: u32, c0: u32, c1: u32, update: impl Fn(&mut u64, u64)) {
        let c1 = c1.min(self.cols);
        if row >= self.rows || c0 >= c1 {
            return;
        }
        let base = row as usize * self.words_per_row;
        let mut c = c0;
        while c < c1 {
            let (w, b) = ((c / 64) as usize, c % 64);
            let n = (64 - b).min(c1 - c);
            let mask = if n == 64 {
                u64::MAX
            } else {
                ((1u64 << n) - 1) << b
            };
            update(&mut self.words[base + w], mask);
            c += n;
        }
    }

    /// Number of set bits.
    pub fn count_ones(&self) -> u32 {
        self.words.iter().map(|w| w.count_ones()).sum()
    }

    /// `width` (at most [`MAX_WINDOW`]) cells of row `row` starting at column `col0`: bit `k` of
    /// the result is cell `(row, col0 + k)`. Cells outside the plane read as `outside`.
    #[inline]
    pub fn window(&self, row: i32, col0: i32, width: u32, outside: bool) -> u32 {
        let width = width.min(MAX_WINDOW);
        let full = low_mask(width);
        // Fast path: the whole window inside the row and inside one word.
        if row >= 0 && (row as u32) < self.rows && col0 >= 0 {
            let (c, r) = (col0 as u32, row as usize);
            if c + width <= self.cols && c % 64 + width <= 64 {
                let word = self.words[r * self.words_per_row + (c / 64) as usize];
                return (word >> (c % 64)) as u32 & full;
            }
        }
        let fill = if outside { full } else { 0 };
        if row < 0 || row as u32 >= self.rows || width == 0 {
            return fill;
        }
        // The part of the window that lies inside the row, as columns [lo, hi).
        let lo = i64::from(col0).max(0);
        let hi = (i64::from(col0) + i64::from(width)).min(i64::from(self.cols));
        if lo >= hi {
            return fill;
        }
        let len = (hi - lo) as u32;
        let row_start = row as usize * self.words_per_row;
        let word = row_start + lo as usize / 64;
        let shift = lo as u32 % 64;
        let low = u128::from(self.words[word]);
        let high = if word + 1 < row_start + self.words_per_row {
            u128::from(self.words[word + 1])
        } else {
            0
        };
        let inside_bits = (((high << 64 | low) >> shift) as u32) & low_mask(len);
        let offset = (lo - i64::from(col0)) as u32;
        let inside_mask = low_mask(len) << offset;
        (inside_bits << offset) | (fill & !inside_mask)
    }
}

/// Cells of "outside" kept around a [`PaddedBits`] area: half the largest grid side, so any
/// ego grid centred on an area cell reads inside the padded plane.
pub const MARGIN: u32 = msg::grid::MAX_GRID_SIDE as u32 / 2;

/// A `rows x cols` area plane whose cells outside the area read as `outside`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PaddedBits {
    rows: u32,
    cols: u32,
    outside: bool,
    plane: BitGrid,
}

impl PaddedBits {
    /// All area cells 0, everything outside `outside`.
    pub fn new(rows: u32, cols: u32, outside: bool) -> Self {
        let mut plane = BitGrid::new(rows + 2 * MARGIN, cols + 2 * MARGIN);
        if outside {
            let (m, r, c) = (MARGIN, rows, cols);
            for row in 0..r + 2 * m {
                if row < m || row >= r + m {
                    plane.fill_range(row, 0, c + 2 * m);
                } else {
                    plane.fill_range(row, 0, m);
                    plane.fill_range(row, c + m, c + 2 * m);
                }
            }
        }
        Self {
            rows,
            cols,
            outside,
            plane,
        }
    }

    /// Area cells back to 0. Only the area's bits are cleared: the margin holds `outside`
    /// from [`Self::new`] on, since nothing writes there ([`Self::set`] skips cells off the
    /// area, [`Self::or_assign`] only takes a plane of the same `outside`).
    pub fn clear(&mut self) {
        let (m, c) = (MARGIN, self.cols);
        for row in m..m + self.rows {
            self.plane.clear_range(row, m, m + c);
        }
    }

    /// Number of area rows.
    pub fn rows(&self) -> u32 {
        self.rows
    }

    /// Number of area columns.
    pub fn cols(&self) -> u32 {
        self.cols
    }

    /// The value cells outside the area read as.
    pub fn outside(&self) -> bool {
        self.outside
    }

    #[inline]
    fn inside(&self, row: i32, col: i32) -> bool {
        row >= 0 && col >= 0 && (row as u32) < self.rows && (col as u32) < self.cols
    }

    /// The bit of area cell `(row, col)`; `outside` off the area.
    #[inline]
    pub fn get(&self, row: i32, col: i32) -> bool {
        if self.inside(row, col) {
            let m = MARGIN as i32;
            self.plane.get(row + m, col + m).unwrap_or(self.outside)
        } else {
            self.outside
        }
    }

    /// The bit of area cell `(row, col)`; `false` off the area (whatever `outside` is).
    #[inline]
    pub fn inside_get(&self, row: i32, col: i32) -> bool {
        self.inside(row, col) && self.get(row, col)
    }

    /// Where area cell `(row, col)` is stored, `None` off the area: found once, it serves
    /// [`Self::set_slot`] on this plane and on every plane of the same shape.
    #[inline]
    pub fn slot(&self, row: i32, col: i32) -> Option<BitSlot> {
        let m = MARGIN as i32;
        if !self.inside(row, col) {
            return None;
        }
        // Inside the area, so inside the plane (the margin is around it).
        let (r, c) = ((row + m) as usize, (col + m) as usize);
        Some(BitSlot {
            word: r * self.plane.words_per_row + c / 64,
            bit: (c % 64) as u32,
        })
    }

    /// Sets the cell at `slot` (from [`Self::slot`] on a plane of this shape); returns whether
    /// it changed. A slot from another shape sets whatever bit it names there, or nothing.
    #[inline]
    pub fn set_slot(&mut self, slot: BitSlot) -> bool {
        let Some(word) = self.plane.words.get_mut(slot.word) else {
            return false;
        };
        let before = *word;
        *word |= 1 << slot.bit;
        *word != before
    }

    /// Whether `other` has this plane's shape (so a [`BitSlot`] of one names the same cell in
    /// the other).
    #[inline]
    pub fn same_shape(&self, other: &PaddedBits) -> bool {
        (self.rows, self.cols) == (other.rows, other.cols)
    }

    /// Sets area cell `(row, col)`; returns whether it changed (`false` off the area).
    #[inline]
    pub fn set(&mut self, row: i32, col: i32, value: bool) -> bool {
        let m = MARGIN as i32;
        self.inside(row, col) && self.plane.set(row + m, col + m, value)
    }

    /// `width` (at most 32) cells of area row `row` from column `col0`, bit `k` = column
    /// `col0 + k`; cells off the area read as `outside`.
    #[inline]
    pub fn window(&self, row: i32, col0: i32, width: u32) -> u32 {
        let m = MARGIN as i32;
        self.plane.window(
            row.saturating_add(m),
            col0.saturating_add(m),
            width,
            self.outside,
        )
    }

    /// `out[i] = self.window(top - i, col0, width)` for every `i` of `out` (rows going south
    /// from `top`, as an ego grid is read), through [`BitGrid::windows_down`].
    #[inline]
    pub fn windows_down(&self, top: i32, col0: i32, width: u32, out: &mut [u32]) {
        let m = MARGIN as i32;
        self.plane.windows_down(
            top.saturating_add(m),
            col0.saturating_add(m),
            width,
            self.outside,
            out,
        );
    }

    /// Sets every area cell set in `other`; `false` (nothing changes) when the areas or the
    /// outside values differ.
    pub fn or_assign(&mut self, other: &PaddedBits) -> bool {
        (self.rows, self.cols, self.outside) == (other.rows, other.cols, other.outside)
            && self.plane.or_assign(&other.plane)
    }

    /// Number of set area cells.
    pub fn count_inside(&self) -> u32 {
        let m = MARGIN as i32;
        (0..self.rows as i32)
            .map(|r| {
                (0..self.cols as i32)
                    .filter(|&c| self.plane.get(r + m, c + m) == Some(true))
                    .count() as u32
            })
            .sum()
    }
}

/// Where one area cell of a [`PaddedBits`] is stored (its word and bit), as
/// [`PaddedBits::slot`] finds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitSlot {
    word: usize,
    bit: u32,
}

/// The lowest `n` bits set (`n` up to 32).
#[inline]
pub(crate) fn low_mask(n: u32) -> u32 {
    if n >= 32 { u32::MAX } else { (1u32 << n) - 1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn get_set_and_count() {
        let mut g = BitGrid::new(3, 70);
        assert!(g.set(1, 65, true));
        assert!(!g.set(1, 65, true), "already set");
        assert!(!g.set(3, 0, true), "outside");
        assert!(!g.set(0, -1, true), "outside");
        assert_eq!(g.get(1, 65), Some(true));
        assert_eq!(g.get(1, 64), Some(false));
        assert_eq!(g.get(-1, 0), None);
        assert_eq!(g.count_ones(), 1);
        g.clear();
        assert_eq!(g.count_ones(), 0);
    }

    #[test]
    fn windows_match_cell_reads_across_words_and_edges() {
        let mut g = BitGrid::new(4, 100);
        for col in (0..100).step_by(3) {
            g.set(2, col, true);
        }
        g.set(2, 63, true);
        g.set(2, 64, true);
        for col0 in -40..110 {
            for width in [1, 7, 21, 32] {
                for outside in [false, true] {
                    let w = g.window(2, col0, width, outside);
                    for k in 0..width {
                        let expect = g.get(2, col0 + k as i32).unwrap_or(outside);
                        assert_eq!(w >> k & 1 == 1, expect, "col0 {col0} width {width} k {k}");
                    }
                    assert_eq!(w & !low_mask(width), 0);
                }
            }
        }
        g.set(1, 70, true);
        g.set(3, 5, true);
        for top in -2..6 {
            for col0 in -40..110 {
                let mut stack = [0u32; 3];
                g.windows_down(top, col0, 9, true, &mut stack);
                for (i, &w) in stack.iter().enumerate() {
                    assert_eq!(w, g.window(top - i as i32, col0, 9, true), "{top} {col0}");
                }
            }
        }
        assert_eq!(g.window(-1, 0, 7, true), 0x7f);
        assert_eq!(g.window(4, 0, 7, false), 0);
    }

    #[test]
    fn fill_range_sets_exactly_the_range() {
        let mut g = BitGrid::new(2, 150);
        g.fill_range(1, 60, 130);
        g.fill_range(0, 140, 999);
        g.fill_range(5, 0, 10);
        for col in 0..150 {
            assert_eq!(g.get(1, col), Some((60..130).contains(&col)), "{col}");
            assert_eq!(g.get(0, col), Some(col >= 140), "{col}");
        }
        assert_eq!(g.count_ones(), 70 + 10);
    }

    /// A slot sets the same cell as `set`, in its own plane and in another of the same shape;
    /// cells off the area have none.
    #[test]
    fn a_slot_sets_the_cell_set_would() {
        for (rows, cols) in [(5, 6), (20, 20), (3, 130)] {
            let (r, c) = (rows as i32, cols as i32);
            let (mut by_slot, mut other, mut by_set) = (
                PaddedBits::new(rows, cols, true),
                PaddedBits::new(rows, cols, true),
                PaddedBits::new(rows, cols, true),
            );
            assert!(by_slot.same_shape(&other));
            assert!(!by_slot.same_shape(&PaddedBits::new(rows + 1, cols, true)));
            for (row, col) in [(-1, 0), (0, -1), (r, 0), (0, c), (-5, c + 5)] {
                assert_eq!(by_slot.slot(row, col), None, "({row}, {col})");
            }
            for k in (0..r * c).step_by(7) {
                let (row, col) = (k / c, k % c);
                let slot = by_slot.slot(row, col).unwrap();
                assert!(by_slot.set_slot(slot));
                assert!(!by_slot.set_slot(slot), "already set");
                assert!(other.set_slot(slot));
                assert!(by_set.set(row, col, true));
            }
            assert_eq!(by_slot, by_set, "{rows}x{cols}");
            assert_eq!(other, by_set);
        }
    }

    #[test]
    fn a_cleared_plane_equals_a_new_one() {
        for outside in [false, true] {
            for (rows, cols) in [(5, 6), (20, 20), (3, 130)] {
                let mut p = PaddedBits::new(rows, cols, outside);
                for k in 0..rows as i32 * cols as i32 {
                    if k % 3 != 1 {
                        p.set(k / cols as i32, k % cols as i32, true);
                    }
                }
                let mut other = PaddedBits::new(rows, cols, outside);
                other.set(0, 0, true);
                assert!(p.or_assign(&other));
                assert!(p.count_inside() > 0);
                p.clear();
                assert_eq!(
                    p,
                    PaddedBits::new(rows, cols, outside),
                    "{rows}x{cols} {outside}"
                );
            }
        }
    }

    #[test]
    fn clear_range_clears_exactly_the_range() {
        let mut g = BitGrid::new(2, 150);
        g.fill_range(0, 0, 150);
        g.fill_range(1, 0, 150);
        g.clear_range(1, 60, 130);
        g.clear_range(0, 140, 999);
        g.clear_range(5, 0, 10);
        for col in 0..150 {
            assert_eq!(g.get(1, col), Some(!(60..130).contains(&col)), "{col}");
            assert_eq!(g.get(0, col), Some(col < 140), "{col}");
        }
    }

    #[test]
    fn padded_planes_read_outside_beyond_the_area() {
        for outside in [false, true] {
            let mut p = PaddedBits::new(5, 6, outside);
            assert!(p.set(0, 5, true));
            assert!(!p.set(-1, 0, true), "off the area");
            assert!(!p.set(5, 0, true), "off the area");
            assert!(p.get(0, 5));
            assert_eq!(p.get(-1, 0), outside);
            assert_eq!(p.get(0, 6), outside);
            assert_eq!(p.get(-100, 1000), outside, "beyond the margin too");
            assert_eq!(p.count_inside(), 1);
            for row in -15..20 {
                for col0 in -40..20 {
                    let w = p.window(row, col0, 7);
                    for k in 0..7i32 {
                        assert_eq!(w >> k & 1 == 1, p.get(row, col0 + k), "{row} {col0} {k}");
                    }
                }
            }
            for (r, c) in [(1, 2), (3, 0), (4, 5)] {
                p.set(r, c, true);
            }
            for top in -15..30 {
                for col0 in -40..20 {
                    for (width, rows) in [(7, 7), (9, 9), (21, 3)] {
                        let mut stack = [0u32; 9];
                        p.windows_down(top, col0, width, &mut stack[..rows]);
                        for (i, &w) in stack[..rows].iter().enumerate() {
                            assert_eq!(w, p.window(top - i as i32, col0, width), "{top} {col0}");
                        }
                    }
                }
            }
            p.clear();
            assert_eq!(p.count_inside(), 0);
            assert_eq!(p.get(-1, 0), outside);
        }
    }
}
