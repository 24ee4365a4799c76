#!/usr/bin/env python3
"""The NumPy baseline of `lab bench --only quad`: the same quadrotor model and the same mission,
vectorised over vehicles.

Model (the Rust one of `sitl::dynamics` and `sitl::control`, written again with NumPy arrays of
shape (N, ...), one row per vehicle):

- Dynamics: 6-DoF rigid body, quaternion attitude (body FRD -> NED), PX4 Iris parameters (mass
  1.5 kg, inertia diag 0.029125/0.029125/0.055225 kg m^2, thrust coefficient 5.84e-6 N/(rad/s)^2,
  moment constant 0.06 m, max rotor speed 1100 rad/s, the four Iris rotor positions), first-order
  motor lag (12.5 ms up / 25 ms down) with the thrust-linear command mapping, linear body drag
  (0.55, 0.55, 0) N s/m, gravity, ground contact; classic RK4 at 1 kHz over the 17 states
  (position, velocity, quaternion, body rates, rotor speeds) packed in one (N, 17) array.
- Controller: the PX4 cascade with PX4 default gains, every loop at 1 kHz: position P ->
  velocity PID (D on the low-passed velocity derivative, vertical anti-windup, vertical thrust
  priority with the horizontal margin, horizontal tracking anti-windup) -> thrust vector and yaw
  -> `bodyzToAttitude` -> quaternion attitude P (reduced attitude, yaw weight) -> body-rate PID
  (D on the 2nd-order low-passed angular acceleration, saturation-aware integrator) -> the X
  mixer with PX4's normalisation and sequential desaturation (airmode off).

Two things of the Rust controller are not reproduced because the mission never reaches them:
a vehicle whose state is not finite gets zero commands here as there, but its controller state
is not frozen; and setpoints are not sanitised (they are built finite). The loop divisors are
fixed at 1 (the default: every loop at the physics rate).

Mission (identical in `lab/src/bench/quad.rs`): vehicle i starts on the ground at north
5 (i mod 10) m, east 5 (i div 10) m, heading 0; for the first 4 s it takes off to 10 m holding
its home position with the heading of leg 0; from then on, every simulated second k it flies a
new horizontal velocity at 10 m altitude, speed 1 + 4 u1 m/s towards heading 2 pi u2 - pi, nose
first, with (u1, u2) from a SplitMix64 hash of (vehicle, k).

Usage:
    quad_numpy.py [--vehicles N] [--seconds S]   prints one JSON object with
                                                 numpy_quad_vehicle_steps_per_s
    quad_numpy.py --vehicles N --trace STEPS      prints the trajectory (for the parity test)

Timing: a warm-up of S/4 wall seconds, then whole steps until S wall seconds have passed; the
figure is vehicles * steps / wall seconds of the measured window. One process, one thread.

Environment: on some processors the machine sets OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE because
old OpenBLAS builds misbehave there, and they can slow NumPy's BLAS kernels. This model is made of
small elementwise operations on (N,) and (N, k) arrays; the only matrix products are two of an
(N, 4) array by a constant 4 x 4 matrix per step, far too small for the BLAS kernel choice to
matter. So the environment is left exactly as it is, with nothing set or unset.
"""

import argparse
import json
import math
import sys
import time

import numpy as np

# ----- the mission (same numbers as lab/src/bench/quad.rs) -----
PHYSICS_HZ = 1000
TAKEOFF_STEPS = 4000
LEG_STEPS = 1000
ALTITUDE_M = 10.0
GRID_M = 5.0
GRID_COLUMNS = 10
MISSION_SEED = 0x005E_ED0F_1415
TRACE_EVERY = 10

MASK64 = (1 << 64) - 1


def splitmix64(x):
    """SplitMix64 (Steele, Lea, Flood 2014), as Rust computes it with wrapping u64 arithmetic."""
    x = (x + 0x9E3779B97F4A7C15) & MASK64
    z = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def leg(vehicle, k):
    """(speed m/s, heading rad) of vehicle `vehicle` in leg `k`."""
    key = MISSION_SEED ^ ((vehicle * 0x9E3779B97F4A7C15) & MASK64) ^ ((k * 0xD1B54A32D192ED03) & MASK64)
    a = splitmix64(key)
    b = splitmix64(a)
    u1 = (a >> 11) * 2.0**-53
    u2 = (b >> 11) * 2.0**-53
    return 1.0 + 4.0 * u1, math.tau * u2 - math.pi


def home(vehicle):
    return GRID_M * (vehicle % GRID_COLUMNS), GRID_M * (vehicle // GRID_COLUMNS)


# ----- PX4 Iris dynamics (sitl::dynamics::DynamicsParams::default) -----
MASS_KG = 1.5
INERTIA = np.array([0.029125, 0.029125, 0.055225])
THRUST_COEFF = 5.84e-6
MOMENT_CONST_M = 0.06
W_MAX = 1100.0
TAU_UP_S = 0.0125
TAU_DOWN_S = 0.025
# (x FRD m, y FRD m, yaw sign: +1 CCW, -1 CW), PX4 quad-X motor order.
ROTORS = [(0.13, 0.22, 1.0), (-0.13, -0.20, 1.0), (0.13, -0.22, -1.0), (-0.13, 0.20, -1.0)]
DRAG = np.array([0.55, 0.55, 0.0])
GRAVITY = 9.80665
INV_MASS = 1.0 / MASS_KG
DT = 1.0 / PHYSICS_HZ

# ----- PX4 default gains (sitl::control::ControlParams::default) -----
PX4 = {
    "MPC_XY_P": 0.95, "MPC_Z_P": 1.0,
    "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4, "MPC_XY_VEL_D_ACC": 0.2,
    "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0, "MPC_Z_VEL_D_ACC": 0.0,
    "MPC_VELD_LP": 5.0, "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5,
    "MPC_TILTMAX_AIR": 45.0, "MPC_THR_MIN": 0.12, "MPC_THR_MAX": 1.0, "MPC_THR_XY_MARG": 0.3,
    "MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5, "MC_YAW_P": 2.8, "MC_YAW_WEIGHT": 0.4,
    "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0,
    "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_FF": 0.0,
    "MC_ROLLRATE_K": 1.0, "MC_RR_INT_LIM": 0.3,
    "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003, "MC_PITCHRATE_FF": 0.0,
    "MC_PITCHRATE_K": 1.0, "MC_PR_INT_LIM": 0.3,
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_YAWRATE_FF": 0.0,
    "MC_YAWRATE_K": 1.0, "MC_YR_INT_LIM": 0.3,
    "IMU_DGYRO_CUTOFF": 20.0,
}
ONE_G = 9.80665
MIN_THRUST_VECTOR = 1e-3
MAX_YAW_LEAD_RAD = 0.5
I_FACTOR_RATE = 400.0 * math.pi / 180.0
YAW_MARGIN = 0.15
MIN_DESATURATION_ENTRY = 0.2
F32_EPS = float(np.finfo(np.float32).eps)
F64_EPS = float(np.finfo(np.float64).eps)


def effectiveness():
    """Rows roll, pitch, yaw torque and thrust; column i: unit command on rotor i."""
    t = THRUST_COEFF * W_MAX * W_MAX
    b = np.zeros((4, 4))
    for i, (x, y, s) in enumerate(ROTORS):
        b[0, i] = -y * t
        b[1, i] = x * t
        b[2, i] = s * MOMENT_CONST_M * t
        b[3, i] = t
    return b


def mixer_matrices():
    """(mix, normalised effectiveness) as sitl::control::Mixer::new builds them."""
    b = effectiveness()
    mix = np.linalg.inv(b)

    def rp_scale(j):
        n = float(np.count_nonzero(np.abs(mix[:, j]) > 1e-3))
        return math.sqrt(float(mix[:, j] @ mix[:, j]) / (n / 2.0)) if n > 0 else 1.0

    scale = np.array([max(rp_scale(0), rp_scale(1))] * 2 + [mix[:, 2].max(), np.abs(mix[:, 3]).sum() / 4.0])
    mix = mix / scale[None, :]
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix, b * scale[:, None]


def lowpass1_alpha(cutoff_hz, dt):
    if 0.0 < cutoff_hz < 0.5 / dt:
        return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))
    return 1.0


def lowpass2_coeffs(cutoff_hz, dt):
    sample_hz = 1.0 / dt
    if not 0.0 < cutoff_hz < 0.5 * sample_hz:
        return None
    ohm = math.tan(math.pi * cutoff_hz / sample_hz)
    k = 2.0 * math.cos(math.pi / 4.0) * ohm
    c = 1.0 + k + ohm * ohm
    b0 = ohm * ohm / c
    return b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - k + ohm * ohm) / c


# ----- quaternion helpers on component arrays (w, x, y, z), each of shape (N,) -----
def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def rotate(q, v):
    """q * v for a unit quaternion q (nalgebra's formula: t = 2 u x v; v + w t + u x t)."""
    u = q[1:]
    t = cross(u, v)
    t = (2.0 * t[0], 2.0 * t[1], 2.0 * t[2])
    c = cross(u, t)
    return (t[0] * q[0] + c[0] + v[0], t[1] * q[0] + c[1] + v[1], t[2] * q[0] + c[2] + v[2])


def rotate_inverse(q, v):
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


def body_z_in_world(q):
    """q * (0, 0, 1) for a unit quaternion: the third column of its rotation matrix."""
    w, x, y, z = q
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)


def world_z_in_body(q):
    """q^-1 * (0, 0, 1) for a unit quaternion: the third row of its rotation matrix."""
    w, x, y, z = q
    return 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)


def canonical(q):
    """PX4 canonicalize: the sign making the first non-negligible element positive."""
    w, x, y, z = q
    lead = np.where(np.abs(w) > F64_EPS, w, np.where(np.abs(x) > F64_EPS, x, np.where(np.abs(y) > F64_EPS, y, z)))
    sign = np.where(lead < 0.0, -1.0, 1.0)
    return (w * sign, x * sign, y * sign, z * sign)


def yaw_of(q):
    return np.arctan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))


def wrap_pi(a):
    return np.mod(a + math.pi, math.tau) - math.pi


class Swarm:
    """N quadrotors with their controllers, as arrays."""

    def __init__(self, n, params=None):
        p = dict(PX4)
        if params:
            p.update(params)
        self.n = n
        # --- dynamics state: [p(3) v(3) q(4: w x y z) W(3) rotor speeds(4)] per row ---
        self.x = np.zeros((n, 17))
        self.x[:, 6] = 1.0
        for i in range(n):
            self.x[i, 0], self.x[i, 1] = home(i)
        self.landed = np.ones(n, dtype=bool)
        j = INERTIA
        self.inv_inertia = 1.0 / j
        # (4, 4): rotor speeds squared @ this = (roll, pitch, yaw torque, thrust)
        self.wrench_matrix = np.array([[-y * THRUST_COEFF, x * THRUST_COEFF, s * MOMENT_CONST_M * THRUST_COEFF,
                                        THRUST_COEFF] for x, y, s in ROTORS])
        self.weight = MASS_KG * GRAVITY
        # --- controller constants ---
        self.hover = min(max(self.weight / (4.0 * THRUST_COEFF * W_MAX * W_MAX), 0.1), 0.8)
        self.pos_p = np.array([p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"]])
        self.vel_p = np.array([p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"]])
        self.vel_i = np.array([p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"]])
        self.vel_d = np.array([p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"]])
        self.lim_vel_xy = p["MPC_XY_VEL_MAX"]
        self.lim_vel_up = p["MPC_Z_VEL_MAX_UP"]
        self.lim_vel_dn = p["MPC_Z_VEL_MAX_DN"]
        self.lim_thr_min = max(p["MPC_THR_MIN"], MIN_THRUST_VECTOR)
        self.lim_thr_max = p["MPC_THR_MAX"]
        self.lim_thr_xy_margin = p["MPC_THR_XY_MARG"]
        tilt = math.radians(p["MPC_TILTMAX_AIR"])
        self.cos_tilt, self.sin_tilt = math.cos(tilt), math.sin(tilt)
        self.veld_alpha = lowpass1_alpha(p["MPC_VELD_LP"], DT)
        yaw_weight = min(max(p["MC_YAW_WEIGHT"], 0.0), 1.0)
        self.yaw_weight = yaw_weight
        yaw_gain = p["MC_YAW_P"] / yaw_weight if yaw_weight > 1e-4 else p["MC_YAW_P"]
        self.att_gain = np.array([p["MC_ROLL_P"], p["MC_PITCH_P"], yaw_gain])
        self.rate_limit = np.radians([p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"]])
        k = np.array([p["MC_ROLLRATE_K"], p["MC_PITCHRATE_K"], p["MC_YAWRATE_K"]])
        self.rate_p = np.array([p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"]]) * k
        self.rate_i = np.array([p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"]]) * k
        self.rate_d = np.array([p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], p["MC_YAWRATE_D"]]) * k
        self.rate_ff = np.array([p["MC_ROLLRATE_FF"], p["MC_PITCHRATE_FF"], p["MC_YAWRATE_FF"]])
        self.rate_int_lim = np.array([p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"]])
        self.dgyro = lowpass2_coeffs(p["IMU_DGYRO_CUTOFF"], DT)
        self.mix, self.mix_effectiveness = mixer_matrices()
        active = np.abs(self.mix) >= MIN_DESATURATION_ENTRY
        self.mix_inv_active = np.where(active, 1.0 / np.where(active, self.mix, 1.0), 0.0)
        # --- controller state ---
        self.vel_int = np.zeros((n, 3))
        self.vel_dot_y = np.zeros((n, 3))
        self.vel_dot_init = np.zeros(n, dtype=bool)
        self.prev_vel = np.zeros((n, 3))
        self.has_prev_vel = np.zeros(n, dtype=bool)
        self.yaw_sp_int = np.zeros(n)
        self.has_yaw_sp_int = np.zeros(n, dtype=bool)
        self.rate_int = np.zeros((n, 3))
        self.sat_pos = np.zeros((n, 3), dtype=bool)
        self.sat_neg = np.zeros((n, 3), dtype=bool)
        self.dgyro_d1 = np.zeros((n, 3))
        self.dgyro_d2 = np.zeros((n, 3))
        self.dgyro_init = np.zeros(n, dtype=bool)
        self.prev_rates = np.zeros((n, 3))
        self.has_prev_rates = np.zeros(n, dtype=bool)
        # --- setpoints (Option fields as value + mask) ---
        self.sp_pos = np.zeros((n, 3))
        self.sp_has_pos_xy = np.zeros(n, dtype=bool)
        self.sp_has_pos_z = np.zeros(n, dtype=bool)
        self.sp_vel = np.zeros((n, 3))
        self.sp_has_vel_xy = np.zeros(n, dtype=bool)
        self.sp_has_vel_z = np.zeros(n, dtype=bool)
        self.sp_yaw = np.zeros(n)
        self.sp_has_yaw = np.zeros(n, dtype=bool)
        self.sp_yaw_rate = np.zeros(n)
        self.sp_has_yaw_rate = np.zeros(n, dtype=bool)
        self.steps = 0
        self.last_commands = np.zeros((n, 4))

    # ----- mission -----
    def update_setpoints(self):
        """At a leg boundary: the mission's setpoint of every vehicle (plain Python, once per
        simulated second, as the Rust bench does)."""
        step = self.steps
        if step % LEG_STEPS != 0:
            return
        k = step // LEG_STEPS
        takeoff = step < TAKEOFF_STEPS
        for i in range(self.n):
            speed, heading = leg(i, 0 if takeoff else k)
            if takeoff:
                n, e = home(i)
                self.sp_pos[i] = (n, e, -ALTITUDE_M)
                self.sp_vel[i] = 0.0
            else:
                self.sp_pos[i, 2] = -ALTITUDE_M
                self.sp_vel[i, 0] = speed * math.cos(heading)
                self.sp_vel[i, 1] = speed * math.sin(heading)
            self.sp_yaw[i] = heading
        self.sp_has_pos_xy[:] = takeoff
        self.sp_has_pos_z[:] = True
        self.sp_has_vel_xy[:] = not takeoff
        self.sp_has_vel_z[:] = False
        self.sp_has_yaw[:] = True
        self.sp_has_yaw_rate[:] = False

    # ----- position loop (PX4 PositionControl) -----
    def constrain_xy(self, v0x, v0y, v1x, v1y, vmax):
        if vmax <= 0.0:
            z = np.zeros_like(v0x)
            return z, z
        sx, sy = v0x + v1x, v0y + v1y
        n0 = np.sqrt(v0x * v0x + v0y * v0y)
        n1 = np.sqrt(v1x * v1x + v1y * v1y)
        nsum = np.sqrt(sx * sx + sy * sy)
        dx, dy = v1x - v0x, v1y - v0y
        u1x, u1y = v1x / n1, v1y / n1
        m = u1x * v0x + u1y * v0y
        c = v0x * v0x + v0y * v0y - vmax * vmax
        s = -m + np.sqrt(m * m - c)
        case_v0 = (n0 >= vmax) | (np.sqrt(dx * dx + dy * dy) < 0.001)
        case_v1 = n0 < 0.001
        ox = np.where(nsum <= vmax, sx, np.where(case_v0, v0x / n0 * vmax,
                                                 np.where(case_v1, u1x * vmax, v0x + u1x * s)))
        oy = np.where(nsum <= vmax, sy, np.where(case_v0, v0y / n0 * vmax,
                                                 np.where(case_v1, u1y * vmax, v0y + u1y * s)))
        return ox, oy

    def position_control(self, q):
        pos = self.x[:, 0:3]
        vel = self.x[:, 3:6]
        landed = self.landed
        raw_vel_dot = np.where(self.has_prev_vel[:, None], (vel - self.prev_vel) / DT, 0.0)
        self.prev_vel = vel.copy()
        self.has_prev_vel[:] = True
        vel_dot = np.where(self.vel_dot_init[:, None],
                           self.vel_dot_y + (raw_vel_dot - self.vel_dot_y) * self.veld_alpha, raw_vel_dot)
        self.vel_dot_y = vel_dot
        self.vel_dot_init[:] = True

        thr_min = np.where(landed, MIN_THRUST_VECTOR, self.lim_thr_min)
        self.vel_int = np.where(landed[:, None], 0.0, self.vel_int)

        sp_pos = self.sp_pos
        vsp_pos_x = np.where(self.sp_has_pos_xy, (sp_pos[:, 0] - pos[:, 0]) * self.pos_p[0], 0.0)
        vsp_pos_y = np.where(self.sp_has_pos_xy, (sp_pos[:, 1] - pos[:, 1]) * self.pos_p[1], 0.0)
        vsp_pos_z = np.where(self.sp_has_pos_z, (sp_pos[:, 2] - pos[:, 2]) * self.pos_p[2], 0.0)
        ff_x = np.where(self.sp_has_vel_xy, self.sp_vel[:, 0], 0.0)
        ff_y = np.where(self.sp_has_vel_xy, self.sp_vel[:, 1], 0.0)
        ff_z = np.where(self.sp_has_vel_z, self.sp_vel[:, 2], 0.0)
        vsp_x, vsp_y = self.constrain_xy(vsp_pos_x, vsp_pos_y, ff_x, ff_y, self.lim_vel_xy)
        vsp_z = np.minimum(np.maximum(vsp_pos_z + ff_z, -self.lim_vel_up), self.lim_vel_dn)
        vel_sp = np.stack((vsp_x, vsp_y, vsp_z), axis=-1)

        vel_err = vel_sp - vel
        acc_sp = vel_err * self.vel_p + self.vel_int - vel_dot * self.vel_d
        ax, ay, az = acc_sp[:, 0], acc_sp[:, 1], acc_sp[:, 2]

        # acceleration -> thrust vector (MPC_ACC_DECOUPLE), tilt limited
        bx, by, bz = -ax, -ay, np.full_like(ax, ONE_G)
        nb = np.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / nb, by / nb, bz / nb
        hn = np.sqrt(bx * bx + by * by)
        tilted = bz < self.cos_tilt
        has_dir = hn > F64_EPS
        dx = np.where(has_dir, bx / hn, 1.0)
        dy = np.where(has_dir, by / hn, 0.0)
        bx = np.where(tilted, self.sin_tilt * dx, bx)
        by = np.where(tilted, self.sin_tilt * dy, by)
        bz = np.where(tilted, self.cos_tilt, bz)
        collective = (az * (self.hover / ONE_G) - self.hover) / bz
        collective = np.minimum(collective, -thr_min)
        tx, ty, tz = bx * collective, by * collective, bz * collective

        # vertical anti-windup
        ez = vel_err[:, 2]
        stop_z = ((tz >= -thr_min) & (ez >= 0.0)) | ((tz <= -self.lim_thr_max) & (ez <= 0.0))
        ez = np.where(stop_z, 0.0, ez)

        # vertical priority, horizontal margin
        thr_xy_norm = np.sqrt(tx * tx + ty * ty)
        thr_max_sq = self.lim_thr_max * self.lim_thr_max
        allocated_xy = np.minimum(thr_xy_norm, self.lim_thr_xy_margin)
        thr_z_max_sq = thr_max_sq - allocated_xy * allocated_xy
        tz = np.maximum(tz, -np.sqrt(np.maximum(thr_z_max_sq, 0.0)))
        thr_max_xy_sq = thr_max_sq - tz * tz
        thr_max_xy = np.sqrt(np.maximum(thr_max_xy_sq, 0.0))
        over = thr_xy_norm > thr_max_xy
        scale = np.where(over, thr_max_xy / thr_xy_norm, 1.0)
        tx = np.where(over, tx * scale, tx)
        ty = np.where(over, ty * scale, ty)

        # horizontal tracking anti-windup
        gain = ONE_G / self.hover
        apx, apy = tx * gain, ty * gain
        use_produced = ax * ax + ay * ay > apx * apx + apy * apy
        alx = np.where(use_produced, apx, ax)
        aly = np.where(use_produced, apy, ay)
        arw_gain = 2.0 / self.vel_p[0]
        ex = vel_err[:, 0] - (ax - alx) * arw_gain
        ey = vel_err[:, 1] - (ay - aly) * arw_gain
        err = np.stack((ex, ey, ez), axis=-1)

        integrate = ~landed & np.isfinite(err).all(axis=-1)
        vel_int = np.where(integrate[:, None], self.vel_int + err * self.vel_i * DT, self.vel_int)
        vel_int[:, 2] = vel_int[:, 2].clip(-ONE_G, ONE_G)
        self.vel_int = vel_int

        # heading
        yaw = yaw_of(q)
        rate_only = ~self.sp_has_yaw & self.sp_has_yaw_rate
        previous = np.where(self.has_yaw_sp_int, self.yaw_sp_int, yaw)
        lead = wrap_pi(previous + self.sp_yaw_rate * DT - yaw)
        integrated = wrap_pi(yaw + lead.clip(-MAX_YAW_LEAD_RAD, MAX_YAW_LEAD_RAD))
        self.yaw_sp_int = np.where(rate_only, integrated, 0.0)
        self.has_yaw_sp_int = rate_only
        yaw_sp = np.where(self.sp_has_yaw, self.sp_yaw, np.where(rate_only, integrated, yaw))

        q_sp = self.thrust_to_attitude(tx, ty, tz, yaw_sp)
        thrust = np.sqrt(tx * tx + ty * ty + tz * tz)
        yaw_rate_ff = np.where(self.sp_has_yaw_rate, self.sp_yaw_rate, 0.0)
        return q_sp, thrust, yaw_rate_ff

    @staticmethod
    def thrust_to_attitude(tx, ty, tz, yaw):
        """PX4 bodyzToAttitude(-thr_sp, yaw), then nalgebra's rotation matrix -> quaternion."""
        zx, zy, zz = -tx, -ty, -tz
        tiny = zx * zx + zy * zy + zz * zz < F64_EPS
        zx = np.where(tiny, 0.0, zx)
        zy = np.where(tiny, 0.0, zy)
        zz = np.where(tiny, 1.0, zz)
        nz = np.sqrt(zx * zx + zy * zy + zz * zz)
        zx, zy, zz = zx / nz, zy / nz, zz / nz
        ycx, ycy = -np.sin(yaw), np.cos(yaw)
        # y_c x body_z with y_c = (ycx, ycy, 0)
        xx, xy, xz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
        flip = np.where(zz < 0.0, -1.0, 1.0)
        xx, xy, xz = xx * flip, xy * flip, xz * flip
        horizontal = np.abs(zz) < 1e-6
        xx = np.where(horizontal, 0.0, xx)
        xy = np.where(horizontal, 0.0, xy)
        xz = np.where(horizontal, 1.0, xz)
        nx = np.sqrt(xx * xx + xy * xy + xz * xz)
        xx, xy, xz = xx / nx, xy / nx, xz / nx
        yx, yy, yz = cross((zx, zy, zz), (xx, xy, xz))
        # R = [x y z] as columns: R[r][c]
        r00, r01, r02 = xx, yx, zx
        r10, r11, r12 = xy, yy, zy
        r20, r21, r22 = xz, yz, zz
        tr = r00 + r11 + r22
        d0 = np.sqrt(tr + 1.0) * 2.0
        d1 = np.sqrt(1.0 + r00 - r11 - r22) * 2.0
        d2 = np.sqrt(1.0 + r11 - r00 - r22) * 2.0
        d3 = np.sqrt(1.0 + r22 - r00 - r11) * 2.0
        c0 = (0.25 * d0, (r21 - r12) / d0, (r02 - r20) / d0, (r10 - r01) / d0)
        c1 = ((r21 - r12) / d1, 0.25 * d1, (r01 + r10) / d1, (r02 + r20) / d1)
        c2 = ((r02 - r20) / d2, (r01 + r10) / d2, 0.25 * d2, (r12 + r21) / d2)
        c3 = ((r10 - r01) / d3, (r02 + r20) / d3, (r12 + r21) / d3, 0.25 * d3)
        b0 = tr > 0.0
        b1 = (r00 > r11) & (r00 > r22)
        b2 = r11 > r22
        return tuple(np.where(b0, a, np.where(b1, b, np.where(b2, c, d))) for a, b, c, d in zip(c0, c1, c2, c3))

    # ----- attitude loop (PX4 AttitudeControl) -----
    def attitude_control(self, q, qd, yaw_rate_ff):
        e_z = body_z_in_world(q)
        e_z_d = body_z_in_world(qd)
        arc = self.shortest_arc(e_z, e_z_d)
        full = (np.abs(arc[1]) > 1.0 - 1e-5) | (np.abs(arc[2]) > 1.0 - 1e-5)
        red = qmul(arc, q)
        qd_red = tuple(np.where(full, a, b) for a, b in zip(qd, red))
        q_mix = canonical(qmul((qd_red[0], -qd_red[1], -qd_red[2], -qd_red[3]), qd))
        mw = q_mix[0].clip(-1.0, 1.0)
        mk = q_mix[3].clip(-1.0, 1.0)
        zero = np.zeros_like(mw)
        yaw_part = (np.cos(self.yaw_weight * np.arccos(mw)), zero, zero, np.sin(self.yaw_weight * np.arcsin(mk)))
        qd_weighted = qmul(qd_red, yaw_part)
        qe = canonical(qmul((q[0], -q[1], -q[2], -q[3]), qd_weighted))
        lim = self.rate_limit
        ff = np.minimum(np.maximum(yaw_rate_ff, -lim[2]), lim[2])
        down = world_z_in_body(q)
        rate_sp = np.stack([2.0 * qe[i + 1] * self.att_gain[i] + down[i] * ff for i in range(3)], axis=-1)
        return np.minimum(np.maximum(rate_sp, -lim), lim)

    @staticmethod
    def shortest_arc(src, dst):
        c = cross(src, dst)
        dot = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
        cn = np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        opposite = (cn < 1e-5) & (dot < 0.0)
        sq = lambda v: v[0] * v[0] + v[1] * v[1] + v[2] * v[2]  # noqa: E731
        w = dot + np.sqrt(sq(src) * sq(dst))
        if opposite.any():
            ax, ay, az = np.abs(src[0]), np.abs(src[1]), np.abs(src[2])
            c_a = (np.zeros_like(ax), src[2], -src[1])
            c_b = (src[1], -src[0], np.zeros_like(ax))
            c_c = (-src[2], np.zeros_like(ax), src[0])
            pick_a = (ax < ay) & (ax < az)
            pick_b1 = (ax < ay) & ~(ax < az)
            pick_c = ~(ax < ay) & (ay < az)
            alt = tuple(np.where(pick_a, a, np.where(pick_b1, b, np.where(pick_c, cc, b)))
                        for a, b, cc in zip(c_a, c_b, c_c))
            an = np.sqrt(sq(alt))
            alt = tuple(a / an for a in alt)
            c = tuple(np.where(opposite, a, b) for a, b in zip(alt, c))
            w = np.where(opposite, 0.0, w)
        n = np.sqrt(w * w + c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        ok = n > 0.0
        safe = np.where(ok, n, 1.0)
        return (np.where(ok, w / safe, 1.0), np.where(ok, c[0] / safe, 0.0),
                np.where(ok, c[1] / safe, 0.0), np.where(ok, c[2] / safe, 0.0))

    # ----- rate loop (PX4 RateControl) -----
    def rate_control(self, rates, rates_sp):
        raw_accel = np.where(self.has_prev_rates[:, None], (rates - self.prev_rates) / DT, 0.0)
        self.prev_rates = rates.copy()
        self.has_prev_rates[:] = True
        if self.dgyro is None:
            accel = raw_accel
        else:
            b0, b1, b2, a1, a2 = self.dgyro
            init = raw_accel / (b0 + b1 + b2)
            fresh = ~self.dgyro_init[:, None]
            d1 = np.where(fresh, init, self.dgyro_d1)
            d2 = np.where(fresh, init, self.dgyro_d2)
            self.dgyro_init[:] = True
            d0 = raw_accel - d1 * a1 - d2 * a2
            accel = d0 * b0 + d1 * b1 + d2 * b2
            self.dgyro_d2 = d1
            self.dgyro_d1 = d0
        err = rates_sp - rates
        torque = self.rate_p * err + self.rate_int - self.rate_d * accel + self.rate_ff * rates_sp
        e = np.where(self.sat_pos, np.minimum(err, 0.0), err)
        e = np.where(self.sat_neg, np.maximum(e, 0.0), e)
        f = e / I_FACTOR_RATE
        i_factor = np.maximum(1.0 - f * f, 0.0)
        nxt = self.rate_int + i_factor * self.rate_i * e * DT
        ok = ~self.landed[:, None] & np.isfinite(nxt)
        self.rate_int = np.where(ok, np.minimum(np.maximum(nxt, -self.rate_int_lim), self.rate_int_lim),
                                 self.rate_int)
        return torque

    # ----- mixer (PX4 control allocation, sequential desaturation, airmode off) -----
    @staticmethod
    def desaturation_gain(u, inv_d, umax):
        """PX4 computeDesaturationGain; `inv_d` is 1/d, 0 where |d| is too small to use."""
        # (bound - u) / d for the commands out of 0..=umax, 0 for the others.
        k = (u.clip(0.0, umax) - u) * inv_d
        k0, k1, k2, k3 = k[:, 0], k[:, 1], k[:, 2], k[:, 3]
        # Column-wise rather than k.min(axis=-1): much faster on a (N, 4) array.
        k_min = np.minimum(np.minimum(k0, k1), np.minimum(k2, k3))
        k_max = np.maximum(np.maximum(k0, k1), np.maximum(k2, k3))
        return np.minimum(k_min, 0.0) + np.maximum(k_max, 0.0)

    def desaturate(self, u, j, umax, reduce_only):
        d, inv_d = self.mix[:, j], self.mix_inv_active[:, j]
        k = self.desaturation_gain(u, inv_d, umax)
        skip = (k > 0.0) if reduce_only else None
        if reduce_only:
            k = np.where(skip, 0.0, k)
        u1 = u + d * k[:, None]
        k2 = 0.5 * self.desaturation_gain(u1, inv_d, umax)
        if reduce_only:
            k2 = np.where(skip, 0.0, k2)
        return u1 + d * k2[:, None]

    def mixer(self, torque, thrust):
        demand = np.concatenate((torque, thrust[:, None]), axis=-1)
        demand = np.where(np.isfinite(demand), demand, 0.0)
        m = self.mix
        roll, pitch, yaw, thr = m[:, 0], m[:, 1], m[:, 2], m[:, 3]
        u = thr * demand[:, 3:4] + roll * demand[:, 0:1] + pitch * demand[:, 1:2]
        u = self.desaturate(u, 3, 1.0, True)
        u = self.desaturate(u, 0, 1.0, False)
        u = self.desaturate(u, 1, 1.0, False)
        u = u + yaw * demand[:, 2:3]
        u = self.desaturate(u, 2, 1.0 + YAW_MARGIN, False)
        u = self.desaturate(u, 3, 1.0, True)
        u = u.clip(0.0, 1.0)
        unallocated = demand - u @ self.mix_effectiveness.T
        un = unallocated[:, :3]
        ux, uy, uz = un[:, 0], un[:, 1], un[:, 2]
        saturated = (ux * ux + uy * uy + uz * uz >= 1e-6)[:, None]
        self.sat_pos = saturated & (un > F32_EPS)
        self.sat_neg = saturated & (un < -F32_EPS)
        return u

    def control(self):
        """sitl::control::Controller::update for every vehicle: the motor commands."""
        x = self.x
        q = (x[:, 6], x[:, 7], x[:, 8], x[:, 9])
        q_sp, thrust, yaw_rate_ff = self.position_control(q)
        rates_sp = self.attitude_control(q, q_sp, yaw_rate_ff)
        torque = self.rate_control(x[:, 10:13], rates_sp)
        u = self.mixer(torque, thrust)
        finite = np.isfinite(x).all(axis=-1)
        return np.where(finite[:, None], u, 0.0)

    # ----- dynamics (sitl::dynamics::Quadrotor::step) -----
    def derivative(self, x, w_cmd, out):
        v = (x[:, 3], x[:, 4], x[:, 5])
        qw, qx, qy, qz = x[:, 6], x[:, 7], x[:, 8], x[:, 9]
        wx, wy, wz = x[:, 10], x[:, 11], x[:, 12]
        r = x[:, 13:17]
        # roll, pitch, yaw torque and total thrust in one (N, 4) x (4, 4) product
        wrench = (r * r) @ self.wrench_matrix
        torque, thrust = wrench[:, 0:3], wrench[:, 3]
        n = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qu = (qw / n, qx / n, qy / n, qz / n)
        vb = rotate_inverse(qu, v)
        force = (-DRAG[0] * vb[0], -DRAG[1] * vb[1], -thrust - DRAG[2] * vb[2])
        acc = rotate(qu, force)
        out[:, 0:3] = x[:, 3:6]
        out[:, 3] = acc[0] * INV_MASS
        out[:, 4] = acc[1] * INV_MASS
        out[:, 5] = acc[2] * INV_MASS + GRAVITY
        j = INERTIA
        jw = (j[0] * wx, j[1] * wy, j[2] * wz)
        gyro = cross((wx, wy, wz), jw)
        out[:, 10] = (torque[:, 0] - gyro[0]) * self.inv_inertia[0]
        out[:, 11] = (torque[:, 1] - gyro[1]) * self.inv_inertia[1]
        out[:, 12] = (torque[:, 2] - gyro[2]) * self.inv_inertia[2]
        # q' = q (x) (0, W) / 2
        out[:, 6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
        out[:, 7] = 0.5 * (qw * wx + qy * wz - qz * wy)
        out[:, 8] = 0.5 * (qw * wy - qx * wz + qz * wx)
        out[:, 9] = 0.5 * (qw * wz + qx * wy - qy * wx)
        err = w_cmd - r
        out[:, 13:17] = err * np.where(err >= 0.0, 1.0 / TAU_UP_S, 1.0 / TAU_DOWN_S)
        return out

    def physics(self, u):
        u = np.where(np.isfinite(u), u.clip(0.0, 1.0), 0.0)
        w_cmd = W_MAX * np.sqrt(u)
        x0 = self.x
        h = DT
        k1 = self.derivative(x0, w_cmd, np.empty_like(x0))
        k2 = self.derivative(x0 + k1 * (0.5 * h), w_cmd, np.empty_like(x0))
        k3 = self.derivative(x0 + k2 * (0.5 * h), w_cmd, np.empty_like(x0))
        k4 = self.derivative(x0 + k3 * h, w_cmd, np.empty_like(x0))
        x1 = x0 + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
        x1[:, 13:17] = np.maximum(x1[:, 13:17], 0.0)
        qw, qx, qy, qz = x1[:, 6], x1[:, 7], x1[:, 8], x1[:, 9]
        qn = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        ok = qn > 0.0
        x1[:, 6:10] = np.where(ok[:, None], x1[:, 6:10] / np.where(ok, qn, 1.0)[:, None], x0[:, 6:10])
        self.ground_contact(x1, x0)
        self.x = x1

    def ground_contact(self, x1, before):
        was_landed = self.landed
        contact = x1[:, 2] >= 0.0
        x1[:, 2] = np.where(contact, 0.0, x1[:, 2])
        q = (x1[:, 6], x1[:, 7], x1[:, 8], x1[:, 9])
        body_z_down = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
        r0, r1, r2, r3 = x1[:, 13], x1[:, 14], x1[:, 15], x1[:, 16]
        thrust_up = THRUST_COEFF * (r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3) * body_z_down
        landed = contact & (thrust_up < self.weight)
        hold = landed & was_landed
        level = landed & ~was_landed
        x1[:, 0:3] = np.where(hold[:, None], before[:, 0:3], x1[:, 0:3])
        half_yaw = 0.5 * yaw_of(q)
        level_q = np.stack((np.cos(half_yaw), np.zeros_like(half_yaw), np.zeros_like(half_yaw), np.sin(half_yaw)),
                           axis=-1)
        x1[:, 6:10] = np.where(hold[:, None], before[:, 6:10], np.where(level[:, None], level_q, x1[:, 6:10]))
        x1[:, 3:6] = np.where(landed[:, None], 0.0, x1[:, 3:6])
        x1[:, 10:13] = np.where(landed[:, None], 0.0, x1[:, 10:13])
        x1[:, 5] = np.where(contact & ~landed & (x1[:, 5] > 0.0), 0.0, x1[:, 5])
        self.touched_down = landed & ~was_landed
        self.landed = landed

    def step(self):
        self.update_setpoints()
        # np.where evaluates both sides: the branch not taken may divide by zero, harmlessly.
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.control()
            self.physics(u)
        self.last_commands = u
        self.steps += 1


def trace(vehicles, steps, params=None):
    """The trajectory in the format of `lab bench --only quad --trace-json STEPS`."""
    swarm = Swarm(vehicles, params)
    rows = []
    for _ in range(steps):
        swarm.step()
        s = swarm.steps
        if s % TRACE_EVERY == 0 or s == steps:
            for i in range(vehicles):
                rows.append([s, i, *swarm.x[i].tolist(), 1.0 if swarm.landed[i] else 0.0,
                             *swarm.last_commands[i].tolist()])
    return {"physics_hz": PHYSICS_HZ, "vehicles": vehicles, "steps": steps, "every": TRACE_EVERY,
            "columns": ["step", "vehicle", "px", "py", "pz", "vx", "vy", "vz", "qw", "qx", "qy", "qz",
                        "wx", "wy", "wz", "r0", "r1", "r2", "r3", "landed", "u0", "u1", "u2", "u3"],
            "trace": rows}


def bench(vehicles, seconds):
    swarm = Swarm(vehicles)
    warmup = seconds / 4.0
    start = time.perf_counter()
    while time.perf_counter() - start < warmup:
        swarm.step()
    warm_steps = swarm.steps
    start = time.perf_counter()
    while True:
        swarm.step()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            break
    steps = swarm.steps - warm_steps
    if not np.isfinite(swarm.x).all():
        raise SystemExit("quad_numpy: a vehicle state is not finite")
    return {
        "numpy_quad_vehicle_steps_per_s": vehicles * steps / elapsed,
        "numpy_vehicles": vehicles,
        "numpy_physics_hz": PHYSICS_HZ,
        "numpy_measured_wall_s": elapsed,
        "numpy_measured_steps": steps,
        "numpy_simulated_s": swarm.steps / PHYSICS_HZ,
        "numpy_version": np.__version__,
        "python_version": sys.version.split()[0],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=1.0, help="measured wall time, s")
    ap.add_argument("--trace", type=int, metavar="STEPS", help="print the trajectory instead")
    args = ap.parse_args()
    if args.vehicles < 1:
        ap.error("--vehicles must be at least 1")
    if args.trace is not None:
        out = trace(args.vehicles, args.trace)
    else:
        out = bench(args.vehicles, args.seconds)
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
