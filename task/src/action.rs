//! Action scaling: the actor's `a in [-1, 1]^3` to a velocity setpoint for the autopilot.
//!
//! 1. Each component is sanitised: NaN becomes 0 and is counted ([`ScaledAction::nan_components`]);
//!    anything outside `[-1, 1]` (infinities included) is clamped and flagged
//!    ([`ScaledAction::clamped`]).
//! 2. `a[0], a[1]` times `max_speed_m_s` give the horizontal velocity: `(v_north, v_east)` in the
//!    world frame, or `(v_forward, v_right)` in the body frame, rotated into NED by the heading
//!    (`v_north = f cos(psi) - r sin(psi)`, `v_east = f sin(psi) + r cos(psi)`).
//! 3. The horizontal speed is capped at `max_speed_m_s` (the square of actions maps onto the
//!    disc of speeds, so a diagonal is no faster than a straight line).
//! 4. `a[2]` times `max_yaw_rate_rad_s` is the yaw rate (positive turns clockwise seen from
//!    above, NED yaw).
//!
//! With `[task.action] moves = "cells"` step 2 reads `(a0, a1)` (rotated the same way in the
//! body frame) times `cell_m` as a point relative to the centre of the cell below the vehicle,
//! and the velocity points at it with speed `min(max_speed_m_s, 2 d / T)`, `d` the distance to
//! it and `T` the decision period: a discrete axis move aims at the centre of the neighbouring
//! cell at full speed, hold (0) settles on the centre of the cell below. The policy then moves
//! from cell to cell whatever the vehicle's velocity response, and a drift off the grid is
//! steered back at the next step. Planners that compute velocities themselves (the baselines)
//! use [`ActionScaler::with_moves`] with [`Moves::Velocity`].

use crate::config::{ActionConfig, Frame, Moves, TaskConfig};
use crate::grid::GridSpec;

/// Dimension of the action.
pub const ACTION_DIM: usize = 3;

/// A horizontal velocity and yaw-rate setpoint in local NED (what `SET_POSITION_TARGET_LOCAL_NED`
/// carries, and what the simulated vehicles track).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VelocitySetpoint {
    /// North velocity, m/s.
    pub v_north_m_s: f64,
    /// East velocity, m/s.
    pub v_east_m_s: f64,
    /// Yaw rate, rad/s (positive: clockwise seen from above).
    pub yaw_rate_rad_s: f64,
}

impl VelocitySetpoint {
    /// Hover: zero velocity, zero yaw rate.
    pub const HOLD: VelocitySetpoint = VelocitySetpoint {
        v_north_m_s: 0.0,
        v_east_m_s: 0.0,
        yaw_rate_rad_s: 0.0,
    };

    /// Horizontal speed, m/s.
    pub fn speed_m_s(&self) -> f64 {
        self.v_north_m_s.hypot(self.v_east_m_s)
    }
}

/// A scaled action and what had to be fixed on the way.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScaledAction {
    /// The setpoint.
    pub setpoint: VelocitySetpoint,
    /// Components that were NaN and were replaced by 0.
    pub nan_components: u8,
    /// Some component lay outside `[-1, 1]` and was clamped.
    pub clamped: bool,
}

/// Running counts of fixed actions (what a process reports as a metric).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActionCounters {
    /// Actions scaled.
    pub actions: u64,
    /// Actions with at least one NaN component.
    pub with_nan: u64,
    /// Actions with at least one component clamped.
    pub clamped: u64,
}

impl ActionCounters {
    /// Counts one scaled action.
    pub fn record(&mut self, action: &ScaledAction) {
        self.actions += 1;
        self.with_nan += u64::from(action.nan_components > 0);
        self.clamped += u64::from(action.clamped);
    }
}

/// Scales actions with the configured limits, frame and meaning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionScaler {
    config: ActionConfig,
    area: GridSpec,
    period_s: f64,
}

impl ActionScaler {
    /// A scaler for `task`'s action settings (what a learned policy's actions mean).
    pub fn new(task: &TaskConfig) -> Self {
        Self::with_moves(task, task.action.moves)
    }

    /// A scaler for `task` whose actions mean `moves` (planners computing velocities use
    /// [`Moves::Velocity`] whatever the task says).
    pub fn with_moves(task: &TaskConfig, moves: Moves) -> Self {
        Self {
            config: ActionConfig {
                moves,
                ..task.action
            },
            area: task.area,
            period_s: task.episode.decision_period.as_secs_f64(),
        }
    }

    /// The limits, frame and meaning.
    pub fn config(&self) -> &ActionConfig {
        &self.config
    }

    /// Scales `action` for a vehicle at `position_ne_m` heading `heading_rad` (the heading is
    /// used only in the body frame, the position only with [`Moves::Cells`]; a non-finite
    /// heading counts as 0, a non-finite position holds).
    ///
    /// Inlined where it is called: a team's actions are scaled in a loop every step, and
    /// inlined (the config's frame and moves known there) the world bench's scaling takes
    /// about half the instructions it took out of line.
    #[inline]
    pub fn scale(
        &self,
        action: [f32; ACTION_DIM],
        heading_rad: f64,
        position_ne_m: [f64; 2],
    ) -> ScaledAction {
        let mut nan_components = 0;
        let mut clamped = false;
        let a = action.map(|x| {
            if x.is_nan() {
                nan_components += 1;
                0.0
            } else {
                clamped |= !(-1.0..=1.0).contains(&x);
                f64::from(x.clamp(-1.0, 1.0))
            }
        });
        let heading = if heading_rad.is_finite() {
            heading_rad
        } else {
            0.0
        };
        // (a0, a1) times `scale` in NED.
        let rotate = |scale: f64| match self.config.frame {
            Frame::World => (a[0] * scale, a[1] * scale),
            Frame::Body => {
                let (sin, cos) = heading.sin_cos();
                let (forward, right) = (a[0] * scale, a[1] * scale);
                (forward * cos - right * sin, forward * sin + right * cos)
            }
        };
        let max_speed = self.config.max_speed_m_s;
        let (mut v_north, mut v_east) = match self.config.moves {
            Moves::Velocity => rotate(max_speed),
            Moves::Cells => self.towards_cell_point(rotate(self.area.cell_m()), position_ne_m),
        };
        let speed2 = v_north * v_north + v_east * v_east;
        if speed2 > max_speed * max_speed {
            let k = max_speed / speed2.sqrt();
            v_north *= k;
            v_east *= k;
        }
        ScaledAction {
            setpoint: VelocitySetpoint {
                v_north_m_s: v_north,
                v_east_m_s: v_east,
                yaw_rate_rad_s: a[2] * self.config.max_yaw_rate_rad_s,
            },
            nan_components,
            clamped,
        }
    }

    /// The velocity towards `offset` (m, NED) from the centre of the cell below `position`
    /// (uncapped: [`Self::scale`] caps the speed).
    fn towards_cell_point(&self, offset: (f64, f64), position: [f64; 2]) -> (f64, f64) {
        if !position.iter().all(|x| x.is_finite()) {
            return (0.0, 0.0);
        }
        let centre = self.area.cell_center(self.area.cell_unbounded(position));
        let d = [
            centre[0] + offset.0 - position[0],
            centre[1] + offset.1 - position[1],
        ];
        let gain = 2.0 / self.period_s.max(1e-3);
        (d[0] * gain, d[1] * gain)
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use super::*;

    fn task(frame: Frame, moves: Moves) -> TaskConfig {
        TaskConfig {
            action: ActionConfig {
                frame,
                max_speed_m_s: 4.0,
                max_yaw_rate_rad_s: 0.5,
                moves,
            },
            ..TaskConfig::default()
        }
    }

    /// The velocity scaler; `scale` needs no position there.
    struct Velocity(ActionScaler);

    impl Velocity {
        fn scale(&self, action: [f32; ACTION_DIM], heading_rad: f64) -> ScaledAction {
            self.0.scale(action, heading_rad, [f64::NAN; 2])
        }
    }

    fn scaler(frame: Frame) -> Velocity {
        Velocity(ActionScaler::new(&task(frame, Moves::Velocity)))
    }

    #[test]
    fn cell_moves_aim_at_the_neighbouring_centre_and_steer_back_onto_the_grid() {
        // 5 m cells, 1 s steps, 4 m/s cap.
        let s = ActionScaler::new(&task(Frame::World, Moves::Cells));
        // From the centre of cell (2, 3) (north 12.5, east 17.5) an east move aims 5 m east:
        // 2 x 5 m / 1 s, capped at 4 m/s, due east.
        let v = s.scale([0.0, 1.0, 0.0], 0.0, [12.5, 17.5]).setpoint;
        assert!(close(v.v_north_m_s, 0.0) && close(v.v_east_m_s, 4.0));
        // Hold settles on the centre: 1 m north of it, 2 m/s south.
        let v = s.scale([0.0, 0.0, 0.0], 0.0, [13.5, 17.5]).setpoint;
        assert!(close(v.v_north_m_s, -2.0) && close(v.v_east_m_s, 0.0));
        // A north move 1.5 m east of the centre also steers back west.
        let v = s.scale([1.0, 0.0, 0.0], 0.0, [12.5, 19.0]).setpoint;
        assert!(v.v_north_m_s > 3.8 && v.v_east_m_s < -1.0);
        assert!(close(v.speed_m_s(), 4.0));
        // Body frame: facing east, "forward" is east.
        let b = ActionScaler::new(&task(Frame::Body, Moves::Cells));
        let v = b.scale([1.0, 0.0, 0.0], FRAC_PI_2, [12.5, 17.5]).setpoint;
        assert!(v.v_north_m_s.abs() < 1e-9 && close(v.v_east_m_s, 4.0));
        // Without a finite position it holds; planners keep velocities whatever the task says.
        assert_eq!(
            s.scale([1.0, 0.0, 0.0], 0.0, [f64::NAN, 0.0])
                .setpoint
                .speed_m_s(),
            0.0
        );
        let planner = ActionScaler::with_moves(&task(Frame::World, Moves::Cells), Moves::Velocity);
        let v = planner.scale([0.25, 0.0, 0.0], 0.0, [12.5, 17.5]).setpoint;
        assert_eq!((v.v_north_m_s, v.v_east_m_s), (1.0, 0.0));
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn unit_actions_map_to_the_limits() {
        let s = scaler(Frame::World).scale([1.0, 0.0, -1.0], 0.3);
        assert_eq!(
            s.setpoint,
            VelocitySetpoint {
                v_north_m_s: 4.0,
                v_east_m_s: 0.0,
                yaw_rate_rad_s: -0.5
            }
        );
        assert_eq!((s.nan_components, s.clamped), (0, false));
        let s = scaler(Frame::World).scale([0.25, -0.5, 0.5], 0.0);
        assert_eq!(s.setpoint.v_north_m_s, 1.0);
        assert_eq!(s.setpoint.v_east_m_s, -2.0);
        assert_eq!(s.setpoint.yaw_rate_rad_s, 0.25);
    }

    #[test]
    fn out_of_range_is_clamped_and_the_speed_capped() {
        let s = scaler(Frame::World).scale([3.0, f32::NEG_INFINITY, 2.0], 0.0);
        assert!(s.clamped);
        assert_eq!(s.nan_components, 0);
        assert!(
            close(s.setpoint.speed_m_s(), 4.0),
            "diagonal capped at max speed"
        );
        assert!(close(s.setpoint.v_north_m_s, 4.0 / 2f64.sqrt()));
        assert!(close(s.setpoint.v_east_m_s, -4.0 / 2f64.sqrt()));
        assert_eq!(s.setpoint.yaw_rate_rad_s, 0.5);
    }

    #[test]
    fn nan_becomes_zero_and_is_counted() {
        let s = scaler(Frame::World).scale([f32::NAN, 0.5, f32::NAN], 0.0);
        assert_eq!(s.nan_components, 2);
        assert!(!s.clamped);
        assert_eq!(s.setpoint.v_north_m_s, 0.0);
        assert_eq!(s.setpoint.v_east_m_s, 2.0);
        assert_eq!(s.setpoint.yaw_rate_rad_s, 0.0);
        let mut counters = ActionCounters::default();
        counters.record(&s);
        counters.record(&scaler(Frame::World).scale([0.0; 3], 0.0));
        assert_eq!(
            counters,
            ActionCounters {
                actions: 2,
                with_nan: 1,
                clamped: 0
            }
        );
    }

    #[test]
    fn body_frame_rotates_by_the_heading() {
        // Facing east, "forward" is east and "right" is south.
        let s = scaler(Frame::Body).scale([1.0, 0.0, 0.0], FRAC_PI_2);
        assert!(close(s.setpoint.v_north_m_s, 0.0) && close(s.setpoint.v_east_m_s, 4.0));
        let s = scaler(Frame::Body).scale([0.0, 1.0, 0.0], FRAC_PI_2);
        assert!(close(s.setpoint.v_north_m_s, -4.0) && close(s.setpoint.v_east_m_s, 0.0));
        // Facing north the body frame is the world frame; a NaN heading counts as north.
        let world = scaler(Frame::World).scale([0.3, -0.7, 0.1], 0.0);
        assert_eq!(scaler(Frame::Body).scale([0.3, -0.7, 0.1], 0.0), world);
        assert_eq!(scaler(Frame::Body).scale([0.3, -0.7, 0.1], f64::NAN), world);
        // The cap holds in any heading.
        let s = scaler(Frame::Body).scale([1.0, 1.0, 0.0], 0.7);
        assert!(s.setpoint.speed_m_s() <= 4.0 + 1e-12);
    }
}
