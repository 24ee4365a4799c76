//! The HMAAC pilot: the frozen actor `mu_i(o_i, a_c)` flying on the observation the shared task
//! spec builds. Per decision step it
//! 1. updates this UAV's own explored map from the simulator's step result (the camera
//!    footprint around the reported cell) and its ego reading from the ego grid;
//! 2. builds `o_i` with `task::ObservationBuilder` (the same builder the lab trains with);
//! 3. runs the actor on `o_i` and the newest coordination action held for its episode (zeros
//!    before the first of the episode: the step protocol, [`policy::step_protocol`]);
//! 4. scales the action with `task::ActionScaler` (world or body frame, per the task config)
//!    into a velocity request, and returns the observation for upload to the CP.
//!
//! With learning attached ([`ActorPilot::with_learning`]) it also completes the previous
//! step's transition `<o, a, a_c, r, o', a_c'>` (the step protocol's [`Acted`], completed with
//! the `a_c'` acted on now) and hands it, with a request for `dQ/da_c` at
//! the current step, to the learner thread ([`crate::learning`]); `r` is the simulator's
//! HMAAC_STEP_RESULT reward when one arrived, else the task's reward computed from this UAV's
//! own explored map (cells new to *its own* map; no victims or collisions known locally).
//! Without a step result the own map is marked at the cell under the vehicle's position; the
//! first step result clears what was marked so (the simulator's episode starts then). With
//! actor learning on, OU exploration noise is added to the action and the actor snapshots the
//! learner sends are swapped in between steps. Computed gradients go out through
//! [`Pilot::poll_uploads`].

use msg::HmaacMessage;
use msg::ids::{Target, VehicleId};
use msg::onboard_to_ground::{CoordinationGradient, Observation};
use policy::step_protocol::{self, Acted};
use policy::{ActorHead, FrozenActor, OuConfig, OuNoise};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use task::observation::ObservationHeader;
use task::reward::{RewardCounts, RewardWeights, reward};
use task::{
    ActionScaler, Cell, EgoReading, ExploredMap, GridSpec, ObservationBuilder, ObservationInput,
    TaskConfig,
};

use crate::learning::{GradientRequest, LearnerLink, OwnedTransition, StepJob};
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
    /// How the actor's output becomes a velocity action (tanh, or a Gumbel head's moves).
    head: ActorHead,
    /// The draws of a sampling Gumbel head (`discrete_sample`), seeded by the vehicle index.
    frozen_rng: ChaCha8Rng,
    /// The temperature of those draws (`[net] discrete_sample_temperature`).
    sample_temperature: f32,
    builder: ObservationBuilder,
    scaler: ActionScaler,
    own_map: ExploredMap,
    /// `share_team_map`: the own map merged with the CP's team map of this episode, the
    /// observation's explored channel (`None`: the own map).
    known: Option<ExploredMap>,
    reading: EgoReading,
    footprint: u8,
    obs: Vec<f32>,
    zeros: Vec<f32>,
    vehicle: VehicleId,
    cp: Target,
    episode: u32,
    /// A step result has arrived: the simulator's world paces this pilot.
    sim_paced: bool,
    area: GridSpec,
    weights: RewardWeights,
    learning: Option<Learning>,
}

/// The learning side of the pilot.
#[derive(Debug)]
struct Learning {
    link: LearnerLink,
    /// `(o, a, a_c)` of the previous step, waiting for `r`, `o'` and `a_c'`.
    prev: Option<Acted>,
    /// OU exploration noise and its RNG (actor learning only).
    noise: Option<(OuNoise, ChaCha8Rng)>,
}

impl ActorPilot {
    /// A pilot for `vehicle` flying `actor` (whose input is the task's observation followed by
    /// `coord_dim` coordination values, whose output `head` turns into an action: three tanh
    /// values, or a Gumbel head's logits whose largest entry is the move, see
    /// [`policy::discrete`]), uploading to the CP with system id `cp_system_id`.
    pub fn new(
        actor: FrozenActor,
        head: ActorHead,
        coord_dim: usize,
        task: &TaskConfig,
        vehicle: VehicleId,
        cp_system_id: u8,
    ) -> Result<Self, PilotError> {
        let builder = ObservationBuilder::new(task);
        let obs_len = builder.layout().len();
        let dims = actor.dims();
        if dims.obs != obs_len || dims.coord != coord_dim || dims.action != head.output_dim(3) {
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
            head,
            frozen_rng: ChaCha8Rng::seed_from_u64(0xd15c ^ vehicle.index() as u64),
            sample_temperature: 1.0,
            builder,
            scaler: ActionScaler::new(task),
            own_map: ExploredMap::new(&task.area),
            known: None,
            reading,
            footprint: task.footprint_radius_cells,
            obs: vec![0.0; obs_len],
            zeros: vec![0.0; coord_dim],
            vehicle,
            cp: Target::cp(cp_system_id),
            episode: 0,
            sim_paced: false,
            area: task.area,
            weights: task.reward,
            learning: None,
        })
    }

    /// Attaches the learner thread: transitions and gradient requests go to `link`; with
    /// `explore` (actor learning), actions get OU noise of that config, seeded by `seed`.
    pub fn with_learning(mut self, link: LearnerLink, explore: Option<(OuConfig, u64)>) -> Self {
        let noise = explore.map(|(config, seed)| {
            (
                OuNoise::new(3, config),
                ChaCha8Rng::seed_from_u64(seed ^ self.vehicle.index() as u64),
            )
        });
        self.learning = Some(Learning {
            link,
            prev: None,
            noise,
        });
        self
    }

    /// Builds the observation's explored channel from the own map merged with the CP's team
    /// map of the pilot's episode (`[net] share_team_map`, as the lab trains it).
    pub fn with_team_map(mut self) -> Self {
        self.known = Some(ExploredMap::new(&self.area));
        self
    }

    /// Draws a sampling Gumbel head's frozen moves from `softmax(logits / temperature)`
    /// (`[net] discrete_sample_temperature`, as `lab eval` flies them; default 1).
    pub fn with_sample_temperature(mut self, temperature: f32) -> Self {
        self.sample_temperature = temperature;
        self
    }

    /// The learner link, if learning is attached.
    pub fn learner(&self) -> Option<&LearnerLink> {
        self.learning.as_ref().map(|l| &l.link)
    }

    /// This UAV's own explored map.
    pub fn own_map(&self) -> &ExploredMap {
        &self.own_map
    }
}

impl Pilot for ActorPilot {
    fn decide(&mut self, input: &DecisionInput<'_>) -> Decision {
        if let Some(actor) = self.learning.as_ref().and_then(|l| l.link.take_actor()) {
            self.actor = actor;
        }
        let new_cells = match input.last_result {
            Some(result) => {
                // The first result starts the simulator's episode like a new one: cells marked
                // from the position before it (timer-paced decisions while the world waits for
                // OFFBOARD) are not in the world's map of this UAV, so they go.
                if result.episode != self.episode || !self.sim_paced {
                    self.sim_paced = true;
                    self.episode = result.episode;
                    self.own_map.clear();
                    if let Some(l) = &mut self.learning {
                        // the world was reset: the open transition does not continue
                        l.prev = None;
                        if let Some((noise, _)) = &mut l.noise {
                            noise.reset();
                        }
                    }
                }
                if result.step == 0 {
                    // the episode's start (sitl's step 0): nothing explored yet, as in the lab's
                    // world before its first step
                    0
                } else {
                    let cell = Cell {
                        row: i32::from(result.cell.0),
                        col: i32::from(result.cell.1),
                    };
                    self.own_map.mark_footprint(cell, self.footprint)
                }
            }
            None => self
                .area
                .cell_at([input.position_ned_m[0], input.position_ned_m[1]])
                .map_or(0, |cell| self.own_map.mark_footprint(cell, self.footprint)),
        };
        if let Some(grid) = input.ego_grid
            && let Ok(reading) = EgoReading::from_wire(grid)
        {
            self.reading = reading;
        }
        let explored = match &mut self.known {
            Some(known) => {
                known.clone_from(&self.own_map);
                if let Some((episode, team)) = input.team_map
                    && episode == self.episode
                {
                    // a map of another area merges nothing
                    known.merge(team);
                }
                &*known
            }
            None => &self.own_map,
        };
        let observation = ObservationInput {
            position_ne_m: [input.position_ned_m[0], input.position_ned_m[1]],
            velocity_ne_m_s: [input.velocity_ned_m_s[0], input.velocity_ned_m_s[1]],
            heading_rad: input.yaw_rad,
            reading: &self.reading,
            own_map: explored,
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
        // the newest a_c of the episode flown (one of the last episode counts as none)
        let key = input
            .coordination_key
            .map(|(episode, step)| (u64::from(episode), step));
        let held = step_protocol::in_episode(key.zip(input.coordination), u64::from(self.episode))
            .map(|(_, c)| c)
            .filter(|c| c.len() == self.zeros.len());
        let coord = held.unwrap_or(&self.zeros);
        let raw = self.actor.act(&self.obs, coord);
        // `stored`: what the critic takes (the action, or the Gumbel head's one-hot move)
        let (mut action, mut stored) = (self.head.to_action(raw), Vec::new());
        if let ActorHead::Gumbel { sample, .. } = self.head {
            let mut logits = raw.to_vec();
            // exploring (actor learning) or a sampling head: a Gumbel-max draw of the move
            // (exploring draws at the training temperature, 1; a frozen head at its own)
            let rng = match self.learning.as_mut().and_then(|l| l.noise.as_mut()) {
                Some((_, rng)) => Some((rng, 1.0)),
                None => sample.then_some((&mut self.frozen_rng, self.sample_temperature)),
            };
            if let Some((rng, t)) = rng {
                logits.iter_mut().for_each(|l| {
                    *l = policy::discrete::scaled_logit(*l, t) + policy::random::gumbel(rng);
                });
            }
            action = self.head.to_action(&logits);
            let best = policy::gumbel::argmax(&logits);
            stored = (0..logits.len())
                .map(|j| f32::from(u8::from(j == best)))
                .collect();
        }
        if let Some(l) = &mut self.learning {
            if let (ActorHead::Tanh, Some((noise, rng))) = (self.head, &mut l.noise) {
                for (a, n) in action.iter_mut().zip(noise.sample(rng)) {
                    *a = (*a + n).clamp(-1.0, 1.0);
                }
            }
            if stored.is_empty() {
                stored = action.to_vec();
            }
            let r = match input.last_result {
                Some(result) => result.reward,
                None => reward(
                    &self.weights,
                    &RewardCounts {
                        cells_new: new_cells,
                        victims_new: 0,
                        collisions: 0,
                    },
                )
                .total(),
            };
            let transition: Option<OwnedTransition> = l
                .prev
                .take()
                .map(|acted| acted.stepped(r, self.obs.clone()).complete(coord));
            let gradient = held
                .zip(input.coordination_key)
                .map(|(c, (episode, step))| GradientRequest {
                    episode,
                    step,
                    obs: self.obs.clone(),
                    coord: c.to_vec(),
                });
            l.prev = Some(Acted {
                obs: self.obs.clone(),
                action: stored,
                coord: coord.to_vec(),
            });
            if transition.is_some() || gradient.is_some() {
                l.link.offer(StepJob {
                    transition,
                    gradient,
                });
            }
        }
        let position = [input.position_ned_m[0], input.position_ned_m[1]];
        let scaled = self.scaler.scale(action, input.yaw_rad, position).setpoint;
        Decision {
            request: [scaled.v_north_m_s, scaled.v_east_m_s, scaled.yaw_rate_rad_s],
            upload: Some(upload),
        }
    }

    fn poll_uploads(&mut self, out: &mut Vec<HmaacMessage>) {
        let Some(l) = &self.learning else { return };
        while let Some(g) = l.link.take_gradient() {
            out.push(HmaacMessage::CoordinationGradient(CoordinationGradient {
                target: self.cp,
                step: g.step,
                episode: g.episode,
                vehicle: self.vehicle,
                gradient: g.gradient,
            }));
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use msg::sitl_to_onboard::StepResult;
    use rand::SeedableRng;
    use settings::Validate;

    fn task() -> TaskConfig {
        task::RawTaskConfig::default().validate().unwrap()
    }

    fn actor(obs: usize, coord: usize) -> FrozenActor {
        let net = policy::RawNetConfig::default().validate().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        net.build_actor(obs, coord, 3, &mut rng).freeze()
    }

    /// A pilot for vehicle 0 flying a fresh tanh actor on the default task.
    fn tanh_pilot() -> ActorPilot {
        let task = task();
        let obs_len = ObservationBuilder::new(&task).layout().len();
        let v = VehicleId::new(0).unwrap();
        ActorPilot::new(actor(obs_len, 8), ActorHead::Tanh, 8, &task, v, 240).unwrap()
    }

    fn input<'a>(coordination: Option<&'a [f32]>) -> DecisionInput<'a> {
        DecisionInput {
            step: 4,
            position_ned_m: [52.5, 97.5, -10.0],
            velocity_ned_m_s: [1.0, -0.5, 0.0],
            yaw_rad: 0.3,
            ego_grid: None,
            last_result: None,
            coordination,
            coordination_key: coordination.map(|_| (0, 3)),
            team_map: None,
        }
    }

    #[test]
    fn with_the_team_map_the_explored_channel_shows_the_cps_cells_of_this_episode() {
        use task::observation::CHANNEL_EXPLORED;
        let task = task();
        let obs_len = ObservationBuilder::new(&task).layout().len();
        let v = VehicleId::new(0).unwrap();
        let explored_at = |pilot: &mut ActorPilot, team: Option<(u32, &ExploredMap)>| {
            let decision = pilot.decide(&DecisionInput {
                team_map: team,
                ..input(None)
            });
            let mut o = vec![0.0; obs_len];
            decision.upload.unwrap().write_vector(&mut o);
            // grid row 2, column 3: one cell north of the reading's centre
            let layout = ObservationBuilder::new(&task).layout().to_owned();
            o[layout.grid_index(CHANNEL_EXPLORED, 2, 3).unwrap()]
        };
        // no ego grid has come: the grid is centred on cell (0, 0); the CP knows (1, 0) explored
        let mut team = ExploredMap::new(&task.area);
        team.mark(Cell { row: 1, col: 0 });
        let mut plain =
            ActorPilot::new(actor(obs_len, 8), ActorHead::Tanh, 8, &task, v, 240).unwrap();
        assert_eq!(
            explored_at(&mut plain, Some((0, &team))),
            0.0,
            "own map only"
        );
        let mut shared = ActorPilot::new(actor(obs_len, 8), ActorHead::Tanh, 8, &task, v, 240)
            .unwrap()
            .with_team_map();
        assert_eq!(explored_at(&mut shared, Some((0, &team))), 1.0);
        assert_eq!(
            explored_at(&mut shared, Some((5, &team))),
            0.0,
            "another episode's map"
        );
        assert_eq!(explored_at(&mut shared, None), 0.0);
        assert_eq!(
            shared.own_map().count(),
            1,
            "the own map stays the UAV's own"
        );
    }

    #[test]
    fn flies_within_the_task_limits_and_uploads_its_observation() {
        let task = task();
        let obs_len = ObservationBuilder::new(&task).layout().len();
        let v = VehicleId::new(2).unwrap();
        let mut pilot =
            ActorPilot::new(actor(obs_len, 8), ActorHead::Tanh, 8, &task, v, 240).unwrap();
        let a_c = [0.5f32; 8];
        let d = pilot.decide(&input(Some(&a_c)));
        let speed = d.request[0].hypot(d.request[1]);
        assert!(speed <= task.action.max_speed_m_s + 1e-9, "{d:?}");
        assert!(d.request[2].abs() <= task.action.max_yaw_rate_rad_s + 1e-9);
        let upload = d.upload.unwrap();
        assert_eq!(
            (upload.vehicle, upload.step, upload.layout),
            (v, 4, task::observation::LAYOUT_VERSION)
        );
        assert_eq!(upload.vector_len(), obs_len);
        // without a coordination action (or a wrong-sized one) it flies on zeros, deterministically
        let a = pilot.decide(&input(None)).request;
        let b = pilot.decide(&input(Some(&[1.0; 3]))).request;
        assert_eq!(a, b);
    }

    /// A step result of vehicle 0 in episode 0 (reward 1, one new cell).
    pub(crate) fn result(step: u32, cell: (i16, i16)) -> StepResult {
        StepResult {
            target: Target::onboard(VehicleId::new(0).unwrap()),
            step,
            episode: 0,
            vehicle: VehicleId::new(0).unwrap(),
            reward: 1.0,
            terms: Default::default(),
            cell,
            cells_new: 1,
            victims_detected: 0,
            victims_new: 0,
            collisions_uav: 0,
            collisions_obstacle: 0,
            done: false,
        }
    }

    #[test]
    fn the_first_step_result_drops_cells_marked_before_the_episode() {
        let mut pilot = tanh_pilot();
        // before the world starts: timer-paced, marked at the position (cell (10, 19))
        pilot.decide(&input(None));
        assert_eq!(pilot.own_map().count(), 1);
        // the world's step 1 saw it in cell (10, 18): only that one is the world's
        let first = result(1, (10, 18));
        let mut i = input(None);
        i.last_result = Some(&first);
        pilot.decide(&i);
        assert_eq!(pilot.own_map().count(), 1);
        assert!(pilot.own_map().bits().get(10, 18) && !pilot.own_map().bits().get(10, 19));
        // later results of the same episode add up
        let second = result(2, (10, 17));
        i.last_result = Some(&second);
        pilot.decide(&i);
        assert_eq!(pilot.own_map().count(), 2);
    }

    #[test]
    fn it_flies_on_zeros_until_the_first_coordination_action_of_its_episode() {
        let mut pilot = tanh_pilot();
        let a_c = [0.5f32; 8];
        let mut episode_1 = result(1, (10, 19));
        episode_1.episode = 1;
        let decide = |pilot: &mut ActorPilot, key: Option<(u32, u32)>| {
            let mut i = input(key.map(|_| &a_c[..]));
            i.coordination_key = key;
            i.last_result = Some(&episode_1);
            pilot.decide(&i).request
        };
        let zeros = decide(&mut pilot, None);
        assert_eq!(
            decide(&mut pilot, Some((0, 40))),
            zeros,
            "the last episode's a_c"
        );
        assert_ne!(decide(&mut pilot, Some((1, 0))), zeros, "this episode's");
    }

    #[test]
    fn a_mismatched_actor_is_refused() {
        let task = task();
        let obs_len = ObservationBuilder::new(&task).layout().len();
        let err = ActorPilot::new(
            actor(obs_len + 1, 8),
            ActorHead::Tanh,
            8,
            &task,
            VehicleId::new(0).unwrap(),
            240,
        )
        .unwrap_err();
        assert!(matches!(err, PilotError::Shape { .. }), "{err}");
    }

    #[test]
    fn with_learning_it_feeds_transitions_and_uploads_gradients_for_the_held_step() {
        let task = task();
        let obs_len = ObservationBuilder::new(&task).layout().len();
        let raw: policy::RawNetConfig = toml::from_str(
            "actor_hidden = [16]\ncritic_state_hidden = [8]\ncritic_action_hidden = [8]\n\
             critic_hidden = [16]\nbatch_size = 2\nreplay_capacity = 32\n",
        )
        .unwrap();
        let net = raw.validate().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let learner = policy::UavLearner::new(&net, obs_len, 3, &mut rng);
        let frozen = learner.actor().freeze();
        let v = VehicleId::new(1).unwrap();
        let params = crate::learning::LearningParams {
            vehicle: v,
            actor: false,
            queue_steps: 64,
            actor_sync_updates: 1,
            seed: 2,
        };
        let (link, thread) = crate::learning::spawn(learner, params).unwrap();
        let mut pilot = ActorPilot::new(frozen, ActorHead::Tanh, 8, &task, v, 240)
            .unwrap()
            .with_learning(link, None);
        let a_c = [0.25f32; 8];
        let mut uploads = Vec::new();
        for step in 0..6u32 {
            let mut i = input(Some(&a_c));
            i.step = step;
            // flies east one cell per step: each step explores a cell new to its own map
            i.position_ned_m[1] = 2.5 + 5.0 * f64::from(step);
            pilot.decide(&i);
        }
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while uploads.is_empty() && std::time::Instant::now() < deadline {
            pilot.poll_uploads(&mut uploads);
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let Some(HmaacMessage::CoordinationGradient(g)) = uploads.first() else {
            panic!("a gradient upload: {uploads:?}")
        };
        assert_eq!(
            (g.vehicle, g.episode, g.step, g.gradient.len()),
            (v, 0, 3, 8)
        );
        assert_eq!(
            pilot.own_map().count(),
            6,
            "marked from the position without a simulator"
        );
        drop(pilot);
        let report = thread.join();
        assert_eq!(report.steps_queued, 6);
        assert_eq!(report.transitions, 5, "the first step has no predecessor");
        assert!(report.updates > 0, "{report:?}");
    }
}
