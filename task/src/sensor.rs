//! [`EgoReading`]: what a UAV senses around itself each step, the stand-in for AirSim's depth
//! sensing. The simulator makes it from the true world; on the wire it is an `HMAAC_EGO_GRID`
//! ([`msg::sitl_to_onboard::EgoGrid`]); the observation builder cuts the observation grid from
//! it.
//!
//! A reading is always **world-aligned** (frame `LocalNed`) and centred on the UAV's cell: row 0
//! is the northernmost row, column 0 the westernmost, the UAV's cell is `(side / 2, side / 2)`,
//! exactly the [`msg::grid`] convention. Channel 0 holds static obstacles and buildings, and
//! every cell outside the area (the geofence reads as a wall); channel 1 the cells holding
//! other vehicles within the sensing range. A body-frame observation is rotated out of it by the
//! builder, with one heading for all channels, so its reading is larger than the grid
//! ([`crate::config::ObservationConfig::reading_side`]).

use msg::grid::{MAX_GRID_SIDE, PackedGrid};
use msg::ids::{Target, VehicleId};
use msg::sitl_to_onboard::{EgoGrid, GridFrame};

use crate::grid::{Cell, GridMap};

/// Channels of a reading: obstacles, vehicles.
pub const READING_CHANNELS: u8 = 2;
/// Channel index of static obstacles and buildings.
pub const CHANNEL_OBSTACLES: usize = 0;
/// Channel index of other vehicles.
pub const CHANNEL_VEHICLES: usize = 1;
/// Largest cell index an ego grid carries (`center_north`, `center_east`).
pub const MAX_WIRE_CELL: i32 = 1000;

const MAX_SIDE: usize = MAX_GRID_SIDE as usize;

/// Why a reading could not be converted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SensorError {
    /// Readings are world-aligned; a body-frame ego grid cannot be used.
    #[error("ego grid is in the body frame; readings must be world-aligned (LOCAL_NED)")]
    BodyFrame,
    /// The ego grid does not have the two reading channels.
    #[error("ego grid has {0} channels; a reading has 2 (obstacles, vehicles)")]
    Channels(u8),
    /// The reading does not fit one ego grid message.
    #[error("reading side {0} with 2 channels does not fit one ego grid")]
    TooLarge(u8),
    /// The centre cell is outside the wire range.
    #[error("centre cell ({0}, {1}) is outside -1000..=1000")]
    CenterOutOfRange(i32, i32),
}

/// Addressing of an ego grid message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EgoGridHeader {
    /// The UAV's companion computer.
    pub target: Target,
    /// Step the reading was sensed at.
    pub step: u32,
    /// Simulator time since boot, ms.
    pub time_boot_ms: u32,
    /// The sensed vehicle.
    pub vehicle: VehicleId,
}

/// A world-aligned sensor reading of odd side up to 21 around a centre cell.
///
/// Rows are stored as bit masks (bit `k` of row `r` is grid cell `(r, k)`), so cutting a grid
/// out of it is a shift per row. Every bit outside the `side x side` square (columns `side..`,
/// rows `side..`) is always 0, so the row arrays can be copied whole.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EgoReading {
    side: u8,
    center: Cell,
    obstacles: [u32; MAX_SIDE],
    vehicles: [u32; MAX_SIDE],
}

impl EgoReading {
    /// An empty reading; `None` unless `side` is odd in `1..=21`.
    #[inline]
    pub fn empty(side: u8, center: Cell) -> Option<Self> {
        (side % 2 == 1 && side <= MAX_GRID_SIDE).then_some(Self {
            side,
            center,
            obstacles: [0; MAX_SIDE],
            vehicles: [0; MAX_SIDE],
        })
    }

    /// The obstacle channel sensed from the true map (cells outside the area read as blocked),
    /// with no vehicles yet; `None` unless `side` is odd in `1..=21`.
    pub fn sense(map: &GridMap, center: Cell, side: u8) -> Option<Self> {
        let mut reading = Self::empty(side, center)?;
        reading.resense(map, center);
        Some(reading)
    }

    /// Senses again in place, at a new centre: the obstacle channel from `map`, the vehicle
    /// channel cleared (what the simulator does every step, without moving 176 bytes around).
    #[inline]
    pub fn resense(&mut self, map: &GridMap, center: Cell) {
        self.center = center;
        let side = usize::from(self.side);
        let h = i32::from(self.side / 2);
        map.blocked().windows_down(
            center.row.saturating_add(h),
            center.col.saturating_sub(h),
            side as u32,
            &mut self.obstacles[..side],
        );
        // the whole array (rows past the side are 0 anyway): a fixed-size store, no memset call
        self.vehicles = [0; MAX_SIDE];
    }

    /// Clears the vehicle channel, keeping the obstacle channel and the centre: sensing again
    /// at the same centre of the same map (the obstacle rows would come out the same).
    #[inline]
    pub fn clear_vehicles(&mut self) {
        self.vehicles = [0; MAX_SIDE];
    }

    /// Side in cells.
    #[inline]
    pub fn side(&self) -> u8 {
        self.side
    }

    /// Half the side: the UAV's row and column in the reading.
    #[inline]
    pub fn half(&self) -> u8 {
        self.side / 2
    }

    /// The area cell the reading is centred on.
    #[inline]
    pub fn center(&self) -> Cell {
        self.center
    }

    /// Grid (row, column) of the cell `dn` north and `de` east of the centre.
    #[inline]
    fn slot(&self, dn: i32, de: i32) -> Option<(usize, u32)> {
        let h = i32::from(self.half());
        let (r, k) = (h - dn, h + de);
        let side = i32::from(self.side);
        ((0..side).contains(&r) && (0..side).contains(&k)).then_some((r as usize, k as u32))
    }

    /// Whether the cell `dn` north, `de` east of the centre is blocked; `None` outside the reading.
    #[inline]
    pub fn obstacle_at(&self, dn: i32, de: i32) -> Option<bool> {
        self.slot(dn, de)
            .map(|(r, k)| self.obstacles[r] >> k & 1 == 1)
    }

    /// Whether the cell `dn` north, `de` east of the centre holds another vehicle; `None` outside.
    #[inline]
    pub fn vehicle_at(&self, dn: i32, de: i32) -> Option<bool> {
        self.slot(dn, de)
            .map(|(r, k)| self.vehicles[r] >> k & 1 == 1)
    }

    /// Sets the obstacle bit at an offset; `false` outside the reading.
    pub fn set_obstacle_at(&mut self, dn: i32, de: i32, value: bool) -> bool {
        let Some((r, k)) = self.slot(dn, de) else {
            return false;
        };
        set_bit(&mut self.obstacles[r], k, value);
        true
    }

    /// Sets the vehicle bit at an offset; `false` outside the reading.
    #[inline]
    pub fn set_vehicle_at(&mut self, dn: i32, de: i32, value: bool) -> bool {
        let Some((r, k)) = self.slot(dn, de) else {
            return false;
        };
        set_bit(&mut self.vehicles[r], k, value);
        true
    }

    /// Marks another vehicle in area cell `cell`; `false` if the cell is outside the reading.
    #[inline]
    pub fn mark_vehicle(&mut self, cell: Cell) -> bool {
        self.set_vehicle_at(cell.row - self.center.row, cell.col - self.center.col, true)
    }

    /// Row `r` of the obstacle channel as a mask (bit `k` = column `k`); 0 past the side.
    #[inline]
    pub fn obstacle_row(&self, r: usize) -> u32 {
        if r < usize::from(self.side) {
            self.obstacles[r]
        } else {
            0
        }
    }

    /// The obstacle channel's rows as the whole array (rows and columns past the side are 0).
    #[inline]
    pub(crate) fn obstacle_array(&self) -> &[u32; MAX_SIDE] {
        &self.obstacles
    }

    /// The vehicle channel's rows as the whole array (rows and columns past the side are 0).
    #[inline]
    pub(crate) fn vehicle_array(&self) -> &[u32; MAX_SIDE] {
        &self.vehicles
    }

    /// Row `r` of the vehicle channel as a mask; 0 past the side.
    #[inline]
    pub fn vehicle_row(&self, r: usize) -> u32 {
        if r < usize::from(self.side) {
            self.vehicles[r]
        } else {
            0
        }
    }

    /// The `HMAAC_EGO_GRID` form (frame `LocalNed`, 2 channels).
    pub fn to_wire(&self, header: EgoGridHeader) -> Result<EgoGrid, SensorError> {
        let (n, e) = (self.center.row, self.center.col);
        let range = -MAX_WIRE_CELL..=MAX_WIRE_CELL;
        if !range.contains(&n) || !range.contains(&e) {
            return Err(SensorError::CenterOutOfRange(n, e));
        }
        let mut grid =
            PackedGrid::new(self.side, READING_CHANNELS).ok_or(SensorError::TooLarge(self.side))?;
        let side = usize::from(self.side);
        for r in 0..side {
            for (channel, row) in [
                (CHANNEL_OBSTACLES, self.obstacles[r]),
                (CHANNEL_VEHICLES, self.vehicles[r]),
            ] {
                let mut bits = row;
                while bits != 0 {
                    let k = bits.trailing_zeros() as usize;
                    grid.set(channel, r, k, true);
                    bits &= bits - 1;
                }
            }
        }
        Ok(EgoGrid {
            target: header.target,
            step: header.step,
            time_boot_ms: header.time_boot_ms,
            vehicle: header.vehicle,
            center_cell: (n as i16, e as i16),
            frame: GridFrame::LocalNed,
            grid,
        })
    }

    /// A reading from a received `HMAAC_EGO_GRID` (which `msg` has already range-checked).
    pub fn from_wire(ego: &EgoGrid) -> Result<Self, SensorError> {
        if ego.frame != GridFrame::LocalNed {
            return Err(SensorError::BodyFrame);
        }
        if ego.grid.channels() != READING_CHANNELS {
            return Err(SensorError::Channels(ego.grid.channels()));
        }
        let center = Cell::new(ego.center_cell.0.into(), ego.center_cell.1.into());
        let side = ego.grid.side();
        // A PackedGrid side is always odd and at most 21.
        let mut reading = Self::empty(side, center).ok_or(SensorError::TooLarge(side))?;
        let side = usize::from(side);
        for r in 0..side {
            for k in 0..side {
                let bit = |c| u32::from(ego.grid.get(c, r, k).unwrap_or(false)) << k;
                reading.obstacles[r] |= bit(CHANNEL_OBSTACLES);
                reading.vehicles[r] |= bit(CHANNEL_VEHICLES);
            }
        }
        Ok(reading)
    }
}

fn set_bit(row: &mut u32, k: u32, value: bool) {
    if value {
        *row |= 1 << k;
    } else {
        *row &= !(1 << k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{CellKind, GridSpec};

    fn header() -> EgoGridHeader {
        let vehicle = VehicleId::new(2).unwrap();
        EgoGridHeader {
            target: Target::onboard(vehicle),
            step: 9,
            time_boot_ms: 9_000,
            vehicle,
        }
    }

    #[test]
    fn sensing_reads_the_map_and_the_edge_as_walls() {
        let mut map = GridMap::new(GridSpec::DEFAULT);
        map.set(Cell::new(2, 1), CellKind::Obstacle); // 1 north, 1 east of (1, 0)
        let reading = EgoReading::sense(&map, Cell::new(1, 0), 7).unwrap();
        assert_eq!(reading.obstacle_at(1, 1), Some(true));
        assert_eq!(reading.obstacle_at(0, 0), Some(false));
        assert_eq!(reading.obstacle_at(0, -1), Some(true), "west of the area");
        assert_eq!(reading.obstacle_at(-2, 0), Some(true), "south of the area");
        assert_eq!(reading.obstacle_at(-1, 0), Some(false), "row 0 is inside");
        assert_eq!(reading.obstacle_at(4, 0), None, "outside the reading");
        // Grid row 0 is the northernmost: offset dn = 3.
        assert_eq!(
            reading.obstacle_row(0),
            0b111,
            "three western columns are off the area"
        );
    }

    #[test]
    fn vehicles_are_marked_by_cell() {
        let mut reading = EgoReading::empty(7, Cell::new(10, 10)).unwrap();
        assert!(reading.mark_vehicle(Cell::new(12, 9)));
        assert!(
            !reading.mark_vehicle(Cell::new(14, 10)),
            "4 cells away, outside a 7-grid"
        );
        assert_eq!(reading.vehicle_at(2, -1), Some(true));
        assert_eq!(reading.vehicle_row(1), 1 << 2);
    }

    #[test]
    fn wire_round_trip() {
        let mut map = GridMap::new(GridSpec::DEFAULT);
        map.set(Cell::new(5, 6), CellKind::Building);
        let mut reading = EgoReading::sense(&map, Cell::new(4, 4), 9).unwrap();
        reading.mark_vehicle(Cell::new(3, 7));
        let wire = reading.to_wire(header()).unwrap();
        assert_eq!(wire.frame, GridFrame::LocalNed);
        assert_eq!(wire.center_cell, (4, 4));
        // Building 1 north, 2 east: grid row 4 - 1 = 3, column 4 + 2 = 6.
        assert_eq!(wire.grid.get(CHANNEL_OBSTACLES, 3, 6), Some(true));
        assert_eq!(wire.grid.get(CHANNEL_VEHICLES, 5, 7), Some(true));
        assert_eq!(EgoReading::from_wire(&wire).unwrap(), reading);

        let mut body = wire.clone();
        body.frame = GridFrame::Body;
        assert_eq!(EgoReading::from_wire(&body), Err(SensorError::BodyFrame));
        let far = EgoReading::empty(7, Cell::new(1001, 0)).unwrap();
        assert_eq!(
            far.to_wire(header()),
            Err(SensorError::CenterOutOfRange(1001, 0))
        );
        let big = EgoReading::empty(21, Cell::new(0, 0)).unwrap();
        assert_eq!(big.to_wire(header()), Err(SensorError::TooLarge(21)));
    }
}
