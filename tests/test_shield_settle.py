"""The backups' settled tail (certificate._tail_extent): once a tilt axis has settled, its
rollout stops and the rest is a closed-form bound. These tests state what that bound
promises: the linear bounds hold on the rollout itself (its clips and sin included), and
the tail never makes a margin larger than the full rollout's."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from numba import njit

import tunnel_env  # noqa: F401
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.safety import certificate as C
from tunnel_env.safety.model import BRAKE_STEP_S, M, ShieldParams, build_model, settle_terms
from tunnel_env.shield import CBFShieldVector


@njit(cache=True)
def _check_axis(starts, goal, lim, mv, steps):
    """Per start (e, w, al) that _settle_bounds calls settled under torque limit ``lim``:
    roll the sphere backup's tilt axis out (C._att_step, clips and sin included) and return
    (its bounds, the largest |e|, |torque command| and partial sum of e seen)."""
    h = BRAKE_STEP_S
    km = C._motor_factor(h, mv)
    out = np.full((starts.shape[0], 6), np.nan)
    for i in range(starts.shape[0]):
        e0, w0, a0 = starts[i, 0], starts[i, 1], starts[i, 2]
        eb, cb = C._settle_bounds(e0, w0, a0, mv)
        cb += mv[C._M_KRATE] * mv[C._M_KANG] * eb ** 3 / 6.0
        if not (eb <= mv[C._M_SEPS] and cb <= lim):
            continue
        s_bound = C._settle_sum(e0, w0, a0, mv)
        t, w, al = goal + e0, w0, a0
        emax, cmax, smax, total = abs(e0), 0.0, 0.0, 0.0
        for _ in range(steps):
            r = min(mv[C._M_RLIM], max(-mv[C._M_RLIM], C.sqrt_rate(np.sin(t - goal), mv[C._M_KANG],
                                                                     mv[C._M_AANG])))
            cmax = max(cmax, abs(mv[C._M_KRATE] * (r - w)))
            t, w, al = C._att_step(t, w, al, goal, lim, h, km, mv)
            emax = max(emax, abs(t - goal))
            total += t - goal
            smax = max(smax, total)
        out[i] = eb, cb, s_bound, emax, cmax, smax
    return out


def test_the_settled_bounds_hold_on_the_rollout_itself():
    mv = build_model(TunnelFlightConfig(task="bounding"), ShieldParams())
    rng = np.random.default_rng(0)
    lim = 0.5 * C._mix_accel(mv[M["gravity_mps2"]] - mv[M["sphere_push_v"]], mv)  # the sphere's per axis
    scale = np.array([3 * mv[M["settle_eps"]], 0.4, 8.0])
    starts = rng.uniform(-1, 1, (200000, 3)) * scale
    res = _check_axis(starts, -0.215, lim, mv, 400)
    res = res[~np.isnan(res[:, 0])]
    assert len(res) > 1000  # enough starts were settled to test
    eb, cb, sb, emax, cmax, smax = res.T
    assert np.all(emax <= eb + 1e-12) and np.all(cmax <= cb + 1e-9) and np.all(smax <= sb + 1e-12)
    assert np.all(cmax <= lim)  # no clip bound: the linear model was the rollout
    # From a tilt error alone the bounds are the rollout's own figures, inflated by 2 %.
    alone = _check_axis(np.array([[0.004, 0.0, 0.0], [0.002, 0.0, 0.0]]), -0.215, lim, mv, 400)
    assert np.all(alone[:, 5] >= 0.97 * alone[:, 2]) and np.all(alone[:, 3] >= 0.97 * alone[:, 0])


@njit(cache=True)
def _check_pair(starts, goal, lim, cpsi, spsi, mv, steps):
    """The walls' backup (C._tilt_pair_step: y toward ``goal``, x toward level, the geometric
    error and the body frame's torque limits): per start (ey, wy, ay, ex, wx, ax) that
    _wall_settled's test calls settled, (y's bounds, y's largest |e| and partial sum, x's
    bound and largest |e|, whether a torque limit clipped)."""
    h = BRAKE_STEP_S
    km = C._motor_factor(h, mv)
    out = np.full((starts.shape[0], 7), np.nan)
    for i in range(starts.shape[0]):
        ey, wy, ay, ex, wx, ax = starts[i]
        eb, cb = C._settle_bounds(ey, wy, ay, mv)
        ebx, cbx = C._settle_bounds(ex, wx, ax, mv)
        k = mv[C._M_KRATE] * mv[C._M_KANG] * (eb * eb + ebx * ebx) / 6.0
        c = np.sqrt((cb + k * eb) ** 2 + (cbx + k * ebx) ** 2)
        if not (eb <= mv[C._M_SEPS] and ebx <= mv[C._M_SEPS] and np.sqrt(2.0) * c <= lim and c <= mv[C._M_TACC]):
            continue
        s_bound = C._settle_sum(ey, wy, ay, mv)
        ty, tx = goal + ey, ex
        emax, exmax, smax, total, clipped = abs(ey), abs(ex), 0.0, 0.0, 0.0
        for _ in range(steps):
            ux, uy = C._torque_command(tx, ty - goal, wx, wy, np.inf, cpsi, spsi, mv)
            lx, ly = C._torque_command(tx, ty - goal, wx, wy, lim, cpsi, spsi, mv)
            if lx != ux or ly != uy or max(abs(cpsi * ux + spsi * uy), abs(cpsi * uy - spsi * ux)) >= mv[C._M_TACC]:
                clipped = 1.0
            tx, wx, ax, ty, wy, ay = C._tilt_pair_step(tx, wx, ax, ty, wy, ay, tx, ty - goal, lim, cpsi, spsi, h, km,
                                                       mv)
            emax, exmax = max(emax, abs(ty - goal)), max(exmax, abs(tx))
            total += ty - goal
            smax = max(smax, total)
        out[i] = eb, s_bound, emax, smax, ebx, exmax, clipped
    return out


def test_the_settled_bounds_hold_for_the_walls_pair_of_axes():
    mv = build_model(TunnelFlightConfig(task="proximity"), ShieldParams())
    g, az = mv[M["gravity_mps2"]], mv[M["act_z"]]
    lim = min(C._mix_accel(g - az, mv), C._mix_accel(g + az, mv))
    rng = np.random.default_rng(2)
    e = 2 * mv[M["settle_eps"]]
    starts = rng.uniform(-1, 1, (100000, 6)) * np.array([e, 0.3, 5.0, e, 0.3, 5.0])
    for yaw in (0.0, 0.3, -0.7):
        res = _check_pair(starts, -0.2997, lim, np.cos(yaw), np.sin(yaw), mv, 300)
        res = res[~np.isnan(res[:, 0])]
        assert len(res) > 1000
        eb, sb, emax, smax, ebx, exmax, clipped = res.T
        assert np.all(emax <= eb + 1e-12) and np.all(smax <= sb + 1e-12) and np.all(exmax <= ebx + 1e-12)
        assert not clipped.any()


def test_an_unstable_rollout_turns_the_tail_off():
    unstable = dataclasses.replace(TunnelFlightConfig(), att_rate_gain_1ps=400.0)
    assert settle_terms(unstable)["settle_eps"] == 0.0
    assert settle_terms(TunnelFlightConfig())["settle_eps"] > 0.0


@njit(cache=True)
def _margins(obs, cmds, yaw_ref, oi, mv, out):
    st, buf, cs = np.empty(C._NST), np.empty(C._NBUF), np.empty(14)
    for i in range(obs.shape[0]):
        C.pack_state(obs[i], yaw_ref[i, 0], yaw_ref[i, 1], oi, mv, st)
        for j in range(cmds.shape[1]):
            ux, uy, uz = cmds[i, j, 0], cmds[i, j, 1], cmds[i, j, 2]
            out[i, j, 0] = C._margin_sphere(ux, uy, uz, st, mv, cs, buf)
            out[i, j, 1] = C._margin_xy(ux, uy, uz, st, mv, cs, buf)


@pytest.mark.parametrize("task", ["bounding", "proximity"])
def test_the_tail_never_certifies_what_the_whole_rollout_does_not(task):
    """Wherever a margin with the tail is >= 0 it is at most the full rollout's (the
    rollouts without the tail stop only at rest or at the 2.5 s horizon)."""
    n, k = 64, 8
    env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                                       task=task, wind_std_mps2=50.0))
    mv = env.core.model
    off = mv.copy()
    off[M["settle_eps"]] = 0.0
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=3)
    col = 0 if task == "bounding" else 1
    new_all, old_all = [], []
    for _ in range(40):
        cmds = rng.uniform(-3, 3, (n, k, 3)) * rng.choice([0.2, 1.0], (n, k, 1))  # small and full commands
        o = np.ascontiguousarray(obs, dtype=np.float64)
        yr = env.core.reset_yaw_ref(o)
        new, old = np.empty((n, k, 2)), np.empty((n, k, 2))
        _margins(o, cmds, yr, env.core.obs_index, mv, new)
        _margins(o, cmds, yr, env.core.obs_index, off, old)
        new_all.append(new[..., col].ravel())
        old_all.append(old[..., col].ravel())
        obs, *_ = env.step(rng.uniform(-1, 1, (n, 4)).astype(np.float32))
    new, old = np.concatenate(new_all), np.concatenate(old_all)
    ok = np.isfinite(new) & (new >= 0.0)
    assert ok.sum() > 2000
    assert np.all(new[ok] <= old[ok])
    changed = new[ok] < old[ok]
    assert changed.mean() > 0.5  # the tail was used
    assert np.median(old[ok][changed] - new[ok][changed]) < 0.01  # and costs little margin (m or m^2)
