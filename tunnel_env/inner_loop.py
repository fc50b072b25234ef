"""The inner loop (paper §VI-B): acceleration command -> attitude target -> torques -> rotors.

Runs at the physics rate inside the compiled step. One substep, in order:

1. **Thrust vector.** The desired specific force is f = (a_x, a_y, g + a_z) (world).
   In the frame of the yaw reference psi_r its horizontal part (f_xb, f_yb) is scaled
   by the largest s in (0, 1] that keeps the per-axis tilt limits (paper Table I,
   |pitch|, |roll| <= tilt_limit_rad) of the thrust direction f / |f|: the vertical
   part is never shrunk, the horizontal direction is kept.
2. **Attitude target.** R_d = Rz(psi_r) Ry(theta_d) Rx(phi_d) with body z along f:
   ZYX angles, so its roll and pitch are the limited ones and its yaw is psi_r exactly.
3. **Cascaded attitude control.** e_R = vee(R_d^T R - R^T R_d) / 2 (body frame; Lee,
   Leok, McClamroch 2010). Angle loop: a square-root controller (linear near zero,
   sqrt(2 alpha |e|) far away, so the commanded rate can always be braked within the
   angular-acceleration budget alpha and the angle does not overshoot), clipped to the
   rate limit. Rate loop: tau = J (k_w (w_d - w) + k_i int) + w x J w, torque-limited,
   the integral frozen while the torque saturates in its direction (anti-windup).
   Yaw: the yaw-rate reference r_r integrates the yaw-acceleration command (clipped to
   the yaw-rate limit) and psi_r integrates r_r; the loop holds psi_r (feed-forward of
   r_r and of the commanded yaw acceleration).
4. **Collective**, compensated for the actual tilt: T = m (g + a_z) / (R e_z . e_z).
5. **Thrust-priority mixer.** Collective first (clipped to [0, 4 T_max]), roll/pitch
   torque scaled by one factor to fit every rotor in [0, T_max], yaw torque last,
   clipped to what the remaining headroom allows: the collective and the direction of
   the roll/pitch torque are always delivered, so a lateral command never steals
   vertical thrust.

All functions are numba ``inline="always"`` scalar code; tests/test_inner_loop.py checks
each against its physical statement.
"""

from __future__ import annotations

import math

from numba import njit

from tunnel_env.geometry import ARM_SIGN_X, ARM_SIGN_Y, SPIN_SIGN

_FM = {"contract", "arcp"}


@njit(cache=True, fastmath=_FM, inline="always")
def tilt_scale(fxb, fyb, fz, tan_pitch, sin_roll, cos_roll):
    """Largest s in (0, 1] with |pitch|, |roll| of the direction (s fxb, s fyb, fz) within limits.

    ZYX angles in the yaw frame: tan(pitch) = fxb / fz, sin(roll) = -fyb / |f|. The pitch
    bound gives s <= tan_pitch fz / |fxb|; the roll bound s^2 (fyb^2 cos^2 - fxb^2 sin^2)
    <= sin^2 fz^2 binds only when the bracket is positive. fz > 0 (config: a_z limit < g).
    """
    s = 1.0
    ax = abs(fxb)
    if ax * s > tan_pitch * fz:
        s = tan_pitch * fz / ax
    k = fyb * fyb * cos_roll * cos_roll - fxb * fxb * sin_roll * sin_roll
    if k > 0.0:
        sr = sin_roll * fz / math.sqrt(k)
        if sr < s:
            s = sr
    return s


@njit(cache=True, fastmath=_FM, inline="always")
def target_rotation(fxb, fyb, fz, cpsi, spsi):
    """R_d = Rz(psi) Ry(theta) Rx(phi) whose third column is (fxb, fyb, fz) / |f| in the yaw frame.

    :return: the nine entries d00..d22 (world from desired body).
    """
    inv = 1.0 / math.sqrt(fxb * fxb + fyb * fyb + fz * fz)
    bx, by, bz = fxb * inv, fyb * inv, fz * inv
    c = math.sqrt(bx * bx + bz * bz)  # cos(roll) > 0 since bz > 0
    ic = 1.0 / c
    # yaw-frame columns: col1 = (cos th, 0, -sin th), col2 = col3 x col1, col3 = b
    e00, e01, e02 = bz * ic, -bx * by * ic, bx
    e10, e11, e12 = 0.0, c, by
    e20, e21, e22 = -bx * ic, -by * bz * ic, bz
    return (cpsi * e00 - spsi * e10, cpsi * e01 - spsi * e11, cpsi * e02 - spsi * e12,
            spsi * e00 + cpsi * e10, spsi * e01 + cpsi * e11, spsi * e02 + cpsi * e12,
            e20, e21, e22)


@njit(cache=True, fastmath=_FM, inline="always")
def attitude_error(d00, d01, d02, d10, d11, d12, d20, d21, d22,
                   r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """e_R = vee(R_d^T R - R^T R_d) / 2 (body frame), from the off-diagonal of E = R_d^T R."""
    e01 = d00 * r01 + d10 * r11 + d20 * r21
    e10 = d01 * r00 + d11 * r10 + d21 * r20
    e02 = d00 * r02 + d10 * r12 + d20 * r22
    e20 = d02 * r00 + d12 * r10 + d22 * r20
    e12 = d01 * r02 + d11 * r12 + d21 * r22
    e21 = d02 * r01 + d12 * r11 + d22 * r21
    return 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)


@njit(cache=True, fastmath=_FM, inline="always")
def sqrt_rate(err, gain, accel):
    """Rate that drives err to 0: -gain err near zero, -sqrt(2 accel (|err| - accel / (2 gain^2)))
    beyond |err| = accel / gain^2 (C1 at the junction); a rate that can be braked at accel."""
    a = abs(err)
    lin = accel / (gain * gain)
    if a <= lin:
        return -gain * err
    r = math.sqrt(2.0 * accel * (a - 0.5 * lin))
    return -r if err > 0.0 else r


@njit(cache=True, fastmath=_FM, inline="always")
def rate_axis(w_des, w, integ, j, k_w, k_i, tau_lim, gyro, dt, int_lim):
    """One rate-loop axis: torque J (k_w e + k_i int) + gyro, clipped; integral with anti-windup.

    :return: (torque N m, new integral rad).
    """
    e = w_des - w
    tau = j * (k_w * e + k_i * integ) + gyro
    if not (tau > tau_lim and e > 0.0) and not (tau < -tau_lim and e < 0.0):
        integ = min(int_lim, max(-int_lim, integ + e * dt))
    return min(tau_lim, max(-tau_lim, tau)), integ


@njit(cache=True, fastmath=_FM, inline="always")
def mix(t_coll, tau_x, tau_y, tau_z, d, km, tmax):
    """Thrust-priority desaturating X mixer: four rotor thrust commands in [0, T_max].

    Rotor i: T/4 + s (sy_i tau_x - sx_i tau_y) / (4 d) + k_i m_z, with s the largest
    factor in [0, 1] that fits every rotor given the collective, and m_z the yaw share
    tau_z / (4 km) clipped to the headroom left by collective and roll/pitch.
    """
    base = min(tmax, max(0.0, 0.25 * t_coll))
    mx = tau_x * (0.25 / d)
    my = tau_y * (0.25 / d)
    head = min(tmax - base, base)
    need = abs(mx) + abs(my)
    if need > head:
        sc = head / need
        mx *= sc
        my *= sc
    p0 = base + ARM_SIGN_Y[0] * mx - ARM_SIGN_X[0] * my
    p1 = base + ARM_SIGN_Y[1] * mx - ARM_SIGN_X[1] * my
    p2 = base + ARM_SIGN_Y[2] * mx - ARM_SIGN_X[2] * my
    p3 = base + ARM_SIGN_Y[3] * mx - ARM_SIGN_X[3] * my
    # yaw share k_i mz must keep p_i + k_i mz in [0, tmax]; 0 always fits
    # rotors 0, 2 spin +1 (share +mz), rotors 1, 3 spin -1 (share -mz): SPIN_SIGN
    lo = max(-p0, -p2, p1 - tmax, p3 - tmax)
    hi = min(tmax - p0, tmax - p2, p1, p3)
    mz = min(hi, max(lo, tau_z * (0.25 / km)))
    return (min(tmax, max(0.0, p0 + SPIN_SIGN[0] * mz)),
            min(tmax, max(0.0, p1 + SPIN_SIGN[1] * mz)),
            min(tmax, max(0.0, p2 + SPIN_SIGN[2] * mz)),
            min(tmax, max(0.0, p3 + SPIN_SIGN[3] * mz)))
