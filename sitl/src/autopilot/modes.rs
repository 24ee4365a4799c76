//! PX4 flight modes and how they appear in HEARTBEAT.
//!
//! PX4 packs its mode into `custom_mode` as `main_mode << 16 | sub_mode << 24`
//! (`px4_custom_mode.h`); clients (MAVSDK, QGroundControl) read the mode only from there, and only
//! when `base_mode` has `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`.

/// The PX4 flight modes this autopilot knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    /// MANUAL (main 1).
    Manual,
    /// ALTCTL (main 2).
    Altctl,
    /// POSCTL (main 3): position hold without RC input.
    Posctl,
    /// AUTO.READY (main 4, sub 1).
    AutoReady,
    /// AUTO.TAKEOFF (4, 2).
    AutoTakeoff,
    /// AUTO.LOITER (4, 3), MAVSDK's "Hold".
    AutoLoiter,
    /// AUTO.MISSION (4, 4).
    AutoMission,
    /// AUTO.RTL (4, 5).
    AutoRtl,
    /// AUTO.LAND (4, 6).
    AutoLand,
    /// ACRO (main 5).
    Acro,
    /// OFFBOARD (main 6).
    Offboard,
    /// STABILIZED (main 7).
    Stabilized,
}

const MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: u8 = 1;
const MAV_MODE_FLAG_AUTO_ENABLED: u8 = 4;
const MAV_MODE_FLAG_GUIDED_ENABLED: u8 = 8;
const MAV_MODE_FLAG_STABILIZE_ENABLED: u8 = 16;
const MAV_MODE_FLAG_MANUAL_INPUT_ENABLED: u8 = 64;
const MAV_MODE_FLAG_SAFETY_ARMED: u8 = 128;

impl FlightMode {
    /// Every mode, for tests and lookups.
    pub const ALL: [Self; 12] = [
        Self::Manual,
        Self::Altctl,
        Self::Posctl,
        Self::AutoReady,
        Self::AutoTakeoff,
        Self::AutoLoiter,
        Self::AutoMission,
        Self::AutoRtl,
        Self::AutoLand,
        Self::Acro,
        Self::Offboard,
        Self::Stabilized,
    ];

    /// `(main_mode, sub_mode)` as PX4 numbers them.
    pub fn main_sub(self) -> (u8, u8) {
        match self {
            Self::Manual => (1, 0),
            Self::Altctl => (2, 0),
            Self::Posctl => (3, 0),
            Self::AutoReady => (4, 1),
            Self::AutoTakeoff => (4, 2),
            Self::AutoLoiter => (4, 3),
            Self::AutoMission => (4, 4),
            Self::AutoRtl => (4, 5),
            Self::AutoLand => (4, 6),
            Self::Acro => (5, 0),
            Self::Offboard => (6, 0),
            Self::Stabilized => (7, 0),
        }
    }

    /// The HEARTBEAT `custom_mode` value.
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = self.main_sub();
        (u32::from(main) << 16) | (u32::from(sub) << 24)
    }

    /// The mode a `custom_mode` value names. PX4 accepts a bare AUTO main mode (sub 0) as LOITER.
    pub fn from_custom_mode(custom_mode: u32) -> Option<Self> {
        let main = ((custom_mode >> 16) & 0xFF) as u8;
        let sub = ((custom_mode >> 24) & 0xFF) as u8;
        Self::from_main_sub(main, sub)
    }

    /// The mode of PX4 `(main, sub)` numbers (the form DO_SET_MODE carries in param2/param3).
    pub fn from_main_sub(main: u8, sub: u8) -> Option<Self> {
        if main == 4 && sub == 0 {
            return Some(Self::AutoLoiter);
        }
        let sub = if main == 4 { sub } else { 0 };
        Self::ALL.into_iter().find(|m| m.main_sub() == (main, sub))
    }

    /// HEARTBEAT `base_mode` bits for this mode, PX4-style.
    pub fn base_mode(self, armed: bool) -> u8 {
        let mut bits = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        bits |= match self {
            Self::Manual | Self::Acro => MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
            Self::Altctl | Self::Posctl | Self::Stabilized => {
                MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
            }
            Self::Offboard => MAV_MODE_FLAG_STABILIZE_ENABLED,
            _ => {
                MAV_MODE_FLAG_AUTO_ENABLED
                    | MAV_MODE_FLAG_GUIDED_ENABLED
                    | MAV_MODE_FLAG_STABILIZE_ENABLED
            }
        };
        if armed {
            bits |= MAV_MODE_FLAG_SAFETY_ARMED;
        }
        bits
    }

    /// PX4's name of the mode (as QGroundControl shows it).
    pub fn name(self) -> &'static str {
        match self {
            Self::Manual => "MANUAL",
            Self::Altctl => "ALTCTL",
            Self::Posctl => "POSCTL",
            Self::AutoReady => "AUTO.READY",
            Self::AutoTakeoff => "AUTO.TAKEOFF",
            Self::AutoLoiter => "AUTO.LOITER",
            Self::AutoMission => "AUTO.MISSION",
            Self::AutoRtl => "AUTO.RTL",
            Self::AutoLand => "AUTO.LAND",
            Self::Acro => "ACRO",
            Self::Offboard => "OFFBOARD",
            Self::Stabilized => "STABILIZED",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_modes_match_px4() {
        assert_eq!(FlightMode::Posctl.custom_mode(), 196_608);
        assert_eq!(FlightMode::AutoTakeoff.custom_mode(), 33_816_576);
        assert_eq!(FlightMode::AutoLoiter.custom_mode(), 50_593_792);
        assert_eq!(FlightMode::AutoLand.custom_mode(), 100_925_440);
        assert_eq!(FlightMode::Offboard.custom_mode(), 393_216);
        for m in FlightMode::ALL {
            assert_eq!(FlightMode::from_custom_mode(m.custom_mode()), Some(m));
        }
        assert_eq!(
            FlightMode::from_custom_mode(4 << 16),
            Some(FlightMode::AutoLoiter)
        );
        assert_eq!(FlightMode::from_custom_mode(9 << 16), None);
    }

    #[test]
    fn base_modes_match_the_px4_examples() {
        assert_eq!(FlightMode::AutoLoiter.base_mode(false), 29);
        assert_eq!(FlightMode::AutoLoiter.base_mode(true), 157);
        assert_eq!(FlightMode::Posctl.base_mode(false), 81);
        assert_eq!(FlightMode::Posctl.base_mode(true), 209);
    }
}
