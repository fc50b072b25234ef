"""The shield's filter kernel of this tree against another tree's, on the same rows: cost
per row and whether the answers are the same.

    PYTHONPATH=. python bench/shield_kernel_ab.py --against DIR [--tasks bounding proximity] [--rounds 3]

Per task, wind at its bound: rows (observation, uniform random action, the yaw references
the wrapper tracked) from steps 10-29 of 1024 shielded envs of this tree
(bench/shield_settle.recorded_states), then each tree's serial kernel (``filter_batch``)
on those rows, in a fresh interpreter per tree and round, the trees alternating. Reported:
the median over rounds of each tree's best-of-7 microseconds per row, their ratio, and
against this tree's answers the rows whose applied action differs by more than 1e-9, the
largest difference and the rows whose certified or intervened flag differs. DIR: a tree
with ``tunnel_env/`` (e.g. ``git archive REV | tar -x -C DIR``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _filter(rows: str, out: str) -> None:
    """Child: this interpreter's tunnel_env kernel on the saved rows, timed."""
    from tunnel_env.safety.certificate import filter_batch

    d = np.load(rows)
    n = len(d["o"])
    res = np.empty((n, 4)), np.empty(n, bool), np.empty(n, bool), np.empty(n)
    filter_batch(d["o"][:8], d["a"][:8], d["y"][:8], d["oi"], d["mv"], *(r[:8] for r in res))  # compile
    best = np.inf
    for _ in range(7):
        t0 = time.perf_counter()
        filter_batch(d["o"], d["a"], d["y"], d["oi"], d["mv"], *res)
        best = min(best, time.perf_counter() - t0)
    np.savez(out, action=res[0], hit=res[1], cert=res[2], us=best / n * 1e6)


def _run_tree(tree: Path, rows: str, out: str) -> dict:
    # tunnel_env from the tree (PYTHONPATH comes before the installed package), this file
    # from this tree's bench/ (appended last), run outside both trees
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run([sys.executable, "-c", f"import sys; sys.path.append({str(ROOT)!r}); "
                    f"from bench.shield_kernel_ab import _filter; _filter({rows!r}, {out!r})"],
                   env=env, check=True, cwd=Path(rows).parent)
    return dict(np.load(out))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--against", required=True, type=Path, help="the other tree")
    p.add_argument("--tasks", nargs="+", default=["bounding", "proximity"])
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    if not (a.against / "tunnel_env").is_dir():
        raise SystemExit(f"--against {a.against}: no tunnel_env/ there")
    from bench.shield_settle import recorded_states

    print("| task | this tree (us per row) | other tree (us per row) | speed-up | rows differing | "
          "largest difference | certified / intervened flags differing |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for task in a.tasks:
            core, o, act, y = recorded_states(task, "uniform", steps=30, tracked_yaw=True)
            rows = str(Path(tmp) / f"rows_{task}.npz")
            np.savez(rows, o=o, a=act, y=y, oi=core.obs_index, mv=core.model)
            us = {"this": [], "other": []}
            for _ in range(a.rounds):
                mine = _run_tree(ROOT, rows, str(Path(tmp) / "this.npz"))
                theirs = _run_tree(a.against.resolve(), rows, str(Path(tmp) / "other.npz"))
                us["this"].append(float(mine["us"]))
                us["other"].append(float(theirs["us"]))
            diff = np.abs(mine["action"] - theirs["action"]).max(axis=1)
            mt, ot = statistics.median(us["this"]), statistics.median(us["other"])
            print(f"| {task} | {mt:.2f} | {ot:.2f} | {ot / mt:.2f}x | {int((diff > 1e-9).sum())}/{len(diff)} | "
                  f"{diff.max():.1e} | {int((mine['cert'] != theirs['cert']).sum())} / "
                  f"{int((mine['hit'] != theirs['hit']).sum())} |", flush=True)


if __name__ == "__main__":
    main()
