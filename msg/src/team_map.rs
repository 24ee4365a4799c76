//! [`TeamMapBlock`]: a block of rows of the team's explored map, CP to UAV
//! (`HMAAC_TEAM_MAP`, `[net] share_team_map`). The bit layout is the dialect's (see the XML):
//! area cell `(row, col)` of the block is bit `(row - row_start) * area_cols + col`, least
//! significant bit first.

use crate::checks;
use crate::dialect::hmaac::HMAAC_TEAM_MAP_DATA;
use crate::error::MsgError;
use crate::ids::Target;

const NAME: &str = "HMAAC_TEAM_MAP";

/// Bytes of the `cells` field.
pub const TEAM_MAP_BYTES: usize = 224;
/// Most cells one block carries (`rows * area_cols`).
pub const TEAM_MAP_MAX_CELLS: usize = TEAM_MAP_BYTES * 8;
/// Largest area side the message describes.
pub const TEAM_MAP_MAX_SIDE: u16 = 1000;

/// One block of the team map; see the module doc. Built only through the checks
/// ([`TeamMapBlock::new`] or the wire conversion), so its fields always agree.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TeamMapBlock {
    /// The receiving UAV's companion computer, or [`Target::BROADCAST`].
    pub target: Target,
    /// Decision step it was sent at.
    pub step: u32,
    /// Episode counter.
    pub episode: u32,
    area_rows: u16,
    area_cols: u16,
    row_start: u16,
    rows: u8,
    cells: [u8; TEAM_MAP_BYTES],
}

impl TeamMapBlock {
    /// An empty block of `rows` rows from `row_start` of an `area_rows x area_cols` area, or the
    /// reason the shape is out of the dialect's range.
    pub fn new(
        target: Target,
        (step, episode): (u32, u32),
        (area_rows, area_cols): (u16, u16),
        row_start: u16,
        rows: u8,
    ) -> Result<Self, MsgError> {
        check_shape(area_rows, area_cols, row_start, rows)?;
        Ok(Self {
            target,
            step,
            episode,
            area_rows,
            area_cols,
            row_start,
            rows,
            cells: [0; TEAM_MAP_BYTES],
        })
    }

    /// Rows of the whole area.
    pub fn area_rows(&self) -> u16 {
        self.area_rows
    }
    /// Columns of the whole area.
    pub fn area_cols(&self) -> u16 {
        self.area_cols
    }
    /// First area row of the block.
    pub fn row_start(&self) -> u16 {
        self.row_start
    }
    /// Rows in the block.
    pub fn rows(&self) -> u8 {
        self.rows
    }

    /// The bit of area cell `(row, col)`; `false` outside the block.
    pub fn get(&self, row: u16, col: u16) -> bool {
        self.index(row, col)
            .is_some_and(|n| self.cells[n / 8] >> (n % 8) & 1 == 1)
    }

    /// Sets area cell `(row, col)`; `false` (nothing set) outside the block.
    pub fn set(&mut self, row: u16, col: u16) -> bool {
        let Some(n) = self.index(row, col) else {
            return false;
        };
        self.cells[n / 8] |= 1 << (n % 8);
        true
    }

    fn index(&self, row: u16, col: u16) -> Option<usize> {
        let inside = row >= self.row_start
            && usize::from(row) < usize::from(self.row_start) + usize::from(self.rows)
            && col < self.area_cols;
        inside.then(|| {
            usize::from(row - self.row_start) * usize::from(self.area_cols) + usize::from(col)
        })
    }

    /// Rows per block for an area `area_cols` wide: as many as fit in one message.
    pub fn rows_per_block(area_cols: u16) -> u8 {
        let fit = TEAM_MAP_MAX_CELLS / usize::from(area_cols.max(1));
        u8::try_from(fit.clamp(1, usize::from(u8::MAX))).unwrap_or(u8::MAX)
    }
}

fn check_shape(area_rows: u16, area_cols: u16, row_start: u16, rows: u8) -> Result<(), MsgError> {
    let side = |field, v: u16| {
        if (1..=TEAM_MAP_MAX_SIDE).contains(&v) {
            Ok(())
        } else {
            Err(checks::out_of_range(NAME, field, v, "1..=1000"))
        }
    };
    side("area_rows", area_rows)?;
    side("area_cols", area_cols)?;
    if row_start >= area_rows {
        return Err(checks::out_of_range(
            NAME,
            "row_start",
            row_start,
            "below area_rows",
        ));
    }
    let fits = rows >= 1
        && usize::from(row_start) + usize::from(rows) <= usize::from(area_rows)
        && usize::from(rows) * usize::from(area_cols) <= TEAM_MAP_MAX_CELLS;
    if !fits {
        return Err(checks::out_of_range(
            NAME,
            "rows",
            rows,
            "1..=255, row_start + rows <= area_rows, rows * area_cols <= 1792",
        ));
    }
    Ok(())
}

impl TryFrom<&HMAAC_TEAM_MAP_DATA> for TeamMapBlock {
    type Error = MsgError;

    fn try_from(w: &HMAAC_TEAM_MAP_DATA) -> Result<Self, MsgError> {
        check_shape(w.area_rows, w.area_cols, w.row_start, w.rows)?;
        let used = usize::from(w.rows) * usize::from(w.area_cols);
        let (full, rest) = (used / 8, used % 8);
        let stray_high = rest != 0 && w.cells[full] >> rest != 0;
        let first_free = full + usize::from(rest != 0);
        if stray_high || w.cells[first_free..].iter().any(|&b| b != 0) {
            return Err(MsgError::TrailingData {
                message: NAME,
                field: "cells",
                from: used,
            });
        }
        Ok(Self {
            target: Target {
                system: w.target_system,
                component: w.target_component,
            },
            step: w.step,
            episode: w.episode,
            area_rows: w.area_rows,
            area_cols: w.area_cols,
            row_start: w.row_start,
            rows: w.rows,
            cells: w.cells,
        })
    }
}

impl From<&TeamMapBlock> for HMAAC_TEAM_MAP_DATA {
    fn from(b: &TeamMapBlock) -> Self {
        Self {
            step: b.step,
            episode: b.episode,
            area_rows: b.area_rows,
            area_cols: b.area_cols,
            row_start: b.row_start,
            target_system: b.target.system,
            target_component: b.target.component,
            rows: b.rows,
            cells: b.cells,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block(area: (u16, u16), row_start: u16, rows: u8) -> Result<TeamMapBlock, MsgError> {
        TeamMapBlock::new(Target::BROADCAST, (3, 1), area, row_start, rows)
    }

    #[test]
    fn cells_round_trip_through_the_wire_form() {
        let mut b = block((20, 20), 0, 20).unwrap();
        assert!(b.set(0, 0) && b.set(19, 19) && b.set(7, 3));
        assert!(!b.set(20, 0) && !b.set(0, 20), "outside the block");
        let wire = HMAAC_TEAM_MAP_DATA::from(&b);
        // bit n = row * 20 + col, LSB first
        assert_eq!(wire.cells[0], 1);
        assert_eq!(wire.cells[(7 * 20 + 3) / 8], 1 << ((7 * 20 + 3) % 8));
        let back = TeamMapBlock::try_from(&wire).unwrap();
        assert_eq!(back, b);
        assert!(back.get(19, 19) && back.get(7, 3) && !back.get(7, 4));
    }

    #[test]
    fn shapes_outside_the_dialect_are_refused() {
        assert!(block((0, 20), 0, 1).is_err());
        assert!(block((20, 1001), 0, 1).is_err());
        assert!(block((20, 20), 20, 1).is_err(), "row_start past the area");
        assert!(block((20, 20), 15, 6).is_err(), "rows past the area");
        assert!(block((20, 20), 0, 0).is_err());
        assert!(block((1000, 1000), 0, 2).is_err(), "2000 cells do not fit");
        assert!(block((1000, 1000), 0, 1).is_ok());
        assert_eq!(TeamMapBlock::rows_per_block(20), 89);
        assert_eq!(TeamMapBlock::rows_per_block(1), 255);
        assert_eq!(TeamMapBlock::rows_per_block(1000), 1);
    }

    #[test]
    fn bits_past_the_cells_are_refused_on_receipt() {
        let b = block((3, 3), 0, 3).unwrap();
        let mut wire = HMAAC_TEAM_MAP_DATA::from(&b);
        wire.cells[1] = 0b10; // bit 9: past the 9 cells
        assert!(matches!(
            TeamMapBlock::try_from(&wire),
            Err(MsgError::TrailingData { from: 9, .. })
        ));
        wire.cells[1] = 0b1; // bit 8: the last cell
        assert!(TeamMapBlock::try_from(&wire).unwrap().get(2, 2));
        wire.cells[100] = 1;
        assert!(TeamMapBlock::try_from(&wire).is_err());
        let mut wire = HMAAC_TEAM_MAP_DATA::from(&b);
        wire.rows = 4;
        assert!(TeamMapBlock::try_from(&wire).is_err());
    }
}
