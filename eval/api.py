"""``tunnelflight.eval.evaluate``: the benchmark's protocols on any policy, from Python.

    import tunnelflight.eval
    rows = tunnelflight.eval.evaluate(lambda obs: np.zeros(4, np.float32), cases=("case1",), seeds=3)
    rows = tunnelflight.eval.evaluate(my_sb3_model, cases=("case3",), seeds=range(10), label="mine")
    rows = tunnelflight.eval.evaluate("mypkg.mymod:policy", backend="local")   # imported in each worker

The rows are the per-episode summaries (Case I/III) and per-search summaries (Case II)
that ``python -m eval`` tabulates; ``tunnelflight.eval.tables.aggregate`` and ``markdown_table``
turn them into its table.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from functools import partial
from typing import Any

from tunnelflight.eval import protocols
from tunnelflight.eval.backends import BACKENDS, run_jobs
from tunnelflight.eval.runner import run_job
from tunnelflight.eval.specs import ControllerSpec


def _seeds(seeds: int | Iterable[int], start: int, name: str) -> list[int]:
    if isinstance(seeds, bool):
        raise ValueError(f"{name} must be an int >= 1 or a list of ints >= 0, got {seeds!r}")
    if isinstance(seeds, int):
        if seeds < 1:
            raise ValueError(f"{name} must be >= 1 when a count, got {seeds}")
        return list(range(start, start + seeds))
    out = [int(s) for s in seeds]
    if not out or any(s < 0 for s in out):
        raise ValueError(f"{name} must be non-empty and >= 0, got {out}")
    return out


def evaluate(
    policy: Any,
    cases: Sequence[str] = protocols.CASES,
    seeds: int | Iterable[int] = 10,
    *,
    seed_start: int = 0,
    steps: int = 1000,
    label: str | None = None,
    shield: bool = False,
    env_kwargs: dict | None = None,
    hover_seeds: int | Iterable[int] = 3,
    hover_grid_m: Sequence[float] = protocols.DEFAULT_HOVER_GRID_M,
    hover_steps: int = protocols.DEFAULT_HOVER_STEPS,
    hover_tol_m: float = protocols.DEFAULT_HOVER_TOL_M,
    record_seed: int | None = None,
    backend: str = "serial",
    workers: int | None = None,
    trust_pickle: bool = False,
    progress: bool = False,
) -> list[dict]:
    """Run the benchmark's protocols on ``policy``; return the metrics rows.

    :param policy: an object with SB3's ``predict(obs, deterministic=True)``, any callable
        ``obs -> action``, or a controller string as on the command line (``mpc_cbf``,
        ``run=PATH``, ``mypkg.mymod:policy``, ...). ``reset()`` is called at each episode
        start when the object has one. Actions are in [-1, 1]^4 (scaled by the config's
        acceleration limits).
    :param cases: any of ``case1`` (bounding), ``case2`` (hover search), ``case3`` (proximity).
    :param seeds: Case I/III seeds: a count (from ``seed_start``) or the seeds themselves.
    :param steps: Case I/III episode length in control steps (1000 = the paper's 100 s).
    :param label: the ``controller`` field of the rows (default: the string, or ``policy``).
    :param shield: fly behind the CBF shield.
    :param env_kwargs: further TunnelFlight keywords (e.g. ``{"wind": False}``).
    :param hover_seeds: Case II seeds, as ``seeds``.
    :param hover_grid_m: Case II clearances, m, strictly descending.
    :param hover_steps: Case II episode length per clearance.
    :param hover_tol_m: Case II allowed RMS deviation from the reference hover, m.
    :param record_seed: keep that seed's per-step arrays in the rows' results (figures).
    :param backend: ``serial`` (this process, default), ``local`` or ``ray``; the latter
        two pickle the policy to their workers (a ``module:attr`` string always works).
    :param trust_pickle: let ``run=PATH`` read pickled statistics (the file must be trusted).
    :return: one dict per Case I/III episode and per Case II search.
    :raises ValueError: an argument outside its range (named), an unknown case.
    """
    bad = [c for c in cases if c not in protocols.CASES]
    if bad or not cases:
        raise ValueError(f"cases must be a non-empty selection of {protocols.CASES}, got {list(cases)}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"steps must be an int >= 1, got {steps!r}")
    if isinstance(policy, str):
        spec = ControllerSpec.parse(policy, trust_pickle=trust_pickle)
        if shield and not spec.shield:
            spec = ControllerSpec.parse(policy + "+shield", trust_pickle=trust_pickle)
        obj = None
        if label is not None and label != spec.label:
            raise ValueError("label is the controller string itself for string policies; "
                             f"got label={label!r} for {policy!r}")
    else:
        from tunnelflight.eval.policies import as_policy

        as_policy(policy)  # TypeError now, not inside a job
        spec = ControllerSpec("object", target=label or "policy", shield=shield)
        obj = policy
    from tunnelflight.eval.runner import learned_tasks

    flies = learned_tasks(spec)
    kw = dict(env_kwargs or {})
    jobs: list = []
    for case in ("case1", "case3"):
        if case in cases and protocols.CASE_TASK[case] in flies:
            jobs += protocols.episode_jobs(case, [spec], _seeds(seeds, seed_start, "seeds"), steps,
                                           record_seed=record_seed, extra_kwargs=kw)
    if "case2" in cases and "hover" in flies:
        jobs += protocols.hover_jobs([spec], _seeds(hover_seeds, seed_start, "hover_seeds"),
                                     grid_m=tuple(hover_grid_m), max_episode_steps=hover_steps,
                                     tol_m=hover_tol_m, extra_kwargs=kw)
    if not jobs:
        raise ValueError(f"controller {spec.label!r} flies none of the cases {list(cases)} "
                         f"(it has policies for {sorted(flies)})")
    fn = run_job if obj is None else partial(run_job, policy=obj)
    results = run_jobs(jobs, backend, workers, None, progress, fn=fn)
    return [r["summary"] for r in results]
