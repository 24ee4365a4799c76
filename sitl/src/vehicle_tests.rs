//! Closed-loop tests of the commander's PX4 semantics: commander + controller + physics at 1 kHz.

use super::*;
use crate::autopilot::commander::{CommandResult, LandedState};
use crate::autopilot::modes::FlightMode;
use crate::autopilot::params::ParamValue;
use crate::control::Setpoint;
use crate::dynamics::DynamicsParams;
use nalgebra::{Vector2, Vector3};

struct Sim {
    quad: Quadrotor,
    vehicle: Vehicle,
    now: Duration,
}

impl Sim {
    fn new() -> Self {
        let quad = Quadrotor::new(DynamicsParams::default());
        let vehicle = Vehicle::new(
            VehicleId::new(0).unwrap(),
            &quad,
            &ControlParams::default(),
            3.0,
            -2.0,
            0.0,
        )
        .unwrap();
        Self {
            quad,
            vehicle,
            now: Duration::ZERO,
        }
    }

    fn run(&mut self, seconds: f64) {
        self.run_with(seconds, |_, _| {});
    }

    /// Runs `seconds` of simulated time, calling `each_tick(vehicle, now)` before every tick.
    fn run_with(&mut self, seconds: f64, mut each_tick: impl FnMut(&mut Vehicle, Duration)) {
        let ticks = (seconds * 1000.0).round() as u64;
        for _ in 0..ticks {
            self.now += Duration::from_millis(1);
            each_tick(&mut self.vehicle, self.now);
            self.vehicle.step(&self.quad, self.now);
            assert!(self.vehicle.state.is_finite());
        }
    }

    fn altitude(&self) -> f64 {
        -self.vehicle.state.position_ned_m.z
    }

    fn arm(&mut self) -> CommandResult {
        let state = self.vehicle.state;
        self.vehicle.commander.arm(self.now, &state)
    }
}

#[test]
fn boots_disarmed_in_loiter_and_refuses_to_arm_before_the_gps_fix() {
    let mut sim = Sim::new();
    assert!(!sim.vehicle.commander.armed());
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::AutoLoiter);
    assert_eq!(sim.arm(), CommandResult::TemporarilyRejected);
    sim.run(1.0);
    assert_eq!(sim.arm(), CommandResult::Accepted);
    assert!(sim.vehicle.commander.armed());
}

#[test]
fn takeoff_is_refused_while_disarmed() {
    let mut sim = Sim::new();
    sim.run(1.5);
    let state = sim.vehicle.state;
    assert_eq!(
        sim.vehicle.commander.takeoff(sim.now, &state, None),
        CommandResult::TemporarilyRejected
    );
}

#[test]
fn takeoff_climbs_to_mis_takeoff_alt_then_loiters_then_lands_and_disarms() {
    let mut sim = Sim::new();
    sim.vehicle
        .params
        .set("MIS_TAKEOFF_ALT", ParamValue::Real32(5.0))
        .unwrap();
    sim.vehicle.params_changed();
    sim.run(1.2);
    assert_eq!(sim.arm(), CommandResult::Accepted);
    let state = sim.vehicle.state;
    assert_eq!(
        sim.vehicle.commander.takeoff(sim.now, &state, None),
        CommandResult::Accepted
    );
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::AutoTakeoff);
    sim.run(1.0);
    assert_eq!(
        sim.vehicle.commander.landed_state(&sim.vehicle.state),
        LandedState::Takeoff
    );
    sim.run(7.0);
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::AutoLoiter);
    assert!(
        (sim.altitude() - 5.0).abs() < 0.2,
        "altitude {}",
        sim.altitude()
    );
    let xy = sim.vehicle.state.position_ned_m.xy();
    assert!(
        (xy - Vector2::new(3.0, -2.0)).norm() < 0.2,
        "held position {xy}"
    );
    sim.run(5.0);
    assert!(
        (sim.altitude() - 5.0).abs() < 0.1,
        "hold altitude {}",
        sim.altitude()
    );

    let state = sim.vehicle.state;
    assert_eq!(
        sim.vehicle.commander.disarm(&state, false),
        CommandResult::Denied,
        "no disarm in the air"
    );
    assert_eq!(sim.vehicle.commander.land(&state), CommandResult::Accepted);
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::AutoLand);
    let mut waited = 0.0;
    while !sim.vehicle.state.landed && waited < 10.0 {
        sim.run(0.05);
        waited += 0.05;
    }
    assert!(
        sim.vehicle.state.landed,
        "touched down at 0.7 m/s from 5 m within 10 s"
    );
    assert!(
        waited > 5.0 / 0.7 - 1.0,
        "descended at MPC_LAND_SPEED, took {waited} s"
    );
    assert!(
        sim.vehicle.commander.armed(),
        "still armed right after touchdown"
    );
    sim.run(1.5);
    assert!(
        sim.vehicle.commander.armed(),
        "COM_DISARM_LAND = 2 s not yet over"
    );
    sim.run(0.6);
    assert!(!sim.vehicle.commander.armed(), "COM_DISARM_LAND = 2 s");
    let events: Vec<_> = sim.vehicle.commander.drain_events().collect();
    assert!(events.contains(&crate::autopilot::commander::Event::TakeoffDetected));
    assert!(events.contains(&crate::autopilot::commander::Event::Disarmed("landed")));
}

#[test]
fn an_armed_vehicle_that_never_takes_off_disarms_after_com_disarm_prflt() {
    let mut sim = Sim::new();
    sim.run(1.0);
    assert_eq!(sim.arm(), CommandResult::Accepted);
    sim.run(9.5);
    assert!(sim.vehicle.commander.armed());
    sim.run(1.0);
    assert!(!sim.vehicle.commander.armed());
}

#[test]
fn offboard_needs_a_setpoint_stream_and_falls_back_to_position_hold_when_it_stops() {
    let mut sim = Sim::new();
    sim.run(1.0);
    let state = sim.vehicle.state;
    assert_eq!(
        sim.vehicle
            .commander
            .set_mode(sim.now, &state, FlightMode::Offboard),
        CommandResult::TemporarilyRejected,
        "no setpoints yet"
    );
    // Stream a climb-and-fly setpoint at 20 Hz, switch to offboard, arm.
    let sp = Setpoint::velocity_xy_at_z(Vector2::new(2.0, 0.0), -10.0);
    let stream = |v: &mut Vehicle, now: Duration| {
        if now.as_millis().is_multiple_of(50) {
            v.commander.offboard_setpoint(now, sp);
        }
    };
    sim.run_with(0.2, stream);
    let state = sim.vehicle.state;
    assert_eq!(
        sim.vehicle
            .commander
            .set_mode(sim.now, &state, FlightMode::Offboard),
        CommandResult::Accepted
    );
    assert_eq!(sim.arm(), CommandResult::Accepted);
    sim.run_with(10.0, stream);
    let v = sim.vehicle.state.velocity_ned_m_s;
    assert!((v.x - 2.0).abs() < 0.15, "north velocity {v}");
    assert!(
        (sim.altitude() - 10.0).abs() < 0.3,
        "altitude {}",
        sim.altitude()
    );
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::Offboard);

    // Setpoints stop: after COM_OF_LOSS_T = 1 s the vehicle holds position in POSCTL.
    sim.run(0.9);
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::Offboard);
    sim.run(0.2);
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::Posctl);
    assert!(sim.vehicle.commander.in_failsafe());
    sim.run(6.0);
    let v = sim.vehicle.state.velocity_ned_m_s;
    assert!(v.norm() < 0.1, "stopped: {v}");
    assert!(
        sim.vehicle
            .commander
            .drain_events()
            .any(|e| e == crate::autopilot::commander::Event::OffboardLost)
    );
}

#[test]
fn offboard_loss_action_land_is_honoured() {
    let mut sim = Sim::new();
    sim.vehicle
        .params
        .set("COM_OBL_RC_ACT", ParamValue::Int32(4))
        .unwrap();
    sim.vehicle.params_changed();
    sim.run(1.0);
    let sp = Setpoint::position(Vector3::new(3.0, -2.0, -4.0));
    sim.vehicle.commander.offboard_setpoint(sim.now, sp);
    let state = sim.vehicle.state;
    assert_eq!(
        sim.vehicle
            .commander
            .set_mode(sim.now, &state, FlightMode::Offboard),
        CommandResult::Accepted
    );
    assert_eq!(sim.arm(), CommandResult::Accepted);
    sim.run_with(6.0, |v, now| v.commander.offboard_setpoint(now, sp));
    assert!((sim.altitude() - 4.0).abs() < 0.3);
    sim.run(1.5);
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::AutoLand);
}

#[test]
fn return_to_launch_climbs_flies_home_and_lands() {
    let mut sim = Sim::new();
    sim.vehicle
        .params
        .set("RTL_RETURN_ALT", ParamValue::Real32(6.0))
        .unwrap();
    sim.vehicle.params_changed();
    sim.run(1.0);
    sim.arm();
    let state = sim.vehicle.state;
    sim.vehicle.commander.takeoff(sim.now, &state, Some(3.0));
    sim.run(6.0);
    let state = sim.vehicle.state;
    assert_eq!(
        sim.vehicle.commander.return_to_launch(&state),
        CommandResult::Accepted
    );
    sim.run(25.0);
    assert!(sim.vehicle.state.landed, "landed");
    assert!(
        sim.vehicle.state.position_ned_m.xy().norm() < 0.5,
        "at home: {}",
        sim.vehicle.state.position_ned_m
    );
}

#[test]
fn forced_disarm_in_the_air_stops_the_motors() {
    let mut sim = Sim::new();
    sim.run(1.0);
    sim.arm();
    let state = sim.vehicle.state;
    sim.vehicle.commander.takeoff(sim.now, &state, Some(3.0));
    sim.run(4.0);
    let state = sim.vehicle.state;
    assert_eq!(
        sim.vehicle.commander.disarm(&state, true),
        CommandResult::Accepted
    );
    sim.run(0.1);
    assert_eq!(*sim.vehicle.motors(), MotorCommands::OFF);
}

#[test]
fn manual_modes_and_missions_are_refused_without_rc_or_mission() {
    let mut sim = Sim::new();
    sim.run(1.0);
    let state = sim.vehicle.state;
    for mode in [
        FlightMode::Manual,
        FlightMode::Altctl,
        FlightMode::Stabilized,
        FlightMode::AutoMission,
    ] {
        assert_eq!(
            sim.vehicle.commander.set_mode(sim.now, &state, mode),
            CommandResult::TemporarilyRejected
        );
    }
    assert_eq!(
        sim.vehicle
            .commander
            .set_mode(sim.now, &state, FlightMode::Posctl),
        CommandResult::Accepted
    );
    assert_eq!(sim.vehicle.commander.mode(), FlightMode::Posctl);
}

#[test]
fn the_battery_drains_while_flying() {
    let mut sim = Sim::new();
    sim.run(1.0);
    sim.arm();
    let state = sim.vehicle.state;
    sim.vehicle.commander.takeoff(sim.now, &state, Some(3.0));
    sim.run(10.0);
    assert!(
        sim.vehicle.battery.used_mah() > 30.0,
        "{}",
        sim.vehicle.battery.used_mah()
    );
    assert!(sim.vehicle.battery.voltage_v() < 16.8);
}

#[test]
fn controller_gains_are_parameters_and_a_bad_gain_is_refused() {
    let mut sim = Sim::new();
    let before = sim.vehicle.params.len();
    assert!(before > 30, "PX4 gains listed: {before}");
    assert_eq!(sim.vehicle.params.get("MPC_XY_VEL_MAX"), 12.0);
    assert!(sim.vehicle.params.iter().all(|p| p.name.len() <= 16));
    // a slower horizontal limit is applied to the controller
    sim.vehicle
        .params
        .set("MPC_XY_VEL_MAX", ParamValue::Real32(1.0))
        .unwrap();
    assert!(sim.vehicle.params_changed());
    sim.run(1.0);
    sim.arm();
    let state = sim.vehicle.state;
    sim.vehicle.commander.takeoff(sim.now, &state, Some(3.0));
    sim.run(6.0);
    let far = Setpoint::position(Vector3::new(60.0, -2.0, -3.0));
    sim.vehicle.commander.offboard_setpoint(sim.now, far);
    let state = sim.vehicle.state;
    sim.vehicle
        .commander
        .set_mode(sim.now, &state, FlightMode::Offboard);
    let mut fastest: f64 = 0.0;
    sim.run_with(8.0, |v, now| {
        v.commander.offboard_setpoint(now, far);
        fastest = fastest.max(v.state.velocity_ned_m_s.xy().norm());
    });
    assert!(
        fastest < 1.15,
        "MPC_XY_VEL_MAX = 1 m/s respected: {fastest}"
    );
    // a negative gain does not validate: refused and reverted
    sim.vehicle
        .params
        .set("MPC_XY_P", ParamValue::Real32(-5.0))
        .unwrap();
    assert!(!sim.vehicle.params_changed());
    assert_eq!(sim.vehicle.params.get("MPC_XY_P"), f64::from(0.95f32));
}
