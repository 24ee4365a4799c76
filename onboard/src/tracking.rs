//! The reference trajectory a deployed vehicle is asked to fly (`[flight] setpoints =
//! "trajectory"`). Pure.
//!
//! The policy was trained in the lab's kinematic world, where a velocity request is followed
//! by [`task::velocity::exact_step`]: the velocity moves at a bounded acceleration to the
//! request and the position integrates it. A quadrotor handed the bare velocity follows it
//! with the lag of its own loops (first order, about 0.75 s for sitl's vehicles), so each move
//! falls short of the one the policy planned and the cells it reaches drift from the plan.
//! [`Reference`] runs the lab's law itself, from the latest request, on the autopilot's clock,
//! and the runtime sends its position, velocity and acceleration as one trajectory setpoint
//! (SET_POSITION_TARGET_LOCAL_NED with position, velocity and acceleration used, as PX4's
//! offboard mode tracks a trajectory: the acceleration and velocity are feed-forward, the
//! position error is closed by the autopilot's position loop).
//!
//! The reference starts from the vehicle's measured position and velocity, and starts again
//! from them whenever the vehicle is further than `reset_distance_m` from it (an obstacle, a
//! gust, a hold), whenever the autopilot's clock jumps back or stalls for more than
//! [`MAX_GAP`], and whenever the runtime holds ([`Reference::clear`]). It does not start again at
//! each decision: a vehicle that lags it catches up over the next steps, where a reference
//! started from the lagging vehicle at every step would leave each move short by that lag.
//! Its position stays `fence_inset_m` inside the fence: towards the fence its target velocity is
//! capped at `sqrt(2 b d)` (`d` the distance left, `b` the safety's braking acceleration, as
//! [`crate::safety`] caps a request), and on the fence its outward velocity is dropped. A vehicle
//! tracking a point on the fence itself would be across it half the time; one tracking a
//! reference that stops at the fence at once would overshoot it by its braking distance.

use std::time::Duration;

use serde::Deserialize;
use settings::{InvalidValue, Validate, check_range};
use task::velocity;

/// A gap in the autopilot's clock longer than this restarts the reference from the measurement.
pub const MAX_GAP: Duration = Duration::from_secs(2);

/// `[flight.trajectory]` of `config/onboard.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawTrajectoryConfig {
    /// Acceleration bound of the reference, m/s^2, 0.1..=20 (default 3: the lab world's
    /// `[world.kinematics] max_accel_m_s2`).
    pub max_accel_m_s2: f64,
    /// First-order gain of the reference's velocity, 1/s, 0..=100 (default 0: the bound alone,
    /// the lab world's `velocity_gain_per_s`).
    pub velocity_gain_per_s: f64,
    /// Distance from the reference at which it restarts from the measured state, m, 0.1..=100
    /// (default 5, one cell).
    pub reset_distance_m: f64,
    /// How far inside the fence the reference stays, m, 0..=100 (default 1: a vehicle tracking a
    /// point on the fence would cross it half the time).
    pub fence_inset_m: f64,
}

impl Default for RawTrajectoryConfig {
    fn default() -> Self {
        Self {
            max_accel_m_s2: 3.0,
            velocity_gain_per_s: 0.0,
            reset_distance_m: 5.0,
            fence_inset_m: 1.0,
        }
    }
}

/// Validated `[flight.trajectory]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryParams {
    /// Acceleration bound, m/s^2.
    pub max_accel_m_s2: f64,
    /// First-order gain, 1/s (0: the bound alone).
    pub velocity_gain_per_s: f64,
    /// Restart distance, m.
    pub reset_distance_m: f64,
    /// Inset of the reference's fence, m.
    pub fence_inset_m: f64,
}

impl Validate for RawTrajectoryConfig {
    type Valid = TrajectoryParams;

    fn validate(self) -> Result<TrajectoryParams, InvalidValue> {
        Ok(TrajectoryParams {
            max_accel_m_s2: check_range("max_accel_m_s2", self.max_accel_m_s2, 0.1..=20.0)?,
            velocity_gain_per_s: check_range(
                "velocity_gain_per_s",
                self.velocity_gain_per_s,
                0.0..=100.0,
            )?,
            reset_distance_m: check_range("reset_distance_m", self.reset_distance_m, 0.1..=100.0)?,
            fence_inset_m: check_range("fence_inset_m", self.fence_inset_m, 0.0..=100.0)?,
        })
    }
}

/// One point of the reference: what the trajectory setpoint carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryPoint {
    /// North, east position, m.
    pub position_ne_m: [f64; 2],
    /// North, east velocity, m/s.
    pub velocity_ne_m_s: [f64; 2],
    /// North, east acceleration, m/s^2.
    pub acceleration_ne_m_s2: [f64; 2],
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    position_ne_m: [f64; 2],
    velocity_ne_m_s: [f64; 2],
    at: Duration,
}

/// The reference trajectory (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    params: TrajectoryParams,
    /// Fence rectangle (north min, north max, east min, east max), m, inset.
    fence: [f64; 4],
    /// Braking acceleration towards the fence, m/s^2.
    brake_accel_m_s2: f64,
    target_ne_m_s: [f64; 2],
    state: Option<State>,
    restarts: u64,
}

impl Reference {
    /// A reference with no state yet, kept `fence_inset_m` inside `fence` (north min, north
    /// max, east min, east max, m; at most to its centre line), braking towards it at
    /// `brake_accel_m_s2`.
    pub fn new(params: TrajectoryParams, fence: [f64; 4], brake_accel_m_s2: f64) -> Self {
        let [n0, n1, e0, e1] = fence;
        let inset_n = params.fence_inset_m.min((n1 - n0) / 2.0);
        let inset_e = params.fence_inset_m.min((e1 - e0) / 2.0);
        Self {
            params,
            fence: [n0 + inset_n, n1 - inset_n, e0 + inset_e, e1 - inset_e],
            brake_accel_m_s2: brake_accel_m_s2.max(0.0),
            target_ne_m_s: [0.0; 2],
            state: None,
            restarts: 0,
        }
    }

    /// The velocity the reference follows from now on, m/s (non-finite components count as 0).
    pub fn set_target(&mut self, target_ne_m_s: [f64; 2]) {
        self.target_ne_m_s = target_ne_m_s.map(|v| if v.is_finite() { v } else { 0.0 });
    }

    /// Forgets the state: the next [`Self::advance`] starts from the measurement.
    pub fn clear(&mut self) {
        self.state = None;
    }

    /// Times the reference started again from the measurement (the first start included).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// The reference at autopilot time `at`, advanced from its last time along the target;
    /// `measured_*` is the vehicle's state then (the start, and the restart check).
    pub fn advance(
        &mut self,
        at: Duration,
        measured_position_ne_m: [f64; 2],
        measured_velocity_ne_m_s: [f64; 2],
    ) -> TrajectoryPoint {
        let finite = |v: [f64; 2]| v.iter().all(|x| x.is_finite());
        let fresh = State {
            position_ne_m: measured_position_ne_m,
            velocity_ne_m_s: if finite(measured_velocity_ne_m_s) {
                measured_velocity_ne_m_s
            } else {
                [0.0; 2]
            },
            at,
        };
        let mut state = match self.state {
            Some(s) if at >= s.at && at - s.at <= MAX_GAP => {
                let dt = (at - s.at).as_secs_f64();
                let (v, travel) = velocity::exact_step(
                    s.velocity_ne_m_s,
                    self.fenced_target(&s.position_ne_m),
                    self.params.max_accel_m_s2,
                    self.params.velocity_gain_per_s,
                    dt,
                );
                State {
                    position_ne_m: [
                        s.position_ne_m[0] + travel[0],
                        s.position_ne_m[1] + travel[1],
                    ],
                    velocity_ne_m_s: v,
                    at,
                }
            }
            _ => {
                self.restarts += 1;
                fresh
            }
        };
        let [dn, de] = [
            state.position_ne_m[0] - measured_position_ne_m[0],
            state.position_ne_m[1] - measured_position_ne_m[1],
        ];
        let far = dn.hypot(de) > self.params.reset_distance_m;
        if (far || !finite(state.position_ne_m)) && finite(measured_position_ne_m) {
            self.restarts += 1;
            state = fresh;
        }
        self.fence_in(&mut state);
        self.state = Some(state);
        let target = self.fenced_target(&state.position_ne_m);
        TrajectoryPoint {
            position_ne_m: state.position_ne_m,
            velocity_ne_m_s: state.velocity_ne_m_s,
            acceleration_ne_m_s2: velocity::acceleration(
                state.velocity_ne_m_s,
                target,
                self.params.max_accel_m_s2,
                self.params.velocity_gain_per_s,
            ),
        }
    }

    /// A position past the fence is put back on it and its outward velocity dropped.
    fn fence_in(&self, state: &mut State) {
        let [n0, n1, e0, e1] = self.fence;
        for (axis, (lo, hi)) in [(n0, n1), (e0, e1)].into_iter().enumerate() {
            let p = &mut state.position_ne_m[axis];
            let v = &mut state.velocity_ne_m_s[axis];
            if *p <= lo {
                *p = lo;
                *v = v.max(0.0);
            } else if *p >= hi {
                *p = hi;
                *v = v.min(0.0);
            }
        }
    }

    /// The target at `position_ne_m`: towards the fence each component at most `sqrt(2 b d)`
    /// (so none outward on it).
    fn fenced_target(&self, position_ne_m: &[f64; 2]) -> [f64; 2] {
        let [n0, n1, e0, e1] = self.fence;
        let mut v = self.target_ne_m_s;
        for (axis, (lo, hi)) in [(n0, n1), (e0, e1)].into_iter().enumerate() {
            let x = position_ne_m[axis];
            let left = if v[axis] > 0.0 { hi - x } else { x - lo };
            let cap = (2.0 * self.brake_accel_m_s2 * left.max(0.0)).sqrt();
            if v[axis].abs() > cap {
                v[axis] = v[axis].signum() * cap;
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> TrajectoryParams {
        RawTrajectoryConfig::default().validate().unwrap()
    }

    const FENCE: [f64; 4] = [0.0, 100.0, 0.0, 100.0];

    fn ms(t: u64) -> Duration {
        Duration::from_millis(t)
    }

    #[test]
    fn the_reference_flies_the_lab_worlds_law_from_the_measured_start() {
        let mut r = Reference::new(params(), FENCE, 2.0);
        r.set_target([5.0, 0.0]);
        let start = r.advance(ms(1000), [50.0, 50.0], [0.0, 0.0]);
        assert_eq!(start.position_ne_m, [50.0, 50.0]);
        assert_eq!(start.acceleration_ne_m_s2, [3.0, 0.0]);
        // the vehicle keeps up exactly: after 2 s the lab world has moved 25/6 + 5/3 m
        let mut last = start;
        for t in (1050..=3000).step_by(50) {
            last = r.advance(ms(t), last.position_ne_m, last.velocity_ne_m_s);
        }
        let (v, d) = velocity::exact_step([0.0, 0.0], [5.0, 0.0], 3.0, 0.0, 2.0);
        assert!((last.position_ne_m[0] - 50.0 - d[0]).abs() < 1e-9);
        assert_eq!(last.velocity_ne_m_s, v);
        assert_eq!(last.acceleration_ne_m_s2, [0.0, 0.0], "cruising");
        assert_eq!(r.restarts(), 1);
    }

    #[test]
    fn a_lagging_vehicle_is_led_and_a_lost_one_restarts_the_reference() {
        let mut r = Reference::new(params(), FENCE, 2.0);
        r.set_target([0.0, 5.0]);
        r.advance(ms(0), [50.0, 50.0], [0.0, 0.0]);
        // the vehicle has not moved at all after 1 s: the reference is 1.5 m ahead
        let p = r.advance(ms(1000), [50.0, 50.0], [0.0, 0.0]);
        assert!((p.position_ne_m[1] - 51.5).abs() < 1e-12);
        assert_eq!(r.restarts(), 1);
        // further than reset_distance_m: restart at the measurement
        let p = r.advance(ms(1100), [42.0, 50.0], [0.0, 1.0]);
        assert_eq!(p.position_ne_m, [42.0, 50.0]);
        assert_eq!(p.velocity_ne_m_s, [0.0, 1.0]);
        assert_eq!(r.restarts(), 2);
        // the clock going back, or a long gap, restarts it too
        r.advance(ms(900), [42.0, 50.0], [0.0, 0.0]);
        assert_eq!(r.restarts(), 3);
        r.advance(ms(900) + MAX_GAP + ms(1), [42.0, 50.0], [0.0, 0.0]);
        assert_eq!(r.restarts(), 4);
        // and so does a hold
        r.clear();
        r.advance(ms(5000), [10.0, 10.0], [0.0, 0.0]);
        assert_eq!(r.restarts(), 5);
    }

    #[test]
    fn the_reference_stays_inside_the_fence_and_bad_input_does_not_poison_it() {
        let mut r = Reference::new(params(), FENCE, 2.0);
        r.set_target([-5.0, 0.0]);
        let mut p = r.advance(ms(0), [3.0, 50.0], [-5.0, 0.0]);
        for t in (100..=1000).step_by(100) {
            p = r.advance(ms(t), p.position_ne_m, p.velocity_ne_m_s);
        }
        assert!(
            (p.position_ne_m[0] - 1.0).abs() < 1e-9,
            "fence_inset_m inside: {p:?}"
        );
        assert_eq!(p.velocity_ne_m_s[0], 0.0);
        assert_eq!(p.acceleration_ne_m_s2, [0.0, 0.0], "no push into the fence");
        r.set_target([f64::NAN, 2.0]);
        let q = r.advance(ms(1100), p.position_ne_m, [f64::NAN, 0.0]);
        assert!(
            q.position_ne_m
                .iter()
                .chain(&q.velocity_ne_m_s)
                .all(|x| x.is_finite())
        );
        assert!(q.acceleration_ne_m_s2.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn towards_the_fence_the_reference_brakes_in_time() {
        // 5 m/s at the east fence's inset edge (99 m) from 80 m: it slows down on the way, at
        // the braking acceleration, and never passes the edge.
        let mut r = Reference::new(params(), FENCE, 2.0);
        r.set_target([0.0, 5.0]);
        let mut p = r.advance(ms(0), [50.0, 80.0], [0.0, 5.0]);
        let mut fastest_near = 0.0_f64;
        for t in (20..=20_000).step_by(20) {
            p = r.advance(ms(t), p.position_ne_m, p.velocity_ne_m_s);
            assert!(p.position_ne_m[1] <= 99.0 + 1e-9, "{p:?}");
            if p.position_ne_m[1] > 98.0 {
                fastest_near = fastest_near.max(p.velocity_ne_m_s[1]);
            }
        }
        assert!(p.position_ne_m[1] > 98.5, "it gets close: {p:?}");
        assert!(fastest_near < 2.5, "slow near the fence: {fastest_near}");
    }

    #[test]
    fn the_config_checks_its_ranges() {
        let bad = RawTrajectoryConfig {
            max_accel_m_s2: 0.0,
            ..RawTrajectoryConfig::default()
        };
        assert!(bad.validate().is_err());
        let bad = RawTrajectoryConfig {
            reset_distance_m: f64::NAN,
            ..RawTrajectoryConfig::default()
        };
        assert!(bad.validate().is_err());
    }
}
