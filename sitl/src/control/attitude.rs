//! [`AttitudeControl`]: PX4's quaternion attitude P controller (mc_att_control
//! `AttitudeControl`, without the newer optional reference model).
//!
//! # Maths (quaternions body FRD -> NED, Hamilton product)
//!
//! ```text
//! q_red   = shortest_arc(z(q), z(q_d)) * q          reduced attitude: tilt corrected, own yaw
//! q_mix   = q_red^-1 * q_d                          the remaining pure yaw rotation
//! q_d'    = q_red * (cos(w acos(q_mix.w)), 0, 0, sin(w asin(q_mix.z)))      w = MC_YAW_WEIGHT
//! q_e     = q^-1 * q_d'                             error in the body frame
//! W_sp    = K (.) 2 sign(q_e.w) q_e.xyz  +  (q^-1 e_z) clamp(yawspeed_ff, +-MC_YAWRATE_MAX)
//! W_sp    clamped to MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX
//! ```
//!
//! where `z(q) = q * (0, 0, 1)` is the body down axis in NED and `K = (MC_ROLL_P, MC_PITCH_P,
//! MC_YAW_P / w)` (the yaw gain is divided by the weight so `MC_YAW_P` keeps its meaning). Tilt
//! is corrected first because a multicopter has far less yaw authority; when the desired thrust
//! axis is opposite the current one the full attitude is used instead. Output: body rates, FRD,
//! rad/s.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::params::ControlParams;
use super::position::AttitudeSetpoint;

/// The attitude loop. Stateless apart from its gains.
#[derive(Debug, Clone)]
pub struct AttitudeControl {
    gain: Vector3<f64>,
    yaw_weight: f64,
    rate_limit: Vector3<f64>,
}

impl AttitudeControl {
    /// The attitude loop with the `MC_*_P`, `MC_YAW_WEIGHT` and `MC_*RATE_MAX` of `params`.
    pub fn new(params: &ControlParams) -> Self {
        let yaw_weight = params.mc_yaw_weight.clamp(0.0, 1.0);
        let yaw_gain = if yaw_weight > 1e-4 {
            params.mc_yaw_p / yaw_weight
        } else {
            params.mc_yaw_p
        };
        Self {
            gain: Vector3::new(params.mc_roll_p, params.mc_pitch_p, yaw_gain),
            yaw_weight,
            rate_limit: Vector3::new(
                params.mc_rollrate_max_rad_s,
                params.mc_pitchrate_max_rad_s,
                params.mc_yawrate_max_rad_s,
            ),
        }
    }

    /// The body-rate setpoint (FRD, rad/s) that turns `q` towards `sp`.
    pub fn update(&self, q: &UnitQuaternion<f64>, sp: &AttitudeSetpoint) -> Vector3<f64> {
        let qv = *q.quaternion();
        let qd = *sp.attitude.quaternion();

        let e_z = q * Vector3::z();
        let e_z_d = sp.attitude * Vector3::z();
        let arc = shortest_arc(&e_z, &e_z_d);
        let qd_red = if arc.i.abs() > 1.0 - 1e-5 || arc.j.abs() > 1.0 - 1e-5 {
            // Thrust axes (almost) opposite: take the full attitude, it includes the yaw.
            qd
        } else {
            arc * qv
        };

        let mut q_mix = canonical(qd_red.conjugate() * qd);
        q_mix.w = q_mix.w.clamp(-1.0, 1.0);
        q_mix.k = q_mix.k.clamp(-1.0, 1.0);
        let yaw_part = Quaternion::new(
            (self.yaw_weight * q_mix.w.acos()).cos(),
            0.0,
            0.0,
            (self.yaw_weight * q_mix.k.asin()).sin(),
        );
        let qd_weighted = qd_red * yaw_part;

        let qe = canonical(qv.conjugate() * qd_weighted);
        let mut rate_sp = (qe.imag() * 2.0).component_mul(&self.gain);

        // Yaw-rate feed-forward about world down, expressed in the body frame. It is limited to
        // MC_YAWRATE_MAX first: a tilted body sees part of it on roll and pitch, and an
        // unlimited feed-forward would tip the vehicle over.
        let limit = self.rate_limit.z;
        let yaw_rate_ff = sp.yaw_rate_rad_s.max(-limit).min(limit);
        rate_sp += q.inverse_transform_vector(&Vector3::z()) * yaw_rate_ff;

        Vector3::from_fn(|i, _| rate_sp[i].max(-self.rate_limit[i]).min(self.rate_limit[i]))
    }
}

/// PX4 `Quaternion(src, dst)`: the shortest rotation taking direction `src` to `dst`, by the
/// half-way construction (no trigonometry); for opposite vectors a 180 degree turn about an
/// axis perpendicular to `src`.
pub(crate) fn shortest_arc(src: &Vector3<f64>, dst: &Vector3<f64>) -> Quaternion<f64> {
    let mut cross = src.cross(dst);
    let dot = src.dot(dst);
    let w = if cross.norm() < 1e-5 && dot < 0.0 {
        let a = src.abs();
        cross = if a.x < a.y {
            if a.x < a.z {
                Vector3::new(0.0, src.z, -src.y)
            } else {
                Vector3::new(src.y, -src.x, 0.0)
            }
        } else if a.y < a.z {
            Vector3::new(-src.z, 0.0, src.x)
        } else {
            Vector3::new(src.y, -src.x, 0.0)
        };
        cross = cross.normalize();
        0.0
    } else {
        dot + (src.norm_squared() * dst.norm_squared()).sqrt()
    };
    let q = Quaternion::new(w, cross.x, cross.y, cross.z);
    let n = q.norm();
    if n > 0.0 {
        q / n
    } else {
        Quaternion::identity()
    }
}

/// PX4 `canonicalize`: the sign of `q` that makes its first non-negligible element positive, so
/// the error is the short way round.
pub(crate) fn canonical(q: Quaternion<f64>) -> Quaternion<f64> {
    for c in [q.w, q.i, q.j, q.k] {
        if c.abs() > f64::EPSILON {
            return if c < 0.0 { -q } else { q };
        }
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sp(attitude: UnitQuaternion<f64>) -> AttitudeSetpoint {
        AttitudeSetpoint {
            attitude,
            thrust: 0.5,
            yaw_rate_rad_s: 0.0,
        }
    }

    #[test]
    fn no_error_gives_no_rate() {
        let ac = AttitudeControl::new(&ControlParams::default());
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 1.3);
        assert!(ac.update(&q, &sp(q)).norm() < 1e-12);
    }

    #[test]
    fn small_roll_error_gives_roll_p_times_error() {
        let p = ControlParams::default();
        let ac = AttitudeControl::new(&p);
        let q = UnitQuaternion::identity();
        let rate = ac.update(&q, &sp(UnitQuaternion::from_euler_angles(0.01, 0.0, 0.0)));
        // 2 sin(0.005) ~ 0.01 rad of error.
        assert!(
            (rate.x - p.mc_roll_p * 2.0 * 0.005f64.sin()).abs() < 1e-9,
            "{rate}"
        );
        assert!(rate.y.abs() < 1e-12 && rate.z.abs() < 1e-12);
    }

    #[test]
    fn yaw_error_is_weighted_but_keeps_mc_yaw_p_for_small_errors() {
        let p = ControlParams::default();
        let ac = AttitudeControl::new(&p);
        let q = UnitQuaternion::identity();
        let rate = ac.update(&q, &sp(UnitQuaternion::from_euler_angles(0.0, 0.0, 0.02)));
        assert!((rate.z - p.mc_yaw_p * 0.02).abs() < 1e-4, "{rate}");
        // A large yaw error saturates at MC_YAWRATE_MAX.
        let rate = ac.update(&q, &sp(UnitQuaternion::from_euler_angles(0.0, 0.0, 3.0)));
        assert!((rate.z - p.mc_yawrate_max_rad_s).abs() < 1e-12, "{rate}");
    }

    #[test]
    fn tilt_is_corrected_before_yaw() {
        let ac = AttitudeControl::new(&ControlParams::default());
        let q = UnitQuaternion::identity();
        // A big yaw and a small tilt wanted together: the tilt gets its full share (about the
        // axis the yawed setpoint tilts around), the yaw only a weighted one.
        let rate = ac.update(&q, &sp(UnitQuaternion::from_euler_angles(0.1, 0.0, 1.5)));
        let tilt_only = ac.update(&q, &sp(UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0)));
        assert!(
            (rate.xy().norm() - tilt_only.xy().norm()).abs() < 1e-3 * tilt_only.x,
            "{rate} vs {tilt_only}"
        );
    }

    #[test]
    fn upside_down_recovers_without_nan() {
        let ac = AttitudeControl::new(&ControlParams::default());
        let q = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        let rate = ac.update(&q, &sp(UnitQuaternion::identity()));
        assert!(rate.iter().all(|r| r.is_finite()));
        assert!(rate.norm() > 1.0);
        let arc = shortest_arc(&Vector3::z(), &-Vector3::z());
        assert!((arc.norm() - 1.0).abs() < 1e-12);
        assert!((UnitQuaternion::new_unchecked(arc) * Vector3::z() + Vector3::z()).norm() < 1e-12);
    }
}
