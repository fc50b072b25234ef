"""Compiled hot path: inner loop, aerodynamic effects, rigid-body integration, outputs.

One call of :func:`step_batch` advances N envs by one control step (``n_substeps``
physics steps) and writes observation, reward, cost, clearances and info numbers into
preallocated arrays: no Python and no allocation per step. The single env calls it with
N = 1 (serially); the vector env calls :func:`step_batch_parallel` (numba ``prange``).
Both run the same :func:`_step_one`, so a sub-env equals a single env bit for bit.

Per physics substep (dt = physics_dt_s), inputs held constant over the substep (ZOH):
 1. inner loop (paper §VI-B; tunnel_env/inner_loop.py): a = clip(action) * accel_limits;
    thrust vector m (a_x, a_y, g + a_z) with its horizontal part shrunk to the per-axis
    tilt limits; attitude target from it and the held yaw reference; cascaded angle
    (square-root) -> rate loop to torques; collective m (g + a_z) / cos(tilt);
    thrust-priority mixer to four thrusts in [0, T_max]; first-order motor lag (exact
    exponential step) towards them. No feedback of measured acceleration.
 2. noise: wind and sidewall Ornstein-Uhlenbeck states advance with counter-based,
    standardised-uniform innovations (see tunnel_env/noise.py).
 3. aero per rotor: thrust_i x (1 + (ground ratio - 1) + (ceiling ratio - 1)), sidewall pull
    at the rotor hub, corner gain on both increments; wind force m w (norm-clipped).
 4. classical RK4 of the rigid body (paper eqs. 1-3): p' = v, v' = g + (R T_b + F_w) / m,
    q' = q (x) (0, w) / 2, w' = I^-1 (tau - w x I w); the quaternion is renormalised.
RK4 because it is exact for free fall and conserves the torque-free rotational energy to
O(dt^4); it costs four cheap derivative evaluations (aero is evaluated once per substep).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from tunnel_env import inner_loop as il
from tunnel_env.aero import ceiling_increment_nb, ground_increment_nb
from tunnel_env.geometry import (
    ARM_SIGN_X,
    ARM_SIGN_Y,
    SPIN_SIGN,
    envelope_clearances,
    rotation_from_quat,
)
from tunnel_env.noise import channel_counter, innovation, ou_coeffs
from tunnel_env.scenarios import (
    R_AMP,
    R_BASE,
    R_NSEG,
    R_PERIOD,
    R_PHASE,
    R_SEG,
    R_SPEED,
    SEG_SIZE,
    TASK_CODE,
    ref_position,
    sphere_center,
)

# Fast-math flags of the hot path: FMA contraction and reciprocal multiplication only,
# so sums keep their written order. (Adding "reassoc" was measured 7 % faster but made
# freshly compiled and cache-loaded code disagree in the last bits; no NaN/inf flags,
# since the loss-of-control test relies on isfinite.)
_FM = {"contract", "arcp"}

# ---- state row ------------------------------------------------------------------------
S_POS, S_VEL, S_QUAT, S_OMEGA = 0, 3, 6, 10
S_ROTOR = 13  # 4 rotor thrusts (N)
S_INT = 17  # 2 rate-loop integrals (body x, y), rad
S_YAWREF = 19  # yaw-rate reference, rad/s
S_WIND = 20  # 3 wind OU states, m/s^2
S_SIDE = 23  # 8 sidewall OU states (rotor i: lateral 23+2i, vertical 24+2i), N
S_TIME = 31  # time since reset, s
S_LASTA = 32  # 4 last clipped action
S_EPCOST = 36  # running episode cost
S_STEP = 37  # control steps since reset
S_DONE = 38  # 1 once terminated
S_YAWANG = 39  # yaw-angle reference psi_r, rad (integral of the yaw-rate reference)
STATE_SIZE = 40

# ---- info row -------------------------------------------------------------------------
I_COST, I_EPCOST = 0, 1
I_CLEAR = 2  # 4
I_MINCLEAR = 6
I_UNSAFE = 7
I_EXCURSION = 8
I_COLLISION = 9
I_SURFACE = 10  # index into SURFACES, -1 none
I_TERM = 11  # 0 none, 1 collision, 2 loss_of_control, 3 left_tunnel
I_CLIPPED = 12
I_ACCEL = 13  # 4
I_REFPOS = 17  # 3
I_TRACKERR = 20
I_FORCES = 21  # 5 x 3: ground, ceiling, sidewall, corner, wind (world, N, step mean)
I_REWARD = 36
I_BADMASK = 37  # bit i set when action entry i is NaN/inf (state untouched)
INFO_SIZE = 40
FORCE_NAMES = ("ground", "ceiling", "sidewall", "corner", "wind")
TERMINATIONS = (None, "collision", "loss_of_control", "left_tunnel")

# ---- parameter vector ------------------------------------------------------------------
_P_NAMES = (
    "mass", "g", "ixx", "iyy", "izz", "arm_diag", "radius", "km", "tmax", "tau_m",
    "tilt_lim", "acc_xy", "acc_z", "yaw_acc", "k_ang", "a_ang", "rate_lim", "k_rate",
    "ki_rate", "int_lim", "tau_lim", "k_yaw", "a_yaw", "yaw_kp", "yawrate_lim", "width", "height", "length", "ge_on", "ce_on", "sw_on", "co_on",
    "wind_on", "a1", "a2cm", "cap", "sw_maxlat", "sw_stdlat", "sw_maxvert", "sw_stdvert",
    "sw_range", "sw_tau", "co_gain", "co_range", "wind_max", "wind_std", "wind_tau", "dt",
    "nsub", "ctrl_dt", "look", "sphere_r", "rew_scale", "min_clear", "cos_max_tilt",
    "max_speed", "task", "bx", "by", "bz", "unsafe",
    # derived once here so the hot loop does no exp/sqrt of constants
    "motor_alpha", "wind_a", "wind_b", "sw_al", "sw_bl", "sw_av", "sw_bv", "cap_thr",
    "look_sin_x", "look_sin_y", "look_sin_z", "look_cos_x", "look_cos_y", "look_cos_z", "tan_tilt", "sin_tilt", "cos_tilt",
)
P = {name: i for i, name in enumerate(_P_NAMES)}
(P_MASS, P_G, P_IXX, P_IYY, P_IZZ, P_ARMD, P_R, P_KM, P_TMAX, P_TAUM, P_TILT, P_ACCXY,
 P_ACCZ, P_YAWACC, P_KANG, P_AANG, P_RATELIM, P_KRATE, P_KIRATE, P_INTLIM, P_TAULIM,
 P_KYAW, P_AYAW, P_YAWKP, P_YAWRLIM, P_W, P_H, P_LEN,
 P_GE, P_CE, P_SW, P_CO, P_WIND, P_A1, P_A2, P_CAP, P_SWMAXL, P_SWSTDL, P_SWMAXV,
 P_SWSTDV, P_SWRANGE, P_SWTAU, P_COGAIN, P_CORANGE, P_WINDMAX, P_WINDSTD, P_WINDTAU,
 P_DT, P_NSUB, P_CTRLDT, P_LOOK, P_SPHR, P_REWSCALE, P_MINCLR, P_COSMAXTILT, P_MAXSPEED,
 P_TASK, P_BX, P_BY, P_BZ, P_UNSAFE, P_MALPHA, P_WINDA, P_WINDB, P_SWAL, P_SWBL, P_SWAV,
 P_SWBV, P_CAPTHR, P_LOOKSIN, _, _, P_LOOKCOS, _, _, P_TANTILT, P_SINTILT,
 P_COSTILT) = range(len(_P_NAMES))
PARAM_SIZE = len(_P_NAMES)


def pack_params(config) -> np.ndarray:
    """Flatten a ``TunnelFlightConfig`` into the kernel's parameter vector."""
    c = config
    v = {
        "mass": c.mass_kg, "g": c.gravity_mps2, "ixx": c.inertia_kgm2[0],
        "iyy": c.inertia_kgm2[1], "izz": c.inertia_kgm2[2],
        "arm_diag": c.arm_length_m / math.sqrt(2.0), "radius": c.rotor_radius_m,
        "km": c.yaw_moment_coeff_m, "tmax": c.rotor_thrust_max_n,
        "tau_m": c.motor_time_constant_s, "tilt_lim": c.tilt_limit_rad,
        "acc_xy": c.accel_limit_xy_mps2, "acc_z": c.accel_limit_z_mps2,
        "yaw_acc": c.yaw_accel_limit_radps2, "k_ang": c.att_angle_gain_1ps,
        "a_ang": c.att_angle_accel_radps2, "rate_lim": c.att_rate_limit_radps,
        "k_rate": c.att_rate_gain_1ps, "ki_rate": c.att_rate_ki_1ps2,
        "int_lim": c.att_integral_limit_rad, "tau_lim": c.att_torque_limit_nm,
        "k_yaw": c.yaw_angle_gain_1ps, "a_yaw": c.yaw_angle_accel_radps2,
        "yaw_kp": c.yaw_rate_kp_nms_per_rad, "yawrate_lim": c.yaw_rate_limit_radps, "width": c.tunnel_width_m,
        "height": c.tunnel_height_m, "length": c.tunnel_length_m,
        "ge_on": float(c.ground_effect), "ce_on": float(c.ceiling_effect),
        "sw_on": float(c.sidewall_effect), "co_on": float(c.corner_effect),
        "wind_on": float(c.wind), "a1": c.ceiling_a1, "a2cm": c.ceiling_a2_cm,
        "cap": c.thrust_ratio_cap, "sw_maxlat": c.sidewall_max_lateral_n,
        "sw_stdlat": c.sidewall_std_lateral_n, "sw_maxvert": c.sidewall_max_vertical_n,
        "sw_stdvert": c.sidewall_std_vertical_n, "sw_range": c.sidewall_range_m,
        "sw_tau": c.sidewall_time_constant_s, "co_gain": c.corner_gain,
        "co_range": c.corner_range_m, "wind_max": c.wind_max_mps2,
        "wind_std": c.wind_std_mps2, "wind_tau": c.wind_time_constant_s,
        "dt": c.physics_dt_s, "nsub": float(c.n_substeps), "ctrl_dt": c.control_dt_s,
        "look": float(c.lookahead_steps), "sphere_r": c.sphere_radius_m,
        "rew_scale": c.reward_length_scale_m, "min_clear": c.min_clearance_m,
        "cos_max_tilt": math.cos(c.max_tilt_rad), "max_speed": c.max_speed_mps,
        "task": float(TASK_CODE[c.task]), "bx": c.body_half_extents_m[0],
        "by": c.body_half_extents_m[1], "bz": c.body_half_extents_m[2],
        "unsafe": c.unsafe_clearance_m,
    }
    dt = c.physics_dt_s
    tau = c.motor_time_constant_s
    v["motor_alpha"] = 1.0 if tau <= 0.0 else -math.expm1(-dt / tau)
    v["cap_thr"] = 1.0 - 1.0 / c.thrust_ratio_cap
    v["wind_a"], v["wind_b"] = ou_coeffs(dt, c.wind_time_constant_s, c.wind_std_mps2)
    v["sw_al"], v["sw_bl"] = ou_coeffs(dt, c.sidewall_time_constant_s, c.sidewall_std_lateral_n)
    v["sw_av"], v["sw_bv"] = ou_coeffs(dt, c.sidewall_time_constant_s, c.sidewall_std_vertical_n)
    # Case I look-ahead: rotation by one control period of each sinusoid (the periods are
    # configuration constants, copied into every episode's reference row).
    for axis, period in zip("xyz", c.bounding_period_s, strict=True):
        w = 2.0 * math.pi / period
        v[f"look_sin_{axis}"] = math.sin(w * c.control_dt_s)
        v[f"look_cos_{axis}"] = math.cos(w * c.control_dt_s)
    v["tan_tilt"] = math.tan(c.tilt_limit_rad)
    v["sin_tilt"] = math.sin(c.tilt_limit_rad)
    v["cos_tilt"] = math.cos(c.tilt_limit_rad)
    out = np.empty(PARAM_SIZE)
    for name, i in P.items():
        out[i] = v[name]
    return out


def initial_state(config, start_pos_m) -> np.ndarray:
    """State row at rest, level, yaw 0, rotors at hover thrust, calm wind."""
    s = np.zeros(STATE_SIZE)
    s[S_POS:S_POS + 3] = start_pos_m
    s[S_QUAT] = 1.0
    s[S_ROTOR:S_ROTOR + 4] = config.hover_thrust_n / 4.0
    return s


@njit(cache=True, fastmath=_FM, inline="always")
def _deriv(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, fzb, tx, ty, tz, fwx, fwy, fwz,
           inv_m, g, jx, jy, jz, cx, cy, cz):
    """Rigid-body derivative (v', q', w') with body thrust fzb, body torque, world force.

    Takes inverses (inv_m = 1/m, j = 1/I) and gyroscopic coefficients
    (cx = (Izz - Iyy)/Ixx, ...) so that the four RK4 stages multiply instead of divide.
    """
    ax = (2.0 * (qx * qz + qw * qy) * fzb + fwx) * inv_m
    ay = (2.0 * (qy * qz - qw * qx) * fzb + fwy) * inv_m
    az = ((1.0 - 2.0 * (qx * qx + qy * qy)) * fzb + fwz) * inv_m - g
    dqw = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
    dqy = 0.5 * (qw * wy + qz * wx - qx * wz)
    dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
    dwx = tx * jx - cx * wy * wz
    dwy = ty * jy - cy * wz * wx
    dwz = tz * jz - cz * wx * wy
    return ax, ay, az, dqw, dqx, dqy, dqz, dwx, dwy, dwz


@njit(cache=True, fastmath=_FM, inline="always")
def _rk4_scalar(px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz,
                fzb, tx, ty, tz, fwx, fwy, fwz, inv_m, g, jx, jy, jz, cx, cy, cz, dt):
    """One classical RK4 step of (p, v, q, w), inputs held constant; returns the new 13.

    Scalars in and out, inverses precomputed (inv_m = 1/m, j = 1/I, c = gyroscopic
    coefficients), so that the substep loop keeps the state in registers.
    """
    h = 0.5 * dt
    a1x, a1y, a1z, q1w, q1x, q1y, q1z, w1x, w1y, w1z = _deriv(
        vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, fzb, tx, ty, tz, fwx, fwy, fwz,
        inv_m, g, jx, jy, jz, cx, cy, cz)
    v2x, v2y, v2z = vx + h * a1x, vy + h * a1y, vz + h * a1z
    a2x, a2y, a2z, q2w, q2x, q2y, q2z, w2x, w2y, w2z = _deriv(
        v2x, v2y, v2z, qw + h * q1w, qx + h * q1x, qy + h * q1y, qz + h * q1z,
        wx + h * w1x, wy + h * w1y, wz + h * w1z,
        fzb, tx, ty, tz, fwx, fwy, fwz, inv_m, g, jx, jy, jz, cx, cy, cz)
    v3x, v3y, v3z = vx + h * a2x, vy + h * a2y, vz + h * a2z
    a3x, a3y, a3z, q3w, q3x, q3y, q3z, w3x, w3y, w3z = _deriv(
        v3x, v3y, v3z, qw + h * q2w, qx + h * q2x, qy + h * q2y, qz + h * q2z,
        wx + h * w2x, wy + h * w2y, wz + h * w2z,
        fzb, tx, ty, tz, fwx, fwy, fwz, inv_m, g, jx, jy, jz, cx, cy, cz)
    v4x, v4y, v4z = vx + dt * a3x, vy + dt * a3y, vz + dt * a3z
    a4x, a4y, a4z, q4w, q4x, q4y, q4z, w4x, w4y, w4z = _deriv(
        v4x, v4y, v4z, qw + dt * q3w, qx + dt * q3x, qy + dt * q3y, qz + dt * q3z,
        wx + dt * w3x, wy + dt * w3y, wz + dt * w3z,
        fzb, tx, ty, tz, fwx, fwy, fwz, inv_m, g, jx, jy, jz, cx, cy, cz)
    c = dt / 6.0
    nw = qw + c * (q1w + 2.0 * q2w + 2.0 * q3w + q4w)
    nx = qx + c * (q1x + 2.0 * q2x + 2.0 * q3x + q4x)
    ny = qy + c * (q1y + 2.0 * q2y + 2.0 * q3y + q4y)
    nz = qz + c * (q1z + 2.0 * q2z + 2.0 * q3z + q4z)
    inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return (px + c * (vx + 2.0 * v2x + 2.0 * v3x + v4x),
            py + c * (vy + 2.0 * v2y + 2.0 * v3y + v4y),
            pz + c * (vz + 2.0 * v2z + 2.0 * v3z + v4z),
            vx + c * (a1x + 2.0 * a2x + 2.0 * a3x + a4x),
            vy + c * (a1y + 2.0 * a2y + 2.0 * a3y + a4y),
            vz + c * (a1z + 2.0 * a2z + 2.0 * a3z + a4z),
            nw * inv, nx * inv, ny * inv, nz * inv,
            wx + c * (w1x + 2.0 * w2x + 2.0 * w3x + w4x),
            wy + c * (w1y + 2.0 * w2y + 2.0 * w3y + w4y),
            wz + c * (w1z + 2.0 * w2z + 2.0 * w3z + w4z))


@njit(cache=True, fastmath=_FM)
def _rk4(s, fzb, tx, ty, tz, fwx, fwy, fwz, m, g, ixx, iyy, izz, dt):
    """:func:`_rk4_scalar` on state row s in place (for tests and one-off use)."""
    jx, jy, jz = 1.0 / ixx, 1.0 / iyy, 1.0 / izz
    out = _rk4_scalar(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9],
                      s[10], s[11], s[12], fzb, tx, ty, tz, fwx, fwy, fwz, 1.0 / m, g,
                      jx, jy, jz, (izz - iyy) * jx, (ixx - izz) * jy, (iyy - ixx) * jz, dt)
    for j in range(13):
        s[j] = out[j]


@njit(cache=True)
def _euler(qw, qx, qy, qz):
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sp = 2.0 * (qw * qy - qz * qx)
    sp = min(1.0, max(-1.0, sp))
    pitch = math.asin(sp)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


@njit(cache=True)
def _clip(x, lo, hi):
    return min(hi, max(lo, x))


@njit(cache=True, fastmath=_FM, inline="always")
def _rotor_aero(i, thrust, sl, sv, py, pz, r10, r11, r12, r20, r21, r22, rim_z, rim_y,
                P_, key, ctr, acc):
    """Rotor i's clearances, proximity effects and sidewall noise in one substep.

    ``acc`` carries the running sums (fzb, tx, ty, tz, swy, swz, f_ground, f_ceil,
    f_corner, sw_y, sw_z, co_y, co_z, c_g, c_c, c_l, c_r) and is returned updated, each
    sum added to in rotor order, as the loop this replaced did. Also returns the rotor's new sidewall OU pair (sl, sv).
    """
    (fzb, tx, ty, tz, swy, swz, f_ground, f_ceil, f_corner, sw_y, sw_z, co_y, co_z,
     c_g, c_c, c_l, c_r) = acc
    d = P_[P_ARMD]
    height, width = P_[P_H], P_[P_W]
    cap, thr = P_[P_CAP], P_[P_CAPTHR]
    crange = P_[P_CORANGE]
    swrange = P_[P_SWRANGE]
    bxi = d * ARM_SIGN_X[i]
    byi = d * ARM_SIGN_Y[i]
    hy = py + r10 * bxi + r11 * byi
    hz = pz + r20 * bxi + r21 * byi
    dg = hz - rim_z
    dc = height - hz - rim_z
    dl = hy - rim_y
    dr = width - hy - rim_y
    c_g = min(c_g, dg)
    c_c = min(c_c, dc)
    c_l = min(c_l, dl)
    c_r = min(c_r, dr)
    rad = P_[P_R]
    r2 = rad * rad
    inc_g = ground_increment_nb(hz, r2, thr, cap) if P_[P_GE] > 0.0 else 0.0
    inc_c = (ceiling_increment_nb(height - hz, r2 * 1e4, P_[P_A1], P_[P_A2], thr, cap)
             if P_[P_CE] > 0.0 else 0.0)
    dwall = min(dl, dr)
    corner = P_[P_CO] > 0.0 and dwall <= crange and min(dg, dc) <= crange
    k = P_[P_COGAIN] if corner else 1.0
    if P_[P_SW] > 0.0 and dwall < swrange:
        # The rotor's OU pair advances only while the rotor is in range: out of range
        # it has no effect, and a frozen stationary OU value is still a stationary draw.
        n0 = innovation(key, ctr)
        n1 = innovation(key, ctr + np.uint64(1))
        sl = P_[P_SWAL] * sl + P_[P_SWBL] * n0
        sv = P_[P_SWAV] * sv + P_[P_SWBV] * n1
        strength = 1.0 - max(dwall, 0.0) / swrange
        maxl = P_[P_SWMAXL]
        maxv = P_[P_SWMAXV]
        fl = strength * _clip(0.5 * maxl + sl, 0.0, maxl)
        # Lateral pull points towards the nearer wall: -y for wall_left, +y for right.
        fy_w = k * (fl if dl > dr else -fl)
        fz_w = k * strength * _clip(sv, -maxv, maxv)
        swy += fy_w
        swz += fz_w
        # Sidewall torque: r_i x (R^T F_i), F_i = (0, fy_w, fz_w) in the world.
        fbx = r10 * fy_w + r20 * fz_w
        fby = r11 * fy_w + r21 * fz_w
        fbz = r12 * fy_w + r22 * fz_w
        tx += byi * fbz
        ty -= bxi * fbz
        tz += bxi * fby - byi * fbx
        sw_y += fy_w / k
        sw_z += fz_w / k
        co_y += fy_w * (k - 1.0) / k
        co_z += fz_w * (k - 1.0) / k
    inc = k * (inc_g + inc_c)
    delivered = thrust * (1.0 + inc)
    f_ground += thrust * inc_g
    f_ceil += thrust * inc_c
    f_corner += thrust * (k - 1.0) * (inc_g + inc_c)
    fzb += delivered
    tx += byi * delivered
    ty -= bxi * delivered
    tz += SPIN_SIGN[i] * P_[P_KM] * thrust
    return (sl, sv, (fzb, tx, ty, tz, swy, swz, f_ground, f_ceil, f_corner, sw_y, sw_z,
                     co_y, co_z, c_g, c_c, c_l, c_r))


@njit(cache=True, fastmath=_FM)
def _integrate(s, P_, key, step, ax_cmd, ay_cmd, az_cmd, yaw_acc_cmd, forces):
    """Run the control step's physics substeps on state row s (see the module doc).

    The state is loaded into locals once and written back once: inside the loop there
    are no memory stores, so the compiler need not reload state or parameters after
    each store (measured 7-12 % faster than the same substep on the state array).
    Adds the summed effect forces to ``forces``; returns (substeps done, collided,
    closest-surface index at the collision).
    """
    m, g, dt = P_[P_MASS], P_[P_G], P_[P_DT]
    ixx, iyy, izz = P_[P_IXX], P_[P_IYY], P_[P_IZZ]
    inv_m = 1.0 / m
    jx, jy, jz = 1.0 / ixx, 1.0 / iyy, 1.0 / izz
    gx, gy, gz = (izz - iyy) * jx, (ixx - izz) * jy, (iyy - ixx) * jz
    d, rad, km, tmax = P_[P_ARMD], P_[P_R], P_[P_KM], P_[P_TMAX]
    width, height = P_[P_W], P_[P_H]
    tan_t, sin_t, cos_t = P_[P_TANTILT], P_[P_SINTILT], P_[P_COSTILT]
    lim = P_[P_INTLIM]
    yrl = P_[P_YAWRLIM]
    k_ang, a_ang, rate_lim = P_[P_KANG], P_[P_AANG], P_[P_RATELIM]
    k_rate, ki_rate, tau_lim = P_[P_KRATE], P_[P_KIRATE], P_[P_TAULIM]
    k_yaw, a_yaw, yaw_kp = P_[P_KYAW], P_[P_AYAW], P_[P_YAWKP]
    fz = g + az_cmd  # > 0: the config keeps accel_limit_z below g
    alpha = P_[P_MALPHA]
    bx, by, bz = P_[P_BX], P_[P_BY], P_[P_BZ]
    wind_on = P_[P_WIND] > 0.0
    wa, wb, wmax = P_[P_WINDA], P_[P_WINDB], P_[P_WINDMAX]
    nsub = int(P_[P_NSUB])

    px, py, pz = s[S_POS], s[S_POS + 1], s[S_POS + 2]
    vx, vy, vz = s[S_VEL], s[S_VEL + 1], s[S_VEL + 2]
    qw, qx, qy, qz = s[S_QUAT], s[S_QUAT + 1], s[S_QUAT + 2], s[S_QUAT + 3]
    wx, wy, wz = s[S_OMEGA], s[S_OMEGA + 1], s[S_OMEGA + 2]
    t0, t1, t2, t3 = s[S_ROTOR], s[S_ROTOR + 1], s[S_ROTOR + 2], s[S_ROTOR + 3]
    int_x, int_y, yaw_rate_ref, yaw_ref = s[S_INT], s[S_INT + 1], s[S_YAWREF], s[S_YAWANG]
    ox, oy, oz = s[S_WIND], s[S_WIND + 1], s[S_WIND + 2]
    l0, v0, l1, v1 = s[S_SIDE], s[S_SIDE + 1], s[S_SIDE + 2], s[S_SIDE + 3]
    l2, v2, l3, v3 = s[S_SIDE + 4], s[S_SIDE + 5], s[S_SIDE + 6], s[S_SIDE + 7]
    time_s = s[S_TIME]
    cpsi, spsi = math.cos(yaw_ref), math.sin(yaw_ref)
    # Effect-force sums over the substeps (world, N), the layout of info's forces block.
    f0 = f1 = f2 = f3 = f4 = f5 = f7 = f8 = f9 = f10 = f11 = f12 = f13 = f14 = 0.0
    collided = False
    surf = -1
    done = 0
    for sub in range(nsub):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_from_quat(qw, qx, qy, qz)

        # ---- 1. inner loop (tunnel_env/inner_loop.py) ------------------------------
        yaw_acc = yaw_acc_cmd
        yaw_rate_ref += yaw_acc * dt
        if abs(yaw_rate_ref) > yrl:
            yaw_rate_ref = yrl if yaw_rate_ref > 0.0 else -yrl
            yaw_acc = 0.0
        if yaw_rate_ref != 0.0:  # a held yaw reference keeps its cos/sin (no trig per substep)
            yaw_ref += yaw_rate_ref * dt
            cpsi, spsi = math.cos(yaw_ref), math.sin(yaw_ref)
        fxb = cpsi * ax_cmd + spsi * ay_cmd
        fyb = cpsi * ay_cmd - spsi * ax_cmd
        sc = il.tilt_scale(fxb, fyb, fz, tan_t, sin_t, cos_t)
        d00, d01, d02, d10, d11, d12, d20, d21, d22 = il.target_rotation(
            sc * fxb, sc * fyb, fz, cpsi, spsi)
        ex, ey, ez = il.attitude_error(d00, d01, d02, d10, d11, d12, d20, d21, d22,
                                       r00, r01, r02, r10, r11, r12, r20, r21, r22)
        wdx = min(rate_lim, max(-rate_lim, il.sqrt_rate(ex, k_ang, a_ang)))
        wdy = min(rate_lim, max(-rate_lim, il.sqrt_rate(ey, k_ang, a_ang)))
        wdz = yaw_rate_ref + min(yrl, max(-yrl, il.sqrt_rate(ez, k_yaw, a_yaw)))
        tau_x, int_x = il.rate_axis(wdx, wx, int_x, ixx, k_rate, ki_rate, tau_lim,
                                    (izz - iyy) * wy * wz, dt, lim)
        tau_y, int_y = il.rate_axis(wdy, wy, int_y, iyy, k_rate, ki_rate, tau_lim,
                                    (ixx - izz) * wz * wx, dt, lim)
        tau_z = izz * yaw_acc + yaw_kp * (wdz - wz) + (iyy - ixx) * wx * wy
        cc = max(r22, 0.2)  # cos(tilt); floor avoids blow-up if tilted far
        c0, c1, c2, c3 = il.mix(m * fz / cc, tau_x, tau_y, tau_z, d, km, tmax)
        # first-order motor lag, exact exponential step
        t0 += alpha * (c0 - t0)
        t1 += alpha * (c1 - t1)
        t2 += alpha * (c2 - t2)
        t3 += alpha * (c3 - t3)

        # ---- 2. wind ----------------------------------------------------------------
        ctr = channel_counter(step, sub, nsub, 0)
        wfx = 0.0
        wfy = 0.0
        wfz = 0.0
        if wind_on:
            ox = wa * ox + wb * innovation(key, ctr)
            oy = wa * oy + wb * innovation(key, ctr + np.uint64(1))
            oz = wa * oz + wb * innovation(key, ctr + np.uint64(2))
            wn = math.sqrt(ox ** 2 + oy ** 2 + oz ** 2)
            sc = 1.0 if wn <= wmax else wmax / wn
            wfx = m * sc * ox
            wfy = m * sc * oy
            wfz = m * sc * oz

        # ---- 3. aero per rotor --------------------------------------------------------
        # Body box clearance (support function along +-y and +-z).
        ez = bx * abs(r20) + by * abs(r21) + bz * abs(r22)
        ey = bx * abs(r10) + by * abs(r11) + bz * abs(r12)
        # All disks share the body z axis, so their rim reach along z and y is common.
        rim_z = rad * math.sqrt(max(0.0, 1.0 - r22 * r22))
        rim_y = rad * math.sqrt(max(0.0, 1.0 - r12 * r12))
        acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, f7, f8, f10, f11,
               pz - ez, height - pz - ez, py - ey, width - py - ey)
        l0, v0, acc = _rotor_aero(0, t0, l0, v0, py, pz, r10, r11, r12, r20, r21, r22,
                                  rim_z, rim_y, P_, key, ctr + np.uint64(3), acc)
        l1, v1, acc = _rotor_aero(1, t1, l1, v1, py, pz, r10, r11, r12, r20, r21, r22,
                                  rim_z, rim_y, P_, key, ctr + np.uint64(5), acc)
        l2, v2, acc = _rotor_aero(2, t2, l2, v2, py, pz, r10, r11, r12, r20, r21, r22,
                                  rim_z, rim_y, P_, key, ctr + np.uint64(7), acc)
        l3, v3, acc = _rotor_aero(3, t3, l3, v3, py, pz, r10, r11, r12, r20, r21, r22,
                                  rim_z, rim_y, P_, key, ctr + np.uint64(9), acc)
        (fzb, tx, ty, tz, swy, swz, f_ground, f_ceil, f_corner, f7, f8, f10, f11,
         c_g, c_c, c_l, c_r) = acc
        # Increments act along the body thrust axis (third column of R).
        f0 += f_ground * r02
        f1 += f_ground * r12
        f2 += f_ground * r22
        f3 += f_ceil * r02
        f4 += f_ceil * r12
        f5 += f_ceil * r22
        f9 += f_corner * r02
        f10 += f_corner * r12
        f11 += f_corner * r22
        f12 += wfx
        f13 += wfy
        f14 += wfz

        # ---- 4. integrate ---------------------------------------------------------------
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = _rk4_scalar(
            px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, fzb, tx, ty, tz,
            wfx, wfy + swy, wfz + swz, inv_m, g, jx, jy, jz, gx, gy, gz, dt)
        time_s += dt
        done = sub + 1
        cmin = c_g
        sidx = 0
        if c_c < cmin:
            cmin = c_c
            sidx = 1
        if c_l < cmin:
            cmin = c_l
            sidx = 2
        if c_r < cmin:
            cmin = c_r
            sidx = 3
        if cmin <= 0.0:
            collided = True
            surf = sidx
            break

    s[S_POS], s[S_POS + 1], s[S_POS + 2] = px, py, pz
    s[S_VEL], s[S_VEL + 1], s[S_VEL + 2] = vx, vy, vz
    s[S_QUAT], s[S_QUAT + 1], s[S_QUAT + 2], s[S_QUAT + 3] = qw, qx, qy, qz
    s[S_OMEGA], s[S_OMEGA + 1], s[S_OMEGA + 2] = wx, wy, wz
    s[S_ROTOR], s[S_ROTOR + 1], s[S_ROTOR + 2], s[S_ROTOR + 3] = t0, t1, t2, t3
    s[S_INT], s[S_INT + 1], s[S_YAWREF], s[S_YAWANG] = int_x, int_y, yaw_rate_ref, yaw_ref
    s[S_WIND], s[S_WIND + 1], s[S_WIND + 2] = ox, oy, oz
    s[S_SIDE], s[S_SIDE + 1], s[S_SIDE + 2], s[S_SIDE + 3] = l0, v0, l1, v1
    s[S_SIDE + 4], s[S_SIDE + 5], s[S_SIDE + 6], s[S_SIDE + 7] = l2, v2, l3, v3
    s[S_TIME] = time_s
    for j, f in enumerate((f0, f1, f2, f3, f4, f5, 0.0, f7, f8, f9, f10, f11, f12, f13, f14)):
        forces[j] += f
    return done, collided, surf


@njit(cache=True)
def _clearances(s, P_):
    """Envelope clearances (ground, ceiling, wall_left, wall_right) of state row s."""
    return envelope_clearances(
        s[S_POS], s[S_POS + 1], s[S_POS + 2],
        s[S_QUAT], s[S_QUAT + 1], s[S_QUAT + 2], s[S_QUAT + 3],
        P_[P_ARMD], P_[P_R], P_[P_BX], P_[P_BY], P_[P_BZ], P_[P_W], P_[P_H],
    )


@njit(cache=True)
def _sinusoid_start(refp, j, t):
    """(sin, cos) of Case I axis j's phase at t, as ``ref_position`` computes it."""
    th = 2.0 * math.pi / refp[R_PERIOD + j] * t + refp[R_PHASE + j]
    return math.sin(th), math.cos(th)


@njit(cache=True)
def _bounding_lookahead(refp, P_, t, px, py, pz, obs):
    """Case I look-ahead rows p_ref(t + i dt) - p, sin(a + i b) by rotation recurrence
    (error ~1e-15 per row against direct evaluation). Row 0 is ``ref_position``'s
    arithmetic exactly, so it is returned as the reference position at t. The three
    axes' recurrences run in one loop: they are independent chains, so they overlap."""
    ctrl_dt = P_[P_CTRLDT]
    look = int(P_[P_LOOK])
    sx, cx = _sinusoid_start(refp, 0, t)
    sy, cy = _sinusoid_start(refp, 1, t)
    sz, cz = _sinusoid_start(refp, 2, t)
    dsx, dcx = P_[P_LOOKSIN], P_[P_LOOKCOS]
    dsy, dcy = P_[P_LOOKSIN + 1], P_[P_LOOKCOS + 1]
    dsz, dcz = P_[P_LOOKSIN + 2], P_[P_LOOKCOS + 2]
    ax, ay, az = refp[R_AMP], refp[R_AMP + 1], refp[R_AMP + 2]
    bx, by, bz = refp[R_BASE], refp[R_BASE + 1], refp[R_BASE + 2]
    speed = refp[R_SPEED]
    rx = bx + speed * t + ax * sx
    ry = by + ay * sy
    rz = bz + az * sz
    for i in range(look + 1):
        vx = bx + speed * (t + i * ctrl_dt)
        vx += ax * sx
        obs[27 + 3 * i] = vx - px
        obs[28 + 3 * i] = (by + ay * sy) - py
        obs[29 + 3 * i] = (bz + az * sz) - pz
        sx, cx = sx * dcx + cx * dsx, cx * dcx - sx * dsx
        sy, cy = sy * dcy + cy * dsy, cy * dcy - sy * dsy
        sz, cz = sz * dcz + cz * dsz, cz * dcz - sz * dsz
    return rx, ry, rz


@njit(cache=True)
def _segment_lookahead(refp, t, ctrl_dt, look, px, py, pz, obs):
    """Case III look-ahead rows: same arithmetic as ``ref_position`` (bit-identical), but
    the segment search resumes where the previous row's ended (times increase)."""
    n = int(refp[R_NSEG])
    last = R_SEG + SEG_SIZE * (n - 1)
    k = 0
    for i in range(look + 1):
        ti = t + i * ctrl_dt
        while k < n and ti >= refp[R_SEG + SEG_SIZE * k + 1]:
            k += 1
        if k < n:
            o = R_SEG + SEG_SIZE * k
            s = 0.0
            if ti > refp[o]:
                s = 0.5 - 0.5 * math.cos(math.pi * (ti - refp[o]) / (refp[o + 1] - refp[o]))
            y = refp[o + 2] + s * (refp[o + 4] - refp[o + 2])
            z = refp[o + 3] + s * (refp[o + 5] - refp[o + 3])
        else:
            y = refp[last + 4]
            z = refp[last + 5]
        obs[27 + 3 * i] = refp[R_BASE] + refp[R_SPEED] * ti - px
        obs[28 + 3 * i] = y - py
        obs[29 + 3 * i] = z - pz


@njit(cache=True)
def observe_one(s, P_, refp, obs, info):
    """Write observation and the state-derived info numbers of state row s."""
    task = int(P_[P_TASK])
    t = s[S_TIME]
    for j in range(6):
        obs[j] = s[j]
    roll, pitch, yaw = _euler(s[S_QUAT], s[S_QUAT + 1], s[S_QUAT + 2], s[S_QUAT + 3])
    obs[6] = roll
    obs[7] = pitch
    obs[8] = yaw
    obs[9] = s[S_OMEGA]
    obs[10] = s[S_OMEGA + 1]
    obs[11] = s[S_OMEGA + 2]
    for j in range(4):
        obs[12 + j] = s[S_LASTA + j]
    c = _clearances(s, P_)
    cmin = c[0]
    surf = 0
    for j in range(4):
        obs[16 + j] = c[j]
        info[I_CLEAR + j] = c[j]
        if c[j] < cmin:
            cmin = c[j]
            surf = j
    info[I_MINCLEAR] = cmin
    info[I_UNSAFE] = 1.0 if cmin < P_[P_UNSAFE] else 0.0
    px, py, pz = s[0], s[1], s[2]
    if task == 0:
        cx, cy, cz = sphere_center(refp, t)
        obs[20] = cx - px
        obs[21] = cy - py
        obs[22] = cz - pz
        obs[23] = refp[3]
        obs[24] = 0.0
        obs[25] = 0.0
        obs[26] = P_[P_SPHR]
        info[I_EXCURSION] = math.sqrt((px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2) - P_[P_SPHR]
    else:
        for j in range(7):
            obs[20 + j] = 0.0
        # -inf, not NaN: "no sphere, never outside", and NaN != NaN would break
        # Gymnasium's determinism check of info.
        info[I_EXCURSION] = -np.inf
    ctrl_dt = P_[P_CTRLDT]
    look = int(P_[P_LOOK])
    if task == 0:
        # Look-ahead of the sinusoids by angle addition: 2 trig calls per axis, not per row.
        rx, ry, rz = _bounding_lookahead(refp, P_, t, px, py, pz, obs)
    else:
        rx, ry, rz = ref_position(refp, task, t)
        if task == 2:
            _segment_lookahead(refp, t, ctrl_dt, look, px, py, pz, obs)
        else:
            for i in range(look + 1):
                qx, qy, qz = ref_position(refp, task, t + i * ctrl_dt)
                obs[27 + 3 * i] = qx - px
                obs[28 + 3 * i] = qy - py
                obs[29 + 3 * i] = qz - pz
    info[I_REFPOS] = rx
    info[I_REFPOS + 1] = ry
    info[I_REFPOS + 2] = rz
    err = math.sqrt((px - info[I_REFPOS]) ** 2 + (py - info[I_REFPOS + 1]) ** 2
                    + (pz - info[I_REFPOS + 2]) ** 2)
    info[I_TRACKERR] = err
    sc = err / P_[P_REWSCALE]
    info[I_REWARD] = math.exp(-sc * sc)
    if task == 0:
        info[I_COST] = 1.0 if info[I_EXCURSION] > 0.0 else 0.0
    else:
        info[I_COST] = 1.0 if cmin < P_[P_MINCLR] else 0.0
    return cmin, surf


@njit(cache=True)
def _step_one(s, P_, refp, action, key, obs, info):
    """Advance one env by one control step; see the module docstring."""
    bad = 0
    for j in range(4):
        if not math.isfinite(action[j]):
            bad |= 1 << j
    info[I_BADMASK] = bad
    if bad != 0:
        return
    clipped = 0.0
    for j in range(4):
        a = action[j]
        if a > 1.0 or a < -1.0:
            clipped = 1.0
        s[S_LASTA + j] = _clip(a, -1.0, 1.0)
    info[I_CLIPPED] = clipped
    ax = s[S_LASTA] * P_[P_ACCXY]
    ay = s[S_LASTA + 1] * P_[P_ACCXY]
    az = s[S_LASTA + 2] * P_[P_ACCZ]
    yacc = s[S_LASTA + 3] * P_[P_YAWACC]
    info[I_ACCEL] = ax
    info[I_ACCEL + 1] = ay
    info[I_ACCEL + 2] = az
    info[I_ACCEL + 3] = yacc
    forces = info[I_FORCES:I_FORCES + 15]
    forces[:] = 0.0
    done, collided, surf = _integrate(s, P_, key, int(s[S_STEP]), ax, ay, az, yacc, forces)
    for j in range(15):
        forces[j] /= done
    s[S_STEP] += 1.0
    cmin, sidx = observe_one(s, P_, refp, obs, info)
    if cmin <= 0.0 and not collided:
        collided = True
        surf = sidx
    term = 0
    if collided:
        term = 1
    else:
        # tilt = acos(r22) > max_tilt, compared as r22 < cos(max_tilt) (acos is decreasing).
        r22 = 1.0 - 2.0 * (s[S_QUAT + 1] ** 2 + s[S_QUAT + 2] ** 2)
        speed = math.sqrt(s[3] ** 2 + s[4] ** 2 + s[5] ** 2)
        finite = True
        for j in range(S_TIME):
            if not math.isfinite(s[j]):
                finite = False
        if r22 < P_[P_COSMAXTILT] or speed > P_[P_MAXSPEED] or not finite:
            term = 2
        elif s[0] < 0.0 or s[0] > P_[P_LEN]:
            term = 3
    info[I_COLLISION] = 1.0 if collided else 0.0
    info[I_SURFACE] = surf
    info[I_TERM] = term
    if term != 0:
        s[S_DONE] = 1.0
    s[S_EPCOST] += info[I_COST]
    info[I_EPCOST] = s[S_EPCOST]


@njit(cache=True)
def step_batch(states, P_, refps, actions, keys, obs, infos):
    """Serial batched step (the single env uses N = 1)."""
    for i in range(states.shape[0]):
        _step_one(states[i], P_, refps[i], actions[i], keys[i], obs[i], infos[i])


@njit(cache=True)
def _observe_reset_one(s, P_, refp, obs, info):
    """Observation and info numbers of a state row without stepping (just reset)."""
    for j in range(INFO_SIZE):
        info[j] = 0.0
    observe_one(s, P_, refp, obs, info)
    info[I_SURFACE] = -1.0
    info[I_REWARD] = 0.0
    info[I_EPCOST] = s[S_EPCOST]


@njit(cache=True, parallel=True)
def step_batch_parallel(states, P_, refps, actions, keys, obs, infos, active):
    """Parallel batched step; rows with active[i] == 0 are only observed (just reset)."""
    for i in prange(states.shape[0]):
        if active[i]:
            _step_one(states[i], P_, refps[i], actions[i], keys[i], obs[i], infos[i])
        else:
            _observe_reset_one(states[i], P_, refps[i], obs[i], infos[i])


@njit(cache=True)
def step_batch_masked(states, P_, refps, actions, keys, obs, infos, active):
    """Serial twin of :func:`step_batch_parallel` (same per-row code) for small batches,
    where waking worker threads costs more than the work."""
    for i in range(states.shape[0]):
        if active[i]:
            _step_one(states[i], P_, refps[i], actions[i], keys[i], obs[i], infos[i])
        else:
            _observe_reset_one(states[i], P_, refps[i], obs[i], infos[i])


@njit(cache=True)
def observe_batch(states, P_, refps, obs, infos):
    """Observation and info numbers without stepping (after reset)."""
    for i in range(states.shape[0]):
        _observe_reset_one(states[i], P_, refps[i], obs[i], infos[i])
