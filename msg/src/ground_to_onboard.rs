//! Messages the Coordination Point sends to a UAV: the coordination action.

use crate::checks;
use crate::dialect::hmaac::HMAAC_COORDINATION_DATA;
use crate::error::MsgError;
use crate::ids::{Target, VehicleId};
use crate::onboard_to_ground::MAX_COORDINATION_DIM;

const COORD: &str = "HMAAC_COORDINATION";

/// Coordination action `a_c = mu_h(o)` for one UAV and one step (`HMAAC_COORDINATION`).
///
/// The receiving vehicle is the one addressed by `target.system` (vehicle index + 1).
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinationAction {
    /// The receiving UAV's companion computer.
    pub target: Target,
    /// Step the action was computed for.
    pub step: u32,
    /// Episode counter.
    pub episode: u32,
    /// `a_c`: 1..=16 values, each in -1..=1.
    pub action: Vec<f32>,
}

impl CoordinationAction {
    /// The addressed vehicle, if `target.system` is a vehicle id.
    pub fn vehicle(&self) -> Option<VehicleId> {
        VehicleId::from_system_id(self.target.system)
    }
}

impl TryFrom<&HMAAC_COORDINATION_DATA> for CoordinationAction {
    type Error = MsgError;

    fn try_from(w: &HMAAC_COORDINATION_DATA) -> Result<Self, MsgError> {
        let used = usize::from(checks::count(
            COORD,
            "count",
            w.count.into(),
            1,
            MAX_COORDINATION_DIM,
            "1..=16",
        )?);
        checks::floats(
            COORD,
            "action",
            &w.action,
            used,
            Some((-1.0, 1.0)),
            "finite, -1..=1",
        )?;
        Ok(Self {
            target: Target {
                system: w.target_system,
                component: w.target_component,
            },
            step: w.step,
            episode: w.episode,
            action: w.action[..used].to_vec(),
        })
    }
}

impl TryFrom<&CoordinationAction> for HMAAC_COORDINATION_DATA {
    type Error = MsgError;

    fn try_from(c: &CoordinationAction) -> Result<Self, MsgError> {
        let count = checks::count(
            COORD,
            "count",
            c.action.len(),
            1,
            MAX_COORDINATION_DIM,
            "1..=16",
        )?;
        checks::floats(
            COORD,
            "action",
            &c.action,
            c.action.len(),
            Some((-1.0, 1.0)),
            "finite, -1..=1",
        )?;
        Ok(Self {
            step: c.step,
            episode: c.episode,
            action: checks::padded(&c.action),
            target_system: c.target.system,
            target_component: c.target.component,
            count,
        })
    }
}
