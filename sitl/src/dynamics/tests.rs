//! Unit tests of the quadrotor model: equilibria, analytic solutions, ground contact,
//! determinism and the config round trip.

use nalgebra::Vector3;
use settings::{ConfigError, load_str};

use super::*;

fn iris() -> Quadrotor {
    Quadrotor::new(DynamicsParams::default())
}

fn steps(seconds: f64, dt: f64) -> usize {
    (seconds / dt).round() as usize
}

#[test]
fn hover_thrust_equilibrium_keeps_still_for_5_s() {
    let quad = iris();
    let start = Vector3::new(3.0, -2.0, -10.0);
    let mut state = quad.hover_state(start, 0.7);
    let hover = MotorCommands::splat(quad.params().hover_command());
    let mut worst = 0.0_f64;
    for _ in 0..steps(5.0, quad.params().dt_s) {
        quad.step(&mut state, &hover);
        worst = worst.max((state.position_ned_m - start).norm());
    }
    eprintln!("hover equilibrium: worst position error over 5 s = {worst:.3e} m");
    assert!(worst < 1e-9, "drifted {worst} m");
    assert!(state.velocity_ned_m_s.norm() < 1e-9);
    assert!(state.rates_frd_rad_s.norm() < 1e-9);
    assert!(!state.landed);
    // The hover command of the Iris is close to PX4's default MPC_THR_HOVER of 0.5.
    assert!((quad.params().hover_command() - 0.5204).abs() < 1e-3);
}

#[test]
fn free_fall_without_drag_matches_half_g_t_squared() {
    let params = DynamicsParams {
        linear_drag_n_s_per_m: Vector3::zeros(),
        ..DynamicsParams::default()
    };
    let quad = Quadrotor::new(params);
    let g = quad.params().gravity_m_s2;
    let mut state = State::in_air(Vector3::new(0.0, 0.0, -100.0), 0.0, 0.0);
    let n = steps(3.0, quad.params().dt_s);
    for _ in 0..n {
        quad.step(&mut state, &MotorCommands::OFF);
    }
    let t = n as f64 * quad.params().dt_s;
    let expected_z = -100.0 + 0.5 * g * t * t;
    let err = (state.position_ned_m.z - expected_z).abs();
    eprintln!(
        "free fall 3 s: z error {err:.3e} m (fell {:.4} m)",
        0.5 * g * t * t
    );
    assert!(err < 1e-9, "z {} vs {expected_z}", state.position_ned_m.z);
    assert!((state.velocity_ned_m_s.z - g * t).abs() < 1e-9);
    assert!(state.velocity_ned_m_s.xy().norm() == 0.0);
}

#[test]
fn free_fall_with_linear_drag_matches_the_analytic_solution() {
    let c = 0.3;
    let params = DynamicsParams {
        linear_drag_n_s_per_m: Vector3::new(0.55, 0.55, c),
        ..DynamicsParams::default()
    };
    let quad = Quadrotor::new(params);
    let (m, g) = (quad.params().mass_kg, quad.params().gravity_m_s2);
    let mut state = State::in_air(Vector3::new(0.0, 0.0, -200.0), 0.0, 0.0);
    let n = steps(4.0, quad.params().dt_s);
    for _ in 0..n {
        quad.step(&mut state, &MotorCommands::OFF);
    }
    let t = n as f64 * quad.params().dt_s;
    // m v' = m g - c v  =>  v = (m g / c)(1 - e^(-c t / m)), z = z0 + (m g / c)(t - (m / c)(1 - e^(-c t / m)))
    let decay = 1.0 - (-c * t / m).exp();
    let v_expected = m * g / c * decay;
    let z_expected = -200.0 + m * g / c * (t - m / c * decay);
    let (ez, ev) = (
        (state.position_ned_m.z - z_expected).abs(),
        (state.velocity_ned_m_s.z - v_expected).abs(),
    );
    eprintln!("free fall with drag 4 s: z error {ez:.3e} m, v error {ev:.3e} m/s");
    assert!(ez < 1e-8 && ev < 1e-8);
    assert!(v_expected < g * t * 0.9, "drag should matter in this test");
}

#[test]
fn at_rest_on_the_ground_there_is_no_drift_over_10_s() {
    let quad = iris();
    let start = State::on_ground(5.0, -7.0, 1.2);
    // Motors off, then idle-ish and lopsided commands below the weight: none may move it.
    for cmd in [MotorCommands::OFF, MotorCommands([0.45, 0.1, 0.3, 0.0])] {
        let mut state = start;
        for _ in 0..steps(10.0, quad.params().dt_s) {
            let report = quad.step(&mut state, &cmd);
            assert!(!report.touched_down);
        }
        assert!(state.landed);
        assert_eq!(state.position_ned_m, start.position_ned_m, "{cmd:?}");
        assert_eq!(state.attitude, start.attitude, "{cmd:?}");
        assert_eq!(state.velocity_ned_m_s, Vector3::zeros());
        assert_eq!(state.rates_frd_rad_s, Vector3::zeros());
    }
}

#[test]
fn a_dropped_vehicle_touches_down_once_and_then_rests() {
    let quad = iris();
    let mut state = State::in_air(Vector3::new(0.0, 0.0, -1.0), 0.3, 0.0);
    let mut touchdowns = Vec::new();
    for i in 0..2000 {
        let report = quad.step(&mut state, &MotorCommands::OFF);
        assert!(
            state.position_ned_m.z <= 0.0,
            "sank below ground at step {i}"
        );
        if report.touched_down {
            touchdowns.push((i, report.impact_speed_m_s));
        }
    }
    assert_eq!(touchdowns.len(), 1, "{touchdowns:?}");
    let free_fall_speed = (2.0 * quad.params().gravity_m_s2 * 1.0).sqrt();
    assert!(
        (touchdowns[0].1 - free_fall_speed).abs() < 0.05,
        "{touchdowns:?}"
    );
    assert!(state.landed);
    assert_eq!(state.position_ned_m.z, 0.0);
    assert!((state.yaw_rad() - 0.3).abs() < 1e-12);
}

#[test]
fn full_throttle_lifts_off_the_ground() {
    let quad = iris();
    let mut state = State::on_ground(0.0, 0.0, 0.0);
    for _ in 0..500 {
        quad.step(&mut state, &MotorCommands::splat(1.0));
    }
    assert!(!state.landed);
    assert!(state.altitude_m() > 0.5, "altitude {}", state.altitude_m());
    assert!(state.position_ned_m.xy().norm() < 1e-9);
}

#[test]
fn motor_lag_follows_the_up_and_down_time_constants() {
    let quad = iris();
    let w_max = quad.params().max_rotor_speed_rad_s;
    // On the ground below the weight nothing moves but the rotors. Spin up 0 -> w_max(0.4).
    let mut state = State::on_ground(0.0, 0.0, 0.0);
    let target = w_max * 0.4_f64.sqrt();
    for _ in 0..25 {
        quad.step(&mut state, &MotorCommands::splat(0.4));
    }
    let expected = target * (1.0 - (-0.025_f64 / 0.0125).exp());
    assert!((state.rotor_speeds_rad_s[0] - expected).abs() < 1e-3 * target);
    // Spin down to zero: one down time constant (25 ms) leaves 1/e.
    let start = state.rotor_speeds_rad_s[0];
    for _ in 0..25 {
        quad.step(&mut state, &MotorCommands::OFF);
    }
    let expected = start * (-1.0_f64).exp();
    assert!((state.rotor_speeds_rad_s[0] - expected).abs() < 1e-3 * start);
}

#[test]
fn non_finite_and_out_of_range_commands_are_safe() {
    let quad = iris();
    let mut state = quad.hover_state(Vector3::new(0.0, 0.0, -10.0), 0.0);
    for _ in 0..1000 {
        quad.step(
            &mut state,
            &MotorCommands([f64::NAN, f64::INFINITY, -3.0, 7.0]),
        );
        assert!(state.is_finite());
        assert!(
            state
                .rotor_speeds_rad_s
                .iter()
                .all(|&w| (0.0..=1100.0).contains(&w))
        );
    }
}

#[test]
fn torque_signs_follow_frd_and_the_px4_motor_order() {
    let quad = iris();
    let h = quad.params().hover_command();
    let run = |cmd: [f64; 4]| {
        let mut state = quad.hover_state(Vector3::new(0.0, 0.0, -50.0), 0.0);
        for _ in 0..50 {
            quad.step(&mut state, &MotorCommands(cmd));
        }
        state.rates_frd_rad_s
    };
    // Front rotors (0, 2) harder: nose up, +pitch.
    assert!(run([h + 0.05, h, h + 0.05, h]).y > 0.1);
    // Right rotors (0, 3) harder: right side up, -roll.
    assert!(run([h + 0.05, h, h, h + 0.05]).x < -0.1);
    // CCW rotors (0, 1) harder: their reaction yaws the body clockwise from above, +yaw.
    assert!(run([h + 0.05, h + 0.05, h, h]).z > 0.01);
}

/// Lopsided, time-varying commands that tumble the vehicle.
fn tumble_command(i: usize) -> MotorCommands {
    let t = i as f64 * 1e-3;
    MotorCommands([
        0.55 + 0.4 * (3.0 * t).sin(),
        0.5 + 0.3 * (5.0 * t).cos(),
        0.6 - 0.35 * (2.0 * t).sin(),
        0.45 + 0.25 * (7.0 * t).cos(),
    ])
}

#[test]
fn same_inputs_give_bit_identical_states() {
    let quad = iris();
    let run = || {
        let mut state = quad.hover_state(Vector3::new(0.0, 0.0, -300.0), 0.1);
        let mut trace = Vec::with_capacity(3000);
        for i in 0..3000 {
            quad.step(&mut state, &tumble_command(i));
            trace.push(state.to_array().map(f64::to_bits));
        }
        trace
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    // And it did move, so the comparison means something.
    assert_ne!(a[0], a[2999]);
}

#[test]
fn the_quaternion_stays_normalised_while_tumbling() {
    let quad = iris();
    let mut state = quad.hover_state(Vector3::new(0.0, 0.0, -1000.0), 0.0);
    let mut worst = 0.0_f64;
    for i in 0..10_000 {
        quad.step(&mut state, &tumble_command(i));
        worst = worst.max((state.attitude.quaternion().norm() - 1.0).abs());
    }
    assert!(state.rates_frd_rad_s.norm() > 1.0, "should have tumbled");
    assert!(worst < 1e-14, "norm error {worst}");
}

#[test]
fn default_raw_config_validates_to_the_default_params() {
    use settings::Validate;
    let params = RawDynamicsParams::default()
        .validate()
        .expect("defaults are valid");
    assert_eq!(params, DynamicsParams::default());
    let from_toml = load_str::<RawDynamicsParams>("", "dynamics.toml").expect("empty is valid");
    assert_eq!(from_toml, DynamicsParams::default());
}

#[test]
fn config_keys_override_and_rotors_parse() {
    let text = r#"
        mass_kg = 2.0
        dt_s = 0.0005
        rotors = [
            { x_m = 0.15, y_m = 0.15, spin = "ccw" },
            { x_m = -0.15, y_m = -0.15, spin = "ccw" },
            { x_m = 0.15, y_m = -0.15, spin = "cw" },
            { x_m = -0.15, y_m = 0.15, spin = "cw" },
        ]
    "#;
    let params = load_str::<RawDynamicsParams>(text, "dynamics.toml").expect("valid");
    assert_eq!(params.mass_kg, 2.0);
    assert_eq!(params.dt_s, 0.0005);
    assert_eq!(params.rotors[2].spin, SpinDirection::Cw);
    assert_eq!(params.rotors[3].position_frd_m.y, 0.15);
}

fn invalid(text: &str) -> String {
    match load_str::<RawDynamicsParams>(text, "dynamics.toml") {
        Err(err @ ConfigError::Invalid { .. }) => err.to_string(),
        other => panic!("expected an invalid-value error for {text:?}, got {other:?}"),
    }
}

#[test]
fn invalid_configs_name_the_key() {
    assert!(invalid("mass_kg = 0.0").contains("mass_kg"));
    assert!(invalid("mass_kg = nan").contains("mass_kg"));
    assert!(invalid("inertia_kg_m2 = [0.03, -1.0, 0.05]").contains("inertia_kg_m2[y]"));
    assert!(invalid("motor_time_constant_up_s = 0.0005").contains("at least dt_s"));
    assert!(invalid("mass_kg = 5.0").contains("thrust-to-weight"));
    let same_spin = r#"rotors = [
        { x_m = 0.13, y_m = 0.22, spin = "ccw" }, { x_m = -0.13, y_m = -0.20, spin = "ccw" },
        { x_m = 0.13, y_m = -0.22, spin = "ccw" }, { x_m = -0.13, y_m = 0.20, spin = "ccw" } ]"#;
    assert!(invalid(same_spin).contains("rotors"));
    let on_a_line = r#"rotors = [
        { x_m = 0.1, y_m = 0.0, spin = "ccw" }, { x_m = -0.1, y_m = 0.0, spin = "ccw" },
        { x_m = 0.2, y_m = 0.0, spin = "cw" }, { x_m = -0.2, y_m = 0.0, spin = "cw" } ]"#;
    assert!(invalid(on_a_line).contains("rotors"));
}

#[test]
fn unknown_keys_and_wrong_rotor_counts_are_parse_errors() {
    let err = load_str::<RawDynamicsParams>("mass = 1.5", "dynamics.toml").unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
    let three = r#"rotors = [
        { x_m = 0.1, y_m = 0.1, spin = "ccw" }, { x_m = -0.1, y_m = -0.1, spin = "ccw" },
        { x_m = 0.1, y_m = -0.1, spin = "cw" } ]"#;
    let err = load_str::<RawDynamicsParams>(three, "dynamics.toml").unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
    let bad_spin = r#"rotors = [
        { x_m = 0.1, y_m = 0.1, spin = "left" }, { x_m = -0.1, y_m = -0.1, spin = "ccw" },
        { x_m = 0.1, y_m = -0.1, spin = "cw" }, { x_m = -0.1, y_m = 0.1, spin = "cw" } ]"#;
    let err = load_str::<RawDynamicsParams>(bad_spin, "dynamics.toml").unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
}
