//! SET_POSITION_TARGET_LOCAL_NED to a controller [`Setpoint`] in the local NED frame.
//!
//! Frames (PX4 semantics): `LOCAL_NED` as given; `LOCAL_OFFSET_NED` positions relative to the
//! vehicle; `BODY_NED` velocities in the heading-rotated frame (forward, right, down) with
//! positions as in `LOCAL_NED`; `BODY_OFFSET_NED` both relative and rotated. Other frames are
//! not accepted. An axis pair the mask leaves unset holds where the vehicle is when the setpoint
//! arrives (PX4 would refuse such a setpoint and fail safe; holding is the gentler reading).
//! A horizontal acceleration (`afx`, `afy` both used, the force bit clear) is the controller's
//! feed-forward, in the velocities' frame; `afz` and force setpoints are ignored. A used field
//! that is not finite rejects the message.

use nalgebra::{Rotation2, Vector2};

use crate::control::Setpoint;
use crate::dynamics::State;

/// `POSITION_TARGET_TYPEMASK` bits.
pub mod mask {
    /// Ignore x.
    pub const X: u16 = 1;
    /// Ignore y.
    pub const Y: u16 = 2;
    /// Ignore z.
    pub const Z: u16 = 4;
    /// Ignore vx.
    pub const VX: u16 = 8;
    /// Ignore vy.
    pub const VY: u16 = 16;
    /// Ignore vz.
    pub const VZ: u16 = 32;
    /// Ignore afx.
    pub const AFX: u16 = 64;
    /// Ignore afy.
    pub const AFY: u16 = 128;
    /// Ignore afz.
    pub const AFZ: u16 = 256;
    /// Set: `afx, afy, afz` are a force, not an acceleration (not supported: ignored).
    pub const FORCE: u16 = 512;
    /// Ignore yaw.
    pub const YAW: u16 = 1024;
    /// Ignore yaw rate.
    pub const YAW_RATE: u16 = 2048;
}

/// Frame of an offboard target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetFrame {
    /// MAV_FRAME_LOCAL_NED (1).
    LocalNed,
    /// MAV_FRAME_LOCAL_OFFSET_NED (7).
    LocalOffsetNed,
    /// MAV_FRAME_BODY_NED (8).
    BodyNed,
    /// MAV_FRAME_BODY_OFFSET_NED (9).
    BodyOffsetNed,
}

impl TargetFrame {
    /// The frame of a MAV_FRAME number, if offboard accepts it.
    pub fn from_mav_frame(frame: u8) -> Option<Self> {
        match frame {
            1 => Some(Self::LocalNed),
            7 => Some(Self::LocalOffsetNed),
            8 => Some(Self::BodyNed),
            9 => Some(Self::BodyOffsetNed),
            _ => None,
        }
    }
}

/// The fields of SET_POSITION_TARGET_LOCAL_NED this autopilot uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardTarget {
    /// Frame.
    pub frame: TargetFrame,
    /// `type_mask`.
    pub type_mask: u16,
    /// x, y, z, m.
    pub position: [f32; 3],
    /// vx, vy, vz, m/s.
    pub velocity: [f32; 3],
    /// afx, afy, afz, m/s^2.
    pub acceleration: [f32; 3],
    /// rad.
    pub yaw: f32,
    /// rad/s.
    pub yaw_rate: f32,
}

fn used(mask: u16, bit: u16) -> bool {
    mask & bit == 0
}

impl OffboardTarget {
    /// The setpoint in local NED for a vehicle in `state`, or `None` if a used field is not finite.
    pub fn to_setpoint(&self, state: &State) -> Option<Setpoint> {
        let m = self.type_mask;
        let check = |v: f32| v.is_finite().then_some(f64::from(v));
        let p = state.position_ned_m;
        let yaw_now = state.yaw_rad();
        let rotate = matches!(
            self.frame,
            TargetFrame::BodyNed | TargetFrame::BodyOffsetNed
        );
        let offset = matches!(
            self.frame,
            TargetFrame::LocalOffsetNed | TargetFrame::BodyOffsetNed
        );
        let turn = |v: Vector2<f64>| {
            if rotate {
                Rotation2::new(yaw_now) * v
            } else {
                v
            }
        };

        let mut sp = Setpoint::default();
        if used(m, mask::X) && used(m, mask::Y) {
            let xy = Vector2::new(check(self.position[0])?, check(self.position[1])?);
            sp.position_xy_ned_m = Some(if offset { p.xy() + turn(xy) } else { xy });
        }
        if used(m, mask::Z) {
            let z = check(self.position[2])?;
            sp.position_z_ned_m = Some(if offset { p.z + z } else { z });
        }
        if used(m, mask::VX) && used(m, mask::VY) {
            sp.velocity_xy_ned_m_s = Some(turn(Vector2::new(
                check(self.velocity[0])?,
                check(self.velocity[1])?,
            )));
        }
        if used(m, mask::VZ) {
            sp.velocity_z_ned_m_s = Some(check(self.velocity[2])?);
        }
        if used(m, mask::AFX) && used(m, mask::AFY) && used(m, mask::FORCE) {
            sp.acceleration_xy_ned_m_s2 = Some(turn(Vector2::new(
                check(self.acceleration[0])?,
                check(self.acceleration[1])?,
            )));
        }
        if used(m, mask::YAW) {
            sp.yaw_rad = Some(check(self.yaw)?);
        } else if used(m, mask::YAW_RATE) {
            sp.yaw_rate_rad_s = Some(check(self.yaw_rate)?);
        }
        if sp.position_xy_ned_m.is_none() && sp.velocity_xy_ned_m_s.is_none() {
            sp.position_xy_ned_m = Some(p.xy());
        }
        if sp.position_z_ned_m.is_none() && sp.velocity_z_ned_m_s.is_none() {
            sp.position_z_ned_m = Some(p.z);
        }
        Some(sp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const VELOCITY_ONLY: u16 =
        mask::X | mask::Y | mask::Z | 64 | 128 | 256 | mask::YAW | mask::YAW_RATE;

    fn target(frame: TargetFrame, type_mask: u16) -> OffboardTarget {
        OffboardTarget {
            frame,
            type_mask,
            position: [1.0, 2.0, -3.0],
            velocity: [1.0, 0.0, -0.5],
            acceleration: [0.5, -0.25, 9.0],
            yaw: 0.5,
            yaw_rate: 0.2,
        }
    }

    #[test]
    fn local_velocity_passes_through_and_position_is_held_where_unset() {
        let state = State::in_air(Vector3::new(5.0, 6.0, -7.0), 0.0, 600.0);
        let sp = target(TargetFrame::LocalNed, VELOCITY_ONLY)
            .to_setpoint(&state)
            .unwrap();
        assert_eq!(sp.velocity_xy_ned_m_s, Some(Vector2::new(1.0, 0.0)));
        assert_eq!(sp.velocity_z_ned_m_s, Some(-0.5));
        assert_eq!(sp.position_xy_ned_m, None);
        assert_eq!(sp.acceleration_xy_ned_m_s2, None, "the mask ignores it");
        assert_eq!(sp.yaw_rad, None);
        let xy_only = VELOCITY_ONLY | mask::VZ;
        let sp = target(TargetFrame::LocalNed, xy_only)
            .to_setpoint(&state)
            .unwrap();
        assert_eq!(sp.position_z_ned_m, Some(-7.0), "altitude held");
    }

    #[test]
    fn body_frame_velocity_turns_with_the_heading() {
        let state = State::in_air(Vector3::zeros(), std::f64::consts::FRAC_PI_2, 600.0);
        let sp = target(TargetFrame::BodyNed, VELOCITY_ONLY)
            .to_setpoint(&state)
            .unwrap();
        let v = sp.velocity_xy_ned_m_s.unwrap();
        assert!(
            v.x.abs() < 1e-9 && (v.y - 1.0).abs() < 1e-9,
            "forward while facing east is east: {v}"
        );
    }

    #[test]
    fn offsets_are_relative_to_the_vehicle() {
        let state = State::in_air(Vector3::new(10.0, 0.0, -5.0), 0.0, 600.0);
        let position_only = mask::VX | mask::VY | mask::VZ | mask::YAW_RATE | 64 | 128 | 256;
        let sp = target(TargetFrame::LocalOffsetNed, position_only)
            .to_setpoint(&state)
            .unwrap();
        assert_eq!(sp.position_xy_ned_m, Some(Vector2::new(11.0, 2.0)));
        assert_eq!(sp.position_z_ned_m, Some(-8.0));
        assert_eq!(sp.yaw_rad, Some(0.5_f32 as f64));
    }

    #[test]
    fn an_acceleration_is_a_feed_forward_unless_it_is_a_force() {
        let state = State::in_air(Vector3::zeros(), std::f64::consts::FRAC_PI_2, 600.0);
        let trajectory = mask::YAW | mask::YAW_RATE | mask::AFZ;
        let sp = target(TargetFrame::LocalNed, trajectory)
            .to_setpoint(&state)
            .unwrap();
        assert_eq!(sp.acceleration_xy_ned_m_s2, Some(Vector2::new(0.5, -0.25)));
        assert_eq!(sp.velocity_xy_ned_m_s, Some(Vector2::new(1.0, 0.0)));
        let sp = target(TargetFrame::BodyNed, trajectory)
            .to_setpoint(&state)
            .unwrap();
        let a = sp.acceleration_xy_ned_m_s2.unwrap();
        assert!(
            (a.x - 0.25).abs() < 1e-6 && (a.y - 0.5).abs() < 1e-6,
            "forward while facing east is east: {a}"
        );
        let sp = target(TargetFrame::LocalNed, trajectory | mask::FORCE)
            .to_setpoint(&state)
            .unwrap();
        assert_eq!(sp.acceleration_xy_ned_m_s2, None);
        let mut t = target(TargetFrame::LocalNed, trajectory);
        t.acceleration[1] = f32::NAN;
        assert!(t.to_setpoint(&state).is_none());
    }

    #[test]
    fn non_finite_used_fields_reject_and_unused_ones_do_not_matter() {
        let state = State::in_air(Vector3::zeros(), 0.0, 600.0);
        let mut t = target(TargetFrame::LocalNed, VELOCITY_ONLY);
        t.position = [f32::NAN; 3];
        assert!(t.to_setpoint(&state).is_some());
        t.velocity[0] = f32::INFINITY;
        assert!(t.to_setpoint(&state).is_none());
        assert_eq!(TargetFrame::from_mav_frame(0), None);
    }
}
