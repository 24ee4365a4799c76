//! The HMAAC pilot: the frozen actor `mu_i(o_i, a_c)` flying on the observation the shared task
//! spec builds. Per decision step it
//! 1. updates this UAV's own explored map from the simulator's step result (the camera
//!    footprint around the reported cell) and its ego reading from the ego grid;
//! 2. builds `o_i` with `task::ObservationBuilder` (the same builder the lab trains with);
//! 3. runs the actor on `o_i` and the last coordination action held (zeros before the first);
//! 4. scales the action with `task::ActionScaler` (world or body frame, per the task config)
//!    into a velocity request, and returns the observation for upload to the CP.

use msg::ids::{Target, VehicleId};
use msg::onboard_to_ground::Observation;
use policy::FrozenActor;
use task::observation::ObservationHeader;
use task::{
    ActionScaler, Cell, EgoReading, ExploredMap, ObservationBuilder, ObservationInput, TaskConfig,
};

use crate::runtime::{Decision, DecisionInput, Pilot};

/// Why the pilot cannot fly with this actor.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PilotError {
    /// The actor was trained for another observation or coordination size.
    #[error(
        "actor input is {actor} values, but the task's observation ({obs}) plus a_c ({coord}) is {sum}"
    )]
    Shape {
        /// Actor input width.
        actor: usize,
        /// Observation length of this task config.
        obs: usize,
        /// Coordination dimension.
        coord: usize,
        /// Their sum.
        sum: usize,
    },
    /// The task's grid cannot be sensed (even or oversized side).
    #[error("the task's sensor side {0} is not usable")]
    Sensor(u8),
}

/// See the module doc.
#[derive(Debug)]
pub struct ActorPilot {
    actor: FrozenActor,
    builder: ObservationBuilder,
    scaler: ActionScaler,
    own_map: ExploredMap,
    reading: EgoReading,
    footprint: u8,
    obs: Vec<f32>,
    zeros: Vec<f32>,
    vehicle: VehicleId,
    cp: Target,
    episode: u32,
}

impl ActorPilot {
    /// A pilot for `vehicle` flying `actor` (whose input is the task's observation followed by
    /// `coord_dim` coordination values), uploading to the CP with system id `cp_system_id`.
    pub fn new(
        actor: FrozenActor,
        coord_dim: usize,
        task: &TaskConfig,
        vehicle: VehicleId,
        cp_system_id: u8,
    ) -> Result<Self, PilotError> {
        let builder = ObservationBuilder::new(task);
        let obs_len = builder.layout().len();
        let dims = actor.dims();
        if dims.obs != obs_len || dims.coord != coord_dim || dims.action != 3 {
            return Err(PilotError::Shape {
                actor: dims.obs + dims.coord,
                obs: obs_len,
                coord: coord_dim,
                sum: obs_len + coord_dim,
            });
        }
        let side = task.observation.reading_side();
        let reading =
            EgoReading::empty(side, Cell { row: 0, col: 0 }).ok_or(PilotError::Sensor(side))?;
        Ok(Self {
            actor,
            builder,
            scaler: ActionScaler::new(&task.action),
            own_map: ExploredMap::new(&task.area),
            reading,
            footprint: task.footprint_radius_cells,
            obs: vec![0.0; obs_len],
            zeros: vec![0.0; coord_dim],
            vehicle,
            cp: Target::cp(cp_system_id),
            episode: 0,
        })
    }

    /// This UAV's own explored map.
    pub fn own_map(&self) -> &ExploredMap {
        &self.own_map
    }
}

impl Pilot for ActorPilot {
    fn decide(&mut self, input: &DecisionInput<'_>) -> Decision {
        if let Some(result) = input.last_result {
            if result.episode != self.episode {
                self.episode = result.episode;
                self.own_map.clear();
            }
            let cell = Cell {
                row: i32::from(result.cell.0),
                col: i32::from(result.cell.1),
            };
            self.own_map.mark_footprint(cell, self.footprint);
        }
        if let Some(grid) = input.ego_grid
            && let Ok(reading) = EgoReading::from_wire(grid)
        {
            self.reading = reading;
        }
        let observation = ObservationInput {
            position_ne_m: [input.position_ned_m[0], input.position_ned_m[1]],
            heading_rad: input.yaw_rad,
            reading: &self.reading,
            own_map: &self.own_map,
        };
        // the buffer was sized from the same layout: writing cannot fall short
        let _ = self.builder.write(&observation, &mut self.obs);
        let upload: Observation = self.builder.wire(
            &observation,
            ObservationHeader {
                target: self.cp,
                step: input.step,
                episode: self.episode,
                vehicle: self.vehicle,
            },
        );
        let coord = input.coordination.unwrap_or(&self.zeros);
        let coord = if coord.len() == self.zeros.len() {
            coord
        } else {
            &self.zeros
        };
        let raw = self.actor.act(&self.obs, coord);
        let action = [raw[0], raw[1], raw[2]];
        let scaled = self.scaler.scale(action, input.yaw_rad).setpoint;
        Decision {
            request: [scaled.v_north_m_s, scaled.v_east_m_s, scaled.yaw_rate_rad_s],
            upload: Some(upload),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::config::Validate;
    use rand::SeedableRng;

    fn task() -> TaskConfig {
        task::RawTaskConfig::default().validate().unwrap()
    }

    fn actor(obs: usize, coord: usize) -> FrozenActor {
        let net = policy::RawNetConfig::default().validate().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        net.build_actor(obs, coord, 3, &mut rng).freeze()
    }

    fn input<'a>(coordination: Option<&'a [f32]>) -> DecisionInput<'a> {
        DecisionInput {
            step: 4,
            position_ned_m: [52.5, 97.5, -10.0],
            yaw_rad: 0.3,
            ego_grid: None,
            last_result: None,
            coordination,
        }
    }

    #[test]
    fn flies_within_the_task_limits_and_uploads_its_observation() {
        let task = task();
        let obs_len = ObservationBuilder::new(&task).layout().len();
        let v = VehicleId::new(2).unwrap();
        let mut pilot = ActorPilot::new(actor(obs_len, 8), 8, &task, v, 240).unwrap();
        let a_c = [0.5f32; 8];
        let d = pilot.decide(&input(Some(&a_c)));
        let speed = d.request[0].hypot(d.request[1]);
        assert!(speed <= task.action.max_speed_m_s + 1e-9, "{d:?}");
        assert!(d.request[2].abs() <= task.action.max_yaw_rate_rad_s + 1e-9);
        let upload = d.upload.unwrap();
        assert_eq!((upload.vehicle, upload.step, upload.layout), (v, 4, 1));
        assert_eq!(upload.vector_len(), obs_len);
        // without a coordination action (or a wrong-sized one) it flies on zeros, deterministically
        let a = pilot.decide(&input(None)).request;
        let b = pilot.decide(&input(Some(&[1.0; 3]))).request;
        assert_eq!(a, b);
    }

    #[test]
    fn a_mismatched_actor_is_refused() {
        let task = task();
        let obs_len = ObservationBuilder::new(&task).layout().len();
        let err = ActorPilot::new(
            actor(obs_len + 1, 8),
            8,
            &task,
            VehicleId::new(0).unwrap(),
            240,
        )
        .unwrap_err();
        assert!(matches!(err, PilotError::Shape { .. }), "{err}");
    }
}
