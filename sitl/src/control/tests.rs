//! Closed-loop tests: the full cascade flying the Iris dynamics at 1 kHz, PX4 default gains.
//! Each test prints the margin it measured (`cargo test -p sitl -- --nocapture`).

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use settings::{ConfigError, Validate, load_str};

use super::*;
use crate::dynamics::{Quadrotor, StepReport};

/// One vehicle: model, controller and state, stepped together.
struct Sim {
    quad: Quadrotor,
    ctrl: Controller,
    state: State,
    t: f64,
}

impl Sim {
    fn with_params(params: &ControlParams, state: impl FnOnce(&Quadrotor) -> State) -> Self {
        let quad = Quadrotor::new(DynamicsParams::default());
        let ctrl = Controller::new(params, quad.params()).expect("Iris mixes");
        let state = state(&quad);
        Self {
            quad,
            ctrl,
            state,
            t: 0.0,
        }
    }

    fn hovering_at(position: Vector3<f64>) -> Self {
        Self::with_params(&ControlParams::default(), |q| q.hover_state(position, 0.0))
    }

    /// Runs `seconds` with `sp`, calling `each(t, state, report)` after every step and
    /// checking that nothing turns non-finite.
    fn run(&mut self, seconds: f64, sp: &Setpoint, mut each: impl FnMut(f64, &State, &StepReport)) {
        let dt = self.quad.params().dt_s;
        for _ in 0..(seconds / dt).round() as usize {
            let cmd = self.ctrl.update(&self.state, sp);
            assert!(
                cmd.0
                    .iter()
                    .all(|u| u.is_finite() && (0.0..=1.0).contains(u)),
                "bad command {cmd:?} at t = {}",
                self.t
            );
            let report = self.quad.step(&mut self.state, &cmd);
            self.t += dt;
            assert!(self.state.is_finite(), "non-finite state at t = {}", self.t);
            each(self.t, &self.state, &report);
        }
    }
}

#[test]
fn velocity_step_2_m_s_north_reaches_90_percent_in_under_2_s_with_under_20_percent_overshoot() {
    let mut sim = Sim::hovering_at(Vector3::new(0.0, 0.0, -10.0));
    let sp = Setpoint::velocity_xy_at_z(Vector2::new(2.0, 0.0), -10.0);
    let (mut t90, mut peak, mut worst_east, mut worst_alt) = (None, 0.0_f64, 0.0_f64, 0.0_f64);
    sim.run(15.0, &sp, |t, s, _| {
        let vn = s.velocity_ned_m_s.x;
        if t90.is_none() && vn >= 1.8 {
            t90 = Some(t);
        }
        peak = peak.max(vn);
        worst_east = worst_east.max(s.velocity_ned_m_s.y.abs());
        worst_alt = worst_alt.max((s.position_ned_m.z + 10.0).abs());
    });
    let overshoot = (peak - 2.0) / 2.0;
    let final_v = sim.state.velocity_ned_m_s.x;
    eprintln!(
        "velocity step: t90 = {t90:?} s, peak {peak:.3} m/s, overshoot {:.1} %, final {final_v:.4} m/s, \
         |v_east| <= {worst_east:.2e}, altitude error <= {worst_alt:.3} m",
        overshoot * 100.0
    );
    let t90 = t90.expect("reached 90 %");
    assert!(t90 < 2.0, "t90 {t90}");
    assert!(overshoot < 0.2, "overshoot {overshoot}");
    assert!((final_v - 2.0).abs() < 0.02, "final {final_v}");
    assert!(worst_east < 0.05);
}

#[test]
fn position_hold_at_10_m_stays_within_0_1_m_for_10_s() {
    // Not from an exact equilibrium: take off from the ground to 10 m (integrators and filters
    // carry the climb's history), then hold for 10 s.
    let target = Vector3::new(4.0, -3.0, -10.0);
    let mut sim = Sim::with_params(&ControlParams::default(), |_| {
        State::on_ground(4.0, -3.0, 0.2)
    });
    let sp = Setpoint::position(target).with_yaw(0.2);
    sim.run(12.0, &sp, |_, _, _| {});
    let at_start = (sim.state.position_ned_m - target).norm();
    let mut worst = 0.0_f64;
    sim.run(10.0, &sp, |_, s, _| {
        worst = worst.max((s.position_ned_m - target).norm());
    });
    eprintln!(
        "position hold at 10 m after take-off: error {at_start:.2e} m at the start, worst over 10 s {worst:.2e} m"
    );
    assert!(worst < 0.1, "worst {worst}");
}

#[test]
fn position_hold_recovers_from_a_push_and_then_holds_within_0_1_m() {
    let target = Vector3::new(0.0, 0.0, -10.0);
    let mut sim = Sim::hovering_at(target + Vector3::new(1.0, -1.0, 0.5));
    sim.state.velocity_ned_m_s = Vector3::new(2.0, 1.0, -1.0);
    sim.state.attitude = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.5);
    sim.state.rates_frd_rad_s = Vector3::new(2.0, -1.0, 0.5);
    let sp = Setpoint::position(target).with_yaw(0.0);
    let mut inside_since = None;
    let mut worst_after = 0.0_f64;
    sim.run(20.0, &sp, |t, s, _| {
        let err = (s.position_ned_m - target).norm();
        if err < 0.1 {
            inside_since.get_or_insert(t);
        } else {
            inside_since = None;
        }
        if t > 10.0 {
            worst_after = worst_after.max(err);
        }
    });
    eprintln!(
        "push recovery: inside 0.1 m for good from t = {inside_since:?} s; worst after 10 s {worst_after:.3} m"
    );
    assert!(inside_since.is_some_and(|t| t < 10.0));
    assert!(worst_after < 0.1);
    assert!(sim.state.yaw_rad().abs() < 0.01);
}

#[test]
fn climb_from_the_ground_to_5_m_settles_within_0_2_m() {
    let mut sim = Sim::with_params(&ControlParams::default(), |_| {
        State::on_ground(0.0, 0.0, 0.0)
    });
    let target = Vector3::new(0.0, 0.0, -5.0);
    let mut settled_at = None;
    let mut max_alt = 0.0_f64;
    let mut worst_drift = 0.0_f64;
    sim.run(15.0, &Setpoint::position(target), |t, s, _| {
        let err = (s.position_ned_m.z - target.z).abs();
        if err <= 0.2 {
            settled_at.get_or_insert(t);
        } else {
            settled_at = None;
        }
        max_alt = max_alt.max(s.altitude_m());
        worst_drift = worst_drift.max(s.position_ned_m.xy().norm());
    });
    let final_err = (sim.state.position_ned_m - target).norm();
    eprintln!(
        "climb to 5 m: within 0.2 m for good from t = {settled_at:?} s, peak altitude {max_alt:.3} m \
         (overshoot {:.3} m), final error {final_err:.2e} m, horizontal drift <= {worst_drift:.2e} m",
        max_alt - 5.0
    );
    let settled_at = settled_at.expect("settled");
    assert!(settled_at < 10.0, "settled at {settled_at}");
    assert!(max_alt < 5.2, "overshoot to {max_alt}");
    assert!(final_err < 0.01);
    assert!(!sim.state.landed);
}

#[test]
fn a_yaw_rate_setpoint_is_tracked_while_holding_position() {
    let target = Vector3::new(0.0, 0.0, -10.0);
    let mut sim = Sim::hovering_at(target);
    let sp = Setpoint::position(target).with_yaw_rate(0.5);
    let mut rates = Vec::new();
    let mut worst_pos = 0.0_f64;
    sim.run(6.0, &sp, |t, s, _| {
        if t > 3.0 {
            // World yaw rate: body rates projected on the world down axis.
            rates.push((s.attitude * s.rates_frd_rad_s).z);
        }
        worst_pos = worst_pos.max((s.position_ned_m - target).norm());
    });
    let mean = rates.iter().sum::<f64>() / rates.len() as f64;
    let worst = rates.iter().map(|r| (r - 0.5).abs()).fold(0.0, f64::max);
    eprintln!(
        "yaw rate 0.5 rad/s: mean {mean:.5} rad/s, worst error after 3 s {worst:.2e} rad/s, position error <= {worst_pos:.3e} m"
    );
    assert!((mean - 0.5).abs() < 0.005, "mean {mean}");
    assert!(worst < 0.01);
    assert!(worst_pos < 0.1);
}

#[test]
fn a_yaw_setpoint_is_reached_without_overshooting_much() {
    let target = Vector3::new(0.0, 0.0, -10.0);
    let mut sim = Sim::hovering_at(target);
    let mut peak = 0.0_f64;
    sim.run(6.0, &Setpoint::position(target).with_yaw(1.5), |_, s, _| {
        peak = peak.max(s.yaw_rad());
    });
    let err = (sim.state.yaw_rad() - 1.5).abs();
    eprintln!("yaw 1.5 rad: final error {err:.2e} rad, peak {peak:.4} rad");
    assert!(err < 0.01);
    assert!(peak < 1.5 + 0.15);
}

#[test]
fn a_steady_descent_touches_down_and_stays_landed() {
    let mut sim = Sim::hovering_at(Vector3::new(0.0, 0.0, -3.0));
    let sp = Setpoint::velocity(Vector3::new(0.0, 0.0, 0.5));
    let (mut touchdowns, mut impacts) = (Vec::new(), Vec::new());
    sim.run(10.0, &sp, |t, s, r| {
        if r.touched_down {
            touchdowns.push(t);
        }
        if r.impact_speed_m_s > 0.0 {
            impacts.push((t, r.impact_speed_m_s));
        }
        assert!(s.position_ned_m.z <= 0.0);
    });
    eprintln!("descent at 0.5 m/s: impacts {impacts:?}, landed at {touchdowns:?}");
    assert_eq!(touchdowns.len(), 1, "{touchdowns:?}");
    assert_eq!(impacts.len(), 1, "{impacts:?}");
    assert!((impacts[0].1 - 0.5).abs() < 0.05);
    assert!(touchdowns[0] - impacts[0].0 < 0.5);
    assert!(sim.state.landed);
}

#[test]
fn slower_loops_through_the_divisors_still_climb_and_hold() {
    let params = ControlParams {
        rate_loop_divisor: 2,
        position_loop_divisor: 5,
        ..ControlParams::default()
    };
    let mut sim = Sim::with_params(&params, |_| State::on_ground(0.0, 0.0, 0.0));
    let target = Vector3::new(1.0, 1.0, -5.0);
    sim.run(15.0, &Setpoint::position(target), |_, _, _| {});
    let err = (sim.state.position_ned_m - target).norm();
    eprintln!("rate loop 500 Hz, position loop 100 Hz: final error {err:.2e} m");
    assert!(err < 0.05);
}

#[test]
fn hostile_setpoints_and_states_never_produce_nan() {
    // (name, setpoint, start, where it must end up within 0.5 m after 8 s if anywhere)
    let cases: Vec<(&str, Setpoint, State, Option<Vector3<f64>>)> = {
        let quad = Quadrotor::new(DynamicsParams::default());
        let hover = quad.hover_state(Vector3::new(0.0, 0.0, -50.0), 0.0);
        let mut inverted = hover;
        inverted.attitude = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        let mut spinning = hover;
        spinning.rates_frd_rad_s = Vector3::new(20.0, -15.0, 10.0);
        let mut falling = hover;
        falling.velocity_ned_m_s = Vector3::new(5.0, -5.0, 20.0);
        falling.rotor_speeds_rad_s = nalgebra::Vector4::zeros();
        let low = quad.hover_state(Vector3::new(0.0, 0.0, -5.0), 0.0);
        let here = Some(hover.position_ned_m);
        vec![
            (
                "far away",
                Setpoint::position(Vector3::new(1e6, -1e6, -1e6)),
                hover,
                None,
            ),
            (
                "fast",
                Setpoint::velocity(Vector3::new(100.0, 100.0, -100.0)),
                hover,
                None,
            ),
            (
                "NaN and inf",
                Setpoint {
                    position_xy_ned_m: Some(Vector2::new(f64::NAN, 0.0)),
                    position_z_ned_m: Some(f64::INFINITY),
                    velocity_xy_ned_m_s: Some(Vector2::new(f64::NEG_INFINITY, 1.0)),
                    velocity_z_ned_m_s: Some(f64::NAN),
                    acceleration_xy_ned_m_s2: Some(Vector2::new(f64::NAN, 1e300)),
                    yaw_rad: Some(f64::NAN),
                    yaw_rate_rad_s: Some(f64::INFINITY),
                },
                hover,
                here,
            ),
            (
                "the largest acceleration a message carries",
                Setpoint {
                    acceleration_xy_ned_m_s2: Some(Vector2::new(
                        f64::from(f32::MAX),
                        -f64::from(f32::MAX),
                    )),
                    ..Setpoint::position(hover.position_ned_m)
                },
                hover,
                None,
            ),
            ("empty", Setpoint::default(), hover, here),
            (
                "wild yaw",
                Setpoint::position(hover.position_ned_m)
                    .with_yaw(1e9)
                    .with_yaw_rate(100.0),
                hover,
                here,
            ),
            (
                "yaw rate only, huge",
                Setpoint::position(hover.position_ned_m).with_yaw_rate(-1e6),
                hover,
                here,
            ),
            (
                "inverted",
                Setpoint::position(hover.position_ned_m),
                inverted,
                here,
            ),
            (
                "spinning",
                Setpoint::position(hover.position_ned_m),
                spinning,
                here,
            ),
            (
                "falling",
                Setpoint::position(hover.position_ned_m),
                falling,
                None,
            ),
            (
                "dive into the ground",
                Setpoint::velocity(Vector3::new(3.0, 0.0, 4.0)),
                low,
                None,
            ),
        ]
    };
    for (name, sp, start, expected) in cases {
        let mut sim = Sim::with_params(&ControlParams::default(), |_| start);
        sim.run(8.0, &sp, |_, _, _| {});
        let status = sim.ctrl.status();
        assert!(
            status
                .torque_sp
                .iter()
                .chain(status.rates_sp_frd_rad_s.iter())
                .all(|x| x.is_finite()),
            "{name}: {status:?}"
        );
        eprintln!(
            "{name}: finite after 8 s, ends at {:.2?}",
            sim.state.position_ned_m
        );
        if let Some(expected) = expected {
            let err = (sim.state.position_ned_m - expected).norm();
            assert!(err < 0.5, "{name}: ends {err} m away");
        }
    }
}

#[test]
fn inverted_start_recovers_to_level_hover() {
    let target = Vector3::new(0.0, 0.0, -50.0);
    let mut sim = Sim::hovering_at(target);
    sim.state.attitude = UnitQuaternion::from_euler_angles(3.0, 0.1, 0.0);
    sim.run(10.0, &Setpoint::position(target), |_, _, _| {});
    let err = (sim.state.position_ned_m - target).norm();
    let tilt = (sim.state.attitude * Vector3::z()).z.acos();
    eprintln!("inverted start: after 10 s error {err:.3} m, tilt {tilt:.2e} rad");
    assert!(err < 0.1 && tilt < 0.01);
}

#[test]
fn the_closed_loop_is_bit_identical_run_to_run() {
    let run = || {
        let mut sim = Sim::with_params(&ControlParams::default(), |_| {
            State::on_ground(0.0, 0.0, 0.3)
        });
        let mut trace = Vec::new();
        sim.run(
            3.0,
            &Setpoint::position(Vector3::new(2.0, -1.0, -4.0)).with_yaw(1.0),
            |_, s, _| {
                trace.push(s.to_array().map(f64::to_bits));
            },
        );
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn controller_hover_thrust_comes_from_the_dynamics() {
    let dynamics = DynamicsParams {
        mass_kg: 2.0,
        ..DynamicsParams::default()
    };
    let ctrl = Controller::new(&ControlParams::default(), &dynamics).expect("mixes");
    assert!((ctrl.hover_thrust() - dynamics.hover_command()).abs() < 1e-15);
    let fixed = ControlParams {
        mpc_thr_hover: Some(0.5),
        ..ControlParams::default()
    };
    let ctrl = Controller::new(&fixed, &dynamics).expect("mixes");
    assert_eq!(ctrl.hover_thrust(), 0.5);
}

#[test]
fn control_config_uses_px4_names_and_defaults() {
    let params = RawControlParams::default()
        .validate()
        .expect("defaults are valid");
    assert_eq!(params, ControlParams::default());
    let params = load_str::<RawControlParams>(
        "MPC_XY_P = 1.2\nMC_ROLLRATE_MAX = 180.0\nMPC_THR_HOVER = 0.45\nrate_loop_divisor = 4",
        "control.toml",
    )
    .expect("valid");
    assert_eq!(params.mpc_xy_p, 1.2);
    assert!((params.mc_rollrate_max_rad_s - 180f64.to_radians()).abs() < 1e-15);
    assert_eq!(params.mpc_thr_hover, Some(0.45));
    assert_eq!(params.rate_loop_divisor, 4);

    let err = load_str::<RawControlParams>("mpc_xy_p = 1.0", "control.toml").unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
    for (text, key) in [
        ("MPC_TILTMAX_AIR = 95.0", "MPC_TILTMAX_AIR"),
        ("MC_ROLLRATE_P = nan", "MC_ROLLRATE_P"),
        ("MPC_THR_MIN = 0.3\nMPC_THR_MAX = 0.2", "MPC_THR_MAX"),
        ("MPC_THR_HOVER = 0.9", "MPC_THR_HOVER"),
        ("rate_loop_divisor = 0", "rate_loop_divisor"),
    ] {
        let err = load_str::<RawControlParams>(text, "control.toml").unwrap_err();
        assert!(
            matches!(err, ConfigError::Invalid { .. }) && err.to_string().contains(key),
            "{text}: {err}"
        );
    }
}

/// Max horizontal distance to a reference that ramps east from hover to 5 m/s at 3 m/s^2 and
/// cruises (the lab world's motion, `task::velocity`), the setpoint refreshed every 20 ms with
/// the reference's position and velocity, and its acceleration when `feed_forward`.
fn worst_distance_to_a_ramp(feed_forward: bool) -> f64 {
    let start = Vector3::new(0.0, 0.0, -10.0);
    let mut sim = Sim::hovering_at(start);
    let (mut p, mut v) = ([0.0_f64; 2], [0.0_f64; 2]);
    let target = [0.0, 5.0];
    let mut worst = 0.0_f64;
    for _ in 0..250 {
        let a = task::velocity::acceleration(v, target, 3.0, 0.0);
        let sp = Setpoint {
            position_xy_ned_m: Some(Vector2::new(p[0], p[1])),
            position_z_ned_m: Some(-10.0),
            velocity_xy_ned_m_s: Some(Vector2::new(v[0], v[1])),
            acceleration_xy_ned_m_s2: feed_forward.then(|| Vector2::new(a[0], a[1])),
            ..Setpoint::default()
        };
        sim.run(0.02, &sp, |_, _, _| {});
        let (v1, d) = task::velocity::exact_step(v, target, 3.0, 0.0, 0.02);
        (p, v) = ([p[0] + d[0], p[1] + d[1]], v1);
        let at = sim.state.position_ned_m.xy();
        worst = worst.max((at - Vector2::new(p[0], p[1])).norm());
    }
    worst
}

#[test]
fn an_acceleration_feed_forward_tracks_a_ramping_trajectory_closely() {
    let with = worst_distance_to_a_ramp(true);
    let without = worst_distance_to_a_ramp(false);
    eprintln!(
        "ramp to 5 m/s at 3 m/s^2: worst distance {with:.3} m with the feed-forward, {without:.3} m without"
    );
    assert!(with < 0.5 * without, "{with} against {without}");
    assert!(with < 1.0, "{with}");
}
