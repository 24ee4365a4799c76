//! [`State`], the full state of one quadrotor, and [`MotorCommands`], its input.
//!
//! Frames: positions and velocities are in the local NED frame (x north, y east, z down, origin
//! on the ground, so the ground is `z = 0` and flight is `z < 0`); the attitude quaternion
//! rotates body FRD (x forward, y right, z down) vectors into NED, `v_ned = q * v_frd`; body
//! rates are FRD (roll, pitch, yaw rate about body x, y, z).

use nalgebra::{UnitQuaternion, Vector3, Vector4};

/// The state of one quadrotor. Plain data: the model that moves it is
/// [`crate::dynamics::Quadrotor`], so one model can step many states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Centre of mass in local NED, m (z down; the ground is `z = 0`).
    pub position_ned_m: Vector3<f64>,
    /// Velocity in local NED, m/s.
    pub velocity_ned_m_s: Vector3<f64>,
    /// Attitude, body FRD -> NED (unit quaternion; renormalised every step).
    pub attitude: UnitQuaternion<f64>,
    /// Body angular rates about FRD x, y, z, rad/s.
    pub rates_frd_rad_s: Vector3<f64>,
    /// Rotor speeds, rad/s, in PX4 quad-X motor order (always `>= 0`).
    pub rotor_speeds_rad_s: Vector4<f64>,
    /// Resting on the ground: in contact (`z >= 0`) with the upward rotor thrust below the weight.
    /// While landed, ground friction holds the vehicle still, level and at its heading.
    pub landed: bool,
}

impl State {
    /// Number of `f64` values in [`State::to_array`].
    pub const ARRAY_LEN: usize = 17;

    /// A vehicle standing on the ground at (`north_m`, `east_m`), level, heading `yaw_rad`,
    /// motors stopped.
    pub fn on_ground(north_m: f64, east_m: f64, yaw_rad: f64) -> Self {
        Self {
            position_ned_m: Vector3::new(north_m, east_m, 0.0),
            velocity_ned_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
            rates_frd_rad_s: Vector3::zeros(),
            rotor_speeds_rad_s: Vector4::zeros(),
            landed: true,
        }
    }

    /// A vehicle at rest in the air at `position_ned_m`, level, heading `yaw_rad`, rotors at
    /// `rotor_speed_rad_s` (use [`crate::dynamics::DynamicsParams::hover_rotor_speed_rad_s`]
    /// for a hover, `0` for a drop).
    pub fn in_air(position_ned_m: Vector3<f64>, yaw_rad: f64, rotor_speed_rad_s: f64) -> Self {
        Self {
            position_ned_m,
            velocity_ned_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
            rates_frd_rad_s: Vector3::zeros(),
            rotor_speeds_rad_s: Vector4::repeat(rotor_speed_rad_s),
            landed: false,
        }
    }

    /// Heading, rad in `(-pi, pi]`: the angle from north to the body x axis projected on the
    /// horizontal plane, positive towards east (PX4's yaw, the z of ZYX Euler angles).
    pub fn yaw_rad(&self) -> f64 {
        yaw_of(&self.attitude)
    }

    /// Altitude above the ground, m (`-z`).
    pub fn altitude_m(&self) -> f64 {
        -self.position_ned_m.z
    }

    /// Every number of the state in a fixed order: position (3), velocity (3), quaternion
    /// `w, i, j, k` (4), rates (3), rotor speeds (4). For snapshots and bit-exact determinism
    /// checks (`to_bits` of each).
    pub fn to_array(&self) -> [f64; Self::ARRAY_LEN] {
        let p = &self.position_ned_m;
        let v = &self.velocity_ned_m_s;
        let q = self.attitude.quaternion();
        let w = &self.rates_frd_rad_s;
        let r = &self.rotor_speeds_rad_s;
        [
            p.x, p.y, p.z, v.x, v.y, v.z, q.w, q.i, q.j, q.k, w.x, w.y, w.z, r[0], r[1], r[2], r[3],
        ]
    }

    /// True when every number of the state is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|x| x.is_finite())
    }
}

/// ZYX yaw of a body FRD -> NED attitude, rad.
pub(crate) fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let q = q.quaternion();
    (2.0 * (q.w * q.k + q.i * q.j)).atan2(1.0 - 2.0 * (q.j * q.j + q.k * q.k))
}

/// Four normalised motor commands in PX4 quad-X motor order (front right, back left, front
/// left, back right), each `0 ..= 1`.
///
/// The mapping is *thrust-linear*: command `u` asks for the rotor speed
/// `w_cmd = w_max * sqrt(u)`, whose steady thrust is `u * T_max`. That is what PX4 assumes of its
/// outputs once the thrust curve is compensated (`THR_MDL_FAC = 1`), so the mixer's linear
/// model is exact at steady state and the hover command equals the normalised hover thrust.
/// Values outside `0 ..= 1` are clamped; a non-finite value counts as `0` (motor off).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorCommands(pub [f64; 4]);

impl MotorCommands {
    /// All motors off.
    pub const OFF: Self = Self([0.0; 4]);

    /// The same command on all four motors.
    pub fn splat(u: f64) -> Self {
        Self([u; 4])
    }
}
