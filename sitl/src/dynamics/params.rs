//! [`DynamicsParams`]: every physical constant of the quadrotor, with PX4 Iris defaults, and its
//! TOML form [`RawDynamicsParams`].
//!
//! The numbers come from the PX4 Gazebo-classic Iris model (`models/iris/iris.sdf.jinja` in
//! PX4/PX4-SITL_gazebo-classic): mass 1.5 kg, inertia diag(0.029125, 0.029125, 0.055225) kg m^2,
//! `motorConstant` 5.84e-6 N/(rad/s)^2, `momentConstant` 0.06 m, `maxRotVelocity` 1100 rad/s,
//! `timeConstantUp` 0.0125 s, `timeConstantDown` 0.025 s, and the four rotor joints. Gazebo gives
//! those joints in FLU (y left); here they are FRD (y right), so the sign of y flips:
//!
//! | rotor | PX4 motor | position FRD (x, y) m | spin (seen from above) |
//! |---|---|---|---|
//! | 0 | 1, front right | ( 0.13,  0.22) | CCW |
//! | 1 | 2, back left   | (-0.13, -0.20) | CCW |
//! | 2 | 3, front left  | ( 0.13, -0.22) | CW  |
//! | 3 | 4, back right  | (-0.13,  0.20) | CW  |
//!
//! That is an arm length of 0.255 m to the front rotors and 0.239 m to the back ones (the
//! "about 0.25 m" of the Iris), kept exact rather than rounded to a symmetric X.
//!
//! Per rotor `i` with speed `w_i` (rad/s): thrust `T_i = thrust_coefficient * w_i^2` (N) along
//! body -z; roll torque `-y_i * T_i`, pitch torque `x_i * T_i` (N m, from `r_i x F_i`); yaw
//! torque `s_i * moment_constant_m * T_i` with `s_i = +1` for a CCW rotor (its reaction torque
//! yaws the body clockwise seen from above, which is +yaw in FRD) and `-1` for CW. This is the
//! sign convention of PX4's `CA_ROTORn_KM` (positive for CCW).

use std::fmt;

use nalgebra::{Matrix4, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use settings::{InvalidValue, Validate, check_range};

/// Which way a rotor turns, seen from above (looking down body +z).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpinDirection {
    /// Counter-clockwise seen from above: its reaction torque is +yaw (FRD).
    Ccw,
    /// Clockwise seen from above: its reaction torque is -yaw (FRD).
    Cw,
}

impl SpinDirection {
    /// The sign of the yaw reaction torque this rotor puts on the body: `+1` for CCW, `-1` for CW.
    pub fn yaw_sign(self) -> f64 {
        match self {
            Self::Ccw => 1.0,
            Self::Cw => -1.0,
        }
    }
}

impl fmt::Display for SpinDirection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Ccw => "ccw",
            Self::Cw => "cw",
        })
    }
}

/// One rotor: where it sits and which way it spins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor {
    /// Rotor hub in the body frame, FRD (x forward, y right), m. The hub height is ignored: with
    /// thrust along body z it adds no torque.
    pub position_frd_m: Vector2<f64>,
    /// Spin direction seen from above.
    pub spin: SpinDirection,
}

/// Physical constants of one X-configuration quadrotor (rapier's `IntegrationParameters` shape:
/// each field says its unit and default; the numbers live in [`Default`]).
///
/// A value built by hand is trusted as is; values from config go through
/// [`RawDynamicsParams::validate`], which guarantees a vehicle that can hover, an invertible
/// control effectiveness, and motor time constants the integrator can resolve.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsParams {
    /// Total mass, kg. Default: `1.5` (Iris).
    pub mass_kg: f64,
    /// Principal moments of inertia about body x, y, z (FRD), kg m^2; products of inertia are
    /// zero. Default: `(0.029125, 0.029125, 0.055225)` (Iris).
    pub inertia_diag_kg_m2: Vector3<f64>,
    /// Rotor thrust per squared rotor speed, N/(rad/s)^2: `T = k w^2`. Default: `5.84e-6`
    /// (Gazebo `motorConstant`).
    pub thrust_coefficient: f64,
    /// Yaw reaction torque per unit thrust, m: `|Q| = moment_constant_m * T`. Default: `0.06`
    /// (Gazebo `momentConstant`).
    pub moment_constant_m: f64,
    /// Rotor speed at full command, rad/s. Default: `1100` (Gazebo `maxRotVelocity`), which gives
    /// 7.07 N per rotor, a thrust-to-weight ratio of 1.92.
    pub max_rotor_speed_rad_s: f64,
    /// Time constant of the first-order rotor-speed lag while spinning up, s. Default: `0.0125`.
    pub motor_time_constant_up_s: f64,
    /// Time constant of the first-order rotor-speed lag while spinning down, s. Default: `0.025`.
    pub motor_time_constant_down_s: f64,
    /// The four rotors in PX4 quad-X motor order (see the module table). Default: Iris.
    pub rotors: [Rotor; 4],
    /// Linear drag per body axis (FRD), N per m/s of body-frame velocity:
    /// `F_drag = -diag(c) v_body`. Default: `(0.55, 0.55, 0.0)`: x and y are Gazebo's rotor drag
    /// (`rotorDragCoefficient` 1.75e-4 N s/m per rad/s, four rotors at the 794 rad/s hover speed);
    /// z is zero because Gazebo models none.
    pub linear_drag_n_s_per_m: Vector3<f64>,
    /// Gravitational acceleration along NED +z (down), m/s^2. Default: `9.80665`.
    pub gravity_m_s2: f64,
    /// Integration step of [`crate::dynamics::Quadrotor::step`], s. Default: `0.001` (1 kHz).
    pub dt_s: f64,
}

impl Default for DynamicsParams {
    fn default() -> Self {
        let rotor = |x: f64, y: f64, spin| Rotor {
            position_frd_m: Vector2::new(x, y),
            spin,
        };
        Self {
            mass_kg: 1.5,
            inertia_diag_kg_m2: Vector3::new(0.029125, 0.029125, 0.055225),
            thrust_coefficient: 5.84e-6,
            moment_constant_m: 0.06,
            max_rotor_speed_rad_s: 1100.0,
            motor_time_constant_up_s: 0.0125,
            motor_time_constant_down_s: 0.025,
            rotors: [
                rotor(0.13, 0.22, SpinDirection::Ccw),
                rotor(-0.13, -0.20, SpinDirection::Ccw),
                rotor(0.13, -0.22, SpinDirection::Cw),
                rotor(-0.13, 0.20, SpinDirection::Cw),
            ],
            linear_drag_n_s_per_m: Vector3::new(0.55, 0.55, 0.0),
            gravity_m_s2: 9.80665,
            dt_s: 0.001,
        }
    }
}

impl DynamicsParams {
    /// Thrust of one rotor at full command, N: `k * w_max^2`.
    pub fn max_rotor_thrust_n(&self) -> f64 {
        self.thrust_coefficient * self.max_rotor_speed_rad_s * self.max_rotor_speed_rad_s
    }

    /// Weight, N: `m g`.
    pub fn weight_n(&self) -> f64 {
        self.mass_kg * self.gravity_m_s2
    }

    /// The motor command (equal on all four rotors) whose thrust carries the weight:
    /// `m g / (4 T_max)`. With the thrust-linear command mapping this is also the normalised
    /// hover thrust PX4 calls `MPC_THR_HOVER` (0.520 for the Iris).
    pub fn hover_command(&self) -> f64 {
        self.weight_n() / (4.0 * self.max_rotor_thrust_n())
    }

    /// Rotor speed at which four rotors carry the weight, rad/s: `sqrt(m g / (4 k))`.
    pub fn hover_rotor_speed_rad_s(&self) -> f64 {
        (self.weight_n() / (4.0 * self.thrust_coefficient)).sqrt()
    }

    /// Control effectiveness of the motor commands at steady state: row 0 roll torque, row 1
    /// pitch torque, row 2 yaw torque (N m, FRD), row 3 collective thrust upwards (N); column
    /// `i` is what a unit command on rotor `i` produces (thrust `T_max`).
    pub fn effectiveness(&self) -> Matrix4<f64> {
        let t = self.max_rotor_thrust_n();
        let mut b = Matrix4::zeros();
        for (i, rotor) in self.rotors.iter().enumerate() {
            b[(0, i)] = -rotor.position_frd_m.y * t;
            b[(1, i)] = rotor.position_frd_m.x * t;
            b[(2, i)] = rotor.spin.yaw_sign() * self.moment_constant_m * t;
            b[(3, i)] = t;
        }
        b
    }
}

/// Whether `b` can be inverted with margin: each row is scaled to unit length first (so torque
/// and force units do not matter), then `|det|` must exceed `1e-3`. A symmetric X quad scores
/// 0.25; a geometry with all rotors turning one way, or all on one line, scores 0.
pub(crate) fn effectiveness_is_well_conditioned(b: &Matrix4<f64>) -> bool {
    let mut scaled = *b;
    for r in 0..4 {
        let norm = scaled.row(r).norm();
        if !(norm.is_finite() && norm > 0.0) {
            return false;
        }
        scaled.row_mut(r).unscale_mut(norm);
    }
    scaled.determinant().abs() > 1e-3
}

/// One rotor as written in TOML: `{ x_m = 0.13, y_m = 0.22, spin = "ccw" }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRotor {
    /// Forward offset of the hub from the centre of mass, m (FRD x).
    pub x_m: f64,
    /// Rightward offset of the hub from the centre of mass, m (FRD y).
    pub y_m: f64,
    /// `"ccw"` or `"cw"`, seen from above.
    pub spin: SpinDirection,
}

/// [`DynamicsParams`] as read from TOML (a missing key takes its default; unknown keys are an
/// error). Ranges are checked by [`Validate::validate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawDynamicsParams {
    /// kg, `0.01 ..= 100`.
    pub mass_kg: f64,
    /// kg m^2 about body x, y, z, each `1e-6 ..= 100`.
    pub inertia_kg_m2: [f64; 3],
    /// N/(rad/s)^2, `1e-10 ..= 0.01`.
    pub thrust_coefficient_n_s2_per_rad2: f64,
    /// m, `0 ..= 1`.
    pub moment_constant_m: f64,
    /// rad/s, `1 ..= 100000`; full thrust must exceed the weight.
    pub max_rotor_speed_rad_s: f64,
    /// s, `0.0001 ..= 1` and at least `dt_s`.
    pub motor_time_constant_up_s: f64,
    /// s, `0.0001 ..= 1` and at least `dt_s`.
    pub motor_time_constant_down_s: f64,
    /// Exactly four, PX4 quad-X order; each offset `-5 ..= 5` m and at least 0.01 m from the
    /// centre; together they must give independent roll, pitch, yaw and thrust.
    pub rotors: [RawRotor; 4],
    /// N s/m along body x, y, z, each `0 ..= 100`.
    pub linear_drag_n_s_per_m: [f64; 3],
    /// m/s^2, `0 ..= 100`.
    pub gravity_m_s2: f64,
    /// s, `0.000001 ..= 0.02`.
    pub dt_s: f64,
}

impl Default for RawDynamicsParams {
    fn default() -> Self {
        Self::from(&DynamicsParams::default())
    }
}

impl From<&DynamicsParams> for RawDynamicsParams {
    fn from(p: &DynamicsParams) -> Self {
        Self {
            mass_kg: p.mass_kg,
            inertia_kg_m2: p.inertia_diag_kg_m2.into(),
            thrust_coefficient_n_s2_per_rad2: p.thrust_coefficient,
            moment_constant_m: p.moment_constant_m,
            max_rotor_speed_rad_s: p.max_rotor_speed_rad_s,
            motor_time_constant_up_s: p.motor_time_constant_up_s,
            motor_time_constant_down_s: p.motor_time_constant_down_s,
            rotors: p.rotors.map(|r| RawRotor {
                x_m: r.position_frd_m.x,
                y_m: r.position_frd_m.y,
                spin: r.spin,
            }),
            linear_drag_n_s_per_m: p.linear_drag_n_s_per_m.into(),
            gravity_m_s2: p.gravity_m_s2,
            dt_s: p.dt_s,
        }
    }
}

const AXES: [&str; 3] = ["x", "y", "z"];

fn check_vec3(
    key: &str,
    v: [f64; 3],
    range: std::ops::RangeInclusive<f64>,
) -> Result<Vector3<f64>, InvalidValue> {
    for (axis, value) in AXES.iter().zip(v) {
        check_range(&format!("{key}[{axis}]"), value, range.clone())?;
    }
    Ok(Vector3::from(v))
}

impl Validate for RawDynamicsParams {
    type Valid = DynamicsParams;

    fn validate(self) -> Result<DynamicsParams, InvalidValue> {
        let dt_s = check_range("dt_s", self.dt_s, 1e-6..=0.02)?;
        let tau = |key: &str, value: f64| {
            check_range(key, value, 1e-4..=1.0)?;
            if value < dt_s {
                // RK4 on dw/dt = (w_cmd - w)/tau is only stable for dt < 2.78 tau; requiring
                // tau >= dt also keeps the lag resolved rather than merely stable.
                return Err(InvalidValue::new(
                    key,
                    value,
                    format!("at least dt_s = {dt_s}"),
                ));
            }
            Ok(value)
        };
        let mut rotors = [Rotor {
            position_frd_m: Vector2::zeros(),
            spin: SpinDirection::Ccw,
        }; 4];
        for (i, (raw, rotor)) in self.rotors.iter().zip(rotors.iter_mut()).enumerate() {
            let x = check_range(&format!("rotors[{i}].x_m"), raw.x_m, -5.0..=5.0)?;
            let y = check_range(&format!("rotors[{i}].y_m"), raw.y_m, -5.0..=5.0)?;
            let r = Vector2::new(x, y);
            if r.norm() < 0.01 {
                return Err(InvalidValue::new(
                    format!("rotors[{i}]"),
                    format!("({x}, {y})"),
                    "a hub at least 0.01 m from the centre of mass",
                ));
            }
            *rotor = Rotor {
                position_frd_m: r,
                spin: raw.spin,
            };
        }
        let params = DynamicsParams {
            mass_kg: check_range("mass_kg", self.mass_kg, 0.01..=100.0)?,
            inertia_diag_kg_m2: check_vec3("inertia_kg_m2", self.inertia_kg_m2, 1e-6..=100.0)?,
            thrust_coefficient: check_range(
                "thrust_coefficient_n_s2_per_rad2",
                self.thrust_coefficient_n_s2_per_rad2,
                1e-10..=1e-2,
            )?,
            moment_constant_m: check_range("moment_constant_m", self.moment_constant_m, 0.0..=1.0)?,
            max_rotor_speed_rad_s: check_range(
                "max_rotor_speed_rad_s",
                self.max_rotor_speed_rad_s,
                1.0..=1e5,
            )?,
            motor_time_constant_up_s: tau(
                "motor_time_constant_up_s",
                self.motor_time_constant_up_s,
            )?,
            motor_time_constant_down_s: tau(
                "motor_time_constant_down_s",
                self.motor_time_constant_down_s,
            )?,
            rotors,
            linear_drag_n_s_per_m: check_vec3(
                "linear_drag_n_s_per_m",
                self.linear_drag_n_s_per_m,
                0.0..=100.0,
            )?,
            gravity_m_s2: check_range("gravity_m_s2", self.gravity_m_s2, 0.0..=100.0)?,
            dt_s,
        };
        let thrust_to_weight = 4.0 * params.max_rotor_thrust_n() / params.weight_n();
        if thrust_to_weight <= 1.0 {
            return Err(InvalidValue::new(
                "max_rotor_speed_rad_s",
                params.max_rotor_speed_rad_s,
                format!(
                    "a full thrust above the weight (thrust-to-weight is {thrust_to_weight:.3})"
                ),
            ));
        }
        if !effectiveness_is_well_conditioned(&params.effectiveness()) {
            return Err(InvalidValue::new(
                "rotors",
                "the given positions and spins",
                "positions and spin directions that give independent roll, pitch, yaw and thrust",
            ));
        }
        Ok(params)
    }
}
