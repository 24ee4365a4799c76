//! Safety limits applied to every setpoint before it leaves the companion computer: velocity
//! and yaw-rate clamps, and a geofence around the search area (outside it, or heading out of
//! it, the vehicle is told to hold). Pure.
//!
//! The geofence is the area rectangle grown by a margin. A velocity setpoint is kept while the
//! vehicle is inside the fence, except that on each axis its component towards the fence is
//! limited to `sqrt(2 a d)`, `d` the distance left to the fence and `a` the braking
//! acceleration, so the vehicle can still stop before it; at the fence the outward component is
//! removed (so the vehicle can slide along the edge and come back in); outside the fence the
//! vehicle holds (`Hold`), at the nearest point of the fence ([`SafetyLimits::hold_point`]: an
//! overshoot is flown back, not hovered in), and only a setpoint pointing back inside is
//! accepted.

use serde::Deserialize;

use settings::{InvalidValue, Validate, check_range};

/// How far inside the fence a vehicle that crossed it holds, m.
pub const HOLD_INSET_M: f64 = 1.0;

/// `[safety]` of `config/onboard.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawSafetyConfig {
    /// Horizontal speed limit, m/s, 0..=20 (default 5, the task's maximum speed).
    pub max_speed_m_s: f64,
    /// Yaw-rate limit, rad/s, 0..=5 (default 1).
    pub max_yaw_rate_rad_s: f64,
    /// Fence: the search area's north extent, m (default 0..=100).
    pub area_north_m: [f64; 2],
    /// Fence: the search area's east extent, m (default 0..=100).
    pub area_east_m: [f64; 2],
    /// How far outside the area the fence lies, m, 0..=1000 (default 15: room for the start cells
    /// next to the CP).
    pub margin_m: f64,
    /// Braking acceleration the outward speed limit near the fence assumes, m/s^2, 0.1..=20
    /// (default 2: below the autopilot's 3 m/s^2 horizontal bound, so it can keep it).
    pub brake_accel_m_s2: f64,
}

impl Default for RawSafetyConfig {
    fn default() -> Self {
        Self {
            max_speed_m_s: 5.0,
            max_yaw_rate_rad_s: 1.0,
            area_north_m: [0.0, 100.0],
            area_east_m: [0.0, 100.0],
            margin_m: 15.0,
            brake_accel_m_s2: 2.0,
        }
    }
}

/// Validated safety limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    /// Horizontal speed limit, m/s.
    pub max_speed_m_s: f64,
    /// Yaw-rate limit, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// Fence rectangle (north min, north max, east min, east max), m.
    pub fence: [f64; 4],
    /// Braking acceleration of the outward speed limit, m/s^2.
    pub brake_accel_m_s2: f64,
}

impl Validate for RawSafetyConfig {
    type Valid = SafetyLimits;

    fn validate(self) -> Result<SafetyLimits, InvalidValue> {
        let speed = check_range("max_speed_m_s", self.max_speed_m_s, 0.0..=20.0)?;
        let yaw = check_range("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s, 0.0..=5.0)?;
        let margin = check_range("margin_m", self.margin_m, 0.0..=1000.0)?;
        let brake = check_range("brake_accel_m_s2", self.brake_accel_m_s2, 0.1..=20.0)?;
        let extent = |key: &str, [lo, hi]: [f64; 2]| {
            let lo = check_range(key, lo, -1e5..=1e5)?;
            let hi = check_range(key, hi, -1e5..=1e5)?;
            if lo >= hi {
                return Err(InvalidValue::new(
                    key,
                    format!("[{lo}, {hi}]"),
                    "[low, high] with low < high",
                ));
            }
            Ok([lo, hi])
        };
        let [n0, n1] = extent("area_north_m", self.area_north_m)?;
        let [e0, e1] = extent("area_east_m", self.area_east_m)?;
        Ok(SafetyLimits {
            max_speed_m_s: speed,
            max_yaw_rate_rad_s: yaw,
            fence: [n0 - margin, n1 + margin, e0 - margin, e1 + margin],
            brake_accel_m_s2: brake,
        })
    }
}

/// What to send to the autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// A velocity setpoint (north, east m/s; yaw rate rad/s), within the limits.
    Velocity {
        /// North, m/s.
        north_m_s: f64,
        /// East, m/s.
        east_m_s: f64,
        /// Yaw rate, rad/s.
        yaw_rate_rad_s: f64,
    },
    /// Hold the present position (outside the fence, or a non-finite request).
    Hold,
}

/// Why a request was changed, for counting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Interventions {
    /// Speed or yaw rate clamped.
    pub clamped: bool,
    /// An outward component removed at the fence.
    pub fenced: bool,
    /// Replaced by a hold.
    pub held: bool,
}

impl SafetyLimits {
    /// Where a [`Command::Hold`] at `position_ne_m` holds: the position itself inside the fence,
    /// outside it the nearest point [`HOLD_INSET_M`] inside the fence (a position hold exactly
    /// on the edge would hover across it; non-finite input is returned as is).
    pub fn hold_point(&self, position_ne_m: [f64; 2]) -> [f64; 2] {
        let [n0, n1, e0, e1] = self.fence;
        let [n, e] = position_ne_m;
        if !(n.is_finite() && e.is_finite()) {
            return position_ne_m;
        }
        let back = |x: f64, lo: f64, hi: f64| {
            if (lo..=hi).contains(&x) {
                x
            } else {
                let inset = HOLD_INSET_M.min((hi - lo) / 2.0);
                x.clamp(lo + inset, hi - inset)
            }
        };
        [back(n, n0, n1), back(e, e0, e1)]
    }

    /// The command for a requested velocity at `position_ne_m`.
    pub fn apply(&self, position_ne_m: [f64; 2], request: [f64; 3]) -> (Command, Interventions) {
        let mut why = Interventions::default();
        if !(request.iter().all(|v| v.is_finite()) && position_ne_m.iter().all(|v| v.is_finite())) {
            why.held = true;
            return (Command::Hold, why);
        }
        let [mut vn, mut ve, mut r] = request;
        let speed = vn.hypot(ve);
        if speed > self.max_speed_m_s {
            let k = self.max_speed_m_s / speed;
            vn *= k;
            ve *= k;
            why.clamped = true;
        }
        if r.abs() > self.max_yaw_rate_rad_s {
            r = r.clamp(-self.max_yaw_rate_rad_s, self.max_yaw_rate_rad_s);
            why.clamped = true;
        }
        let [n0, n1, e0, e1] = self.fence;
        let [n, e] = position_ne_m;
        let inside = (n0..=n1).contains(&n) && (e0..=e1).contains(&e);
        // components that point further out of the fence on each axis
        let out_n = (n <= n0 && vn < 0.0) || (n >= n1 && vn > 0.0);
        let out_e = (e <= e0 && ve < 0.0) || (e >= e1 && ve > 0.0);
        if !inside {
            let back_n = (n < n0 && vn > 0.0) || (n > n1 && vn < 0.0) || (n0..=n1).contains(&n);
            let back_e = (e < e0 && ve > 0.0) || (e > e1 && ve < 0.0) || (e0..=e1).contains(&e);
            if !(back_n && back_e) || out_n || out_e {
                why.held = true;
                return (Command::Hold, why);
            }
        }
        if out_n {
            vn = 0.0;
            why.fenced = true;
        }
        if out_e {
            ve = 0.0;
            why.fenced = true;
        }
        // room to brake: towards a fence edge at most sqrt(2 a d)
        let limit = |v: f64, lo: f64, hi: f64, x: f64, why: &mut Interventions| {
            let d = if v > 0.0 { hi - x } else { x - lo };
            let cap = (2.0 * self.brake_accel_m_s2 * d.max(0.0)).sqrt();
            if v.abs() > cap {
                why.fenced = true;
                v.signum() * cap
            } else {
                v
            }
        };
        vn = limit(vn, n0, n1, n, &mut why);
        ve = limit(ve, e0, e1, e, &mut why);
        (
            Command::Velocity {
                north_m_s: vn,
                east_m_s: ve,
                yaw_rate_rad_s: r,
            },
            why,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> SafetyLimits {
        RawSafetyConfig::default().validate().unwrap()
    }

    #[test]
    fn inside_the_fence_only_the_limits_apply() {
        let (cmd, why) = limits().apply([50.0, 50.0], [3.0, 4.0, 0.5]);
        assert_eq!(
            cmd,
            Command::Velocity {
                north_m_s: 3.0,
                east_m_s: 4.0,
                yaw_rate_rad_s: 0.5
            }
        );
        assert_eq!(why, Interventions::default());
        let (cmd, why) = limits().apply([50.0, 50.0], [30.0, 40.0, -9.0]);
        let Command::Velocity {
            north_m_s,
            east_m_s,
            yaw_rate_rad_s,
        } = cmd
        else {
            panic!()
        };
        assert!((north_m_s.hypot(east_m_s) - 5.0).abs() < 1e-12);
        assert!(
            (north_m_s / east_m_s - 0.75).abs() < 1e-12,
            "direction kept"
        );
        assert_eq!(yaw_rate_rad_s, -1.0);
        assert!(why.clamped);
    }

    #[test]
    fn at_the_fence_the_outward_component_goes() {
        let (cmd, why) = limits().apply([115.0, 50.0], [2.0, 1.0, 0.0]);
        assert_eq!(
            cmd,
            Command::Velocity {
                north_m_s: 0.0,
                east_m_s: 1.0,
                yaw_rate_rad_s: 0.0
            }
        );
        assert!(why.fenced);
    }

    #[test]
    fn towards_the_fence_the_speed_leaves_room_to_brake() {
        let l = limits(); // fence north at 115 m, brake 2 m/s^2
        // 4 m left: at most sqrt(2 * 2 * 4) = 4 m/s north; east untouched
        let (cmd, why) = l.apply([111.0, 50.0], [4.5, 2.0, 0.0]);
        assert_eq!(
            cmd,
            Command::Velocity {
                north_m_s: 4.0,
                east_m_s: 2.0,
                yaw_rate_rad_s: 0.0
            }
        );
        assert!(why.fenced);
        // away from the fence nothing changes, and far from it neither
        assert_eq!(
            l.apply([111.0, 50.0], [-5.0, 0.0, 0.0]).1,
            Interventions::default()
        );
        assert_eq!(
            l.apply([50.0, 50.0], [5.0, 0.0, 0.0]).1,
            Interventions::default()
        );
        // the west edge (-15 m): 1 m left gives 2 m/s
        let (cmd, _) = l.apply([50.0, -14.0], [0.0, -5.0, 0.0]);
        assert_eq!(
            cmd,
            Command::Velocity {
                north_m_s: 0.0,
                east_m_s: -2.0,
                yaw_rate_rad_s: 0.0
            }
        );
    }

    #[test]
    fn outside_the_fence_hold_unless_heading_back() {
        let l = limits();
        assert_eq!(l.apply([130.0, 50.0], [1.0, 0.0, 0.0]).0, Command::Hold);
        assert!(matches!(
            l.apply([130.0, 50.0], [-1.0, 0.0, 0.0]).0,
            Command::Velocity { .. }
        ));
        assert_eq!(
            l.apply([130.0, 130.0], [-1.0, 0.0, 0.0]).0,
            Command::Hold,
            "east still out"
        );
        assert!(matches!(
            l.apply([130.0, 130.0], [-1.0, -1.0, 0.0]).0,
            Command::Velocity { .. }
        ));
    }

    #[test]
    fn a_hold_outside_the_fence_holds_on_it() {
        let l = limits(); // fence -15..115 on both axes
        assert_eq!(l.hold_point([50.0, 60.0]), [50.0, 60.0]);
        assert_eq!(l.hold_point([118.0, 60.0]), [114.0, 60.0]);
        assert_eq!(l.hold_point([-20.0, 130.0]), [-14.0, 114.0]);
        assert_eq!(
            l.hold_point([115.0, 60.0]),
            [115.0, 60.0],
            "on the fence is inside"
        );
        let nan = l.hold_point([f64::NAN, 1.0]);
        assert!(nan[0].is_nan() && nan[1] == 1.0);
    }

    #[test]
    fn nan_holds() {
        let (cmd, why) = limits().apply([50.0, 50.0], [f64::NAN, 0.0, 0.0]);
        assert_eq!(cmd, Command::Hold);
        assert!(why.held);
        assert_eq!(
            limits().apply([f64::INFINITY, 0.0], [0.0; 3]).0,
            Command::Hold
        );
    }

    #[test]
    fn config_errors_name_the_key() {
        let bad = RawSafetyConfig {
            area_north_m: [10.0, 5.0],
            ..RawSafetyConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "area_north_m");
        let bad = RawSafetyConfig {
            max_speed_m_s: f64::NAN,
            ..RawSafetyConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "max_speed_m_s");
        let bad = RawSafetyConfig {
            brake_accel_m_s2: 0.0,
            ..RawSafetyConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "brake_accel_m_s2");
    }
}
