//! [`RateControl`]: PX4's body-rate PID (mc_rate_control `RateControl`).
//!
//! # Maths (body FRD, per tick of length `dt`)
//!
//! ```text
//! e      = W_sp - W                                    rad/s
//! tau    = K P e + I - K D W_dot_f + FF W_sp           normalised torque (roll, pitch, yaw)
//! W_dot_f = 2nd-order low-pass at IMU_DGYRO_CUTOFF of (W - W_prev) / dt
//! I     += K I_gain f(e) e dt, clamped to +-MC_*_INT_LIM; f(e) = max(0, 1 - (e / 400 deg/s)^2)
//! ```
//!
//! The D term acts on the measured angular acceleration, not on the error, so setpoint steps
//! do not kick. The integrator is frozen while landed, and per axis it does not grow in the
//! direction the mixer reported saturated on the previous tick ([`Saturation`]). Torque units
//! are the mixer's normalised units: `1` is the torque of the mixer's normalised column.

use nalgebra::Vector3;

use super::filter::LowPass2;
use super::mixer::Saturation;
use super::params::ControlParams;

/// The rate loop with its integrator and D-term filter.
#[derive(Debug, Clone)]
pub struct RateControl {
    gain_p: Vector3<f64>,
    gain_i: Vector3<f64>,
    gain_d: Vector3<f64>,
    gain_ff: Vector3<f64>,
    lim_int: Vector3<f64>,
    dt_s: f64,
    integral: Vector3<f64>,
    saturation: Saturation,
    accel_filter: LowPass2,
    prev_rates: Option<Vector3<f64>>,
}

/// Rate error at which the integrator gain has fallen to zero, rad/s (PX4: 400 deg/s).
const I_FACTOR_RATE: f64 = 400.0 * std::f64::consts::PI / 180.0;

impl RateControl {
    /// A rate loop ticking every `dt_s` seconds with the `MC_*RATE_*` gains of `params`.
    pub fn new(params: &ControlParams, dt_s: f64) -> Self {
        let k = Vector3::new(
            params.mc_rollrate_k,
            params.mc_pitchrate_k,
            params.mc_yawrate_k,
        );
        let v = Vector3::new;
        Self {
            gain_p: v(
                params.mc_rollrate_p,
                params.mc_pitchrate_p,
                params.mc_yawrate_p,
            )
            .component_mul(&k),
            gain_i: v(
                params.mc_rollrate_i,
                params.mc_pitchrate_i,
                params.mc_yawrate_i,
            )
            .component_mul(&k),
            gain_d: v(
                params.mc_rollrate_d,
                params.mc_pitchrate_d,
                params.mc_yawrate_d,
            )
            .component_mul(&k),
            gain_ff: v(
                params.mc_rollrate_ff,
                params.mc_pitchrate_ff,
                params.mc_yawrate_ff,
            ),
            lim_int: v(
                params.mc_rr_int_lim,
                params.mc_pr_int_lim,
                params.mc_yr_int_lim,
            ),
            dt_s,
            integral: Vector3::zeros(),
            saturation: Saturation::default(),
            accel_filter: LowPass2::new(params.imu_dgyro_cutoff, dt_s),
            prev_rates: None,
        }
    }

    /// Clears the integrator, the D-term filter and the saturation flags.
    pub fn reset(&mut self) {
        self.integral = Vector3::zeros();
        self.saturation = Saturation::default();
        self.accel_filter.reset();
        self.prev_rates = None;
    }

    /// The integrator, normalised torque.
    pub fn integrator(&self) -> Vector3<f64> {
        self.integral
    }

    /// What the mixer could not deliver on the last tick.
    pub fn set_saturation(&mut self, saturation: Saturation) {
        self.saturation = saturation;
    }

    /// One tick: the normalised torque for measured `rates` and setpoint `rates_sp` (FRD rad/s).
    pub fn update(
        &mut self,
        rates: &Vector3<f64>,
        rates_sp: &Vector3<f64>,
        landed: bool,
    ) -> Vector3<f64> {
        let raw_accel = match self.prev_rates {
            Some(prev) => (rates - prev) / self.dt_s,
            None => Vector3::zeros(),
        };
        self.prev_rates = Some(*rates);
        let accel = self.accel_filter.update(raw_accel);

        let err = rates_sp - rates;
        let torque = self.gain_p.component_mul(&err) + self.integral
            - self.gain_d.component_mul(&accel)
            + self.gain_ff.component_mul(rates_sp);

        if !landed {
            for i in 0..3 {
                let mut e = err[i];
                if self.saturation.positive[i] {
                    e = e.min(0.0);
                }
                if self.saturation.negative[i] {
                    e = e.max(0.0);
                }
                let f = e / I_FACTOR_RATE;
                let i_factor = (1.0 - f * f).max(0.0);
                let next = self.integral[i] + i_factor * self.gain_i[i] * e * self.dt_s;
                if next.is_finite() {
                    // max/min rather than clamp: never panics, even on hand-built limits.
                    self.integral[i] = next.max(-self.lim_int[i]).min(self.lim_int[i]);
                }
            }
        }
        torque
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proportional_and_feed_forward_terms() {
        let p = ControlParams {
            mc_yawrate_ff: 0.5,
            ..ControlParams::default()
        };
        let mut rc = RateControl::new(&p, 1e-3);
        let torque = rc.update(&Vector3::zeros(), &Vector3::new(1.0, -2.0, 0.5), false);
        assert!((torque.x - 0.15).abs() < 1e-12);
        assert!((torque.y + 0.30).abs() < 1e-12);
        assert!((torque.z - (0.2 * 0.5 + 0.5 * 0.5)).abs() < 1e-12);
    }

    #[test]
    fn integrator_is_limited_frozen_when_landed_and_stops_at_saturation() {
        let mut rc = RateControl::new(&ControlParams::default(), 1e-3);
        let sp = Vector3::new(1.0, 1.0, 1.0);
        for _ in 0..100 {
            rc.update(&Vector3::zeros(), &sp, true);
        }
        assert_eq!(rc.integrator(), Vector3::zeros());
        for _ in 0..100_000 {
            rc.update(&Vector3::zeros(), &sp, false);
        }
        assert!((rc.integrator() - Vector3::repeat(0.3)).norm() < 1e-12);
        rc.reset();
        rc.set_saturation(Saturation {
            positive: [true, false, false],
            negative: [false; 3],
        });
        rc.update(&Vector3::zeros(), &sp, false);
        let int = rc.integrator();
        assert_eq!(int.x, 0.0);
        assert!(int.y > 0.0 && int.z > 0.0);
    }
}
