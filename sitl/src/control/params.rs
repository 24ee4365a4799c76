//! [`ControlParams`]: the cascade's gains and limits, named after the PX4 parameters they stand
//! for, with PX4's defaults; and their TOML form [`RawControlParams`], whose keys are the PX4
//! names verbatim (`MPC_XY_P = 0.95`), in PX4's units (deg, deg/s).
//!
//! Defaults and ranges are from the PX4 parameter metadata (`mc_pos_control/*_params.yaml`,
//! `mc_att_control_params.yaml`, `mc_rate_control_params.yaml`,
//! `sensors/vehicle_angular_velocity/imu_gyro_parameters.yaml` in PX4/PX4-Autopilot). One
//! deliberate choice: `MC_ROLL_P`/`MC_PITCH_P` default to 6.5, the value of the PX4 v1.x releases;
//! the newest PX4 main lowers it to 4.0 together with a new attitude reference model that is not
//! reproduced here. Where PX4 gives no maximum, the range here stops at a generous bound.
//!
//! The typed form converts deg to rad once (fields with `_rad`/`_rad_s`), so the hot loop does no
//! unit conversion; [`RawControlParams::from`] converts back for a PX4-style parameter view.

use serde::{Deserialize, Serialize};
use settings::{InvalidValue, Validate, check_range};

/// Gains, limits and loop rates of the cascade (typed, SI units apart from the gains, which are
/// PX4's own normalised units: thrust and torque are normalised `0 ..= 1` / `-1 ..= 1`).
#[derive(Debug, Clone, PartialEq)]
pub struct ControlParams {
    /// `MPC_XY_P`: horizontal position P, (m/s)/m. Default `0.95`.
    pub mpc_xy_p: f64,
    /// `MPC_Z_P`: vertical position P, (m/s)/m. Default `1.0`.
    pub mpc_z_p: f64,
    /// `MPC_XY_VEL_P_ACC`: horizontal velocity P, (m/s^2)/(m/s). Default `1.8`.
    pub mpc_xy_vel_p_acc: f64,
    /// `MPC_XY_VEL_I_ACC`: horizontal velocity I, (m/s^2)/m. Default `0.4`.
    pub mpc_xy_vel_i_acc: f64,
    /// `MPC_XY_VEL_D_ACC`: horizontal velocity D, (m/s^2)/(m/s^2). Default `0.2`.
    pub mpc_xy_vel_d_acc: f64,
    /// `MPC_Z_VEL_P_ACC`: vertical velocity P, (m/s^2)/(m/s). Default `4.0`.
    pub mpc_z_vel_p_acc: f64,
    /// `MPC_Z_VEL_I_ACC`: vertical velocity I, (m/s^2)/m. Default `2.0`.
    pub mpc_z_vel_i_acc: f64,
    /// `MPC_Z_VEL_D_ACC`: vertical velocity D, (m/s^2)/(m/s^2). Default `0.0`.
    pub mpc_z_vel_d_acc: f64,
    /// `MPC_VELD_LP`: cutoff of the low-pass on the velocity derivative (the D input), Hz;
    /// `0` disables it. Default `5.0`.
    pub mpc_veld_lp: f64,
    /// `MPC_XY_VEL_MAX`: horizontal speed limit, m/s. Default `12.0`.
    pub mpc_xy_vel_max: f64,
    /// `MPC_Z_VEL_MAX_UP`: climb rate limit, m/s. Default `3.0`.
    pub mpc_z_vel_max_up: f64,
    /// `MPC_Z_VEL_MAX_DN`: descent rate limit, m/s. Default `1.5`.
    pub mpc_z_vel_max_dn: f64,
    /// `MPC_TILTMAX_AIR` in rad: tilt limit of the thrust vector. Default 45 deg.
    pub mpc_tiltmax_air_rad: f64,
    /// `MPC_THR_HOVER`: normalised thrust that hovers. Default `None`: derived from the
    /// dynamics (`m g / (4 T_max)`, 0.520 for the Iris), the value PX4's hover-thrust estimator
    /// converges to; clamped to PX4's range `0.1 ..= 0.8`.
    pub mpc_thr_hover: Option<f64>,
    /// `MPC_THR_MIN`: minimum collective thrust in flight, normalised. Default `0.12`.
    pub mpc_thr_min: f64,
    /// `MPC_THR_MAX`: maximum collective thrust, normalised. Default `1.0`.
    pub mpc_thr_max: f64,
    /// `MPC_THR_XY_MARG`: horizontal thrust kept when vertical thrust saturates, normalised.
    /// Default `0.3`.
    pub mpc_thr_xy_marg: f64,
    /// `MC_ROLL_P`: roll attitude P, (rad/s)/rad. Default `6.5`.
    pub mc_roll_p: f64,
    /// `MC_PITCH_P`: pitch attitude P, (rad/s)/rad. Default `6.5`.
    pub mc_pitch_p: f64,
    /// `MC_YAW_P`: yaw attitude P, (rad/s)/rad. Default `2.8`.
    pub mc_yaw_p: f64,
    /// `MC_YAW_WEIGHT`: how much of the yaw error the full attitude keeps against roll/pitch,
    /// `0 ..= 1`. Default `0.4`.
    pub mc_yaw_weight: f64,
    /// `MC_ROLLRATE_MAX` in rad/s. Default 220 deg/s.
    pub mc_rollrate_max_rad_s: f64,
    /// `MC_PITCHRATE_MAX` in rad/s. Default 220 deg/s.
    pub mc_pitchrate_max_rad_s: f64,
    /// `MC_YAWRATE_MAX` in rad/s. Default 200 deg/s.
    pub mc_yawrate_max_rad_s: f64,
    /// `MC_ROLLRATE_P`: normalised torque per rad/s. Default `0.15`.
    pub mc_rollrate_p: f64,
    /// `MC_ROLLRATE_I`: normalised torque per rad. Default `0.2`.
    pub mc_rollrate_i: f64,
    /// `MC_ROLLRATE_D`: normalised torque per rad/s^2. Default `0.003`.
    pub mc_rollrate_d: f64,
    /// `MC_ROLLRATE_FF`: normalised torque per rad/s of setpoint. Default `0.0`.
    pub mc_rollrate_ff: f64,
    /// `MC_ROLLRATE_K`: scales P, I and D. Default `1.0`.
    pub mc_rollrate_k: f64,
    /// `MC_RR_INT_LIM`: roll rate integrator limit, normalised torque. Default `0.3`.
    pub mc_rr_int_lim: f64,
    /// `MC_PITCHRATE_P`. Default `0.15`.
    pub mc_pitchrate_p: f64,
    /// `MC_PITCHRATE_I`. Default `0.2`.
    pub mc_pitchrate_i: f64,
    /// `MC_PITCHRATE_D`. Default `0.003`.
    pub mc_pitchrate_d: f64,
    /// `MC_PITCHRATE_FF`. Default `0.0`.
    pub mc_pitchrate_ff: f64,
    /// `MC_PITCHRATE_K`. Default `1.0`.
    pub mc_pitchrate_k: f64,
    /// `MC_PR_INT_LIM`. Default `0.3`.
    pub mc_pr_int_lim: f64,
    /// `MC_YAWRATE_P`. Default `0.2`.
    pub mc_yawrate_p: f64,
    /// `MC_YAWRATE_I`. Default `0.1`.
    pub mc_yawrate_i: f64,
    /// `MC_YAWRATE_D`. Default `0.0`.
    pub mc_yawrate_d: f64,
    /// `MC_YAWRATE_FF`. Default `0.0`.
    pub mc_yawrate_ff: f64,
    /// `MC_YAWRATE_K`. Default `1.0`.
    pub mc_yawrate_k: f64,
    /// `MC_YR_INT_LIM`. Default `0.3`.
    pub mc_yr_int_lim: f64,
    /// `IMU_DGYRO_CUTOFF`: cutoff of the 2nd-order low-pass on the angular acceleration (the
    /// rate D input), Hz; `0` disables it. Default `20.0`.
    pub imu_dgyro_cutoff: f64,
    /// Physics steps per rate-loop tick (not a PX4 parameter). The attitude and rate loops and
    /// the mixer run every `rate_loop_divisor` physics steps; the motor commands are held in
    /// between. Default `1`: 1 kHz with the 1 ms physics step.
    pub rate_loop_divisor: u32,
    /// Rate-loop ticks per position-loop tick (not a PX4 parameter); the attitude setpoint is
    /// held in between. Default `1`.
    pub position_loop_divisor: u32,
}

impl Default for ControlParams {
    fn default() -> Self {
        RawControlParams::default().convert()
    }
}

/// [`ControlParams`] as written in TOML: PX4 parameter names as keys, PX4 units (deg, deg/s).
/// A missing key takes the PX4 default; unknown keys are an error. Each field is the PX4
/// parameter of the same name (see [`ControlParams`] for units and defaults); ranges are PX4's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default, rename_all = "SCREAMING_SNAKE_CASE")]
pub struct RawControlParams {
    pub mpc_xy_p: f64,
    pub mpc_z_p: f64,
    pub mpc_xy_vel_p_acc: f64,
    pub mpc_xy_vel_i_acc: f64,
    pub mpc_xy_vel_d_acc: f64,
    pub mpc_z_vel_p_acc: f64,
    pub mpc_z_vel_i_acc: f64,
    pub mpc_z_vel_d_acc: f64,
    pub mpc_veld_lp: f64,
    pub mpc_xy_vel_max: f64,
    pub mpc_z_vel_max_up: f64,
    pub mpc_z_vel_max_dn: f64,
    /// deg.
    pub mpc_tiltmax_air: f64,
    /// Absent: derived from the dynamics.
    pub mpc_thr_hover: Option<f64>,
    pub mpc_thr_min: f64,
    pub mpc_thr_max: f64,
    pub mpc_thr_xy_marg: f64,
    pub mc_roll_p: f64,
    pub mc_pitch_p: f64,
    pub mc_yaw_p: f64,
    pub mc_yaw_weight: f64,
    /// deg/s.
    pub mc_rollrate_max: f64,
    /// deg/s.
    pub mc_pitchrate_max: f64,
    /// deg/s.
    pub mc_yawrate_max: f64,
    pub mc_rollrate_p: f64,
    pub mc_rollrate_i: f64,
    pub mc_rollrate_d: f64,
    pub mc_rollrate_ff: f64,
    pub mc_rollrate_k: f64,
    pub mc_rr_int_lim: f64,
    pub mc_pitchrate_p: f64,
    pub mc_pitchrate_i: f64,
    pub mc_pitchrate_d: f64,
    pub mc_pitchrate_ff: f64,
    pub mc_pitchrate_k: f64,
    pub mc_pr_int_lim: f64,
    pub mc_yawrate_p: f64,
    pub mc_yawrate_i: f64,
    pub mc_yawrate_d: f64,
    pub mc_yawrate_ff: f64,
    pub mc_yawrate_k: f64,
    pub mc_yr_int_lim: f64,
    pub imu_dgyro_cutoff: f64,
    /// Not a PX4 parameter: physics steps per rate-loop tick, `1 ..= 100`.
    #[serde(rename = "rate_loop_divisor")]
    pub rate_loop_divisor: u32,
    /// Not a PX4 parameter: rate-loop ticks per position-loop tick, `1 ..= 100`.
    #[serde(rename = "position_loop_divisor")]
    pub position_loop_divisor: u32,
}

impl Default for RawControlParams {
    /// PX4's defaults (see [`ControlParams`] for each).
    fn default() -> Self {
        Self {
            mpc_xy_p: 0.95,
            mpc_z_p: 1.0,
            mpc_xy_vel_p_acc: 1.8,
            mpc_xy_vel_i_acc: 0.4,
            mpc_xy_vel_d_acc: 0.2,
            mpc_z_vel_p_acc: 4.0,
            mpc_z_vel_i_acc: 2.0,
            mpc_z_vel_d_acc: 0.0,
            mpc_veld_lp: 5.0,
            mpc_xy_vel_max: 12.0,
            mpc_z_vel_max_up: 3.0,
            mpc_z_vel_max_dn: 1.5,
            mpc_tiltmax_air: 45.0,
            mpc_thr_hover: None,
            mpc_thr_min: 0.12,
            mpc_thr_max: 1.0,
            mpc_thr_xy_marg: 0.3,
            mc_roll_p: 6.5,
            mc_pitch_p: 6.5,
            mc_yaw_p: 2.8,
            mc_yaw_weight: 0.4,
            mc_rollrate_max: 220.0,
            mc_pitchrate_max: 220.0,
            mc_yawrate_max: 200.0,
            mc_rollrate_p: 0.15,
            mc_rollrate_i: 0.2,
            mc_rollrate_d: 0.003,
            mc_rollrate_ff: 0.0,
            mc_rollrate_k: 1.0,
            mc_rr_int_lim: 0.3,
            mc_pitchrate_p: 0.15,
            mc_pitchrate_i: 0.2,
            mc_pitchrate_d: 0.003,
            mc_pitchrate_ff: 0.0,
            mc_pitchrate_k: 1.0,
            mc_pr_int_lim: 0.3,
            mc_yawrate_p: 0.2,
            mc_yawrate_i: 0.1,
            mc_yawrate_d: 0.0,
            mc_yawrate_ff: 0.0,
            mc_yawrate_k: 1.0,
            mc_yr_int_lim: 0.3,
            imu_dgyro_cutoff: 20.0,
            rate_loop_divisor: 1,
            position_loop_divisor: 1,
        }
    }
}

/// The PX4-unit view of typed parameters (deg values may differ from the originals in the last
/// bit after a rad round trip).
impl From<&ControlParams> for RawControlParams {
    fn from(p: &ControlParams) -> Self {
        Self {
            mpc_xy_p: p.mpc_xy_p,
            mpc_z_p: p.mpc_z_p,
            mpc_xy_vel_p_acc: p.mpc_xy_vel_p_acc,
            mpc_xy_vel_i_acc: p.mpc_xy_vel_i_acc,
            mpc_xy_vel_d_acc: p.mpc_xy_vel_d_acc,
            mpc_z_vel_p_acc: p.mpc_z_vel_p_acc,
            mpc_z_vel_i_acc: p.mpc_z_vel_i_acc,
            mpc_z_vel_d_acc: p.mpc_z_vel_d_acc,
            mpc_veld_lp: p.mpc_veld_lp,
            mpc_xy_vel_max: p.mpc_xy_vel_max,
            mpc_z_vel_max_up: p.mpc_z_vel_max_up,
            mpc_z_vel_max_dn: p.mpc_z_vel_max_dn,
            mpc_tiltmax_air: p.mpc_tiltmax_air_rad.to_degrees(),
            mpc_thr_hover: p.mpc_thr_hover,
            mpc_thr_min: p.mpc_thr_min,
            mpc_thr_max: p.mpc_thr_max,
            mpc_thr_xy_marg: p.mpc_thr_xy_marg,
            mc_roll_p: p.mc_roll_p,
            mc_pitch_p: p.mc_pitch_p,
            mc_yaw_p: p.mc_yaw_p,
            mc_yaw_weight: p.mc_yaw_weight,
            mc_rollrate_max: p.mc_rollrate_max_rad_s.to_degrees(),
            mc_pitchrate_max: p.mc_pitchrate_max_rad_s.to_degrees(),
            mc_yawrate_max: p.mc_yawrate_max_rad_s.to_degrees(),
            mc_rollrate_p: p.mc_rollrate_p,
            mc_rollrate_i: p.mc_rollrate_i,
            mc_rollrate_d: p.mc_rollrate_d,
            mc_rollrate_ff: p.mc_rollrate_ff,
            mc_rollrate_k: p.mc_rollrate_k,
            mc_rr_int_lim: p.mc_rr_int_lim,
            mc_pitchrate_p: p.mc_pitchrate_p,
            mc_pitchrate_i: p.mc_pitchrate_i,
            mc_pitchrate_d: p.mc_pitchrate_d,
            mc_pitchrate_ff: p.mc_pitchrate_ff,
            mc_pitchrate_k: p.mc_pitchrate_k,
            mc_pr_int_lim: p.mc_pr_int_lim,
            mc_yawrate_p: p.mc_yawrate_p,
            mc_yawrate_i: p.mc_yawrate_i,
            mc_yawrate_d: p.mc_yawrate_d,
            mc_yawrate_ff: p.mc_yawrate_ff,
            mc_yawrate_k: p.mc_yawrate_k,
            mc_yr_int_lim: p.mc_yr_int_lim,
            imu_dgyro_cutoff: p.imu_dgyro_cutoff,
            rate_loop_divisor: p.rate_loop_divisor,
            position_loop_divisor: p.position_loop_divisor,
        }
    }
}

impl RawControlParams {
    /// The unit conversion (deg -> rad), without range checks.
    fn convert(&self) -> ControlParams {
        ControlParams {
            mpc_xy_p: self.mpc_xy_p,
            mpc_z_p: self.mpc_z_p,
            mpc_xy_vel_p_acc: self.mpc_xy_vel_p_acc,
            mpc_xy_vel_i_acc: self.mpc_xy_vel_i_acc,
            mpc_xy_vel_d_acc: self.mpc_xy_vel_d_acc,
            mpc_z_vel_p_acc: self.mpc_z_vel_p_acc,
            mpc_z_vel_i_acc: self.mpc_z_vel_i_acc,
            mpc_z_vel_d_acc: self.mpc_z_vel_d_acc,
            mpc_veld_lp: self.mpc_veld_lp,
            mpc_xy_vel_max: self.mpc_xy_vel_max,
            mpc_z_vel_max_up: self.mpc_z_vel_max_up,
            mpc_z_vel_max_dn: self.mpc_z_vel_max_dn,
            mpc_tiltmax_air_rad: self.mpc_tiltmax_air.to_radians(),
            mpc_thr_hover: self.mpc_thr_hover,
            mpc_thr_min: self.mpc_thr_min,
            mpc_thr_max: self.mpc_thr_max,
            mpc_thr_xy_marg: self.mpc_thr_xy_marg,
            mc_roll_p: self.mc_roll_p,
            mc_pitch_p: self.mc_pitch_p,
            mc_yaw_p: self.mc_yaw_p,
            mc_yaw_weight: self.mc_yaw_weight,
            mc_rollrate_max_rad_s: self.mc_rollrate_max.to_radians(),
            mc_pitchrate_max_rad_s: self.mc_pitchrate_max.to_radians(),
            mc_yawrate_max_rad_s: self.mc_yawrate_max.to_radians(),
            mc_rollrate_p: self.mc_rollrate_p,
            mc_rollrate_i: self.mc_rollrate_i,
            mc_rollrate_d: self.mc_rollrate_d,
            mc_rollrate_ff: self.mc_rollrate_ff,
            mc_rollrate_k: self.mc_rollrate_k,
            mc_rr_int_lim: self.mc_rr_int_lim,
            mc_pitchrate_p: self.mc_pitchrate_p,
            mc_pitchrate_i: self.mc_pitchrate_i,
            mc_pitchrate_d: self.mc_pitchrate_d,
            mc_pitchrate_ff: self.mc_pitchrate_ff,
            mc_pitchrate_k: self.mc_pitchrate_k,
            mc_pr_int_lim: self.mc_pr_int_lim,
            mc_yawrate_p: self.mc_yawrate_p,
            mc_yawrate_i: self.mc_yawrate_i,
            mc_yawrate_d: self.mc_yawrate_d,
            mc_yawrate_ff: self.mc_yawrate_ff,
            mc_yawrate_k: self.mc_yawrate_k,
            mc_yr_int_lim: self.mc_yr_int_lim,
            imu_dgyro_cutoff: self.imu_dgyro_cutoff,
            rate_loop_divisor: self.rate_loop_divisor,
            position_loop_divisor: self.position_loop_divisor,
        }
    }
}

impl Validate for RawControlParams {
    type Valid = ControlParams;

    fn validate(self) -> Result<ControlParams, InvalidValue> {
        let checks: [(&str, f64, f64, f64); 41] = [
            ("MPC_XY_P", self.mpc_xy_p, 0.0, 2.0),
            ("MPC_Z_P", self.mpc_z_p, 0.1, 1.5),
            ("MPC_XY_VEL_P_ACC", self.mpc_xy_vel_p_acc, 1.2, 5.0),
            ("MPC_XY_VEL_I_ACC", self.mpc_xy_vel_i_acc, 0.0, 60.0),
            ("MPC_XY_VEL_D_ACC", self.mpc_xy_vel_d_acc, 0.1, 2.0),
            ("MPC_Z_VEL_P_ACC", self.mpc_z_vel_p_acc, 2.0, 15.0),
            ("MPC_Z_VEL_I_ACC", self.mpc_z_vel_i_acc, 0.2, 3.0),
            ("MPC_Z_VEL_D_ACC", self.mpc_z_vel_d_acc, 0.0, 2.0),
            ("MPC_VELD_LP", self.mpc_veld_lp, 0.0, 50.0),
            ("MPC_XY_VEL_MAX", self.mpc_xy_vel_max, 0.0, 20.0),
            ("MPC_Z_VEL_MAX_UP", self.mpc_z_vel_max_up, 0.5, 8.0),
            ("MPC_Z_VEL_MAX_DN", self.mpc_z_vel_max_dn, 0.5, 4.0),
            ("MPC_TILTMAX_AIR", self.mpc_tiltmax_air, 20.0, 89.0),
            ("MPC_THR_MIN", self.mpc_thr_min, 0.05, 0.5),
            ("MPC_THR_MAX", self.mpc_thr_max, 0.0, 1.0),
            ("MPC_THR_XY_MARG", self.mpc_thr_xy_marg, 0.0, 0.5),
            ("MC_ROLL_P", self.mc_roll_p, 0.0, 12.0),
            ("MC_PITCH_P", self.mc_pitch_p, 0.0, 12.0),
            ("MC_YAW_P", self.mc_yaw_p, 0.0, 5.0),
            ("MC_YAW_WEIGHT", self.mc_yaw_weight, 0.0, 1.0),
            ("MC_ROLLRATE_MAX", self.mc_rollrate_max, 0.0, 1800.0),
            ("MC_PITCHRATE_MAX", self.mc_pitchrate_max, 0.0, 1800.0),
            ("MC_YAWRATE_MAX", self.mc_yawrate_max, 0.0, 1800.0),
            ("MC_ROLLRATE_P", self.mc_rollrate_p, 0.01, 0.5),
            ("MC_ROLLRATE_I", self.mc_rollrate_i, 0.0, 10.0),
            ("MC_ROLLRATE_D", self.mc_rollrate_d, 0.0, 0.01),
            ("MC_ROLLRATE_FF", self.mc_rollrate_ff, 0.0, 10.0),
            ("MC_ROLLRATE_K", self.mc_rollrate_k, 0.01, 5.0),
            ("MC_RR_INT_LIM", self.mc_rr_int_lim, 0.0, 10.0),
            ("MC_PITCHRATE_P", self.mc_pitchrate_p, 0.01, 0.6),
            ("MC_PITCHRATE_I", self.mc_pitchrate_i, 0.0, 10.0),
            ("MC_PITCHRATE_D", self.mc_pitchrate_d, 0.0, 0.1),
            ("MC_PITCHRATE_FF", self.mc_pitchrate_ff, 0.0, 10.0),
            ("MC_PITCHRATE_K", self.mc_pitchrate_k, 0.01, 5.0),
            ("MC_PR_INT_LIM", self.mc_pr_int_lim, 0.0, 10.0),
            ("MC_YAWRATE_P", self.mc_yawrate_p, 0.0, 0.6),
            ("MC_YAWRATE_I", self.mc_yawrate_i, 0.0, 10.0),
            ("MC_YAWRATE_D", self.mc_yawrate_d, 0.0, 0.1),
            ("MC_YAWRATE_FF", self.mc_yawrate_ff, 0.0, 10.0),
            ("MC_YAWRATE_K", self.mc_yawrate_k, 0.01, 5.0),
            ("MC_YR_INT_LIM", self.mc_yr_int_lim, 0.0, 10.0),
        ];
        for (key, value, lo, hi) in checks {
            check_range(key, value, lo..=hi)?;
        }
        check_range("IMU_DGYRO_CUTOFF", self.imu_dgyro_cutoff, 0.0..=1000.0)?;
        if let Some(h) = self.mpc_thr_hover {
            check_range("MPC_THR_HOVER", h, 0.1..=0.8)?;
        }
        if self.mpc_thr_max <= self.mpc_thr_min {
            return Err(InvalidValue::new(
                "MPC_THR_MAX",
                self.mpc_thr_max,
                format!("above MPC_THR_MIN = {}", self.mpc_thr_min),
            ));
        }
        check_range("rate_loop_divisor", self.rate_loop_divisor, 1..=100)?;
        check_range("position_loop_divisor", self.position_loop_divisor, 1..=100)?;
        Ok(self.convert())
    }
}
