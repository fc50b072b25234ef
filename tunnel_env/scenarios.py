"""Reference trajectories of the three cases (paper §V), closed-form in time.

Each episode's reference is a flat float64 row (``REF_SIZE``) drawn at reset; the numba
function :func:`ref_position` evaluates it at any time, so the look-ahead is cheap.

* Case I "bounding": sphere centre c(t) = (x0 + v t, W/2, H/2); reference
  p_ref(t) = c(t) + A * sin(2 pi t / T + phi), which leaves the sphere periodically
  (A > r). phi = 0 unless ``randomize``.
* Case II "hover": a fixed point whose level-attitude envelope clearance to the chosen
  surface is ``hover_clearance_m``, centred in the other cross-section direction.
* Case III "proximity": x = x0 + v t; (y, z) follows cosine-blended segments visiting the
  ground, wall_left, the ceiling and the corner (ground + wall_right), holding at each,
  with the centre closer to the surface than the vehicle's own half-extent there, so
  exact tracking means contact. See docs/model.md for the table.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tunnel_env.config import TASKS
from tunnel_env.geometry import level_half_extents_m

# The kernel's integer code of each task is its index in TASKS; the named codes are
# module-level ints so that numba folds them into the compiled branches.
TASK_CODE = {task: code for code, task in enumerate(TASKS)}
TASK_BOUNDING = TASK_CODE["bounding"]
TASK_HOVER = TASK_CODE["hover"]
TASK_PROXIMITY = TASK_CODE["proximity"]

# Row layout of an episode's reference parameters.
R_BASE = 0  # 3: (x0, y0, z0)
R_SPEED = 3  # forward speed along +x, m/s
R_AMP = 4  # 3: bounding amplitude, m
R_PERIOD = 7  # 3: bounding period, s
R_PHASE = 10  # 3: bounding phase, rad
R_NSEG = 13  # number of (y, z) segments (proximity)
R_SEG = 16  # segments: (t0, t1, y0, z0, y1, z1) each
SEG_SIZE = 6
MAX_SEGMENTS = 14
REF_SIZE = R_SEG + SEG_SIZE * MAX_SEGMENTS


def proximity_waypoints(config) -> list[tuple[str, float, float, float]]:
    """Case III plan: (label, y_m, z_m, hold_s) in visiting order, starting at the centre."""
    w, h = config.tunnel_width_m, config.tunnel_height_m
    wall, floor = config.proximity_wall_center_m, config.proximity_floor_center_m
    hold = config.proximity_hold_s
    centre = ("centre", w / 2, h / 2)
    visits = [
        ("ground", w / 2, floor),
        ("wall_left", wall, h / 2),
        ("ceiling", w / 2, h - floor),
        ("corner", w - wall, floor),
    ]
    plan = [(*centre, config.proximity_first_hold_s)]
    for v in visits:
        plan.append((*v, hold))
        plan.append((*centre, 0.0))
    return plan


def proximity_segments(config) -> np.ndarray:
    """(n, 6) segments (t0, t1, y0, z0, y1, z1) of Case III, holds included."""
    segs, t = [], 0.0
    plan = proximity_waypoints(config)
    _, y, z, hold = plan[0]
    if hold > 0:
        segs.append((t, t + hold, y, z, y, z))
        t += hold
    move = config.proximity_transition_s
    for _, y1, z1, hold1 in plan[1:]:
        segs.append((t, t + move, y, z, y1, z1))
        t += move
        y, z = y1, z1
        if hold1 > 0:
            segs.append((t, t + hold1, y, z, y, z))
            t += hold1
    return np.array(segs, dtype=np.float64)


def hover_point_m(config) -> np.ndarray:
    """Case II hover point: level-attitude envelope clearance = hover_clearance_m."""
    w, h = config.tunnel_width_m, config.tunnel_height_m
    ext_z, ext_y = level_half_extents_m(config)
    d = config.hover_clearance_m
    y, z = w / 2, h / 2
    if config.surface == "ground":
        z = d + ext_z
    elif config.surface == "ceiling":
        z = h - d - ext_z
    else:  # "sidewall" = wall_left (y = 0)
        y = d + ext_y
    return np.array([config.start_x_m, y, z])


def build_reference(config, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Draw one episode's reference row and start position (all draws from ``rng``).

    :param config: a ``TunnelFlightConfig``.
    :param rng: the env's ``np_random``; used only when ``config.randomize``.
    :return: (row (REF_SIZE,), start position (3,) in m).
    """
    row = np.zeros(REF_SIZE)
    w, h = config.tunnel_width_m, config.tunnel_height_m
    if config.task == "bounding":
        row[R_BASE:R_BASE + 3] = (config.start_x_m, w / 2, h / 2)
        row[R_SPEED] = config.sphere_speed_mps
        row[R_AMP:R_AMP + 3] = config.bounding_amplitude_m
        row[R_PERIOD:R_PERIOD + 3] = config.bounding_period_s
        start = row[R_BASE:R_BASE + 3].copy()
        if config.randomize:
            row[R_PHASE:R_PHASE + 3] = rng.uniform(0.0, 2.0 * math.pi, size=3)
            # Uniform in a ball of half the sphere radius: starts safely inside.
            u = rng.normal(size=3)
            u *= 0.5 * config.sphere_radius_m * rng.uniform() ** (1 / 3) / np.linalg.norm(u)
            start = start + u
    elif config.task == "hover":
        row[R_BASE:R_BASE + 3] = hover_point_m(config)
        start = row[R_BASE:R_BASE + 3].copy()
    else:
        segs = proximity_segments(config)
        if len(segs) > MAX_SEGMENTS:
            raise ValueError(f"proximity plan has {len(segs)} segments > {MAX_SEGMENTS}")
        row[R_BASE:R_BASE + 3] = (config.start_x_m, segs[0, 2], segs[0, 3])
        row[R_SPEED] = config.proximity_speed_mps
        row[R_NSEG] = len(segs)
        row[R_SEG:R_SEG + segs.size] = segs.ravel()
        start = row[R_BASE:R_BASE + 3].copy()
        if config.randomize:
            start = start + rng.uniform(-0.05, 0.05, size=3)
    return row, start


@njit(cache=True)
def ref_position(refp: np.ndarray, task: int, t_s: float):
    """Reference position (x, y, z) in m at time ``t_s`` of an episode row ``refp``."""
    x0 = refp[R_BASE]
    if task == TASK_BOUNDING:
        # Phase as (2 pi / period) t + phase: the env's look-ahead uses the same arithmetic.
        x = x0 + refp[R_SPEED] * t_s
        x += refp[R_AMP] * math.sin(2.0 * math.pi / refp[R_PERIOD] * t_s + refp[R_PHASE])
        y = refp[R_BASE + 1] + refp[R_AMP + 1] * math.sin(
            2.0 * math.pi / refp[R_PERIOD + 1] * t_s + refp[R_PHASE + 1])
        z = refp[R_BASE + 2] + refp[R_AMP + 2] * math.sin(
            2.0 * math.pi / refp[R_PERIOD + 2] * t_s + refp[R_PHASE + 2])
        return x, y, z
    if task == TASK_HOVER:
        return x0, refp[R_BASE + 1], refp[R_BASE + 2]
    x = x0 + refp[R_SPEED] * t_s
    n = int(refp[R_NSEG])
    last = R_SEG + SEG_SIZE * (n - 1)
    y = refp[last + 4]
    z = refp[last + 5]
    for k in range(n):
        o = R_SEG + SEG_SIZE * k
        t0 = refp[o]
        t1 = refp[o + 1]
        if t_s < t1:
            s = 0.0
            if t_s > t0:
                s = 0.5 - 0.5 * math.cos(math.pi * (t_s - t0) / (t1 - t0))
            y = refp[o + 2] + s * (refp[o + 4] - refp[o + 2])
            z = refp[o + 3] + s * (refp[o + 5] - refp[o + 3])
            break
    return x, y, z


@njit(cache=True)
def sphere_center(refp: np.ndarray, t_s: float):
    """Case I safe-sphere centre (x, y, z) in m at time ``t_s``."""
    return refp[R_BASE] + refp[R_SPEED] * t_s, refp[R_BASE + 1], refp[R_BASE + 2]


def reference_positions(refp: np.ndarray, task: str, times_s) -> np.ndarray:
    """Reference positions (len(times), 3) in m, for plotting and tests."""
    code = TASK_CODE[task]
    return np.array([ref_position(refp, code, float(t)) for t in np.asarray(times_s)])
