//! [`Mixer`]: normalised torque and thrust -> four motor commands, PX4's control allocation for a
//! multirotor (`ControlAllocationPseudoInverse` normalisation + `ControlAllocationSequentialDesaturation`
//! with `MC_AIRMODE = 0`).
//!
//! # Maths
//!
//! `B` is the effectiveness of the motors at steady state
//! ([`crate::dynamics::DynamicsParams::effectiveness`]: rows roll, pitch, yaw torque and thrust,
//! one column per motor command). The mix is `M = B^-1` with its columns rescaled as PX4 does,
//! so the controller's torque and thrust are normalised and PX4's gains keep their meaning:
//! roll and pitch share the scale `max_j sqrt(|M_j|^2 / (n_j / 2))`, yaw is scaled by its largest
//! entry, thrust by the mean entry. For a symmetric X that is: thrust `t` puts `t` on every
//! motor, roll or pitch `1` puts `+-0.707`, yaw `1` puts `+-1`.
//!
//! `u = M_t t + M_r r + M_p p` first; then, in order, thrust is lowered (never raised) to clear
//! the top, roll and pitch are each reduced just enough to fit `0 ..= 1`, yaw is added and cut
//! back to fit (with 15 % headroom above full), and thrust is lowered once more; finally the
//! commands are clipped. So roll and pitch are kept first, yaw gives way, and the thrust only
//! ever decreases to make room. Each desaturation adds `k d` with `d` the axis column and `k`
//! the smallest move that removes the worst violation, then half of the residual move (PX4's
//! two passes).
//!
//! The torque actually delivered, `diag(scale) B u`, is compared with the demand: an axis short
//! in the positive (negative) direction is reported in [`Saturation`] for the rate integrator.

use nalgebra::{Matrix4, Vector3, Vector4};

use crate::dynamics::params::effectiveness_is_well_conditioned;
use crate::dynamics::{DynamicsParams, MotorCommands};

/// Why a mixer cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MixerError {
    /// The rotor positions and spins do not give independent roll, pitch, yaw and thrust
    /// (validated `DynamicsParams` never do this).
    #[error("rotor geometry gives no independent roll, pitch, yaw and thrust; cannot mix")]
    SingularGeometry,
}

/// Per axis (roll, pitch, yaw): the mixer could not deliver the demanded torque in that
/// direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Saturation {
    /// Less torque than demanded in the positive direction.
    pub positive: [bool; 3],
    /// Less torque than demanded in the negative direction.
    pub negative: [bool; 3],
}

/// The result of one mix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixerOutput {
    /// Motor commands, `0 ..= 1` each.
    pub commands: MotorCommands,
    /// Normalised roll, pitch, yaw torque and thrust the commands deliver.
    pub allocated: Vector4<f64>,
    /// Axes that fell short of the demand.
    pub saturation: Saturation,
}

/// Headroom above full command allowed while fitting yaw (PX4 `MINIMUM_YAW_MARGIN`).
const YAW_MARGIN: f64 = 0.15;

/// Motors with a smaller column entry are not used to desaturate (PX4: weak effectiveness would
/// need large moves).
const MIN_DESATURATION_ENTRY: f64 = 0.2;

/// The X-quad mixer derived from the vehicle's geometry.
#[derive(Debug, Clone)]
pub struct Mixer {
    /// Columns: roll, pitch, yaw, thrust (normalised); rows: motors.
    mix: Matrix4<f64>,
    /// `diag(scale) B`: normalised axes delivered by the motor commands.
    effectiveness: Matrix4<f64>,
}

impl Mixer {
    /// The mixer for the rotors of `params`.
    pub fn new(params: &DynamicsParams) -> Result<Self, MixerError> {
        let b = params.effectiveness();
        if !effectiveness_is_well_conditioned(&b) {
            return Err(MixerError::SingularGeometry);
        }
        let mut mix = b.try_inverse().ok_or(MixerError::SingularGeometry)?;

        let count = |j: usize| mix.column(j).iter().filter(|m| m.abs() > 1e-3).count() as f64;
        let rp_scale = |j: usize| {
            let n = count(j);
            if n > 0.0 {
                (mix.column(j).norm_squared() / (n / 2.0)).sqrt()
            } else {
                1.0
            }
        };
        let roll_pitch = rp_scale(0).max(rp_scale(1));
        let yaw = mix.column(2).max();
        let thrust = mix.column(3).abs().sum() / 4.0;
        let scale = Vector4::new(roll_pitch, roll_pitch, yaw, thrust);
        if !scale.iter().all(|s| s.is_finite() && *s > 1e-9) {
            return Err(MixerError::SingularGeometry);
        }
        for j in 0..4 {
            let s = scale[j];
            mix.column_mut(j).unscale_mut(s);
        }
        mix.apply(|m| {
            if m.abs() < 1e-3 {
                *m = 0.0;
            }
        });
        let mut effectiveness = b;
        for i in 0..4 {
            effectiveness.row_mut(i).scale_mut(scale[i]);
        }
        Ok(Self { mix, effectiveness })
    }

    /// The normalised mix matrix (rows: motors; columns: roll, pitch, yaw, thrust).
    pub fn matrix(&self) -> &Matrix4<f64> {
        &self.mix
    }

    /// Motor commands for normalised `torque` (roll, pitch, yaw, FRD) and `thrust` (`0 ..= 1`).
    pub fn mix(&self, torque: &Vector3<f64>, thrust: f64) -> MixerOutput {
        let sane = |x: f64| if x.is_finite() { x } else { 0.0 };
        let demand = Vector4::new(sane(torque.x), sane(torque.y), sane(torque.z), sane(thrust));
        let col = |j: usize| -> Vector4<f64> { self.mix.column(j).into_owned() };
        let (roll, pitch, yaw, thr) = (col(0), col(1), col(2), col(3));

        let mut u = thr * demand.w + roll * demand.x + pitch * demand.y;
        desaturate(&mut u, &thr, 1.0, true);
        desaturate(&mut u, &roll, 1.0, false);
        desaturate(&mut u, &pitch, 1.0, false);
        u += yaw * demand.z;
        desaturate(&mut u, &yaw, 1.0 + YAW_MARGIN, false);
        desaturate(&mut u, &thr, 1.0, true);
        let u = u.map(|x| x.clamp(0.0, 1.0));

        let allocated = self.effectiveness * u;
        let unallocated = demand - allocated;
        let mut saturation = Saturation::default();
        if unallocated.xyz().norm_squared() >= 1e-6 {
            for i in 0..3 {
                saturation.positive[i] = unallocated[i] > f32::EPSILON as f64;
                saturation.negative[i] = unallocated[i] < -(f32::EPSILON as f64);
            }
        }
        MixerOutput {
            commands: MotorCommands([u[0], u[1], u[2], u[3]]),
            allocated,
            saturation,
        }
    }
}

/// Moves `u` along `d` to bring it inside `0 ..= max` (PX4 `desaturateActuators`); with
/// `reduce_only` only moves that lower the thrust (`k <= 0`, as `d` is positive) are taken.
fn desaturate(u: &mut Vector4<f64>, d: &Vector4<f64>, max: f64, reduce_only: bool) {
    let k = desaturation_gain(u, d, max);
    if reduce_only && k > 0.0 {
        return;
    }
    *u += d * k;
    let k = 0.5 * desaturation_gain(u, d, max);
    *u += d * k;
}

/// PX4 `computeDesaturationGain`: the sum of the most negative and most positive moves along
/// `d` that would bring each violating command back to its bound.
fn desaturation_gain(u: &Vector4<f64>, d: &Vector4<f64>, max: f64) -> f64 {
    let (mut k_min, mut k_max) = (0.0_f64, 0.0_f64);
    for i in 0..4 {
        if d[i].abs() < MIN_DESATURATION_ENTRY {
            continue;
        }
        let bound = if u[i] < 0.0 {
            0.0
        } else if u[i] > max {
            max
        } else {
            continue;
        };
        let k = (bound - u[i]) / d[i];
        k_min = k_min.min(k);
        k_max = k_max.max(k);
    }
    k_min + k_max
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mixer() -> Mixer {
        Mixer::new(&DynamicsParams::default()).expect("Iris mixes")
    }

    #[test]
    fn thrust_alone_is_equal_on_all_motors() {
        let out = mixer().mix(&Vector3::zeros(), 0.52);
        for c in out.commands.0 {
            assert!((c - 0.52).abs() < 1e-12, "{:?}", out.commands);
        }
        assert_eq!(out.saturation, Saturation::default());
    }

    #[test]
    fn normalisation_matches_px4_for_the_iris() {
        let m = *mixer().matrix();
        // Roll column: right motors (0, 3) down for +roll; pitch: front motors (0, 2) up.
        assert!(m[(0, 0)] < 0.0 && m[(3, 0)] < 0.0 && m[(1, 0)] > 0.0 && m[(2, 0)] > 0.0);
        assert!(m[(0, 1)] > 0.0 && m[(2, 1)] > 0.0 && m[(1, 1)] < 0.0 && m[(3, 1)] < 0.0);
        // Roll and pitch share one scale, set by the axis with the shorter arms (pitch: 0.13 m
        // against 0.21 m), whose column gets rms 1/sqrt(2); roll needs less differential.
        let rms = |j: usize| (m.column(j).norm_squared() / 4.0).sqrt();
        assert!(
            (rms(1) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12,
            "{m}"
        );
        assert!(rms(0) < rms(1));
        // So a unit roll and a unit pitch demand give the same torque.
        let b = DynamicsParams::default().effectiveness() * m;
        assert!((b[(0, 0)] - b[(1, 1)]).abs() < 1e-9 * b[(1, 1)], "{b}");
        // Yaw column: CCW motors (0, 1) up for +yaw, largest entry exactly 1.
        assert!((m.column(2).max() - 1.0).abs() < 1e-12 && m[(0, 2)] > 0.0 && m[(2, 2)] < 0.0);
        // Thrust column: mean entry exactly 1.
        assert!((m.column(3).sum() / 4.0 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn unsaturated_demands_are_delivered_exactly() {
        let torque = Vector3::new(0.05, -0.08, 0.03);
        let out = mixer().mix(&torque, 0.5);
        assert!((out.allocated.xyz() - torque).norm() < 1e-9);
        assert!((out.allocated.w - 0.5).abs() < 1e-9);
    }

    #[test]
    fn saturation_keeps_roll_and_pitch_and_cuts_yaw_first() {
        let out = mixer().mix(&Vector3::new(0.3, 0.2, 0.8), 0.5);
        assert!(out.commands.0.iter().all(|c| (0.0..=1.0).contains(c)));
        assert!((out.allocated.x - 0.3).abs() < 1e-9, "{:?}", out.allocated);
        assert!((out.allocated.y - 0.2).abs() < 1e-9, "{:?}", out.allocated);
        assert!(out.allocated.z < 0.8 && out.allocated.z > 0.0);
        assert!(out.saturation.positive[2] && !out.saturation.positive[0]);
    }

    #[test]
    fn thrust_is_lowered_not_raised_to_make_room() {
        // Near full thrust a roll demand pushes motors over 1: thrust gives way.
        let out = mixer().mix(&Vector3::new(0.2, 0.0, 0.0), 0.95);
        assert!((out.allocated.x - 0.2).abs() < 1e-9);
        assert!(out.allocated.w < 0.95);
        // Near zero thrust thrust is never raised: roll is reduced instead.
        let out = mixer().mix(&Vector3::new(0.5, 0.0, 0.0), 0.05);
        assert!(out.allocated.w <= 0.05 + 1e-12);
        assert!(out.allocated.x < 0.5 && out.saturation.positive[0]);
    }

    #[test]
    fn non_finite_demands_give_finite_commands() {
        let out = mixer().mix(&Vector3::new(f64::NAN, f64::INFINITY, 1e300), f64::NAN);
        assert!(
            out.commands
                .0
                .iter()
                .all(|c| c.is_finite() && (0.0..=1.0).contains(c))
        );
    }

    #[test]
    fn a_degenerate_geometry_is_an_error_not_a_panic() {
        let mut p = DynamicsParams::default();
        for r in &mut p.rotors {
            r.spin = crate::dynamics::SpinDirection::Cw;
        }
        assert_eq!(Mixer::new(&p).unwrap_err(), MixerError::SingularGeometry);
    }
}
