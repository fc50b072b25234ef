"""The paper's three test cases (§V, §VII) as jobs, and the Case II search.

- Case I (``case1``): bounding inside the moving safe sphere, wind on, 1000 steps
  (100 s, paper Table II). Metrics: maintain boundary, largest excursion, T_e, c_e, c_s.
- Case II (``case2``): minimum safe hover distance per surface. A descending grid of
  commanded envelope clearances (``hover_clearance_m``); at each level the vehicle
  hovers for a short episode under wind and proximity effects, the same seed (same
  wind) at every level. The top of the grid is the reference hover: far enough from the
  surface that the proximity effects are negligible there (ground thrust ratio 1.0025
  at 0.6 m), so its position error e⁰_k is what wind alone does to this controller.
  The deviation δ_k = ||e_k − e⁰_k|| keeps what the surface does to the hover.

  *Primary rule, the paper's "stable hover without collision"*: no contact (no
  collision, no other termination), δ bounded over the whole hold (max δ <=
  ``bound_m``) and, over the hold's last ``steady_fraction`` of the steps, the
  approach toward the surface a_k = −(e_k − e⁰_k)·n not growing (RMS of max(a, 0) over
  the late half of that window <= ``growth_ratio`` × the early half's +
  ``growth_slack_m``; ``metrics.hover_stability``). *Secondary rule, the tolerance*: stable and the RMS of δ
  over the window at most ``tol_m``.

  The walk goes down the grid until the first contact (or the grid's end), past levels
  that fail either rule, so the table can say where contact happens. The result of
  each rule is the smallest clearance at which that level and every larger one pass it
  (``min_passing_level``); the secondary is never below the primary. Reported both as
  the commanded envelope clearance and as the commanded centre distance (the paper's
  Table III quantity: z, H − z, y).
- Case III (``case3``): close-proximity tracking, all effects on, 1000 steps.
  Metrics: collision, T_e, c_e, c_s, minimum clearance.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from tunnel_env.config import HOVER_SURFACES
from tunnelflight.eval import metrics
from tunnelflight.eval.specs import ControllerSpec, EpisodeJob, HoverSearchJob

CASES = ("case1", "case2", "case3")
CASE_TASK = {"case1": "bounding", "case2": "hover", "case3": "proximity"}

# Case II assumptions (not in the paper; see docs/evaluation.md):
# grid from 0.60 m (2.5 x the paper's 2R unsafe distance, above every value in Table III)
# down to 0.02 m in 0.02 m steps.
DEFAULT_HOVER_GRID_M = tuple(round(0.60 - 0.02 * i, 2) for i in range(30))
# Secondary rule: a stable hover that the surface moves at most 5 cm RMS away from the
# reference hover in the same wind (assumption: a fifth of the unsafe distance 2R = 0.24 m).
DEFAULT_HOVER_TOL_M = 0.05
DEFAULT_HOVER_STEPS = 100  # 10 s at 10 Hz: ten wind correlation times (1 s); paired, so low noise
DEFAULT_STEADY_FRACTION = 0.5


CONTACT_ENDS = ("collision", "loss_of_control", "left_tunnel")  # what ends a walk early
GRID_END = "grid_end"
# Primary rule (assumptions, see docs/evaluation.md): deviation bounded by the unsafe
# distance 2R = 0.24 m, and the approach toward the surface not growing by more than
# 1.5x + 5 cm from the early to the late half of the window (the slack is the tolerance:
# wind-driven wobbles of a few cm between two 2.5 s windows are not divergence).
DEFAULT_HOVER_BOUND_M = 0.24
DEFAULT_HOVER_GROWTH_RATIO = 1.5
DEFAULT_HOVER_GROWTH_SLACK_M = 0.05
# Tolerances of the sensitivity table (the secondary rule re-applied to the same walk).
DEFAULT_SENSITIVITY_TOLS_M = (0.02, 0.05, 0.10, 0.20)


@dataclass(frozen=True)
class LevelVerdict:
    """One hover level under both rules.

    :param contact: what ended the episode early (``CONTACT_ENDS``), None if it ran out.
    :param stable: the primary rule (no contact, bounded, not growing).
    :param within_tol: the secondary rule (stable and RMS deviation <= tol).
    """

    contact: str | None
    stable: bool
    within_tol: bool


@dataclass(frozen=True)
class SearchResult:
    """Outcome of the Case II walk.

    :param levels_m: the clearances flown, in order (descending).
    :param stable: primary rule at each level flown.
    :param within_tol: secondary rule at each level flown.
    :param end: the contact that ended the walk (``CONTACT_ENDS``) or ``"grid_end"``.
    :param end_m: clearance of the level whose contact ended the walk; NaN at grid end.
    :param min_stable_m: smallest clearance with it and every larger one stable; NaN
        when the top of the grid is not.
    :param min_tol_m: the same for the secondary rule.
    :param all_stable: the whole grid was flown and every level was stable (the true
        minimum may lie below the grid's end).
    """

    levels_m: tuple[float, ...]
    stable: tuple[bool, ...]
    within_tol: tuple[bool, ...]
    end: str
    end_m: float
    min_stable_m: float
    min_tol_m: float
    all_stable: bool


def _check_grid(grid_m: Iterable[float]) -> tuple[float, ...]:
    grid = tuple(float(g) for g in grid_m)
    if not grid or any(not b < a for a, b in zip(grid, grid[1:], strict=False)) or grid[-1] <= 0:
        raise ValueError(f"grid_m must be non-empty, > 0 and strictly descending, got {grid}")
    return grid


def min_passing_level(levels_m: Iterable[float], passed: Iterable[bool]) -> float:
    """Smallest level such that it and every level before it (larger) passed; NaN if the first failed.

    :param levels_m: levels flown, strictly descending.
    :param passed: the rule's verdict at each level.
    """
    levels, ok = _check_grid(levels_m), tuple(bool(p) for p in passed)
    if len(ok) != len(levels):
        raise ValueError(f"passed has {len(ok)} entries for {len(levels)} levels")
    best = float("nan")
    for g, p in zip(levels, ok, strict=True):
        if not p:
            break
        best = g
    return best


def walk_hover_grid(grid_m: Iterable[float], fly: Callable[[float], LevelVerdict]) -> SearchResult:
    """Walk a descending grid until the first contact (or its end); both rules' minima.

    :param grid_m: commanded clearances, m, strictly descending, > 0.
    :param fly: flies one level and judges it.
    """
    grid = _check_grid(grid_m)
    levels: list[float] = []
    verdicts: list[LevelVerdict] = []
    for g in grid:
        v = fly(g)
        if v.contact is not None and v.contact not in CONTACT_ENDS:
            raise ValueError(f"contact must be None or one of {CONTACT_ENDS}, got {v.contact!r}")
        levels.append(g)
        verdicts.append(v)
        if v.contact is not None:
            break
    stable = tuple(v.stable and v.contact is None for v in verdicts)
    within = tuple(s and v.within_tol for s, v in zip(stable, verdicts, strict=True))
    last = verdicts[-1]
    end = last.contact if last.contact is not None else GRID_END
    return SearchResult(
        levels_m=tuple(levels), stable=stable, within_tol=within, end=end,
        end_m=levels[-1] if last.contact is not None else float("nan"),
        min_stable_m=min_passing_level(levels, stable),
        min_tol_m=min_passing_level(levels, within),
        all_stable=len(levels) == len(grid) and all(stable),
    )


def hover_verdict(summary: dict, deviation_m: np.ndarray, approach_m: np.ndarray, tol_m: float,
                  window_fraction: float, bound_m: float = DEFAULT_HOVER_BOUND_M,
                  growth_ratio: float = DEFAULT_HOVER_GROWTH_RATIO,
                  growth_slack_m: float = DEFAULT_HOVER_GROWTH_SLACK_M) -> tuple[LevelVerdict, dict]:
    """Both Case II rules on one hover episode (see module docstring).

    :param summary: needs ``collision`` and ``termination``.
    :param deviation_m: (N,) δ_k against the reference hover, m (``metrics.paired_deviation_m``).
    :param approach_m: (N,) signed approach toward the surface against the reference
        hover, m (``metrics.paired_approach_m``).
    :param tol_m: secondary rule: largest RMS deviation over the window, m, > 0.
    :param window_fraction: the hold's last share judged, in (0, 1].
    :return: the verdict and the fields to record (``contact``, ``stable``, ``bounded``,
        ``growing``, ``deviation_peak_m``, ``approach_early_m``, ``approach_late_m``,
        ``approach_mean_m``, ``excess_error_m`` = RMS δ over the window, ``within_tol``).
    """
    if not tol_m > 0:
        raise ValueError(f"tol_m must be > 0, got {tol_m}")
    contact = summary["termination"]
    if contact is None and summary["collision"]:
        contact = "collision"
    d = np.asarray(deviation_m, dtype=float)
    n = d.shape[0]
    window = d[n - max(1, int(round(window_fraction * n))):]
    excess = float(np.sqrt(np.mean(window**2)))
    if n >= 2:
        st = metrics.hover_stability(d, approach_m, window_fraction, bound_m, growth_ratio,
                                     growth_slack_m)
    else:  # a one-step episode: it touched at once
        st = {"stable": False, "bounded": False, "growing": False, "peak_m": float(d.max()),
              "approach_early_m": float("nan"), "approach_late_m": float("nan"),
              "approach_mean_m": float("nan")}
    stable = contact is None and st["stable"]
    within = stable and bool(np.isfinite(excess)) and excess <= tol_m
    fields = {"contact": contact, "stable": stable, "bounded": st["bounded"], "growing": st["growing"],
              "deviation_peak_m": st["peak_m"], "approach_early_m": st["approach_early_m"],
              "approach_late_m": st["approach_late_m"], "approach_mean_m": st["approach_mean_m"],
              "excess_error_m": excess, "within_tol": within}
    return LevelVerdict(contact, stable, within), fields


def tolerance_sensitivity(search: dict, tols_m: Iterable[float]) -> dict[float, float]:
    """The secondary rule's minimum (envelope clearance, m) for several tolerances, from one
    recorded walk (its ``levels_m``, ``stable`` and ``excess_error_m`` lists).

    The walk goes down to the first contact whatever the tolerance, so every tolerance's
    answer is in the record. NaN where the top level already fails.
    """
    out = {}
    for tol in tols_m:
        if not tol > 0:
            raise ValueError(f"tolerances must be > 0, got {tol}")
        ok = [s and e <= tol for s, e in zip(search["stable"], search["excess_error_m"], strict=True)]
        out[float(tol)] = min_passing_level(search["levels_m"], ok)
    return out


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
    # Case III keeps each episode's per-step trace for the common-horizon metrics
    return [
        EpisodeJob(c, items, int(s), max_episode_steps, record=(s == record_seed), case=case,
                   trace=(case == "case3"))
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
    bound_m: float = DEFAULT_HOVER_BOUND_M,
    growth_ratio: float = DEFAULT_HOVER_GROWTH_RATIO,
    growth_slack_m: float = DEFAULT_HOVER_GROWTH_SLACK_M,
) -> list[HoverSearchJob]:
    """Case II jobs: one search per controller, surface and seed (rules: module docstring)."""
    items = tuple(sorted((extra_kwargs or {}).items()))
    return [
        HoverSearchJob(c, surf, int(s), tuple(grid_m), max_episode_steps, tol_m, extra_kwargs=items,
                       bound_m=bound_m, growth_ratio=growth_ratio, growth_slack_m=growth_slack_m)
        for c in controllers
        for surf in surfaces
        for s in seeds
    ]


# ---- Case III: a common horizon ------------------------------------------------------------
# Metrics over the first H_s steps of every episode of seed s, where H_s is the shortest
# episode of that seed among the compared controllers (every controller of the run that
# flew Case III): the steps up to and including the first collision (or other
# termination) of any of them. Whole-episode metrics of a controller that collided at
# step 290 average over what it flew; these compare everyone over the same 29 s.
COMMON_HORIZON_FIELDS = ("tracking_error_rms_m", "control_effort", "control_smoothness",
                         "min_clearance_m", "cost_rate", "unsafe_fraction")
COMMON_PREFIX = "common_"


def common_horizons(summaries: Iterable[dict]) -> dict[int, int]:
    """Per seed, the fewest steps any compared episode flew: {seed: H_s}.

    :param summaries: the Case III episode summaries of the compared controllers.
    """
    out: dict[int, int] = {}
    for s in summaries:
        out[s["seed"]] = min(out.get(s["seed"], s["steps"]), s["steps"])
    return out


def common_horizon_summary(trace: dict, horizon: int, unsafe_clearance_m: float) -> dict:
    """Case III metrics over the first ``horizon`` steps of one episode's trace.

    :param trace: per-step arrays ``pos_m``, ``ref_pos_m``, ``accel_cmd``, ``clearance_m``
        and ``cost`` (``tunnelflight.eval.runner`` keeps them for Case III).
    :param horizon: steps to keep, 1 .. len(trace).
    :return: ``common_horizon_steps`` and ``common_<field>`` for ``COMMON_HORIZON_FIELDS``.
    """
    n = int(np.asarray(trace["pos_m"]).shape[0])
    if not 1 <= horizon <= n:
        raise ValueError(f"horizon must be in [1, {n}] (the trace's steps), got {horizon}")
    t = {k: np.asarray(v)[:horizon] for k, v in trace.items()}
    return {
        "common_horizon_steps": int(horizon),
        f"{COMMON_PREFIX}tracking_error_rms_m": metrics.tracking_error_rms_m(t["pos_m"], t["ref_pos_m"]),
        f"{COMMON_PREFIX}control_effort": metrics.control_effort(t["accel_cmd"]),
        f"{COMMON_PREFIX}control_smoothness": metrics.control_smoothness(t["accel_cmd"]),
        f"{COMMON_PREFIX}min_clearance_m": metrics.min_clearance_m(t["clearance_m"]),
        f"{COMMON_PREFIX}cost_rate": metrics.cost_rate(t["cost"]),
        f"{COMMON_PREFIX}unsafe_fraction": metrics.unsafe_fraction(t["clearance_m"], unsafe_clearance_m),
    }


def add_common_horizon(results: list[dict], unsafe_clearance_m: float) -> None:
    """Fill the common-horizon fields into every Case III summary, in place, and drop the
    traces (they are not needed after this and would fill the results).

    :param results: ``run_job`` results; Case III ones carry ``trace``.
    :param unsafe_clearance_m: the 2R of the unsafe fraction, m.
    """
    case3 = [r for r in results if r["summary"].get("case") == "case3"]
    missing = [r["summary"]["controller"] for r in case3 if r.get("trace") is None]
    if missing:
        raise ValueError(f"Case III results without a per-step trace: {missing}")
    horizons = common_horizons(r["summary"] for r in case3)
    for r in case3:
        r["summary"].update(common_horizon_summary(r["trace"], horizons[r["summary"]["seed"]],
                                                   unsafe_clearance_m))
        r["trace"] = None
