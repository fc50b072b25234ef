"""What the backups' settled tail buys and costs: the filter kernel with the tail and with
it off (``settle_eps`` = 0: every backup rolled out step by step), on the same states.

    PYTHONPATH=. python bench/shield_settle.py [--tasks bounding proximity] [--rounds 5] [--eps 0.1 0.005]

Per task, wind at its bound: states from 30 steps of 1024 shielded envs under random
actions (and the zero command), then (1) the single-core kernel (``filter_batch``) per
row, tail on (at each ``--eps``) and off alternately, median over rounds, and the
speed-up; the intervention and certified shares under each; (2) the sphere's (Case I) or the walls' (else) margin
of random commands at those states, with and without the tail, where the tail's is >= 0:
the largest increase (must be 0: the tail never certifies what the full rollout does
not), and the median and 1st percentile of the change.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
from numba import njit

import tunnel_env  # noqa: F401
from tunnel_env.safety import certificate as C
from tunnel_env.safety.model import M
from tunnel_env.shield import CBFShieldVector


@njit(cache=True)
def _margins(obs, cmds, yaw_ref, oi, mv, col, out):
    st, buf, cs = np.empty(C._NST), np.empty(C._NBUF), np.empty(14)
    for i in range(obs.shape[0]):
        C.pack_state(obs[i], yaw_ref[i, 0], yaw_ref[i, 1], oi, mv, st)
        for j in range(cmds.shape[1]):
            ux, uy, uz = cmds[i, j, 0], cmds[i, j, 1], cmds[i, j, 2]
            out[i, j] = (C._margin_sphere(ux, uy, uz, st, mv, cs, buf) if col == 0
                         else C._margin_xy(ux, uy, uz, st, mv, cs, buf))


def recorded_states(task: str, kind: str, n: int = 1024, steps: int = 30, tracked_yaw: bool = False):
    """(the shield's filter, observations, actions, yaw references) of steps 10..steps-1 of
    n shielded envs, wind at its bound, under uniform random actions or the zero command
    (``kind``). The yaw references: at rest at the present yaw, or (``tracked_yaw``) the
    ones the wrapper tracked and passed to the kernel at that step."""
    env = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n, vectorization_mode="vector_entry_point",
                                       task=task, wind_std_mps2=50.0))
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    rows = []
    for s in range(steps):
        a = (rng.uniform(-1, 1, (n, 4)) if kind == "uniform" else np.zeros((n, 4))).astype(np.float32)
        if s >= 10:
            yaw = env._yaw_ref.copy() if tracked_yaw else env.core.reset_yaw_ref(obs)
            rows.append((np.array(obs, dtype=np.float64), a.astype(np.float64), yaw))
        obs, *_ = env.step(a)
    o, a, y = (np.concatenate(x) for x in zip(*rows, strict=True))
    return env.core, o, a, y


def kernel_cost(task: str, kind: str, rounds: int, eps_values) -> list[str]:
    core, o, a, y = recorded_states(task, kind)
    variants = {}
    for eps in list(eps_values) + [0.0]:
        mv = core.model.copy()
        mv[M["settle_eps"]] = core.model[M["settle_eps"]] if eps is None else eps
        variants["off" if eps == 0.0 else f"{mv[M['settle_eps']]:g}"] = mv
    n = len(o)
    out, hit, cert, corr = np.empty((n, 4)), np.empty(n, bool), np.empty(n, bool), np.empty(n)
    times, shares = {k: [] for k in variants}, {}
    for mv in variants.values():
        C.filter_batch(o[:8], a[:8], y[:8], core.obs_index, mv, out[:8], hit[:8], cert[:8], corr[:8])
    for _ in range(rounds):
        for name, mv in variants.items():
            t = time.perf_counter()
            C.filter_batch(o, a, y, core.obs_index, mv, out, hit, cert, corr)
            times[name].append((time.perf_counter() - t) / n * 1e6)
            shares[name] = (hit.mean(), cert.mean())
    t_off = statistics.median(times["off"])
    rows = []
    for name in variants:
        t = statistics.median(times[name])
        rows.append(f"| {task} | {kind} | {name} | {t:.1f} | {t_off / t:.2f}x | {shares[name][0]:.3f} | "
                    f"{shares[name][1]:.3f} |")
    return rows


def margin_change(task: str, k: int = 8) -> str:
    core, o, _, y = recorded_states(task, "uniform")
    on = core.model
    off = on.copy()
    off[M["settle_eps"]] = 0.0
    rng = np.random.default_rng(1)
    cmds = rng.uniform(-3, 3, (len(o), k, 3)) * rng.choice([0.2, 1.0], (len(o), k, 1))
    col = 0 if task == "bounding" else 1
    new, old = np.empty((len(o), k)), np.empty((len(o), k))
    _margins(o, cmds, y, core.obs_index, on, col, new)
    _margins(o, cmds, y, core.obs_index, off, col, old)
    ok = np.isfinite(new) & np.isfinite(old) & (new >= 0.0)
    d = new[ok] - old[ok]
    unit = "m^2" if col == 0 else "m"
    return (f"| {task} | {'sphere' if col == 0 else 'walls'} ({unit}) | {ok.sum()} | {d.max():.3g} | "
            f"{np.median(d):.4f} | {np.percentile(d, 1):.4f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["bounding", "proximity"])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--eps", type=float, nargs="+", default=None,
                    help="settle_eps values (rad) to compare with the tail off (default: the model's)")
    args = ap.parse_args()
    print("| task | actions | settle_eps (rad) | kernel us/row | speed-up over off | intervened | certified |")
    print("|---|---|---|---|---|---|---|")
    for task in args.tasks:
        for kind in ("uniform", "zero"):
            print("\n".join(kernel_cost(task, kind, args.rounds, args.eps or [None])), flush=True)
    print("\n| task | margin | pairs with tail >= 0 | largest increase | median change | 1st percentile |")
    print("|---|---|---|---|---|---|")
    for task in args.tasks:
        print(margin_change(task), flush=True)


if __name__ == "__main__":
    main()
