//! Every vehicle of one sitl process in one shared local frame, stepped together: physics at the
//! configured rate, MAVLink endpoints, and vehicle-vehicle contact (reported, never avoided).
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
use crate::vehicle::Vehicle;
use msg::link::{Direction, NoOcclusion, Occlusion};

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

/// The shadow-zone test the radio runs on true positions (the world's buildings).
pub trait ShadowTest: Occlusion + std::fmt::Debug + std::marker::Send {}
impl<T: Occlusion + std::fmt::Debug + std::marker::Send> ShadowTest for T {}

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
    occlusion: Box<dyn ShadowTest>,
    relayed: Vec<Relayed>,
}

impl Sim {
    /// Vehicles on the ground in a row eastward from the origin, as `config` describes.
    pub fn new(config: &Config) -> Result<Self, MixerError> {
        let quad = Quadrotor::new(config.dynamics.clone());
        let mut vehicles = Vec::with_capacity(config.vehicles);
        let mut endpoints = Vec::with_capacity(config.vehicles);
        for index in 0..config.vehicles {
            let Some(id) = VehicleId::new(index) else {
                break;
            };
            let east = index as f64 * config.spawn_spacing_m;
            vehicles.push(Vehicle::new(id, &quad, &config.control, 0.0, east, 0.0)?);
            let remotes = LinkKind::ALL.map(|kind| kind.ports(id, config.port_offset).1);
            endpoints.push(VehicleEndpoint::new(id.system_id(), config.home, remotes));
        }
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
            radio: config
                .radio
                .enabled
                .then(|| Radio::new(&config.radio, config.vehicles, [0.0, 0.0])),
            occlusion: Box::new(NoOcclusion),
            relayed: Vec::new(),
        })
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
                self.occlusion.as_ref(),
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
