"""The shield's certificate and filter, compiled: one call filters a whole batch.

An action is *certified* when, after holding it for one control period under the worst
disturbance, a known backup (full braking, then at rest) keeps every constraint for all
later time under the shield's model (docs/shield.md). Horizontally the model is the
inner loop itself, reduced per world axis: the tilt behind the square-root angle law,
the rate loop, the torque limits shared through the mixer's headroom and the motor lag,
rolled out at ROLLOUT_STEP_S (the backups at BRAKE_STEP_S until their tilt axes have
settled, then bounded in closed form: _tail_extent); the disturbance enters the position
as d t^2 / 2 (the rollout does not depend on position, so the worst case along a surface
normal is the bound pushing toward it). Vertically the collective acts through the motor lag alone,
so the stopping point of the lag-shifted state s~ = s + tau v, v~ = v + tau a (exact
double integrator in the command, drifting by tau d) is used in closed form. The motors'
state is not observed: the candidate period starts it at the rate loop's command for the
last applied action, and the walls' backups allow a tilt-rate error toward the wall. Case I
bounds the vehicle inside a box (x, y, z extents about the moving centre) and certifies
the sphere when the box's half-diagonal fits. Module docs: docs/shield.md.

When the agent's action is not certified, the filter moves it toward the backup along
the segment between them and returns the certified point closest to the agent's
(regula falsi on the margin; the Case I sphere jointly first, then the vertical, then
the walls). When not even the backup is certified (a state the model says cannot be saved, or one outside its
assumptions) it applies the backup and reports the step uncertified. In Cases II and III a
governor first caps the command along the tunnel (the speed there is not certified).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from tunnel_env.inner_loop import sqrt_rate, tilt_scale
from tunnel_env.safety.model import BRAKE_STEP_S, ROLLOUT_HORIZON_S, ROLLOUT_STEP_S, M
from tunnel_env.safety.trig import sin_small, sinc_of_square, tan_small

_M_DT, _M_G = M["dt_s"], M["gravity_mps2"]
_M_AX, _M_AY, _M_AZ, _M_AYAW = M["act_x"], M["act_y"], M["act_z"], M["act_yaw"]
_M_TANP, _M_SINR, _M_COSR, _M_TLIM = M["tan_pitch"], M["sin_roll"], M["cos_roll"], M["tilt_limit_rad"]
_M_KANG, _M_AANG, _M_RLIM, _M_KRATE, _M_TACC, _M_TMOT = (
    M["att_gain"], M["att_accel"], M["att_rate_limit"], M["att_rate_gain"], M["att_torque_accel"],
    M["motor_lag_s"])
_M_ARM, _M_TMAX, _M_MASS, _M_IXY = M["mix_arm_m"], M["rotor_max_n"], M["mass_kg"], M["inertia_xy"]
_M_LAGZ = M["lag_z_s"]
_M_VERRH, _M_VERRZ, _M_WERR, _M_SWERR = (M["model_err_xy_mps"], M["model_err_z_mps"], M["model_err_rate_radps"],
                                         M["sphere_rate_err_radps"])
_M_YLO, _M_YHI, _M_ZLO, _M_ZHI = M["y_lo"], M["y_hi"], M["z_lo"], M["z_hi"]
_M_DA, _M_VALONG = M["d_along"], M["speed_along_max"]
_M_DW, _M_BW, _M_DG, _M_BG, _M_DC, _M_BC = (M["d_wall"], M["brake_wall"], M["d_ground"],
                                           M["brake_ground"], M["d_ceiling"], M["brake_ceiling"])
_M_SUC, _M_UPMAX = M["suction_ceiling"], M["climb_max_mps2"]
_M_SPUSHH, _M_SPUSHV, _M_SDH, _M_SDV, _M_SMARG = (M["sphere_push_h"], M["sphere_push_v"], M["sphere_d_h"],
                                                 M["sphere_d_v"], M["sphere_margin"])
_M_CG, _M_CC, _M_CW, _M_TILT = (M["min_clear_ground"], M["min_clear_ceiling"], M["min_clear_wall"],
                                M["tilt_max_rad"])
_M_YAWR, _M_HOLDYAW, _M_YBAND, _M_RES, _M_SINSIDE = (M["yaw_rate_max"], M["hold_yaw"], M["yaw_band"],
                                                     M["reserve_m"], M["sphere_inside_limits"])
_M_SEPS, _M_GE, _M_GC, _M_UP, _M_LO = (M["settle_eps"], M["settle_ge0"], M["settle_gc0"], M["settle_up0"],
                                       M["settle_lo0"])

# Observation fields the kernel reads, packed by obs_index (ObsLayout names).
OBS_FIELDS = ("pos_m", "vel_mps", "euler_rad", "omega_radps", "last_action", "clearance_m",
              "sphere_center_rel_m", "sphere_vel_mps", "sphere_radius_m")
# The model needs the yaw to follow its reference: with the yaw torque starved in the mixer
# the yaw drifts, the attitude error then mixes yaw into roll and pitch and the thrust
# turns away from its target (measured: at 0.8 rad off, a wall push was delivered toward
# the wall for a second). Beyond this the state is outside the model (rad).
YAW_TRACK_RAD = 0.3
BRACKET = 1.0 / 64.0  # the closest certified point on the segment is found to this fraction of it
# The speed governor (Cases II and III): command along the motion per m/s of speed left
# (1/s), and how far ahead the present tilt's push is counted (s, about the attitude
# loop's reversal time).
SPEED_GAIN, SPEED_LEAD_S = 2.0, 0.15
_N_ROLL = int(round(ROLLOUT_HORIZON_S / BRAKE_STEP_S))
_FM = {"contract", "arcp"}


def obs_index(layout) -> np.ndarray:
    """Start index of each OBS_FIELDS entry in the observation (int64)."""
    return np.array([layout[name].start for name in OBS_FIELDS], dtype=np.int64)


# ---- vertical: closed form --------------------------------------------------------------
@njit(cache=True, fastmath=_FM, inline="always")
def _extent(s, v, alpha, brake, dt, lag_d, v_err):
    """Largest s (m) that lag-shifted (s, v) reaches under ``alpha`` (command + worst
    disturbance toward +s) for ``dt``, then braking at ``brake`` until at rest; the shifted
    position drifts by ``lag_d`` m/s over that time and ``v_err`` (m/s) is added to v."""
    v = v + v_err
    s1 = s + v * dt + 0.5 * alpha * dt * dt
    v1 = v + alpha * dt
    top = max(s, s1)
    if v > 0.0 and v1 < 0.0:
        top = max(top, s - v * v / (2.0 * alpha))  # the in-step peak; alpha < 0 here
    t_rest = dt
    if v1 > 0.0:
        top = max(top, s1 + v1 * v1 / (2.0 * brake))
        t_rest += v1 / brake
    return top + lag_d * t_rest


@njit(cache=True, fastmath=_FM, inline="always")
def _vertical_margin(s, v, uz, lo, hi, d_lo, d_hi, b_lo, b_hi, mv):
    """Margin (m, >= 0 certified) of lo <= s <= hi for vertical command uz."""
    dt, lag, err = mv[_M_DT], mv[_M_LAGZ], mv[_M_VERRZ]
    up = _extent(s, v, uz + d_hi, b_hi, dt, lag * d_hi, err)
    down = _extent(-s, -v, -uz + d_lo, b_lo, dt, lag * d_lo, err)
    return min(hi - up, -lo - down)


# ---- horizontal: the attitude loop rolled out ------------------------------------------
@njit(cache=True, fastmath=_FM, inline="always")
def _tilt_target(u, fz, mv):
    return _tilt_of(u / fz, mv)


@njit(cache=True, fastmath=_FM, inline="always")
def _tilt_of(q, mv):
    """The tilt (rad) whose tangent is q, clipped to the tilt limit. Callers with two targets
    from one collective divide once: a second division by the same number could become a
    multiplication by its reciprocal (fastmath arcp) and move the target by an ulp."""
    return min(mv[_M_TLIM], max(-mv[_M_TLIM], math.atan(q)))


@njit(cache=True, fastmath=_FM, inline="always")
def _mix_accel(fz, mv):
    """Roll + pitch angular acceleration the mixer's headroom allows at collective m fz (rad/s^2)."""
    base = min(mv[_M_TMAX], mv[_M_MASS] * fz / 4.0)
    head = min(mv[_M_TMAX] - base, base)
    return 4.0 * mv[_M_ARM] * head / mv[_M_IXY]


@njit(cache=True, fastmath=_FM, inline="always")
def _att_error(dx, dy):
    """Per-axis attitude error the angle loop sees for tilt errors (dx, dy) rad: the
    geometric error vee(R_d^T R - R^T R_d) / 2 has magnitude sin(angle), not the angle."""
    k = sinc_of_square(dx * dx + dy * dy)
    return dx * k, dy * k


@njit(cache=True, fastmath=_FM, inline="always")
def _limit_torques(cx, cy, cpsi, spsi, lim, mv):
    """World-axis angular accelerations (cx, cy) after the body-frame limits: each body axis
    clipped to the torque limit, and the pair scaled so |b_x| + |b_y| fits the mixer's
    headroom ``lim`` (the body frame is the world's turned by the yaw)."""
    bx = cpsi * cx + spsi * cy
    by = -spsi * cx + cpsi * cy
    t = mv[_M_TACC]
    bx = min(t, max(-t, bx))
    by = min(t, max(-t, by))
    need = abs(bx) + abs(by)
    if need > lim:
        bx *= lim / need
        by *= lim / need
    return cpsi * bx - spsi * by, spsi * bx + cpsi * by


@njit(cache=True, fastmath=_FM, inline="always")
def _motor_factor(h, mv):
    """1 - exp(-h / motor lag): the motor state's step toward a held input (1 without lag)."""
    return 1.0 - math.exp(-h / mv[_M_TMOT]) if mv[_M_TMOT] > 0.0 else 1.0


@njit(cache=True, fastmath=_FM, inline="always")
def _att_step(t, w, al, goal, lim, h, km, mv):
    """One rollout step of one tilt axis: angle law -> rate command -> rate loop (torque
    limit ``lim`` rad/s^2) -> motor lag on the angular acceleration (``km`` = 1 - exp(-h /
    motor lag), exact for a held input). Returns (t, w, al)."""
    e = t - goal
    r = min(mv[_M_RLIM], max(-mv[_M_RLIM], sqrt_rate(sin_small(e), mv[_M_KANG], mv[_M_AANG])))
    c = min(lim, max(-lim, mv[_M_KRATE] * (r - w)))
    al += (c - al) * km
    w += al * h
    return t + w * h, w, al


@njit(cache=True, fastmath=_FM, inline="always")
def _torque_command(ex, ey, wx, wy, lim, cpsi, spsi, mv):
    """World-axis angular accelerations (rad/s^2) the rate loop commands for tilt errors
    (ex, ey) to target and tilt rates (wx, wy): angle law -> rate command -> rate loop,
    body-frame torque limits and shared headroom ``lim``."""
    ex, ey = _att_error(ex, ey)
    rx = min(mv[_M_RLIM], max(-mv[_M_RLIM], sqrt_rate(ex, mv[_M_KANG], mv[_M_AANG])))
    ry = min(mv[_M_RLIM], max(-mv[_M_RLIM], sqrt_rate(ey, mv[_M_KANG], mv[_M_AANG])))
    return _limit_torques(mv[_M_KRATE] * (rx - wx), mv[_M_KRATE] * (ry - wy), cpsi, spsi, lim, mv)


@njit(cache=True, fastmath=_FM, inline="always")
def _tilt_pair_step(tx, wx, ax, ty, wy, ay, ex, ey, lim, cpsi, spsi, h, km, mv):
    """One rollout step of both tilt axes from their errors (ex, ey) to target: angle law ->
    rate command -> rate loop, body-frame torque limits and shared headroom -> motor lag.
    Returns (tx, wx, ax, ty, wy, ay): tilts, rates and motor states."""
    cx, cy = _torque_command(ex, ey, wx, wy, lim, cpsi, spsi, mv)
    ax += (cx - ax) * km
    ay += (cy - ay) * km
    wx += ax * h
    wy += ay * h
    return tx + wx * h, wx, ax, ty + wy * h, wy, ay


@njit(cache=True, fastmath=_FM)
def _candidate(px, vx, tx, wx, py, vy, ty, wy, ux, uy, fz, cpsi, spsi, ax_al, ay_al, mv, cs):
    """Both horizontal axes under command (ux, uy) at collective fz for one control period,
    sharing the mixer's headroom, from the motor states (ax_al, ay_al) (rad/s^2). cs <- end
    state (p, v, tilt, rate, motor state) per axis and each axis' largest and smallest
    position over the period (no disturbance)."""
    n_c = max(1, int(round(mv[_M_DT] / ROLLOUT_STEP_S)))
    h = mv[_M_DT] / n_c  # whole steps over the control period, at most ROLLOUT_STEP_S
    km = _motor_factor(h, mv)
    gx, gy = _tilt_target(ux, fz, mv), _tilt_target(uy, fz, mv)
    lim = _mix_accel(fz, mv)
    hi_x = lo_x = px
    hi_y = lo_y = py
    for _ in range(n_c):
        tx, wx, ax_al, ty, wy, ay_al = _tilt_pair_step(tx, wx, ax_al, ty, wy, ay_al, tx - gx, ty - gy, lim,
                                                       cpsi, spsi, h, km, mv)
        vx += fz * tan_small(tx) * h
        vy += fz * tan_small(ty) * h
        px += vx * h
        py += vy * h
        hi_x, lo_x = max(hi_x, px), min(lo_x, px)
        hi_y, lo_y = max(hi_y, py), min(lo_y, py)
    cs[0], cs[1], cs[2], cs[3], cs[4] = px, vx, tx, wx, ax_al
    cs[5], cs[6], cs[7], cs[8], cs[9] = py, vy, ty, wy, ay_al
    cs[10], cs[11], cs[12], cs[13] = hi_x, lo_x, hi_y, lo_y


@njit(cache=True, fastmath=_FM, inline="always")
def _side_step(p, v, t, w, al, ext, side, goal, tau, fz_lo, fz_hi, lim, h, km, d, mv):
    """One step of one horizontal axis' backup pushing away from ``side`` (+1: +axis) with
    its tilt toward ``goal``; ``tau``: the time at the step's end. Returns the new
    (p, v, t, w, al, ext), vq and whether it only recedes from here."""
    t, w, al = _att_step(t, w, al, goal, lim, h, km, mv)
    tan_t = tan_small(t)
    # the vertical command is the agent's: the worst collective at each instant
    v += (fz_hi if side * t > 0.0 else fz_lo) * tan_t * h
    p += v * h
    ext = max(ext, side * p + 0.5 * d * tau * tau)
    vq = side * v + d * tau
    done = vq <= 0.0 and side * fz_lo * tan_t + d <= 0.0  # moving away and accelerating away
    return p, v, t, w, al, ext, vq, done


@njit(cache=True, fastmath=_FM, inline="always")
def _settle_bounds(xe, xw, xa, mv):
    """(largest later |tilt error|, largest later |torque command|) of one tilt axis from
    (error, rate, motor state) while no clip binds, linearised (model.settle_terms)."""
    ae, aw, aa = abs(xe), abs(xw), abs(xa)
    eb = mv[_M_GE] * ae + mv[_M_GE + 1] * aw + mv[_M_GE + 2] * aa
    return eb, mv[_M_GC] * ae + mv[_M_GC + 1] * aw + mv[_M_GC + 2] * aa


@njit(cache=True, fastmath=_FM, inline="always")
def _settle_sum(xe, xw, xa, mv):
    """The largest later sum of tilt errors e_1 + ... + e_k (rad, >= 0) of one tilt axis
    while no clip binds."""
    s = xe * (mv[_M_UP] if xe >= 0.0 else mv[_M_LO])
    s += xw * (mv[_M_UP + 1] if xw >= 0.0 else mv[_M_LO + 1])
    s += xa * (mv[_M_UP + 2] if xa >= 0.0 else mv[_M_LO + 2])
    return max(s, 0.0)


@njit(cache=True, fastmath=_FM, inline="always")
def _tail_extent(p, v, ext, side, tau, d, h, fz_lo, sec2, a_net, e_sum):
    """The rollout's excursion toward ``side``, continued for ever, once the pushing axis has
    settled: its tilt error e stays within settle_eps and short of the goal's tilt, so the
    push is at least fz_lo tan(|goal| - e) >= a_net + d - fz_lo sec^2(goal) e (tan is
    convex). The speed toward the side at step j then never exceeds vq = its present value
    plus h fz_lo sec^2 times the largest sum of later errors ``e_sum``, less j h a_net, and
    each step moves the position (disturbance included) by h (speed - d h / 2): the largest
    partial sum of that bounds every later excursion of the rollout (the same steps)."""
    vq = side * v + d * tau + h * fz_lo * sec2 * e_sum - 0.5 * d * h
    n = math.floor(vq / (h * a_net)) if vq > 0.0 else 0.0
    return max(ext, side * p + 0.5 * d * tau * tau + h * (n * vq - 0.5 * h * a_net * n * (n + 1.0)))


@njit(cache=True, fastmath=_FM, inline="always")
def _sphere_settled(p, v, t, w, al, ext, side, goal, tau, fz_lo, lim, h, d, sec2, a_net, mv):
    """_tail_extent for a sphere backup's axis (_side_step) if it has settled (every later
    torque command inside ``lim``, the angle law's sin(e) counted), else -inf."""
    xe, xw, xa = side * (t - goal), side * w, side * al  # positive: less push away
    eb, cb = _settle_bounds(xe, xw, xa, mv)
    cb += mv[_M_KRATE] * mv[_M_KANG] * eb * eb * eb / 6.0  # |e - sin e| <= |e|^3 / 6
    if not (a_net > 0.0 and mv[_M_SEPS] > 0.0 and eb <= mv[_M_SEPS] and eb < abs(goal) and cb <= lim):
        return -np.inf
    return _tail_extent(p, v, ext, side, tau, d, h, fz_lo, sec2, a_net, _settle_sum(xe, xw, xa, mv))


@njit(cache=True, fastmath=_FM, inline="always")
def _wall_settled(p, v, t, w, al, tx, wx, alx, ext, side, goal, tau, fz_lo, lim, h, d, sec2, a_net, mv):
    """_tail_extent for a wall backup (_wall_step) if both tilt axes have settled (the
    pushing one toward ``goal``, x toward level; every later torque pair inside the body
    frame's limits, which then do not bind, and the geometric error's sin(a) / a
    counted), else -inf."""
    xe, xw, xa = side * (t - goal), side * w, side * al
    eb, cb = _settle_bounds(xe, xw, xa, mv)
    ebx, cbx = _settle_bounds(tx, wx, alx, mv)
    if not (a_net > 0.0 and mv[_M_SEPS] > 0.0 and eb <= mv[_M_SEPS] and ebx <= mv[_M_SEPS] and eb < abs(goal)):
        return -np.inf  # (most steps: tested before the torque bound's square root)
    k = mv[_M_KRATE] * mv[_M_KANG] * (eb * eb + ebx * ebx) / 6.0  # |e (1 - sin(a) / a)| <= |e| a^2 / 6
    c = math.sqrt((cb + k * eb) ** 2 + (cbx + k * ebx) ** 2)
    if not (math.sqrt(2.0) * c <= lim and c <= mv[_M_TACC]):
        return -np.inf
    return _tail_extent(p, v, ext, side, tau, d, h, fz_lo, sec2, a_net, _settle_sum(xe, xw, xa, mv))


@njit(cache=True, fastmath=_FM)
def _sphere_left(cs, left, err, e0, push, d_x, d_y, mv):
    """left - X^2 when that is < 0 already, else left - X^2 - Y^2, with X and Y (m, >= 0)
    the largest excursions of the x and y axes toward either side: per axis and side, the
    candidate period (its extreme in cs, _candidate's end state), then the backup pushing
    away from that side at ``push`` under the worst disturbance (d_x, d_y) toward it until
    the axis moves and accelerates away; the model error ``err`` (m/s) added to the speed
    and ``e0`` (m) to the extreme toward each side. The disturbance adds d tau^2 / 2 to the
    position and d tau to the velocity, tau counted from the start of the candidate period.
    All four rollouts (two axes, two sides) run in one loop, so that the CPU overlaps their
    independent chains, each the same arithmetic as alone; y's stop when x alone misses."""
    t0 = mv[_M_DT]
    h = BRAKE_STEP_S
    km = _motor_factor(h, mv)
    fz_lo, fz_hi = mv[_M_G] - mv[_M_SPUSHV], mv[_M_G] + mv[_M_SPUSHV]
    q = push / fz_lo  # the smallest collective: the largest tilt
    goal1, goal2 = _tilt_of(-q, mv), _tilt_of(q, mv)
    lim = 0.5 * min(_mix_accel(fz_lo, mv), _mix_accel(fz_hi, mv))  # half the headroom per axis
    # x toward +x (1) and -x (2), y toward +y (3) and -y (4)
    e1 = (cs[10] + e0) + 0.5 * d_x * t0 * t0
    e2 = -(cs[11] - e0) + 0.5 * d_x * t0 * t0
    e3 = (cs[12] + e0) + 0.5 * d_y * t0 * t0
    e4 = -(cs[13] - e0) + 0.5 * d_y * t0 * t0
    ew = mv[_M_SWERR]  # the tilt rate's model error, toward each side
    p1, v1, t1, w1, al1 = cs[0], cs[1] + err, cs[2], cs[3] + ew, cs[4]
    p2, v2, t2, w2, al2 = cs[0], cs[1] - err, cs[2], cs[3] - ew, cs[4]
    p3, v3, t3, w3, al3 = cs[5], cs[6] + err, cs[7], cs[8] + ew, cs[9]
    p4, v4, t4, w4, al4 = cs[5], cs[6] - err, cs[7], cs[8] - ew, cs[9]
    tan_q = math.tan(abs(goal1))  # the settled tail (_tail_extent): the push once at the goal
    sec2 = 1.0 + tan_q * tan_q
    net_x, net_y = fz_lo * tan_q - d_x, fz_lo * tan_q - d_y
    tau = t0
    vq1 = vq2 = vq3 = vq4 = 0.0
    on1 = on2 = on3 = on4 = True
    left_x = 0.0
    x_open = True  # x's rollouts not yet all done and counted
    for _ in range(_N_ROLL):
        tau += h
        if on1:
            p1, v1, t1, w1, al1, e1, vq1, done = _side_step(p1, v1, t1, w1, al1, e1, 1.0, goal1, tau, fz_lo,
                                                            fz_hi, lim, h, km, d_x, mv)
            on1 = not done
            if on1:
                u = _sphere_settled(p1, v1, t1, w1, al1, e1, 1.0, goal1, tau, fz_lo, lim, h, d_x, sec2,
                                    net_x, mv)
                if u > -np.inf:
                    e1, on1 = u, False
        if on2:
            p2, v2, t2, w2, al2, e2, vq2, done = _side_step(p2, v2, t2, w2, al2, e2, -1.0, goal2, tau, fz_lo,
                                                            fz_hi, lim, h, km, d_x, mv)
            on2 = not done
            if on2:
                u = _sphere_settled(p2, v2, t2, w2, al2, e2, -1.0, goal2, tau, fz_lo, lim, h, d_x, sec2,
                                    net_x, mv)
                if u > -np.inf:
                    e2, on2 = u, False
        if on3:
            p3, v3, t3, w3, al3, e3, vq3, done = _side_step(p3, v3, t3, w3, al3, e3, 1.0, goal1, tau, fz_lo,
                                                            fz_hi, lim, h, km, d_y, mv)
            on3 = not done
            if on3:
                u = _sphere_settled(p3, v3, t3, w3, al3, e3, 1.0, goal1, tau, fz_lo, lim, h, d_y, sec2,
                                    net_y, mv)
                if u > -np.inf:
                    e3, on3 = u, False
        if on4:
            p4, v4, t4, w4, al4, e4, vq4, done = _side_step(p4, v4, t4, w4, al4, e4, -1.0, goal2, tau, fz_lo,
                                                            fz_hi, lim, h, km, d_y, mv)
            on4 = not done
            if on4:
                u = _sphere_settled(p4, v4, t4, w4, al4, e4, -1.0, goal2, tau, fz_lo, lim, h, d_y, sec2,
                                    net_y, mv)
                if u > -np.inf:
                    e4, on4 = u, False
        if x_open and not (on1 or on2):
            x_open = False
            ex = max(max(0.0, e1), e2)
            left_x = left - ex * ex
            if left_x < 0.0:
                return left_x
        if not (on1 or on2 or on3 or on4):
            break
    # not at rest by the horizon (a weak brake): the tilt has settled, the rest is closed form
    if on1:
        e1 = e1 + max(vq1, 0.0) ** 2 / (2.0 * max(push - d_x, 1e-9))
    if on2:
        e2 = e2 + max(vq2, 0.0) ** 2 / (2.0 * max(push - d_x, 1e-9))
    if x_open:
        ex = max(max(0.0, e1), e2)
        left_x = left - ex * ex
        if left_x < 0.0:
            return left_x
    if on3:
        e3 = e3 + max(vq3, 0.0) ** 2 / (2.0 * max(push - d_y, 1e-9))
    if on4:
        e4 = e4 + max(vq4, 0.0) ** 2 / (2.0 * max(push - d_y, 1e-9))
    ey = max(max(0.0, e3), e4)
    return left_x - ey * ey



# Per-env state the margins read (indices into a small work vector).
(_PX, _VX, _TX, _WX, _PY, _VY, _TY, _WY, _SZ, _VZ, _CPSI, _SPSI,
 _EX, _EVX, _EY, _EVY, _ZS, _ZV, _RKEEP, _SPHERE, _AX0, _AY0, _RADIUS, _YAWERR, _YAWDOT, _INSPHERE) = range(26)
_NST = 26


@njit(cache=True, fastmath=_FM, inline="always")
def _delivered(ux, uy, uz, cpsi, spsi, mv):
    """World acceleration (m/s^2) the inner loop aims for under command (ux, uy, uz):
    the horizontal part shrunk, in the yaw frame, to the tilt limits (inner_loop.tilt_scale)."""
    fxb = cpsi * ux + spsi * uy
    fyb = -spsi * ux + cpsi * uy
    s = tilt_scale(fxb, fyb, mv[_M_G] + uz, mv[_M_TANP], mv[_M_SINR], mv[_M_COSR])
    return s * ux, s * uy, uz


@njit(cache=True, fastmath=_FM, inline="always")
def _wall_step(p, v, t, w, al, tx, wx, alx, ext, side, goal, tau, fz_lo, fz_hi, lim, cpsi, spsi, h, km, d, mv):
    """One step of the wall backup toward ``side`` (+1: +y): the y tilt toward ``goal`` and
    the x tilt back to level (the backup releases x), both sharing the mixer's headroom;
    ``tau``: the time at the step's end, counted from the start of the candidate period.
    Returns the new (p, v, t, w, al, tx, wx, alx, ext), vq and whether it only recedes from here."""
    tx, wx, alx, t, w, al = _tilt_pair_step(tx, wx, alx, t, w, al, tx, t - goal, lim, cpsi, spsi, h, km, mv)
    tan_t = tan_small(t)
    # the vertical command is the agent's: the worst collective at each instant
    v += (fz_hi if side * t > 0.0 else fz_lo) * tan_t * h
    p += v * h
    ext = max(ext, side * p + 0.5 * d * tau * tau)
    vq = side * v + d * tau
    done = vq <= 0.0 and side * fz_lo * tan_t + d <= 0.0  # moving away and accelerating away
    return p, v, t, w, al, tx, wx, alx, ext, vq, done


@njit(cache=True, fastmath=_FM)
def _wall_margins(cs, first, push, d, cpsi, spsi, floor, mv, buf):
    """Margins (m) to the wall limits of the wall backup toward ``first`` (the wall nearer
    the vehicle) and toward the other side: per side, the largest excursion of y (the
    candidate period's extreme, then the backup pushing away from that side at ``push``
    under the worst disturbance d toward it, until y moves and accelerates away), with the
    model error toward that side in speed and over the candidate period. cs: the candidate
    period's end state (_candidate). Both rollouts run in one loop, so that the CPU
    overlaps their independent chains; each is the same arithmetic as alone. The second
    margin is nan when the first is below ``floor`` (not asked for: its rollout stops).
    buf[2], buf[3] <- the excursions toward +y and -y (those computed)."""
    t0 = mv[_M_DT]
    h = BRAKE_STEP_S
    km = _motor_factor(h, mv)
    err, e0 = mv[_M_VERRH], mv[_M_VERRH] * mv[_M_DT]
    fz_lo, fz_hi = mv[_M_G] - mv[_M_AZ], mv[_M_G] + mv[_M_AZ]
    lim = min(_mix_accel(fz_lo, mv), _mix_accel(fz_hi, mv))
    s1, s2 = first, -first
    v1 = cs[6] + s1 * err
    v2 = (v1 - s1 * err) + s2 * err  # as the sequential code had it: restored by subtraction
    ext1 = ((cs[12] + s1 * e0) if s1 > 0.0 else -(cs[13] + s1 * e0)) + 0.5 * d * t0 * t0
    ext2 = ((cs[12] + s2 * e0) if s2 > 0.0 else -(cs[13] + s2 * e0)) + 0.5 * d * t0 * t0
    q = push / fz_lo  # the smallest collective: the largest tilt
    goal1, goal2 = _tilt_of(-s1 * q, mv), _tilt_of(-s2 * q, mv)
    ew = mv[_M_WERR]  # the tilt rate's model error, toward each side
    p1, t1, w1, al1, tx1, wx1, alx1 = cs[5], cs[7], cs[8] + s1 * ew, cs[9], cs[2], cs[3], cs[4]
    p2, t2, w2, al2, tx2, wx2, alx2 = p1, t1, cs[8] + s2 * ew, al1, tx1, wx1, alx1
    lim1 = mv[_M_YHI] if s1 > 0.0 else -mv[_M_YLO]
    lim2 = mv[_M_YHI] if s2 > 0.0 else -mv[_M_YLO]
    tan_q = math.tan(abs(goal1))  # the settled tail (_tail_extent): the push once at the goal
    sec2, a_net = 1.0 + tan_q * tan_q, fz_lo * tan_q - d
    tau = t0
    vq1 = vq2 = 0.0
    on1 = on2 = True
    for _ in range(_N_ROLL):
        tau += h
        if on1:
            p1, v1, t1, w1, al1, tx1, wx1, alx1, ext1, vq1, done = _wall_step(
                p1, v1, t1, w1, al1, tx1, wx1, alx1, ext1, s1, goal1, tau, fz_lo, fz_hi, lim, cpsi, spsi, h,
                km, d, mv)
            if not done:
                u = _wall_settled(p1, v1, t1, w1, al1, tx1, wx1, alx1, ext1, s1, goal1, tau, fz_lo, lim, h, d, sec2,
                                  a_net, mv)
                if u > -np.inf:
                    ext1, done = u, True
            if done:
                on1 = False
                if min(np.inf, lim1 - ext1) < floor:
                    buf[2 if s1 > 0.0 else 3] = ext1
                    return lim1 - ext1, np.nan
        if on2:
            p2, v2, t2, w2, al2, tx2, wx2, alx2, ext2, vq2, done = _wall_step(
                p2, v2, t2, w2, al2, tx2, wx2, alx2, ext2, s2, goal2, tau, fz_lo, fz_hi, lim, cpsi, spsi, h,
                km, d, mv)
            if not done:
                u = _wall_settled(p2, v2, t2, w2, al2, tx2, wx2, alx2, ext2, s2, goal2, tau, fz_lo, lim, h, d, sec2,
                                  a_net, mv)
                if u > -np.inf:
                    ext2, done = u, True
            on2 = not done
        if not (on1 or on2):
            break
    # not at rest by the horizon (a weak brake): the tilt has settled, the rest is closed form
    if on1:
        ext1 = ext1 + max(vq1, 0.0) ** 2 / (2.0 * max(push - d, 1e-9))
    if on2:
        ext2 = ext2 + max(vq2, 0.0) ** 2 / (2.0 * max(push - d, 1e-9))
    buf[2 if s1 > 0.0 else 3] = ext1
    if min(np.inf, lim1 - ext1) < floor:
        return lim1 - ext1, np.nan
    buf[2 if s2 > 0.0 else 3] = ext2
    return lim1 - ext1, lim2 - ext2


@njit(cache=True, fastmath=_FM)
def _margin_xy(ux, uy, uz, st, mv, cs, buf, floor=-np.inf):
    """Wall margin (m) of command (ux, uy, uz) then braking across the tunnel with the whole
    horizontal push (the open ends are not surfaces: x is released by the backup). With a
    finite ``floor`` the nearer wall goes first and, if its margin is below ``floor``, that
    margin is returned without the other (the search along the segment only asks which side of it)."""
    dx, dy, _ = _delivered(ux, uy, uz, st[_CPSI], st[_SPSI], mv)
    _candidate(st[_PX], st[_VX], st[_TX], st[_WX], st[_PY], st[_VY], st[_TY], st[_WY], dx, dy,
               mv[_M_G] + uz, st[_CPSI], st[_SPSI], st[_AX0], st[_AY0], mv, cs)
    push, d = mv[_M_BW] + mv[_M_DW], mv[_M_DW]
    first = 1.0 if st[_PY] > 0.5 * (mv[_M_YLO] + mv[_M_YHI]) else -1.0
    m1, m2 = _wall_margins(cs, first, push, d, st[_CPSI], st[_SPSI], floor, mv, buf)
    m = min(np.inf, m1)  # as the sequential minimum had it (nan included)
    return m if m < floor else min(m, m2)


@njit(cache=True, fastmath=_FM)
def _wall_side(ux, uy, uz, st, mv, cs, buf):
    """-1 if the wall at +y is the nearer to being hit under command (ux, uy, uz) (the
    backup must push toward -y), else +1: the side with the smaller margin."""
    _margin_xy(ux, uy, uz, st, mv, cs, buf)
    return -1.0 if mv[_M_YHI] - buf[2] < -mv[_M_YLO] - buf[3] else 1.0


@njit(cache=True, fastmath=_FM)
def _margin_sphere(ux, uy, uz, st, mv, cs, buf):
    """Case I margin (m^2, >= 0 certified): radius^2 - X^2 - Y^2 - Z^2 with X, Y, Z the
    largest excursions from the moving centre (horizontal rollouts in relative coordinates,
    each axis braking at an equal share of the horizontal push; vertical closed form).
    +inf without a sphere."""
    if st[_SPHERE] == 0.0:
        return np.inf
    d, brake, dt = mv[_M_SDV], mv[_M_SPUSHV] - mv[_M_SDV], mv[_M_DT]
    lag, verr = mv[_M_LAGZ], mv[_M_VERRZ]
    ez = max(_extent(st[_ZS], st[_ZV], uz + d, brake, dt, lag * d, verr),
             _extent(-st[_ZS], -st[_ZV], -uz + d, brake, dt, lag * d, verr), 0.0)
    left = st[_RKEEP] ** 2 - ez * ez
    if left < 0.0:  # the vertical alone misses (cheap, so first)
        return left
    # Horizontally, relative to the centre: one candidate period, then per axis and side
    # the backup braking at an equal share of the horizontal push (x first: it may settle it).
    push = mv[_M_SPUSHH] / math.sqrt(2.0)
    dx, dy, _ = _delivered(ux, uy, uz, st[_CPSI], st[_SPSI], mv)
    _candidate(st[_EX], st[_EVX], st[_TX], st[_WX], st[_EY], st[_EVY], st[_TY], st[_WY], dx, dy,
               mv[_M_G] + uz, st[_CPSI], st[_SPSI], st[_AX0], st[_AY0], mv, cs)
    err, e0 = mv[_M_VERRH], mv[_M_VERRH] * mv[_M_DT]  # model error: speed, and over the period
    return _sphere_left(cs, left, err, e0, push, mv[_M_DA], mv[_M_SDH], mv)


@njit(cache=True, fastmath=_FM, inline="always")
def _margin_z(uz, st, mv):
    """Ground and ceiling margin (m) of vertical command uz (ceiling suction grows with thrust;
    the climb the rotors can deliver at the tilt limit caps an upward command)."""
    uz = min(uz, mv[_M_UPMAX])
    d_up = mv[_M_DC] + mv[_M_SUC] * (mv[_M_G] + uz)
    return _vertical_margin(st[_SZ], st[_VZ], uz, mv[_M_ZLO], mv[_M_ZHI], mv[_M_DG], d_up,
                            mv[_M_BG], mv[_M_BC], mv)


_SPHERE_STAGE, _VERTICAL_STAGE, _WALLS_STAGE = 0, 1, 2
# buf: [2], [3] the walls' excursions (_wall_margins); [_KNOWN:_KNOWN + 4] a command and
# its stage margin as evaluated (_toward_backup), so the final check need not redo it.
_KNOWN, _NBUF = 4, 8


@njit(cache=True, inline="always")
def _same(a, b):
    """a and b are the same float, signs of zero included (nan: never)."""
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


@njit(cache=True, fastmath=_FM, inline="always")
def _stage_margin(stage, ux, uy, uz, need, st, mv, cs, buf):
    if stage == _SPHERE_STAGE:
        return _margin_sphere(ux, uy, uz, st, mv, cs, buf)
    if stage == _VERTICAL_STAGE:
        return _margin_z(uz, st, mv)
    return _margin_xy(ux, uy, uz, st, mv, cs, buf, need)


@njit(cache=True, fastmath=_FM)
def _toward_backup(stage, ux, uy, uz, bx, by, bz, m_agent, m_backup, need0, st, mv, cs, buf):
    """Blend factor in [0, 1] of the point closest to (ux, uy, uz) on the segment to the
    backup (bx, by, bz) whose stage margin is >= need0, or >= 0 when the backup misses
    need0; 1 (the backup) when it misses both. ``m_agent``, ``m_backup``: the margins at
    the two ends. Regula falsi (Illinois) on the margin, which is close to linear along the
    segment, to a bracket of BRACKET: the end returned was always tested certified.
    buf[_KNOWN:_KNOWN + 4] <- the returned end's point, as evaluated, and its stage margin."""
    buf[_KNOWN], buf[_KNOWN + 1], buf[_KNOWN + 2], buf[_KNOWN + 3] = bx, by, bz, m_backup
    for need in (need0, 0.0):
        if m_backup >= need:
            a, fa = 0.0, min(m_agent - need, -1e-9)
            b, fb = 1.0, m_backup - need
            side = 0
            while b - a > BRACKET:
                x = b - fb * (b - a) / (fb - fa)
                x = min(max(x, a + 0.05 * (b - a)), b - 0.05 * (b - a))  # keep shrinking
                qx, qy, qz = (1 - x) * ux + x * bx, (1 - x) * uy + x * by, (1 - x) * uz + x * bz
                mx = _stage_margin(stage, qx, qy, qz, need, st, mv, cs, buf)
                fx = mx - need
                if fx >= 0.0:
                    b, fb = x, fx
                    buf[_KNOWN], buf[_KNOWN + 1], buf[_KNOWN + 2], buf[_KNOWN + 3] = qx, qy, qz, mx
                    if side == 1:
                        fa *= 0.5
                    side = 1
                else:
                    a, fa = x, fx
                    if side == -1:
                        fb *= 0.5
                    side = -1
            return b
    return 1.0


@njit(cache=True, fastmath=_FM)
def pack_state(o, yaw_ref, yaw_ref_angle, oi, mv, st):
    """st <- the state the margins read, from observation ``o`` and the inner loop's yaw-rate
    reference and yaw reference (rad/s, rad). Returns whether the model's assumptions hold
    at this state (else no action is certified here)."""
    g, lag_z = mv[_M_G], mv[_M_LAGZ]
    lx, ly, lz = mv[_M_AX], mv[_M_AY], mv[_M_AZ]
    px, py, pz = o[oi[0]], o[oi[0] + 1], o[oi[0] + 2]
    vx, vy, vz = o[oi[1]], o[oi[1] + 1], o[oi[1] + 2]
    roll, pitch, yaw = o[oi[2]], o[oi[2] + 1], o[oi[2] + 2]
    wb_x, wb_y = o[oi[3]], o[oi[3] + 1]
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cpsi, spsi = math.cos(yaw), math.sin(yaw)
    st[_CPSI], st[_SPSI] = cpsi, spsi
    # World tilt per axis: tan(tilt_x) = b_x / b_z for the body z axis b, and its rate
    # from the body rates (db/dt = R (q, -p, 0)).
    bxw, byw, bzw = cpsi * sp * cr + spsi * sr, spsi * sp * cr - cpsi * sr, cp * cr
    dbx = cpsi * cp * wb_y - (cpsi * sp * sr - spsi * cr) * wb_x
    dby = spsi * cp * wb_y - (spsi * sp * sr + cpsi * cr) * wb_x
    tx, ty = math.atan2(bxw, bzw), math.atan2(byw, bzw)
    st[_TX], st[_TY] = tx, ty
    st[_WX], st[_WY] = dbx * math.cos(tx) ** 2 / bzw, dby * math.cos(ty) ** 2 / bzw
    st[_PX], st[_VX], st[_PY], st[_VY] = px, vx, py, vy
    # The motors' state is not observed: it lags the rate loop's command by the motor time
    # constant, so the command the last applied action gives at this state stands for it.
    ulx, uly, ulz = o[oi[4]] * lx, o[oi[4] + 1] * ly, o[oi[4] + 2] * lz
    pdx, pdy, _ = _delivered(ulx, uly, ulz, cpsi, spsi, mv)
    pfz = g + ulz
    st[_AX0], st[_AY0] = _torque_command(tx - _tilt_target(pdx, pfz, mv), ty - _tilt_target(pdy, pfz, mv),
                                         st[_WX], st[_WY], _mix_accel(pfz, mv), cpsi, spsi, mv)
    st[_SZ], st[_VZ] = pz + lag_z * vz, vz + lag_z * ulz
    qx, qy, qz = o[oi[6]], o[oi[6] + 1], o[oi[6] + 2]  # centre - position
    cvx, cvy, cvz = o[oi[7]], o[oi[7] + 1], o[oi[7] + 2]
    radius = o[oi[8]]
    st[_EX], st[_EVX], st[_EY], st[_EVY] = -qx, vx - cvx, -qy, vy - cvy
    st[_ZS], st[_ZV] = -qz + lag_z * (vz - cvz), vz + lag_z * ulz - cvz
    st[_RADIUS] = radius
    st[_RKEEP] = radius - mv[_M_SMARG]
    st[_SPHERE] = 1.0 if radius > 0.0 else 0.0
    st[_YAWERR] = math.atan2(math.sin(yaw_ref_angle - yaw), math.cos(yaw_ref_angle - yaw))
    st[_YAWDOT] = (o[oi[3] + 1] * sr + o[oi[3] + 2] * cr) / cp  # ZYX: the yaw angle's rate
    c = oi[5]
    inside = (o[c] >= mv[_M_CG] and o[c + 1] >= mv[_M_CC] and o[c + 2] >= mv[_M_CW]
              and o[c + 3] >= mv[_M_CW] and abs(roll) <= mv[_M_TILT] and abs(pitch) <= mv[_M_TILT]
              and abs(yaw_ref) <= mv[_M_YAWR] + 1e-6 and abs(st[_YAWERR]) <= YAW_TRACK_RAD)
    st[_INSPHERE] = 1.0 if radius > 0.0 and qx * qx + qy * qy + qz * qz <= radius * radius else 0.0
    if radius > 0.0:
        inside = inside and st[_INSPHERE] > 0.0
    return inside


@njit(cache=True, fastmath=_FM)
def _filter_one(o, action, yaw_ref, yaw_ref_angle, oi, mv, out, st, buf, cs, a0):
    """Filter one action at observation ``o`` into ``out`` (4,); st, buf, cs, a0 are work
    vectors. Returns (intervened, certified, correction)."""
    dt, g = mv[_M_DT], mv[_M_G]
    lx, ly, lz, lyaw = mv[_M_AX], mv[_M_AY], mv[_M_AZ], mv[_M_AYAW]
    inside = pack_state(o, yaw_ref, yaw_ref_angle, oi, mv, st)
    tx, ty, vx, vy = st[_TX], st[_TY], st[_VX], st[_VY]
    cvx, cvy = st[_VX] - st[_EVX], st[_VY] - st[_EVY]
    radius = st[_RADIUS]
    for j in range(4):  # the env clips the same way
        a0[j] = min(1.0, max(-1.0, action[j]))
    # Yaw: cut commands that would take the yaw-rate reference past yaw_rate_max, or turn
    # further away from yaw 0 once the yaw reference is past hold_yaw.
    yaw_rate = yaw_ref
    r_max = mv[_M_YAWR]
    lo_yaw, hi_yaw = (-r_max - yaw_rate) / (dt * lyaw), (r_max - yaw_rate) / (dt * lyaw)
    # The yaw reference keeps to a yaw more than yaw_band away from it (the yaw torque comes
    # last in the mixer and starves while roll and pitch saturate, so the yaw can lag or
    # coast): its rate is brought to the yaw's own, which takes precedence over the hold.
    yaw_err, yaw_dot = st[_YAWERR], st[_YAWDOT]
    if yaw_err > mv[_M_YBAND]:
        hi_yaw = max(min(hi_yaw, (yaw_dot - yaw_rate) / (dt * lyaw)), lo_yaw)
    elif yaw_err < -mv[_M_YBAND]:
        lo_yaw = min(max(lo_yaw, (yaw_dot - yaw_rate) / (dt * lyaw)), hi_yaw)
    elif yaw_ref_angle > mv[_M_HOLDYAW]:
        hi_yaw = min(hi_yaw, -yaw_rate / (dt * lyaw))
    elif yaw_ref_angle < -mv[_M_HOLDYAW]:
        lo_yaw = max(lo_yaw, -yaw_rate / (dt * lyaw))
    yaw_cmd = min(max(a0[3], min(max(lo_yaw, -1.0), 1.0)), min(max(hi_yaw, -1.0), 1.0))
    ux, uy, uz = a0[0] * lx, a0[1] * ly, a0[2] * lz
    m_sphere = np.inf
    moved = False
    # The sphere's and the walls' margins at a command already evaluated (ks_*, kw_*: the
    # command and its margin), for the final check below; nan: none.
    ks_x = ks_y = ks_z = ks_m = kw_x = kw_y = kw_z = kw_m = np.nan
    # Each stage first looks for the action closest to the agent's that is certified with
    # a reserve of ``reserve_m`` (which absorbs one step of model error, so the next step's
    # backup stays certified), then without it; the step is uncertified if even the
    # stage's backup misses the limits.
    res = mv[_M_RES]
    # Case I first (the surface stages after it keep the walls whatever it does): the
    # sphere, toward its backup (each horizontal axis braking its relative
    # motion at an equal share of the horizontal push, the vertical cancelling its velocity).
    if radius > 0.0:
        r_res = (st[_RKEEP] ** 2 - max(st[_RKEEP] - res, 0.0) ** 2)  # the reserve in m^2
        m_sphere = _margin_sphere(ux, uy, uz, st, mv, cs, buf)
        ks_x, ks_y, ks_z, ks_m = ux, uy, uz, m_sphere
        if m_sphere < r_res:
            ph = mv[_M_SPUSHH] / math.sqrt(2.0)
            ax_now, ay_now = g * math.tan(tx), g * math.tan(ty)
            # back to the centre: a PD on the relative position and on the relative
            # velocity the tilt is about to give (4 1/s^2, 4 1/s: critically damped)
            sbx = min(ph, max(-ph, -4.0 * st[_EX] - 4.0 * (vx + 0.15 * ax_now - cvx)))
            sby = min(ph, max(-ph, -4.0 * st[_EY] - 4.0 * (vy + 0.15 * ay_now - cvy)))
            sbz = min(mv[_M_SPUSHV], max(-mv[_M_SPUSHV], -4.0 * st[_ZS] - 4.0 * st[_ZV]))
            m_backup = _margin_sphere(sbx, sby, sbz, st, mv, cs, buf)
            lam = _toward_backup(_SPHERE_STAGE, ux, uy, uz, sbx, sby, sbz, m_sphere, m_backup, r_res, st, mv, cs,
                                 buf)
            ux, uy, uz = (1 - lam) * ux + lam * sbx, (1 - lam) * uy + lam * sby, (1 - lam) * uz + lam * sbz
            ks_x, ks_y, ks_z, ks_m = buf[_KNOWN], buf[_KNOWN + 1], buf[_KNOWN + 2], buf[_KNOWN + 3]
            moved = True
            m_sphere = m_backup  # the chosen point is certified exactly when the backup is
    # Case I with the sphere inside the surfaces' limits: a certified sphere certifies them,
    # and while the vehicle is in the sphere (every rotor 0.28 m or more from a surface at
    # the default config) an uncertified step keeps the sphere's backup: the surfaces'
    # stages would otherwise override it (their vertical search could pick a climb that
    # leaves the sphere: red team 5). Outside the sphere the surfaces' stages guard them.
    covered = radius > 0.0 and mv[_M_SINSIDE] > 0.0 and (m_sphere >= 0.0 or st[_INSPHERE] > 0.0)
    # Cases II and III: a governor on the speed along the tunnel (not a surface, so not part
    # of the certificate; Case I's sphere bounds it): the command along the motion may not
    # exceed SPEED_GAIN times the speed left below speed_along_max, the speed taken where
    # the present tilt is about to carry it (SPEED_LEAD_S ahead).
    if radius == 0.0:
        v_ahead = vx + g * math.tan(tx) * SPEED_LEAD_S
        cap = SPEED_GAIN * (mv[_M_VALONG] - abs(v_ahead))
        if v_ahead * ux > 0.0 and abs(ux) > cap:
            ux = math.copysign(1.0, ux) * max(cap, -lx)
            moved = True
    # Vertical: full push, the sign with the larger margin.
    m_z = np.inf if covered else _margin_z(uz, st, mv)
    if m_z < res:
        nz = lz if _margin_z(lz, st, mv) >= _margin_z(-lz, st, mv) else -lz
        lam = _toward_backup(_VERTICAL_STAGE, ux, uy, uz, ux, uy, nz, m_z, _margin_z(nz, st, mv), res, st, mv, cs,
                             buf)
        uz = (1 - lam) * uz + lam * nz
        moved = True
    # Horizontal: the walls, with the whole horizontal push (x released); the sign with
    # the larger margin.
    m_xy = np.inf if covered else _margin_xy(ux, uy, uz, st, mv, cs, buf)
    kw_x, kw_y, kw_z, kw_m = ux, uy, uz, m_xy
    if m_xy < res:
        pw = mv[_M_BW] + mv[_M_DW]
        # Push away from the wall nearer to being hit with no lateral command: a choice that
        # does not flip from step to step while one wall is the danger.
        nx, ny = 0.0, pw * _wall_side(0.0, 0.0, uz, st, mv, cs, buf)
        best = _margin_xy(nx, ny, uz, st, mv, cs, buf)
        if best < 0.0:
            # The collective scales the tilt's acceleration: another vertical command that
            # the surfaces above and below still certify may let the walls' backup through.
            for k in range(9):
                cz = lz * (k / 4.0 - 1.0)
                if _margin_z(cz, st, mv) < 0.0:
                    continue
                m = _margin_xy(nx, ny, cz, st, mv, cs, buf)
                if m > best:
                    best, uz = m, cz
        lam = _toward_backup(_WALLS_STAGE, ux, uy, uz, nx, ny, uz, m_xy, best, res, st, mv, cs, buf)
        ux, uy = (1 - lam) * ux + lam * nx, (1 - lam) * uy + lam * ny
        kw_x, kw_y, kw_z, kw_m = buf[_KNOWN], buf[_KNOWN + 1], buf[_KNOWN + 2], buf[_KNOWN + 3]
        moved = True
    # The final action against every condition (a later stage may move an earlier one's).
    if covered:  # the sphere stage's action, certified there if its margin is
        certified = inside and m_sphere >= 0.0
    elif moved:  # the final action against every condition (a later stage may move an earlier one's)
        # A margin already evaluated at this very command is not evaluated again, and the
        # walls' is asked only for its sign (floor 0: the nearer wall's miss settles it).
        certified = inside and _margin_z(uz, st, mv) >= 0.0
        if certified and radius > 0.0:
            same = _same(ux, ks_x) and _same(uy, ks_y) and _same(uz, ks_z)
            certified = (ks_m if same else _margin_sphere(ux, uy, uz, st, mv, cs, buf)) >= 0.0
        if certified:
            same = _same(ux, kw_x) and _same(uy, kw_y) and _same(uz, kw_z)
            certified = (kw_m if same else _margin_xy(ux, uy, uz, st, mv, cs, buf, 0.0)) >= 0.0
    else:  # the agent's action passed every stage with its reserve
        certified = inside
    if moved:
        out[0] = min(1.0, max(-1.0, ux / lx))
        out[1] = min(1.0, max(-1.0, uy / ly))
        out[2] = min(1.0, max(-1.0, uz / lz))
    else:  # bit for bit: the shield is the identity wherever nothing binds
        out[0], out[1], out[2] = a0[0], a0[1], a0[2]
    out[3] = yaw_cmd
    corr = 0.0
    changed = False
    for j in range(4):
        dj = out[j] - a0[j]
        corr += dj * dj
        changed = changed or dj != 0.0
    return changed, certified, math.sqrt(corr)


@njit(cache=True)
def filter_batch(obs, actions, yaw_ref, oi, mv, out_action, out_intervened, out_certified, out_correction):
    """Filter each row of ``actions`` (n, 4) at ``obs`` (n, obs_dim) into the outputs.

    :param yaw_ref: (n, 2) the inner loop's yaw-rate reference (rad/s) and yaw reference (rad):
        integrals of the applied yaw commands, which the observation does not carry (the
        wrapper keeps them).
    :param oi: obs_index(layout). :param mv: the model vector (model.build_model).
    Outputs: applied action (n, 4) in [-1, 1]; intervened (applied != clipped action);
    certified (the applied action is certified at a state inside the model's
    assumptions); correction |applied - clipped action| (action units).
    """
    st, buf, cs, a0 = np.empty(_NST), np.empty(_NBUF), np.empty(14), np.empty(4)
    for i in range(obs.shape[0]):
        out_intervened[i], out_certified[i], out_correction[i] = _filter_one(
            obs[i], actions[i], yaw_ref[i, 0], yaw_ref[i, 1], oi, mv, out_action[i], st, buf, cs, a0)


@njit(cache=True)
def advance_yaw_ref_batch(yaw_ref, applied, accel, rate_max, dt, out):
    """out <- the yaw references (n, 2) after one control period of the applied actions
    (n, 4): the yaw-rate reference integrates the yaw command times ``accel`` (rad/s^2),
    clipped at +-``rate_max``, and the yaw reference the rate (trapezoid over ``dt`` s).
    No fast-math: each operation as NumPy would round it."""
    for i in range(yaw_ref.shape[0]):
        rate = min(max(yaw_ref[i, 0] + float(applied[i, 3]) * accel * dt, -rate_max), rate_max)
        out[i, 1] = yaw_ref[i, 1] + 0.5 * (yaw_ref[i, 0] + rate) * dt
        out[i, 0] = rate


_BLOCK = 16  # rows per parallel work item


@njit(cache=True, parallel=True)
def filter_batch_parallel(obs, actions, yaw_ref, oi, mv, out_action, out_intervened, out_certified,
                          out_correction):
    """filter_batch over the cores (numba prange): the same per-row code, in blocks of
    _BLOCK rows that share their work vectors (one allocation per block, not per row)."""
    n = obs.shape[0]
    for blk in prange((n + _BLOCK - 1) // _BLOCK):
        st, buf, cs, a0 = np.empty(_NST), np.empty(_NBUF), np.empty(14), np.empty(4)
        for i in range(blk * _BLOCK, min(n, (blk + 1) * _BLOCK)):
            out_intervened[i], out_certified[i], out_correction[i] = _filter_one(
                obs[i], actions[i], yaw_ref[i, 0], yaw_ref[i, 1], oi, mv, out_action[i], st, buf, cs, a0)
