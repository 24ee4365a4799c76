//! [`Quadrotor`]: the equations of motion and their RK4 integration, plus ground contact.
//!
//! # Equations (NED world, FRD body, SI units)
//!
//! With rotor speeds `w_i`, thrusts `T_i = k w_i^2`, attitude `q` (body -> NED, rotation `R`),
//! body rates `W`, inertia `J = diag(Jx, Jy, Jz)` and mass `m`:
//!
//! ```text
//! p' = v
//! v' = g e_z + R (F_b / m),        F_b = (0, 0, -sum T_i) - diag(c) (R^T v)
//! q' = q (x) (0, W) / 2
//! W' = J^-1 (tau - W x J W),       tau = sum_i (-y_i T_i, x_i T_i, s_i c_m T_i)
//! w_i' = (w_cmd_i - w_i) / tau_m,  tau_m = tau_up if w_cmd_i >= w_i else tau_down
//! w_cmd_i = w_max sqrt(clamp(u_i, 0, 1))          (thrust-linear command mapping)
//! ```
//!
//! Left out, as in the Gazebo Iris model's rigid body: rotor gyroscopic torque, the reaction
//! torque of rotor acceleration, blade flapping, ground effect, wind.
//!
//! # Integration
//!
//! Classic fourth-order Runge-Kutta over all 17 states with the command held for the step
//! (`DynamicsParams::dt_s`, default 1 ms); the quaternion is renormalised after every step (and
//! inside each stage before it rotates a vector). Everything is fixed-size nalgebra on the stack:
//! no heap use, no branches on anything but the state, so the same inputs give bit-identical
//! states on the same build.
//!
//! # Ground contact
//!
//! The ground is the plane `z = 0` (NED, so `z >= 0` is at or below ground). After each step, a
//! vehicle at or below it is put back on it and loses its downward speed (a plastic impact).
//! It is *landed* while in contact with the upward component of its rotor thrust below its
//! weight (the simple touchdown rule). A landed vehicle is held by friction: its velocity and
//! rates are zeroed and it keeps its position and heading from before the step, level
//! (a vehicle that touches down tilted is set level at its heading). Lift-off happens by itself
//! once thrust exceeds weight.

use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector4};

use super::params::DynamicsParams;
use super::state::{MotorCommands, State, yaw_of};

/// What happened at the ground during one [`Quadrotor::step`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepReport {
    /// The vehicle went from airborne to landed in this step. With thrust near the weight this
    /// can come a few steps after the first contact.
    pub touched_down: bool,
    /// Downward speed with which the vehicle hit the ground, m/s, in the step where contact
    /// began (it was above the ground before the step); `0` otherwise.
    pub impact_speed_m_s: f64,
}

/// The quadrotor model: [`DynamicsParams`] plus the constants derived from them once. It holds
/// no state, so one model steps any number of [`State`]s.
#[derive(Debug, Clone)]
pub struct Quadrotor {
    params: DynamicsParams,
    /// `1/J` per body axis.
    inv_inertia: Vector3<f64>,
    /// Roll, pitch and yaw torque per unit `w_i^2`, per rotor (rows x, y, z of the torque).
    torque_roll: Vector4<f64>,
    torque_pitch: Vector4<f64>,
    torque_yaw: Vector4<f64>,
    inv_tau_up: f64,
    inv_tau_down: f64,
    inv_mass: f64,
}

/// The integrated part of the state; the quaternion is not unit inside RK4 stages.
#[derive(Debug, Clone, Copy)]
struct Point {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Quaternion<f64>,
    w: Vector3<f64>,
    r: Vector4<f64>,
}

impl Point {
    /// `self + h * d`.
    #[inline(always)]
    fn add_scaled(&self, d: &Point, h: f64) -> Point {
        Point {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            q: self.q + d.q * h,
            w: self.w + d.w * h,
            r: self.r + d.r * h,
        }
    }
}

impl Quadrotor {
    /// A model with these parameters (trusted as given; validate config first).
    pub fn new(params: DynamicsParams) -> Self {
        let k = params.thrust_coefficient;
        let mut torque_roll = Vector4::zeros();
        let mut torque_pitch = Vector4::zeros();
        let mut torque_yaw = Vector4::zeros();
        for (i, rotor) in params.rotors.iter().enumerate() {
            torque_roll[i] = -rotor.position_frd_m.y * k;
            torque_pitch[i] = rotor.position_frd_m.x * k;
            torque_yaw[i] = rotor.spin.yaw_sign() * params.moment_constant_m * k;
        }
        Self {
            inv_inertia: params.inertia_diag_kg_m2.map(|j| 1.0 / j),
            torque_roll,
            torque_pitch,
            torque_yaw,
            inv_tau_up: 1.0 / params.motor_time_constant_up_s,
            inv_tau_down: 1.0 / params.motor_time_constant_down_s,
            inv_mass: 1.0 / params.mass_kg,
            params,
        }
    }

    /// The parameters this model was built from.
    pub fn params(&self) -> &DynamicsParams {
        &self.params
    }

    /// A vehicle hovering at `position_ned_m` with heading `yaw_rad`: level, still, rotors at
    /// the hover speed, so [`DynamicsParams::hover_command`] on all motors keeps it there.
    pub fn hover_state(&self, position_ned_m: Vector3<f64>, yaw_rad: f64) -> State {
        State::in_air(
            position_ned_m,
            yaw_rad,
            self.params.hover_rotor_speed_rad_s(),
        )
    }

    /// Total rotor thrust of `state`, N (along body -z).
    pub fn thrust_n(&self, state: &State) -> f64 {
        self.params.thrust_coefficient * state.rotor_speeds_rad_s.norm_squared()
    }

    /// Advances `state` by one step of `dt_s` with `cmd` held, then applies ground contact.
    pub fn step(&self, state: &mut State, cmd: &MotorCommands) -> StepReport {
        let h = self.params.dt_s;
        let w_max = self.params.max_rotor_speed_rad_s;
        let w_cmd = Vector4::from_fn(|i, _| {
            let u = cmd.0[i];
            // `clamp` would keep NaN; a non-finite command is a stopped motor.
            let u = if u.is_finite() {
                u.clamp(0.0, 1.0)
            } else {
                0.0
            };
            w_max * u.sqrt()
        });

        let x0 = Point {
            p: state.position_ned_m,
            v: state.velocity_ned_m_s,
            q: *state.attitude.quaternion(),
            w: state.rates_frd_rad_s,
            r: state.rotor_speeds_rad_s,
        };
        let k1 = self.derivative(&x0, &w_cmd);
        let k2 = self.derivative(&x0.add_scaled(&k1, 0.5 * h), &w_cmd);
        let k3 = self.derivative(&x0.add_scaled(&k2, 0.5 * h), &w_cmd);
        let k4 = self.derivative(&x0.add_scaled(&k3, h), &w_cmd);
        let sixth = h / 6.0;
        let x1 = Point {
            p: x0.p + (k1.p + (k2.p + k3.p) * 2.0 + k4.p) * sixth,
            v: x0.v + (k1.v + (k2.v + k3.v) * 2.0 + k4.v) * sixth,
            q: x0.q + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * sixth,
            w: x0.w + (k1.w + (k2.w + k3.w) * 2.0 + k4.w) * sixth,
            r: (x0.r + (k1.r + (k2.r + k3.r) * 2.0 + k4.r) * sixth).map(|r| r.max(0.0)),
        };

        let was_landed = state.landed;
        let before = *state;
        state.position_ned_m = x1.p;
        state.velocity_ned_m_s = x1.v;
        // A zero quaternion cannot come out of a finite step; keep the old attitude if it does.
        state.attitude = UnitQuaternion::try_new(x1.q, 0.0).unwrap_or(before.attitude);
        state.rates_frd_rad_s = x1.w;
        state.rotor_speeds_rad_s = x1.r;
        self.ground_contact(state, &before, was_landed)
    }

    /// Applies the ground model (see the module doc) after a free step from `before`.
    fn ground_contact(&self, state: &mut State, before: &State, was_landed: bool) -> StepReport {
        if state.position_ned_m.z < 0.0 {
            state.landed = false;
            return StepReport::default();
        }
        let impact_speed_m_s = if before.position_ned_m.z < 0.0 {
            state.velocity_ned_m_s.z.max(0.0)
        } else {
            0.0
        };
        state.position_ned_m.z = 0.0;
        // Upward thrust: total thrust times the vertical component of body -z in NED.
        let body_z_down = (state.attitude * Vector3::z()).z;
        let thrust_up = self.thrust_n(state) * body_z_down;
        let landed = thrust_up < self.params.weight_n();
        if landed {
            if was_landed {
                state.position_ned_m = before.position_ned_m;
                state.attitude = before.attitude;
            } else {
                let yaw = yaw_of(&state.attitude);
                state.attitude = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            }
            state.velocity_ned_m_s = Vector3::zeros();
            state.rates_frd_rad_s = Vector3::zeros();
        } else if state.velocity_ned_m_s.z > 0.0 {
            state.velocity_ned_m_s.z = 0.0;
        }
        state.landed = landed;
        StepReport {
            touched_down: landed && !was_landed,
            impact_speed_m_s,
        }
    }

    /// The right-hand side of the equations of motion at `x` with rotor speed commands `w_cmd`.
    #[inline(always)]
    fn derivative(&self, x: &Point, w_cmd: &Vector4<f64>) -> Point {
        let prm = &self.params;
        let r2 = x.r.component_mul(&x.r);
        let thrust = prm.thrust_coefficient * (r2[0] + r2[1] + r2[2] + r2[3]);
        let torque = Vector3::new(
            self.torque_roll.dot(&r2),
            self.torque_pitch.dot(&r2),
            self.torque_yaw.dot(&r2),
        );

        // Rotate with the stage quaternion made unit (RK4 stages drift off the unit sphere).
        let q_unit = UnitQuaternion::new_normalize(x.q);
        let v_body = q_unit.inverse_transform_vector(&x.v);
        let force_body =
            Vector3::new(0.0, 0.0, -thrust) - prm.linear_drag_n_s_per_m.component_mul(&v_body);
        let mut accel = q_unit.transform_vector(&force_body) * self.inv_mass;
        accel.z += prm.gravity_m_s2;

        let j = &prm.inertia_diag_kg_m2;
        let jw = j.component_mul(&x.w);
        let w_dot = (torque - x.w.cross(&jw)).component_mul(&self.inv_inertia);

        let q_dot = x.q * Quaternion::from_imag(x.w) * 0.5;

        let r_dot = Vector4::from_fn(|i, _| {
            let err = w_cmd[i] - x.r[i];
            err * if err >= 0.0 {
                self.inv_tau_up
            } else {
                self.inv_tau_down
            }
        });

        Point {
            p: x.v,
            v: accel,
            q: q_dot,
            w: w_dot,
            r: r_dot,
        }
    }
}
