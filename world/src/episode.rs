//! [`World`]: one search episode, its vehicles, and the rules that score each step.
//!
//! # One step
//!
//! [`World::step`] (kinematic model, the lab's default) and [`World::evaluate_step`] (external
//! motion: the sitl's quadrotor physics sets each pose with [`World::set_vehicle_pose`] first)
//! apply the same rules, in this order, to the poses at the end of the decision period:
//!
//! 1. **Explore.** Each UAV, in index order, marks its camera footprint (the
//!    `(2r + 1)^2` cells around the cell below it) in its own map and in the team map; cells new
//!    to the team are its `cells_new`. Two UAVs over the same new cell in one step: the lower
//!    index gets it.
//! 2. **Detect.** Its detector looks at each footprint cell (one draw each, see
//!    [`super::victims`]); a report of a true victim the team has not found is a new victim.
//! 3. **Collide.** UAV-obstacle: the segment from its pose at the previous evaluation to its
//!    pose now enters an obstacle or building cell. UAV-UAV: another UAV within the collision
//!    radius now (see [`super::collisions`]).
//! 4. **Reward.** [`task::reward::reward`] with the task's weights over those counts.
//! 5. **Horizon.** The step count goes up; the episode is done at the horizon.
//!
//! Then, in [`World::step`] only, the **collision response** (`[world.kinematics]
//! collision_response`, [`CollisionResponse`]): with `stop` (the default) a UAV that collided
//! (either kind) is put back where it started the step and stopped (velocity zero, heading
//! kept); with `fly_on` nothing happens to it, as to sitl's quadrotors. With `stop`, in the
//! kinematic model a UAV never rests inside an obstacle, every obstacle collision is a fresh
//! attempt to enter one, and a pair that touched is apart again unless both started the step
//! in contact. The footprint it explored and the victims it saw on the way are kept: the camera
//! saw them before the crash, and the paper's example (a new cell and a collision in one step,
//! -99) needs exactly that. With external motion the caller decides what a crash does to its
//! vehicle; the world only counts.
//!
//! Finally the sensor readings are taken at the final poses, so [`World::observation_input`]
//! describes the state the next action is chosen in.
//!
//! # Allocation
//!
//! `new` and `reset` allocate (the layout, the maps). `step`, `evaluate_step`,
//! `set_vehicle_pose` and the accessors do not: every per-step buffer lives in the world and is
//! overwritten.

use msg::link::Occlusion;
use settings::InvalidValue;
use task::action::VelocitySetpoint;
use task::config::TaskConfig;
use task::explored::ExploredMap;
use task::grid::{Cell, GridMap, GridSpec};
use task::metrics::{StepMetrics, UavStep};
use task::observation::ObservationInput;
use task::reward::reward;
use task::sensor::EgoReading;

use super::collisions::{ContactGrid, Neighbourhoods};
use super::config::{CollisionResponse, WorldConfig};
use super::layout::{Layout, LayoutError, StartOrder, generate_in_order};
use super::motion::{KinematicModel, VehicleState, wrap_pi};
use super::seeds::EpisodeSeed;
use super::shadow::BuildingOcclusion;
use super::victims::{Detector, Victims};

/// Why the world refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// The vehicle count is outside `1..=200`.
    #[error("{0} vehicles; a world holds 1..=200")]
    Vehicles(usize),
    /// The world and task configs contradict each other.
    #[error("world config: {0}")]
    Config(InvalidValue),
    /// The layout could not be generated.
    #[error(transparent)]
    Layout(#[from] LayoutError),
    /// `step` got a setpoint count different from the vehicle count.
    #[error("{got} setpoints for {expected} vehicles")]
    SetpointCount {
        /// Vehicles in the world.
        expected: usize,
        /// Setpoints given.
        got: usize,
    },
    /// There is no such vehicle.
    #[error("vehicle {index} does not exist ({vehicles} vehicles)")]
    NoSuchVehicle {
        /// The index asked for.
        index: usize,
        /// Vehicles in the world.
        vehicles: usize,
    },
    /// A pose with NaN or an infinity.
    #[error("vehicle {0}: non-finite pose")]
    NonFinitePose(usize),
    /// The horizon was reached; `reset` starts a new episode.
    #[error("the episode is over (horizon {0} steps); reset the world")]
    EpisodeOver(u32),
}

/// What one step did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepOutcome {
    /// Steps done in the episode, this one included.
    pub step: u32,
    /// The horizon was reached with this step.
    pub done: bool,
    /// Per vehicle, by index.
    pub uavs: Vec<UavStep>,
    /// The team.
    pub team: StepMetrics,
}

/// Teams from this size find the vehicles each sensor reaches through a count of vehicles per
/// cell (`World::sense`) instead of over all pairs.
const SENSE_GRID_FROM: usize = 48;

/// A search episode: layout, victims, vehicles, explored maps, sensor readings.
#[derive(Debug, Clone)]
pub struct World {
    config: WorldConfig,
    task: TaskConfig,
    model: KinematicModel,
    seed: EpisodeSeed,
    layout: Layout,
    /// Where each layout's start cells are taken from (made once for the area and the CP).
    start_order: StartOrder,
    occlusion: BuildingOcclusion,
    victims: Victims,
    detector: Detector,
    vehicles: Vec<VehicleState>,
    /// Positions at the last evaluation: where this step's obstacle segments start, and where
    /// a colliding UAV is put back.
    evaluated_ne_m: Vec<[f64; 2]>,
    own_maps: Vec<ExploredMap>,
    team_map: ExploredMap,
    readings: Vec<EgoReading>,
    /// The cell of each `evaluated_ne_m` (refreshed by `sense`, which runs whenever those
    /// change): where this step's obstacle segments start.
    cells: Vec<Cell>,
    /// The layout's blocked neighbours of each cell (the obstacle rule's fast path).
    neighbourhoods: Neighbourhoods,
    /// The UAV-UAV contact finder's buffer.
    contacts: ContactGrid,
    /// Vehicles per cell of the area (all zero between steps), for `sense` in large teams.
    occupancy: Vec<u32>,
    /// Vehicles outside the area `(cell, vehicle)`, for `sense` in large teams.
    outside: Vec<(Cell, usize)>,
    outcome: StepOutcome,
    steps: u32,
}

/// What one UAV's camera updates while [`World::score`] looks at its footprint.
struct Footprint<'a> {
    own: &'a mut ExploredMap,
    team: &'a mut ExploredMap,
    victims: &'a mut Victims,
    detector: &'a mut Detector,
}

impl Footprint<'_> {
    /// Rules 1-2 for one footprint cell `c`: explored in the own and the team map, one
    /// detector draw, a first report of a victim found.
    #[inline(always)]
    fn look(&mut self, c: Cell, u: &mut UavStep) {
        // Off the area: nothing to mark and no victim, but still the one draw.
        let Some(slot) = self.own.slot(c) else {
            self.detector.looks(None);
            return;
        };
        // Both maps cover the world's area, so the cell's slot is the same in each.
        debug_assert!(self.own.same_area(self.team));
        self.own.mark_slot(slot);
        u.cells_new += u32::from(self.team.mark_slot(slot));
        let victim = self.victims.at(c);
        if self.detector.looks(Some(victim.is_some())) {
            u.detections += 1;
            match victim {
                Some(k) => u.victims_new += u32::from(self.victims.mark_found(k)),
                None => u.false_alarms += 1,
            }
        }
    }
}

/// What a vehicle's observation is built from: its true pose and velocity, its reading, its
/// own map.
fn observation_input<'a>(
    v: &VehicleState,
    reading: &'a EgoReading,
    own_map: &'a ExploredMap,
) -> ObservationInput<'a> {
    ObservationInput {
        position_ne_m: v.position_ne_m,
        velocity_ne_m_s: v.velocity_ne_m_s,
        heading_rad: v.heading_rad,
        reading,
        own_map,
    }
}

/// Whether the map is the one the readings were last sensed on (`World::sense`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SameMap {
    /// Same map: a reading at an unchanged centre keeps its obstacle rows.
    Yes,
    /// A new layout (or the first sensing): every reading is sensed afresh.
    No,
}

/// `reading` sensed again at `center`; on the same map at the same centre only its vehicle
/// channel is cleared (its obstacle rows would come out the same), which saves the map windows
/// of every UAV that stayed in its cell.
fn resense(reading: &mut EgoReading, map: &GridMap, center: Cell, same_map: SameMap) {
    if same_map == SameMap::Yes && reading.center() == center {
        reading.clear_vehicles();
    } else {
        reading.resense(map, center);
    }
}

/// The start cells are a cell apart, so the collision radius must be below a cell.
fn check_collision_radius(config: &WorldConfig, spec: &GridSpec) -> Result<(), WorldError> {
    if config.collision_radius_m < spec.cell_m() {
        Ok(())
    } else {
        Err(WorldError::Config(InvalidValue::new(
            "world.collision_radius_m",
            config.collision_radius_m,
            format!(
                "0 ..< task.area.cell_m = {} (the starts are a cell apart)",
                spec.cell_m()
            ),
        )))
    }
}

impl World {
    /// A world of `vehicles` UAVs (`1..=200`) on the layout of `seed`, at their start cells,
    /// at rest, heading north.
    pub fn new(
        config: &WorldConfig,
        task: &TaskConfig,
        vehicles: usize,
        seed: EpisodeSeed,
    ) -> Result<Self, WorldError> {
        if !(1..=msg::ids::MAX_VEHICLES).contains(&vehicles) {
            return Err(WorldError::Vehicles(vehicles));
        }
        let spec = task.area;
        check_collision_radius(config, &spec)?;
        let start_order = StartOrder::new(&spec, config.cp_ne_m);
        let layout = generate_in_order(&start_order, config, &spec, vehicles, seed.layout)?;
        Self::with_layout_in_order(config, task, layout, seed.noise, start_order)
    }

    /// A world on a given layout (a hand-built scenario, or one generated elsewhere), one
    /// vehicle per start cell, detector noise stream `noise`. [`Self::reset`] later draws layouts
    /// from seeds again.
    pub fn with_layout(
        config: &WorldConfig,
        task: &TaskConfig,
        layout: Layout,
        noise: u64,
    ) -> Result<Self, WorldError> {
        let start_order = StartOrder::new(&task.area, config.cp_ne_m);
        Self::with_layout_in_order(config, task, layout, noise, start_order)
    }

    fn with_layout_in_order(
        config: &WorldConfig,
        task: &TaskConfig,
        layout: Layout,
        noise: u64,
        start_order: StartOrder,
    ) -> Result<Self, WorldError> {
        let vehicles = layout.starts.len();
        if !(1..=msg::ids::MAX_VEHICLES).contains(&vehicles) {
            return Err(WorldError::Vehicles(vehicles));
        }
        if layout.map.spec() != &task.area {
            return Err(WorldError::Config(InvalidValue::new(
                "task.area",
                format!("{:?}", task.area),
                format!("the layout's area {:?}", layout.map.spec()),
            )));
        }
        check_collision_radius(config, &task.area)?;
        let spec = task.area;
        let seed = EpisodeSeed::new(layout.seed, noise);
        let side = task.observation.reading_side();
        let empty_reading = EgoReading::empty(side, Cell::default()).ok_or_else(|| {
            WorldError::Config(InvalidValue::new(
                "task.observation.grid_side",
                side,
                "odd, 1 ..= 21",
            ))
        })?;
        let neighbourhoods = Neighbourhoods::new(&layout.map);
        let mut world = Self {
            config: *config,
            task: *task,
            model: KinematicModel::new(config.kinematics, task.episode.decision_period, &spec),
            seed,
            occlusion: BuildingOcclusion::from_layout(&layout),
            victims: Victims::new(&spec, &layout.victims),
            detector: Detector::new(config.detector, seed.detector_rng()),
            layout,
            start_order,
            vehicles: vec![VehicleState::default(); vehicles],
            evaluated_ne_m: vec![[0.0; 2]; vehicles],
            own_maps: vec![ExploredMap::new(&spec); vehicles],
            team_map: ExploredMap::new(&spec),
            readings: vec![empty_reading; vehicles],
            cells: vec![Cell::default(); vehicles],
            neighbourhoods,
            contacts: ContactGrid::new(),
            occupancy: Vec::new(),
            outside: Vec::new(),
            outcome: StepOutcome {
                uavs: vec![UavStep::default(); vehicles],
                ..StepOutcome::default()
            },
            steps: 0,
        };
        world.place_at_starts();
        Ok(world)
    }

    /// A new episode on the layout of `seed` (same vehicle count and configs).
    pub fn reset(&mut self, seed: EpisodeSeed) -> Result<(), WorldError> {
        let spec = self.task.area;
        let layout = generate_in_order(
            &self.start_order,
            &self.config,
            &spec,
            self.vehicles.len(),
            seed.layout,
        )?;
        self.seed = seed;
        self.occlusion = BuildingOcclusion::from_layout(&layout);
        self.victims = Victims::new(&spec, &layout.victims);
        self.detector = Detector::new(self.config.detector, seed.detector_rng());
        self.neighbourhoods.rebuild(&layout.map);
        self.layout = layout;
        for map in &mut self.own_maps {
            map.clear();
        }
        self.team_map.clear();
        self.place_at_starts();
        Ok(())
    }

    fn place_at_starts(&mut self) {
        for (i, v) in self.vehicles.iter_mut().enumerate() {
            let start = self.layout.start_position(i).unwrap_or_default();
            *v = VehicleState::at_rest(start, 0.0);
            self.evaluated_ne_m[i] = start;
        }
        self.steps = 0;
        let n = self.vehicles.len();
        self.outcome.step = 0;
        self.outcome.done = false;
        self.outcome.team = StepMetrics::default();
        self.outcome.uavs.clear();
        self.outcome.uavs.resize(n, UavStep::default());
        self.sense_from_poses();
    }

    /// Advances every vehicle one decision period with the kinematic model towards its
    /// setpoint (`setpoints[i]` for vehicle `i`, NED), then scores the step and applies the
    /// collision response (see the [module docs](self)).
    pub fn step(&mut self, setpoints: &[VelocitySetpoint]) -> Result<&StepOutcome, WorldError> {
        self.check_running()?;
        if setpoints.len() != self.vehicles.len() {
            return Err(WorldError::SetpointCount {
                expected: self.vehicles.len(),
                got: setpoints.len(),
            });
        }
        for (v, sp) in self.vehicles.iter_mut().zip(setpoints) {
            self.model.advance(v, sp);
        }
        self.score();
        let stop = self.config.kinematics.collision_response == CollisionResponse::Stop;
        for (i, u) in self.outcome.uavs.iter().enumerate() {
            if stop && u.collisions() > 0 {
                // Back where it started the step, in the cell `cells[i]` already holds.
                let v = &mut self.vehicles[i];
                v.position_ne_m = self.evaluated_ne_m[i];
                v.velocity_ne_m_s = [0.0; 2];
            } else {
                // Where it was scored, in the cell it was scored in.
                self.cells[i] = u.cell;
            }
        }
        self.finish();
        Ok(&self.outcome)
    }

    /// Moves vehicle `index` to a pose computed elsewhere (the quadrotor physics), keeping its
    /// velocity field as is. Call it for every vehicle, then [`Self::evaluate_step`].
    pub fn set_vehicle_pose(
        &mut self,
        index: usize,
        position_ne_m: [f64; 2],
        heading_rad: f64,
    ) -> Result<(), WorldError> {
        let v = self.vehicle_mut(index)?;
        if !(position_ne_m.iter().all(|x| x.is_finite()) && heading_rad.is_finite()) {
            return Err(WorldError::NonFinitePose(index));
        }
        v.position_ne_m = position_ne_m;
        v.heading_rad = wrap_pi(heading_rad);
        Ok(())
    }

    /// Sets vehicle `index`'s velocity field to one computed elsewhere (the quadrotor physics),
    /// so its observation's velocity terms describe it. Only the observation reads it under
    /// external motion; [`Self::step`] starts from it.
    pub fn set_vehicle_velocity(
        &mut self,
        index: usize,
        velocity_ne_m_s: [f64; 2],
    ) -> Result<(), WorldError> {
        let v = self.vehicle_mut(index)?;
        if !velocity_ne_m_s.iter().all(|x| x.is_finite()) {
            return Err(WorldError::NonFinitePose(index));
        }
        v.velocity_ne_m_s = velocity_ne_m_s;
        Ok(())
    }

    fn vehicle_mut(&mut self, index: usize) -> Result<&mut VehicleState, WorldError> {
        let vehicles = self.vehicles.len();
        self.vehicles
            .get_mut(index)
            .ok_or(WorldError::NoSuchVehicle { index, vehicles })
    }

    /// Scores the step that ended at the current poses (set by [`Self::set_vehicle_pose`])
    /// with the same rules as [`Self::step`], without moving anything.
    pub fn evaluate_step(&mut self) -> Result<&StepOutcome, WorldError> {
        self.check_running()?;
        self.score();
        for (cell, u) in self.cells.iter_mut().zip(&self.outcome.uavs) {
            *cell = u.cell;
        }
        self.finish();
        Ok(&self.outcome)
    }

    fn check_running(&self) -> Result<(), WorldError> {
        let horizon = self.task.episode.horizon_steps;
        if self.steps >= horizon {
            Err(WorldError::EpisodeOver(horizon))
        } else {
            Ok(())
        }
    }

    /// Rules 1-5 of the module docs, on the current poses.
    fn score(&mut self) {
        let spec = self.task.area;
        let radius = self.task.footprint_radius_cells;
        let mut team = StepMetrics::default();
        // The cells of the new poses first, in a loop of their own: each is a division and a
        // floor, and everything a UAV's scoring does depends on its cell. Side by side the
        // divisions overlap; inside the scoring loop each waited for the vehicle before.
        for (u, v) in self.outcome.uavs.iter_mut().zip(&self.vehicles) {
            u.cell = spec.cell_unbounded(v.position_ne_m);
        }
        // Zipped rather than indexed: no bounds check per vehicle and field.
        let per_vehicle = self
            .vehicles
            .iter()
            .zip(self.outcome.uavs.iter_mut())
            .zip(self.own_maps.iter_mut())
            .zip(self.evaluated_ne_m.iter().zip(&self.cells));
        for (((v, out), own), (&from, &from_cell)) in per_vehicle {
            let position = v.position_ne_m;
            let cell = out.cell;
            let mut u = UavStep {
                cell,
                ..UavStep::default()
            };
            let mut eye = Footprint {
                own,
                team: &mut self.team_map,
                victims: &mut self.victims,
                detector: &mut self.detector,
            };
            if radius == 0 {
                // The default footprint, the cell below, without the loops' bookkeeping.
                eye.look(cell, &mut u);
            } else {
                // The footprint cells row-major, as `task::grid::footprint_cells` gives them.
                let r = i32::from(radius);
                for dn in -r..r + 1 {
                    for de in -r..r + 1 {
                        eye.look(cell.offset(dn, de), &mut u);
                    }
                }
            }
            if self.neighbourhoods.enters_blocked_between(
                &self.layout.map,
                from,
                position,
                from_cell,
                cell,
            ) {
                u.collisions_obstacle = 1;
            }
            team.cells_new += u.cells_new;
            team.victims_new += u.victims_new;
            team.detections += u.detections;
            team.false_alarms += u.false_alarms;
            team.collisions_obstacle += u.collisions_obstacle;
            *out = u;
        }
        let uavs = &mut self.outcome.uavs;
        team.collisions_uav = self.contacts.for_each_contact(
            &self.vehicles,
            self.config.collision_radius_m,
            |i, j| {
                uavs[i].collisions_uav += 1;
                uavs[j].collisions_uav += 1;
            },
        );
        let weights = self.task.reward;
        for u in uavs.iter_mut() {
            u.terms = reward(&weights, &u.reward_counts());
            team.reward += f64::from(u.terms.total());
        }
        self.steps += 1;
        team.step = self.steps;
        team.cells_explored = self.team_map.count();
        team.victims_found = self.victims.found_count();
        self.outcome.step = self.steps;
        self.outcome.done = self.steps >= self.task.episode.horizon_steps;
        self.outcome.team = team;
    }

    /// After the response: remember the poses and take the sensor readings there. The caller
    /// has already set `cells` to the cells of the current poses (known from the scoring: each
    /// is the cell it was scored in, or, put back, the cell it started the step in), which
    /// saves a division per axis and vehicle.
    fn finish(&mut self) {
        for (e, v) in self.evaluated_ne_m.iter_mut().zip(&self.vehicles) {
            *e = v.position_ne_m;
        }
        debug_assert!(
            self.cells
                .iter()
                .zip(&self.vehicles)
                .all(|(&c, v)| c == self.task.area.cell_unbounded(v.position_ne_m))
        );
        self.sense(SameMap::Yes);
    }

    /// The cells of the current poses into `cells`, then [`Self::sense`].
    fn sense_from_poses(&mut self) {
        let spec = self.task.area;
        for (cell, v) in self.cells.iter_mut().zip(&self.vehicles) {
            *cell = spec.cell_unbounded(v.position_ne_m);
        }
        self.sense(SameMap::No);
    }

    /// The readings at the current poses (whose cells `cells` holds): obstacles from the map,
    /// other vehicles whose cell is within the sensing range (Chebyshev, cells) of this one's.
    /// With [`SameMap::Yes`] (the map is the one the readings were last sensed on) a reading
    /// whose centre has not moved keeps its obstacle rows and only has its vehicles cleared.
    fn sense(&mut self, same_map: SameMap) {
        let spec = self.task.area;
        let range = u32::from(self.task.observation.vehicle_range_cells);
        let map = &self.layout.map;
        if self.cells.len() < SENSE_GRID_FROM {
            for (reading, &center) in self.readings.iter_mut().zip(&self.cells) {
                resense(reading, map, center, same_map);
            }
            // The range is symmetric, so each pair is compared once and marked in both.
            // Within range on an axis: the difference shifted by the range is at most twice
            // the range, unsigned (in i64, so no cell's difference can wrap).
            let within = |a: i32, b: i32| {
                (i64::from(a) - i64::from(b) + i64::from(range)) as u64 <= 2 * u64::from(range)
            };
            let cells = &self.cells;
            for (i, &a) in cells.iter().enumerate() {
                for (j, &b) in cells.iter().enumerate().skip(i + 1) {
                    if within(a.row, b.row) & within(a.col, b.col) {
                        self.readings[i].mark_vehicle(b);
                        self.readings[j].mark_vehicle(a);
                    }
                }
            }
            return;
        }
        // Larger teams: a count of vehicles per cell of the area, so each reading looks at the
        // cells its sensor covers (N x (2 range + 1)^2 lookups, whatever the density), not at
        // every other vehicle. The few vehicles outside the area are compared one by one.
        let occupancy = &mut self.occupancy;
        occupancy.resize(spec.cell_count(), 0);
        self.outside.clear();
        for (j, &c) in self.cells.iter().enumerate() {
            match spec.index(c) {
                Some(k) => occupancy[k] += 1,
                None => self.outside.push((c, j)),
            }
        }
        let reach = i32::try_from(range).unwrap_or(i32::MAX);
        for (i, reading) in self.readings.iter_mut().enumerate() {
            let center = self.cells[i];
            resense(reading, map, center, same_map);
            let own = spec.index(center);
            for dn in -reach..=reach {
                for de in -reach..=reach {
                    let cell = center.offset(dn, de);
                    if let Some(k) = spec.index(cell) {
                        let others = occupancy[k] - u32::from(own == Some(k));
                        if others > 0 {
                            reading.mark_vehicle(cell);
                        }
                    }
                }
            }
            for &(cell, j) in &self.outside {
                if j != i && cell.chebyshev(center) <= range {
                    reading.mark_vehicle(cell);
                }
            }
        }
        // back to all zeros for the next step, touching only the cells counted
        for &c in &self.cells {
            if let Some(k) = spec.index(c) {
                occupancy[k] = 0;
            }
        }
    }

    /// The world config.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The task config.
    pub fn task(&self) -> &TaskConfig {
        &self.task
    }

    /// The seed of this episode.
    pub fn seed(&self) -> EpisodeSeed {
        self.seed
    }

    /// The area geometry.
    pub fn spec(&self) -> &GridSpec {
        &self.task.area
    }

    /// The layout (map, buildings, victims, starts, CP).
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The static map.
    pub fn map(&self) -> &GridMap {
        &self.layout.map
    }

    /// The CP position, `[north_m, east_m]`.
    pub fn cp_ne_m(&self) -> [f64; 2] {
        self.layout.cp_ne_m
    }

    /// The shadow-zone predicate for the link model.
    pub fn occlusion(&self) -> &BuildingOcclusion {
        &self.occlusion
    }

    /// Whether vehicle `index` at its true position cannot reach the CP (shadow zone).
    pub fn is_shadowed(&self, index: usize) -> bool {
        self.vehicles.get(index).is_some_and(|v| {
            self.occlusion
                .is_blocked(v.position_ne_m, self.layout.cp_ne_m)
        })
    }

    /// The kinematic model.
    pub fn model(&self) -> &KinematicModel {
        &self.model
    }

    /// Number of vehicles.
    pub fn vehicle_count(&self) -> usize {
        self.vehicles.len()
    }

    /// All vehicle states, by index.
    pub fn vehicles(&self) -> &[VehicleState] {
        &self.vehicles
    }

    /// Victims and which are found.
    pub fn victims(&self) -> &Victims {
        &self.victims
    }

    /// The team's explored map.
    pub fn team_map(&self) -> &ExploredMap {
        &self.team_map
    }

    /// Vehicle `index`'s own explored map.
    pub fn own_map(&self, index: usize) -> Option<&ExploredMap> {
        self.own_maps.get(index)
    }

    /// Vehicle `index`'s sensor reading at its current pose (what `HMAAC_EGO_GRID` carries:
    /// `reading.to_wire(header)`).
    pub fn reading(&self, index: usize) -> Option<&EgoReading> {
        self.readings.get(index)
    }

    /// [`Self::observation_input`] of every vehicle, by index (one pass, no lookup per vehicle).
    pub fn observation_inputs(&self) -> impl ExactSizeIterator<Item = ObservationInput<'_>> + '_ {
        self.vehicles
            .iter()
            .zip(&self.readings)
            .zip(&self.own_maps)
            .map(|((v, reading), own_map)| observation_input(v, reading, own_map))
    }

    /// Everything vehicle `index`'s observation is built from (true pose and velocity, reading,
    /// own map).
    pub fn observation_input(&self, index: usize) -> Option<ObservationInput<'_>> {
        let v = self.vehicles.get(index)?;
        Some(observation_input(
            v,
            &self.readings[index],
            &self.own_maps[index],
        ))
    }

    /// Steps done in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Whether the horizon has been reached.
    pub fn is_done(&self) -> bool {
        self.steps >= self.task.episode.horizon_steps
    }

    /// The last step's outcome (all zero right after `new` / `reset`).
    pub fn last_outcome(&self) -> &StepOutcome {
        &self.outcome
    }
}
