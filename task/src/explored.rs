//! [`ExploredMap`]: which cells of the area have been under a camera footprint.
//!
//! There is one per UAV (its *own* map, the observation's third channel, kept onboard) and one
//! for the team (what the reward pays for: +1 per cell the team explores first). Every cell of
//! the area counts, obstacles and buildings included: "explored" means "seen", and the onboard
//! can then keep its own map from the footprint centre alone ([`ExploredMap::mark_footprint`]),
//! without knowing the map.

use crate::bits::{BitSlot, PaddedBits};
use crate::grid::{Cell, GridSpec, footprint_cells};

/// A bit per area cell, set once the cell has been explored, with a running count.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExploredMap {
    bits: PaddedBits,
    count: u32,
}

impl ExploredMap {
    /// Nothing explored yet.
    pub fn new(spec: &GridSpec) -> Self {
        Self {
            bits: PaddedBits::new(spec.rows().into(), spec.cols().into(), true),
            count: 0,
        }
    }

    /// Whether `cell` has been explored (`false` outside the area).
    #[inline]
    pub fn is_explored(&self, cell: Cell) -> bool {
        self.bits.inside_get(cell.row, cell.col)
    }

    /// Marks `cell` explored; returns `true` if it was not before (`false` outside the area).
    #[inline]
    pub fn mark(&mut self, cell: Cell) -> bool {
        let new = self.bits.set(cell.row, cell.col, true);
        self.count += u32::from(new);
        new
    }

    /// Where `cell` is stored, `None` outside the area: found once for a cell marked in
    /// several maps of the same area ([`Self::mark_slot`]).
    #[inline]
    pub fn slot(&self, cell: Cell) -> Option<BitSlot> {
        self.bits.slot(cell.row, cell.col)
    }

    /// [`Self::mark`] of the cell at `slot`, from [`Self::slot`] on a map of the same area
    /// ([`Self::same_area`]).
    #[inline]
    pub fn mark_slot(&mut self, slot: BitSlot) -> bool {
        let new = self.bits.set_slot(slot);
        self.count += u32::from(new);
        new
    }

    /// Whether `other` covers the same area (its slots name the same cells).
    #[inline]
    pub fn same_area(&self, other: &ExploredMap) -> bool {
        self.bits.same_shape(&other.bits)
    }

    /// Marks the square footprint of `radius` cells around `center` (cells outside the area are
    /// skipped); returns how many cells were new.
    pub fn mark_footprint(&mut self, center: Cell, radius: u8) -> u32 {
        footprint_cells(center, radius)
            .map(|c| u32::from(self.mark(c)))
            .sum()
    }

    /// Number of explored cells.
    #[inline]
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Marks every cell `other` has explored (a map of the same area); returns how many were
    /// new to this one, 0 when the areas differ.
    pub fn merge(&mut self, other: &ExploredMap) -> u32 {
        if !self.bits.or_assign(&other.bits) {
            return 0;
        }
        let before = self.count;
        self.count = self.bits.count_inside();
        self.count - before
    }

    /// Forgets everything (a new episode).
    pub fn clear(&mut self) {
        self.bits.clear();
        self.count = 0;
    }

    /// The bit plane, for windows ([`PaddedBits::window`]); off the area it reads as explored
    /// (nothing to find there).
    #[inline]
    pub fn bits(&self) -> &PaddedBits {
        &self.bits
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slot_marks_and_counts_as_mark_in_every_map_of_the_area() {
        let spec = GridSpec::DEFAULT;
        let (mut own, mut team, mut plain) = (
            ExploredMap::new(&spec),
            ExploredMap::new(&spec),
            ExploredMap::new(&spec),
        );
        assert!(own.same_area(&team));
        assert!(!own.same_area(&ExploredMap::new(&GridSpec::new(20, 21, 5.0).unwrap())));
        assert_eq!(own.slot(Cell::new(20, 0)), None, "outside the area");
        for cell in [
            Cell::new(0, 0),
            Cell::new(3, 19),
            Cell::new(0, 0),
            Cell::new(19, 19),
        ] {
            let slot = own.slot(cell).unwrap();
            let new = plain.mark(cell);
            assert_eq!(own.mark_slot(slot), new);
            assert_eq!(team.mark_slot(slot), new);
        }
        assert_eq!((own.count(), team.count()), (3, 3));
        assert_eq!(own, plain);
        assert_eq!(team, plain);
    }

    #[test]
    fn marking_counts_each_cell_once() {
        let spec = GridSpec::DEFAULT;
        let mut map = ExploredMap::new(&spec);
        assert!(map.mark(Cell::new(0, 0)));
        assert!(!map.mark(Cell::new(0, 0)));
        assert!(!map.mark(Cell::new(20, 0)), "outside the area");
        assert_eq!(map.count(), 1);
        // A 3x3 footprint in the corner: 4 cells inside, one of them already explored.
        assert_eq!(map.mark_footprint(Cell::new(0, 0), 1), 3);
        assert_eq!(map.count(), 4);
        assert_eq!(map.mark_footprint(Cell::new(0, 0), 1), 0);
        assert!(map.is_explored(Cell::new(1, 1)));
        assert!(!map.is_explored(Cell::new(2, 2)));
        let mut other = ExploredMap::new(&spec);
        other.mark(Cell::new(5, 5));
        other.mark(Cell::new(0, 0));
        assert_eq!(map.merge(&other), 1);
        assert_eq!(map.count(), 5);
        assert!(map.is_explored(Cell::new(5, 5)));
        let elsewhere = ExploredMap::new(&GridSpec::new(4, 4, 5.0).unwrap());
        assert_eq!(map.merge(&elsewhere), 0, "another area");
        map.clear();
        assert_eq!(map.count(), 0);
        assert!(!map.is_explored(Cell::new(0, 0)));
    }
}
