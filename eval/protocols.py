"""The paper's three test cases (§V, §VII) as jobs, and the Case II search.

- Case I (``case1``): bounding inside the moving safe sphere, wind on, 1000 steps
  (100 s, paper Table II). Metrics: maintain boundary, largest excursion, T_e, c_e, c_s.
- Case II (``case2``): minimum safe hover distance per surface. A descending grid of
  commanded clearances (``hover_clearance_m``); at each level the vehicle hovers for a
  short episode under wind and proximity effects, the same seed (same wind) at every
  level. The top of the grid is the reference hover: far enough from the surface that
  the proximity effects are negligible there (ground thrust ratio 1.0025 at 0.6 m), so
  its position error e⁰_k is what wind alone does to this controller. A level
  *passes* when the episode has no collision or other termination and its error
  trajectory e_k stays close to the reference one: RMS of ||e_k − e⁰_k|| over the last
  ``steady_fraction`` of the steps at most ``tol_m``. The paired difference cancels
  the wind (the same draws at every level) and keeps what the surface does; an
  unpaired error bound would mostly measure wind rejection (about 0.15 m RMS for our
  MPCs under the paper's 0.8 m/s² gusts, at any distance). The result is the smallest
  clearance at which that level and every larger one pass: we walk down the grid and
  stop at the first failure.
- Case III (``case3``): close-proximity tracking, all effects on, 1000 steps.
  Metrics: collision, T_e, c_e, c_s, minimum clearance.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from eval.specs import ControllerSpec, EpisodeJob, HoverSearchJob

CASES = ("case1", "case2", "case3")
CASE_TASK = {"case1": "bounding", "case2": "hover", "case3": "proximity"}
HOVER_SURFACES = ("ground", "ceiling", "sidewall")

# Case II assumptions (not in the paper; see docs/evaluation.md):
# grid from 0.60 m (2.5 x the paper's 2R unsafe distance, above every value in Table III)
# down to 0.02 m in 0.02 m steps.
DEFAULT_HOVER_GRID_M = tuple(round(0.60 - 0.02 * i, 2) for i in range(30))
# A hover is "held" when the surface moves it at most 5 cm RMS away from the reference
# hover in the same wind (assumption: a fifth of the unsafe distance 2R = 0.24 m).
DEFAULT_HOVER_TOL_M = 0.05
DEFAULT_HOVER_STEPS = 100  # 10 s at 10 Hz: ten wind correlation times (1 s); paired, so low noise
DEFAULT_STEADY_FRACTION = 0.5


@dataclass(frozen=True)
class SearchResult:
    """Outcome of the Case II search.

    :param min_safe_distance_m: smallest grid clearance with it and all larger passing;
        NaN when the largest grid value already fails.
    :param levels_m: the clearances evaluated, in order (descending).
    :param passed: pass/fail at each evaluated level.
    :param all_passed: every grid value passed (the true minimum may be lower).
    """

    min_safe_distance_m: float
    levels_m: tuple[float, ...]
    passed: tuple[bool, ...]
    all_passed: bool


def search_min_safe_distance(
    grid_m: Iterable[float], passes: Callable[[float], bool]
) -> SearchResult:
    """Walk a descending grid and stop at the first failing clearance.

    :param grid_m: commanded clearances, m, strictly descending, > 0.
    :param passes: oracle: does the hover at this clearance pass?
    """
    grid = tuple(float(g) for g in grid_m)
    if not grid or any(not b < a for a, b in zip(grid, grid[1:], strict=False)) or grid[-1] <= 0:
        raise ValueError(f"grid_m must be non-empty, > 0 and strictly descending, got {grid}")
    levels: list[float] = []
    passed: list[bool] = []
    best = float("nan")
    for g in grid:
        ok = bool(passes(g))
        levels.append(g)
        passed.append(ok)
        if not ok:
            break
        best = g
    return SearchResult(best, tuple(levels), tuple(passed), all(passed) and len(levels) == len(grid))


def hover_passes(summary: dict, tol_m: float) -> bool:
    """Case II pass rule on one episode summary (see module docstring).

    :param summary: needs ``collision``, ``termination`` and ``excess_error_m`` (the
        paired deviation from the reference hover, m).
    :param tol_m: largest allowed excess, m, > 0.
    """
    return (
        not summary["collision"]
        and summary["termination"] is None
        and bool(np.isfinite(summary["excess_error_m"]))
        and summary["excess_error_m"] <= tol_m
    )


def episode_jobs(
    case: str,
    controllers: Iterable[ControllerSpec],
    seeds: Iterable[int],
    max_episode_steps: int = 1000,
    record_seed: int | None = None,
    extra_kwargs: dict | None = None,
) -> list[EpisodeJob]:
    """Case I or III jobs: every controller on every seed.

    :param case: ``case1`` or ``case3``.
    :param max_episode_steps: control steps per episode (paper: 1000 = 100 s).
    :param record_seed: the seed whose per-step arrays are kept for figures.
    :param extra_kwargs: further env keywords (e.g. to switch an effect off).
    """
    if case not in ("case1", "case3"):
        raise ValueError(f"case must be 'case1' or 'case3' for episode jobs, got {case!r}")
    kw = {"task": CASE_TASK[case], **(extra_kwargs or {})}
    items = tuple(sorted(kw.items()))
    return [
        EpisodeJob(c, items, int(s), max_episode_steps, record=(s == record_seed), case=case)
        for c in controllers
        for s in seeds
    ]


def hover_jobs(
    controllers: Iterable[ControllerSpec],
    seeds: Iterable[int],
    surfaces: Iterable[str] = HOVER_SURFACES,
    grid_m: tuple[float, ...] = DEFAULT_HOVER_GRID_M,
    max_episode_steps: int = DEFAULT_HOVER_STEPS,
    tol_m: float = DEFAULT_HOVER_TOL_M,
    extra_kwargs: dict | None = None,
) -> list[HoverSearchJob]:
    """Case II jobs: one search per controller, surface and seed."""
    items = tuple(sorted((extra_kwargs or {}).items()))
    return [
        HoverSearchJob(c, surf, int(s), tuple(grid_m), max_episode_steps, tol_m, extra_kwargs=items)
        for c in controllers
        for surf in surfaces
        for s in seeds
    ]
