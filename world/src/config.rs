//! The world's configuration: the `[world]` table (of `sitl.toml` and `lab.toml`).
//! [`RawWorldConfig`] is the TOML form, checked once by [`Validate`] into [`WorldConfig`]. The
//! area geometry, horizon, decision period, camera footprint and reward weights are task keys
//! (`[task]`, [`task::TaskConfig`]): the onboard needs them too.
//!
//! ```toml
//! [world]
//! collision_radius_m = 2.0        # UAV-UAV collision when centres are this close, m; 0 ..< cell_m
//!
//! [world.layout]
//! scenario = "random"             # "random" or "shadow_zones" (four fixed buildings, Fig. 8a)
//! obstacle_density = 0.05         # fraction of the area's cells holding obstacles, 0..=0.5
//! buildings = 2                   # buildings of the random scenario, 0..=50
//! building_min_cells = 2          # smallest building side, cells, 1..=50
//! building_max_cells = 3          # largest building side, cells, building_min_cells..=50
//! victims = 10                    # victims on free cells, 0..=10000
//!
//! [world.cp]
//! north_m = 50.0                  # Coordination Point position, local NED, m, -100000..=100000
//! east_m = 110.0                  # default: 10 m east of the area, level with its middle
//!
//! [world.detector]
//! miss_probability = 0.1          # a victim in the footprint goes unreported, 0..=1
//! false_alarm_probability = 0.01  # a victim-free footprint cell is reported, per step, 0..=1
//!
//! [world.kinematics]
//! max_speed_m_s = 5.0             # horizontal speed limit, m/s, 0..=50
//! max_yaw_rate_rad_s = 1.0        # yaw-rate limit, rad/s, 0..=10
//! max_accel_m_s2 = 3.0            # horizontal acceleration bound, m/s^2, 0.01..=1000
//! velocity_gain_per_s = 0.0       # 0: velocity moves at the bound; > 0: a first-order velocity
//!                                 # loop of this gain under the bound (PX4's 1.8), 0..=100
//! actuation_delay_s = 0.0         # a new setpoint takes effect this long into the period (the
//!                                 # previous one until then; whole sub-steps), 0..=60
//! substeps = 10                   # integration sub-steps per decision period, 1..=1000
//! collision_response = "stop"     # "stop": a UAV that collided is put back and stopped;
//!                                 # "fly_on": it flies on, as sitl's quadrotor does
//! ```

use serde::{Deserialize, Serialize};
use settings::{InvalidValue, Validate, check_range};

/// Largest `layout.buildings` and building side.
pub const MAX_BUILDINGS: u32 = 50;
/// Largest `layout.victims`.
pub const MAX_VICTIMS: u32 = 10_000;
/// Largest `|cp.north_m|`, `|cp.east_m|`, m.
pub const MAX_CP_OFFSET_M: f64 = 100_000.0;

/// Which layout generator to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    /// `buildings` random buildings, random obstacles and victims (section IV-A).
    #[default]
    Random,
    /// The paper's shadow-zone scenario (section IV-B, Fig. 8a): four fixed buildings in a 2 x 2
    /// block in the middle of the area, the CP to one side; obstacles and victims random.
    /// `buildings`, `building_min_cells` and `building_max_cells` are not used.
    ShadowZones,
}

/// What the kinematic model does to a UAV that collided in a step ([`super::World::step`]);
/// the collision is counted either way, and sitl's quadrotor physics always flies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionResponse {
    /// Put back where it started the step and stopped (velocity zero, heading kept).
    #[default]
    Stop,
    /// Nothing: it flies on from where the step took it (through an obstacle cell, past a
    /// teammate), as the deployed vehicles in sitl do.
    FlyOn,
}

/// `[world.layout]` as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawLayoutConfig {
    /// `"random"` or `"shadow_zones"`. Default `"random"`.
    pub scenario: Scenario,
    /// Fraction of all area cells that hold an obstacle (rounded to whole cells), `0..=0.5`.
    /// Default `0.05` (20 of 400 cells).
    pub obstacle_density: f64,
    /// Number of buildings in the random scenario, `0..=50`. Default `2`.
    pub buildings: u32,
    /// Smallest side of a building, cells, `1..=50`. Default `2` (10 m).
    pub building_min_cells: u32,
    /// Largest side of a building, cells, `building_min_cells..=50`. Default `3` (15 m).
    pub building_max_cells: u32,
    /// Number of victims, each on its own free cell, `0..=10000`. Default `10`.
    pub victims: u32,
}

impl Default for RawLayoutConfig {
    fn default() -> Self {
        Self {
            scenario: Scenario::Random,
            obstacle_density: 0.05,
            buildings: 2,
            building_min_cells: 2,
            building_max_cells: 3,
            victims: 10,
        }
    }
}

/// `[world.cp]` as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawCpConfig {
    /// North of the CP, m, `-100000..=100000`. Default `50.0` (level with the middle of the
    /// default area).
    pub north_m: f64,
    /// East of the CP, m, `-100000..=100000`. Default `110.0`: 10 m beyond the east edge of the
    /// default area, "on the right side of the buildings" as in the paper's Fig. 8a.
    pub east_m: f64,
}

impl Default for RawCpConfig {
    fn default() -> Self {
        Self {
            north_m: 50.0,
            east_m: 110.0,
        }
    }
}

/// `[world.detector]` as written: the stand-in for the paper's YOLOv4 detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawDetectorConfig {
    /// Probability that a victim inside the footprint is not reported in a step, `0..=1`.
    /// Default `0.1`.
    pub miss_probability: f64,
    /// Probability that a footprint cell without a victim is reported in a step, `0..=1`.
    /// Default `0.01`.
    pub false_alarm_probability: f64,
}

impl Default for RawDetectorConfig {
    fn default() -> Self {
        Self {
            miss_probability: 0.1,
            false_alarm_probability: 0.01,
        }
    }
}

/// `[world.kinematics]` as written: the limits of the kinematic model (and of the physics it
/// stands in for).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawKinematicsConfig {
    /// Horizontal speed limit, m/s, `0..=50`. Default `5.0` (one 5 m cell per 1 s step).
    pub max_speed_m_s: f64,
    /// Yaw-rate limit, rad/s, `0..=10`. Default `1.0`.
    pub max_yaw_rate_rad_s: f64,
    /// Bound on the horizontal acceleration, m/s^2, `0.01..=1000`. Default `3.0` (PX4's
    /// `MPC_ACC_HOR`).
    pub max_accel_m_s2: f64,
    /// Gain of a first-order velocity loop, (m/s^2)/(m/s), `0..=100`. Default `0`: velocity
    /// moves at `max_accel_m_s2` straight to the setpoint. Above 0 the acceleration is this
    /// gain times the velocity error, capped at `max_accel_m_s2` (PX4's velocity P loop:
    /// `MPC_XY_VEL_P_ACC` 1.8 under the tilt limit's 9.8 m/s^2 is what sitl's quadrotor does).
    pub velocity_gain_per_s: f64,
    /// How long into a decision period a new setpoint takes effect, s, `0..=60` (rounded to
    /// whole sub-steps, at most the period); the vehicle tracks the previous one until then, as
    /// a deployed vehicle does while the observation, the decision and the setpoint travel.
    /// Default `0`.
    pub actuation_delay_s: f64,
    /// Integration sub-steps per decision period, `1..=1000`. Default `10` (0.1 s at 1 s).
    pub substeps: u32,
    /// What a collision does to the UAV. Default `stop`.
    pub collision_response: CollisionResponse,
}

impl Default for RawKinematicsConfig {
    fn default() -> Self {
        Self {
            max_speed_m_s: 5.0,
            max_yaw_rate_rad_s: 1.0,
            max_accel_m_s2: 3.0,
            velocity_gain_per_s: 0.0,
            actuation_delay_s: 0.0,
            substeps: 10,
            collision_response: CollisionResponse::Stop,
        }
    }
}

/// The `[world]` table as written; every key is optional.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawWorldConfig {
    /// Two UAVs collide when their horizontal distance is at most this, m; `0 ..< cell_m`
    /// (checked against the area when the world is built: the start positions are a cell
    /// apart). Default `2.0`.
    pub collision_radius_m: f64,
    /// `[world.layout]`.
    pub layout: RawLayoutConfig,
    /// `[world.cp]`.
    pub cp: RawCpConfig,
    /// `[world.detector]`.
    pub detector: RawDetectorConfig,
    /// `[world.kinematics]`.
    pub kinematics: RawKinematicsConfig,
}

impl Default for RawWorldConfig {
    fn default() -> Self {
        Self {
            collision_radius_m: 2.0,
            layout: RawLayoutConfig::default(),
            cp: RawCpConfig::default(),
            detector: RawDetectorConfig::default(),
            kinematics: RawKinematicsConfig::default(),
        }
    }
}

/// Validated layout generator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayoutConfig {
    /// Generator.
    pub scenario: Scenario,
    /// Fraction of area cells holding obstacles.
    pub obstacle_density: f64,
    /// Buildings of the random scenario.
    pub buildings: u32,
    /// Building side range, cells.
    pub building_cells: (u32, u32),
    /// Victims.
    pub victims: u32,
}

/// Validated detector probabilities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorConfig {
    /// Per victim in the footprint per step.
    pub miss_probability: f64,
    /// Per victim-free footprint cell per step.
    pub false_alarm_probability: f64,
}

/// Validated kinematic limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicLimits {
    /// Horizontal speed limit, m/s.
    pub max_speed_m_s: f64,
    /// Yaw-rate limit, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// Horizontal acceleration bound, m/s^2.
    pub max_accel_m_s2: f64,
    /// First-order velocity gain, 1/s (0: the acceleration bound alone).
    pub velocity_gain_per_s: f64,
    /// Delay before a new setpoint takes effect, s.
    pub actuation_delay_s: f64,
    /// Sub-steps per decision period.
    pub substeps: u32,
    /// What a collision does to the UAV.
    pub collision_response: CollisionResponse,
}

/// The validated world. [`Default`] equals an empty `[world]` table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldConfig {
    /// UAV-UAV collision distance, m.
    pub collision_radius_m: f64,
    /// Layout generator.
    pub layout: LayoutConfig,
    /// CP position, `[north_m, east_m]`.
    pub cp_ne_m: [f64; 2],
    /// Detector.
    pub detector: DetectorConfig,
    /// Kinematic limits.
    pub kinematics: KinematicLimits,
}

impl Default for WorldConfig {
    fn default() -> Self {
        RawWorldConfig::default()
            .validate()
            .expect("the defaults are valid")
    }
}

impl Validate for RawLayoutConfig {
    type Valid = LayoutConfig;

    fn validate(self) -> Result<LayoutConfig, InvalidValue> {
        let min = check_range(
            "building_min_cells",
            self.building_min_cells,
            1..=MAX_BUILDINGS,
        )?;
        let max = check_range(
            "building_max_cells",
            self.building_max_cells,
            min..=MAX_BUILDINGS,
        )?;
        Ok(LayoutConfig {
            scenario: self.scenario,
            obstacle_density: check_range("obstacle_density", self.obstacle_density, 0.0..=0.5)?,
            buildings: check_range("buildings", self.buildings, 0..=MAX_BUILDINGS)?,
            building_cells: (min, max),
            victims: check_range("victims", self.victims, 0..=MAX_VICTIMS)?,
        })
    }
}

impl Validate for RawWorldConfig {
    type Valid = WorldConfig;

    fn validate(self) -> Result<WorldConfig, InvalidValue> {
        let cp = |key: &str, v: f64| {
            check_range(key, v, -MAX_CP_OFFSET_M..=MAX_CP_OFFSET_M).map_err(|e| e.within("cp"))
        };
        let d = &self.detector;
        let k = &self.kinematics;
        let kin = |e: InvalidValue| e.within("kinematics");
        Ok(WorldConfig {
            collision_radius_m: check_range(
                "collision_radius_m",
                self.collision_radius_m,
                0.0..=1000.0,
            )?,
            layout: self.layout.validate().map_err(|e| e.within("layout"))?,
            cp_ne_m: [
                cp("north_m", self.cp.north_m)?,
                cp("east_m", self.cp.east_m)?,
            ],
            detector: DetectorConfig {
                miss_probability: check_range("miss_probability", d.miss_probability, 0.0..=1.0)
                    .map_err(|e| e.within("detector"))?,
                false_alarm_probability: check_range(
                    "false_alarm_probability",
                    d.false_alarm_probability,
                    0.0..=1.0,
                )
                .map_err(|e| e.within("detector"))?,
            },
            kinematics: KinematicLimits {
                max_speed_m_s: check_range("max_speed_m_s", k.max_speed_m_s, 0.0..=50.0)
                    .map_err(kin)?,
                max_yaw_rate_rad_s: check_range(
                    "max_yaw_rate_rad_s",
                    k.max_yaw_rate_rad_s,
                    0.0..=10.0,
                )
                .map_err(kin)?,
                max_accel_m_s2: check_range("max_accel_m_s2", k.max_accel_m_s2, 0.01..=1000.0)
                    .map_err(kin)?,
                velocity_gain_per_s: check_range(
                    "velocity_gain_per_s",
                    k.velocity_gain_per_s,
                    0.0..=100.0,
                )
                .map_err(kin)?,
                actuation_delay_s: check_range(
                    "actuation_delay_s",
                    k.actuation_delay_s,
                    0.0..=60.0,
                )
                .map_err(kin)?,
                substeps: check_range("substeps", k.substeps, 1..=1000).map_err(kin)?,
                collision_response: k.collision_response,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use settings::{ConfigError, load_str};

    #[test]
    fn empty_table_gives_the_defaults() {
        let config = load_str::<RawWorldConfig>("", "world.toml").unwrap();
        assert_eq!(config, WorldConfig::default());
        assert_eq!(config.cp_ne_m, [50.0, 110.0]);
        assert_eq!(config.layout.scenario, Scenario::Random);
        assert_eq!(config.kinematics.substeps, 10);
    }

    #[test]
    fn bad_values_name_the_dotted_key() {
        for (text, key) in [
            ("collision_radius_m = -1", "collision_radius_m"),
            (
                "[layout]\nobstacle_density = 0.9",
                "layout.obstacle_density",
            ),
            (
                "[layout]\nbuilding_min_cells = 0",
                "layout.building_min_cells",
            ),
            (
                "[layout]\nbuilding_min_cells = 4\nbuilding_max_cells = 3",
                "layout.building_max_cells",
            ),
            ("[layout]\nvictims = 20000", "layout.victims"),
            ("[cp]\neast_m = nan", "cp.east_m"),
            (
                "[detector]\nmiss_probability = 1.5",
                "detector.miss_probability",
            ),
            (
                "[detector]\nfalse_alarm_probability = -0.1",
                "detector.false_alarm_probability",
            ),
            (
                "[kinematics]\nmax_speed_m_s = 51",
                "kinematics.max_speed_m_s",
            ),
            (
                "[kinematics]\nmax_accel_m_s2 = 0",
                "kinematics.max_accel_m_s2",
            ),
            ("[kinematics]\nsubsteps = 0", "kinematics.substeps"),
        ] {
            match load_str::<RawWorldConfig>(text, "world.toml") {
                Err(ConfigError::Invalid { invalid, .. }) => assert_eq!(invalid.key, key, "{text}"),
                other => panic!("{text}: expected an invalid value, got {other:?}"),
            }
        }
    }

    #[test]
    fn unknown_keys_and_scenarios_are_parse_errors() {
        for text in [
            "collision_radius = 2.0",
            "[layout]\nscenario = \"city\"",
            "[kinematics]\nmax_speed = 3.0",
        ] {
            assert!(
                matches!(
                    load_str::<RawWorldConfig>(text, "world.toml"),
                    Err(ConfigError::Parse { .. })
                ),
                "{text}"
            );
        }
        let shadow = load_str::<RawWorldConfig>("[layout]\nscenario = \"shadow_zones\"", "w.toml");
        assert_eq!(shadow.unwrap().layout.scenario, Scenario::ShadowZones);
    }
}
