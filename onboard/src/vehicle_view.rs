//! What the companion computer knows about its vehicle, from the autopilot's MAVLink stream:
//! mode and armed flag, local position and heading, GPS health, landed state, and the sensor
//! stand-ins of the simulator (ego grid, step result). Pure: fed one message at a time.

use std::time::Duration;

use msg::dialect::hmaac::{MavLandedState, MavModeFlag, MavSysStatusSensor};
use msg::sitl_to_onboard::{EgoGrid, StepResult};
use msg::{HmaacMessage, MavMessage};

/// Step results kept for the decision loop at most (the oldest go first).
pub const MAX_PENDING_RESULTS: usize = 64;

/// PX4 `custom_mode` of OFFBOARD.
pub const PX4_OFFBOARD: u32 = 6 << 16;

/// The autopilot as last heard.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VehicleView {
    /// Heartbeats seen from the autopilot.
    pub heartbeats: u64,
    /// Armed flag of the last heartbeat.
    pub armed: bool,
    /// `custom_mode` of the last heartbeat.
    pub custom_mode: u32,
    /// Local NED position, m, and the autopilot time it was measured at.
    pub position_ned_m: Option<([f64; 3], Duration)>,
    /// Local NED velocity, m/s.
    pub velocity_ned_m_s: [f64; 3],
    /// Heading, rad.
    pub yaw_rad: Option<f64>,
    /// SYS_STATUS reports a healthy GPS.
    pub gps_ok: bool,
    /// EXTENDED_SYS_STATE: on the ground.
    pub on_ground: bool,
    /// The last ego grid from the simulator.
    pub ego_grid: Option<EgoGrid>,
    /// Step results not yet consumed by the decision loop, oldest first.
    pub step_results: Vec<StepResult>,
    /// Autopilot time of the newest message carrying one, ms since its boot.
    pub time_boot_ms: u32,
    /// Messages from the simulator that failed validation.
    pub invalid_sensor_messages: u64,
    /// `MIS_TAKEOFF_ALT` as the autopilot last reported it (PARAM_VALUE), m.
    pub takeoff_alt_param: Option<f32>,
}

impl VehicleView {
    /// A view that has heard nothing.
    pub fn new() -> Self {
        Self {
            on_ground: true,
            ..Self::default()
        }
    }

    /// In OFFBOARD mode.
    pub fn in_offboard(&self) -> bool {
        self.custom_mode == PX4_OFFBOARD
    }

    /// Altitude above home, m (if the position is known).
    pub fn altitude_m(&self) -> Option<f64> {
        self.position_ned_m.map(|(p, _)| -p[2])
    }

    /// Updates from one message of the autopilot (or the simulator's sensor messages).
    pub fn update(&mut self, message: &MavMessage) {
        match message {
            MavMessage::HEARTBEAT(h) => {
                self.heartbeats += 1;
                self.armed = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                self.custom_mode = h.custom_mode;
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                let values = [p.x, p.y, p.z, p.vx, p.vy, p.vz].map(f64::from);
                if values.iter().all(|v| v.is_finite()) {
                    let at = Duration::from_millis(u64::from(p.time_boot_ms));
                    self.position_ned_m = Some(([values[0], values[1], values[2]], at));
                    self.velocity_ned_m_s = [values[3], values[4], values[5]];
                    self.time_boot_ms = self.time_boot_ms.max(p.time_boot_ms);
                }
            }
            MavMessage::ATTITUDE(a) if a.yaw.is_finite() => {
                self.yaw_rad = Some(f64::from(a.yaw));
                self.time_boot_ms = self.time_boot_ms.max(a.time_boot_ms);
            }
            MavMessage::SYS_STATUS(s) => {
                self.gps_ok = s
                    .onboard_control_sensors_health
                    .contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS);
            }
            MavMessage::PARAM_VALUE(p)
                if p.param_id.to_str().is_ok_and(|n| n == "MIS_TAKEOFF_ALT") =>
            {
                self.takeoff_alt_param = Some(p.param_value);
            }
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.on_ground = e.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND;
            }
            MavMessage::HMAAC_EGO_GRID(_) | MavMessage::HMAAC_STEP_RESULT(_) => {
                match HmaacMessage::try_from(message) {
                    Ok(HmaacMessage::EgoGrid(g)) => self.ego_grid = Some(g),
                    Ok(HmaacMessage::StepResult(r)) => {
                        // bounded: results pile up only while nobody decides (start-up, link trouble)
                        if self.step_results.len() == MAX_PENDING_RESULTS {
                            self.step_results.remove(0);
                        }
                        self.step_results.push(r);
                    }
                    _ => self.invalid_sensor_messages += 1,
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::dialect::hmaac::{HEARTBEAT_DATA, HMAAC_STEP_RESULT_DATA, LOCAL_POSITION_NED_DATA};

    #[test]
    fn heartbeat_position_and_sensor_messages_update_the_view() {
        let mut v = VehicleView::new();
        v.update(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            custom_mode: PX4_OFFBOARD,
            ..Default::default()
        }));
        assert!(v.armed && v.in_offboard());
        v.update(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1500,
            x: 1.0,
            y: 2.0,
            z: -10.0,
            ..Default::default()
        }));
        assert_eq!(v.altitude_m(), Some(10.0));
        assert_eq!(v.time_boot_ms, 1500);
        v.update(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            x: f32::NAN,
            ..Default::default()
        }));
        assert_eq!(v.altitude_m(), Some(10.0), "NaN positions are ignored");
        v.update(&MavMessage::HMAAC_STEP_RESULT(HMAAC_STEP_RESULT_DATA {
            reward: f32::NAN,
            ..Default::default()
        }));
        assert_eq!(v.invalid_sensor_messages, 1);
        assert!(v.step_results.is_empty());
    }
}
