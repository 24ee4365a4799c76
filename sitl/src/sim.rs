//! Every vehicle of one sitl process in one shared local frame and one search world, stepped
//! together: physics at the configured rate, MAVLink endpoints, vehicle-vehicle contact
//! (reported, never avoided), the radio, and every decision period the world's verdict on the
//! true poses, sent to each vehicle's API link as HMAAC_EGO_GRID (the depth-sensing stand-in)
//! and HMAAC_STEP_RESULT (detector, collisions, reward terms). The world is the same
//! `world::World` the lab runs, driven here by [`World::set_vehicle_pose`] and
//! [`World::evaluate_step`] instead of its kinematic model. A world that waits for OFFBOARD
//! (`wait_for_offboard`) also sends, when it starts, each vehicle's reading of its start and a
//! step result of step 0 (nothing scored yet), so the first decision is taken on the world's
//! start as the lab's first observation is.
//! Sans-I/O: datagrams in, datagrams out, time advanced by [`Sim::step`].

use std::collections::HashSet;
use std::net::SocketAddr;
use std::time::Duration;

use msg::MavMessage;
use msg::dialect::hmaac::{MavSeverity, STATUSTEXT_DATA};
use msg::ids::VehicleId;

use crate::config::Config;
use crate::control::MixerError;
use crate::dynamics::Quadrotor;
use crate::endpoint::links::LinkKind;
use crate::endpoint::{Outgoing, VehicleEndpoint};
use crate::radio::{Radio, Relayed};
use crate::results::{
    EpisodeInfo, EpisodeRecorder, EpisodeResults, LinkCount, Motion, VictimResult,
};
use crate::vehicle::Vehicle;
use msg::link::Direction;
use world::{EpisodeSeed, World, WorldError};

/// Centres closer than this are a contact, m (two Iris frames of about 0.5 m span).
pub const CONTACT_DISTANCE_M: f64 = 0.5;
/// Contacts are checked every this many physics ticks.
const CONTACT_CHECK_TICKS: u64 = 20;

/// A datagram for the runtime to send.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Emit {
    /// From a vehicle's MAVLink link.
    Link {
        /// Vehicle index.
        vehicle: usize,
        /// The datagram and where it goes.
        datagram: Outgoing,
    },
    /// Relayed by the radio: up to the CP, or down to the vehicle's onboard.
    Radio(Relayed),
}

/// Why the simulation could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The controller could not be built for these dynamics.
    #[error("building the controller")]
    Mixer(#[from] MixerError),
    /// The world could not be built (layout, vehicle count, config).
    #[error("building the world")]
    World(#[from] WorldError),
}

/// The simulation; see the module doc.
#[derive(Debug)]
pub struct Sim {
    quad: Quadrotor,
    vehicles: Vec<Vehicle>,
    endpoints: Vec<VehicleEndpoint>,
    now: Duration,
    dt: Duration,
    ticks: u64,
    in_contact: HashSet<(usize, usize)>,
    contacts: u64,
    scratch: Vec<Outgoing>,
    radio: Option<Radio>,
    relayed: Vec<Relayed>,
    world: World,
    episode_seed: EpisodeSeed,
    episode: u32,
    decision_period: Duration,
    next_decision: Duration,
    /// The world has begun stepping (always, unless waiting for OFFBOARD).
    world_started: bool,
    /// Episodes are recorded (`sitl --results`).
    record: bool,
    recorder: Option<EpisodeRecorder>,
    finished: Option<EpisodeResults>,
}

impl Sim {
    /// Vehicles on the ground at the world's start cells (the free cells nearest the CP).
    pub fn new(config: &Config) -> Result<Self, SimError> {
        let quad = Quadrotor::new(config.dynamics.clone());
        let world = World::new(
            &config.world,
            &config.task,
            config.vehicles,
            config.episode_seed,
        )?;
        let mut vehicles = Vec::with_capacity(config.vehicles);
        let mut endpoints = Vec::with_capacity(config.vehicles);
        for index in 0..config.vehicles {
            let Some(id) = VehicleId::new(index) else {
                break;
            };
            let [north, east] = world.layout().start_position(index).unwrap_or([0.0, 0.0]);
            vehicles.push(Vehicle::new(id, &quad, &config.control, north, east, 0.0)?);
            let remotes = LinkKind::ALL.map(|kind| kind.ports(id, config.port_offset).1);
            let peer_timeout =
                crate::endpoint::links::PEER_TIMEOUT_WALL.mul_f64(config.speed_factor);
            endpoints.push(VehicleEndpoint::new(
                id.system_id(),
                config.home,
                remotes,
                peer_timeout,
            ));
        }
        let radio = config
            .radio
            .enabled
            .then(|| Radio::new(&config.radio, config.vehicles, world.cp_ne_m()));
        Ok(Self {
            dt: Duration::from_secs_f64(quad.params().dt_s),
            quad,
            vehicles,
            endpoints,
            now: Duration::ZERO,
            ticks: 0,
            in_contact: HashSet::new(),
            contacts: 0,
            scratch: Vec::new(),
            radio,
            relayed: Vec::new(),
            decision_period: config.task.episode.decision_period,
            next_decision: config.task.episode.decision_period,
            episode_seed: config.episode_seed,
            episode: 0,
            world,
            world_started: !config.wait_for_offboard,
            record: config.results.is_some(),
            recorder: None,
            finished: None,
        }
        .with_recording_started())
    }

    fn with_recording_started(mut self) -> Self {
        if self.world_started {
            self.begin_recording();
        }
        self
    }

    /// Starts recording the world's current episode (when recording is on).
    fn begin_recording(&mut self) {
        if !self.record {
            return;
        }
        let info = EpisodeInfo {
            layout_seed: self.world.seed().layout.to_string(),
            noise_seed: self.world.seed().noise,
            episode: self.episode,
            horizon_steps: self.world.task().episode.horizon_steps,
            decision_period_s: self.decision_period.as_secs_f64(),
            area_cells: self.world.spec().cells().count() as u32,
        };
        // the world's poses: the start cells, on the ground
        let start: Vec<[f64; 3]> = self
            .world
            .vehicles()
            .iter()
            .map(|v| [v.position_ne_m[0], v.position_ne_m[1], 0.0])
            .collect();
        self.recorder = Some(EpisodeRecorder::start(info, &start, self.link_counts()));
    }

    /// Every link's radio counters so far, if the radio is on.
    fn link_counts(&self) -> Option<Vec<LinkCount>> {
        let radio = self.radio.as_ref()?;
        Some(
            (0..self.vehicles.len())
                .filter_map(|i| {
                    radio
                        .stats(i)
                        .map(|(up, down)| crate::results::link_count(i, &up, &down))
                })
                .collect(),
        )
    }

    /// The results of the latest finished episode not taken yet (recording is on with
    /// [`Config::results`]).
    pub fn take_results(&mut self) -> Option<EpisodeResults> {
        self.finished.take()
    }

    /// Signs every vehicle's links with `key` ([`VehicleEndpoint::sign`]): a lab that sets
    /// `[signing] key_file` requires its clients to sign, as PX4 does once signing is set up.
    pub fn sign_links(&mut self, key: &msg::signing::SigningKey, link_id: u8) {
        for e in &mut self.endpoints {
            e.sign(key, link_id);
        }
    }

    /// Whether the world has begun stepping (see [`Config::wait_for_offboard`]).
    pub fn world_started(&self) -> bool {
        self.world_started
    }

    /// Simulated time since start.
    pub fn now(&self) -> Duration {
        self.now
    }

    /// Physics step.
    pub fn dt(&self) -> Duration {
        self.dt
    }

    /// The vehicles.
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    /// The endpoints (for their counters).
    pub fn endpoints(&self) -> &[VehicleEndpoint] {
        &self.endpoints
    }

    /// Vehicle-vehicle contacts so far (each new touching pair counts once).
    pub fn contacts(&self) -> u64 {
        self.contacts
    }

    /// A datagram arrived on vehicle `vehicle`'s link `link` from `from`.
    pub fn receive(
        &mut self,
        vehicle: usize,
        link: LinkKind,
        from: SocketAddr,
        datagram: &[u8],
        out: &mut Vec<Emit>,
    ) {
        let (Some(v), Some(e)) = (
            self.vehicles.get_mut(vehicle),
            self.endpoints.get_mut(vehicle),
        ) else {
            return;
        };
        self.scratch.clear();
        e.receive(v, link, from, datagram, self.now, &mut self.scratch);
        out.extend(
            self.scratch
                .drain(..)
                .map(|datagram| Emit::Link { vehicle, datagram }),
        );
    }

    /// A datagram for the radio: from `vehicle`'s onboard (`Up`) or from the CP to it (`Down`).
    pub fn radio_in(&mut self, vehicle: usize, direction: Direction, bytes: Vec<u8>) {
        let Some(v) = self.vehicles.get(vehicle) else {
            return;
        };
        let p = v.state.position_ned_m;
        if let Some(radio) = &mut self.radio {
            radio.send(
                vehicle,
                direction,
                self.now,
                bytes,
                [p.x, p.y],
                self.world.occlusion(),
            );
        }
    }

    /// The radio's counters of `vehicle`'s link (uplink, downlink), if the radio is on.
    pub fn radio_stats(
        &self,
        vehicle: usize,
    ) -> Option<(msg::link::ChannelStats, msg::link::ChannelStats)> {
        self.radio.as_ref().and_then(|r| r.stats(vehicle))
    }

    /// One physics tick of every vehicle; then due telemetry and relayed datagrams, into `out`.
    pub fn step(&mut self, out: &mut Vec<Emit>) {
        self.now += self.dt;
        self.ticks += 1;
        for v in &mut self.vehicles {
            v.step(&self.quad, self.now);
        }
        if self.ticks.is_multiple_of(CONTACT_CHECK_TICKS) {
            self.check_contacts(out);
        }
        for (vehicle, (v, e)) in self
            .vehicles
            .iter_mut()
            .zip(&mut self.endpoints)
            .enumerate()
        {
            self.scratch.clear();
            e.tick(v, self.now, &mut self.scratch);
            out.extend(
                self.scratch
                    .drain(..)
                    .map(|datagram| Emit::Link { vehicle, datagram }),
            );
        }
        self.step_radio(out);
        if self.now >= self.next_decision {
            self.next_decision += self.decision_period;
            if self.world_started {
                self.step_world(out);
            } else if self
                .vehicles
                .iter()
                .all(|v| v.commander.mode() == crate::autopilot::modes::FlightMode::Offboard)
            {
                // the first step is scored one full period from now
                self.world_started = true;
                tracing::info!(t = ?self.now, "every vehicle is in OFFBOARD: the world starts");
                self.begin_recording();
                // step 0: the start, as the lab's first observation sees it (the readings at the
                // start cells), so the first decision is taken on it and paced like the others
                let start = self.world.last_outcome().clone();
                self.send_step(&start, out);
            }
        }
    }

    /// The world the vehicles search.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Scores the decision step that just ended on the true poses and tells every vehicle.
    fn step_world(&mut self, out: &mut Vec<Emit>) {
        if self.world.is_done() {
            self.episode += 1;
            let seed = EpisodeSeed {
                noise: self
                    .episode_seed
                    .noise
                    .wrapping_add(u64::from(self.episode)),
                ..self.episode_seed
            };
            if let Err(err) = self.world.reset(seed) {
                tracing::error!(%err, "world reset failed");
                return;
            }
            self.begin_recording();
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            let p = v.state.position_ned_m;
            if let Err(err) = self
                .world
                .set_vehicle_pose(i, [p.x, p.y], v.state.yaw_rad())
            {
                tracing::warn!(vehicle = i, %err, "pose not given to the world");
            }
            let u = v.state.velocity_ned_m_s;
            if let Err(err) = self.world.set_vehicle_velocity(i, [u.x, u.y]) {
                tracing::warn!(vehicle = i, %err, "velocity not given to the world");
            }
        }
        let outcome = match self.world.evaluate_step() {
            Ok(outcome) => outcome.clone(),
            Err(err) => {
                tracing::error!(%err, "world step failed");
                return;
            }
        };
        self.record_step(&outcome);
        self.send_step(&outcome, out);
    }

    /// Tells every vehicle the world's state after `outcome`'s step: its ego grid (first: the
    /// onboard decides as soon as the step result arrives, one datagram each, and that decision
    /// must see this step's reading, as the lab's observation does), then its step result.
    fn send_step(&mut self, outcome: &world::StepOutcome, out: &mut Vec<Emit>) {
        let time_boot_ms = (self.now.as_millis() % (u128::from(u32::MAX) + 1)) as u32;
        for (i, uav) in outcome.uavs.iter().enumerate() {
            let Some(id) = VehicleId::new(i) else { break };
            let target = msg::ids::Target::onboard(id);
            let result = uav.to_step_result(
                task::metrics::StepResultHeader {
                    target,
                    step: outcome.step,
                    episode: self.episode,
                    vehicle: id,
                },
                outcome.done,
            );
            let grid = self.world.reading(i).map(|r| {
                r.to_wire(task::sensor::EgoGridHeader {
                    target,
                    step: outcome.step,
                    time_boot_ms,
                    vehicle: id,
                })
            });
            let messages = [
                match grid {
                    Some(Ok(g)) => Some(msg::HmaacMessage::EgoGrid(g)),
                    Some(Err(err)) => {
                        tracing::warn!(vehicle = i, %err, "ego grid not sendable");
                        None
                    }
                    None => None,
                },
                Some(msg::HmaacMessage::StepResult(result)),
            ];
            for message in messages.into_iter().flatten() {
                match message.to_mav() {
                    Ok(wire) => {
                        self.scratch.clear();
                        self.endpoints[i].send_on(LinkKind::Api, &wire, &mut self.scratch);
                        out.extend(self.scratch.drain(..).map(|datagram| Emit::Link {
                            vehicle: i,
                            datagram,
                        }));
                    }
                    Err(err) => tracing::warn!(vehicle = i, %err, "sensor message invalid"),
                }
            }
        }
    }

    /// Adds a scored step to the recording; at the horizon, the recording becomes the results.
    fn record_step(&mut self, outcome: &world::StepOutcome) {
        let Some(recorder) = &mut self.recorder else {
            return;
        };
        let poses: Vec<[f64; 3]> = self
            .vehicles
            .iter()
            .map(|v| {
                let p = v.state.position_ned_m;
                [p.x, p.y, 0.0 - p.z]
            })
            .collect();
        let motion: Vec<Motion> = self
            .vehicles
            .iter()
            .map(|v| Motion {
                heading_rad: v.state.yaw_rad(),
                velocity_ne_m_s: [v.state.velocity_ned_m_s.x, v.state.velocity_ned_m_s.y],
            })
            .collect();
        let now_s = self.now.as_secs_f64();
        recorder.record(now_s, &outcome.team, &outcome.uavs, &poses, &motion);
        if !outcome.done {
            return;
        }
        let spec = *self.world.spec();
        let victims = self.world.victims();
        let victims: Vec<VictimResult> = victims
            .cells()
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                let [north_m, east_m] = spec.cell_center(c);
                VictimResult {
                    north_m,
                    east_m,
                    found: victims.is_found(i),
                }
            })
            .collect();
        let radio = self.link_counts();
        if let Some(recorder) = self.recorder.take() {
            self.finished = Some(recorder.finish(now_s, radio, victims));
        }
    }

    fn step_radio(&mut self, out: &mut Vec<Emit>) {
        let Some(radio) = &mut self.radio else { return };
        radio.drain_due(self.now, &mut self.relayed);
        out.extend(self.relayed.drain(..).map(Emit::Radio));
        match radio.stats_due(self.now) {
            Ok(stats) => {
                for (vehicle, message) in stats {
                    self.scratch.clear();
                    self.endpoints[vehicle].send_on(LinkKind::Api, &message, &mut self.scratch);
                    out.extend(
                        self.scratch
                            .drain(..)
                            .map(|datagram| Emit::Link { vehicle, datagram }),
                    );
                }
            }
            Err(err) => tracing::error!(%err, "link statistics not publishable"),
        }
    }

    fn check_contacts(&mut self, out: &mut Vec<Emit>) {
        let n = self.vehicles.len();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (&self.vehicles[i].state, &self.vehicles[j].state);
                let touching = (a.position_ned_m - b.position_ned_m).norm() < CONTACT_DISTANCE_M;
                if touching && self.in_contact.insert((i, j)) {
                    self.contacts += 1;
                    tracing::warn!(vehicle_a = i, vehicle_b = j, t = ?self.now, "vehicle contact");
                    for (me, other) in [(i, j), (j, i)] {
                        let text = format!("Collision with vehicle {}", other + 1);
                        let message = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                            severity: MavSeverity::MAV_SEVERITY_WARNING,
                            text: text.as_str().into(),
                            id: 0,
                            chunk_seq: 0,
                        });
                        self.scratch.clear();
                        self.endpoints[me].broadcast(&message, &mut self.scratch);
                        out.extend(self.scratch.drain(..).map(|datagram| Emit::Link {
                            vehicle: me,
                            datagram,
                        }));
                    }
                } else if !touching {
                    self.in_contact.remove(&(i, j));
                }
            }
        }
    }
}
