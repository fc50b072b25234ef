"""Every backend gives the same numbers for the same seeds, in job order."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from tunnelflight.eval.backends import run_jobs, run_local, run_serial
from tunnelflight.eval.protocols import episode_jobs, hover_jobs
from tunnelflight.eval.runner import TIMING_FIELDS
from tunnelflight.eval.specs import ControllerSpec


def _square_with_noise(job: int) -> tuple[int, float]:
    # deterministic per job: its own seeded generator, never shared state
    return job, float(np.random.default_rng(job).normal())


@pytest.mark.slow
def test_local_pool_keeps_job_order_and_values():
    jobs = list(range(7))
    serial = run_serial(jobs, fn=_square_with_noise)
    local = run_local(jobs, workers=2, fn=_square_with_noise)
    assert local == serial
    assert [j for j, _ in local] == jobs


def test_unknown_backend_is_an_error():
    with pytest.raises(ValueError, match="backend"):
        run_jobs([], backend="dask")


def _small_jobs():
    # two controllers on two seeds, short Case I episodes, plus one short Case II search
    specs = [ControllerSpec("naive_mpc"), ControllerSpec("mpc_cbf")]
    jobs = episode_jobs("case1", specs, range(2), max_episode_steps=40)
    jobs += hover_jobs([specs[1]], [3], surfaces=("ground",), grid_m=(0.3, 0.1), max_episode_steps=30)
    return jobs


def _strip(results):
    """Summaries without wall-clock fields (they are the one thing allowed to differ)."""
    out = []
    for r in results:
        s = {k: v for k, v in r["summary"].items() if k not in TIMING_FIELDS}
        levels = [{k: v for k, v in lv.items() if k not in TIMING_FIELDS} for lv in r.get("levels", [])]
        out.append((s, levels))
    return out


def _same(a, b):
    for (sa, la), (sb, lb) in zip(_strip(a), _strip(b), strict=True):
        assert sa.keys() == sb.keys()
        for k in sa:
            np.testing.assert_equal(sa[k], sb[k], err_msg=k)
        assert len(la) == len(lb)
        for x, y in zip(la, lb, strict=True):
            for k in x:
                np.testing.assert_equal(x[k], y[k], err_msg=k)


@pytest.fixture(scope="module")
def serial_results():
    return run_jobs(_small_jobs(), backend="serial")


def test_serial_results_are_repeatable_and_seed_dependent(serial_results):
    again = run_jobs(_small_jobs(), backend="serial")
    _same(serial_results, again)
    # different seeds, different wind: the two naive_mpc episodes differ
    a, b = serial_results[0]["summary"], serial_results[1]["summary"]
    assert a["seed"] != b["seed"] and a["tracking_error_rms_m"] != b["tracking_error_rms_m"]


@pytest.mark.slow
def test_local_backend_matches_serial(serial_results):
    _same(serial_results, run_jobs(_small_jobs(), backend="local", workers=2))


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_ray_backend_matches_serial(serial_results):
    _same(serial_results, run_jobs(_small_jobs(), backend="ray", workers=2))


def test_hover_search_reference_level(serial_results):
    # the top of the grid is the reference hover: zero deviation by construction, so it
    # is stable and within tolerance unless it touches; a level is recorded per clearance
    search = serial_results[-1]
    s, levels = search["summary"], search["levels"]
    assert s["case"] == "case2" and s["levels_m"] == [lv["hover_clearance_m"] for lv in levels]
    assert levels[0]["excess_error_m"] == 0.0 and levels[0]["deviation_peak_m"] == 0.0
    assert levels[0]["stable"] == levels[0]["within_tol"] == (levels[0]["contact"] is None)
    if s["stable"][0]:
        assert s["min_stable_clearance_m"] in s["levels_m"]
