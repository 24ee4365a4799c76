//! Packed categorical grids: the wire form of ego-centric grids.
//!
//! A grid of `side x side` cells with `channels` binary channels (bit planes) is stored in
//! [`GRID_BYTES`] = 64 bytes. Cell (channel `c`, row `r`, column `k`) is bit
//! `n = (c * side + r) * side + k`, in byte `n / 8` at bit `n % 8` (least significant first).
//! Row 0 is the row furthest ahead (north, or forward in the body frame), column 0 its left end;
//! the vehicle's own cell is `(side / 2, side / 2)`. Bits past `side * side * channels` are zero,
//! so MAVLink 2's trailing-zero truncation keeps the frame short: the default 7 x 7 x 3 grid uses
//! 147 bits, 19 bytes.

use crate::error::MsgError;

/// Bytes available for a packed grid in one message.
pub const GRID_BYTES: usize = 64;
/// Bits available for a packed grid in one message.
pub const GRID_BITS: usize = GRID_BYTES * 8;
/// Largest grid side the dialect allows (odd, so the vehicle sits in the centre cell).
pub const MAX_GRID_SIDE: u8 = 21;
/// Largest number of channels.
pub const MAX_GRID_CHANNELS: u8 = 8;

/// A validated packed grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PackedGrid {
    side: u8,
    channels: u8,
    bits: [u8; GRID_BYTES],
}

impl PackedGrid {
    /// An empty grid; `None` unless `side` is odd in 1..=21, `channels` in 1..=8 and the cells fit.
    pub fn new(side: u8, channels: u8) -> Option<Self> {
        let fits = side % 2 == 1
            && side <= MAX_GRID_SIDE
            && (1..=MAX_GRID_CHANNELS).contains(&channels)
            && usize::from(side) * usize::from(side) * usize::from(channels) <= GRID_BITS;
        fits.then_some(Self {
            side,
            channels,
            bits: [0; GRID_BYTES],
        })
    }

    /// Validates the three wire fields of a grid inside message `message`.
    pub(crate) fn from_wire(
        message: &'static str,
        side_field: &'static str,
        side: u8,
        channels: u8,
        bits: [u8; GRID_BYTES],
    ) -> Result<Self, MsgError> {
        let mut grid = Self::new(side, channels).ok_or_else(|| MsgError::OutOfRange {
            message,
            field: side_field,
            value: format!("side {side}, channels {channels}"),
            allowed: "odd side 1..=21, channels 1..=8, side*side*channels <= 512",
        })?;
        let used = grid.cell_count();
        let first_free_byte = used.div_ceil(8);
        let partial_mask = match used % 8 {
            0 => 0,
            rem => !((1u8 << rem) - 1),
        };
        let stray_partial = used % 8 != 0 && bits[used / 8] & partial_mask != 0;
        if stray_partial || bits[first_free_byte..].iter().any(|&b| b != 0) {
            return Err(MsgError::TrailingData {
                message,
                field: "grid",
                from: used,
            });
        }
        grid.bits = bits;
        Ok(grid)
    }

    /// Side length in cells.
    pub fn side(&self) -> u8 {
        self.side
    }

    /// Number of channels.
    pub fn channels(&self) -> u8 {
        self.channels
    }

    /// `side * side * channels`.
    pub fn cell_count(&self) -> usize {
        usize::from(self.side) * usize::from(self.side) * usize::from(self.channels)
    }

    /// The 64 wire bytes.
    pub fn bytes(&self) -> &[u8; GRID_BYTES] {
        &self.bits
    }

    fn bit_index(&self, channel: usize, row: usize, col: usize) -> Option<usize> {
        let side = usize::from(self.side);
        (channel < usize::from(self.channels) && row < side && col < side)
            .then_some((channel * side + row) * side + col)
    }

    /// The cell's bit; `None` outside the grid.
    pub fn get(&self, channel: usize, row: usize, col: usize) -> Option<bool> {
        self.bit_index(channel, row, col)
            .map(|n| self.bits[n / 8] & (1 << (n % 8)) != 0)
    }

    /// Sets the cell's bit; returns `false` (and changes nothing) outside the grid.
    pub fn set(&mut self, channel: usize, row: usize, col: usize, value: bool) -> bool {
        let Some(n) = self.bit_index(channel, row, col) else {
            return false;
        };
        if value {
            self.bits[n / 8] |= 1 << (n % 8);
        } else {
            self.bits[n / 8] &= !(1 << (n % 8));
        }
        true
    }

    /// Writes the cells as 0.0/1.0 in bit order into `out[..cell_count()]`; returns how many were written
    /// (fewer if `out` is short).
    pub fn write_values(&self, out: &mut [f32]) -> usize {
        let count = self.cell_count().min(out.len());
        for (n, slot) in out[..count].iter_mut().enumerate() {
            *slot = f32::from(self.bits[n / 8] >> (n % 8) & 1);
        }
        count
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_limits() {
        assert!(PackedGrid::new(7, 3).is_some());
        assert!(PackedGrid::new(21, 1).is_some());
        assert!(PackedGrid::new(11, 4).is_some(), "484 bits fit");
        assert!(PackedGrid::new(13, 4).is_none(), "676 bits do not fit");
        assert!(
            PackedGrid::new(6, 3).is_none(),
            "even sides have no centre cell"
        );
        assert!(PackedGrid::new(7, 0).is_none());
        assert!(PackedGrid::new(0, 1).is_none());
    }

    #[test]
    fn bit_order_is_channel_row_column_lsb_first() {
        let mut g = PackedGrid::new(7, 3).unwrap();
        assert!(g.set(0, 0, 1, true));
        assert_eq!(g.bytes()[0], 0b10);
        assert!(g.set(2, 6, 6, true));
        // n = (2*7 + 6)*7 + 6 = 146 -> byte 18, bit 2
        assert_eq!(g.bytes()[18], 0b100);
        assert_eq!(g.get(2, 6, 6), Some(true));
        assert_eq!(g.get(1, 3, 3), Some(false));
        assert_eq!(g.get(3, 0, 0), None);
        assert!(!g.set(0, 7, 0, true));
        let mut values = [9.0; 147];
        assert_eq!(g.write_values(&mut values), 147);
        assert_eq!(values.iter().filter(|&&v| v == 1.0).count(), 2);
        assert_eq!(values[1], 1.0);
        assert_eq!(values[146], 1.0);
    }

    #[test]
    fn stray_bits_past_the_cells_are_rejected() {
        let mut bits = [0u8; GRID_BYTES];
        bits[18] = 0b1000; // bit 147: first bit past a 7x7x3 grid
        assert!(matches!(
            PackedGrid::from_wire("M", "grid_side", 7, 3, bits),
            Err(MsgError::TrailingData { from: 147, .. })
        ));
        bits[18] = 0;
        bits[40] = 1;
        assert!(PackedGrid::from_wire("M", "grid_side", 7, 3, bits).is_err());
        bits[40] = 0;
        bits[18] = 0b100;
        assert!(PackedGrid::from_wire("M", "grid_side", 7, 3, bits).is_ok());
    }
}
