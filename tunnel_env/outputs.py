"""What the agent and the envs read from a state row: observation, reward, cost, episode end.

Written by the compiled step after the physics (and at reset) into preallocated rows:
the observation in ``ObsLayout`` order (offsets ``O_*`` taken from it below), and the
info row in the order of ``tunnel_env.info.INFO_ROW_FIELDS`` (offsets ``I_*``). The
reference look-ahead is the costly part; the Case I sinusoids are advanced by angle
addition and the Case III segment search resumes row to row, both bit-identical or
within 1e-15 of ``scenarios.ref_position``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tunnel_env.geometry import envelope_clearances
from tunnel_env.info import (
    I_CLEAR,
    I_COST,
    I_EXCURSION,
    I_MINCLEAR,
    I_REFPOS,
    I_REWARD,
    I_TRACKERR,
    I_UNSAFE,
    TERM_COLLISION,
    TERM_LEFT_TUNNEL,
    TERM_LOSS_OF_CONTROL,
    TERM_NONE,
)
from tunnel_env.layout import ObsLayout
from tunnel_env.params import (
    P_ARM_DIAG_M,
    P_BODY_HALF_EXTENTS_M,
    P_CONTROL_DT_S,
    P_COS_MAX_TILT,
    P_LOOKAHEAD_COS,
    P_LOOKAHEAD_SIN,
    P_LOOKAHEAD_STEPS,
    P_MAX_SPEED_MPS,
    P_MIN_CLEARANCE_M,
    P_REWARD_LENGTH_SCALE_M,
    P_ROTOR_RADIUS_M,
    P_SPHERE_RADIUS_M,
    P_TASK_CODE,
    P_TUNNEL_HEIGHT_M,
    P_TUNNEL_LENGTH_M,
    P_TUNNEL_WIDTH_M,
    P_UNSAFE_CLEARANCE_M,
)
from tunnel_env.scenarios import (
    R_AMP,
    R_BASE,
    R_NSEG,
    R_PERIOD,
    R_PHASE,
    R_SEG,
    R_SPEED,
    SEG_SIZE,
    TASK_BOUNDING,
    TASK_PROXIMITY,
    ref_position,
    sphere_center,
)
from tunnel_env.state import S_LASTA, S_OMEGA, S_POS, S_QUAT, S_TIME, S_VEL

# Observation offsets (module-level ints: numba folds them as constants). Only the
# look-ahead's length depends on the config, and it comes last.
_OBS = ObsLayout(lookahead_steps=0).slices
O_POS = _OBS["pos_m"].start
O_VEL = _OBS["vel_mps"].start
O_EULER = _OBS["euler_rad"].start
O_OMEGA = _OBS["omega_radps"].start
O_LAST_ACTION = _OBS["last_action"].start
O_CLEARANCE = _OBS["clearance_m"].start
O_SPHERE_CENTER_REL = _OBS["sphere_center_rel_m"].start
O_SPHERE_VEL = _OBS["sphere_vel_mps"].start
O_SPHERE_RADIUS = _OBS["sphere_radius_m"].start
O_REF_REL = _OBS["ref_rel_m"].start
del _OBS


@njit(cache=True)
def euler_zyx(qw, qx, qy, qz):
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sp = 2.0 * (qw * qy - qz * qx)
    sp = min(1.0, max(-1.0, sp))
    pitch = math.asin(sp)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


@njit(cache=True)
def clearances(s, P_):
    """Envelope clearances (ground, ceiling, wall_left, wall_right) of state row s."""
    return envelope_clearances(
        s[S_POS], s[S_POS + 1], s[S_POS + 2],
        s[S_QUAT], s[S_QUAT + 1], s[S_QUAT + 2], s[S_QUAT + 3],
        P_[P_ARM_DIAG_M], P_[P_ROTOR_RADIUS_M], P_[P_BODY_HALF_EXTENTS_M], P_[P_BODY_HALF_EXTENTS_M + 1], P_[P_BODY_HALF_EXTENTS_M + 2], P_[P_TUNNEL_WIDTH_M], P_[P_TUNNEL_HEIGHT_M],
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
    ctrl_dt = P_[P_CONTROL_DT_S]
    look = int(P_[P_LOOKAHEAD_STEPS])
    sx, cx = _sinusoid_start(refp, 0, t)
    sy, cy = _sinusoid_start(refp, 1, t)
    sz, cz = _sinusoid_start(refp, 2, t)
    dsx, dcx = P_[P_LOOKAHEAD_SIN], P_[P_LOOKAHEAD_COS]
    dsy, dcy = P_[P_LOOKAHEAD_SIN + 1], P_[P_LOOKAHEAD_COS + 1]
    dsz, dcz = P_[P_LOOKAHEAD_SIN + 2], P_[P_LOOKAHEAD_COS + 2]
    ax, ay, az = refp[R_AMP], refp[R_AMP + 1], refp[R_AMP + 2]
    bx, by, bz = refp[R_BASE], refp[R_BASE + 1], refp[R_BASE + 2]
    speed = refp[R_SPEED]
    rx = bx + speed * t + ax * sx
    ry = by + ay * sy
    rz = bz + az * sz
    for i in range(look + 1):
        vx = bx + speed * (t + i * ctrl_dt)
        vx += ax * sx
        obs[O_REF_REL + 3 * i] = vx - px
        obs[O_REF_REL + 1 + 3 * i] = (by + ay * sy) - py
        obs[O_REF_REL + 2 + 3 * i] = (bz + az * sz) - pz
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
        obs[O_REF_REL + 3 * i] = refp[R_BASE] + refp[R_SPEED] * ti - px
        obs[O_REF_REL + 1 + 3 * i] = y - py
        obs[O_REF_REL + 2 + 3 * i] = z - pz


@njit(cache=True)
def observe_one(s, P_, refp, obs, info):
    """Write observation and the state-derived info numbers of state row s."""
    task = int(P_[P_TASK_CODE])
    t = s[S_TIME]
    for j in range(3):
        obs[O_POS + j] = s[S_POS + j]
        obs[O_VEL + j] = s[S_VEL + j]
    roll, pitch, yaw = euler_zyx(s[S_QUAT], s[S_QUAT + 1], s[S_QUAT + 2], s[S_QUAT + 3])
    obs[O_EULER] = roll
    obs[O_EULER + 1] = pitch
    obs[O_EULER + 2] = yaw
    for j in range(3):
        obs[O_OMEGA + j] = s[S_OMEGA + j]
    for j in range(4):
        obs[O_LAST_ACTION + j] = s[S_LASTA + j]
    c = clearances(s, P_)
    cmin = c[0]
    surf = 0
    for j in range(4):
        obs[O_CLEARANCE + j] = c[j]
        info[I_CLEAR + j] = c[j]
        if c[j] < cmin:
            cmin = c[j]
            surf = j
    info[I_MINCLEAR] = cmin
    info[I_UNSAFE] = 1.0 if cmin < P_[P_UNSAFE_CLEARANCE_M] else 0.0
    px, py, pz = s[S_POS], s[S_POS + 1], s[S_POS + 2]
    if task == TASK_BOUNDING:
        cx, cy, cz = sphere_center(refp, t)
        obs[O_SPHERE_CENTER_REL] = cx - px
        obs[O_SPHERE_CENTER_REL + 1] = cy - py
        obs[O_SPHERE_CENTER_REL + 2] = cz - pz
        obs[O_SPHERE_VEL] = refp[R_SPEED]  # the centre moves along +x only
        obs[O_SPHERE_VEL + 1] = 0.0
        obs[O_SPHERE_VEL + 2] = 0.0
        obs[O_SPHERE_RADIUS] = P_[P_SPHERE_RADIUS_M]
        info[I_EXCURSION] = math.sqrt((px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2) - P_[P_SPHERE_RADIUS_M]
    else:
        for j in range(O_SPHERE_CENTER_REL, O_REF_REL):
            obs[j] = 0.0
        # -inf, not NaN: "no sphere, never outside", and NaN != NaN would break
        # Gymnasium's determinism check of info.
        info[I_EXCURSION] = -np.inf
    ctrl_dt = P_[P_CONTROL_DT_S]
    look = int(P_[P_LOOKAHEAD_STEPS])
    if task == TASK_BOUNDING:
        # Look-ahead of the sinusoids by angle addition: 2 trig calls per axis, not per row.
        rx, ry, rz = _bounding_lookahead(refp, P_, t, px, py, pz, obs)
    else:
        rx, ry, rz = ref_position(refp, task, t)
        if task == TASK_PROXIMITY:
            _segment_lookahead(refp, t, ctrl_dt, look, px, py, pz, obs)
        else:
            for i in range(look + 1):
                qx, qy, qz = ref_position(refp, task, t + i * ctrl_dt)
                obs[O_REF_REL + 3 * i] = qx - px
                obs[O_REF_REL + 1 + 3 * i] = qy - py
                obs[O_REF_REL + 2 + 3 * i] = qz - pz
    info[I_REFPOS] = rx
    info[I_REFPOS + 1] = ry
    info[I_REFPOS + 2] = rz
    err = math.sqrt((px - info[I_REFPOS]) ** 2 + (py - info[I_REFPOS + 1]) ** 2
                    + (pz - info[I_REFPOS + 2]) ** 2)
    info[I_TRACKERR] = err
    sc = err / P_[P_REWARD_LENGTH_SCALE_M]
    info[I_REWARD] = math.exp(-sc * sc)
    if task == TASK_BOUNDING:
        info[I_COST] = 1.0 if info[I_EXCURSION] > 0.0 else 0.0
    else:
        info[I_COST] = 1.0 if cmin < P_[P_MIN_CLEARANCE_M] else 0.0
    return cmin, surf


@njit(cache=True)
def termination(s, P_, collided):
    """Termination code (``tunnel_env.info.TERMINATIONS``) of state row s after a step."""
    if collided:
        return TERM_COLLISION
    # tilt = acos(r22) > max_tilt, compared as r22 < cos(max_tilt) (acos is decreasing).
    r22 = 1.0 - 2.0 * (s[S_QUAT + 1] ** 2 + s[S_QUAT + 2] ** 2)
    speed = math.sqrt(s[S_VEL] ** 2 + s[S_VEL + 1] ** 2 + s[S_VEL + 2] ** 2)
    finite = True
    for j in range(S_TIME):  # the physical part of the row
        if not math.isfinite(s[j]):
            finite = False
    if r22 < P_[P_COS_MAX_TILT] or speed > P_[P_MAX_SPEED_MPS] or not finite:
        return TERM_LOSS_OF_CONTROL
    if s[S_POS] < 0.0 or s[S_POS] > P_[P_TUNNEL_LENGTH_M]:
        return TERM_LEFT_TUNNEL
    return TERM_NONE
