//! [`PositionControl`]: PX4's `PositionControl` (mc_pos_control): position P -> velocity PID ->
//! acceleration -> normalised thrust vector, then `thrustToAttitude` -> [`AttitudeSetpoint`].
//!
//! # Maths (NED, per tick of length `dt`)
//!
//! ```text
//! v_sp   = Kp_pos (p_sp - p) + v_ff                 xy limited to MPC_XY_VEL_MAX (position part first),
//!                                                   z to [-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN]
//! e_v    = v_sp - v
//! a_sp   = a_ff + Kp_vel e_v + I - Kd_vel a         a = d/dt v, low-passed at MPC_VELD_LP;
//!                                                   a_ff the setpoint's xy feed-forward (or 0)
//! body_z = normalize(-a_sp.x, -a_sp.y, g)           tilt limited to MPC_TILTMAX_AIR; the vertical
//!                                                   acceleration does not change the tilt
//! T      = (a_sp.z h / g - h) / body_z.z            h = hover thrust; T <= -thr_min (up is -z)
//! thr_sp = T body_z                                 normalised thrust vector, NED
//! ```
//!
//! Saturation as PX4: vertical thrust first, keeping `MPC_THR_XY_MARG` for the horizontal;
//! the vertical integrator stops when the thrust is at a limit in the pushing direction; the
//! horizontal integrator uses tracking anti-windup (Rundqwist 1990) with gain `2 / Kp_vel` on
//! the acceleration the saturated thrust cannot produce; `|I_z| <= g`. Gains are PX4's `MPC_*`.
//!
//! The attitude setpoint has body z along `-thr_sp` and the body x axis towards the yaw
//! setpoint (`bodyzToAttitude`); the collective thrust is `|thr_sp|`.
//!
//! Heading: the setpoint's yaw if set; with only a yaw rate, a heading integrated from that rate
//! (so the yaw P loop holds the rate and, at rate zero, the heading; PX4's `PositionControl`
//! would use the current yaw and leave the rate to the feed-forward alone); with neither, the
//! current yaw, i.e. yaw uncontrolled and its rate damped to zero.
//!
//! While the vehicle is landed the integrators are held at zero and the minimum thrust is zero,
//! as in PX4 before take-off.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

use super::filter::LowPass1;
use super::params::ControlParams;
use super::setpoint::Setpoint;
use crate::dynamics::State;

/// Gravity the controller assumes, m/s^2 (PX4's `CONSTANTS_ONE_G`). The hover thrust, derived
/// from the dynamics, carries the real weight; this only scales accelerations into thrust.
pub const ONE_G: f64 = 9.80665;

/// PX4 keeps at least this much collective thrust so the thrust vector has a direction.
const MIN_THRUST_VECTOR: f64 = 1e-3;

/// Output of the position loop, input of the attitude loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    /// Desired attitude, body FRD -> NED.
    pub attitude: UnitQuaternion<f64>,
    /// Desired collective thrust, normalised `0 ..= 1` (1 = all motors full).
    pub thrust: f64,
    /// Yaw-rate feed-forward about NED down, rad/s.
    pub yaw_rate_rad_s: f64,
}

impl AttitudeSetpoint {
    /// Level at `yaw_rad`, no thrust: the setpoint before the first position tick.
    pub fn idle(yaw_rad: f64) -> Self {
        Self {
            attitude: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
            thrust: 0.0,
            yaw_rate_rad_s: 0.0,
        }
    }
}

/// What the position loop computed on its last tick (for telemetry and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PositionStatus {
    /// Velocity setpoint after the position P and the limits, NED m/s.
    pub velocity_sp_ned_m_s: Vector3<f64>,
    /// Acceleration setpoint of the velocity PID, NED m/s^2.
    pub acceleration_sp_ned_m_s2: Vector3<f64>,
    /// Normalised thrust vector after saturation, NED (up is `-z`).
    pub thrust_sp_ned: Vector3<f64>,
    /// Yaw setpoint used, rad.
    pub yaw_sp_rad: f64,
}

/// The position and velocity loops with their integrator and derivative filter.
#[derive(Debug, Clone)]
pub struct PositionControl {
    pos_p: Vector3<f64>,
    vel_p: Vector3<f64>,
    vel_i: Vector3<f64>,
    vel_d: Vector3<f64>,
    lim_vel_xy: f64,
    lim_vel_up: f64,
    lim_vel_dn: f64,
    lim_thr_min: f64,
    lim_thr_max: f64,
    lim_thr_xy_margin: f64,
    cos_tilt_max: f64,
    sin_tilt_max: f64,
    hover_thrust: f64,
    dt_s: f64,
    vel_int: Vector3<f64>,
    vel_dot_filter: LowPass1,
    prev_vel: Option<Vector3<f64>>,
    /// Heading integrated from a yaw-rate-only setpoint.
    yaw_sp_integrated: Option<f64>,
}

/// How far an integrated heading may lead the vehicle's yaw, rad; keeps an unreachable yaw rate
/// from winding the heading up.
const MAX_YAW_LEAD_RAD: f64 = 0.5;

impl PositionControl {
    /// A position loop ticking every `dt_s` seconds with hover thrust `hover_thrust`
    /// (normalised, `> 0`).
    pub fn new(params: &ControlParams, hover_thrust: f64, dt_s: f64) -> Self {
        let xyz = |xy: f64, z: f64| Vector3::new(xy, xy, z);
        Self {
            pos_p: xyz(params.mpc_xy_p, params.mpc_z_p),
            vel_p: xyz(params.mpc_xy_vel_p_acc, params.mpc_z_vel_p_acc),
            vel_i: xyz(params.mpc_xy_vel_i_acc, params.mpc_z_vel_i_acc),
            vel_d: xyz(params.mpc_xy_vel_d_acc, params.mpc_z_vel_d_acc),
            lim_vel_xy: params.mpc_xy_vel_max,
            lim_vel_up: params.mpc_z_vel_max_up,
            lim_vel_dn: params.mpc_z_vel_max_dn,
            lim_thr_min: params.mpc_thr_min.max(MIN_THRUST_VECTOR),
            lim_thr_max: params.mpc_thr_max,
            lim_thr_xy_margin: params.mpc_thr_xy_marg,
            cos_tilt_max: params.mpc_tiltmax_air_rad.cos(),
            sin_tilt_max: params.mpc_tiltmax_air_rad.sin(),
            hover_thrust,
            dt_s,
            vel_int: Vector3::zeros(),
            vel_dot_filter: LowPass1::new(params.mpc_veld_lp, dt_s),
            prev_vel: None,
            yaw_sp_integrated: None,
        }
    }

    /// Clears the integrator and the derivative filter.
    pub fn reset(&mut self) {
        self.vel_int = Vector3::zeros();
        self.vel_dot_filter.reset();
        self.prev_vel = None;
        self.yaw_sp_integrated = None;
    }

    /// The velocity integrator, NED m/s^2.
    pub fn integrator(&self) -> Vector3<f64> {
        self.vel_int
    }

    /// One tick: `sp` must already be sanitised (no non-finite values inside `Some`).
    pub fn update(&mut self, state: &State, sp: &Setpoint) -> (AttitudeSetpoint, PositionStatus) {
        let pos = state.position_ned_m;
        let vel = state.velocity_ned_m_s;

        // Derivative of the velocity (the D input), low-passed.
        let raw_vel_dot = match self.prev_vel {
            Some(prev) => (vel - prev) / self.dt_s,
            None => Vector3::zeros(),
        };
        self.prev_vel = Some(vel);
        let vel_dot = self.vel_dot_filter.update(raw_vel_dot);

        let thr_min = if state.landed {
            MIN_THRUST_VECTOR
        } else {
            self.lim_thr_min
        };
        if state.landed {
            self.vel_int = Vector3::zeros();
        }

        // Position P: the velocity it asks for, and the feed-forward.
        let vel_sp_pos_xy = sp.position_xy_ned_m.map_or(Vector2::zeros(), |p| {
            (p - pos.xy()).component_mul(&self.pos_p.xy())
        });
        let vel_sp_pos_z = sp
            .position_z_ned_m
            .map_or(0.0, |z| (z - pos.z) * self.pos_p.z);
        let vel_ff_xy = sp.velocity_xy_ned_m_s.unwrap_or_else(Vector2::zeros);
        let vel_ff_z = sp.velocity_z_ned_m_s.unwrap_or(0.0);
        let vel_sp_xy = constrain_xy(vel_sp_pos_xy, vel_ff_xy, self.lim_vel_xy);
        let vel_sp_z = (vel_sp_pos_z + vel_ff_z)
            .max(-self.lim_vel_up)
            .min(self.lim_vel_dn);
        let vel_sp = Vector3::new(vel_sp_xy.x, vel_sp_xy.y, vel_sp_z);

        // Velocity PID -> acceleration -> thrust vector.
        let mut vel_err = vel_sp - vel;
        let acc_ff = sp
            .acceleration_xy_ned_m_s2
            .map_or(Vector3::zeros(), |a| Vector3::new(a.x, a.y, 0.0));
        let acc_sp = acc_ff + vel_err.component_mul(&self.vel_p) + self.vel_int
            - vel_dot.component_mul(&self.vel_d);
        let mut thr_sp = self.acceleration_to_thrust(&acc_sp, thr_min);

        // Vertical anti-windup: stop integrating into a thrust limit.
        if (thr_sp.z >= -thr_min && vel_err.z >= 0.0)
            || (thr_sp.z <= -self.lim_thr_max && vel_err.z <= 0.0)
        {
            vel_err.z = 0.0;
        }

        // Vertical priority with a horizontal margin.
        let thr_xy = thr_sp.xy();
        let thr_xy_norm = thr_xy.norm();
        let thr_max_sq = self.lim_thr_max * self.lim_thr_max;
        let allocated_xy = thr_xy_norm.min(self.lim_thr_xy_margin);
        let thr_z_max_sq = thr_max_sq - allocated_xy * allocated_xy;
        thr_sp.z = thr_sp.z.max(-thr_z_max_sq.max(0.0).sqrt());
        let thr_max_xy_sq = thr_max_sq - thr_sp.z * thr_sp.z;
        let thr_max_xy = if thr_max_xy_sq > 0.0 {
            thr_max_xy_sq.sqrt()
        } else {
            0.0
        };
        if thr_xy_norm > thr_max_xy {
            let scaled = thr_xy * (thr_max_xy / thr_xy_norm);
            thr_sp.x = scaled.x;
            thr_sp.y = scaled.y;
        }

        // Horizontal tracking anti-windup on the acceleration the saturated thrust cannot give.
        let acc_produced_xy = thr_sp.xy() * (ONE_G / self.hover_thrust);
        let arw_gain = 2.0 / self.vel_p.x;
        let acc_sp_xy = acc_sp.xy();
        let acc_limited_xy = if acc_sp_xy.norm_squared() > acc_produced_xy.norm_squared() {
            acc_produced_xy
        } else {
            acc_sp_xy
        };
        let arw = (acc_sp_xy - acc_limited_xy) * arw_gain;
        vel_err.x -= arw.x;
        vel_err.y -= arw.y;

        if !state.landed && vel_err.iter().all(|e| e.is_finite()) {
            self.vel_int += vel_err.component_mul(&self.vel_i) * self.dt_s;
            self.vel_int.z = self.vel_int.z.clamp(-ONE_G, ONE_G);
        }

        let yaw_sp = self.yaw_setpoint(state, sp);
        (
            AttitudeSetpoint {
                attitude: thrust_to_attitude(&thr_sp, yaw_sp),
                thrust: thr_sp.norm(),
                yaw_rate_rad_s: sp.yaw_rate_rad_s.unwrap_or(0.0),
            },
            PositionStatus {
                velocity_sp_ned_m_s: vel_sp,
                acceleration_sp_ned_m_s2: acc_sp,
                thrust_sp_ned: thr_sp,
                yaw_sp_rad: yaw_sp,
            },
        )
    }

    /// The heading to hold: the setpoint's yaw; else, with a yaw rate, a heading integrated from
    /// it (started at the current yaw, never more than [`MAX_YAW_LEAD_RAD`] ahead); else the
    /// current yaw (yaw not controlled).
    fn yaw_setpoint(&mut self, state: &State, sp: &Setpoint) -> f64 {
        let yaw = state.yaw_rad();
        let integrated = match (sp.yaw_rad, sp.yaw_rate_rad_s) {
            (Some(_), _) | (None, None) => None,
            (None, Some(rate)) => {
                let previous = self.yaw_sp_integrated.unwrap_or(yaw);
                let lead = wrap_pi(previous + rate * self.dt_s - yaw);
                Some(wrap_pi(
                    yaw + lead.clamp(-MAX_YAW_LEAD_RAD, MAX_YAW_LEAD_RAD),
                ))
            }
        };
        self.yaw_sp_integrated = integrated;
        sp.yaw_rad.or(integrated).unwrap_or(yaw)
    }

    /// PX4 `_accelerationControl`: acceleration setpoint -> normalised thrust vector (NED).
    fn acceleration_to_thrust(&self, acc_sp: &Vector3<f64>, thr_min: f64) -> Vector3<f64> {
        // The vertical acceleration does not tilt the vehicle (MPC_ACC_DECOUPLE).
        let body_z = Vector3::new(-acc_sp.x, -acc_sp.y, ONE_G).normalize();
        let body_z = self.limit_tilt(body_z);
        let collective = (acc_sp.z * (self.hover_thrust / ONE_G) - self.hover_thrust) / body_z.z;
        body_z * collective.min(-thr_min)
    }

    /// PX4 `limitTilt` against world down `(0, 0, 1)`, without trigonometry: the angle check is
    /// `cos(angle) >= cos(max)` and the limited vector is `cos(max) e_z + sin(max) u_horizontal`.
    fn limit_tilt(&self, body_z: Vector3<f64>) -> Vector3<f64> {
        let cos_angle = body_z.z;
        if cos_angle >= self.cos_tilt_max {
            return body_z;
        }
        let horizontal = Vector2::new(body_z.x, body_z.y);
        let n = horizontal.norm();
        let dir = if n > f64::EPSILON {
            horizontal / n
        } else {
            Vector2::new(1.0, 0.0)
        };
        Vector3::new(
            self.sin_tilt_max * dir.x,
            self.sin_tilt_max * dir.y,
            self.cos_tilt_max,
        )
    }
}

/// `a` wrapped into `[-pi, pi)`.
fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    (a + PI).rem_euclid(TAU) - PI
}

/// PX4 `ControlMath::constrainXY`: `v0 + v1` limited to `max`, keeping as much of `v0` (the
/// position part, which has priority) as fits and filling up along `v1`.
pub(crate) fn constrain_xy(v0: Vector2<f64>, v1: Vector2<f64>, max: f64) -> Vector2<f64> {
    let sum = v0 + v1;
    if max <= 0.0 {
        // MPC_XY_VEL_MAX = 0 is allowed: no horizontal motion.
        Vector2::zeros()
    } else if sum.norm() <= max {
        sum
    } else if v0.norm() >= max || (v1 - v0).norm() < 0.001 {
        // The priority part alone is too long, or both parts point the same way.
        v0.normalize() * max
    } else if v0.norm() < 0.001 {
        v1.normalize() * max
    } else {
        // |v0 + s u1| = max for s >= 0.
        let u1 = v1.normalize();
        let m = u1.dot(&v0);
        let c = v0.dot(&v0) - max * max;
        let s = -m + (m * m - c).sqrt();
        v0 + u1 * s
    }
}

/// PX4 `bodyzToAttitude(-thr_sp, yaw)`: the attitude with body z along `-thr_sp` and body x in
/// the vertical plane of the heading `yaw_rad`.
pub(crate) fn thrust_to_attitude(thr_sp: &Vector3<f64>, yaw_rad: f64) -> UnitQuaternion<f64> {
    let mut body_z = -thr_sp;
    if body_z.norm_squared() < f64::EPSILON {
        body_z = Vector3::z();
    }
    let body_z = body_z.normalize();
    let y_c = Vector3::new(-yaw_rad.sin(), yaw_rad.cos(), 0.0);
    let mut body_x = y_c.cross(&body_z);
    if body_z.z < 0.0 {
        // Keep the nose forward when the thrust points down.
        body_x = -body_x;
    }
    if body_z.z.abs() < 1e-6 {
        // Horizontal thrust: the heading is undefined; PX4 points body x down.
        body_x = Vector3::z();
    }
    let body_x = body_x.normalize();
    let body_y = body_z.cross(&body_x);
    let r = Matrix3::from_columns(&[body_x, body_y, body_z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn control() -> PositionControl {
        PositionControl::new(&ControlParams::default(), 0.5, 1e-3)
    }

    #[test]
    fn hovering_on_target_asks_for_hover_thrust_level() {
        let mut pc = control();
        let state = State::in_air(Vector3::new(1.0, 2.0, -10.0), 0.4, 0.0);
        let (att, status) = pc.update(&state, &Setpoint::position(state.position_ned_m));
        assert!((att.thrust - 0.5).abs() < 1e-12);
        assert!(att.attitude.angle_to(&state.attitude) < 1e-9);
        assert!(status.velocity_sp_ned_m_s.norm() < 1e-12);
    }

    #[test]
    fn a_large_horizontal_demand_is_tilt_limited() {
        let mut pc = control();
        let state = State::in_air(Vector3::new(0.0, 0.0, -10.0), 0.0, 0.0);
        let (att, status) = pc.update(&state, &Setpoint::velocity(Vector3::new(12.0, 0.0, 0.0)));
        let body_z = att.attitude * Vector3::z();
        let tilt = body_z.z.acos();
        assert!((tilt - 45f64.to_radians()).abs() < 1e-9, "tilt {tilt}");
        // Forward acceleration: the thrust (body -z) leans north.
        assert!(status.thrust_sp_ned.x > 0.0 && body_z.x < 0.0);
        assert!(att.thrust <= 1.0 + 1e-12);
    }

    #[test]
    fn velocity_limits_apply_with_the_position_part_first() {
        let mut pc = control();
        let state = State::in_air(Vector3::new(0.0, 0.0, -10.0), 0.0, 0.0);
        let far = Setpoint::position(Vector3::new(1000.0, 0.0, -1000.0));
        let (_, status) = pc.update(&state, &far);
        assert!((status.velocity_sp_ned_m_s.x - 12.0).abs() < 1e-9);
        assert!((status.velocity_sp_ned_m_s.z + 3.0).abs() < 1e-12);
        let v = constrain_xy(Vector2::new(3.0, 0.0), Vector2::new(0.0, 10.0), 5.0);
        assert!((v.norm() - 5.0).abs() < 1e-12 && (v.x - 3.0).abs() < 1e-12);
        assert_eq!(
            constrain_xy(Vector2::zeros(), Vector2::new(1.0, 0.0), 0.0),
            Vector2::zeros()
        );
    }

    #[test]
    fn landed_keeps_the_integrator_at_zero() {
        let mut pc = control();
        let state = State::on_ground(0.0, 0.0, 0.0);
        for _ in 0..1000 {
            let _ = pc.update(&state, &Setpoint::velocity(Vector3::new(1.0, 1.0, 0.5)));
        }
        assert_eq!(pc.integrator(), Vector3::zeros());
    }

    #[test]
    fn thrust_to_attitude_points_the_nose_at_the_yaw_setpoint() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 2.5] {
            let q = thrust_to_attitude(&Vector3::new(0.1, -0.2, -0.5), yaw);
            let nose = q * Vector3::x();
            let heading = nose.y.atan2(nose.x);
            assert!((heading - yaw).abs() < 1e-9, "yaw {yaw} heading {heading}");
            let up = -(q * Vector3::z());
            assert!((up - Vector3::new(0.1, -0.2, -0.5).normalize()).norm() < 1e-12);
        }
    }
}
