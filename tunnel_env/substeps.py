"""The physics of one control step: ``n_substeps`` substeps on one env's state row.

This is the hot loop, so it is written for the compiler: the state is read into
locals once and written back once, the rotors are unrolled, and every helper is
inlined; the physics it computes is stated readably in tunnel_env/reference.py and
checked against this code by tests/test_reference.py. Each substep, with its inputs
held (zero-order hold): the inner loop turns the command into rotor thrusts
(tunnel_env/inner_loop.py), the wind and sidewall noise states advance
(tunnel_env/noise.py), each rotor's proximity effects are applied (tunnel_env/aero.py),
and RK4 advances the rigid body (tunnel_env/rigid_body.py); it stops at a collision.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tunnel_env import inner_loop as il
from tunnel_env.aero import (
    ceiling_increment_nb,
    corner_gain_nb,
    ground_increment_nb,
    sidewall_force_nb,
)
from tunnel_env.fastmath import KERNEL_FASTMATH
from tunnel_env.geometry import ARM_SIGN_X, ARM_SIGN_Y, SPIN_SIGN, rotation_from_quat
from tunnel_env.noise import channel_counter, innovation
from tunnel_env.params import (
    P_ARM_DIAG_M,
    P_ATT_ANGLE_ACCEL_RADPS2,
    P_ATT_ANGLE_GAIN_1PS,
    P_ATT_INTEGRAL_LIMIT_RAD,
    P_ATT_RATE_GAIN_1PS,
    P_ATT_RATE_KI_1PS2,
    P_ATT_RATE_LIMIT_RADPS,
    P_ATT_TORQUE_LIMIT_NM,
    P_BODY_HALF_EXTENTS_M,
    P_CEILING_A1,
    P_CEILING_A2_CM,
    P_CEILING_EFFECT,
    P_CORNER_EFFECT,
    P_CORNER_GAIN,
    P_CORNER_RANGE_M,
    P_COS_TILT_LIMIT,
    P_GRAVITY_MPS2,
    P_GROUND_EFFECT,
    P_INERTIA_KGM2,
    P_MASS_KG,
    P_MOTOR_ALPHA,
    P_N_SUBSTEPS,
    P_PHYSICS_DT_S,
    P_RATIO_CAP_THRESHOLD,
    P_ROTOR_RADIUS_M,
    P_ROTOR_THRUST_MAX_N,
    P_SIDEWALL_EFFECT,
    P_SIDEWALL_MAX_LATERAL_N,
    P_SIDEWALL_MAX_VERTICAL_N,
    P_SIDEWALL_OU_A_LATERAL,
    P_SIDEWALL_OU_A_VERTICAL,
    P_SIDEWALL_OU_B_LATERAL,
    P_SIDEWALL_OU_B_VERTICAL,
    P_SIDEWALL_RANGE_M,
    P_SIN_TILT_LIMIT,
    P_TAN_TILT_LIMIT,
    P_THRUST_RATIO_CAP,
    P_TUNNEL_HEIGHT_M,
    P_TUNNEL_WIDTH_M,
    P_WIND,
    P_WIND_MAX_MPS2,
    P_WIND_OU_A,
    P_WIND_OU_B,
    P_YAW_ANGLE_ACCEL_RADPS2,
    P_YAW_ANGLE_GAIN_1PS,
    P_YAW_MOMENT_COEFF_M,
    P_YAW_RATE_KP_NMS_PER_RAD,
    P_YAW_RATE_LIMIT_RADPS,
)
from tunnel_env.rigid_body import rk4_scalar
from tunnel_env.state import (
    S_INT,
    S_OMEGA,
    S_POS,
    S_QUAT,
    S_ROTOR,
    S_SIDE,
    S_TIME,
    S_VEL,
    S_WIND,
    S_YAWANG,
    S_YAWREF,
)

# Random channels of one substep (tunnel_env/noise.py): wind x, y, z, then rotor i's
# sidewall lateral and vertical pair at SIDEWALL_CHANNEL + 2 i.
WIND_CHANNEL = 0
SIDEWALL_CHANNEL = 3


@njit(cache=True, fastmath=KERNEL_FASTMATH, inline="always")
def rotor_aero(i, thrust, sl, sv, py, pz, r10, r11, r12, r20, r21, r22, rim_z, rim_y,
               P_, key, ctr, acc):
    """Rotor i's clearances, proximity effects and sidewall noise in one substep.

    ``acc`` carries the running sums (fzb, tx, ty, tz, swy, swz, f_ground, f_ceil,
    f_corner, sw_y, sw_z, co_y, co_z, c_g, c_c, c_l, c_r) and is returned updated, each
    sum added to in rotor order (the order fixes the rounding). Also returns the rotor's
    new sidewall OU pair (sl, sv).
    """
    (fzb, tx, ty, tz, swy, swz, f_ground, f_ceil, f_corner, sw_y, sw_z, co_y, co_z,
     c_g, c_c, c_l, c_r) = acc
    d = P_[P_ARM_DIAG_M]
    height, width = P_[P_TUNNEL_HEIGHT_M], P_[P_TUNNEL_WIDTH_M]
    cap, thr = P_[P_THRUST_RATIO_CAP], P_[P_RATIO_CAP_THRESHOLD]
    swrange = P_[P_SIDEWALL_RANGE_M]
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
    rad = P_[P_ROTOR_RADIUS_M]
    r2 = rad * rad
    inc_g = ground_increment_nb(hz, r2, thr, cap) if P_[P_GROUND_EFFECT] > 0.0 else 0.0
    inc_c = (ceiling_increment_nb(height - hz, r2 * 1e4, P_[P_CEILING_A1], P_[P_CEILING_A2_CM],
                                  thr, cap) if P_[P_CEILING_EFFECT] > 0.0 else 0.0)
    dwall = min(dl, dr)
    k = corner_gain_nb(dwall, min(dg, dc), P_[P_CORNER_RANGE_M], P_[P_CORNER_GAIN],
                       P_[P_CORNER_EFFECT] > 0.0)
    if P_[P_SIDEWALL_EFFECT] > 0.0 and dwall < swrange:
        # The rotor's OU pair advances only while the rotor is in range: out of range
        # it has no effect, and a frozen stationary OU value is still a stationary draw.
        n0 = innovation(key, ctr)
        n1 = innovation(key, ctr + np.uint64(1))
        sl = P_[P_SIDEWALL_OU_A_LATERAL] * sl + P_[P_SIDEWALL_OU_B_LATERAL] * n0
        sv = P_[P_SIDEWALL_OU_A_VERTICAL] * sv + P_[P_SIDEWALL_OU_B_VERTICAL] * n1
        fy_w, fz_w = sidewall_force_nb(dl, dr, sl, sv, swrange, P_[P_SIDEWALL_MAX_LATERAL_N],
                                       P_[P_SIDEWALL_MAX_VERTICAL_N], k)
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
    tz += SPIN_SIGN[i] * P_[P_YAW_MOMENT_COEFF_M] * thrust
    return (sl, sv, (fzb, tx, ty, tz, swy, swz, f_ground, f_ceil, f_corner, sw_y, sw_z,
                     co_y, co_z, c_g, c_c, c_l, c_r))


@njit(cache=True, fastmath=KERNEL_FASTMATH)
def integrate(s, P_, key, step, ax_cmd, ay_cmd, az_cmd, yaw_acc_cmd, forces):
    """Run the control step's physics substeps on state row s (see the module doc).

    The state is loaded into locals once and written back once: inside the loop there
    are no memory stores, so the compiler need not reload state or parameters after
    each store (measured 7-12 % faster than the same substep on the state array).
    Adds the summed effect forces to ``forces``; returns (substeps done, collided,
    closest-surface index at the collision).
    """
    m, g, dt = P_[P_MASS_KG], P_[P_GRAVITY_MPS2], P_[P_PHYSICS_DT_S]
    ixx, iyy, izz = P_[P_INERTIA_KGM2], P_[P_INERTIA_KGM2 + 1], P_[P_INERTIA_KGM2 + 2]
    inv_m = 1.0 / m
    jx, jy, jz = 1.0 / ixx, 1.0 / iyy, 1.0 / izz
    gx, gy, gz = (izz - iyy) * jx, (ixx - izz) * jy, (iyy - ixx) * jz
    d, rad = P_[P_ARM_DIAG_M], P_[P_ROTOR_RADIUS_M]
    km, tmax = P_[P_YAW_MOMENT_COEFF_M], P_[P_ROTOR_THRUST_MAX_N]
    width, height = P_[P_TUNNEL_WIDTH_M], P_[P_TUNNEL_HEIGHT_M]
    tan_t, sin_t, cos_t = P_[P_TAN_TILT_LIMIT], P_[P_SIN_TILT_LIMIT], P_[P_COS_TILT_LIMIT]
    lim = P_[P_ATT_INTEGRAL_LIMIT_RAD]
    yrl = P_[P_YAW_RATE_LIMIT_RADPS]
    k_ang, a_ang = P_[P_ATT_ANGLE_GAIN_1PS], P_[P_ATT_ANGLE_ACCEL_RADPS2]
    rate_lim = P_[P_ATT_RATE_LIMIT_RADPS]
    k_rate, ki_rate = P_[P_ATT_RATE_GAIN_1PS], P_[P_ATT_RATE_KI_1PS2]
    tau_lim = P_[P_ATT_TORQUE_LIMIT_NM]
    k_yaw, a_yaw = P_[P_YAW_ANGLE_GAIN_1PS], P_[P_YAW_ANGLE_ACCEL_RADPS2]
    yaw_kp = P_[P_YAW_RATE_KP_NMS_PER_RAD]
    fz = g + az_cmd  # > 0: the config keeps accel_limit_z below g
    alpha = P_[P_MOTOR_ALPHA]
    bx = P_[P_BODY_HALF_EXTENTS_M]
    by = P_[P_BODY_HALF_EXTENTS_M + 1]
    bz = P_[P_BODY_HALF_EXTENTS_M + 2]
    wind_on = P_[P_WIND] > 0.0
    wa, wb, wmax = P_[P_WIND_OU_A], P_[P_WIND_OU_B], P_[P_WIND_MAX_MPS2]
    nsub = int(P_[P_N_SUBSTEPS])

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
        ctr = channel_counter(step, sub, nsub, WIND_CHANNEL)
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
        l0, v0, acc = rotor_aero(0, t0, l0, v0, py, pz, r10, r11, r12, r20, r21, r22,
                                  rim_z, rim_y, P_, key, ctr + np.uint64(SIDEWALL_CHANNEL + 0), acc)
        l1, v1, acc = rotor_aero(1, t1, l1, v1, py, pz, r10, r11, r12, r20, r21, r22,
                                  rim_z, rim_y, P_, key, ctr + np.uint64(SIDEWALL_CHANNEL + 2), acc)
        l2, v2, acc = rotor_aero(2, t2, l2, v2, py, pz, r10, r11, r12, r20, r21, r22,
                                  rim_z, rim_y, P_, key, ctr + np.uint64(SIDEWALL_CHANNEL + 4), acc)
        l3, v3, acc = rotor_aero(3, t3, l3, v3, py, pz, r10, r11, r12, r20, r21, r22,
                                  rim_z, rim_y, P_, key, ctr + np.uint64(SIDEWALL_CHANNEL + 6), acc)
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
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = rk4_scalar(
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
