"""Where jobs run: in this process, in local worker processes, or on a Ray cluster.

Every backend calls ``tunnelflight.eval.runner.run_job`` on the same picklable jobs and returns the
results in job order, so the same seeds give the same numbers everywhere (wall-clock
timing fields aside, see ``tunnelflight.eval.runner.TIMING_FIELDS``).

- ``serial``: one process, no pickling (debugging, tests).
- ``local`` (default): ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn``
  start method (safe with numba, threads and macOS/Windows); each worker builds its
  own env and controllers.
- ``ray``: ``ray.init(address=...)`` to join a cluster, or a local Ray instance when no
  address is given. Ray is an optional extra (``pip install -e ".[ray]"``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

from tunnelflight.eval.runner import run_job

BACKENDS = ("serial", "local", "ray")


def _progress(total: int, enabled: bool, desc: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not enabled, desc=desc, unit="job", leave=False)


def _cores() -> int:
    """Cores this process may use (the affinity mask in a container, else cpu_count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _worker_init() -> None:
    # One BLAS thread per worker: the pool already uses every core we were given.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def run_serial(jobs: Sequence, progress: bool = False, fn: Callable = run_job) -> list:
    """Run the jobs one after another in this process."""
    out = []
    with _progress(len(jobs), progress, "episodes") as bar:
        for job in jobs:
            out.append(fn(job))
            bar.update()
    return out


def run_local(jobs: Sequence, workers: int | None = None, progress: bool = False,
              fn: Callable = run_job) -> list:
    """Run the jobs in local worker processes (spawn), results in job order.

    :param workers: processes, >= 1; None = the cores this process may use.
    """
    n = workers or _cores()
    if n < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if n == 1 or len(jobs) <= 1:
        return run_serial(jobs, progress, fn)
    results: list = [None] * len(jobs)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(n, len(jobs)), mp_context=ctx,
                             initializer=_worker_init) as pool:
        futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
        with _progress(len(jobs), progress, "episodes") as bar:
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                bar.update()
    return results


def _import_ray():
    try:
        import ray
    except ImportError as err:
        raise RuntimeError(
            "--backend ray needs Ray, an optional extra: pip install -e \".[ray]\" "
            f"(import failed: {err})"
        ) from None
    return ray


def run_ray(jobs: Sequence, address: str | None = None, workers: int | None = None,
            progress: bool = False, fn: Callable = run_job) -> list:
    """Run the jobs as Ray tasks, results in job order.

    :param address: a cluster address (``"auto"``, ``"ray://host:10001"``); None starts
        a local Ray instance with ``workers`` CPUs.
    :param workers: CPUs for a local instance (None = all); ignored with an address.
    """
    ray = _import_ray()
    started_here = False
    if not ray.is_initialized():
        kwargs = {"address": address, "include_dashboard": False, "log_to_driver": False}
        if address is None and workers is not None:
            kwargs["num_cpus"] = int(workers)
        # The workers import this repository: ship it when joining a remote cluster.
        if address is not None:
            from tunnelflight import ray_runtime_env

            kwargs["runtime_env"] = ray_runtime_env(["results", ".git"])
        ray.init(**kwargs)
        started_here = True
    try:
        remote = ray.remote(num_cpus=1)(fn)
        refs = [remote.remote(job) for job in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list = [None] * len(jobs)
        pending = list(refs)
        with _progress(len(jobs), progress, "episodes") as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    results[index[ref]] = ray.get(ref)
                    bar.update()
        return results
    finally:
        if started_here:
            ray.shutdown()


def run_jobs(jobs: Sequence, backend: str = "local", workers: int | None = None,
             address: str | None = None, progress: bool = False, fn: Callable = run_job) -> list:
    """Dispatch to a backend by name (``serial``, ``local`` or ``ray``).

    :param fn: what runs each job (default ``run_job``; must pickle for local and ray).
    """
    if backend == "serial":
        return run_serial(jobs, progress, fn)
    if backend == "local":
        return run_local(jobs, workers, progress, fn)
    if backend == "ray":
        return run_ray(jobs, address, workers, progress, fn)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
