"""What one margin of the shield's certificate costs, per kind, on states from shielded episodes.

    PYTHONPATH=. python bench/shield_margin_cost.py [TASK]      # TASK: proximity (default) or bounding

64 shielded envs, wind at its bound, uniform random actions; steps 10-39 recorded (1920
rows: observation, action, yaw references). Timed with the compiled kernel's own
functions, best of 7 passes over the rows: packing the state, one wall margin
(``_margin_xy``: candidate period and both walls' backups), the vertical closed form, one
sphere margin, the candidate period alone, and the whole filter (``filter_batch``,
serial) with its intervention share. With ``bench/shield_work.py``'s counts (margins and
backup steps per row) it says where a row's time goes.
"""

import argparse
import time

import numpy as np
from numba import njit

import tunnel_env.safety.certificate as C
from bench.shield_settle import recorded_states

KINDS = ("pack", "wall margin", "vertical margin", "sphere margin", "candidate period")


@njit
def run_kind(obs, act, yaw, oi, mv, kind):
    """Pack every row's state and, for kind > 0, evaluate that margin at its action."""
    st, buf, cs = np.empty(C._NST), np.empty(C._NBUF), np.empty(14)
    acc = 0.0
    for i in range(obs.shape[0]):
        C.pack_state(obs[i], yaw[i, 0], yaw[i, 1], oi, mv, st)
        ux, uy, uz = act[i, 0] * mv[C._M_AX], act[i, 1] * mv[C._M_AY], act[i, 2] * mv[C._M_AZ]
        if kind == 1:
            acc += C._margin_xy(ux, uy, uz, st, mv, cs, buf)
        elif kind == 2:
            acc += C._margin_z(uz, st, mv)
        elif kind == 3:
            acc += C._margin_sphere(ux, uy, uz, st, mv, cs, buf)
        elif kind == 4:
            dx, dy, _ = C._delivered(ux, uy, uz, st[C._CPSI], st[C._SPSI], mv)
            C._candidate(st[C._PX], st[C._VX], st[C._TX], st[C._WX], st[C._PY], st[C._VY], st[C._TY], st[C._WY],
                         dx, dy, mv[C._M_G] + uz, st[C._CPSI], st[C._SPSI], st[C._AX0], st[C._AY0], mv, cs)
            acc += cs[0]
    return acc


def best_us_per_row(f, rows: int, reps: int = 7) -> float:
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best / rows * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task", nargs="?", default="proximity", choices=("proximity", "bounding"))
    args = ap.parse_args()
    core, obs, act, yaw = recorded_states(args.task, "uniform", n=64, steps=40, tracked_yaw=True)
    n, oi, mv = obs.shape[0], core.obs_index, core.model
    out, hit, cert, corr = np.empty((n, 4)), np.empty(n, np.bool_), np.empty(n, np.bool_), np.empty(n)
    for kind in range(len(KINDS)):
        run_kind(obs, act, yaw, oi, mv, kind)  # compile
    C.filter_batch(obs, act, yaw, oi, mv, out, hit, cert, corr)
    pack = best_us_per_row(lambda: run_kind(obs, act, yaw, oi, mv, 0), n)
    print(f"{args.task}: {n} rows; pack {pack:.2f} us")
    for kind in range(1, len(KINDS)):
        t = best_us_per_row(lambda k=kind: run_kind(obs, act, yaw, oi, mv, k), n) - pack
        print(f"  {KINDS[kind]}: {t:.2f} us per call")
    t = best_us_per_row(lambda: C.filter_batch(obs, act, yaw, oi, mv, out, hit, cert, corr), n)
    print(f"  filter_batch (serial): {t:.2f} us per row, intervened on {hit.mean():.3f} of rows")


if __name__ == "__main__":
    main()
