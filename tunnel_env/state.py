"""The simulator's state row: one flat float64 vector per env, named here once.

The compiled kernel keeps each env's whole state (rigid body, rotors, controller
memory, noise states, episode counters) in one row so that a batch is one 2-D array
and a step allocates nothing. The ``S_*`` offsets below are the only place the row's
layout is written; ``STATE_FIELDS`` lists it with units, and :func:`check_state` is
the validation behind the envs' public ``set_state``.
"""

from __future__ import annotations

import numpy as np

# (name, size, meaning) in row order.
STATE_FIELDS: tuple[tuple[str, int, str], ...] = (
    ("pos_m", 3, "vehicle centre position, world frame"),
    ("vel_mps", 3, "vehicle centre velocity, world frame"),
    ("quat_wxyz", 4, "attitude quaternion, body to world, unit norm"),
    ("omega_radps", 3, "body angular rates p, q, r"),
    ("rotor_thrust_n", 4, "delivered rotor thrusts before proximity effects (motor lag state)"),
    ("rate_integral_rad", 2, "rate-loop integrals, body x and y"),
    ("yaw_rate_ref_radps", 1, "yaw-rate reference (integral of the yaw-acceleration command)"),
    ("wind_ou_mps2", 3, "wind Ornstein-Uhlenbeck states"),
    ("sidewall_ou_n", 8, "sidewall OU states, rotor i: lateral 2i, vertical 2i + 1"),
    ("time_s", 1, "time since reset"),
    ("last_action", 4, "last clipped action"),
    ("episode_cost", 1, "running episode cost"),
    ("step", 1, "control steps since reset (a whole number; drives the noise counter)"),
    ("done", 1, "1 once terminated"),
    ("yaw_ref_rad", 1, "yaw-angle reference (integral of the yaw-rate reference)"),
)


def _offsets(fields) -> dict[str, slice]:
    out, start = {}, 0
    for name, size, _ in fields:
        out[name] = slice(start, start + size)
        start += size
    return out


STATE_SLICES = _offsets(STATE_FIELDS)
STATE_SIZE = sum(size for _, size, _ in STATE_FIELDS)

# Offsets the kernel indexes by (module-level ints: numba folds them as constants).
S_POS = STATE_SLICES["pos_m"].start
S_VEL = STATE_SLICES["vel_mps"].start
S_QUAT = STATE_SLICES["quat_wxyz"].start
S_OMEGA = STATE_SLICES["omega_radps"].start
S_ROTOR = STATE_SLICES["rotor_thrust_n"].start
S_INT = STATE_SLICES["rate_integral_rad"].start
S_YAWREF = STATE_SLICES["yaw_rate_ref_radps"].start
S_WIND = STATE_SLICES["wind_ou_mps2"].start
S_SIDE = STATE_SLICES["sidewall_ou_n"].start
S_TIME = STATE_SLICES["time_s"].start
S_LASTA = STATE_SLICES["last_action"].start
S_EPCOST = STATE_SLICES["episode_cost"].start
S_STEP = STATE_SLICES["step"].start
S_DONE = STATE_SLICES["done"].start
S_YAWANG = STATE_SLICES["yaw_ref_rad"].start

# |q| may differ from 1 by this much in a state given to set_state (the kernel
# renormalises after every substep, so any state it wrote is well within it).
QUAT_NORM_TOL = 1e-9


def initial_state(config, start_pos_m) -> np.ndarray:
    """State row at rest, level, yaw 0, rotors at hover thrust, calm wind."""
    s = np.zeros(STATE_SIZE)
    s[S_POS:S_POS + 3] = start_pos_m
    s[S_QUAT] = 1.0
    s[S_ROTOR:S_ROTOR + 4] = config.hover_thrust_n / 4.0
    return s


def check_state(state, shape: tuple[int, ...], name: str = "state") -> np.ndarray:
    """A validated float64 copy of state row(s) for ``set_state``.

    :param state: array-like of state rows (layout ``STATE_FIELDS``).
    :param shape: the required shape, e.g. ``(STATE_SIZE,)`` or ``(N, STATE_SIZE)``.
    :raises ValueError: wrong shape, a NaN/inf entry, a quaternion that is not unit
        norm, or a step counter that is not a whole number >= 0 (each named).
    """
    s = np.array(state, dtype=np.float64)  # a copy: the caller's array stays theirs
    if s.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (layout tunnel_env.state.STATE_FIELDS), "
                         f"got {s.shape}")
    rows = s.reshape(-1, STATE_SIZE)
    bad = np.argwhere(~np.isfinite(rows))
    if bad.size:
        r, j = bad[0]
        raise ValueError(f"{name} entries must be finite, got {rows[r, j]} at "
                         f"{_where(r, j, s.ndim)}")
    norm = np.linalg.norm(rows[:, S_QUAT:S_QUAT + 4], axis=1)
    off = np.flatnonzero(np.abs(norm - 1.0) > QUAT_NORM_TOL)
    if off.size:
        raise ValueError(f"{name} quaternion quat_wxyz (entries {S_QUAT}:{S_QUAT + 4}) must have "
                         f"unit norm (within {QUAT_NORM_TOL}), got norm {norm[off[0]]!r}"
                         + (f" in row {off[0]}" if s.ndim > 1 else ""))
    step = rows[:, S_STEP]
    off = np.flatnonzero((step < 0.0) | (step != np.floor(step)))
    if off.size:
        raise ValueError(f"{name} step (entry {S_STEP}) must be a whole number >= 0, got "
                         f"{step[off[0]]!r}" + (f" in row {off[0]}" if s.ndim > 1 else ""))
    return s


def _where(row: int, j: int, ndim: int) -> str:
    field = next(n for n, sl in STATE_SLICES.items() if sl.start <= j < sl.stop)
    at = f"entry {j} ({field})"
    return f"row {row}, {at}" if ndim > 1 else at
