"""Seed sweeps: one training run per seed, each in its own folder, resumable.

    python -m train --seeds 0-4 --workers 2 --task bounding --run-dir runs/bounding_ppo
    python -m train --seeds 0-4 --backend ray --address auto --task bounding --run-dir runs/bounding_ppo

Seed s trains ``cfg.replace(seed=s)`` in ``<run-dir>/seed_<s>``. Running the same
command again continues the sweep: a seed whose ``summary.json`` reports at least
``total_timesteps`` steps is skipped, one with a complete checkpoint resumes from it
(``--resume``; a larger ``--total-timesteps`` extends finished seeds the same way), one
without any checkpoint starts over. A seed folder holding another configuration is an
error, never overwritten. Seeds run in local processes (``local``, up to ``workers`` at
once, spawn start method) or as Ray tasks (``ray``; on a cluster the run directory must
be on a filesystem every node sees). One seed's failure does not stop the others; it is
reported and the sweep exits with status 1.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import re
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tunnelflight.train import run_dir as rd
from tunnelflight.train.config import TrainConfig

BACKENDS = ("local", "ray")
SEED_DIR = "seed_{}"
_RANGE = re.compile(r"^(\d+)(?:-(\d+))?$")


def parse_seeds(text: str) -> list[int]:
    """``"0-4"``, ``"1,3,5"`` or ``"0-2,7"`` -> sorted distinct seeds.

    :raises ValueError: naming the bad part and the accepted forms.
    """
    seeds: set[int] = set()
    for part in (p.strip() for p in str(text).split(",")):
        m = _RANGE.match(part)
        if not m:
            raise ValueError(f"--seeds: {part!r} is not a seed or range; use e.g. 0-4, 1,3,5 or 0-2,7")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise ValueError(f"--seeds: range {part!r} runs backwards (write {hi}-{lo})")
        seeds.update(range(lo, hi + 1))
    if not seeds:
        raise ValueError("--seeds is empty")
    return sorted(seeds)


def seed_run_dir(root: str | os.PathLike, seed: int) -> Path:
    return Path(root) / SEED_DIR.format(seed)


@dataclasses.dataclass(frozen=True)
class SeedJob:
    """One seed of a sweep, picklable (config as JSON text)."""

    config_json: str
    run_dir: str

    @property
    def config(self) -> TrainConfig:
        return TrainConfig.from_dict(json.loads(self.config_json))


def seed_state(cfg: TrainConfig, run_dir: Path) -> str:
    """``new``, ``finished``, ``resume`` or ``restart`` (module docstring).

    :raises ValueError: the folder holds a run of another configuration.
    """
    if not (run_dir / rd.CONFIG).is_file():
        return "new"
    stored = TrainConfig.from_dict(rd.read_json(run_dir / rd.CONFIG, "run config"))
    from tunnelflight.train.trainer import RESUMABLE_OVERRIDES

    differ = sorted(f.name for f in dataclasses.fields(TrainConfig)
                    if f.name not in RESUMABLE_OVERRIDES and getattr(stored, f.name) != getattr(cfg, f.name))
    if differ:
        raise ValueError(f"{run_dir} holds a run with other settings ({differ} differ); "
                         "choose another --run-dir for a different sweep")
    summary = run_dir / rd.SUMMARY
    if summary.is_file() and (run_dir / rd.META).is_file():
        if int(rd.read_json(summary, "run summary")["num_timesteps"]) >= cfg.total_timesteps:
            return "finished"
    return "resume" if rd.list_checkpoints(run_dir) else "restart"


def train_seed(job: SeedJob) -> dict:
    """Run (or skip, or resume) one seed; the function every backend calls.

    :return: ``{"seed", "run_dir", "action", "summary"}``, or ``{"seed", "run_dir",
        "error"}`` when training failed (the traceback's last lines).
    """
    from tunnelflight.train.trainer import RESUMABLE_OVERRIDES, start_or_resume, train

    cfg = job.config
    run_dir = Path(job.run_dir)
    out: dict = {"seed": cfg.seed, "run_dir": str(run_dir)}
    try:
        action = seed_state(cfg, run_dir)
        out["action"] = action
        if action == "finished":
            out["summary"] = rd.read_json(run_dir / rd.SUMMARY, "run summary")
        elif action == "resume":
            overrides = {k: getattr(cfg, k) for k in RESUMABLE_OVERRIDES}
            out["summary"] = start_or_resume(None, run_dir, resume=True, overrides=overrides)
        elif action == "restart":  # started but no checkpoint to resume from
            out["summary"] = train(cfg, run_dir, checkpoint=None)
        else:
            out["summary"] = start_or_resume(cfg, run_dir, resume=False)
    except Exception as err:  # one seed's failure must not end the sweep
        out["error"] = f"{type(err).__name__}: {err}\n" + "".join(traceback.format_exc(limit=-3))
    return out


def sweep_jobs(cfg: TrainConfig, seeds: Sequence[int], root: str | os.PathLike) -> list[SeedJob]:
    """One job per seed; the sweep's runs never show a progress bar (parallel output)."""
    base = cfg.replace(progress_bar=False)
    return [SeedJob(base.replace(seed=int(s)).to_json(), str(seed_run_dir(root, s))) for s in seeds]


def _worker_init() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def run_local(jobs: Sequence[SeedJob], workers: int, fn: Callable = train_seed,
              report: Callable[[dict], None] = lambda r: None) -> list[dict]:
    """Jobs in up to ``workers`` spawned processes (1: in this process); results in job order."""
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if workers == 1 or len(jobs) == 1:
        results = []
        for job in jobs:
            results.append(fn(job))
            report(results[-1])
        return results
    out: list = [None] * len(jobs)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                             initializer=_worker_init) as pool:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                out[i] = fut.result()
            except Exception as err:  # the worker process itself died
                out[i] = {"seed": jobs[i].config.seed, "run_dir": jobs[i].run_dir,
                          "error": f"{type(err).__name__}: {err}"}
            report(out[i])
    return out


def run_ray(jobs: Sequence[SeedJob], address: str | None, workers: int | None,
            fn: Callable = train_seed, report: Callable[[dict], None] = lambda r: None) -> list[dict]:
    """Jobs as Ray tasks (one CPU each); ``address`` joins a cluster, None starts Ray here."""
    try:
        import ray
    except ImportError as err:
        raise RuntimeError(f'--backend ray needs Ray: pip install -e ".[ray]" ({err})') from None
    started = False
    if not ray.is_initialized():
        kwargs: dict = {"address": address, "include_dashboard": False, "log_to_driver": False}
        if address is None and workers is not None:
            kwargs["num_cpus"] = int(workers)
        if address is not None:  # remote nodes import this repository: ship it, not the runs
            from tunnelflight import ray_runtime_env

            kwargs["runtime_env"] = ray_runtime_env(["runs", "results", ".git", "**/tb", "**/checkpoints"])
        ray.init(**kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(fn)
        refs = [remote.remote(job) for job in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        out: list = [None] * len(jobs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                i = index[ref]
                try:
                    out[i] = ray.get(ref)
                except Exception as err:  # the task's worker died
                    out[i] = {"seed": jobs[i].config.seed, "run_dir": jobs[i].run_dir,
                              "error": f"{type(err).__name__}: {err}"}
                report(out[i])
        return out
    finally:
        if started:
            ray.shutdown()


def run_sweep(cfg: TrainConfig, seeds: Sequence[int], root: str | os.PathLike, backend: str = "local",
              workers: int | None = None, address: str | None = None,
              report: Callable[[dict], None] = lambda r: None) -> list[dict]:
    """Train every seed of ``seeds`` under ``root`` (module docstring); results in seed order.

    :param workers: local: processes at once (default: the cores this process may use,
        at most one per seed); ray without ``address``: CPUs of the local Ray instance.
    :raises ValueError: bad backend or workers, or a seed folder of another configuration
        (checked for every seed before any training starts).
    """
    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {BACKENDS}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ValueError("--address applies to --backend ray only")
    jobs = sweep_jobs(cfg, seeds, root)
    for job in jobs:  # fail fast on a mixed-up folder, before hours of training
        seed_state(job.config, Path(job.run_dir))
    Path(root).mkdir(parents=True, exist_ok=True)
    if backend == "ray":
        return run_ray(jobs, address, workers, report=report)
    n = workers if workers is not None else min(len(jobs), _cores())
    return run_local(jobs, n, report=report)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def add_sweep_arguments(parser) -> None:
    """``--seeds``, ``--workers``, ``--backend``, ``--address`` (used by ``python -m train``)."""
    g = parser.add_argument_group("seed sweep (runs <run-dir>/seed_<s>, resumable: rerun the same command)")
    g.add_argument("--seeds", default=None, metavar="SEEDS",
                   help="train one run per seed, e.g. 0-4, 1,3,5 or 0-2,7 (instead of --seed)")
    g.add_argument("--workers", type=int, default=None,
                   help="seeds trained at once (local: processes, default: the cores, at most one per seed; "
                        "ray without --address: CPUs of the local Ray instance)")
    g.add_argument("--backend", choices=BACKENDS, default=None,
                   help="local: processes on this machine; ray: Ray tasks (default: local)")
    g.add_argument("--address", default=None,
                   help="Ray cluster address (e.g. auto, ray://host:10001); default: start Ray here")


def sweep_main(args, cfg: TrainConfig) -> int:
    """Run the sweep of parsed ``args``; print one JSON line per finished seed and a summary.

    :return: 0 when every seed trained (or was already done), 1 when one failed.
    """
    import sys

    if args.seeds is None:
        raise ValueError("--workers, --backend and --address apply to a seed sweep: give --seeds")
    if args.resume or args.seed is not None:
        raise ValueError("--seeds runs a resumable sweep (rerun the same command to continue it): "
                         "drop --resume and --seed")
    seeds = parse_seeds(args.seeds)
    backend = args.backend or "local"

    def report(r: dict) -> None:
        line = {k: r.get(k) for k in ("seed", "run_dir", "action")}
        if "error" in r:
            line["error"] = r["error"].splitlines()[0]
        else:
            line["num_timesteps"] = r["summary"]["num_timesteps"]
            line["final_eval_return"] = r["summary"]["final_eval"]["mean_return"]
        print(json.dumps(line), flush=True)

    results = run_sweep(cfg, seeds, args.run_dir, backend, args.workers, args.address, report)
    failed = [r for r in results if "error" in r]
    for r in failed:
        print(f"error: seed {r['seed']} ({r['run_dir']}): {r['error']}", file=sys.stderr)
    print(json.dumps({"run_dirs": [r["run_dir"] for r in results], "seeds": seeds,
                      "failed": [r["seed"] for r in failed]}, indent=2))
    return 1 if failed else 0
