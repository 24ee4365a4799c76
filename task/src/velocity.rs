//! The horizontal velocity law every vehicle model here shares: how a velocity follows a
//! velocity setpoint under an acceleration bound, integrated exactly over a time step. The
//! lab's kinematic world (`world::motion`) moves its vehicles with it, and the onboard's
//! reference trajectory (`onboard::tracking`) is the same motion, so a deployed vehicle is asked
//! to fly the path the policy was trained on. Pure maths, no state.
//!
//! With `gain == 0` the velocity moves at the bound `accel` straight to the setpoint and holds
//! it; with `gain = k > 0` it is a first-order loop under that bound (acceleration
//! `k (v_sp - v)` capped at `accel`), as PX4's velocity P controller is.

/// Velocity and displacement after `dt` of tracking `target` from `v` at acceleration `accel`,
/// exactly: with `gain == 0` full acceleration along `target - v` until it is reached, then
/// cruise; with `gain > 0` the acceleration is `gain * (target - v)` capped at `accel`.
///
/// Always inlined: it is the innermost call of every vehicle's step, and inlined its result
/// stays in registers instead of going through memory.
#[inline(always)]
pub fn exact_step(
    v: [f64; 2],
    target: [f64; 2],
    accel: f64,
    gain: f64,
    dt: f64,
) -> ([f64; 2], [f64; 2]) {
    let dv = [target[0] - v[0], target[1] - v[1]];
    // Plain sqrt rather than hypot: speeds are far from overflow, and this is the hottest
    // function of a lab run.
    let norm2 = dv[0] * dv[0] + dv[1] * dv[1];
    if gain > 0.0 {
        return first_order_step(v, target, dv, norm2, accel, gain, dt);
    }
    let max_dv = accel * dt;
    if norm2 <= max_dv * max_dv {
        // Reached after tau = |dv| / a, then held.
        let tau = if norm2 > 0.0 {
            norm2.sqrt() / accel
        } else {
            0.0
        };
        let travel = |axis: usize| 0.5 * (v[axis] + target[axis]) * tau + target[axis] * (dt - tau);
        (target, [travel(0), travel(1)])
    } else {
        // Full acceleration throughout: the trapezoid is exact.
        let k = max_dv / norm2.sqrt();
        let v_new = [v[0] + dv[0] * k, v[1] + dv[1] * k];
        let travel = |axis: usize| 0.5 * (v[axis] + v_new[axis]) * dt;
        (v_new, [travel(0), travel(1)])
    }
}

/// [`exact_step`] of the first-order loop: the error `e = target - v` (`dv`, `|dv|^2 = norm2`)
/// shrinks at `accel` along itself while `|e| > accel / gain` (the trapezoid), then as
/// `e exp(-gain t)`, whose displacement is `target t - e (1 - exp(-gain t)) / gain`.
#[inline]
fn first_order_step(
    v: [f64; 2],
    target: [f64; 2],
    dv: [f64; 2],
    norm2: f64,
    accel: f64,
    gain: f64,
    dt: f64,
) -> ([f64; 2], [f64; 2]) {
    let knee = accel / gain;
    let mut travel = [0.0; 2];
    let mut left = dt;
    let mut err = dv;
    if norm2 > knee * knee {
        let norm = norm2.sqrt();
        // Time at the bound until the error is down to the knee.
        let t1 = (norm - knee) / accel;
        let t = t1.min(dt);
        let k = (accel * t) / norm;
        let v1 = [v[0] + dv[0] * k, v[1] + dv[1] * k];
        travel = [0.5 * (v[0] + v1[0]) * t, 0.5 * (v[1] + v1[1]) * t];
        if t1 >= dt {
            return (v1, travel);
        }
        left = dt - t1;
        err = [target[0] - v1[0], target[1] - v1[1]];
    }
    let decay = (-gain * left).exp();
    let lag = (1.0 - decay) / gain;
    let v_new = [target[0] - err[0] * decay, target[1] - err[1] * decay];
    let moved = |axis: usize| travel[axis] + target[axis] * left - err[axis] * lag;
    (v_new, [moved(0), moved(1)])
}

/// The acceleration of the same law at the instant the velocity is `v` and the setpoint
/// `target`, m/s^2 (zero once the setpoint is reached).
#[inline]
pub fn acceleration(v: [f64; 2], target: [f64; 2], accel: f64, gain: f64) -> [f64; 2] {
    let dv = [target[0] - v[0], target[1] - v[1]];
    let norm = dv[0].hypot(dv[1]);
    if norm <= 0.0 || !norm.is_finite() {
        return [0.0; 2];
    }
    let magnitude = if gain > 0.0 {
        (gain * norm).min(accel)
    } else {
        accel
    };
    [dv[0] / norm * magnitude, dv[1] / norm * magnitude]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bounded_step_ramps_then_cruises_and_travels_the_trapezoid() {
        // 0 -> 5 m/s at 3 m/s^2: reached after 5/3 s; over 2 s it travels 25/6 + 5/3 m.
        let (v, d) = exact_step([0.0, 0.0], [5.0, 0.0], 3.0, 0.0, 2.0);
        assert_eq!(v, [5.0, 0.0]);
        let expected = 0.5 * 5.0 * (5.0 / 3.0) + 5.0 * (2.0 - 5.0 / 3.0);
        assert!((d[0] - expected).abs() < 1e-12 && d[1] == 0.0, "{d:?}");
        // still ramping after 1 s
        let (v, d) = exact_step([0.0, 0.0], [0.0, -5.0], 3.0, 0.0, 1.0);
        assert!((v[1] + 3.0).abs() < 1e-12 && (d[1] + 1.5).abs() < 1e-12);
    }

    #[test]
    fn the_acceleration_is_the_bound_until_the_knee_and_zero_at_the_setpoint() {
        assert_eq!(acceleration([0.0, 0.0], [0.0, 5.0], 3.0, 0.0), [0.0, 3.0]);
        assert_eq!(acceleration([1.0, 1.0], [1.0, 1.0], 3.0, 0.0), [0.0, 0.0]);
        // first order at gain 2 under 9.8: 2 x 3 = 6 m/s^2 for a 3 m/s error
        let a = acceleration([0.0, 0.0], [-3.0, 0.0], 9.8, 2.0);
        assert!((a[0] + 6.0).abs() < 1e-12 && a[1] == 0.0);
        // it is the derivative of the exact step's velocity
        let h = 1e-6;
        let (v, _) = exact_step([0.0, 0.0], [-3.0, 0.0], 9.8, 2.0, h);
        assert!(((v[0] / h) - a[0]).abs() < 1e-4);
    }
}
