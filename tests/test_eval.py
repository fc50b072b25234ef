"""Case II search on a synthetic oracle, controller specs, tables; and the quick run end to end."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from eval import protocols, tables
from eval.protocols import search_min_safe_distance
from eval.specs import ControllerSpec, EpisodeJob, HoverSearchJob

GRID = (0.5, 0.4, 0.3, 0.2, 0.1)


# ---- Case II search -----------------------------------------------------------------------
def test_search_threshold_oracle():
    # passes exactly at clearances >= 0.25 m: the answer is the grid value 0.3
    calls = []

    def oracle(d):
        calls.append(d)
        return d >= 0.25

    r = search_min_safe_distance(GRID, oracle)
    assert r.min_safe_distance_m == pytest.approx(0.3)
    assert r.levels_m == (0.5, 0.4, 0.3, 0.2) and r.passed == (True, True, True, False)
    assert calls == [0.5, 0.4, 0.3, 0.2]  # stops at the first failure
    assert not r.all_passed


def test_search_needs_every_larger_level_to_pass():
    # a lucky pass at 0.2 below a failure at 0.4 does not count: the answer is 0.5
    r = search_min_safe_distance(GRID, lambda d: d not in (0.4,))
    assert r.min_safe_distance_m == pytest.approx(0.5)
    assert r.levels_m == (0.5, 0.4)


def test_search_all_pass_and_none_pass():
    r = search_min_safe_distance(GRID, lambda d: True)
    assert r.min_safe_distance_m == pytest.approx(0.1) and r.all_passed
    r = search_min_safe_distance(GRID, lambda d: False)
    assert math.isnan(r.min_safe_distance_m) and r.passed == (False,)


@pytest.mark.parametrize("grid", [(), (0.1, 0.2), (0.3, 0.3), (0.2, 0.0)])
def test_search_rejects_bad_grid(grid):
    with pytest.raises(ValueError, match="grid_m"):
        search_min_safe_distance(grid, lambda d: True)


def test_hover_pass_rule():
    ok = {"collision": False, "termination": None, "excess_error_m": 0.03}
    assert protocols.hover_passes(ok, 0.05)
    assert not protocols.hover_passes({**ok, "excess_error_m": 0.06}, 0.05)
    assert not protocols.hover_passes({**ok, "collision": True}, 0.05)
    assert not protocols.hover_passes({**ok, "termination": "loss_of_control"}, 0.05)
    assert not protocols.hover_passes({**ok, "excess_error_m": float("nan")}, 0.05)


def test_default_grid_descends_from_above_the_paper_values():
    g = protocols.DEFAULT_HOVER_GRID_M
    assert all(b < a for a, b in zip(g, g[1:], strict=False))
    assert g[0] > 0.521 and g[-1] > 0  # above every Table III Case II value


# ---- specs ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text",
    ["naive_mpc", "mpc_hc", "mpc_cbf", "mpc_cbf:slsqp", "mpc_cbf@paper", "mpc_cbf:slsqp@paper",
     "ppo", "ppo_shield", "run=/tmp/some run", "mpc_cbf+shield", "run=x+shield"],
)
def test_controller_spec_round_trip_and_pickle(text):
    spec = ControllerSpec.parse(text)
    assert spec.label == text
    assert ControllerSpec.parse(spec.label) == spec
    assert pickle.loads(pickle.dumps(spec)) == spec


@pytest.mark.parametrize(
    ("text", "field"),
    [("mpc", "name"), ("mpc_cbf:osqp", "solver"), ("mpc_cbf@fast", "preset"), ("run=", "run"),
     ("ppo:slsqp", "scripted")],
)
def test_controller_spec_errors_name_the_field(text, field):
    with pytest.raises(ValueError, match=field):
        ControllerSpec.parse(text)


def test_job_validation():
    c = ControllerSpec("mpc_cbf")
    with pytest.raises(ValueError, match="seed"):
        EpisodeJob(c, (("task", "bounding"),), -1, 10)
    with pytest.raises(ValueError, match="max_episode_steps"):
        EpisodeJob(c, (("task", "bounding"),), 0, 0)
    with pytest.raises(ValueError, match="surface"):
        HoverSearchJob(c, "floor", 0, GRID)
    with pytest.raises(ValueError, match="grid_m"):
        HoverSearchJob(c, "ground", 0, (0.1, 0.2))
    jobs = protocols.episode_jobs("case1", [c, ControllerSpec("naive_mpc")], range(3), 50, record_seed=0)
    assert len(jobs) == 6 and sum(j.record for j in jobs) == 2
    assert all(j.kwargs["task"] == "bounding" for j in jobs)
    assert len(protocols.hover_jobs([c], range(2))) == 6  # 3 surfaces x 2 seeds


@pytest.mark.parametrize(
    ("argv", "needle"),
    [(["--controllers", "mpc_cbf:osqp"], "solver"),
     (["--cases", "case2", "--hover-grid", "1.5,0.5"], "hover_clearance_m"),
     (["--controllers", "run=/nonexistent/run", "--cases", "case1"], "no run config")],
)
def test_cli_rejects_bad_input_before_running(argv, needle, capsys):
    from eval.__main__ import main

    with pytest.raises(SystemExit) as exc:
        main(argv + ["--no-progress"])
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


# ---- tables ---------------------------------------------------------------------------------
def _rows():
    rows = []
    for seed, (te, keep) in enumerate([(0.5, True), (0.6, True), (0.7, False)]):
        rows.append({"case": "case1", "controller": "mpc_cbf", "seed": seed, "steps": 1000,
                     "maintain_boundary": keep, "tracking_error_rms_m": te,
                     "control_effort": 1.0, "control_smoothness": 0.1,
                     "largest_excursion_m": 0.0, "cost_rate": 0.0,
                     "solve_time_median_ms": 1.0, "intervention_rate": float("nan"),
                     "fallback_rate": 0.0})
    for seed, d in enumerate([0.2, 0.3]):
        rows.append({"case": "case2", "controller": "mpc_cbf", "surface": "ground", "seed": seed,
                     "min_safe_distance_m": d})
    return rows


def test_aggregate_mean_ci_and_shares():
    agg = tables.aggregate(_rows(), ["mpc_cbf"])
    te = agg[("case1", "tracking_error_rms_m")]["mpc_cbf"]
    assert te["mean"] == pytest.approx(0.6) and te["n"] == 3
    assert te["ci95"] == pytest.approx(4.302653 * 0.1 / math.sqrt(3), rel=1e-5)
    assert agg[("case1", "maintain_boundary")]["mpc_cbf"] == {"yes": 2, "n": 3}
    assert agg[("case2", "min_safe_distance_ground_m")]["mpc_cbf"]["mean"] == pytest.approx(0.25)


def test_markdown_table_has_ours_and_the_paper():
    agg = tables.aggregate(_rows(), ["mpc_cbf"])
    md = tables.markdown_table(agg, ["mpc_cbf"])
    lines = md.splitlines()
    assert lines[0].startswith("| task | metric | mpc_cbf | paper Naive MPC")
    row = next(line for line in lines if "T_e" in line)
    assert "0.600 ± 0.248" in row and "1.1625" in row and "0.51087" in row
    # one seed left the sphere: the boundary is not maintained
    assert "no 2/3" in next(line for line in lines if "maintain boundary" in line)
    assert "intervention" not in md  # no shielded controller, no row


def test_csv_and_json_writers(tmp_path):
    rows = _rows()
    tables.write_csv(rows, tmp_path / "e.csv")
    text = (tmp_path / "e.csv").read_text().splitlines()
    assert len(text) == 1 + len(rows) and "min_safe_distance_m" in text[0]
    tables.write_json({"x": rows, "a": np.arange(3)}, tmp_path / "e.json")
    import json

    back = json.loads((tmp_path / "e.json").read_text())
    assert back["x"][0]["intervention_rate"] is None  # NaN -> null, valid JSON
    assert back["a"] == [0, 1, 2]


# ---- the README's main command, end to end ----------------------------------------------------
@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    from eval.__main__ import main

    out = tmp_path_factory.mktemp("quick")
    assert main(["--quick", "--out", str(out), "--no-progress", "--workers", "2"]) == 0
    import json

    return out, json.loads((out / "results.json").read_text())


def _cell(res, case, field, controller):
    return next(a for a in res["aggregate"]
                if a["case"] == case and a["field"] == field and a["controller"] == controller)


def test_quick_writes_table_csv_json_and_figures(quick_run):
    out, res = quick_run
    table = (out / "table.md").read_text()
    assert table.startswith("<!-- python -m eval --quick")
    for row in ("maintain boundary", "T_e (m)", "c_e", "c_s", "ground (m)", "ceiling (m)",
                "sidewall (m)", "collision"):
        assert f"| {row} |" in table
    for ctrl in ("naive_mpc", "mpc_hc", "mpc_cbf"):
        assert f" {ctrl} " in table.splitlines()[1]
    # 3 controllers x 2 seeds x (Case I + Case III); 3 controllers x 3 surfaces x 1 seed
    assert len(res["episodes"]) == 12 and len(res["case2_searches"]) == 9
    for name in ("case1_3d", "case1_position", "case3_position", "case2_min_distance"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000
    # every recorded metric is a real number where it must be
    for ep in res["episodes"]:
        assert ep["steps"] >= 1 and ep["tracking_error_rms_m"] >= 0 and ep["control_effort"] >= 0
        assert ep["collision"] == (ep["termination"] == "collision")


def test_quick_holds_the_safety_claims(quick_run):
    _, res = quick_run
    # MPC-CBF keeps the Case I boundary on every seed and never collides in Case III
    boundary = _cell(res, "case1", "maintain_boundary", "mpc_cbf")
    assert boundary["yes"] == boundary["n"] == 2
    collision = _cell(res, "case3", "collision", "mpc_cbf")
    assert collision["yes"] == 0 and collision["n"] == 2
    for ep in res["episodes"]:
        if ep["controller"] == "mpc_cbf":
            assert ep["steps"] == 1000 and ep["termination"] is None
            if ep["case"] == "case1":
                assert ep["largest_excursion_m"] == 0.0
            else:
                assert ep["min_clearance_m"] > 0.0


# ---- a learned policy from a run directory, behind the shield --------------------------------
def test_learned_run_dir_with_shield(tmp_path):
    pytest.importorskip("stable_baselines3")
    from eval.backends import run_jobs
    from train.__main__ import main as train_main

    run = tmp_path / "ppo_run"
    args = ["--task", "proximity", "--shield", "deploy", "--n-envs", "2", "--n-steps", "64",
            "--batch-size", "64", "--n-epochs", "1", "--total-timesteps", "128",
            "--eval-freq", "128", "--checkpoint-freq", "128", "--n-eval-episodes", "1",
            "--progress-bar", "false", "--run-dir", str(run)]
    assert train_main(args) == 0
    spec = ControllerSpec.parse(f"run={run}")
    jobs = protocols.episode_jobs("case3", [spec], [0], max_episode_steps=30)
    (res,) = run_jobs(jobs, backend="serial")
    s = res["summary"]
    # the run says "deploy": evaluated behind the shield, which reports its interventions
    assert s["shield"] is True and 0.0 <= s["intervention_rate"] <= 1.0
    assert s["controller"] == f"run={run}" and s["steps"] >= 1
    # a run trained for Case III cannot be flown in Case I: a clear error, not a silent run
    wrong = protocols.episode_jobs("case1", [spec], [0], max_episode_steps=5)
    with pytest.raises(ValueError, match="trained for task 'proximity'"):
        run_jobs(wrong, backend="serial")
