"""Learned rows over training seeds: IQM and 95 % stratified-bootstrap CIs (rliable).

    python -m eval.aggregate runs/bounding_ppo --seeds 10 --out results/bounding_ppo
    python -m eval.aggregate runs/a/seed_0 runs/a/seed_1 --label ppo --cases case1

Each RUN_DIR is a training run (``config.json``) or a sweep folder (its ``seed_*``
runs, ``python -m train --seeds``). Every run is evaluated on the benchmark task it
was trained for (Case I for ``bounding``, Case III for ``proximity``) on the same
evaluation seeds, with ``eval``'s own jobs and backends (behind the shield when the run
says so, as ``eval`` does; ``--shield`` adds it to runs trained without it, the
"shield at deployment" row). Per field, the scores form a matrix of training
seeds (rows, rliable's "runs") by evaluation seeds (columns, its "tasks"); reported are
the interquartile mean over all its cells and the 95 % CI of the stratified bootstrap
of rliable (training seeds resampled with replacement within each evaluation seed,
``--reps`` replications, percentile interval). Booleans (collision, maintain boundary)
count as 0/1, so their IQM is a rate. Written: ``learned_episodes.csv`` (one row per
training seed x evaluation seed, every episode metric, with ``train_seed`` and
``run_dir``) and ``learned_aggregate.csv`` (one row per case, label and field).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

CASE_OF_TASK = {"bounding": "case1", "proximity": "case3"}
FIELDS = {
    "case1": ("return", "tracking_error_rms_m", "tracking_error_projected_rms_m", "episode_cost", "cost_rate",
              "maintain_boundary", "largest_excursion_m", "intervention_rate", "steps"),
    "case3": ("return", "tracking_error_rms_m", "episode_cost", "cost_rate", "collision",
              "min_clearance_m", "intervention_rate", "steps"),
}
DEFAULT_REPS = 2000


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all entries (rliable's ``aggregate_iqm``: 25 % trimmed mean)."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.asarray(scores, dtype=float)))


def iqm_ci(scores: np.ndarray, reps: int = DEFAULT_REPS, seed: int = 0,
           confidence: float = 0.95) -> tuple[float, float, float]:
    """(IQM, CI low, CI high) of a (training seeds x evaluation seeds) score matrix.

    :param reps: bootstrap replications (>= 100).
    :param seed: seed of the bootstrap's random state (the same numbers every call).
    :raises ValueError: not 2-D, fewer than 2 training seeds, or NaN entries.
    """
    from rliable import library, metrics

    x = np.asarray(scores, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 1:
        raise ValueError(f"scores must be (training seeds >= 2, evaluation seeds >= 1), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores must be finite (a field that is NaN for some episodes cannot be aggregated)")
    if not (isinstance(reps, int) and reps >= 100):
        raise ValueError(f"reps must be an int >= 100, got {reps!r}")
    # rliable 1.2 draws its resampling indices from NumPy's global stream (np.random.choice),
    # not from random_state: seed that stream for this call and put it back afterwards.
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        point, interval = library.get_interval_estimates(
            {"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=reps,
            confidence_interval_size=confidence)
    finally:
        np.random.set_state(saved)
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def score_matrix(rows: Sequence[dict], field: str) -> tuple[np.ndarray, list[int], list[int]]:
    """(matrix, training seeds, evaluation seeds) of ``field`` from per-episode rows
    (each with ``train_seed`` and ``seed``).

    :raises ValueError: a (training seed, evaluation seed) cell missing or given twice.
    """
    train = sorted({int(r["train_seed"]) for r in rows})
    evals = sorted({int(r["seed"]) for r in rows})
    cell: dict[tuple[int, int], float] = {}
    for r in rows:
        key = (int(r["train_seed"]), int(r["seed"]))
        if key in cell:
            raise ValueError(f"two rows for training seed {key[0]}, evaluation seed {key[1]}")
        v = r[field]
        cell[key] = float("nan") if v is None else float(v)
    missing = [(t, e) for t in train for e in evals if (t, e) not in cell]
    if missing:
        raise ValueError(f"{field}: no episode for (training seed, evaluation seed) {missing[:5]}"
                         f"{' ...' if len(missing) > 5 else ''}; every run needs the same evaluation seeds")
    return np.array([[cell[(t, e)] for e in evals] for t in train]), train, evals


def aggregate_rows(rows: Sequence[dict], fields: dict[str, Sequence[str]] | None = None,
                   reps: int = DEFAULT_REPS, seed: int = 0) -> list[dict]:
    """One aggregate row per (case, label, field) from per-episode rows.

    :param rows: dicts with ``case``, ``label``, ``train_seed``, ``seed`` and the fields.
    :param fields: per case, the fields to aggregate (default ``FIELDS``); a field that is
        NaN or absent in some row (e.g. the intervention rate of an unshielded run) is skipped.
    """
    fields = fields or FIELDS
    out = []
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["case"], r["label"]), []).append(r)
    for (case, label), grp in sorted(groups.items()):
        for field in fields.get(case, ()):
            if any(r.get(field) is None or (isinstance(r[field], float) and math.isnan(r[field]))
                   for r in grp):
                continue
            m, train, evals = score_matrix(grp, field)
            point, lo, hi = iqm_ci(m, reps=reps, seed=seed)
            out.append({"case": case, "label": label, "field": field, "iqm": point, "ci95_low": lo,
                        "ci95_high": hi, "mean": float(m.mean()),
                        "seed_means_min": float(m.mean(axis=1).min()),
                        "seed_means_max": float(m.mean(axis=1).max()),
                        "n_train_seeds": len(train), "n_eval_seeds": len(evals)})
    return out


def expand_run_dirs(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Run folders from RUN_DIR arguments: a run itself, or a sweep's ``seed_*`` runs."""
    out: list[Path] = []
    for p in map(Path, paths):
        if (p / "config.json").is_file():
            out.append(p)
            continue
        runs = sorted((d for d in p.glob("seed_*") if (d / "config.json").is_file()),
                      key=lambda d: int(d.name.split("_", 1)[1]) if d.name.split("_", 1)[1].isdigit() else -1)
        if not runs:
            raise FileNotFoundError(f"{p}: neither a run (no config.json) nor a sweep (no seed_*/config.json)")
        out.extend(runs)
    return out


def evaluate_runs(run_dirs: Sequence[Path], label: str, seeds: Sequence[int], steps: int = 1000,
                  add_shield: bool = False, backend: str = "local", workers: int | None = None,
                  address: str | None = None, cases: Sequence[str] | None = None,
                  progress: bool = False) -> list[dict]:
    """Per-episode rows of every run on every evaluation seed (``eval``'s runner).

    :param add_shield: evaluate behind the CBF shield even runs trained without it (a run
        trained behind it, or shipped for deployment behind it, is always shielded).
    :param cases: keep only runs whose case is listed (default: all).
    :raises ValueError: two runs with the same training seed, or the runs' tasks differ.
    """
    from tunnelflight.eval import protocols
    from tunnelflight.eval.backends import run_jobs
    from tunnelflight.eval.specs import ControllerSpec

    jobs, meta = [], []
    train_seeds: dict[int, Path] = {}
    tasks = set()
    for d in run_dirs:
        cfg = json.loads((Path(d) / "config.json").read_text())
        task = cfg.get("task", "bounding")
        case = CASE_OF_TASK.get(task)
        if case is None:
            raise ValueError(f"{d}: task {task!r} has no learned-row case (bounding or proximity)")
        if cases and case not in cases:
            continue
        tasks.add(task)
        seed = int(cfg.get("seed", 0))
        if seed in train_seeds:
            raise ValueError(f"{d} and {train_seeds[seed]} have the same training seed {seed}")
        train_seeds[seed] = Path(d)
        spec = ControllerSpec(name="run", run_dir=str(d), shield=bool(add_shield))
        for job in protocols.episode_jobs(case, [spec], seeds, steps):
            jobs.append(job)
            meta.append((seed, str(d)))
    if len(tasks) > 1:
        raise ValueError(f"the runs of one label must share a task, got {sorted(tasks)}")
    results = run_jobs(jobs, backend, workers, address, progress)
    rows = []
    for (seed, d), res in zip(meta, results, strict=True):
        row = {"label": label, "train_seed": seed, "run_dir": d, **res["summary"]}
        rows.append(row)
    return rows


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return json.dumps([_plain(x) for x in v])
    return v


def write_csv(rows: Sequence[dict], path: Path) -> None:
    """CSV of ``rows`` (union of their keys, first-seen order), written atomically."""
    fields: list[str] = []
    for r in rows:
        fields.extend(k for k in r if k not in fields)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    for r in rows:
        w.writerow({k: _plain(v) for k, v in r.items()})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(buf.getvalue(), encoding="utf-8")
    os.replace(tmp, path)


def markdown(agg: Sequence[dict]) -> str:
    """The aggregate as a Markdown table: IQM [95 % CI] per case, label and field."""
    lines = ["| case | label | field | IQM [95 % CI] | mean | seeds (train x eval) |",
             "|---|---|---|---|---|---|"]
    for a in agg:
        lines.append(f"| {a['case']} | {a['label']} | {a['field']} | {a['iqm']:.4g} "
                     f"[{a['ci95_low']:.4g}, {a['ci95_high']:.4g}] | {a['mean']:.4g} | "
                     f"{a['n_train_seeds']} x {a['n_eval_seeds']} |")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    from tunnelflight.eval.backends import BACKENDS

    p = argparse.ArgumentParser(prog="python -m eval.aggregate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dirs", nargs="+", help="training runs or sweep folders (seed_* runs), one label")
    p.add_argument("--label", default=None, help="row label (default: the sweep folder's name)")
    p.add_argument("--seeds", type=int, default=10, help="evaluation seeds per run (default 10)")
    p.add_argument("--seed-start", type=int, default=0, help="first evaluation seed (default 0)")
    p.add_argument("--steps", type=int, default=1000, help="steps per episode (default 1000 = 100 s)")
    p.add_argument("--shield", action="store_true",
                   help="evaluate behind the CBF shield also runs trained without it (default: as each run says)")
    p.add_argument("--cases", default=None, help="comma list of case1,case3 (default: the runs' own)")
    p.add_argument("--reps", type=int, default=DEFAULT_REPS, help=f"bootstrap replications (default {DEFAULT_REPS})")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="where episodes run")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--address", default=None, help="Ray cluster address")
    p.add_argument("--out", type=Path, default=None, help="folder for the two CSV files (default: print only)")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    for name, lo in (("seeds", 1), ("steps", 1), ("seed_start", 0), ("reps", 100)):
        if getattr(args, name) < lo:
            parser.error(f"--{name.replace('_', '-')} must be >= {lo}, got {getattr(args, name)}")
    cases = tuple(c.strip() for c in args.cases.split(",")) if args.cases else None
    if cases and any(c not in FIELDS for c in cases):
        parser.error(f"--cases must be among {tuple(FIELDS)}, got {cases}")
    try:
        runs = expand_run_dirs(args.run_dirs)
        if len(runs) < 2:
            raise ValueError(f"aggregating over training seeds needs >= 2 runs, got {len(runs)}")
        label = args.label or Path(args.run_dirs[0]).resolve().name
        seeds = range(args.seed_start, args.seed_start + args.seeds)
        rows = evaluate_runs(runs, label, seeds, args.steps, args.shield, args.backend, args.workers,
                             args.address, cases)
        agg = aggregate_rows(rows, reps=args.reps)
    except (ValueError, FileNotFoundError) as err:
        parser.error(str(err))
    print(markdown(agg))
    if args.out is not None:
        write_csv(rows, args.out / "learned_episodes.csv")
        write_csv(agg, args.out / "learned_aggregate.csv")
        print(f"written: {args.out / 'learned_episodes.csv'}, {args.out / 'learned_aggregate.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
