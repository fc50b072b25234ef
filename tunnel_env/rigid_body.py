"""The rigid body of the quadrotor and its integrator: classical RK4 with inputs held.

Paper eqs. 1-3: p' = v, v' = R T_b / m + F_w / m - g e_z, q' = q (x) (0, w) / 2,
w' = J^-1 (tau - w x J w), with the body thrust T_b = (0, 0, fzb) and torque tau held
constant over the substep (zero-order hold) and the quaternion renormalised after the
step. RK4 because it is exact for free fall and conserves the torque-free rotational
energy to O(dt^4); its four stages are cheap because the proximity effects are
evaluated once per substep, outside it. Scalars in and out so that the substep loop
keeps the state in registers; tunnel_env/reference.py states the same step in vectors.
"""

from __future__ import annotations

import math

from numba import njit

from tunnel_env.fastmath import KERNEL_FASTMATH


@njit(cache=True, fastmath=KERNEL_FASTMATH, inline="always")
def derivative(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, fzb, tx, ty, tz, fwx, fwy, fwz,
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


@njit(cache=True, fastmath=KERNEL_FASTMATH, inline="always")
def rk4_scalar(px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz,
                fzb, tx, ty, tz, fwx, fwy, fwz, inv_m, g, jx, jy, jz, cx, cy, cz, dt):
    """One classical RK4 step of (p, v, q, w), inputs held constant; returns the new 13.

    Scalars in and out, inverses precomputed (inv_m = 1/m, j = 1/I, c = gyroscopic
    coefficients), so that the substep loop keeps the state in registers.
    """
    h = 0.5 * dt
    a1x, a1y, a1z, q1w, q1x, q1y, q1z, w1x, w1y, w1z = derivative(
        vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, fzb, tx, ty, tz, fwx, fwy, fwz,
        inv_m, g, jx, jy, jz, cx, cy, cz)
    v2x, v2y, v2z = vx + h * a1x, vy + h * a1y, vz + h * a1z
    a2x, a2y, a2z, q2w, q2x, q2y, q2z, w2x, w2y, w2z = derivative(
        v2x, v2y, v2z, qw + h * q1w, qx + h * q1x, qy + h * q1y, qz + h * q1z,
        wx + h * w1x, wy + h * w1y, wz + h * w1z,
        fzb, tx, ty, tz, fwx, fwy, fwz, inv_m, g, jx, jy, jz, cx, cy, cz)
    v3x, v3y, v3z = vx + h * a2x, vy + h * a2y, vz + h * a2z
    a3x, a3y, a3z, q3w, q3x, q3y, q3z, w3x, w3y, w3z = derivative(
        v3x, v3y, v3z, qw + h * q2w, qx + h * q2x, qy + h * q2y, qz + h * q2z,
        wx + h * w2x, wy + h * w2y, wz + h * w2z,
        fzb, tx, ty, tz, fwx, fwy, fwz, inv_m, g, jx, jy, jz, cx, cy, cz)
    v4x, v4y, v4z = vx + dt * a3x, vy + dt * a3y, vz + dt * a3z
    a4x, a4y, a4z, q4w, q4x, q4y, q4z, w4x, w4y, w4z = derivative(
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


@njit(cache=True, fastmath=KERNEL_FASTMATH)
def rk4_row(s, fzb, tx, ty, tz, fwx, fwy, fwz, m, g, ixx, iyy, izz, dt):
    """:func:`rk4_scalar` on state row s in place (for tests and one-off use)."""
    jx, jy, jz = 1.0 / ixx, 1.0 / iyy, 1.0 / izz
    out = rk4_scalar(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9],
                     s[10], s[11], s[12], fzb, tx, ty, tz, fwx, fwy, fwz, 1.0 / m, g,
                     jx, jy, jz, (izz - iyy) * jx, (ixx - izz) * jy, (iyy - ixx) * jz, dt)
    for j in range(13):
        s[j] = out[j]
