//! Sensor stand-ins the simulator sends to a UAV each decision step: the ego grid (for AirSim's depth
//! sensing) and the step result (for its detector and collision check, with the reward terms).

use crate::checks;
use crate::dialect::hmaac::{
    HMAAC_EGO_GRID_DATA, HMAAC_STEP_RESULT_DATA, HmaacCollision, HmaacGridFrame,
};
use crate::error::MsgError;
use crate::grid::PackedGrid;
use crate::ids::{Target, VehicleId};

const EGO: &str = "HMAAC_EGO_GRID";
const STEP: &str = "HMAAC_STEP_RESULT";

/// Orientation of an ego grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GridFrame {
    /// Rows north to south, columns west to east.
    LocalNed,
    /// Rows front to back, columns left to right.
    Body,
}

impl From<HmaacGridFrame> for GridFrame {
    fn from(f: HmaacGridFrame) -> Self {
        match f {
            HmaacGridFrame::HMAAC_GRID_FRAME_LOCAL_NED => Self::LocalNed,
            HmaacGridFrame::HMAAC_GRID_FRAME_BODY => Self::Body,
        }
    }
}

impl From<GridFrame> for HmaacGridFrame {
    fn from(f: GridFrame) -> Self {
        match f {
            GridFrame::LocalNed => Self::HMAAC_GRID_FRAME_LOCAL_NED,
            GridFrame::Body => Self::HMAAC_GRID_FRAME_BODY,
        }
    }
}

/// Ego-centric grid sensed around a vehicle (`HMAAC_EGO_GRID`): channel 0 static obstacles and
/// buildings, channel 1 other vehicles within sensing range.
#[derive(Debug, Clone, PartialEq)]
pub struct EgoGrid {
    /// The UAV's companion computer.
    pub target: Target,
    /// Step the grid was sensed at.
    pub step: u32,
    /// Simulator time since boot, ms.
    pub time_boot_ms: u32,
    /// The sensed vehicle.
    pub vehicle: VehicleId,
    /// Area cell (north index, east index) of the vehicle, each in -1000..=1000.
    pub center_cell: (i16, i16),
    /// Orientation.
    pub frame: GridFrame,
    /// The cells.
    pub grid: PackedGrid,
}

impl TryFrom<&HMAAC_EGO_GRID_DATA> for EgoGrid {
    type Error = MsgError;

    fn try_from(w: &HMAAC_EGO_GRID_DATA) -> Result<Self, MsgError> {
        Ok(Self {
            target: Target {
                system: w.target_system,
                component: w.target_component,
            },
            step: w.step,
            time_boot_ms: w.time_boot_ms,
            vehicle: VehicleId::from_wire(EGO, "vehicle", w.vehicle)?,
            center_cell: (
                checks::cell(EGO, "center_north", w.center_north)?,
                checks::cell(EGO, "center_east", w.center_east)?,
            ),
            frame: w.frame.into(),
            grid: PackedGrid::from_wire(EGO, "side", w.side, w.channels, w.grid)?,
        })
    }
}

impl TryFrom<&EgoGrid> for HMAAC_EGO_GRID_DATA {
    type Error = MsgError;

    fn try_from(e: &EgoGrid) -> Result<Self, MsgError> {
        Ok(Self {
            step: e.step,
            time_boot_ms: e.time_boot_ms,
            center_north: checks::cell(EGO, "center_north", e.center_cell.0)?,
            center_east: checks::cell(EGO, "center_east", e.center_cell.1)?,
            target_system: e.target.system,
            target_component: e.target.component,
            vehicle: e.vehicle.as_u8(),
            frame: e.frame.into(),
            side: e.grid.side(),
            channels: e.grid.channels(),
            grid: *e.grid.bytes(),
        })
    }
}

/// Reward terms of one step, in reward units (weights from config: +1 cell, +5 victim, -100 collision).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    /// Exploration term.
    pub explore: f32,
    /// Victim term.
    pub victim: f32,
    /// Collision term (negative).
    pub collision: f32,
}

impl RewardTerms {
    /// The total reward r_i.
    pub fn total(&self) -> f32 {
        self.explore + self.victim + self.collision
    }
}

/// Outcome of one vehicle's decision step (`HMAAC_STEP_RESULT`).
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// The UAV's companion computer.
    pub target: Target,
    /// Step that just ended (0: the episode starts, nothing scored yet).
    pub step: u32,
    /// Episode counter.
    pub episode: u32,
    /// The vehicle.
    pub vehicle: VehicleId,
    /// Total reward as the simulator computed it (finite).
    pub reward: f32,
    /// Its terms (finite).
    pub terms: RewardTerms,
    /// Area cell (north, east) under the footprint's centre, each in -1000..=1000.
    pub cell: (i16, i16),
    /// Cells this vehicle explored first for the team.
    pub cells_new: u16,
    /// Detector reports in the footprint (false alarms included).
    pub victims_detected: u8,
    /// True victims found first by this vehicle.
    pub victims_new: u8,
    /// UAV-UAV collisions.
    pub collisions_uav: u8,
    /// UAV-obstacle collisions.
    pub collisions_obstacle: u8,
    /// The episode ended with this step.
    pub done: bool,
}

impl StepResult {
    /// Collision kinds as the wire bitmask.
    pub fn collision_flags(&self) -> HmaacCollision {
        let mut flags = HmaacCollision::empty();
        flags.set(HmaacCollision::HMAAC_COLLISION_UAV, self.collisions_uav > 0);
        flags.set(
            HmaacCollision::HMAAC_COLLISION_OBSTACLE,
            self.collisions_obstacle > 0,
        );
        flags
    }
}

impl TryFrom<&HMAAC_STEP_RESULT_DATA> for StepResult {
    type Error = MsgError;

    fn try_from(w: &HMAAC_STEP_RESULT_DATA) -> Result<Self, MsgError> {
        let done = match w.done {
            0 => false,
            1 => true,
            other => return Err(checks::out_of_range(STEP, "done", other, "0 or 1")),
        };
        let result = Self {
            target: Target {
                system: w.target_system,
                component: w.target_component,
            },
            step: w.step,
            episode: w.episode,
            vehicle: VehicleId::from_wire(STEP, "vehicle", w.vehicle)?,
            reward: checks::finite(STEP, "reward", w.reward)?,
            terms: RewardTerms {
                explore: checks::finite(STEP, "reward_explore", w.reward_explore)?,
                victim: checks::finite(STEP, "reward_victim", w.reward_victim)?,
                collision: checks::finite(STEP, "reward_collision", w.reward_collision)?,
            },
            cell: (
                checks::cell(STEP, "cell_north", w.cell_north)?,
                checks::cell(STEP, "cell_east", w.cell_east)?,
            ),
            cells_new: w.cells_new,
            victims_detected: w.victims_detected,
            victims_new: w.victims_new,
            collisions_uav: w.collisions_uav,
            collisions_obstacle: w.collisions_obstacle,
            done,
        };
        if w.collision_flags != result.collision_flags() {
            return Err(checks::out_of_range(
                STEP,
                "collision_flags",
                w.collision_flags.bits(),
                "bits matching collisions_uav (1) and collisions_obstacle (2)",
            ));
        }
        Ok(result)
    }
}

impl TryFrom<&StepResult> for HMAAC_STEP_RESULT_DATA {
    type Error = MsgError;

    fn try_from(s: &StepResult) -> Result<Self, MsgError> {
        Ok(Self {
            step: s.step,
            episode: s.episode,
            reward: checks::finite(STEP, "reward", s.reward)?,
            reward_explore: checks::finite(STEP, "reward_explore", s.terms.explore)?,
            reward_victim: checks::finite(STEP, "reward_victim", s.terms.victim)?,
            reward_collision: checks::finite(STEP, "reward_collision", s.terms.collision)?,
            cell_north: checks::cell(STEP, "cell_north", s.cell.0)?,
            cell_east: checks::cell(STEP, "cell_east", s.cell.1)?,
            cells_new: s.cells_new,
            target_system: s.target.system,
            target_component: s.target.component,
            vehicle: s.vehicle.as_u8(),
            victims_detected: s.victims_detected,
            victims_new: s.victims_new,
            collisions_uav: s.collisions_uav,
            collisions_obstacle: s.collisions_obstacle,
            collision_flags: s.collision_flags(),
            done: u8::from(s.done),
        })
    }
}
