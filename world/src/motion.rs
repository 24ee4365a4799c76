//! The kinematic motion model: how a vehicle follows a velocity setpoint for one decision
//! period, under the same limits the quadrotor physics has (speed, yaw rate, acceleration).
//!
//! Per decision period of `T` seconds, in `substeps` equal sub-steps of `dt = T / substeps`:
//!
//! 1. The setpoint is sanitised once: a non-finite component counts as 0, the horizontal
//!    velocity is capped at `max_speed_m_s` (norm), the yaw rate clamped to
//!    `±max_yaw_rate_rad_s`.
//! 2. Velocity tracks the setpoint under the acceleration bound `a = max_accel_m_s2`, on the
//!    straight line towards `v_sp`. With `velocity_gain_per_s = 0` (the default) it moves at
//!    `a` until it gets there, then holds it. With a gain `k > 0` it is a first-order velocity
//!    loop under that bound, as PX4's velocity P controller is: the acceleration is
//!    `k (v_sp - v)`, capped at `a` (so at `a` while `|v_sp - v| > a / k`, then the error
//!    decays as `exp(-k t)`). Either way each component moves monotonically towards `v_sp`,
//!    so from any speed within the limit it stays within it.
//! 3. Position is integrated exactly within each sub-step (full acceleration: the trapezoid;
//!    the sub-step in which `v_sp` is reached: acceleration for `tau = |v_sp - v| / a`, then
//!    cruise; the exponential phase: `v_sp t - e (1 - exp(-k t)) / k` for the error `e`). The
//!    sub-steps are thus not an approximation of the motion; they are how often the geofence
//!    acts.
//! 4. The area's edge is a geofence, checked at the end of each sub-step (once no edge can be
//!    reached in the rest of the period, the rest is one exact step, which is the same motion): a position past it is
//!    put back on it and the velocity component pointing out is zeroed (an instant stop, the
//!    one place the acceleration bound does not hold). While the vehicle is on the edge the
//!    outward part of its setpoint is dropped, so it slides along the edge rather than pressing
//!    into it. Leaving the area is not a collision.
//! 5. Heading integrates the (constant) yaw rate over the period (first order: the yaw rate is
//!    reached at once) and is wrapped to `(-pi, pi]`.
//!
//! The collision and exploration rules only look at the poses at the end of the period, so
//! the path in between matters only through the geofence.

use std::f64::consts::{PI, TAU};
use std::time::Duration;

use task::action::VelocitySetpoint;
use task::grid::GridSpec;
use task::velocity::exact_step;

use super::config::KinematicLimits;

/// One vehicle's horizontal state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Position, local NED `[north_m, east_m]`.
    pub position_ne_m: [f64; 2],
    /// Velocity, `[v_north_m_s, v_east_m_s]`.
    pub velocity_ne_m_s: [f64; 2],
    /// Heading, rad from north, clockwise positive, in `(-pi, pi]`.
    pub heading_rad: f64,
    /// The horizontal setpoint the vehicle tracks until a new one takes effect (after
    /// `actuation_delay_s`), `[v_north_m_s, v_east_m_s]`.
    pub commanded_ne_m_s: [f64; 2],
}

impl VehicleState {
    /// At rest at `position_ne_m`, heading `heading_rad`.
    pub fn at_rest(position_ne_m: [f64; 2], heading_rad: f64) -> Self {
        Self {
            position_ne_m,
            velocity_ne_m_s: [0.0; 2],
            heading_rad: wrap_pi(heading_rad),
            commanded_ne_m_s: [0.0; 2],
        }
    }

    /// Horizontal speed, m/s.
    pub fn speed_m_s(&self) -> f64 {
        self.velocity_ne_m_s[0].hypot(self.velocity_ne_m_s[1])
    }
}

/// `x` wrapped to `(-pi, pi]`.
#[inline]
pub fn wrap_pi(x: f64) -> f64 {
    if x > -PI && x <= PI {
        return x;
    }
    let y = x.rem_euclid(TAU);
    if y > PI { y - TAU } else { y }
}

/// The kinematic model for one area and one set of limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicModel {
    limits: KinematicLimits,
    dt_s: f64,
    /// Sub-steps at the start of a period that still track the previous setpoint.
    delay_substeps: u32,
    extent_m: [f64; 2],
}

impl KinematicModel {
    /// The model advancing `period` per call in `limits.substeps` sub-steps inside `spec`'s area.
    pub fn new(limits: KinematicLimits, period: Duration, spec: &GridSpec) -> Self {
        let substeps = limits.substeps.max(1);
        let dt_s = period.as_secs_f64() / f64::from(substeps);
        let delay = (limits.actuation_delay_s.max(0.0) / dt_s).round();
        Self {
            limits: KinematicLimits { substeps, ..limits },
            dt_s,
            delay_substeps: if delay.is_finite() {
                (delay as u32).min(substeps)
            } else {
                0
            },
            extent_m: [spec.north_extent_m(), spec.east_extent_m()],
        }
    }

    /// The limits.
    pub fn limits(&self) -> &KinematicLimits {
        &self.limits
    }

    /// Sub-step length, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The setpoint as the vehicle will track it (step 1 of the module docs).
    pub fn sanitize(&self, setpoint: &VelocitySetpoint) -> VelocitySetpoint {
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let (mut vn, mut ve) = (finite(setpoint.v_north_m_s), finite(setpoint.v_east_m_s));
        let speed2 = vn * vn + ve * ve;
        let max = self.limits.max_speed_m_s;
        if speed2 > max * max {
            let k = max / speed2.sqrt();
            vn *= k;
            ve *= k;
        }
        let yaw_max = self.limits.max_yaw_rate_rad_s;
        VelocitySetpoint {
            v_north_m_s: vn,
            v_east_m_s: ve,
            yaw_rate_rad_s: finite(setpoint.yaw_rate_rad_s).clamp(-yaw_max, yaw_max),
        }
    }

    /// Advances `state` by one decision period following `setpoint` (after the actuation
    /// delay, which still tracks the previous one).
    ///
    /// Inlined, with the common case of [`Self::track`] (no edge within reach), so that a
    /// team's loop over its vehicles is short enough for one vehicle's square root and
    /// division to overlap the next one's.
    #[inline]
    pub fn advance(&self, state: &mut VehicleState, setpoint: &VelocitySetpoint) {
        let sp = self.sanitize(setpoint);
        let target = [sp.v_north_m_s, sp.v_east_m_s];
        let period = self.dt_s * f64::from(self.limits.substeps);
        let delayed = self.delay_substeps;
        if delayed > 0 {
            self.track_previous(state, delayed);
        }
        self.track(state, target, self.limits.substeps - delayed);
        state.commanded_ne_m_s = target;
        // The yaw rate is constant over the period: one exact update.
        state.heading_rad = wrap_pi(state.heading_rad + sp.yaw_rate_rad_s * period);
    }

    /// `substeps` sub-steps tracking the horizontal velocity `target` (steps 2-4 of the module
    /// docs).
    ///
    /// The pose is tracked in locals and stored once at the end (per-axis stores read back as
    /// a pair in the next sub-step would stall on store forwarding).
    #[inline(always)]
    fn track(&self, state: &mut VehicleState, target: [f64; 2], substeps: u32) {
        // The first pass of `track_near_edges`' loop, inline: most periods end there.
        if substeps > 0 {
            let (p, v) = (state.position_ne_m, state.velocity_ne_m_s);
            let goal = self.edge_goal(p, target);
            let rest = self.dt_s * f64::from(substeps);
            if self.no_edge_within_reach(p, v, goal, rest) {
                let accel = self.limits.max_accel_m_s2.max(0.0);
                let gain = self.limits.velocity_gain_per_s.max(0.0);
                let (v_new, travel) = exact_step(v, goal, accel, gain, rest);
                state.position_ne_m = self.clamp([p[0] + travel[0], p[1] + travel[1]]);
                state.velocity_ne_m_s = v_new;
                return;
            }
        }
        self.track_near_edges(state, target, substeps);
    }

    /// The delay's sub-steps, still tracking the previous setpoint: out of line, so that
    /// [`Self::advance`] inlines [`Self::track`] once, for the new setpoint.
    #[inline(never)]
    fn track_previous(&self, state: &mut VehicleState, substeps: u32) {
        self.track(state, state.commanded_ne_m_s, substeps);
    }

    /// The setpoint with its outward part dropped at an edge (the vehicle slides along the
    /// geofence instead of pressing into it).
    #[inline(always)]
    fn edge_goal(&self, p: [f64; 2], target: [f64; 2]) -> [f64; 2] {
        let mut goal = target;
        for axis in 0..2 {
            if p[axis] <= 0.0 {
                goal[axis] = goal[axis].max(0.0);
            } else if p[axis] >= self.extent_m[axis] {
                goal[axis] = goal[axis].min(0.0);
            }
        }
        goal
    }

    /// Each velocity component moves monotonically from v to the goal, and the speed stays
    /// below max(|v|, |goal|). So an axis cannot meet an edge in the time left when it is
    /// further from it than speed * time, or when neither v nor the goal points at it. If no
    /// edge can be met, the rest of the period is one exact step (the same motion as the
    /// sub-steps it replaces).
    #[inline(always)]
    fn no_edge_within_reach(&self, p: [f64; 2], v: [f64; 2], goal: [f64; 2], rest: f64) -> bool {
        let speed2 = (v[0] * v[0] + v[1] * v[1]).max(goal[0] * goal[0] + goal[1] * goal[1]);
        let reach2 = speed2 * rest * rest;
        (0..2).all(|axis| {
            let (low, high) = (p[axis], self.extent_m[axis] - p[axis]);
            let low_ok = (low > 0.0 && low * low > reach2) || (v[axis] >= 0.0 && goal[axis] >= 0.0);
            let high_ok =
                (high > 0.0 && high * high > reach2) || (v[axis] <= 0.0 && goal[axis] <= 0.0);
            low_ok && high_ok
        })
    }

    /// [`Self::track`] of a vehicle an edge may stop: sub-step by sub-step until no edge is
    /// within reach, then one exact step for the rest.
    #[inline(never)]
    fn track_near_edges(&self, state: &mut VehicleState, target: [f64; 2], substeps: u32) {
        let accel = self.limits.max_accel_m_s2.max(0.0);
        let gain = self.limits.velocity_gain_per_s.max(0.0);
        let (mut p, mut v) = (state.position_ne_m, state.velocity_ne_m_s);
        let mut left = substeps;
        while left > 0 {
            let goal = self.edge_goal(p, target);
            let rest = self.dt_s * f64::from(left);
            if self.no_edge_within_reach(p, v, goal, rest) {
                let (v_new, travel) = exact_step(v, goal, accel, gain, rest);
                v = v_new;
                p = self.clamp([p[0] + travel[0], p[1] + travel[1]]);
                break;
            }
            let (mut v_new, travel) = exact_step(v, goal, accel, gain, self.dt_s);
            for axis in 0..2 {
                let q = p[axis] + travel[axis];
                let extent = self.extent_m[axis];
                p[axis] = if q < 0.0 {
                    v_new[axis] = v_new[axis].max(0.0);
                    0.0
                } else if q > extent {
                    v_new[axis] = v_new[axis].min(0.0);
                    extent
                } else {
                    q
                };
            }
            v = v_new;
            left -= 1;
        }
        state.position_ne_m = p;
        state.velocity_ne_m_s = v;
    }
}

impl KinematicModel {
    /// A position inside the closed area (guards the last bit of rounding on the exact step).
    #[inline]
    fn clamp(&self, p: [f64; 2]) -> [f64; 2] {
        [
            p[0].clamp(0.0, self.extent_m[0]),
            p[1].clamp(0.0, self.extent_m[1]),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> KinematicLimits {
        KinematicLimits {
            max_speed_m_s: 5.0,
            max_yaw_rate_rad_s: 1.0,
            max_accel_m_s2: 3.0,
            velocity_gain_per_s: 0.0,
            actuation_delay_s: 0.0,
            substeps: 10,
            collision_response: crate::CollisionResponse::Stop,
        }
    }

    /// PX4's velocity loop as sitl's quadrotor flies it: gain 1.8 under the tilt's 9.8 m/s^2.
    fn first_order() -> KinematicLimits {
        KinematicLimits {
            max_accel_m_s2: 9.8,
            velocity_gain_per_s: 1.8,
            ..limits()
        }
    }

    #[test]
    fn the_first_order_loop_matches_a_fine_integration_of_its_equation() {
        // dv/dt = k (v_sp - v) capped at a, dp/dt = v, integrated by Euler at 1 us against the
        // model's exact step, through both phases (a 10 m/s reversal starts above the knee).
        let limits = first_order();
        let m = KinematicModel::new(
            limits,
            Duration::from_secs(1),
            &GridSpec::new(200, 200, 5.0).unwrap(),
        );
        let mut exact = VehicleState::at_rest([500.0, 500.0], 0.0);
        let mut euler = exact;
        for target in [
            sp(5.0, 0.0, 0.0),
            sp(-5.0, 0.0, 0.0),
            sp(0.0, 5.0, 0.0),
            sp(3.0, -4.0, 0.0),
        ] {
            m.advance(&mut exact, &target);
            let goal = [target.v_north_m_s, target.v_east_m_s];
            let h = 1e-6;
            for _ in 0..1_000_000 {
                let v = euler.velocity_ne_m_s;
                let e = [goal[0] - v[0], goal[1] - v[1]];
                let norm = e[0].hypot(e[1]);
                let a = (limits.velocity_gain_per_s * norm).min(limits.max_accel_m_s2);
                let k = if norm > 0.0 { a / norm } else { 0.0 };
                for axis in 0..2 {
                    euler.position_ne_m[axis] += v[axis] * h;
                    euler.velocity_ne_m_s[axis] += e[axis] * k * h;
                }
            }
            for axis in 0..2 {
                assert!((exact.velocity_ne_m_s[axis] - euler.velocity_ne_m_s[axis]).abs() < 1e-4);
                assert!((exact.position_ne_m[axis] - euler.position_ne_m[axis]).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn a_delayed_setpoint_takes_effect_after_the_delay() {
        // 0.3 s of delay at 10 sub-steps of 0.1 s: each period tracks the previous setpoint for
        // 0.3 s, then the new one for 0.7 s, which is an undelayed 0.3 s period followed by a
        // 0.7 s one (the integration is exact, so the sub-step lengths do not matter).
        let limits = KinematicLimits {
            actuation_delay_s: 0.3,
            ..first_order()
        };
        let area = GridSpec::DEFAULT;
        let m = KinematicModel::new(limits, Duration::from_secs(1), &area);
        let early = KinematicModel::new(first_order(), Duration::from_secs_f64(0.3), &area);
        let late = KinematicModel::new(first_order(), Duration::from_secs_f64(0.7), &area);
        let mut s = VehicleState::at_rest([50.0, 50.0], 0.0);
        let mut want = s;
        let mut previous = sp(0.0, 0.0, 0.0);
        for target in [sp(0.0, 5.0, 0.0), sp(5.0, 0.0, 0.0), sp(-3.0, -4.0, 0.0)] {
            m.advance(&mut s, &target);
            early.advance(&mut want, &previous);
            late.advance(&mut want, &target);
            previous = target;
            for axis in 0..2 {
                assert!((s.velocity_ne_m_s[axis] - want.velocity_ne_m_s[axis]).abs() < 1e-9);
                assert!((s.position_ne_m[axis] - want.position_ne_m[axis]).abs() < 1e-9);
            }
            assert_eq!(s.commanded_ne_m_s, [target.v_north_m_s, target.v_east_m_s]);
        }
        // The first period of a vehicle at rest waits: 0.3 s without moving.
        let mut rest = VehicleState::at_rest([50.0, 50.0], 0.0);
        m.advance(&mut rest, &sp(0.0, 5.0, 0.0));
        let mut short = VehicleState::at_rest([50.0, 50.0], 0.0);
        late.advance(&mut short, &sp(0.0, 5.0, 0.0));
        assert!((rest.position_ne_m[1] - short.position_ne_m[1]).abs() < 1e-9);
    }

    #[test]
    fn below_the_knee_the_velocity_error_decays_exponentially() {
        let m = KinematicModel::new(first_order(), Duration::from_secs(1), &GridSpec::DEFAULT);
        // Error 5 m/s < 9.8 / 1.8: the exponential phase only; after 1 s e^-1.8 of it is left.
        let mut s = VehicleState::at_rest([50.0, 50.0], 0.0);
        m.advance(&mut s, &sp(5.0, 0.0, 0.0));
        let left = (-1.8f64).exp();
        assert!((s.velocity_ne_m_s[0] - 5.0 * (1.0 - left)).abs() < 1e-12);
        // Travel: 5 t - 5 (1 - e^-1.8) / 1.8.
        let travel = 5.0 - 5.0 * (1.0 - left) / 1.8;
        assert!((s.position_ne_m[0] - 50.0 - travel).abs() < 1e-12);
        assert_eq!(s.velocity_ne_m_s[1], 0.0);
        // Sub-steps do not change it either.
        let coarse = KinematicModel::new(
            KinematicLimits {
                substeps: 1,
                ..first_order()
            },
            Duration::from_secs(1),
            &GridSpec::DEFAULT,
        );
        let mut c = VehicleState::at_rest([50.0, 50.0], 0.0);
        coarse.advance(&mut c, &sp(5.0, 0.0, 0.0));
        assert!((c.position_ne_m[0] - s.position_ne_m[0]).abs() < 1e-9);
        assert!((c.velocity_ne_m_s[0] - s.velocity_ne_m_s[0]).abs() < 1e-9);
    }

    fn model() -> KinematicModel {
        KinematicModel::new(limits(), Duration::from_secs(1), &GridSpec::DEFAULT)
    }

    fn sp(vn: f64, ve: f64, yaw: f64) -> VelocitySetpoint {
        VelocitySetpoint {
            v_north_m_s: vn,
            v_east_m_s: ve,
            yaw_rate_rad_s: yaw,
        }
    }

    #[test]
    fn speed_never_exceeds_the_limit_and_acceleration_is_bounded() {
        // A one-sub-step model of 0.1 s, so every sub-step's dv is visible; a large area so the
        // geofence never interferes.
        let dt = model().dt_s();
        let one = KinematicModel::new(
            KinematicLimits {
                substeps: 1,
                ..limits()
            },
            Duration::from_secs_f64(dt),
            &GridSpec::new(200, 200, 5.0).unwrap(),
        );
        let mut s = VehicleState::at_rest([500.0, 500.0], 0.0);
        let setpoints = [
            sp(100.0, 100.0, 0.0),
            sp(-5.0, 0.0, 0.0),
            sp(0.0, 3.0, 0.0),
            sp(3.0, -4.0, 0.0),
        ];
        for (k, target) in setpoints.iter().cycle().take(40).enumerate() {
            for _ in 0..10 {
                let before = s.velocity_ne_m_s;
                one.advance(&mut s, target);
                let v = s.velocity_ne_m_s;
                let dv = (v[0] - before[0]).hypot(v[1] - before[1]);
                assert!(dv <= 3.0 * dt + 1e-12, "step {k}: dv {dv}");
                assert!(
                    s.speed_m_s() <= 5.0 + 1e-12,
                    "step {k}: speed {}",
                    s.speed_m_s()
                );
            }
        }
    }

    #[test]
    fn from_rest_the_velocity_ramps_then_holds() {
        let m = model();
        let mut s = VehicleState::at_rest([10.0, 10.0], 0.0);
        m.advance(&mut s, &sp(5.0, 0.0, 0.0));
        // 1 s at 3 m/s^2 from rest: 3 m/s and 1.5 m travelled.
        assert!((s.velocity_ne_m_s[0] - 3.0).abs() < 1e-9);
        assert!((s.position_ne_m[0] - 11.5).abs() < 1e-9);
        m.advance(&mut s, &sp(5.0, 0.0, 0.0));
        assert!(
            (s.velocity_ne_m_s[0] - 5.0).abs() < 1e-9,
            "reached and held"
        );
        assert_eq!(s.velocity_ne_m_s[1], 0.0);
        // The diagonal is capped to 5 m/s overall.
        let mut d = VehicleState::at_rest([10.0, 10.0], 0.0);
        for _ in 0..5 {
            m.advance(&mut d, &sp(5.0, 5.0, 0.0));
        }
        assert!((d.speed_m_s() - 5.0).abs() < 1e-9);
    }

    #[test]
    fn yaw_rate_is_limited_and_heading_wrapped() {
        let m = model();
        let mut s = VehicleState::at_rest([10.0, 10.0], 3.0);
        m.advance(&mut s, &sp(0.0, 0.0, 10.0));
        // Limited to 1 rad/s: 3 + 1 = 4 rad, wrapped to 4 - 2 pi.
        assert!(
            (s.heading_rad - (4.0 - TAU)).abs() < 1e-9,
            "{}",
            s.heading_rad
        );
        assert!(s.heading_rad > -PI && s.heading_rad <= PI);
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(-PI), PI);
    }

    #[test]
    fn the_area_edge_stops_the_vehicle() {
        let m = model();
        let mut s = VehicleState::at_rest([99.0, 50.0], 0.0);
        s.velocity_ne_m_s = [5.0, 0.0];
        m.advance(&mut s, &sp(5.0, 0.0, 0.0));
        assert_eq!(s.position_ne_m[0], 100.0);
        assert_eq!(s.velocity_ne_m_s[0], 0.0);
        let mut w = VehicleState::at_rest([50.0, 0.5], 0.0);
        w.velocity_ne_m_s = [0.0, -5.0];
        m.advance(&mut w, &sp(0.0, -5.0, 0.0));
        assert_eq!(w.position_ne_m[1], 0.0);
    }

    #[test]
    fn sub_steps_do_not_change_the_motion_away_from_the_edges() {
        let coarse = KinematicModel::new(
            KinematicLimits {
                substeps: 1,
                ..limits()
            },
            Duration::from_secs(1),
            &GridSpec::DEFAULT,
        );
        let fine = KinematicModel::new(
            KinematicLimits {
                substeps: 1000,
                ..limits()
            },
            Duration::from_secs(1),
            &GridSpec::new(1000, 1000, 5.0).unwrap(),
        );
        let (mut a, mut b) = (
            VehicleState::at_rest([50.0, 50.0], 0.0),
            VehicleState::at_rest([50.0, 50.0], 0.0),
        );
        for target in [
            sp(5.0, 1.0, 0.0),
            sp(-4.0, 2.0, 0.0),
            sp(0.0, -5.0, 0.0),
            sp(1.0, 1.0, 0.0),
        ] {
            coarse.advance(&mut a, &target);
            fine.advance(&mut b, &target);
            for axis in 0..2 {
                assert!((a.position_ne_m[axis] - b.position_ne_m[axis]).abs() < 1e-9);
                assert!((a.velocity_ne_m_s[axis] - b.velocity_ne_m_s[axis]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn at_the_edge_the_vehicle_slides_along_it() {
        let m = model();
        // On the northern edge, asked to go north-east: it keeps to the edge and goes east.
        let mut s = VehicleState::at_rest([100.0, 20.0], 0.0);
        for _ in 0..3 {
            m.advance(&mut s, &sp(4.0, 3.0, 0.0));
        }
        assert_eq!(s.position_ne_m[0], 100.0);
        assert_eq!(s.velocity_ne_m_s[0], 0.0);
        assert!(
            (s.velocity_ne_m_s[1] - 3.0).abs() < 1e-9,
            "{:?}",
            s.velocity_ne_m_s
        );
        assert!(s.position_ne_m[1] > 25.0);
    }

    #[test]
    fn non_finite_setpoints_hold() {
        let m = model();
        let mut s = VehicleState::at_rest([10.0, 10.0], 0.5);
        m.advance(&mut s, &sp(f64::NAN, f64::INFINITY, f64::NAN));
        assert_eq!(s, VehicleState::at_rest([10.0, 10.0], 0.5));
    }
}
