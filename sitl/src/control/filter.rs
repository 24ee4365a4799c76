//! The two discrete low-pass filters the cascade uses on derivatives, for three axes at once.
//!
//! - [`LowPass1`]: first order, `y += a (x - y)` with `a = dt / (dt + 1 / (2 pi f_c))`; PX4's
//!   `AlphaFilter`, used on the velocity derivative (`MPC_VELD_LP`).
//! - [`LowPass2`]: second-order Butterworth by the bilinear transform in direct form II, PX4's
//!   `LowPassFilter2p`, used on the angular acceleration (`IMU_DGYRO_CUTOFF`).
//!
//! A cutoff of `0`, or one at or above the Nyquist frequency `1 / (2 dt)`, disables the filter
//! (output = input), as in PX4.

use std::f64::consts::PI;

use nalgebra::Vector3;

/// First-order low-pass on a 3-vector; the first sample initialises it.
#[derive(Debug, Clone)]
pub(crate) struct LowPass1 {
    alpha: f64,
    y: Option<Vector3<f64>>,
}

impl LowPass1 {
    pub(crate) fn new(cutoff_hz: f64, dt_s: f64) -> Self {
        let alpha = if cutoff_hz > 0.0 && cutoff_hz < 0.5 / dt_s {
            dt_s / (dt_s + 1.0 / (2.0 * PI * cutoff_hz))
        } else {
            1.0
        };
        Self { alpha, y: None }
    }

    pub(crate) fn update(&mut self, x: Vector3<f64>) -> Vector3<f64> {
        let y = match self.y {
            Some(y) => y + (x - y) * self.alpha,
            None => x,
        };
        self.y = Some(y);
        y
    }

    pub(crate) fn reset(&mut self) {
        self.y = None;
    }
}

/// Second-order Butterworth low-pass on a 3-vector; the first sample initialises it to steady
/// state at that value.
#[derive(Debug, Clone)]
pub(crate) struct LowPass2 {
    /// `None` when disabled.
    coeffs: Option<[f64; 5]>,
    d1: Vector3<f64>,
    d2: Vector3<f64>,
    initialised: bool,
}

impl LowPass2 {
    pub(crate) fn new(cutoff_hz: f64, dt_s: f64) -> Self {
        let sample_hz = 1.0 / dt_s;
        let coeffs = (cutoff_hz > 0.0 && cutoff_hz < 0.5 * sample_hz).then(|| {
            let ohm = (PI * cutoff_hz / sample_hz).tan();
            let k = 2.0 * (PI / 4.0).cos() * ohm;
            let c = 1.0 + k + ohm * ohm;
            let b0 = ohm * ohm / c;
            [
                b0,
                2.0 * b0,
                b0,
                2.0 * (ohm * ohm - 1.0) / c,
                (1.0 - k + ohm * ohm) / c,
            ]
        });
        Self {
            coeffs,
            d1: Vector3::zeros(),
            d2: Vector3::zeros(),
            initialised: false,
        }
    }

    pub(crate) fn update(&mut self, x: Vector3<f64>) -> Vector3<f64> {
        let Some([b0, b1, b2, a1, a2]) = self.coeffs else {
            return x;
        };
        if !self.initialised {
            // Steady state at x: d = x / (b0 + b1 + b2).
            let d = x / (b0 + b1 + b2);
            self.d1 = d;
            self.d2 = d;
            self.initialised = true;
        }
        let d0 = x - self.d1 * a1 - self.d2 * a2;
        let y = d0 * b0 + self.d1 * b1 + self.d2 * b2;
        self.d2 = self.d1;
        self.d1 = d0;
        y
    }

    pub(crate) fn reset(&mut self) {
        self.initialised = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_filters_pass_a_constant_and_attenuate_fast_noise() {
        let dt = 1e-3;
        let mut f1 = LowPass1::new(5.0, dt);
        let mut f2 = LowPass2::new(20.0, dt);
        let c = Vector3::new(1.0, -2.0, 3.0);
        for _ in 0..100 {
            assert!((f1.update(c) - c).norm() < 1e-12);
            assert!((f2.update(c) - c).norm() < 1e-9);
        }
        // A 250 Hz square wave (alternating every 2 samples) is attenuated strongly at 20 Hz.
        let mut f2 = LowPass2::new(20.0, dt);
        let mut peak = 0.0_f64;
        for i in 0..2000 {
            let x = if (i / 2) % 2 == 0 { 1.0 } else { -1.0 };
            let y = f2.update(Vector3::repeat(x));
            if i > 500 {
                peak = peak.max(y.x.abs());
            }
        }
        assert!(peak < 0.05, "peak {peak}");
    }

    #[test]
    fn cutoff_zero_or_above_nyquist_passes_through() {
        for cutoff in [0.0, 500.0, 1e4] {
            let mut f1 = LowPass1::new(cutoff, 1e-3);
            let mut f2 = LowPass2::new(cutoff, 1e-3);
            let _ = (f1.update(Vector3::zeros()), f2.update(Vector3::zeros()));
            let x = Vector3::new(4.0, 5.0, 6.0);
            assert_eq!(f1.update(x), x);
            assert_eq!(f2.update(x), x);
        }
    }
}
