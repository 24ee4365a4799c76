//! [`Setpoint`]: what the cascade is asked to track, PX4's `TrajectorySetpoint` with `Option`
//! where PX4 writes NaN for "not set".
//!
//! Frame: local NED (z down, so a climb is a negative `velocity_z`, an altitude of 10 m is
//! `position_z = -10`). Yaw is PX4's heading, rad from north towards east; yaw rate is about the
//! world down axis, rad/s.
//!
//! Per axis group (horizontal xy, vertical z), as in PX4's `PositionControl`:
//! - position only: position P control;
//! - velocity only: velocity control;
//! - both: position P control with the velocity as feed-forward;
//! - neither: velocity setpoint zero (brake and hold still, drifting with disturbances). PX4
//!   rejects such a setpoint and fails safe; here the caller's mode logic owns that decision.
//!
//! A horizontal acceleration, if set, is added to the velocity loop's output as feed-forward
//! (PX4's `_acc_sp` from the trajectory setpoint), so a trajectory given as position, velocity
//! and acceleration is tracked without the lag of the loops.
//!
//! x and y always come as a pair (PX4 requires it), which the types enforce.
//! Yaw: a set `yaw` is held (with `yaw_rate` as feed-forward); `yaw_rate` alone is tracked by
//! integrating a heading from it; neither leaves yaw uncontrolled (rate damped to zero).
//! A non-finite value inside `Some` counts as `None`, as a NaN does in PX4.

use nalgebra::{Vector2, Vector3};

/// One setpoint of the position-level cascade (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    /// North, east position, m.
    pub position_xy_ned_m: Option<Vector2<f64>>,
    /// Down position, m (`-altitude`).
    pub position_z_ned_m: Option<f64>,
    /// North, east velocity, m/s (feed-forward when the position is set too).
    pub velocity_xy_ned_m_s: Option<Vector2<f64>>,
    /// Down velocity, m/s (feed-forward when the position is set too).
    pub velocity_z_ned_m_s: Option<f64>,
    /// North, east acceleration feed-forward, m/s^2.
    pub acceleration_xy_ned_m_s2: Option<Vector2<f64>>,
    /// Heading, rad.
    pub yaw_rad: Option<f64>,
    /// Yaw rate about NED down, rad/s (feed-forward to the attitude loop).
    pub yaw_rate_rad_s: Option<f64>,
}

impl Setpoint {
    /// Hold a position (NED, m) on all three axes.
    pub fn position(position_ned_m: Vector3<f64>) -> Self {
        Self {
            position_xy_ned_m: Some(position_ned_m.xy()),
            position_z_ned_m: Some(position_ned_m.z),
            ..Self::default()
        }
    }

    /// Track a velocity (NED, m/s) on all three axes.
    pub fn velocity(velocity_ned_m_s: Vector3<f64>) -> Self {
        Self {
            velocity_xy_ned_m_s: Some(velocity_ned_m_s.xy()),
            velocity_z_ned_m_s: Some(velocity_ned_m_s.z),
            ..Self::default()
        }
    }

    /// Track a horizontal velocity (m/s) at a fixed down position (m): the search task's
    /// "fly with this velocity at this altitude".
    pub fn velocity_xy_at_z(velocity_xy_ned_m_s: Vector2<f64>, position_z_ned_m: f64) -> Self {
        Self {
            velocity_xy_ned_m_s: Some(velocity_xy_ned_m_s),
            position_z_ned_m: Some(position_z_ned_m),
            ..Self::default()
        }
    }

    /// The same setpoint with a heading.
    pub fn with_yaw(mut self, yaw_rad: f64) -> Self {
        self.yaw_rad = Some(yaw_rad);
        self
    }

    /// The same setpoint with a yaw rate.
    pub fn with_yaw_rate(mut self, yaw_rate_rad_s: f64) -> Self {
        self.yaw_rate_rad_s = Some(yaw_rate_rad_s);
        self
    }

    /// The setpoint with every non-finite entry turned into `None`.
    pub(crate) fn sanitised(&self) -> Self {
        fn scalar(x: Option<f64>) -> Option<f64> {
            x.filter(|x| x.is_finite())
        }
        fn pair(x: Option<Vector2<f64>>) -> Option<Vector2<f64>> {
            x.filter(|v| v.iter().all(|c| c.is_finite()))
        }
        Self {
            position_xy_ned_m: pair(self.position_xy_ned_m),
            position_z_ned_m: scalar(self.position_z_ned_m),
            velocity_xy_ned_m_s: pair(self.velocity_xy_ned_m_s),
            velocity_z_ned_m_s: scalar(self.velocity_z_ned_m_s),
            acceleration_xy_ned_m_s2: pair(self.acceleration_xy_ned_m_s2),
            yaw_rad: scalar(self.yaw_rad),
            yaw_rate_rad_s: scalar(self.yaw_rate_rad_s),
        }
    }
}
