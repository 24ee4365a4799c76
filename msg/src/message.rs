//! [`HmaacMessage`]: every typed HMAAC message, and the one conversion to and from `MavMessage`.

use crate::dialect::hmaac::{
    HMAAC_COORDINATION_DATA, HMAAC_COORDINATION_GRADIENT_DATA, HMAAC_EGO_GRID_DATA,
    HMAAC_LINK_STATS_DATA, HMAAC_OBSERVATION_DATA, HMAAC_PEER_ACTIONS_DATA, HMAAC_STEP_RESULT_DATA,
    HMAAC_TEAM_MAP_DATA, MavMessage,
};
use crate::error::MsgError;
use crate::ground_to_onboard::CoordinationAction;
use crate::link_stats::LinkStatistics;
use crate::onboard_to_ground::{CoordinationGradient, Observation};
use crate::peer_actions::PeerActions;
use crate::sitl_to_onboard::{EgoGrid, StepResult};
use crate::team_map::TeamMapBlock;
use mavlink_core::{Message, MessageData};

/// One HMAAC message, validated.
#[derive(Debug, Clone, PartialEq)]
pub enum HmaacMessage {
    /// UAV to CP: `o_i`.
    Observation(Observation),
    /// CP to UAV: `a_c`.
    Coordination(CoordinationAction),
    /// UAV to CP: `dQ_i/da_c`.
    CoordinationGradient(CoordinationGradient),
    /// MAAC action exchange.
    PeerActions(PeerActions),
    /// sitl to UAV: sensed ego grid.
    EgoGrid(EgoGrid),
    /// sitl to UAV: outcome of a step.
    StepResult(StepResult),
    /// radio to anyone: link counters.
    LinkStats(LinkStatistics),
    /// CP to UAV: a block of the team's explored map.
    TeamMap(TeamMapBlock),
}

/// `(id, name, largest payload)` of every HMAAC message, in id order.
pub const HMAAC_MESSAGES: [(u32, &str, usize); 8] = [
    (
        HMAAC_OBSERVATION_DATA::ID,
        HMAAC_OBSERVATION_DATA::NAME,
        HMAAC_OBSERVATION_DATA::ENCODED_LEN,
    ),
    (
        HMAAC_COORDINATION_DATA::ID,
        HMAAC_COORDINATION_DATA::NAME,
        HMAAC_COORDINATION_DATA::ENCODED_LEN,
    ),
    (
        HMAAC_COORDINATION_GRADIENT_DATA::ID,
        HMAAC_COORDINATION_GRADIENT_DATA::NAME,
        HMAAC_COORDINATION_GRADIENT_DATA::ENCODED_LEN,
    ),
    (
        HMAAC_PEER_ACTIONS_DATA::ID,
        HMAAC_PEER_ACTIONS_DATA::NAME,
        HMAAC_PEER_ACTIONS_DATA::ENCODED_LEN,
    ),
    (
        HMAAC_EGO_GRID_DATA::ID,
        HMAAC_EGO_GRID_DATA::NAME,
        HMAAC_EGO_GRID_DATA::ENCODED_LEN,
    ),
    (
        HMAAC_STEP_RESULT_DATA::ID,
        HMAAC_STEP_RESULT_DATA::NAME,
        HMAAC_STEP_RESULT_DATA::ENCODED_LEN,
    ),
    (
        HMAAC_LINK_STATS_DATA::ID,
        HMAAC_LINK_STATS_DATA::NAME,
        HMAAC_LINK_STATS_DATA::ENCODED_LEN,
    ),
    (
        HMAAC_TEAM_MAP_DATA::ID,
        HMAAC_TEAM_MAP_DATA::NAME,
        HMAAC_TEAM_MAP_DATA::ENCODED_LEN,
    ),
];

/// First id of the block reserved for the HMAAC dialect.
pub const HMAAC_ID_FIRST: u32 = 61_000;
/// Last id of the block reserved for the HMAAC dialect.
pub const HMAAC_ID_LAST: u32 = 61_099;

/// Largest payload of HMAAC message `id`, or `None` for other ids.
pub fn hmaac_max_payload(id: u32) -> Option<usize> {
    HMAAC_MESSAGES.iter().find(|m| m.0 == id).map(|m| m.2)
}

impl HmaacMessage {
    /// The MAVLink message id.
    pub fn message_id(&self) -> u32 {
        match self {
            Self::Observation(_) => HMAAC_OBSERVATION_DATA::ID,
            Self::Coordination(_) => HMAAC_COORDINATION_DATA::ID,
            Self::CoordinationGradient(_) => HMAAC_COORDINATION_GRADIENT_DATA::ID,
            Self::PeerActions(_) => HMAAC_PEER_ACTIONS_DATA::ID,
            Self::EgoGrid(_) => HMAAC_EGO_GRID_DATA::ID,
            Self::StepResult(_) => HMAAC_STEP_RESULT_DATA::ID,
            Self::LinkStats(_) => HMAAC_LINK_STATS_DATA::ID,
            Self::TeamMap(_) => HMAAC_TEAM_MAP_DATA::ID,
        }
    }

    /// The wire message, after the same checks a receiver applies.
    pub fn to_mav(&self) -> Result<MavMessage, MsgError> {
        Ok(match self {
            Self::Observation(m) => MavMessage::HMAAC_OBSERVATION(m.try_into()?),
            Self::Coordination(m) => MavMessage::HMAAC_COORDINATION(m.try_into()?),
            Self::CoordinationGradient(m) => MavMessage::HMAAC_COORDINATION_GRADIENT(m.try_into()?),
            Self::PeerActions(m) => MavMessage::HMAAC_PEER_ACTIONS(m.try_into()?),
            Self::EgoGrid(m) => MavMessage::HMAAC_EGO_GRID(m.try_into()?),
            Self::StepResult(m) => MavMessage::HMAAC_STEP_RESULT(m.try_into()?),
            Self::LinkStats(m) => MavMessage::HMAAC_LINK_STATS(m.try_into()?),
            Self::TeamMap(m) => MavMessage::HMAAC_TEAM_MAP(m.into()),
        })
    }
}

impl TryFrom<&MavMessage> for HmaacMessage {
    type Error = MsgError;

    fn try_from(m: &MavMessage) -> Result<Self, MsgError> {
        Ok(match m {
            MavMessage::HMAAC_OBSERVATION(d) => Self::Observation(d.try_into()?),
            MavMessage::HMAAC_COORDINATION(d) => Self::Coordination(d.try_into()?),
            MavMessage::HMAAC_COORDINATION_GRADIENT(d) => Self::CoordinationGradient(d.try_into()?),
            MavMessage::HMAAC_PEER_ACTIONS(d) => Self::PeerActions(d.try_into()?),
            MavMessage::HMAAC_EGO_GRID(d) => Self::EgoGrid(d.try_into()?),
            MavMessage::HMAAC_STEP_RESULT(d) => Self::StepResult(d.try_into()?),
            MavMessage::HMAAC_LINK_STATS(d) => Self::LinkStats(d.try_into()?),
            MavMessage::HMAAC_TEAM_MAP(d) => Self::TeamMap(d.try_into()?),
            other => {
                return Err(MsgError::NotHmaac {
                    message_id: other.message_id(),
                });
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_sit_in_the_reserved_block_and_payloads_fit() {
        for (id, name, len) in HMAAC_MESSAGES {
            assert!((HMAAC_ID_FIRST..=HMAAC_ID_LAST).contains(&id), "{name}");
            assert!(len <= 255, "{name} payload {len}");
            assert_eq!(MavMessage::message_id_from_name(name), Some(id));
        }
        assert_eq!(hmaac_max_payload(61_000), Some(111));
        assert_eq!(hmaac_max_payload(0), None);
    }
}
