//! The observation `o_i`: its layout (documented here and only here) and its builder.
//!
//! # Layout version 2
//!
//! The flat vector (what the actor reads) has [`ObservationLayout::len`] `= 8 + side^2 * C`
//! `f32` values (155 by default, 57 for the obstacle-only variant):
//!
//! | index | value | range |
//! |---|---|---|
//! | 0 | `north_norm = 2 * north_m / (rows * cell_m) - 1` | `-1..=1` inside the area, clamped to `-4..=4` |
//! | 1 | `east_norm = 2 * east_m / (cols * cell_m) - 1` | same |
//! | 2 | `cos(heading)` | `-1..=1` |
//! | 3 | `sin(heading)` (heading from north, clockwise positive) | `-1..=1` |
//! | 4 | velocity along the action's first axis / `action.max_speed_m_s`: `v_north` in the world frame, `v_forward` in the body frame | `-1..=1` within the speed limit, clamped to `-2..=2` |
//! | 5 | the same along the second axis: `v_east`, or `v_right` in the body frame | same |
//! | 6 | `cell_north = 2 * (north_m - south edge) / cell_m - 1`: where in the grid's centre cell (the reading's centre) the UAV is, south edge -1, north edge +1 | `-1..=1` when the position lies in that cell, clamped to `-2..=2` |
//! | 7 | `cell_east = 2 * (east_m - west edge) / cell_m - 1`: west edge -1, east edge +1 | same |
//! | `8 + (c * side + r) * side + k` | grid cell (channel `c`, row `r`, column `k`) as 0.0 / 1.0 | `{0, 1}` |
//!
//! Layout 1 had only the first four terms. With velocity and the position inside the cell the
//! observation holds what decides the next step's collision (the acceleration bound makes the
//! velocity carry over between steps, and how far the cell edge is decides whether a push
//! reaches the neighbour); without them a critic sees the same observation and action end in a
//! collision or not by chance, and learns a flat value around the obstacle.
//!
//! The grid is `side x side` (default 7) cells centred on the UAV's cell, which is
//! `(side / 2, side / 2)`. Its channels `c`:
//!
//! - `"full"` (default, C = 3): 0 static obstacles and buildings, 1 other vehicles sensed within
//!   `vehicle_range_cells`, 2 cells explored in *this UAV's own* map (with `[net]
//!   share_team_map`, the map the builder is given is the UAV's *known* map instead: its own
//!   merged with the CP's team map of the episode, [`crate::team_context`]; the layout is the
//!   same);
//! - `"obstacles_only"` (the paper's grid, C = 1): 0 static obstacles and buildings.
//!
//! Cells outside the area read as obstacle 1 and explored 1 (nothing to find, do not go), and
//! vehicle 0. Orientation, by `frame`:
//!
//! - `"world"` (default): row 0 is the northernmost row, column 0 the westernmost; cell
//!   `(r, k)` is the area cell `(center.row + side/2 - r, center.col + k - side/2)`.
//! - `"body"`: row 0 is the furthest ahead, column 0 the furthest left. Cell `(r, k)` is the
//!   body offset `f = side/2 - r` forward, `s = k - side/2` right; it shows the area cell at the
//!   rounded NED offset `dn = round(f cos(psi) - s sin(psi))`, `de = round(f sin(psi) +
//!   s cos(psi))` (nearest-neighbour rotation; at multiples of 90 degrees a permutation).
//!
//! The wire form ([`msg::onboard_to_ground::Observation`], `HMAAC_OBSERVATION` layout 2) carries
//! the same thing: `scalars` = indices 0..8, `grid` = a [`PackedGrid`] whose bit order,
//! `(c * side + r) * side + k`, is the vector's grid order, so
//! `Observation::write_vector` gives back exactly the vector [`ObservationBuilder::write`] writes
//! (tested below). The body/world variant is not on the wire; both ends read it from config.
//!
//! # Inputs
//!
//! [`ObservationInput`]: the UAV's position and heading (its own estimate onboard, the truth in
//! the simulator), its latest [`EgoReading`] (channels 0 and 1 come from it, and the grid is
//! centred on the reading's centre cell) and its own [`ExploredMap`] (channel 2). Non-finite
//! positions and headings do not panic: a NaN position term becomes 0, a non-finite heading
//! counts as 0. Cells a too-small reading does not cover read as obstacle 1, vehicle 0.

use msg::grid::{MAX_GRID_SIDE, PackedGrid};
use msg::ids::{Target, VehicleId};
use msg::onboard_to_ground::Observation;

use crate::bits::low_mask;
use crate::config::{Frame, GridChannels, ObservationConfig, TaskConfig};
use crate::explored::ExploredMap;
use crate::grid::{GridSpec, floor_to_i32};
use crate::sensor::EgoReading;

/// `HMAAC_OBSERVATION.layout` of the layout documented above.
pub const LAYOUT_VERSION: u8 = 2;
/// Number of continuous terms before the grid.
pub const SCALARS: usize = 8;
/// Index of `north_norm`.
pub const SCALAR_NORTH: usize = 0;
/// Index of `east_norm`.
pub const SCALAR_EAST: usize = 1;
/// Index of `cos(heading)`.
pub const SCALAR_COS_HEADING: usize = 2;
/// Index of `sin(heading)`.
pub const SCALAR_SIN_HEADING: usize = 3;
/// Index of the velocity along the action's first axis (north, or forward in the body frame).
pub const SCALAR_VELOCITY_0: usize = 4;
/// Index of the velocity along the action's second axis (east, or right in the body frame).
pub const SCALAR_VELOCITY_1: usize = 5;
/// Index of `cell_north`, the position inside the cell along north.
pub const SCALAR_CELL_NORTH: usize = 6;
/// Index of `cell_east`, the position inside the cell along east.
pub const SCALAR_CELL_EAST: usize = 7;
/// Bound of the velocity terms (twice the speed of a unit action).
pub const VELOCITY_BOUND: f32 = 2.0;
/// Bound of the position-in-cell terms (a position up to half a cell outside the grid's centre
/// cell, e.g. a stale reading).
pub const CELL_OFFSET_BOUND: f32 = 2.0;
/// Grid channel of static obstacles and buildings.
pub const CHANNEL_OBSTACLES: usize = 0;
/// Grid channel of other vehicles (full variant only).
pub const CHANNEL_VEHICLES: usize = 1;
/// Grid channel of the UAV's own explored map (full variant only).
pub const CHANNEL_EXPLORED: usize = 2;

const MAX_SIDE: usize = MAX_GRID_SIDE as usize;
/// Grid channel of the coarse own explored map (`full_coarse` only).
pub const CHANNEL_COARSE: usize = 3;
/// Side, in area cells, of the block one coarse cell stands for.
pub const COARSE_BLOCK_CELLS: i32 = 3;

const MAX_CHANNELS: usize = 4;

/// The shape of the observation for one config (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObservationLayout {
    side: u8,
    channels: GridChannels,
    frame: Frame,
}

impl ObservationLayout {
    /// The layout of a validated observation config.
    pub fn new(config: &ObservationConfig) -> Self {
        Self {
            side: config.grid_side,
            channels: config.channels,
            frame: config.frame,
        }
    }

    /// Grid side.
    pub fn side(&self) -> u8 {
        self.side
    }

    /// Channel variant.
    pub fn channels(&self) -> GridChannels {
        self.channels
    }

    /// Number of grid channels (3 or 1).
    pub fn channel_count(&self) -> usize {
        self.channels.count().into()
    }

    /// Grid orientation.
    pub fn frame(&self) -> Frame {
        self.frame
    }

    /// Number of grid cells, `side^2 * channels`.
    pub fn grid_cells(&self) -> usize {
        usize::from(self.side).pow(2) * self.channel_count()
    }

    /// Length of the flat vector, `8 + grid_cells`.
    pub fn len(&self) -> usize {
        SCALARS + self.grid_cells()
    }

    /// Always `false`: there are always the eight scalars.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Index in the flat vector of grid cell (`channel`, `row`, `col`); `None` outside the grid.
    pub fn grid_index(&self, channel: usize, row: usize, col: usize) -> Option<usize> {
        let side = usize::from(self.side);
        (channel < self.channel_count() && row < side && col < side)
            .then(|| SCALARS + (channel * side + row) * side + col)
    }
}

/// Everything the observation is made from.
#[derive(Debug, Clone, Copy)]
pub struct ObservationInput<'a> {
    /// Horizontal position, local NED `[north_m, east_m]`.
    pub position_ne_m: [f64; 2],
    /// Horizontal velocity, local NED `[v_north_m_s, v_east_m_s]`.
    pub velocity_ne_m_s: [f64; 2],
    /// Heading, rad from north, clockwise positive.
    pub heading_rad: f64,
    /// The latest world-aligned sensor reading (obstacles, other vehicles).
    pub reading: &'a EgoReading,
    /// This UAV's own explored map.
    pub own_map: &'a ExploredMap,
}

/// Addressing of an observation message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObservationHeader {
    /// The Coordination Point.
    pub target: Target,
    /// Decision step inside the episode.
    pub step: u32,
    /// Episode counter.
    pub episode: u32,
    /// The observing vehicle.
    pub vehicle: VehicleId,
}

/// The observation grid as bit rows: bit `k` of `row(c, r)` is cell (`c`, `r`, `k`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObservationGrid {
    side: u8,
    channels: u8,
    rows: [[u32; MAX_SIDE]; MAX_CHANNELS],
}

impl ObservationGrid {
    /// Grid side.
    pub fn side(&self) -> u8 {
        self.side
    }

    /// Number of channels.
    pub fn channels(&self) -> u8 {
        self.channels
    }

    /// Row `r` of channel `c` as a mask; 0 outside the grid.
    pub fn row(&self, channel: usize, row: usize) -> u32 {
        if channel < usize::from(self.channels) && row < usize::from(self.side) {
            self.rows[channel][row]
        } else {
            0
        }
    }

    /// One cell; `None` outside the grid.
    pub fn get(&self, channel: usize, row: usize, col: usize) -> Option<bool> {
        (channel < usize::from(self.channels)
            && row < usize::from(self.side)
            && col < usize::from(self.side))
        .then(|| self.rows[channel][row] >> col & 1 == 1)
    }

    /// The wire form of the grid.
    pub fn to_packed(&self) -> PackedGrid {
        // The layout was validated to fit one packed grid; an empty 1x1 grid is the fallback
        // for a hand-built layout that does not.
        let mut grid = PackedGrid::new(self.side, self.channels)
            .or_else(|| PackedGrid::new(1, 1))
            .expect("a 1x1 grid always fits");
        for c in 0..usize::from(self.channels) {
            for r in 0..usize::from(self.side) {
                let mut bits = self.rows[c][r];
                while bits != 0 {
                    grid.set(c, r, bits.trailing_zeros() as usize, true);
                    bits &= bits - 1;
                }
            }
        }
        grid
    }
}

/// Why an observation could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("observation buffer holds {got} values; the layout needs {need}")]
pub struct BufferTooShort {
    /// Values the layout needs.
    pub need: usize,
    /// Values the buffer holds.
    pub got: usize,
}

/// Builds observations for one task config. Cheap to copy; allocation-free except
/// [`Self::wire`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservationBuilder {
    layout: ObservationLayout,
    spec: GridSpec,
    /// m/s of a unit velocity term (`action.max_speed_m_s`; 0 gives zero terms).
    speed_unit_m_s: f64,
}

impl ObservationBuilder {
    /// A builder for `config`.
    pub fn new(config: &TaskConfig) -> Self {
        Self {
            layout: config.observation_layout(),
            spec: config.area,
            speed_unit_m_s: config.action.max_speed_m_s,
        }
    }

    /// The layout it builds.
    pub fn layout(&self) -> &ObservationLayout {
        &self.layout
    }

    /// The eight continuous terms.
    ///
    /// Always inlined, so that [`Self::write`] stores them straight into the vector (returned
    /// through memory, the eight 4-byte stores and the copy's 16-byte loads of them would stall
    /// on store forwarding).
    #[inline(always)]
    pub fn scalars(&self, input: &ObservationInput<'_>) -> [f32; SCALARS] {
        let [north, east] = self.spec.normalized(input.position_ne_m);
        let (sin, cos) = sin_cos(finite_or_zero(input.heading_rad));
        let [vn, ve] = input.velocity_ne_m_s.map(finite_or_zero);
        let (v0, v1) = match self.layout.frame {
            Frame::World => (vn, ve),
            // Forward and right of the heading (the inverse of the action's body rotation).
            Frame::Body => (vn * cos + ve * sin, -vn * sin + ve * cos),
        };
        let unit = |v: f64| {
            if self.speed_unit_m_s > 0.0 {
                ((v / self.speed_unit_m_s) as f32).clamp(-VELOCITY_BOUND, VELOCITY_BOUND)
            } else {
                0.0
            }
        };
        // Relative to the cell the grid is centred on (the reading's), so the offset and the
        // grid agree even when a position estimate lies just across the cell's edge.
        let cell_m = self.spec.cell_m();
        let [south, west] = self.spec.cell_origin(input.reading.center());
        let in_cell = |x: f64, edge: f64| {
            ((2.0 * (finite_or_zero(x) - edge) / cell_m - 1.0) as f32)
                .clamp(-CELL_OFFSET_BOUND, CELL_OFFSET_BOUND)
        };
        [
            north,
            east,
            cos as f32,
            sin as f32,
            unit(v0),
            unit(v1),
            in_cell(input.position_ne_m[0], south),
            in_cell(input.position_ne_m[1], west),
        ]
    }

    /// The grid, as bit rows.
    pub fn grid(&self, input: &ObservationInput<'_>) -> ObservationGrid {
        let mut grid = ObservationGrid {
            side: 0,
            channels: 0,
            rows: [[0; MAX_SIDE]; MAX_CHANNELS],
        };
        self.fill_grid(input, &mut grid);
        grid
    }

    /// Overwrites `grid` with the grid of `input` (every row the layout uses).
    fn fill_grid(&self, input: &ObservationInput<'_>, grid: &mut ObservationGrid) {
        grid.side = self.layout.side;
        grid.channels = self.layout.channels.count();
        let full = usize::from(grid.channels) > CHANNEL_EXPLORED;
        match self.layout.frame {
            Frame::World => self.world_grid(input, full, grid),
            Frame::Body => self.body_grid(input, full, grid),
        }
        if usize::from(grid.channels) > CHANNEL_COARSE {
            self.coarse_grid(input, grid);
        }
    }

    /// Channel 3: grid cell `(r, k)` stands for the `B x B` block of area cells (`B =`
    /// [`COARSE_BLOCK_CELLS`]) centred `B` times the cell's offset away from the centre cell
    /// (rotated like the fine grid in the body frame); it reads 1 when most of the block's cells
    /// are explored in the UAV's own map (cells off the area count as explored).
    fn coarse_grid(&self, input: &ObservationInput<'_>, grid: &mut ObservationGrid) {
        let side = usize::from(self.layout.side);
        let h = (side / 2) as i32;
        let center = input.reading.center();
        let explored = input.own_map.bits();
        let (sin, cos) = sin_cos(finite_or_zero(input.heading_rad));
        let b = COARSE_BLOCK_CELLS;
        let half = b / 2;
        let need = (b * b) / 2 + 1;
        for r in 0..side {
            let mut row = 0u32;
            for k in 0..side {
                let (f, s) = (h - r as i32, k as i32 - h);
                let (dn, de) = match self.layout.frame {
                    Frame::World => (f, s),
                    Frame::Body => {
                        let (f, s) = (f64::from(f), f64::from(s));
                        (
                            round_to_i32(f * cos - s * sin),
                            round_to_i32(f * sin + s * cos),
                        )
                    }
                };
                let c = center.offset(dn * b, de * b);
                let mut seen = 0;
                for i in -half..=half {
                    let bits = explored.window(
                        c.row.saturating_add(i),
                        c.col.saturating_sub(half),
                        b as u32,
                    );
                    seen += bits.count_ones() as i32;
                }
                row |= u32::from(seen >= need) << k;
            }
            grid.rows[CHANNEL_COARSE][r] = row;
        }
    }

    fn world_grid(&self, input: &ObservationInput<'_>, full: bool, grid: &mut ObservationGrid) {
        let side = u32::from(self.layout.side);
        let h = (side / 2) as i32;
        let reading = input.reading;
        let center = reading.center();
        if full {
            // Grid row r is `h - r` rows north of the centre, as the explored map is read.
            let rows = &mut grid.rows[CHANNEL_EXPLORED][..side as usize];
            input.own_map.bits().windows_down(
                center.row.saturating_add(h),
                center.col.saturating_sub(h),
                side,
                rows,
            );
        }
        if reading.side() == self.layout.side {
            // The reading is the grid (the world frame's default): its rows as they are, whole
            // arrays (everything past the side is 0 in both).
            grid.rows[CHANNEL_OBSTACLES] = *reading.obstacle_array();
            if full {
                grid.rows[CHANNEL_VEHICLES] = *reading.vehicle_array();
            }
            return;
        }
        let hr = i32::from(reading.half());
        let reading_side = u32::from(reading.side());
        for r in 0..side as usize {
            // Grid row r is `h - r` rows north of the centre: reading row `hr - (h - r)`.
            let rr = hr - h + r as i32;
            let in_reading = (0..reading_side as i32).contains(&rr);
            let col0 = hr - h;
            let obstacles = in_reading.then(|| reading.obstacle_row(rr as usize));
            grid.rows[CHANNEL_OBSTACLES][r] = window32(obstacles, reading_side, col0, side, true);
            if full {
                let vehicles = in_reading.then(|| reading.vehicle_row(rr as usize));
                grid.rows[CHANNEL_VEHICLES][r] =
                    window32(vehicles, reading_side, col0, side, false);
            }
        }
    }

    fn body_grid(&self, input: &ObservationInput<'_>, full: bool, grid: &mut ObservationGrid) {
        let side = usize::from(self.layout.side);
        let h = (side / 2) as i32;
        let (sin, cos) = sin_cos(finite_or_zero(input.heading_rad));
        let reading = input.reading;
        let center = reading.center();
        let explored = input.own_map.bits();
        for r in 0..side {
            let f = f64::from(h - r as i32);
            let (mut obstacles, mut vehicles, mut seen) = (0u32, 0u32, 0u32);
            for k in 0..side {
                let s = f64::from(k as i32 - h);
                let dn = round_to_i32(f * cos - s * sin);
                let de = round_to_i32(f * sin + s * cos);
                obstacles |= u32::from(reading.obstacle_at(dn, de).unwrap_or(true)) << k;
                if full {
                    vehicles |= u32::from(reading.vehicle_at(dn, de).unwrap_or(false)) << k;
                    let cell = center.offset(dn, de);
                    seen |= u32::from(explored.get(cell.row, cell.col)) << k;
                }
            }
            grid.rows[CHANNEL_OBSTACLES][r] = obstacles;
            if full {
                grid.rows[CHANNEL_VEHICLES][r] = vehicles;
                grid.rows[CHANNEL_EXPLORED][r] = seen;
            }
        }
    }

    /// Writes the flat vector into `out[..layout().len()]` (the rest of `out` is untouched).
    pub fn write(
        &self,
        input: &ObservationInput<'_>,
        out: &mut [f32],
    ) -> Result<(), BufferTooShort> {
        let need = self.layout.len();
        if out.len() < need {
            return Err(BufferTooShort {
                need,
                got: out.len(),
            });
        }
        out[..SCALARS].copy_from_slice(&self.scalars(input));
        let cells = &mut out[SCALARS..need];
        if !self.write_world_rows::<7>(input, cells) {
            self.write_through_grid(input, cells);
        }
        Ok(())
    }

    /// The grid cells through an [`ObservationGrid`]: the general path of [`Self::write`].
    fn write_through_grid(&self, input: &ObservationInput<'_>, cells: &mut [f32]) {
        let mut grid = ObservationGrid {
            side: 0,
            channels: 0,
            rows: [[0; MAX_SIDE]; MAX_CHANNELS],
        };
        self.fill_grid(input, &mut grid);
        write_cells(&grid, cells);
    }

    /// The grid cells of a world-frame layout of side `SIDE` without the coarse channel, whose
    /// reading has the grid's side (the defaults), straight from the reading's rows and the
    /// explored map's window: the same values as [`Self::write_through_grid`], without filling
    /// (and first zeroing) a whole [`ObservationGrid`]. `false`, having written nothing, for
    /// any other layout.
    #[inline(always)]
    fn write_world_rows<const SIDE: usize>(
        &self,
        input: &ObservationInput<'_>,
        cells: &mut [f32],
    ) -> bool {
        let reading = input.reading;
        let channels = usize::from(self.layout.channels.count());
        if self.layout.frame != Frame::World
            || usize::from(self.layout.side) != SIDE
            || usize::from(reading.side()) != SIDE
            || channels > CHANNEL_COARSE
        {
            return false;
        }
        let mut blocks = cells.chunks_exact_mut(SIDE * SIDE);
        let mut emit = |rows: &[u32]| {
            if let Some(block) = blocks.next() {
                write_block::<SIDE>(rows, block);
            }
        };
        emit(&reading.obstacle_array()[..SIDE]);
        if channels > CHANNEL_EXPLORED {
            emit(&reading.vehicle_array()[..SIDE]);
            // Grid row r is `h - r` rows north of the centre, as in `world_grid`.
            let (h, center) = ((SIDE / 2) as i32, reading.center());
            let mut explored = [0u32; SIDE];
            input.own_map.bits().windows_down(
                center.row.saturating_add(h),
                center.col.saturating_sub(h),
                SIDE as u32,
                &mut explored,
            );
            emit(&explored);
        }
        true
    }

    /// The wire form, `HMAAC_OBSERVATION` layout 2 (allocates the scalar vector).
    pub fn wire(&self, input: &ObservationInput<'_>, header: ObservationHeader) -> Observation {
        Observation {
            target: header.target,
            step: header.step,
            episode: header.episode,
            vehicle: header.vehicle,
            layout: LAYOUT_VERSION,
            scalars: self.scalars(input).to_vec(),
            grid: self.grid(input).to_packed(),
        }
    }
}

/// Writes the grid's cells, in vector order, as 0.0 / 1.0 into `cells` (which holds exactly
/// the layout's grid cells).
///
/// Grid rows of up to 8 cells (every default layout) go out as one 8-float [`BYTE_VALUES`]
/// entry each: an entry spills past its row into the next one, which the next row's write then
/// overwrites (rows go out in increasing order), so only the last row needs a short copy.
/// Wider rows go through [`write_wide_cells`].
fn write_cells(grid: &ObservationGrid, cells: &mut [f32]) {
    let side = usize::from(grid.side);
    if side == 7 {
        write_rows_of::<7>(grid, cells);
        return;
    }
    if side > 8 {
        write_wide_cells(grid, cells);
        return;
    }
    let len = cells.len();
    let mut at = 0;
    for rows in &grid.rows[..usize::from(grid.channels)] {
        for &row in &rows[..side] {
            let values = &BYTE_VALUES[(row & 0xff) as usize];
            match cells.get_mut(at..at + 8) {
                Some(chunk) => chunk.copy_from_slice(values),
                None => write_bits(row, &mut cells[at.min(len)..]),
            }
            at += side;
        }
    }
}

/// [`write_cells`] for a side known at compile time (the default 7): each grid row is a
/// fixed-size copy of the first `SIDE` floats of its [`BYTE_VALUES`] entry to a fixed offset,
/// so the loops unroll into plain loads and stores, with no spill and no tail.
fn write_rows_of<const SIDE: usize>(grid: &ObservationGrid, cells: &mut [f32]) {
    let channels = &grid.rows[..usize::from(grid.channels)];
    for (block, rows) in cells.chunks_exact_mut(SIDE * SIDE).zip(channels) {
        write_block::<SIDE>(&rows[..SIDE], block);
    }
}

/// One channel's `SIDE` rows (`SIDE <= 8`) into its `SIDE x SIDE` block of cells.
#[inline(always)]
fn write_block<const SIDE: usize>(rows: &[u32], block: &mut [f32]) {
    for (cell_row, &row) in block.chunks_exact_mut(SIDE).zip(rows) {
        cell_row.copy_from_slice(&BYTE_VALUES[(row & 0xff) as usize][..SIDE]);
    }
}

/// [`write_cells`] for rows wider than 8 cells: the rows are consecutive runs of `side` bits
/// in vector order, so they are appended to one bit stream and every full byte of it goes out
/// as one 8-float [`BYTE_VALUES`] entry; only the last, partial byte is written bit by bit.
fn write_wide_cells(grid: &ObservationGrid, cells: &mut [f32]) {
    let side = u32::from(grid.side);
    let mut chunks = cells.chunks_exact_mut(8);
    // Bits not yet written (fewer than 8 before a row is appended, so at most 28 after).
    let (mut pending, mut bits) = (0u64, 0u32);
    for rows in &grid.rows[..usize::from(grid.channels)] {
        for &row in &rows[..usize::from(grid.side)] {
            pending |= u64::from(row & low_mask(side)) << bits;
            bits += side;
            while bits >= 8 {
                if let Some(chunk) = chunks.next() {
                    chunk.copy_from_slice(&BYTE_VALUES[(pending & 0xff) as usize]);
                }
                pending >>= 8;
                bits -= 8;
            }
        }
    }
    write_bits(pending as u32, chunks.into_remainder());
}

/// `out[k]` = bit `k` of `bits` as 0.0 / 1.0 (a short tail, element by element rather than a
/// variable-length copy).
#[inline]
fn write_bits(bits: u32, out: &mut [f32]) {
    for (k, x) in out.iter_mut().enumerate() {
        *x = f32::from(u8::from(bits >> k & 1 == 1));
    }
}

/// `x.sin_cos()`, without the libm call at a heading of exactly zero (a UAV that has not
/// turned), where it is exactly `(x, 1.0)` (`sin(±0) = ±0`, `cos(0) = 1`).
#[inline]
fn sin_cos(x: f64) -> (f64, f64) {
    if x == 0.0 { (x, 1.0) } else { x.sin_cos() }
}

/// `x.round() as i32` (half away from zero) without a libm call.
#[inline]
fn round_to_i32(x: f64) -> i32 {
    if x >= 0.0 {
        floor_to_i32(x + 0.5)
    } else {
        -floor_to_i32(0.5 - x)
    }
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

/// `width` cells of a `row_width`-wide row mask starting at column `col0`; columns outside the
/// row, or every column when the row itself is missing, read as `outside`.
fn window32(row: Option<u32>, row_width: u32, col0: i32, width: u32, outside: bool) -> u32 {
    let full = low_mask(width);
    let fill = if outside { full } else { 0 };
    let Some(row) = row else {
        return fill;
    };
    if col0 >= 0 && col0 as u32 + width <= row_width {
        return (row >> col0) & full;
    }
    let mut out = 0;
    for k in 0..width {
        let col = col0 + k as i32;
        let bit = if (0..row_width as i32).contains(&col) {
            row >> col & 1 == 1
        } else {
            outside
        };
        out |= u32::from(bit) << k;
    }
    out
}

/// 0.0 / 1.0 for each bit of a byte, least significant first.
static BYTE_VALUES: [[f32; 8]; 256] = {
    let mut table = [[0.0f32; 8]; 256];
    let mut byte = 0;
    while byte < 256 {
        let mut bit = 0;
        while bit < 8 {
            if byte >> bit & 1 == 1 {
                table[byte][bit] = 1.0;
            }
            bit += 1;
        }
        byte += 1;
    }
    table
};

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use super::*;
    use crate::grid::{Cell, CellKind, GridMap};

    fn config(channels: GridChannels, frame: Frame) -> TaskConfig {
        let mut config = TaskConfig::default();
        config.observation.channels = channels;
        config.observation.frame = frame;
        config
    }

    fn vector(builder: &ObservationBuilder, input: &ObservationInput<'_>) -> Vec<f32> {
        let mut out = vec![f32::NAN; builder.layout().len()];
        builder.write(input, &mut out).unwrap();
        out
    }

    fn header() -> ObservationHeader {
        let vehicle = VehicleId::new(1).unwrap();
        ObservationHeader {
            target: Target::cp(msg::ids::DEFAULT_CP_SYSTEM_ID),
            step: 3,
            episode: 2,
            vehicle,
        }
    }

    /// A UAV at cell (10, 10), heading north, with an obstacle 2 cells north and 1 east, a
    /// building 3 south, another vehicle 1 west, and its own map holding its cell and the one
    /// east of it.
    struct Scene {
        map: GridMap,
        reading: EgoReading,
        own: ExploredMap,
        position: [f64; 2],
    }

    fn scene(reading_side: u8) -> Scene {
        let spec = GridSpec::DEFAULT;
        let mut map = GridMap::new(spec);
        map.set(Cell::new(12, 11), CellKind::Obstacle);
        map.set(Cell::new(7, 10), CellKind::Building);
        let center = Cell::new(10, 10);
        let mut reading = EgoReading::sense(&map, center, reading_side).unwrap();
        reading.mark_vehicle(Cell::new(10, 9));
        let mut own = ExploredMap::new(&spec);
        own.mark(center);
        own.mark(Cell::new(10, 11));
        Scene {
            map,
            reading,
            own,
            position: spec.cell_center(center),
        }
    }

    impl Scene {
        fn input(&self, heading_rad: f64) -> ObservationInput<'_> {
            ObservationInput {
                position_ne_m: self.position,
                velocity_ne_m_s: [0.0; 2],
                heading_rad,
                reading: &self.reading,
                own_map: &self.own,
            }
        }
    }

    #[test]
    fn layout_lengths_and_indices() {
        let full = config(GridChannels::Full, Frame::World).observation_layout();
        assert_eq!(full.len(), SCALARS + 147);
        assert_eq!(full.grid_cells(), 147);
        assert_eq!(full.grid_index(0, 0, 0), Some(SCALARS));
        assert_eq!(full.grid_index(2, 6, 6), Some(154));
        assert_eq!(full.grid_index(1, 3, 3), Some(SCALARS + 49 + 24));
        assert_eq!(full.grid_index(3, 0, 0), None);
        let paper = config(GridChannels::ObstaclesOnly, Frame::World).observation_layout();
        assert_eq!(paper.grid_cells(), 49);
        assert_eq!(paper.len(), 57);
        assert_eq!(paper.grid_index(1, 0, 0), None);
    }

    #[test]
    fn velocity_and_position_inside_the_cell() {
        let s = scene(7);
        let world = ObservationBuilder::new(&config(GridChannels::Full, Frame::World));
        let body = ObservationBuilder::new(&config(GridChannels::Full, Frame::Body));
        // Cell (10, 10) spans 50..55 m on both axes: 1.25 m north of its south edge is -0.5,
        // 4.5 m east of its west edge is 0.8.
        let input = ObservationInput {
            position_ne_m: [51.25, 54.5],
            velocity_ne_m_s: [2.5, -5.0],
            ..s.input(FRAC_PI_2)
        };
        let v = world.scalars(&input);
        assert_eq!(v[SCALAR_VELOCITY_0], 0.5);
        assert_eq!(v[SCALAR_VELOCITY_1], -1.0);
        assert!((v[SCALAR_CELL_NORTH] + 0.5).abs() < 1e-6);
        assert!((v[SCALAR_CELL_EAST] - 0.8).abs() < 1e-6);
        // Facing east, north is to the left and west is behind.
        let b = body.scalars(&input);
        assert!((b[SCALAR_VELOCITY_0] + 1.0).abs() < 1e-6, "forward {b:?}");
        assert!((b[SCALAR_VELOCITY_1] + 0.5).abs() < 1e-6, "right {b:?}");
        assert_eq!(b[SCALAR_CELL_NORTH..], v[SCALAR_CELL_NORTH..]);
        // A cell centre reads 0. The offset is taken in the reading's centre cell: a position
        // estimate 1 m across its north edge reads beyond +1, far outside it is clamped.
        let centre = world.scalars(&s.input(0.0));
        assert_eq!(centre[SCALAR_CELL_NORTH..], [0.0, 0.0]);
        let across = world.scalars(&ObservationInput {
            position_ne_m: [56.0, 52.5],
            ..s.input(0.0)
        });
        assert!((across[SCALAR_CELL_NORTH] - 1.4).abs() < 1e-6);
        let far = world.scalars(&ObservationInput {
            position_ne_m: [-100.0, 52.5],
            ..s.input(0.0)
        });
        assert_eq!(far[SCALAR_CELL_NORTH], -CELL_OFFSET_BOUND);
        // No speed scale: the velocity terms are 0.
        let mut still = config(GridChannels::Full, Frame::World);
        still.action.max_speed_m_s = 0.0;
        let v = ObservationBuilder::new(&still).scalars(&input);
        assert_eq!(v[SCALAR_VELOCITY_0..SCALAR_CELL_NORTH], [0.0, 0.0]);
    }

    #[test]
    fn hand_built_map_gives_known_bits_at_known_indices() {
        let s = scene(7);
        let builder = ObservationBuilder::new(&config(GridChannels::Full, Frame::World));
        let layout = *builder.layout();
        let v = vector(&builder, &s.input(0.0));
        // Scalars: the centre of cell (10, 10) is (52.5, 52.5) m -> 0.05; heading north.
        assert!((v[0] - 0.05).abs() < 1e-6 && (v[1] - 0.05).abs() < 1e-6);
        assert_eq!((v[2], v[3]), (1.0, 0.0));
        let ones: Vec<usize> = (0..v.len())
            .filter(|&i| i >= SCALARS && v[i] == 1.0)
            .collect();
        let expected = vec![
            // Obstacle 2 north, 1 east: row 3 - 2 = 1, column 3 + 1 = 4.
            layout.grid_index(CHANNEL_OBSTACLES, 1, 4).unwrap(),
            // Building 3 south: row 6, column 3.
            layout.grid_index(CHANNEL_OBSTACLES, 6, 3).unwrap(),
            // Vehicle 1 west: row 3, column 2.
            layout.grid_index(CHANNEL_VEHICLES, 3, 2).unwrap(),
            // Own map: the centre and the cell east of it.
            layout.grid_index(CHANNEL_EXPLORED, 3, 3).unwrap(),
            layout.grid_index(CHANNEL_EXPLORED, 3, 4).unwrap(),
        ];
        let mut expected_sorted = expected.clone();
        expected_sorted.sort_unstable();
        assert_eq!(ones, expected_sorted);
        assert_eq!(
            expected,
            vec![8 + 11, 8 + 45, 8 + 49 + 23, 8 + 98 + 24, 8 + 98 + 25]
        );
    }

    #[test]
    fn outside_the_area_reads_as_obstacle_and_explored() {
        let spec = GridSpec::DEFAULT;
        let map = GridMap::new(spec);
        let corner = Cell::new(0, 19); // south-east corner
        let reading = EgoReading::sense(&map, corner, 7).unwrap();
        let own = ExploredMap::new(&spec);
        let input = ObservationInput {
            position_ne_m: spec.cell_center(corner),
            velocity_ne_m_s: [0.0; 2],
            heading_rad: 0.0,
            reading: &reading,
            own_map: &own,
        };
        let grid = ObservationBuilder::new(&TaskConfig::default()).grid(&input);
        for r in 0..7 {
            for k in 0..7 {
                let outside = r > 3 || k > 3; // south of row 0 or east of column 19
                assert_eq!(grid.get(CHANNEL_OBSTACLES, r, k), Some(outside), "{r} {k}");
                assert_eq!(grid.get(CHANNEL_EXPLORED, r, k), Some(outside), "{r} {k}");
                assert_eq!(grid.get(CHANNEL_VEHICLES, r, k), Some(false));
            }
        }
    }

    #[test]
    fn body_frame_rotation_by_90_degrees_moves_a_known_obstacle() {
        // Facing east: the obstacle 2 north, 1 east is 1 ahead and 2 to the left.
        let s = scene(9);
        let builder = ObservationBuilder::new(&config(GridChannels::Full, Frame::Body));
        let grid = builder.grid(&s.input(FRAC_PI_2));
        assert_eq!(grid.get(CHANNEL_OBSTACLES, 3 - 1, 3 - 2), Some(true));
        // The building 3 south is 3 to the right.
        assert_eq!(grid.get(CHANNEL_OBSTACLES, 3, 6), Some(true));
        // The vehicle 1 west is 1 behind.
        assert_eq!(grid.get(CHANNEL_VEHICLES, 4, 3), Some(true));
        // The explored cell east of the centre is 1 ahead.
        assert_eq!(grid.get(CHANNEL_EXPLORED, 2, 3), Some(true));
        assert_eq!(grid.get(CHANNEL_EXPLORED, 3, 3), Some(true));
        let count = |c: usize| (0..7).map(|r| grid.row(c, r).count_ones()).sum::<u32>();
        assert_eq!((count(0), count(1), count(2)), (2, 1, 2));
        // Heading north, the body grid is the world grid.
        let world = ObservationBuilder::new(&config(GridChannels::Full, Frame::World));
        assert_eq!(builder.grid(&s.input(0.0)), world.grid(&s.input(0.0)));
        // Facing south everything is mirrored through the centre.
        let south = builder.grid(&s.input(std::f64::consts::PI));
        let north = world.grid(&s.input(0.0));
        for c in 0..3 {
            for r in 0..7 {
                for k in 0..7 {
                    assert_eq!(south.get(c, r, k), north.get(c, 6 - r, 6 - k));
                }
            }
        }
    }

    #[test]
    fn obstacle_only_variant_has_49_cells() {
        let s = scene(7);
        let builder = ObservationBuilder::new(&config(GridChannels::ObstaclesOnly, Frame::World));
        let v = vector(&builder, &s.input(0.0));
        assert_eq!(v.len(), 57);
        assert_eq!(v[8 + 11], 1.0);
        assert_eq!(v[8 + 45], 1.0);
        assert_eq!(v[8..].iter().filter(|&&x| x == 1.0).count(), 2);
        let wire = builder.wire(&s.input(0.0), header());
        assert_eq!(wire.grid.channels(), 1);
        assert_eq!(wire.grid.cell_count(), 49);
    }

    /// The direct path of the default layouts gives the general path's values, over seeded
    /// random maps, own maps and other vehicles, at centres inside, on and off the area's edge.
    #[test]
    fn world_rows_equal_the_grid_path() {
        let spec = GridSpec::DEFAULT;
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = |n: u64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state % n
        };
        let (rows, cols) = (i32::from(spec.rows()), i32::from(spec.cols()));
        let mut direct_paths = 0;
        for channels in [GridChannels::Full, GridChannels::ObstaclesOnly] {
            let builder = ObservationBuilder::new(&config(channels, Frame::World));
            let need = builder.layout().len();
            for _ in 0..200 {
                let mut map = GridMap::new(spec);
                let mut own = ExploredMap::new(&spec);
                for _ in 0..next(120) {
                    let c = Cell::new(next(rows as u64) as i32, next(cols as u64) as i32);
                    map.set(c, CellKind::Obstacle);
                    own.mark(Cell::new(
                        next(rows as u64) as i32,
                        next(cols as u64) as i32,
                    ));
                }
                let center = Cell::new(
                    next(rows as u64 + 6) as i32 - 3,
                    next(cols as u64 + 6) as i32 - 3,
                );
                let mut reading = EgoReading::sense(&map, center, 7).unwrap();
                for _ in 0..next(6) {
                    reading.mark_vehicle(center.offset(next(7) as i32 - 3, next(7) as i32 - 3));
                }
                let input = ObservationInput {
                    position_ne_m: spec.cell_center(center),
                    velocity_ne_m_s: [1.0, -2.0],
                    heading_rad: 0.5,
                    reading: &reading,
                    own_map: &own,
                };
                let mut direct = vec![f32::NAN; need - SCALARS];
                assert!(builder.write_world_rows::<7>(&input, &mut direct));
                direct_paths += 1;
                let mut general = vec![f32::NAN; need - SCALARS];
                builder.write_through_grid(&input, &mut general);
                assert_eq!(
                    direct.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    general.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    "{channels:?} at {center:?}"
                );
                assert_eq!(vector(&builder, &input)[SCALARS..], direct[..]);
            }
        }
        assert_eq!(direct_paths, 400);
        // Every other layout takes the general path and is left untouched here.
        for (channels, frame, side) in [
            (GridChannels::Full, Frame::Body, 7),
            (GridChannels::FullCoarse, Frame::World, 7),
            (GridChannels::Full, Frame::World, 5),
        ] {
            let mut config = config(channels, frame);
            config.observation.grid_side = side;
            let builder = ObservationBuilder::new(&config);
            let scene = scene(config.observation.reading_side());
            let mut cells = vec![f32::NAN; builder.layout().len() - SCALARS];
            assert!(!builder.write_world_rows::<7>(&scene.input(0.0), &mut cells));
            assert!(cells.iter().all(|x| x.is_nan()));
        }
    }

    #[test]
    fn flat_vector_equals_the_wire_form() {
        for (channels, frame, side) in [
            (GridChannels::Full, Frame::World, 7),
            (GridChannels::ObstaclesOnly, Frame::World, 7),
            (GridChannels::Full, Frame::Body, 9),
            (GridChannels::ObstaclesOnly, Frame::Body, 9),
        ] {
            let s = scene(side);
            let builder = ObservationBuilder::new(&config(channels, frame));
            for heading in [0.0, 0.4, -2.0, FRAC_PI_2] {
                let input = s.input(heading);
                let v = vector(&builder, &input);
                let wire = builder.wire(&input, header());
                assert_eq!(wire.layout, LAYOUT_VERSION);
                assert_eq!(wire.vector_len(), v.len());
                let mut from_wire = vec![0.0; wire.vector_len()];
                assert_eq!(wire.write_vector(&mut from_wire), v.len());
                assert_eq!(from_wire, v, "{channels:?} {frame:?} {heading}");
                // And the wire form survives the MAVLink conversion.
                let data = msg::dialect::hmaac::HMAAC_OBSERVATION_DATA::try_from(&wire).unwrap();
                assert_eq!(Observation::try_from(&data).unwrap(), wire);
            }
        }
    }

    #[test]
    fn bad_inputs_do_not_panic() {
        let s = scene(7);
        let builder = ObservationBuilder::new(&TaskConfig::default());
        let mut input = s.input(f64::NAN);
        input.position_ne_m = [f64::NAN, f64::INFINITY];
        input.velocity_ne_m_s = [f64::NAN, f64::INFINITY];
        let v = vector(&builder, &input);
        assert_eq!(&v[..SCALARS], &[0.0, 4.0, 1.0, 0.0, 0.0, 0.0, -2.0, -2.0]);
        input.velocity_ne_m_s = [1e9, -1e9];
        let v = vector(&builder, &input);
        assert_eq!(&v[4..6], &[VELOCITY_BOUND, -VELOCITY_BOUND]);
        let mut short = [0.0; 10];
        assert_eq!(
            builder.write(&input, &mut short),
            Err(BufferTooShort { need: 155, got: 10 })
        );
        // A reading smaller than the grid: the uncovered ring reads as blocked.
        let small = EgoReading::sense(&s.map, Cell::new(10, 10), 3).unwrap();
        let input = ObservationInput {
            reading: &small,
            ..s.input(0.0)
        };
        let grid = builder.grid(&input);
        assert_eq!(grid.row(CHANNEL_OBSTACLES, 0), 0x7f);
        assert_eq!(grid.row(CHANNEL_OBSTACLES, 3), 0b110_0011);
    }
}
