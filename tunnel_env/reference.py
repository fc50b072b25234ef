"""One physics substep in NumPy vector form: the statement the compiled kernel is checked against.

The kernel (tunnel_env/substeps.py, rigid_body.py, inner_loop.py) unrolls every vector
into scalars and hoists constants so that a substep runs in registers; that makes it
fast and hard to read. This module says the same physics the way a paper does,
``R @ [0, 0, sum T]``, ``omega x J omega``, one rotor at a time through the NumPy
models of tunnel_env/aero.py, so that a physicist can check the equations here and
tests/test_reference.py can check that the kernel computes them (to 1e-12 on random
states, all effects on). It is slow (pure NumPy, ~1 ms a substep) and not used by the
envs.
"""

from __future__ import annotations

import math

import numpy as np

from tunnel_env.aero import (
    ceiling_effect_ratio,
    corner_gain,
    ground_effect_ratio,
    sidewall_force,
)
from tunnel_env.geometry import ARM_SIGN_X, ARM_SIGN_Y, SPIN_SIGN
from tunnel_env.noise import CHANNELS_PER_SUBSTEP, uniforms_reference
from tunnel_env.state import S_TIME, S_YAWANG, S_YAWREF, STATE_SLICES

E_Z = np.array([0.0, 0.0, 1.0])
FORCE_ROWS = ("ground", "ceiling", "sidewall", "corner", "wind")  # rows of the forces array


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Body-to-world rotation of quaternion q = (w, x, y, z) (the unit-norm formula)."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rot_z(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_times_pure(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """q (x) (0, w), the quaternion product with a pure quaternion."""
    return np.array([-q[1:] @ w, *(q[0] * w + np.cross(q[1:], w))])


def vee(m: np.ndarray) -> np.ndarray:
    """The vector of a skew-symmetric matrix."""
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def innovations(key: int, step: int, substep: int, n_substeps: int) -> np.ndarray:
    """The substep's standardised-uniform innovations, one per random channel."""
    first = (step * n_substeps + substep) * CHANNELS_PER_SUBSTEP
    u = uniforms_reference(key, np.arange(first, first + CHANNELS_PER_SUBSTEP))
    return math.sqrt(3.0) * (2.0 * u - 1.0)


def tilt_scale(f_yaw: np.ndarray, tilt_limit_rad: float) -> float:
    """Largest s in (0, 1] for which (s f_x, s f_y, f_z) (yaw frame) has ZYX pitch and
    roll within the tilt limit: tan(pitch) = s f_x / f_z, sin(roll) = -s f_y / |f|."""
    fx, fy, fz = f_yaw
    s = 1.0
    if abs(fx) > 0.0:
        s = min(s, math.tan(tilt_limit_rad) * fz / abs(fx))
    # sin^2(roll) <= sin^2(lim)  <=>  s^2 (fy^2 cos^2 - fx^2 sin^2) <= sin^2 fz^2
    k = fy * fy * math.cos(tilt_limit_rad) ** 2 - fx * fx * math.sin(tilt_limit_rad) ** 2
    if k > 0.0:
        s = min(s, math.sin(tilt_limit_rad) * fz / math.sqrt(k))
    return s


def target_rotation(b: np.ndarray, psi: float) -> np.ndarray:
    """R_d = Rz(psi) Ry(theta) Rx(phi) with third column b (unit, yaw frame)."""
    e1 = np.array([b[2], 0.0, -b[0]]) / math.hypot(b[0], b[2])
    return rot_z(psi) @ np.column_stack([e1, np.cross(b, e1), b])


def sqrt_rate(err: np.ndarray, gain: float, accel: float) -> np.ndarray:
    """The square-root angle controller: -gain e near zero, braking at ``accel`` beyond."""
    lin = accel / gain ** 2
    far = -np.sign(err) * np.sqrt(2.0 * accel * np.maximum(np.abs(err) - 0.5 * lin, 0.0))
    return np.where(np.abs(err) <= lin, -gain * err, far)


def mixer(collective_n: float, tau: np.ndarray, config) -> np.ndarray:
    """Thrust-priority X mixer: collective first, roll/pitch scaled to fit, yaw last."""
    c = config
    d = c.arm_length_m / math.sqrt(2.0)
    tmax = c.rotor_thrust_max_n
    sx, sy, spin = np.array(ARM_SIGN_X), np.array(ARM_SIGN_Y), np.array(SPIN_SIGN)
    base = np.clip(collective_n / 4.0, 0.0, tmax)
    m_xy = tau[:2] / (4.0 * d)
    head = min(tmax - base, base)
    need = np.abs(m_xy).sum()
    if need > head:
        m_xy = m_xy * head / need
    p = base + sy * m_xy[0] - sx * m_xy[1]
    # the yaw share spin_i mz must keep every rotor in [0, tmax]
    lo = np.max(np.where(spin > 0, -p, p - tmax))
    hi = np.min(np.where(spin > 0, tmax - p, p))
    mz = np.clip(tau[2] / (4.0 * c.yaw_moment_coeff_m), lo, hi)
    return np.clip(p + spin * mz, 0.0, tmax)


def substep(state: np.ndarray, accel_cmd: np.ndarray, config, key: int, step: int,
            substep_index: int) -> tuple[np.ndarray, np.ndarray]:
    """One physics substep of one env.

    :param state: state row (layout ``tunnel_env.state.STATE_FIELDS``).
    :param accel_cmd: (a_x, a_y, a_z, yaw acceleration) commanded: the clipped action
        times ``config.accel_limits``.
    :param key: the episode's noise key; ``step``, ``substep_index``: the counters.
    :return: (new state row, (5, 3) effect forces of this substep, world, N, rows
        ``FORCE_ROWS``).
    """
    c = config
    dt, m, g = c.physics_dt_s, c.mass_kg, c.gravity_mps2
    J = np.diag(c.inertia_kgm2)
    sl = STATE_SLICES
    s = np.array(state, dtype=np.float64)
    p, v, q, w = s[sl["pos_m"]], s[sl["vel_mps"]], s[sl["quat_wxyz"]], s[sl["omega_radps"]]
    R = rotation_matrix(q)

    # ---- 1. inner loop: acceleration command -> rotor thrust commands -------------------
    yaw_acc = accel_cmd[3]
    yaw_rate_ref = s[S_YAWREF] + yaw_acc * dt
    if abs(yaw_rate_ref) > c.yaw_rate_limit_radps:
        yaw_rate_ref = math.copysign(c.yaw_rate_limit_radps, yaw_rate_ref)
        yaw_acc = 0.0
    psi = s[S_YAWANG] + yaw_rate_ref * dt
    f = np.array([accel_cmd[0], accel_cmd[1], g + accel_cmd[2]])  # desired specific force
    f_yaw = rot_z(psi).T @ f
    f_yaw[:2] *= tilt_scale(f_yaw, c.tilt_limit_rad)
    R_d = target_rotation(f_yaw / np.linalg.norm(f_yaw), psi)
    e_R = 0.5 * vee(R_d.T @ R - R.T @ R_d)
    w_d = np.empty(3)
    w_d[:2] = np.clip(sqrt_rate(e_R[:2], c.att_angle_gain_1ps, c.att_angle_accel_radps2),
                      -c.att_rate_limit_radps, c.att_rate_limit_radps)
    w_d[2] = yaw_rate_ref + np.clip(
        sqrt_rate(e_R[2], c.yaw_angle_gain_1ps, c.yaw_angle_accel_radps2),
        -c.yaw_rate_limit_radps, c.yaw_rate_limit_radps)
    gyro = np.cross(w, J @ w)
    integ = s[sl["rate_integral_rad"]]
    e_w = w_d[:2] - w[:2]
    tau = np.empty(3)
    tau_xy = J[:2, :2] @ (c.att_rate_gain_1ps * e_w + c.att_rate_ki_1ps2 * integ) + gyro[:2]
    lim = c.att_torque_limit_nm
    saturating = ((tau_xy > lim) & (e_w > 0)) | ((tau_xy < -lim) & (e_w < 0))  # anti-windup
    integ = np.where(saturating, integ, np.clip(integ + e_w * dt, -c.att_integral_limit_rad,
                                                c.att_integral_limit_rad))
    tau[:2] = np.clip(tau_xy, -lim, lim)
    tau[2] = J[2, 2] * yaw_acc + c.yaw_rate_kp_nms_per_rad * (w_d[2] - w[2]) + gyro[2]
    collective = m * f[2] / max(R[2, 2], 0.2)  # tilt-compensated
    thrust_cmd = mixer(collective, tau, c)
    alpha = 1.0 if c.motor_time_constant_s <= 0 else -math.expm1(-dt / c.motor_time_constant_s)
    thrust = s[sl["rotor_thrust_n"]] + alpha * (thrust_cmd - s[sl["rotor_thrust_n"]])

    # ---- 2. noise ------------------------------------------------------------------------
    xi = innovations(key, step, substep_index, c.n_substeps)
    wind = s[sl["wind_ou_mps2"]]
    f_wind = np.zeros(3)
    if c.wind:
        a = math.exp(-dt / c.wind_time_constant_s)
        wind = a * wind + c.wind_std_mps2 * math.sqrt(1 - a * a) * xi[0:3]
        norm = np.linalg.norm(wind)  # the wind force is norm-clipped at wind_max_mps2
        f_wind = m * wind * (1.0 if norm <= c.wind_max_mps2 else c.wind_max_mps2 / norm)

    # ---- 3. aero, rotor by rotor ---------------------------------------------------------
    a_sw = math.exp(-dt / c.sidewall_time_constant_s)
    ou = s[sl["sidewall_ou_n"]].reshape(4, 2)
    ou_scale = np.array([c.sidewall_std_lateral_n, c.sidewall_std_vertical_n]) * math.sqrt(
        1 - a_sw * a_sw)
    d = c.arm_length_m / math.sqrt(2.0)
    u = R @ E_Z  # every rotor's axis
    rim = c.rotor_radius_m * np.sqrt(np.maximum(0.0, 1.0 - u ** 2))  # disk reach per axis
    W, H = c.tunnel_width_m, c.tunnel_height_m
    f_body = np.zeros(3)
    torque = np.zeros(3)
    forces = np.zeros((5, 3))
    f_sidewall = np.zeros(3)
    for i in range(4):
        r_i = d * np.array([ARM_SIGN_X[i], ARM_SIGN_Y[i], 0.0])
        hub = p + R @ r_i
        d_ground, d_ceil = hub[2] - rim[2], H - hub[2] - rim[2]
        d_left, d_right = hub[1] - rim[1], W - hub[1] - rim[1]
        inc_g = ground_effect_ratio(hub[2], c.rotor_radius_m, c.thrust_ratio_cap) - 1.0 \
            if c.ground_effect else 0.0
        inc_c = ceiling_effect_ratio(H - hub[2], c.rotor_radius_m, c.ceiling_a1,
                                     c.ceiling_a2_cm, c.thrust_ratio_cap) - 1.0 \
            if c.ceiling_effect else 0.0
        k = float(corner_gain(min(d_left, d_right), min(d_ground, d_ceil), c.corner_range_m,
                              c.corner_gain)) if c.corner_effect else 1.0
        f_sw = np.zeros(3)
        if c.sidewall_effect and min(d_left, d_right) < c.sidewall_range_m:
            ou[i] = a_sw * ou[i] + ou_scale * xi[3 + 2 * i:5 + 2 * i]
            fy, fz = sidewall_force(d_left, d_right, ou[i, 0], ou[i, 1], c.sidewall_range_m,
                                    c.sidewall_max_lateral_n, c.sidewall_max_vertical_n)
            f_sw = k * np.array([0.0, float(fy), float(fz)])
        delivered = thrust[i] * (1.0 + k * (inc_g + inc_c))
        f_body += delivered * E_Z
        torque += np.cross(r_i, delivered * E_Z) + np.cross(r_i, R.T @ f_sw)
        torque += SPIN_SIGN[i] * c.yaw_moment_coeff_m * thrust[i] * E_Z  # rotor drag
        f_sidewall += f_sw
        forces[0] += thrust[i] * inc_g * u
        forces[1] += thrust[i] * inc_c * u
        forces[2] += f_sw / k
        forces[3] += thrust[i] * (k - 1.0) * (inc_g + inc_c) * u + f_sw * (k - 1.0) / k
    forces[4] = f_wind

    # ---- 4. rigid body, classical RK4 with the inputs held ---------------------------------
    f_world = f_wind + f_sidewall
    J_inv = np.linalg.inv(J)

    def deriv(x):
        v_, q_, w_ = x[3:6], x[6:10], x[10:13]
        return np.concatenate([
            v_,
            (rotation_matrix(q_) @ f_body + f_world) / m - g * E_Z,
            0.5 * quat_times_pure(q_, w_),
            J_inv @ (torque - np.cross(w_, J @ w_)),
        ])

    x = np.concatenate([p, v, q, w])
    k1 = deriv(x)
    k2 = deriv(x + 0.5 * dt * k1)
    k3 = deriv(x + 0.5 * dt * k2)
    k4 = deriv(x + dt * k3)
    x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    x[6:10] /= np.linalg.norm(x[6:10])

    out = s.copy()
    out[sl["pos_m"]], out[sl["vel_mps"]] = x[0:3], x[3:6]
    out[sl["quat_wxyz"]], out[sl["omega_radps"]] = x[6:10], x[10:13]
    out[sl["rotor_thrust_n"]] = thrust
    out[sl["rate_integral_rad"]] = integ
    out[S_YAWREF], out[S_YAWANG] = yaw_rate_ref, psi
    out[sl["wind_ou_mps2"]] = wind
    out[sl["sidewall_ou_n"]] = ou.ravel()
    out[S_TIME] += dt
    return out, forces
