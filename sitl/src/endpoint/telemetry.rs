//! Telemetry messages built from a vehicle's true state, as PX4 fills them.

use std::time::Duration;

use msg::MavMessage;
use msg::dialect::hmaac::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, AUTOPILOT_VERSION_DATA, BATTERY_STATUS_DATA,
    EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, GPS_RAW_INT_DATA, GpsFixType,
    HEARTBEAT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot,
    MavBatteryChargeState, MavBatteryFunction, MavBatteryType, MavLandedState, MavModeFlag,
    MavProtocolCapability, MavState, MavSysStatusSensor, MavType, MavVtolState,
    PROTOCOL_VERSION_DATA, SYS_STATUS_DATA,
};

use super::streams::ids;
use crate::autopilot::commander::LandedState;
use crate::autopilot::geo::Home;
use crate::vehicle::Vehicle;

/// `flight_sw_version` reported in AUTOPILOT_VERSION: 1.15.0, official release (type 255).
const FLIGHT_SW_VERSION: u32 = (1 << 24) | (15 << 16) | 255;

fn time_boot_ms(now: Duration) -> u32 {
    (now.as_millis() % (u128::from(u32::MAX) + 1)) as u32
}

fn deg_e7(deg: f64) -> i32 {
    (deg * 1e7).round() as i32
}

fn clamp_i16(v: f64) -> i16 {
    v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

/// The sensors a PX4 multicopter reports, which MAVSDK's health check reads.
fn sensors() -> MavSysStatusSensor {
    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
}

/// HEARTBEAT with PX4's type, autopilot, modes and status.
pub fn heartbeat(v: &Vehicle) -> MavMessage {
    let c = &v.commander;
    let status = match (c.armed(), c.in_failsafe()) {
        (false, _) => MavState::MAV_STATE_STANDBY,
        (true, false) => MavState::MAV_STATE_ACTIVE,
        (true, true) => MavState::MAV_STATE_CRITICAL,
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: c.mode().custom_mode(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::from_bits_retain(c.mode().base_mode(c.armed())),
        system_status: status,
        mavlink_version: 3,
    })
}

/// SYS_STATUS with the sensor bits (GPS only once it has a fix; PREARM_CHECK once arming can pass).
pub fn sys_status(v: &Vehicle, now: Duration) -> MavMessage {
    let present = sensors() | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
    let mut health = sensors();
    if !v.commander.position_valid(now) {
        health.remove(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS);
    } else if v.state.landed || v.commander.armed() {
        health |= MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
    }
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: present,
        onboard_control_sensors_health: health,
        load: 200,
        voltage_battery: (v.battery.voltage_v() * 1000.0).round() as u16,
        current_battery: clamp_i16(v.battery.current_a() * 100.0),
        battery_remaining: (v.battery.remaining() * 100.0).round() as i8,
        ..Default::default()
    })
}

/// EXTENDED_SYS_STATE.
pub fn extended_sys_state(v: &Vehicle) -> MavMessage {
    let landed = match v.commander.landed_state(&v.state) {
        LandedState::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        LandedState::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
        LandedState::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        LandedState::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
    };
    MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state: landed,
    })
}

/// LOCAL_POSITION_NED.
pub fn local_position(v: &Vehicle, now: Duration) -> MavMessage {
    let (p, vel) = (v.state.position_ned_m, v.state.velocity_ned_m_s);
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: time_boot_ms(now),
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        vx: vel.x as f32,
        vy: vel.y as f32,
        vz: vel.z as f32,
    })
}

/// GLOBAL_POSITION_INT from the home point.
pub fn global_position(v: &Vehicle, home: &Home, now: Duration) -> MavMessage {
    let (p, vel) = (v.state.position_ned_m, v.state.velocity_ned_m_s);
    let (lat, lon) = home.reproject(p.x, p.y);
    let heading_cdeg =
        (v.state.yaw_rad().to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36_000;
    MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        time_boot_ms: time_boot_ms(now),
        lat: deg_e7(lat),
        lon: deg_e7(lon),
        alt: (home.amsl(p.z) * 1000.0).round() as i32,
        relative_alt: (-p.z * 1000.0).round() as i32,
        vx: clamp_i16(vel.x * 100.0),
        vy: clamp_i16(vel.y * 100.0),
        vz: clamp_i16(vel.z * 100.0),
        hdg: heading_cdeg,
    })
}

/// ATTITUDE (roll, pitch, yaw of the FRD body in NED; body rates).
pub fn attitude(v: &Vehicle, now: Duration) -> MavMessage {
    let (roll, pitch, yaw) = v.state.attitude.euler_angles();
    let w = v.state.rates_frd_rad_s;
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: time_boot_ms(now),
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        rollspeed: w.x as f32,
        pitchspeed: w.y as f32,
        yawspeed: w.z as f32,
    })
}

/// ATTITUDE_QUATERNION (w, x, y, z).
pub fn attitude_quaternion(v: &Vehicle, now: Duration) -> MavMessage {
    let q = v.state.attitude.quaternion();
    let w = v.state.rates_frd_rad_s;
    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms: time_boot_ms(now),
        q1: q.w as f32,
        q2: q.i as f32,
        q3: q.j as f32,
        q4: q.k as f32,
        rollspeed: w.x as f32,
        pitchspeed: w.y as f32,
        yawspeed: w.z as f32,
        repr_offset_q: [0.0; 4],
    })
}

/// HOME_POSITION: home is the local origin.
pub fn home_position(home: &Home, now: Duration) -> MavMessage {
    MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        latitude: deg_e7(home.lat_deg),
        longitude: deg_e7(home.lon_deg),
        altitude: (home.alt_amsl_m * 1000.0).round() as i32,
        q: [1.0, 0.0, 0.0, 0.0],
        time_usec: now.as_micros() as u64,
        ..Default::default()
    })
}

/// GPS_RAW_INT: a 3D fix with ten satellites once the fix delay has passed.
pub fn gps_raw(v: &Vehicle, home: &Home, now: Duration) -> MavMessage {
    let p = v.state.position_ned_m;
    let (lat, lon) = home.reproject(p.x, p.y);
    let fix = v.commander.position_valid(now);
    let ground = v.state.velocity_ned_m_s.xy();
    let cog =
        (ground.y.atan2(ground.x).to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36_000;
    MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
        time_usec: now.as_micros() as u64,
        lat: deg_e7(lat),
        lon: deg_e7(lon),
        alt: (home.amsl(p.z) * 1000.0).round() as i32,
        eph: 80,
        epv: 120,
        vel: (ground.norm() * 100.0).round().min(65_534.0) as u16,
        cog,
        fix_type: if fix {
            GpsFixType::GPS_FIX_TYPE_3D_FIX
        } else {
            GpsFixType::GPS_FIX_TYPE_NO_FIX
        },
        satellites_visible: if fix { 10 } else { 0 },
        alt_ellipsoid: (home.amsl(p.z) * 1000.0).round() as i32,
        h_acc: 500,
        v_acc: 800,
        vel_acc: 200,
        hdg_acc: 0,
        yaw: 0,
    })
}

/// BATTERY_STATUS of the pack, one cell voltage per cell.
pub fn battery_status(v: &Vehicle) -> MavMessage {
    let b = &v.battery;
    let mut voltages = [u16::MAX; 10];
    let cells = usize::from(b.cells()).min(10);
    let cell_mv = (b.voltage_v() / f64::from(b.cells().max(1)) * 1000.0).round() as u16;
    for slot in voltages.iter_mut().take(cells) {
        *slot = cell_mv;
    }
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        current_consumed: b.used_mah().round() as i32,
        energy_consumed: -1,
        temperature: i16::MAX,
        voltages,
        current_battery: clamp_i16(b.current_a() * 100.0),
        id: 0,
        battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
        battery_remaining: (b.remaining() * 100.0).round() as i8,
        charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
        ..Default::default()
    })
}

/// AUTOPILOT_VERSION with the capabilities this vehicle implements (no FTP, no fence or rally).
pub fn autopilot_version(v: &Vehicle) -> MavMessage {
    let caps = MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2;
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: caps,
        // unique per vehicle, as PX4 SITL adds sysid - 1
        uid: 0x4841_4D41_4143_0000 + u64::from(v.id.as_u8()),
        flight_sw_version: FLIGHT_SW_VERSION,
        vendor_id: 0,
        product_id: 0,
        ..Default::default()
    })
}

/// PROTOCOL_VERSION as PX4 sends it (MAVLink 2).
pub fn protocol_version() -> MavMessage {
    MavMessage::PROTOCOL_VERSION(PROTOCOL_VERSION_DATA {
        version: 200,
        min_version: 100,
        max_version: 200,
        ..Default::default()
    })
}

/// The message of stream `id`, if it is one this vehicle streams.
pub fn stream_message(id: u32, v: &Vehicle, home: &Home, now: Duration) -> Option<MavMessage> {
    Some(match id {
        ids::HEARTBEAT => heartbeat(v),
        ids::SYS_STATUS => sys_status(v, now),
        ids::EXTENDED_SYS_STATE => extended_sys_state(v),
        ids::LOCAL_POSITION_NED => local_position(v, now),
        ids::GLOBAL_POSITION_INT => global_position(v, home, now),
        ids::ATTITUDE => attitude(v, now),
        ids::ATTITUDE_QUATERNION => attitude_quaternion(v, now),
        ids::HOME_POSITION => home_position(home, now),
        ids::GPS_RAW_INT => gps_raw(v, home, now),
        ids::BATTERY_STATUS => battery_status(v),
        _ => return None,
    })
}

/// A message REQUEST_MESSAGE can ask for: every stream plus AUTOPILOT_VERSION and PROTOCOL_VERSION.
pub fn requested_message(id: u32, v: &Vehicle, home: &Home, now: Duration) -> Option<MavMessage> {
    match id {
        148 => Some(autopilot_version(v)),
        300 => Some(protocol_version()),
        _ => stream_message(id, v, home, now),
    }
}
