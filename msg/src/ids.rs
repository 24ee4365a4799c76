//! Who is who on the wire: vehicle indices, MAVLink system and component ids.
//!
//! Vehicle `i` (0-based) is MAVLink system id `i + 1`, as in PX4 SITL. At most
//! [`MAX_VEHICLES`] = 200 vehicles exist, so vehicle system ids are 1..=200 and never collide
//! with the ground-station ids that MAVSDK (245) and QGroundControl (255) use. The Coordination
//! Point takes its own system id outside that range ([`DEFAULT_CP_SYSTEM_ID`]).

use crate::error::MsgError;

/// Largest number of vehicles in one swarm.
pub const MAX_VEHICLES: usize = 200;

/// Default system id of the Coordination Point: above every vehicle id, below MAVSDK's 245.
pub const DEFAULT_CP_SYSTEM_ID: u8 = 240;

/// Component id of the Coordination Point (`MAV_COMP_ID_MISSIONPLANNER`).
pub const CP_COMPONENT_ID: u8 = 190;

/// Component id of a UAV's companion computer (`MAV_COMP_ID_ONBOARD_COMPUTER`).
pub const ONBOARD_COMPONENT_ID: u8 = 191;

/// Component id of an autopilot (`MAV_COMP_ID_AUTOPILOT1`); the sitl radio speaks for the vehicle with it.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;

/// A 0-based vehicle index, `0..MAX_VEHICLES`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct VehicleId(u8);

impl VehicleId {
    /// The vehicle with 0-based index `index`, if it is below [`MAX_VEHICLES`].
    pub fn new(index: usize) -> Option<Self> {
        (index < MAX_VEHICLES).then_some(Self(index as u8))
    }

    /// The vehicle whose MAVLink system id is `system_id` (1..=200).
    pub fn from_system_id(system_id: u8) -> Option<Self> {
        system_id.checked_sub(1).and_then(|i| Self::new(i.into()))
    }

    /// Validates a `vehicle` field of message `message`.
    pub(crate) fn from_wire(
        message: &'static str,
        field: &'static str,
        raw: u8,
    ) -> Result<Self, MsgError> {
        Self::new(raw.into()).ok_or_else(|| MsgError::OutOfRange {
            message,
            field,
            value: raw.to_string(),
            allowed: "0..=199",
        })
    }

    /// 0-based index.
    pub fn index(self) -> usize {
        self.0.into()
    }

    /// The raw `vehicle` field value.
    pub fn as_u8(self) -> u8 {
        self.0
    }

    /// MAVLink system id of this vehicle (`index + 1`).
    pub fn system_id(self) -> u8 {
        self.0 + 1
    }
}

impl std::fmt::Display for VehicleId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// The `target_system` / `target_component` pair of an addressed message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Target {
    /// Receiving system id (0 = broadcast).
    pub system: u8,
    /// Receiving component id (0 = all components).
    pub component: u8,
}

impl Target {
    /// Everyone.
    pub const BROADCAST: Self = Self {
        system: 0,
        component: 0,
    };

    /// The Coordination Point with system id `system`.
    pub fn cp(system: u8) -> Self {
        Self {
            system,
            component: CP_COMPONENT_ID,
        }
    }

    /// The companion computer of `vehicle`.
    pub fn onboard(vehicle: VehicleId) -> Self {
        Self {
            system: vehicle.system_id(),
            component: ONBOARD_COMPONENT_ID,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn system_ids_are_index_plus_one() {
        let v = VehicleId::new(0).unwrap();
        assert_eq!(v.system_id(), 1);
        assert_eq!(VehicleId::new(199).unwrap().system_id(), 200);
        assert_eq!(VehicleId::new(200), None);
        assert_eq!(VehicleId::from_system_id(1), Some(v));
        assert_eq!(VehicleId::from_system_id(0), None);
        assert_eq!(VehicleId::from_system_id(201), None);
        assert!(usize::from(DEFAULT_CP_SYSTEM_ID) > MAX_VEHICLES);
    }
}
