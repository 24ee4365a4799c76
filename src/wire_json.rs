//! JSON views of HMAAC wire messages, keyed by the XML field names (what pymavlink's
//! `to_dict()` gives), and of decoder statistics.

use msg::MavMessage;
use msg::codec::{Frame, RxStats};
use serde_json::{Value, json};

/// `{"type": NAME, "fields": {...}}` for an HMAAC message; `None` for other messages.
pub fn message(m: &MavMessage) -> Option<Value> {
    let (name, fields) = match m {
        MavMessage::HMAAC_OBSERVATION(d) => (
            "HMAAC_OBSERVATION",
            json!({
                "step": d.step, "episode": d.episode, "scalars": d.scalars,
                "target_system": d.target_system, "target_component": d.target_component,
                "vehicle": d.vehicle, "layout": d.layout, "scalar_count": d.scalar_count,
                "grid_side": d.grid_side, "grid_channels": d.grid_channels, "grid": d.grid.to_vec(),
            }),
        ),
        MavMessage::HMAAC_COORDINATION(d) => (
            "HMAAC_COORDINATION",
            json!({
                "step": d.step, "episode": d.episode, "action": d.action,
                "target_system": d.target_system, "target_component": d.target_component, "count": d.count,
            }),
        ),
        MavMessage::HMAAC_COORDINATION_GRADIENT(d) => (
            "HMAAC_COORDINATION_GRADIENT",
            json!({
                "step": d.step, "episode": d.episode, "gradient": d.gradient,
                "target_system": d.target_system, "target_component": d.target_component,
                "vehicle": d.vehicle, "count": d.count,
            }),
        ),
        MavMessage::HMAAC_PEER_ACTIONS(d) => (
            "HMAAC_PEER_ACTIONS",
            json!({
                "step": d.step, "episode": d.episode, "valid": d.valid, "actions": d.actions.to_vec(),
                "target_system": d.target_system, "target_component": d.target_component,
                "first_vehicle": d.first_vehicle, "count": d.count, "action_dim": d.action_dim,
            }),
        ),
        MavMessage::HMAAC_EGO_GRID(d) => (
            "HMAAC_EGO_GRID",
            json!({
                "step": d.step, "time_boot_ms": d.time_boot_ms,
                "center_north": d.center_north, "center_east": d.center_east,
                "target_system": d.target_system, "target_component": d.target_component,
                "vehicle": d.vehicle, "frame": d.frame as u8, "side": d.side, "channels": d.channels,
                "grid": d.grid.to_vec(),
            }),
        ),
        MavMessage::HMAAC_STEP_RESULT(d) => (
            "HMAAC_STEP_RESULT",
            json!({
                "step": d.step, "episode": d.episode, "reward": d.reward,
                "reward_explore": d.reward_explore, "reward_victim": d.reward_victim,
                "reward_collision": d.reward_collision, "cell_north": d.cell_north, "cell_east": d.cell_east,
                "cells_new": d.cells_new, "target_system": d.target_system,
                "target_component": d.target_component, "vehicle": d.vehicle,
                "victims_detected": d.victims_detected, "victims_new": d.victims_new,
                "collisions_uav": d.collisions_uav, "collisions_obstacle": d.collisions_obstacle,
                "collision_flags": d.collision_flags.bits(), "done": d.done,
            }),
        ),
        MavMessage::HMAAC_LINK_STATS(d) => (
            "HMAAC_LINK_STATS",
            json!({
                "time_boot_ms": d.time_boot_ms,
                "up_sent": d.up_sent, "up_delivered": d.up_delivered, "up_dropped": d.up_dropped,
                "up_shadowed": d.up_shadowed, "up_duplicated": d.up_duplicated,
                "down_sent": d.down_sent, "down_delivered": d.down_delivered, "down_dropped": d.down_dropped,
                "down_shadowed": d.down_shadowed, "down_duplicated": d.down_duplicated,
                "up_latency_mean": d.up_latency_mean, "down_latency_mean": d.down_latency_mean,
                "target_system": d.target_system, "target_component": d.target_component, "vehicle": d.vehicle,
            }),
        ),
        MavMessage::HMAAC_TEAM_MAP(d) => (
            "HMAAC_TEAM_MAP",
            json!({
                "step": d.step, "episode": d.episode, "area_rows": d.area_rows,
                "area_cols": d.area_cols, "row_start": d.row_start,
                "target_system": d.target_system, "target_component": d.target_component,
                "rows": d.rows, "cells": d.cells.to_vec(),
            }),
        ),
        _ => return None,
    };
    Some(json!({ "type": name, "fields": fields }))
}

/// A decoded frame: the message view plus header and signature.
pub fn frame(f: &Frame) -> Value {
    let mut v = message(&f.message)
        .unwrap_or_else(|| json!({ "type": msg::Message::message_name(&f.message) }));
    if let Value::Object(map) = &mut v {
        map.insert("src_system".into(), json!(f.header.system_id));
        map.insert("src_component".into(), json!(f.header.component_id));
        map.insert("seq".into(), json!(f.header.sequence));
        map.insert("signed".into(), json!(f.signature.is_some()));
        map.insert("link_id".into(), json!(f.signature.map(|s| s.link_id)));
        map.insert("wire_len".into(), json!(f.wire_len));
    }
    v
}

/// Decoder statistics, one key per counter.
pub fn stats(s: &RxStats) -> Value {
    json!({
        "frames": s.frames, "garbage_bytes": s.garbage_bytes, "truncated": s.truncated,
        "bad_crc": s.bad_crc, "unknown_message": s.unknown_message, "bad_length": s.bad_length,
        "unsupported_flags": s.unsupported_flags, "parse_errors": s.parse_errors,
        "mavlink1_rejected": s.mavlink1_rejected, "unsigned": s.unsigned, "forged": s.forged,
        "replayed": s.replayed, "foreign_sender": s.foreign_sender, "before_peer": s.before_peer,
    })
}
