"""The compiled step entry: N envs advanced by one control step, no Python per step.

One call of :func:`step_batch` advances N envs by one control step and writes
observation, reward, cost, clearances and info numbers into preallocated arrays: no
Python and no allocation per step. The single env calls it with N = 1; the vector env
calls :func:`step_batch_parallel` (numba ``prange``) or its serial twin
:func:`step_batch_masked`. All run the same :func:`_step_one`, so a sub-env equals a
single env bit for bit. The work is in the modules along the data flow:

    action -> inner_loop (commands to rotors) -> substeps (noise, aero, rigid_body RK4)
           -> outputs (observation, reward, cost, episode end) -> info (the info dict)

with the rows' layouts in state (``S_*``), params (``P_*``), info (``I_*``) and
layout (``ObsLayout``). The names imported below stay importable from here.
"""

from __future__ import annotations

import math

from numba import njit, prange

from tunnel_env.info import (  # noqa: F401 (re-exported)
    FORCE_NAMES,
    I_ACCEL,
    I_BADMASK,
    I_CLEAR,
    I_CLIPPED,
    I_COLLISION,
    I_COST,
    I_EPCOST,
    I_EXCURSION,
    I_FORCES,
    I_MINCLEAR,
    I_REFPOS,
    I_REWARD,
    I_SURFACE,
    I_TERM,
    I_TRACKERR,
    I_UNSAFE,
    INFO_SIZE,
    N_FORCE_ENTRIES,
    TERM_NONE,
    TERMINATIONS,
)
from tunnel_env.outputs import observe_one, termination
from tunnel_env.params import (  # noqa: F401 (re-exported)
    P_ACCEL_LIMIT_XY_MPS2,
    P_ACCEL_LIMIT_Z_MPS2,
    P_YAW_ACCEL_LIMIT_RADPS2,
    PARAM_SIZE,
    pack_params,
)
from tunnel_env.rigid_body import rk4_row as _rk4  # noqa: F401 (tests integrate a bare row)
from tunnel_env.state import (  # noqa: F401 (re-exported)
    S_DONE,
    S_EPCOST,
    S_INT,
    S_LASTA,
    S_OMEGA,
    S_POS,
    S_QUAT,
    S_ROTOR,
    S_SIDE,
    S_STEP,
    S_TIME,
    S_VEL,
    S_WIND,
    S_YAWANG,
    S_YAWREF,
    STATE_SIZE,
    initial_state,
)
from tunnel_env.substeps import integrate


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
        s[S_LASTA + j] = min(1.0, max(-1.0, a))
    info[I_CLIPPED] = clipped
    ax = s[S_LASTA] * P_[P_ACCEL_LIMIT_XY_MPS2]
    ay = s[S_LASTA + 1] * P_[P_ACCEL_LIMIT_XY_MPS2]
    az = s[S_LASTA + 2] * P_[P_ACCEL_LIMIT_Z_MPS2]
    yacc = s[S_LASTA + 3] * P_[P_YAW_ACCEL_LIMIT_RADPS2]
    info[I_ACCEL] = ax
    info[I_ACCEL + 1] = ay
    info[I_ACCEL + 2] = az
    info[I_ACCEL + 3] = yacc
    forces = info[I_FORCES:I_FORCES + N_FORCE_ENTRIES]
    forces[:] = 0.0
    done, collided, surf = integrate(s, P_, key, int(s[S_STEP]), ax, ay, az, yacc, forces)
    for j in range(N_FORCE_ENTRIES):
        forces[j] /= done  # sums over the substeps -> step means
    s[S_STEP] += 1.0
    cmin, sidx = observe_one(s, P_, refp, obs, info)
    if cmin <= 0.0 and not collided:
        collided = True
        surf = sidx
    term = termination(s, P_, collided)
    info[I_COLLISION] = 1.0 if collided else 0.0
    info[I_SURFACE] = surf
    info[I_TERM] = term
    if term != TERM_NONE:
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
