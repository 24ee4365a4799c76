//! Low-level actions exchanged for the MAAC baseline (UAV to CP and CP to UAVs).

use crate::checks;
use crate::dialect::hmaac::HMAAC_PEER_ACTIONS_DATA;
use crate::error::MsgError;
use crate::ids::{MAX_VEHICLES, Target, VehicleId};

/// Floats available for actions in one message.
pub const PEER_ACTION_FLOATS: usize = 56;
/// Largest action dimension.
pub const MAX_ACTION_DIM: usize = 8;
/// Largest number of vehicles in one block (the width of the `valid` mask).
pub const MAX_PEER_BLOCK: usize = 32;

const PEER: &str = "HMAAC_PEER_ACTIONS";

/// Actions of a contiguous block of vehicles at one step (`HMAAC_PEER_ACTIONS`).
#[derive(Debug, Clone, PartialEq)]
pub struct PeerActions {
    /// Receiver (the CP, one UAV, or broadcast).
    pub target: Target,
    /// Step the actions were taken at.
    pub step: u32,
    /// Episode counter.
    pub episode: u32,
    /// Vehicle of entry 0.
    pub first_vehicle: VehicleId,
    /// Dimension of one action (1..=8).
    pub action_dim: u8,
    /// One entry per vehicle of the block: its action (`action_dim` values in -1..=1), or `None`
    /// when the sender does not know it for this step.
    pub actions: Vec<Option<Vec<f32>>>,
}

impl PeerActions {
    /// Vehicles a block can hold at action dimension `action_dim`.
    pub fn block_capacity(action_dim: usize) -> usize {
        if action_dim == 0 {
            return 0;
        }
        (PEER_ACTION_FLOATS / action_dim).min(MAX_PEER_BLOCK)
    }

    fn check_shape(first: usize, count: usize, dim: usize) -> Result<(), MsgError> {
        checks::count(PEER, "action_dim", dim, 1, MAX_ACTION_DIM, "1..=8")?;
        checks::count(PEER, "count", count, 1, MAX_PEER_BLOCK, "1..=32")?;
        if count * dim > PEER_ACTION_FLOATS {
            return Err(checks::out_of_range(
                PEER,
                "count",
                count,
                "count * action_dim <= 56",
            ));
        }
        if first + count > MAX_VEHICLES {
            return Err(checks::out_of_range(
                PEER,
                "count",
                count,
                "first_vehicle + count <= 200",
            ));
        }
        Ok(())
    }
}

impl TryFrom<&HMAAC_PEER_ACTIONS_DATA> for PeerActions {
    type Error = MsgError;

    fn try_from(w: &HMAAC_PEER_ACTIONS_DATA) -> Result<Self, MsgError> {
        let first_vehicle = VehicleId::from_wire(PEER, "first_vehicle", w.first_vehicle)?;
        let (count, dim) = (usize::from(w.count), usize::from(w.action_dim));
        Self::check_shape(first_vehicle.index(), count, dim)?;
        if count < 32 && w.valid >> count != 0 {
            return Err(MsgError::TrailingData {
                message: PEER,
                field: "valid",
                from: count,
            });
        }
        let mut actions = Vec::with_capacity(count);
        for j in 0..count {
            let values = &w.actions[j * dim..(j + 1) * dim];
            if w.valid & (1 << j) != 0 {
                checks::floats(
                    PEER,
                    "actions",
                    values,
                    dim,
                    Some((-1.0, 1.0)),
                    "finite, -1..=1",
                )?;
                actions.push(Some(values.to_vec()));
            } else {
                checks::floats(PEER, "actions", values, 0, None, "zero for unknown entries")?;
                actions.push(None);
            }
        }
        checks::floats(
            PEER,
            "actions",
            &w.actions[count * dim..],
            0,
            None,
            "zero past the block",
        )?;
        Ok(Self {
            target: Target {
                system: w.target_system,
                component: w.target_component,
            },
            step: w.step,
            episode: w.episode,
            first_vehicle,
            action_dim: w.action_dim,
            actions,
        })
    }
}

impl TryFrom<&PeerActions> for HMAAC_PEER_ACTIONS_DATA {
    type Error = MsgError;

    fn try_from(p: &PeerActions) -> Result<Self, MsgError> {
        let (count, dim) = (p.actions.len(), usize::from(p.action_dim));
        PeerActions::check_shape(p.first_vehicle.index(), count, dim)?;
        let mut valid = 0u32;
        let mut flat = [0.0f32; PEER_ACTION_FLOATS];
        for (j, entry) in p.actions.iter().enumerate() {
            if let Some(values) = entry {
                if values.len() != dim {
                    return Err(checks::out_of_range(
                        PEER,
                        "actions",
                        values.len(),
                        "action_dim values per entry",
                    ));
                }
                checks::floats(
                    PEER,
                    "actions",
                    values,
                    dim,
                    Some((-1.0, 1.0)),
                    "finite, -1..=1",
                )?;
                flat[j * dim..(j + 1) * dim].copy_from_slice(values);
                valid |= 1 << j;
            }
        }
        Ok(Self {
            step: p.step,
            episode: p.episode,
            valid,
            actions: flat,
            target_system: p.target.system,
            target_component: p.target.component,
            first_vehicle: p.first_vehicle.as_u8(),
            count: count as u8, // checked <= 32 above
            action_dim: p.action_dim,
        })
    }
}
