"""What the shield's closest-point search costs: the batched ratio with the search coarsened,
down to none (the agent's action if certified with its reserve, else the backup).

    PYTHONPATH=. python bench/shield_search_cost.py [--brackets 64 16 4 1] [--rounds 5] [--tasks ...]

The filter moves an uncertified action along the segment to the backup and returns the
certified point closest to the agent's, found to 1/64 of the segment
(``certificate.BRACKET``). Here each resolution 1/N of ``--brackets`` runs in a copy of
this tree's ``tunnel_env/`` with only that constant changed (N = 1: no search, so every
intervened row costs two margins, the agent's and the backup's: the cheapest filter this
certificate allows). Per task and resolution, wind at its bound, uniform random actions:

- the 4096-env ratio, shielded over unshielded native vector env in the same process
  (``bench/shield_step.py``'s protocol; median over rounds, the trees alternating);
- on the same recorded rows (``bench/shield_kernel_ab.py``'s), the serial kernel's cost
  per row (median over rounds of each round's best of 7) and what the coarser search gives
  up: the mean correction |applied - agent's| (action units) and the share of rows
  certified.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from bench.shield_kernel_ab import _run_tree
from bench.shield_settle import recorded_states
from bench.shield_step import _in_tree

ROOT = Path(__file__).resolve().parents[1]
PRESENT = "BRACKET = 1.0 / 64.0"
N_ENVS = 4096


def _tree_with_bracket(n: int, where: Path) -> Path:
    """A copy of this tree's tunnel_env with BRACKET = 1 / n (this tree itself for n = 64)."""
    if n == 64:
        return ROOT
    tree = where / f"bracket_{n}"
    shutil.copytree(ROOT / "tunnel_env", tree / "tunnel_env", ignore=shutil.ignore_patterns("__pycache__"))
    path = tree / "tunnel_env" / "safety" / "certificate.py"
    src = path.read_text()
    if src.count(PRESENT) != 1:
        raise SystemExit(f"{path}: expected one line starting {PRESENT!r}; update this bench")
    path.write_text(src.replace(PRESENT, f"BRACKET = 1.0 / {float(n)!r}"))
    return tree


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--brackets", type=int, nargs="+", default=[64, 16, 4, 1],
                   help="search resolutions 1/N of the segment (64: as shipped; 1: no search)")
    p.add_argument("--tasks", nargs="+", default=["bounding", "proximity"])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=20, help="vector steps timed per rate")
    a = p.parse_args()
    if any(n < 1 for n in a.brackets):
        raise SystemExit(f"--brackets: each N must be >= 1, got {a.brackets}")
    worker = SimpleNamespace(steps=a.steps, actions="uniform", num_envs=[N_ENVS])
    with tempfile.TemporaryDirectory() as tmp:
        trees = {n: _tree_with_bracket(n, Path(tmp)) for n in a.brackets}
        rows = {}
        for task in a.tasks:
            core, o, act, y = recorded_states(task, "uniform", steps=30, tracked_yaw=True)
            rows[task] = str(Path(tmp) / f"rows_{task}.npz")
            np.savez(rows[task], o=o, a=act, y=y, oi=core.obs_index, mv=core.model)
        ratios = {(n, task): [] for n in a.brackets for task in a.tasks}
        us = {(n, task): [] for n in a.brackets for task in a.tasks}
        outs = {}
        for r in range(a.rounds):
            for n, tree in trees.items():
                res = _in_tree(tree, worker)
                for task in a.tasks:
                    plain, shielded = res[task][str(N_ENVS)]
                    ratios[n, task].append(shielded / plain)
                    outs[n, task] = _run_tree(tree, rows[task], str(Path(tmp) / f"out_{n}_{task}.npz"))
                    us[n, task].append(float(outs[n, task]["us"]))
            print(f"round {r + 1}/{a.rounds} done", flush=True)
        print(f"\n| task | search to | kernel (us per row) | mean correction | certified | {N_ENVS} envs: shielded / "
              "unshielded |")
        print("|---|---|---|---|---|---|")
        for task in a.tasks:
            agent = np.clip(np.load(rows[task])["a"], -1.0, 1.0)
            for n in a.brackets:
                out = outs[n, task]
                corr = float(np.linalg.norm(out["action"] - agent, axis=1).mean())
                label = "none (agent or backup)" if n == 1 else f"1/{n} of the segment"
                print(f"| {task} | {label} | {statistics.median(us[n, task]):.2f} | {corr:.3f} | "
                      f"{out['cert'].mean():.3f} | {statistics.median(ratios[n, task]):.3f} |", flush=True)


if __name__ == "__main__":
    main()
