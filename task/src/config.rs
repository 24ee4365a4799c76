//! The task's configuration: the `[task]` table of `lab.toml`, `sitl.toml` and `onboard.toml`
//! (each process reads the same keys, so they agree on the observation, the action scaling and the
//! reward). [`RawTaskConfig`] is the TOML form, checked once by [`Validate`] into [`TaskConfig`].
//!
//! ```toml
//! [task.area]
//! rows = 20                  # north extent in cells, 1..=1000
//! cols = 20                  # east extent in cells, 1..=1000
//! cell_m = 5.0               # side of a cell, m, 0.1..=1000
//!
//! [task.observation]
//! grid_side = 7              # odd, 1..=21, grid_side^2 * channels <= 512; <= 11 with frame "body"
//! channels = "full"          # "full" (obstacles, vehicles, own explored) or "obstacles_only"
//! frame = "world"            # "world" (rows north..south) or "body" (rows front..back)
//! vehicle_range_cells = 3    # other vehicles sensed within this Chebyshev distance, 0..=sensor half-side
//!
//! [task.camera]
//! footprint_radius_cells = 0 # explored footprint: (2r+1)^2 cells around the cell below, 0..=10
//!
//! [task.action]
//! frame = "world"            # "world": a = (v_north, v_east, yaw_rate); "body": (v_forward, v_right, yaw_rate)
//! max_speed_m_s = 5.0        # |a| = 1 -> this speed; the horizontal speed is capped at it; 0..=50
//! max_yaw_rate_rad_s = 1.0   # |a_yaw| = 1 -> this yaw rate; 0..=10
//!
//! [task.reward]
//! explore = 1.0              # per cell explored first by the team; -1e6..=1e6
//! victim = 5.0               # per victim found first by the team; -1e6..=1e6
//! collision = -100.0         # per collision (UAV-UAV or UAV-obstacle); -1e6..=1e6
//!
//! [task.episode]
//! horizon_steps = 200        # decision steps per episode, 1..=1000000
//! decision_period_s = 1.0    # simulated time per decision step, s, 0.01..=60
//! ```

use std::time::Duration;

use msg::grid::{MAX_GRID_SIDE, PackedGrid};
use serde::{Deserialize, Serialize};
use settings::{InvalidValue, Validate, check_range};

use crate::grid::{GridSpec, MAX_CELLS_PER_SIDE};
use crate::reward::RewardWeights;
use crate::sensor::READING_CHANNELS;

/// Largest `camera.footprint_radius_cells`.
pub const MAX_FOOTPRINT_RADIUS: u8 = 10;
/// Largest `action.max_speed_m_s`.
pub const MAX_SPEED_LIMIT_M_S: f64 = 50.0;
/// Largest `action.max_yaw_rate_rad_s`.
pub const MAX_YAW_RATE_LIMIT_RAD_S: f64 = 10.0;
/// Largest magnitude of a reward weight.
pub const MAX_REWARD_WEIGHT: f64 = 1e6;
/// Largest `episode.horizon_steps`.
pub const MAX_HORIZON_STEPS: u32 = 1_000_000;

/// A reference frame for the grid or the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Frame {
    /// World-aligned: north / east.
    #[default]
    World,
    /// Body-aligned: forward / right, rotated by the heading.
    Body,
}

/// What an action's horizontal part means ([`crate::action::ActionScaler`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Moves {
    /// `(a0, a1) x max_speed_m_s` is the velocity setpoint.
    #[default]
    Velocity,
    /// `(a0, a1) x cell_m` is a point relative to the centre of the cell below the vehicle; it
    /// flies towards it at up to `max_speed_m_s`. A discrete axis move aims at the centre of the
    /// neighbouring cell, so the vehicle keeps to the grid whatever its velocity response.
    Cells,
}

/// Which channels the observation grid carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GridChannels {
    /// Three channels: static obstacles, other vehicles sensed, cells explored in the UAV's own map.
    #[default]
    Full,
    /// The paper's grid: static obstacles only.
    ObstaclesOnly,
    /// The three channels of `Full` and a fourth, coarse one: the UAV's own explored map at
    /// [`crate::observation::COARSE_BLOCK_CELLS`] cells per grid cell (global context: where
    /// its unexplored area lies beyond the fine grid).
    FullCoarse,
}

impl GridChannels {
    /// Number of channels (3, 1 or 4).
    pub fn count(self) -> u8 {
        match self {
            GridChannels::Full => 3,
            GridChannels::ObstaclesOnly => 1,
            GridChannels::FullCoarse => 4,
        }
    }
}

/// `[task.area]` as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawAreaConfig {
    /// North extent in cells, `1..=1000`. Default `20`.
    pub rows: u16,
    /// East extent in cells, `1..=1000`. Default `20`.
    pub cols: u16,
    /// Side of one cell, m, `0.1..=1000`. Default `5.0`.
    pub cell_m: f64,
}

impl Default for RawAreaConfig {
    fn default() -> Self {
        Self {
            rows: GridSpec::DEFAULT.rows(),
            cols: GridSpec::DEFAULT.cols(),
            cell_m: GridSpec::DEFAULT.cell_m(),
        }
    }
}

/// `[task.observation]` as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawObservationConfig {
    /// Side of the ego-centric grid in cells: odd, `1..=21`, with `grid_side^2 * channels <= 512`
    /// (one packed grid), and at most 11 with `frame = "body"` (the world-aligned sensor reading
    /// the body grid is rotated out of must fit one `HMAAC_EGO_GRID`). Default `7`.
    pub grid_side: u8,
    /// `"full"` (3 channels) or `"obstacles_only"` (the paper's 1 channel). Default `"full"`.
    pub channels: GridChannels,
    /// `"world"` (rows north to south, columns west to east) or `"body"` (rows front to back,
    /// columns left to right, rotated by the heading). Default `"world"`.
    pub frame: Frame,
    /// Other vehicles are sensed when their cell is within this Chebyshev distance (cells) of
    /// the UAV's cell; `0..=` half the sensor side (3 for a 7-cell world grid). Default `3`, or
    /// half the sensor side when that is less (a smaller `grid_side` does not make the default
    /// an error).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vehicle_range_cells: Option<u8>,
}

/// The default of `vehicle_range_cells` where the sensor reaches that far.
pub const DEFAULT_VEHICLE_RANGE_CELLS: u8 = 3;

impl Default for RawObservationConfig {
    fn default() -> Self {
        Self {
            grid_side: 7,
            channels: GridChannels::Full,
            frame: Frame::World,
            vehicle_range_cells: None,
        }
    }
}

/// `[task.camera]` as written.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawCameraConfig {
    /// The footprint is the `(2r + 1) x (2r + 1)` cells around the cell below the UAV;
    /// `0..=10`. Default `0` (the cell below).
    pub footprint_radius_cells: u8,
}

/// `[task.action]` as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawActionConfig {
    /// `"world"`: the action is `(v_north, v_east, yaw_rate)`; `"body"`: `(v_forward, v_right,
    /// yaw_rate)`, rotated into NED by the heading. Default `"world"`.
    pub frame: Frame,
    /// Speed of a unit action component, m/s; the horizontal speed is then capped at it.
    /// `0..=50`. Default `5.0` (one 5 m cell per 1 s step).
    pub max_speed_m_s: f64,
    /// Yaw rate of a unit action component, rad/s, `0..=10`. Default `1.0` (about 57 deg/s).
    pub max_yaw_rate_rad_s: f64,
    /// `"velocity"`: the action is a velocity; `"cells"`: a point up to a cell from the centre
    /// of the cell below, flown to at up to `max_speed_m_s`. Default `"velocity"`.
    pub moves: Moves,
}

impl Default for RawActionConfig {
    fn default() -> Self {
        Self {
            frame: Frame::World,
            max_speed_m_s: 5.0,
            max_yaw_rate_rad_s: 1.0,
            moves: Moves::Velocity,
        }
    }
}

/// `[task.reward]` as written: the paper's weights by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawRewardConfig {
    /// Reward per cell explored first by the team, `-1e6..=1e6`. Default `1.0`.
    pub explore: f64,
    /// Reward per victim found first by the team, `-1e6..=1e6`. Default `5.0`.
    pub victim: f64,
    /// Reward per collision (UAV-UAV or UAV-obstacle), `-1e6..=1e6`. Default `-100.0`.
    pub collision: f64,
}

impl Default for RawRewardConfig {
    fn default() -> Self {
        let w = RewardWeights::PAPER;
        Self {
            explore: w.explore.into(),
            victim: w.victim.into(),
            collision: w.collision.into(),
        }
    }
}

/// `[task.episode]` as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawEpisodeConfig {
    /// Decision steps per episode, `1..=1000000`. Default `200`.
    pub horizon_steps: u32,
    /// Simulated time of one decision step, s, `0.01..=60`. Default `1.0`.
    pub decision_period_s: f64,
}

impl Default for RawEpisodeConfig {
    fn default() -> Self {
        Self {
            horizon_steps: 200,
            decision_period_s: 1.0,
        }
    }
}

/// The `[task]` table as written; every key is optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawTaskConfig {
    /// `[task.area]`.
    pub area: RawAreaConfig,
    /// `[task.observation]`.
    pub observation: RawObservationConfig,
    /// `[task.camera]`.
    pub camera: RawCameraConfig,
    /// `[task.action]`.
    pub action: RawActionConfig,
    /// `[task.reward]`.
    pub reward: RawRewardConfig,
    /// `[task.episode]`.
    pub episode: RawEpisodeConfig,
}

/// Validated observation settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObservationConfig {
    /// Grid side, odd.
    pub grid_side: u8,
    /// Channel variant.
    pub channels: GridChannels,
    /// Grid orientation.
    pub frame: Frame,
    /// Sensing range for other vehicles, cells (Chebyshev).
    pub vehicle_range_cells: u8,
}

impl ObservationConfig {
    /// Side of the world-aligned sensor reading ([`crate::sensor::EgoReading`]) this grid is
    /// cut from: `grid_side` for a world grid; for a body grid the reading must hold every cell
    /// the rotated grid can reach. A body cell `(f, s)` with `|f|, |s| <= h = grid_side / 2`
    /// samples the world offset `round(R(heading) (f, s))`, whose components are at most
    /// `round(h * sqrt 2)`, so the side is `2 * round(h * sqrt 2) + 1` (9 for 7).
    pub fn reading_side(&self) -> u8 {
        match self.frame {
            Frame::World => self.grid_side,
            Frame::Body => {
                let h = u32::from(self.grid_side / 2);
                // m = round(h * sqrt 2) in integers: the smallest m with (2m + 1)^2 >= 8 h^2.
                let m = (0..)
                    .find(|m: &u32| (2 * m + 1).pow(2) >= 8 * h * h)
                    .unwrap_or(h * 2);
                (2 * m + 1).min(255) as u8
            }
        }
    }
}

impl Default for ObservationConfig {
    fn default() -> Self {
        Self {
            grid_side: 7,
            channels: GridChannels::Full,
            frame: Frame::World,
            vehicle_range_cells: 3,
        }
    }
}

/// Validated action scaling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionConfig {
    /// Frame the action is given in.
    pub frame: Frame,
    /// m/s per unit action; also the cap on horizontal speed.
    pub max_speed_m_s: f64,
    /// rad/s per unit action.
    pub max_yaw_rate_rad_s: f64,
    /// What the horizontal part means.
    pub moves: Moves,
}

impl Default for ActionConfig {
    fn default() -> Self {
        Self {
            frame: Frame::World,
            max_speed_m_s: 5.0,
            max_yaw_rate_rad_s: 1.0,
            moves: Moves::Velocity,
        }
    }
}

/// Validated episode settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeConfig {
    /// Decision steps per episode.
    pub horizon_steps: u32,
    /// Simulated time of one decision step.
    pub decision_period: Duration,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            horizon_steps: 200,
            decision_period: Duration::from_secs(1),
        }
    }
}

/// The validated task: one value every process builds its observation, action and reward from.
/// [`Default`] equals an empty `[task]` table.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TaskConfig {
    /// Area geometry.
    pub area: GridSpec,
    /// Observation layout variant.
    pub observation: ObservationConfig,
    /// Camera footprint radius, cells (0: the cell below).
    pub footprint_radius_cells: u8,
    /// Action scaling.
    pub action: ActionConfig,
    /// Reward weights.
    pub reward: RewardWeights,
    /// Horizon and decision period.
    pub episode: EpisodeConfig,
}

impl Validate for RawAreaConfig {
    type Valid = GridSpec;

    fn validate(self) -> Result<GridSpec, InvalidValue> {
        let rows = check_range("rows", self.rows, 1..=MAX_CELLS_PER_SIDE)?;
        let cols = check_range("cols", self.cols, 1..=MAX_CELLS_PER_SIDE)?;
        let cell_m = check_range("cell_m", self.cell_m, 0.1..=1000.0)?;
        GridSpec::new(rows, cols, cell_m)
            .ok_or_else(|| InvalidValue::new("cell_m", cell_m, "0.1 ..= 1000"))
    }
}

impl Validate for RawObservationConfig {
    type Valid = ObservationConfig;

    fn validate(self) -> Result<ObservationConfig, InvalidValue> {
        let side = self.grid_side;
        let channels = self.channels.count();
        if PackedGrid::new(side, channels).is_none() {
            return Err(InvalidValue::new(
                "grid_side",
                side,
                format!(
                    "odd, 1 ..= {MAX_GRID_SIDE}, with grid_side^2 * {channels} channels <= 512"
                ),
            ));
        }
        let mut config = ObservationConfig {
            grid_side: side,
            channels: self.channels,
            frame: self.frame,
            vehicle_range_cells: 0,
        };
        let reading = config.reading_side();
        if PackedGrid::new(reading, READING_CHANNELS).is_none() {
            return Err(InvalidValue::new(
                "grid_side",
                side,
                "odd, 1 ..= 11 with frame = \"body\" (its sensor reading must fit one ego grid)",
            ));
        }
        config.vehicle_range_cells = match self.vehicle_range_cells {
            Some(range) => check_range("vehicle_range_cells", range, 0..=reading / 2)?,
            None => DEFAULT_VEHICLE_RANGE_CELLS.min(reading / 2),
        };
        Ok(config)
    }
}

impl Validate for RawActionConfig {
    type Valid = ActionConfig;

    fn validate(self) -> Result<ActionConfig, InvalidValue> {
        Ok(ActionConfig {
            frame: self.frame,
            max_speed_m_s: check_range(
                "max_speed_m_s",
                self.max_speed_m_s,
                0.0..=MAX_SPEED_LIMIT_M_S,
            )?,
            max_yaw_rate_rad_s: check_range(
                "max_yaw_rate_rad_s",
                self.max_yaw_rate_rad_s,
                0.0..=MAX_YAW_RATE_LIMIT_RAD_S,
            )?,
            moves: self.moves,
        })
    }
}

impl Validate for RawRewardConfig {
    type Valid = RewardWeights;

    fn validate(self) -> Result<RewardWeights, InvalidValue> {
        let range = -MAX_REWARD_WEIGHT..=MAX_REWARD_WEIGHT;
        Ok(RewardWeights {
            explore: check_range("explore", self.explore, range.clone())? as f32,
            victim: check_range("victim", self.victim, range.clone())? as f32,
            collision: check_range("collision", self.collision, range)? as f32,
        })
    }
}

impl Validate for RawEpisodeConfig {
    type Valid = EpisodeConfig;

    fn validate(self) -> Result<EpisodeConfig, InvalidValue> {
        let horizon_steps =
            check_range("horizon_steps", self.horizon_steps, 1..=MAX_HORIZON_STEPS)?;
        let period = check_range("decision_period_s", self.decision_period_s, 0.01..=60.0)?;
        Ok(EpisodeConfig {
            horizon_steps,
            decision_period: Duration::from_secs_f64(period),
        })
    }
}

impl Validate for RawTaskConfig {
    type Valid = TaskConfig;

    fn validate(self) -> Result<TaskConfig, InvalidValue> {
        Ok(TaskConfig {
            area: self.area.validate().map_err(|e| e.within("area"))?,
            observation: self
                .observation
                .validate()
                .map_err(|e| e.within("observation"))?,
            footprint_radius_cells: check_range(
                "footprint_radius_cells",
                self.camera.footprint_radius_cells,
                0..=MAX_FOOTPRINT_RADIUS,
            )
            .map_err(|e| e.within("camera"))?,
            action: self.action.validate().map_err(|e| e.within("action"))?,
            reward: self.reward.validate().map_err(|e| e.within("reward"))?,
            episode: self.episode.validate().map_err(|e| e.within("episode"))?,
        })
    }
}

impl TaskConfig {
    /// The observation layout this config gives ([`crate::observation::ObservationLayout`]).
    pub fn observation_layout(&self) -> crate::observation::ObservationLayout {
        crate::observation::ObservationLayout::new(&self.observation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use settings::{ConfigError, load_str};

    #[test]
    fn empty_table_is_the_default_and_the_paper() {
        let config = load_str::<RawTaskConfig>("", "task.toml").unwrap();
        assert_eq!(config, TaskConfig::default());
        assert_eq!(config.area, GridSpec::DEFAULT);
        assert_eq!(config.observation.grid_side, 7);
        assert_eq!(config.reward, RewardWeights::PAPER);
        assert_eq!(config.episode.horizon_steps, 200);
        assert_eq!(config.episode.decision_period, Duration::from_secs(1));
        assert_eq!(config.observation.reading_side(), 7);
    }

    #[test]
    fn variants_parse() {
        let text = r#"
            [observation]
            channels = "obstacles_only"
            frame = "body"
            [action]
            frame = "body"
            max_speed_m_s = 3.0
            [camera]
            footprint_radius_cells = 1
        "#;
        let config = load_str::<RawTaskConfig>(text, "task.toml").unwrap();
        assert_eq!(config.observation.channels, GridChannels::ObstaclesOnly);
        assert_eq!(config.observation.frame, Frame::Body);
        assert_eq!(config.observation.reading_side(), 9);
        assert_eq!(config.action.frame, Frame::Body);
        assert_eq!(config.action.max_speed_m_s, 3.0);
        assert_eq!(config.footprint_radius_cells, 1);
    }

    #[test]
    fn a_small_grid_takes_the_vehicle_range_it_can_sense() {
        let load = |text: &str| settings::load_str::<RawTaskConfig>(text, "task.toml");
        let small = load("[observation]\ngrid_side = 5").expect("the default range fits");
        assert_eq!(small.observation.vehicle_range_cells, 2);
        assert_eq!(load("").unwrap().observation.vehicle_range_cells, 3);
        let err = load("[observation]\ngrid_side = 5\nvehicle_range_cells = 3").unwrap_err();
        assert!(
            err.to_string().contains("observation.vehicle_range_cells"),
            "{err}"
        );
    }

    #[test]
    fn bad_values_name_the_dotted_key() {
        for (text, key) in [
            ("[area]\nrows = 0", "area.rows"),
            ("[area]\ncell_m = nan", "area.cell_m"),
            ("[observation]\ngrid_side = 8", "observation.grid_side"),
            ("[observation]\ngrid_side = 15", "observation.grid_side"),
            (
                "[observation]\ngrid_side = 13\nframe = \"body\"",
                "observation.grid_side",
            ),
            (
                "[observation]\nvehicle_range_cells = 4",
                "observation.vehicle_range_cells",
            ),
            (
                "[camera]\nfootprint_radius_cells = 11",
                "camera.footprint_radius_cells",
            ),
            ("[action]\nmax_speed_m_s = -1", "action.max_speed_m_s"),
            (
                "[action]\nmax_yaw_rate_rad_s = inf",
                "action.max_yaw_rate_rad_s",
            ),
            ("[reward]\ncollision = 1e9", "reward.collision"),
            ("[episode]\nhorizon_steps = 0", "episode.horizon_steps"),
            (
                "[episode]\ndecision_period_s = 0",
                "episode.decision_period_s",
            ),
        ] {
            match load_str::<RawTaskConfig>(text, "task.toml") {
                Err(ConfigError::Invalid { invalid, .. }) => assert_eq!(invalid.key, key, "{text}"),
                other => panic!("{text}: expected an invalid value, got {other:?}"),
            }
        }
    }

    #[test]
    fn unknown_keys_and_variants_are_parse_errors() {
        for text in [
            "[observation]\ngrid = 7",
            "[observation]\nframe = \"ned\"",
            "[observation]\nchannels = \"two\"",
            "[rewards]\nexplore = 1",
        ] {
            assert!(
                matches!(
                    load_str::<RawTaskConfig>(text, "task.toml"),
                    Err(ConfigError::Parse { .. })
                ),
                "{text}"
            );
        }
    }

    #[test]
    fn body_grids_get_a_reading_large_enough_for_any_rotation() {
        for (side, reading) in [(1, 1), (3, 3), (5, 7), (7, 9), (9, 13), (11, 15)] {
            let config = ObservationConfig {
                grid_side: side,
                frame: Frame::Body,
                ..ObservationConfig::default()
            };
            assert_eq!(config.reading_side(), reading, "side {side}");
        }
    }
}
