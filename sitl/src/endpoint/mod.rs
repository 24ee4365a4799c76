//! The MAVLink face of one simulated vehicle: what it streams and how it answers, PX4-style.
//!
//! [`VehicleEndpoint`] owns the vehicle's two links (API and GCS, [`links`]), each with its
//! peers, telemetry streams ([`streams`]), encoder (its own sequence numbers) and decoder (MAVLink
//! 1 and 2 accepted). It is sans-I/O: [`VehicleEndpoint::receive`] takes a datagram and
//! [`VehicleEndpoint::tick`] the simulated time, and both append [`Outgoing`] datagrams for the
//! runtime to send. Messages come from [`telemetry`]; offboard setpoints are converted by
//! [`offboard`].
//!
//! What it answers (the responder checklist of PX4 SITL): COMMAND_LONG / COMMAND_INT with
//! COMMAND_ACK (arm/disarm, takeoff, land, return, DO_SET_MODE, REQUEST_MESSAGE and the legacy
//! requests, SET/GET_MESSAGE_INTERVAL; anything else UNSUPPORTED), SET_MODE, SET_POSITION_TARGET_
//! LOCAL_NED, the parameter protocol (silent on `_HASH_CHECK`), MISSION_REQUEST_LIST with
//! MISSION_COUNT 0 of the asked type, TIMESYNC, PING. Commands for another system are ignored.

// PX4 still answers the legacy messages and commands (SET_MODE, PING, GET_HOME_POSITION, ...)
// that common.xml marks deprecated, and clients still send them.
#![allow(deprecated)]

pub mod links;
pub mod offboard;
pub mod streams;
pub mod telemetry;

use std::net::SocketAddr;
use std::time::Duration;

use msg::MavMessage;
use msg::codec::{Decoder, Encoder, FrameError};
use msg::dialect::hmaac::{
    COMMAND_ACK_DATA, MESSAGE_INTERVAL_DATA, MISSION_ACK_DATA, MISSION_COUNT_DATA, MavCmd,
    MavMissionResult, MavMissionType, MavParamType, MavResult, MavSeverity, PARAM_VALUE_DATA,
    PING_DATA, STATUSTEXT_DATA, TIMESYNC_DATA,
};

use crate::autopilot::commander::{CommandResult, Event};
use crate::autopilot::geo::Home;
use crate::autopilot::modes::FlightMode;
use crate::autopilot::params::{Param, ParamValue};
use crate::vehicle::Vehicle;
use links::{LinkKind, Peers};
use offboard::{OffboardTarget, TargetFrame};
use streams::StreamTable;

/// Component id of the autopilot (MAVSDK and QGroundControl require 1).
pub const AUTOPILOT_COMPONENT: u8 = 1;
/// MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm (PX4's magic number).
const FORCE_DISARM_MAGIC: f32 = 21196.0;
/// COMMAND_LONG and COMMAND_INT message ids (answered even when their command id is unknown).
const COMMAND_INT_ID: u32 = 75;
const COMMAND_LONG_ID: u32 = 76;
/// CRC extra of COMMAND_ACK, for the hand-patched acknowledgement of unknown command ids.
const COMMAND_ACK_EXTRA_CRC: u8 = 143;

/// A datagram to send.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    /// The link (socket) to send it from.
    pub link: LinkKind,
    /// Where to.
    pub to: SocketAddr,
    /// One MAVLink 2 frame.
    pub bytes: Vec<u8>,
}

/// One link of a vehicle.
#[derive(Debug)]
struct Link {
    kind: LinkKind,
    peers: Peers,
    streams: StreamTable,
    encoder: Encoder,
    decoder: Decoder,
}

impl Link {
    fn send_to(&mut self, to: SocketAddr, message: &MavMessage, out: &mut Vec<Outgoing>) {
        out.push(Outgoing {
            link: self.kind,
            to,
            bytes: self.encoder.encode(message),
        });
    }

    fn broadcast(&mut self, message: &MavMessage, out: &mut Vec<Outgoing>) {
        let bytes = self.encoder.encode(message);
        for to in self.peers.targets() {
            out.push(Outgoing {
                link: self.kind,
                to,
                bytes: bytes.clone(),
            });
        }
    }
}

/// Counters of what the endpoint received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EndpointStats {
    /// Frames accepted.
    pub frames: u64,
    /// Frames rejected by the decoder (bad CRC, truncated, unknown, ...).
    pub rejected: u64,
    /// Messages for another system, ignored.
    pub not_for_us: u64,
    /// Datagrams from a sender the link does not serve (its peer table full of live peers),
    /// ignored.
    pub unserved: u64,
}

/// The MAVLink endpoint of one vehicle; see the module doc.
#[derive(Debug)]
pub struct VehicleEndpoint {
    system_id: u8,
    home: Home,
    links: [Link; 2],
    stats: EndpointStats,
    due: Vec<u32>,
}

impl VehicleEndpoint {
    /// The endpoint of vehicle `system_id` whose local origin is `home`; `remote_ports` are the
    /// default remotes of the API and GCS links.
    pub fn new(system_id: u8, home: Home, remote_ports: [u16; 2], peer_timeout: Duration) -> Self {
        let link = |kind: LinkKind, remote: u16| Link {
            kind,
            peers: Peers::new(remote, peer_timeout),
            streams: StreamTable::new(kind),
            encoder: Encoder::new(system_id, AUTOPILOT_COMPONENT),
            decoder: Decoder::new().accept_mavlink1(true),
        };
        Self {
            system_id,
            home,
            links: [
                link(LinkKind::Api, remote_ports[0]),
                link(LinkKind::Gcs, remote_ports[1]),
            ],
            stats: EndpointStats::default(),
            due: Vec::new(),
        }
    }

    /// Signs both links with `key`: every frame out carries a MAVLink 2 signature with
    /// `link_id`, and every frame in must be signed with the key (unsigned, forged and replayed
    /// ones are rejected and counted with the decoder's other rejections), as PX4 does once
    /// signing is set up. Each link keeps its own replay state; none survives the process.
    pub fn sign(&mut self, key: &msg::signing::SigningKey, link_id: u8) {
        use msg::signing::{Signer, SystemSigningClock, Verifier};
        for link in &mut self.links {
            link.encoder = Encoder::signed(
                self.system_id,
                AUTOPILOT_COMPONENT,
                Signer::new(key.clone(), link_id, Box::new(SystemSigningClock)),
            );
            link.decoder = Decoder::new()
                .accept_mavlink1(true)
                .with_verifier(Verifier::new(key.clone(), Box::new(SystemSigningClock)));
        }
    }

    /// Frame-level counters of link `kind`'s decoder (rejections by reason, signing included).
    pub fn rx_stats(&self, kind: LinkKind) -> msg::codec::RxStats {
        *self.links[match kind {
            LinkKind::Api => 0,
            LinkKind::Gcs => 1,
        }]
        .decoder
        .stats()
    }

    /// What has been received so far.
    pub fn stats(&self) -> EndpointStats {
        self.stats
    }

    fn link_mut(&mut self, kind: LinkKind) -> &mut Link {
        match kind {
            LinkKind::Api => &mut self.links[0],
            LinkKind::Gcs => &mut self.links[1],
        }
    }

    /// Sends `message` on link `kind` to everyone it serves.
    pub fn send_on(&mut self, kind: LinkKind, message: &MavMessage, out: &mut Vec<Outgoing>) {
        self.link_mut(kind).broadcast(message, out);
    }

    /// Sends `message` on both links to everyone they serve.
    pub fn broadcast(&mut self, message: &MavMessage, out: &mut Vec<Outgoing>) {
        for link in &mut self.links {
            link.broadcast(message, out);
        }
    }

    /// Sends the telemetry due at `now` on both links, and a STATUSTEXT per commander event.
    pub fn tick(&mut self, vehicle: &mut Vehicle, now: Duration, out: &mut Vec<Outgoing>) {
        let events: Vec<Event> = vehicle.commander.drain_events().collect();
        for event in events {
            self.broadcast(&status_text(event), out);
        }
        let home = self.home;
        for link in &mut self.links {
            link.peers.expire(now);
            self.due.clear();
            link.streams.due(now, &mut self.due);
            for &id in &self.due {
                if let Some(message) = telemetry::stream_message(id, vehicle, &home, now) {
                    link.broadcast(&message, out);
                }
            }
        }
    }

    /// Handles one datagram that arrived on `kind` from `from`.
    pub fn receive(
        &mut self,
        vehicle: &mut Vehicle,
        kind: LinkKind,
        from: SocketAddr,
        datagram: &[u8],
        now: Duration,
        out: &mut Vec<Outgoing>,
    ) {
        let mut frames = Vec::new();
        let link = self.link_mut(kind);
        for item in link.decoder.decode(datagram) {
            frames.push(item);
        }
        // Only a sender of at least one frame whose checksum held becomes a peer: noise must not
        // displace the real clients (MAX_PEERS) nor turn the default remote off.
        if frames
            .iter()
            .any(|f| matches!(f, Ok(_) | Err(FrameError::Parse { .. })))
            && !link.peers.heard(from, now)
        {
            self.stats.unserved += 1;
            return;
        }
        for item in frames {
            match item {
                Ok(frame) => {
                    self.stats.frames += 1;
                    let sender = (frame.system_id(), frame.header.component_id);
                    self.handle(vehicle, kind, from, sender, &frame.message, now, out);
                }
                Err(FrameError::Parse {
                    message_id: COMMAND_LONG_ID | COMMAND_INT_ID,
                    system_id,
                    component_id,
                    payload,
                    ..
                }) => {
                    self.stats.rejected += 1;
                    self.ack_unknown_command(kind, from, (system_id, component_id), &payload, out);
                }
                Err(_) => self.stats.rejected += 1,
            }
        }
    }

    fn for_us(&mut self, target_system: u8, target_component: u8) -> bool {
        let ok = (target_system == 0 || target_system == self.system_id)
            && (target_component == 0 || target_component == AUTOPILOT_COMPONENT);
        if !ok {
            self.stats.not_for_us += 1;
        }
        ok
    }

    #[allow(clippy::too_many_arguments)]
    fn handle(
        &mut self,
        vehicle: &mut Vehicle,
        kind: LinkKind,
        from: SocketAddr,
        sender: (u8, u8),
        message: &MavMessage,
        now: Duration,
        out: &mut Vec<Outgoing>,
    ) {
        match message {
            MavMessage::COMMAND_LONG(c) if self.for_us(c.target_system, c.target_component) => {
                let params = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(vehicle, kind, from, sender, c.command, params, now, out);
            }
            MavMessage::COMMAND_INT(c) if self.for_us(c.target_system, c.target_component) => {
                let params = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(vehicle, kind, from, sender, c.command, params, now, out);
            }
            MavMessage::SET_MODE(m) if self.for_us(m.target_system, 0) => {
                let result = match FlightMode::from_custom_mode(m.custom_mode) {
                    Some(mode) => vehicle.commander.set_mode(now, &vehicle.state, mode).into(),
                    None => MavResult::MAV_RESULT_DENIED,
                };
                self.ack(kind, from, sender, MavCmd::MAV_CMD_DO_SET_MODE, result, out);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t)
                if self.for_us(t.target_system, t.target_component) =>
            {
                let target = TargetFrame::from_mav_frame(t.coordinate_frame as u8).map(|frame| {
                    OffboardTarget {
                        frame,
                        type_mask: t.type_mask.bits(),
                        position: [t.x, t.y, t.z],
                        velocity: [t.vx, t.vy, t.vz],
                        acceleration: [t.afx, t.afy, t.afz],
                        yaw: t.yaw,
                        yaw_rate: t.yaw_rate,
                    }
                });
                if let Some(setpoint) = target.and_then(|t| t.to_setpoint(&vehicle.state)) {
                    vehicle.commander.offboard_setpoint(now, setpoint);
                }
            }
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.for_us(r.target_system, r.target_component) =>
            {
                let count = vehicle.params.len();
                let link = self.link_mut(kind);
                for (index, param) in vehicle.params.iter().enumerate() {
                    link.send_to(from, &param_value(param, index, count), out);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r)
                if self.for_us(r.target_system, r.target_component) =>
            {
                let count = vehicle.params.len();
                let found = if r.param_index >= 0 {
                    let index = r.param_index as usize;
                    vehicle.params.by_index(index).map(|p| (index, p))
                } else {
                    vehicle.params.by_name(r.param_id.to_str().unwrap_or(""))
                };
                // unknown names, `_HASH_CHECK` among them, get no answer (as PX4 does)
                if let Some((index, param)) = found {
                    let reply = param_value(param, index, count);
                    self.link_mut(kind).send_to(from, &reply, out);
                }
            }
            MavMessage::PARAM_SET(s) if self.for_us(s.target_system, s.target_component) => {
                let name = s.param_id.to_str().unwrap_or("");
                let value = match s.param_type {
                    MavParamType::MAV_PARAM_TYPE_REAL32 => ParamValue::Real32(s.param_value),
                    _ => ParamValue::Int32(s.param_value.to_bits() as i32),
                };
                // a rejected value is answered with the current one, so the client sees it unchanged
                let _ = vehicle.params.set(name, value);
                vehicle.params_changed();
                let count = vehicle.params.len();
                if let Some((index, param)) = vehicle.params.by_name(name) {
                    let reply = param_value(param, index, count);
                    self.link_mut(kind).send_to(from, &reply, out);
                }
            }
            MavMessage::MISSION_REQUEST_LIST(r)
                if self.for_us(r.target_system, r.target_component) =>
            {
                let reply = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 0,
                    target_system: sender.0,
                    target_component: sender.1,
                    mission_type: r.mission_type,
                    opaque_id: 0,
                });
                self.link_mut(kind).send_to(from, &reply, out);
            }
            MavMessage::MISSION_COUNT(m) if self.for_us(m.target_system, m.target_component) => {
                let result = if m.count == 0 {
                    MavMissionResult::MAV_MISSION_ACCEPTED
                } else {
                    MavMissionResult::MAV_MISSION_UNSUPPORTED
                };
                self.mission_ack(kind, from, sender, m.mission_type, result, out);
            }
            MavMessage::MISSION_CLEAR_ALL(m)
                if self.for_us(m.target_system, m.target_component) =>
            {
                let result = MavMissionResult::MAV_MISSION_ACCEPTED;
                self.mission_ack(kind, from, sender, m.mission_type, result, out);
            }
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                let reply = MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: now.as_nanos() as i64,
                    ts1: t.ts1,
                    target_system: sender.0,
                    target_component: sender.1,
                });
                self.link_mut(kind).send_to(from, &reply, out);
            }
            MavMessage::PING(p) if p.target_system == 0 => {
                let reply = MavMessage::PING(PING_DATA {
                    time_usec: p.time_usec,
                    seq: p.seq,
                    target_system: sender.0,
                    target_component: sender.1,
                });
                self.link_mut(kind).send_to(from, &reply, out);
            }
            _ => {}
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn command(
        &mut self,
        vehicle: &mut Vehicle,
        kind: LinkKind,
        from: SocketAddr,
        sender: (u8, u8),
        command: MavCmd,
        p: [f32; 7],
        now: Duration,
        out: &mut Vec<Outgoing>,
    ) {
        let state = vehicle.state;
        let commander = &mut vehicle.commander;
        let result: MavResult = match command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if p[0] > 0.5 {
                    commander.arm(now, &state).into()
                } else {
                    commander.disarm(&state, p[1] == FORCE_DISARM_MAGIC).into()
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                // param7 is an AMSL altitude; NaN (MAVSDK) or one not above home means MIS_TAKEOFF_ALT
                let above_home = f64::from(p[6]) - self.home.alt_amsl_m;
                let altitude = (p[6].is_finite() && above_home > 0.5).then_some(above_home);
                commander.takeoff(now, &state, altitude).into()
            }
            MavCmd::MAV_CMD_NAV_LAND => commander.land(&state).into(),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => commander.return_to_launch(&state).into(),
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let main = p[1].round().clamp(0.0, 255.0) as u8;
                let sub = p[2].round().clamp(0.0, 255.0) as u8;
                match FlightMode::from_main_sub(main, sub) {
                    Some(mode) => commander.set_mode(now, &state, mode).into(),
                    None => MavResult::MAV_RESULT_DENIED,
                }
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = p[0].round().max(0.0) as u32;
                if self.link_mut(kind).streams.set_interval(id, p[1], now) {
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0].round().max(0.0) as u32;
                let interval = self.link_mut(kind).streams.interval_us(id).unwrap_or(0);
                self.ack(
                    kind,
                    from,
                    sender,
                    command,
                    MavResult::MAV_RESULT_ACCEPTED,
                    out,
                );
                let reply = MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                    interval_us: interval,
                    message_id: u16::try_from(id).unwrap_or(u16::MAX),
                });
                self.link_mut(kind).send_to(from, &reply, out);
                return;
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0].round().max(0.0) as u32;
                return self.send_requested(vehicle, kind, from, sender, command, id, now, out);
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                return self.send_requested(vehicle, kind, from, sender, command, 148, now, out);
            }
            MavCmd::MAV_CMD_GET_HOME_POSITION => {
                return self.send_requested(vehicle, kind, from, sender, command, 242, now, out);
            }
            MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION => {
                return self.send_requested(vehicle, kind, from, sender, command, 300, now, out);
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        self.ack(kind, from, sender, command, result, out);
    }

    #[allow(clippy::too_many_arguments)]
    fn send_requested(
        &mut self,
        vehicle: &Vehicle,
        kind: LinkKind,
        from: SocketAddr,
        sender: (u8, u8),
        command: MavCmd,
        id: u32,
        now: Duration,
        out: &mut Vec<Outgoing>,
    ) {
        match telemetry::requested_message(id, vehicle, &self.home, now) {
            Some(message) => {
                self.ack(
                    kind,
                    from,
                    sender,
                    command,
                    MavResult::MAV_RESULT_ACCEPTED,
                    out,
                );
                self.link_mut(kind).send_to(from, &message, out);
            }
            None => self.ack(
                kind,
                from,
                sender,
                command,
                MavResult::MAV_RESULT_UNSUPPORTED,
                out,
            ),
        }
    }

    fn ack(
        &mut self,
        kind: LinkKind,
        from: SocketAddr,
        sender: (u8, u8),
        command: MavCmd,
        result: MavResult,
        out: &mut Vec<Outgoing>,
    ) {
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: sender.0,
            target_component: sender.1,
        });
        self.link_mut(kind).send_to(from, &ack, out);
    }

    /// COMMAND_ACK UNSUPPORTED for a command id the dialect does not define: the generated
    /// `MavCmd` cannot hold it, so the frame is built with a stand-in command, then the command
    /// field (the first two payload bytes) is patched and the CRC recomputed.
    fn ack_unknown_command(
        &mut self,
        kind: LinkKind,
        from: SocketAddr,
        sender: (u8, u8),
        payload: &[u8],
        out: &mut Vec<Outgoing>,
    ) {
        // COMMAND_LONG: 7 floats then the command; COMMAND_INT: 4 floats, 2 ints, 1 float, then it
        let offset = 28;
        let mut raw = [0u8; 2];
        for (slot, b) in raw.iter_mut().zip(payload.iter().skip(offset)) {
            *slot = *b;
        }
        let command_id = u16::from_le_bytes(raw);
        let stand_in = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            result: MavResult::MAV_RESULT_UNSUPPORTED,
            progress: 0,
            result_param2: 0,
            target_system: sender.0,
            target_component: sender.1,
        });
        let link = self.link_mut(kind);
        let mut bytes = link.encoder.encode(&stand_in);
        let len = usize::from(bytes[1]);
        bytes[10..12].copy_from_slice(&command_id.to_le_bytes());
        let crc = msg::calculate_crc(&bytes[1..10 + len], COMMAND_ACK_EXTRA_CRC);
        bytes[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
        out.push(Outgoing {
            link: kind,
            to: from,
            bytes,
        });
    }

    fn mission_ack(
        &mut self,
        kind: LinkKind,
        from: SocketAddr,
        sender: (u8, u8),
        mission_type: MavMissionType,
        result: MavMissionResult,
        out: &mut Vec<Outgoing>,
    ) {
        let ack = MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: sender.0,
            target_component: sender.1,
            mavtype: result,
            mission_type,
            opaque_id: 0,
        });
        self.link_mut(kind).send_to(from, &ack, out);
    }
}

impl From<CommandResult> for MavResult {
    fn from(r: CommandResult) -> Self {
        match r {
            CommandResult::Accepted => Self::MAV_RESULT_ACCEPTED,
            CommandResult::TemporarilyRejected => Self::MAV_RESULT_TEMPORARILY_REJECTED,
            CommandResult::Denied => Self::MAV_RESULT_DENIED,
        }
    }
}

/// PARAM_VALUE of `param` (INT32 bytewise, as PX4 encodes it).
fn param_value(param: &Param, index: usize, count: usize) -> MavMessage {
    let (value, param_type) = match param.value {
        ParamValue::Int32(v) => (f32::from_bits(v as u32), MavParamType::MAV_PARAM_TYPE_INT32),
        ParamValue::Real32(v) => (v, MavParamType::MAV_PARAM_TYPE_REAL32),
    };
    MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: value,
        param_count: u16::try_from(count).unwrap_or(u16::MAX),
        param_index: u16::try_from(index).unwrap_or(u16::MAX),
        param_id: param.name.into(),
        param_type,
    })
}

/// The STATUSTEXT PX4 would send for a commander event.
fn status_text(event: Event) -> MavMessage {
    let (severity, text) = match event {
        Event::Armed => (MavSeverity::MAV_SEVERITY_INFO, "Armed by external command"),
        Event::Disarmed("landed") => (MavSeverity::MAV_SEVERITY_INFO, "Disarmed by landing"),
        Event::Disarmed("no takeoff") => (
            MavSeverity::MAV_SEVERITY_INFO,
            "Disarmed by auto preflight disarming",
        ),
        Event::Disarmed("forced") => (
            MavSeverity::MAV_SEVERITY_WARNING,
            "Disarmed by forced external command",
        ),
        Event::Disarmed("offboard lost") => {
            (MavSeverity::MAV_SEVERITY_CRITICAL, "Disarmed by failsafe")
        }
        Event::Disarmed(_) => (
            MavSeverity::MAV_SEVERITY_INFO,
            "Disarmed by external command",
        ),
        Event::TakeoffDetected => (MavSeverity::MAV_SEVERITY_INFO, "Takeoff detected"),
        Event::Landed => (MavSeverity::MAV_SEVERITY_INFO, "Landing detected"),
        Event::OffboardLost => (
            MavSeverity::MAV_SEVERITY_CRITICAL,
            "Failsafe activated: no offboard",
        ),
    };
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text.into(),
        id: 0,
        chunk_seq: 0,
    })
}

#[cfg(test)]
mod tests;
