//! Unit tests of the commander on synthetic states (the closed-loop ones are in vehicle_tests.rs).

use super::*;

fn commander() -> Commander {
    Commander::new(CommanderParams::from_table(&ParamTable::px4_defaults(1)))
}

#[test]
fn disarmed_output_is_off_and_armed_on_ground_is_idle() {
    let mut c = commander();
    let ground = State::on_ground(0.0, 0.0, 0.0);
    let t = Duration::from_secs(2);
    assert_eq!(c.update(t, &ground), Output::Off);
    assert_eq!(c.arm(t, &ground), CommandResult::Accepted);
    assert_eq!(c.update(t, &ground), Output::Idle);
}

#[test]
fn arming_in_the_air_is_refused() {
    let mut c = commander();
    let flying = State::in_air(Vector3::new(0.0, 0.0, -5.0), 0.0, 600.0);
    assert_eq!(
        c.arm(Duration::from_secs(5), &flying),
        CommandResult::TemporarilyRejected
    );
}

#[test]
fn offboard_on_the_ground_idles_until_asked_to_climb() {
    let mut c = commander();
    let ground = State::on_ground(0.0, 0.0, 0.0);
    let t = Duration::from_secs(2);
    c.offboard_setpoint(t, Setpoint::velocity(Vector3::zeros()));
    assert_eq!(
        c.set_mode(t, &ground, FlightMode::Offboard),
        CommandResult::Accepted
    );
    c.arm(t, &ground);
    assert_eq!(c.update(t, &ground), Output::Idle);
    let climb = Setpoint::velocity(Vector3::new(0.0, 0.0, -1.0));
    c.offboard_setpoint(t, climb);
    assert_eq!(c.update(t, &ground), Output::Fly(climb));
}

#[test]
fn stale_setpoints_do_not_allow_offboard() {
    let mut c = commander();
    let ground = State::on_ground(0.0, 0.0, 0.0);
    c.offboard_setpoint(Duration::from_secs(1), Setpoint::velocity(Vector3::zeros()));
    assert_eq!(
        c.set_mode(Duration::from_millis(2100), &ground, FlightMode::Offboard),
        CommandResult::TemporarilyRejected
    );
}
