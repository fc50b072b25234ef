"""Case II search on a synthetic oracle, controller specs, tables; and the quick run end to end."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from tunnelflight.eval import protocols, tables
from tunnelflight.eval.specs import ControllerSpec, EpisodeJob, HoverSearchJob

GRID = (0.5, 0.4, 0.3, 0.2, 0.1)


# ---- Case II walk ---------------------------------------------------------------------------
def _oracle(stable_from=0.0, tol_from=0.0, contact_at=None, how="collision"):
    """Synthetic levels: stable at clearances >= stable_from, within tolerance at >= tol_from,
    contact at ``contact_at`` and below."""
    calls = []

    def fly(d):
        calls.append(d)
        if contact_at is not None and d <= contact_at + 1e-12:
            return protocols.LevelVerdict(how, False, False)
        return protocols.LevelVerdict(None, d >= stable_from, d >= tol_from)

    return fly, calls


def test_walk_goes_past_tolerance_and_stability_failures_to_contact():
    fly, calls = _oracle(stable_from=0.25, tol_from=0.35, contact_at=0.1)
    r = protocols.walk_hover_grid(GRID, fly)
    assert calls == [0.5, 0.4, 0.3, 0.2, 0.1]  # past the tolerance (0.3) and stability (0.2) failures
    assert r.min_stable_m == pytest.approx(0.3) and r.min_tol_m == pytest.approx(0.4)
    assert r.end == "collision" and r.end_m == pytest.approx(0.1) and not r.all_stable
    assert r.stable == (True, True, True, False, False)
    assert r.within_tol == (True, True, False, False, False)


def test_walk_stops_at_the_first_contact():
    fly, calls = _oracle(contact_at=0.4, how="loss_of_control")
    r = protocols.walk_hover_grid(GRID, fly)
    assert calls == [0.5, 0.4] and r.end == "loss_of_control" and r.end_m == pytest.approx(0.4)
    assert r.min_stable_m == pytest.approx(0.5)


def test_walk_to_the_grid_end_and_top_failure():
    fly, _ = _oracle()
    r = protocols.walk_hover_grid(GRID, fly)
    assert r.end == protocols.GRID_END and math.isnan(r.end_m) and r.all_stable
    assert r.min_stable_m == pytest.approx(0.1) == r.min_tol_m
    fly, _ = _oracle(contact_at=0.5)  # the reference hover itself touches
    r = protocols.walk_hover_grid(GRID, fly)
    assert math.isnan(r.min_stable_m) and math.isnan(r.min_tol_m) and r.levels_m == (0.5,)


def test_secondary_rule_needs_the_primary():
    # within tolerance but unstable (e.g. a slow divergence under 5 cm RMS) does not count
    fly, _ = _oracle(stable_from=0.35, tol_from=0.0)
    r = protocols.walk_hover_grid(GRID, fly)
    assert r.min_tol_m == pytest.approx(0.4) == r.min_stable_m


def test_min_passing_level_needs_every_larger_level():
    # a lucky pass at 0.2 below a failure at 0.4 does not count: the answer is 0.5
    assert protocols.min_passing_level(GRID, [True, False, True, True, True]) == pytest.approx(0.5)
    assert math.isnan(protocols.min_passing_level(GRID, [False] * 5))
    with pytest.raises(ValueError, match="entries"):
        protocols.min_passing_level(GRID, [True])


@pytest.mark.parametrize("grid", [(), (0.1, 0.2), (0.3, 0.3), (0.2, 0.0)])
def test_walk_rejects_bad_grid(grid):
    with pytest.raises(ValueError, match="grid_m"):
        protocols.walk_hover_grid(grid, lambda d: protocols.LevelVerdict(None, True, True))


def test_hover_verdict_rules():
    ok = {"collision": False, "termination": None}
    calm = np.full(100, 0.03)
    v, f = protocols.hover_verdict(ok, calm, calm, 0.05, 0.5)
    assert v == protocols.LevelVerdict(None, True, True)
    assert f["excess_error_m"] == pytest.approx(0.03) and f["deviation_peak_m"] == pytest.approx(0.03)
    # a steady 0.1 m offset: the paper's stable hover, but outside the 5 cm tolerance
    v, f = protocols.hover_verdict(ok, np.full(100, 0.1), np.full(100, 0.1), 0.05, 0.5)
    assert v.stable and not v.within_tol
    # contact: neither rule, whatever the deviation
    for summary, how in (({"collision": True, "termination": "collision"}, "collision"),
                         ({"collision": True, "termination": None}, "collision"),
                         ({"collision": False, "termination": "loss_of_control"}, "loss_of_control")):
        v, f = protocols.hover_verdict(summary, calm, calm, 0.05, 0.5)
        assert v == protocols.LevelVerdict(how, False, False) and f["contact"] == how
    # unbounded (peak over 0.24 m) and growing deviations are not stable
    v, _ = protocols.hover_verdict(ok, np.full(100, 0.3), np.full(100, 0.3), 0.5, 0.5)
    assert not v.stable and not v.within_tol
    grow = np.concatenate([np.zeros(50), np.linspace(0.02, 0.22, 50)])
    v, f = protocols.hover_verdict(ok, grow, grow, 0.5, 0.5)
    assert f["growing"] and not v.stable
    v, f = protocols.hover_verdict(ok, grow, -grow, 0.5, 0.5)  # drifting away: not divergence
    assert not f["growing"] and v.stable
    # a one-step episode (contact at once) is judged without failing
    v, _ = protocols.hover_verdict({"collision": True, "termination": "collision"}, np.zeros(1),
                                   np.zeros(1), 0.05, 0.5)
    assert v.contact == "collision"


def test_tolerance_sensitivity_from_one_walk():
    walk = {"levels_m": [0.5, 0.4, 0.3, 0.2], "stable": [True, True, True, False],
            "excess_error_m": [0.0, 0.03, 0.08, 0.01]}
    got = protocols.tolerance_sensitivity(walk, (0.02, 0.05, 0.1, 0.2))
    assert got[0.02] == pytest.approx(0.5) and got[0.05] == pytest.approx(0.4)
    assert got[0.1] == pytest.approx(0.3) and got[0.2] == pytest.approx(0.3)  # 0.2 m is unstable
    with pytest.raises(ValueError, match="tolerances"):
        protocols.tolerance_sensitivity(walk, (0.0,))


# ---- Case III common horizon -----------------------------------------------------------------
def _trace(n, err_m, u, clearance_m):
    pos = np.zeros((n, 3))
    pos[:, 0] = err_m
    return {"pos_m": pos, "ref_pos_m": np.zeros((n, 3)), "accel_cmd": np.tile(u, (n, 1)),
            "clearance_m": np.tile(clearance_m, (n, 1)), "cost": np.zeros(n)}


def test_common_horizon_cuts_every_controller_at_the_first_end_per_seed():
    # seed 0: A collides after 3 steps, B flies 6; seed 1: both fly 6
    a0 = _trace(3, np.array([1.0, 1.0, 1.0]), [1.0, 0, 0, 0], [0.5, 0.5, 0.5, 0.5])
    b_err = np.array([0.0, 0.0, 0.0, 2.0, 2.0, 2.0])  # B's error comes after A's collision
    b0 = _trace(6, b_err, [0.5, 0, 0, 0], [0.3, 0.5, 0.5, 0.5])
    b0["clearance_m"][4:, 0] = 0.01
    results = [
        {"summary": {"case": "case3", "controller": "A", "seed": 0, "steps": 3}, "trace": a0},
        {"summary": {"case": "case3", "controller": "B", "seed": 0, "steps": 6}, "trace": b0},
        {"summary": {"case": "case3", "controller": "A", "seed": 1, "steps": 6},
         "trace": _trace(6, np.ones(6), [1.0, 0, 0, 0], [0.5] * 4)},
        {"summary": {"case": "case3", "controller": "B", "seed": 1, "steps": 6},
         "trace": _trace(6, np.zeros(6), [1.0, 0, 0, 0], [0.5] * 4)},
        {"summary": {"case": "case1", "controller": "A", "seed": 0, "steps": 9}, "trace": None},
    ]
    assert protocols.common_horizons(r["summary"] for r in results[:4]) == {0: 3, 1: 6}
    protocols.add_common_horizon(results, unsafe_clearance_m=0.24)
    a, b = results[0]["summary"], results[1]["summary"]
    assert a["common_horizon_steps"] == b["common_horizon_steps"] == 3
    assert b["common_tracking_error_rms_m"] == 0.0  # its 2 m error lies after step 3
    assert a["common_tracking_error_rms_m"] == pytest.approx(1.0)
    assert b["common_min_clearance_m"] == pytest.approx(0.3)  # the 0.01 m comes later
    assert b["common_control_effort"] == pytest.approx(0.25)
    assert b["common_control_smoothness"] == pytest.approx(0.5 / 3)  # one jump from u_-1 = 0
    assert results[2]["summary"]["common_horizon_steps"] == 6
    assert all(r["trace"] is None for r in results)  # consumed
    assert "common_horizon_steps" not in results[4]["summary"]  # Case I untouched


def test_common_horizon_needs_traces_and_a_valid_horizon():
    with pytest.raises(ValueError, match="trace"):
        protocols.add_common_horizon(
            [{"summary": {"case": "case3", "controller": "A", "seed": 0, "steps": 3}, "trace": None}], 0.24)
    with pytest.raises(ValueError, match="horizon"):
        protocols.common_horizon_summary(_trace(3, np.zeros(3), [0, 0, 0, 0], [1] * 4), 4, 0.24)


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
    # Case III jobs keep their per-step trace (common horizon), Case I jobs do not
    assert all(j.trace for j in protocols.episode_jobs("case3", [c], range(2), 50))
    assert not any(j.trace for j in jobs)
    for field, kw in (("bound_m", {"bound_m": 0.0}), ("growth_ratio", {"growth_ratio": 0.5}),
                      ("growth_slack_m", {"growth_slack_m": -1.0}), ("tol_m", {"tol_m": 0.0}),
                      ("max_episode_steps", {"max_episode_steps": 1})):
        with pytest.raises(ValueError, match=field):
            HoverSearchJob(c, "ground", 0, GRID, **kw)


def test_hover_job_defaults_are_the_protocol_defaults():
    j = protocols.hover_jobs([ControllerSpec("mpc_cbf")], [0], surfaces=("ground",))[0]
    assert (j.tol_m, j.bound_m, j.growth_ratio, j.growth_slack_m, j.max_episode_steps) == (
        protocols.DEFAULT_HOVER_TOL_M, protocols.DEFAULT_HOVER_BOUND_M,
        protocols.DEFAULT_HOVER_GROWTH_RATIO, protocols.DEFAULT_HOVER_GROWTH_SLACK_M,
        protocols.DEFAULT_HOVER_STEPS)
    bare = HoverSearchJob(ControllerSpec("mpc_cbf"), "ground", 0, GRID)
    assert (bare.bound_m, bare.growth_ratio, bare.growth_slack_m) == (
        protocols.DEFAULT_HOVER_BOUND_M, protocols.DEFAULT_HOVER_GROWTH_RATIO,
        protocols.DEFAULT_HOVER_GROWTH_SLACK_M)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [(["--controllers", "mpc_cbf:osqp"], "solver"),
     (["--cases", "case2", "--hover-grid", "1.5,0.5"], "hover_clearance_m"),
     (["--controllers", "run=/nonexistent/run", "--cases", "case1"], "no run config"),
     (["--cases", "case2", "--hover-tols", "0,0.05"], "--hover-tols"),
     (["--cases", "case2", "--hover-tols", "a"], "--hover-tols")],
)
def test_cli_rejects_bad_input_before_running(argv, needle, capsys):
    from tunnelflight.eval.__main__ import main

    if needle == "no run config":  # without the learn extra, run=PATH is refused for that first
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            needle = "needs stable-baselines3, the learn extra"
    with pytest.raises(SystemExit) as exc:
        main(argv + ["--no-progress"])
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [(["--hover-bound", "0"], "--hover-bound"), (["--hover-growth-ratio", "0.5"], "--hover-growth-ratio"),
     (["--hover-growth-slack", "-0.1"], "--hover-growth-slack")],
)
def test_cli_rejects_bad_hover_rule(argv, needle):
    from tunnelflight.eval.__main__ import build_parser, config_from_args

    with pytest.raises(ValueError, match=needle):  # main() prints it as one line, exit 2
        config_from_args(build_parser().parse_args(["--cases", "case2", *argv]))


def test_cli_passes_the_hover_rule_to_the_jobs(monkeypatch):
    import tunnelflight.eval.__main__ as cli

    cfg = cli.config_from_args(cli.build_parser().parse_args(
        ["--quick", "--cases", "case2", "--hover-bound", "0.3", "--hover-growth-ratio", "2",
         "--hover-growth-slack", "0.01", "--hover-tols", "0.03,0.3"]))
    assert cfg.hover_tols_m == (0.03, 0.3)
    seen = []

    def fake_run_jobs(jobs, *args):
        seen.extend(jobs)
        raise RuntimeError("stop before flying")

    monkeypatch.setattr(cli, "run_jobs", fake_run_jobs)
    with pytest.raises(RuntimeError, match="stop before flying"):
        cli.evaluate(cfg)
    assert seen and all((j.bound_m, j.growth_ratio, j.growth_slack_m) == (0.3, 2.0, 0.01) for j in seen)


# ---- tables ---------------------------------------------------------------------------------
def _search(seed, stable_m, end="grid_end", end_m=float("nan")):
    levels = [0.6, 0.4, 0.2, 0.1]
    return {"case": "case2", "controller": "mpc_cbf", "surface": "ground", "seed": seed,
            "min_stable_clearance_m": stable_m, "min_stable_centre_distance_m": stable_m + 0.04,
            "min_tol_clearance_m": 0.4, "min_tol_centre_distance_m": 0.44,
            "search_end": end, "end_clearance_m": end_m, "all_stable": end == "grid_end",
            "levels_m": levels, "centre_distance_cmd_m": [g + 0.04 for g in levels],
            "stable": [g >= stable_m for g in levels], "excess_error_m": [0.0, 0.03, 0.08, 0.15]}


def _rows():
    rows = []
    for seed, (te, keep) in enumerate([(0.5, True), (0.6, True), (0.7, False)]):
        rows.append({"case": "case1", "controller": "mpc_cbf", "seed": seed, "steps": 1000,
                     "maintain_boundary": keep, "tracking_error_rms_m": te,
                     "tracking_error_projected_rms_m": te / 2,
                     "control_effort": 1.0, "control_smoothness": 0.1,
                     "largest_excursion_m": 0.0, "cost_rate": 0.0,
                     "solve_time_median_ms": 1.0, "intervention_rate": float("nan"),
                     "fallback_rate": 0.0})
    rows.append(_search(0, 0.2))
    rows.append(_search(1, 0.1, "collision", 0.06))
    return rows


def test_aggregate_mean_ci_and_shares():
    agg = tables.aggregate(_rows(), ["mpc_cbf"])
    te = agg[("case1", "tracking_error_rms_m")]["mpc_cbf"]
    assert te["mean"] == pytest.approx(0.6) and te["n"] == 3
    assert te["ci95"] == pytest.approx(4.302653 * 0.1 / math.sqrt(3), rel=1e-5)
    assert agg[("case1", "maintain_boundary")]["mpc_cbf"] == {"yes": 2, "n": 3}
    assert agg[("case1", "tracking_error_projected_rms_m")]["mpc_cbf"]["mean"] == pytest.approx(0.3)
    assert agg[("case2", "ground/min_stable_clearance_m")]["mpc_cbf"]["mean"] == pytest.approx(0.15)
    assert agg[("case2", "ground/min_stable_centre_distance_m")]["mpc_cbf"]["mean"] == pytest.approx(0.19)
    assert agg[("case2", "ground/search_end")]["mpc_cbf"]["n"] == 2


def test_markdown_table_has_ours_and_the_paper_where_it_has_a_value():
    agg = tables.aggregate(_rows(), ["mpc_cbf"])
    md = tables.markdown_table(agg, ["mpc_cbf"], hover_tol_m=0.05)
    lines = md.splitlines()
    assert lines[0].startswith("| task | metric | mpc_cbf | paper Naive MPC")

    def row(label):
        return next(line for line in lines if f"| {label} |" in line)

    # two seeds: the mean alone (intervals need tables.MIN_SEEDS_FOR_CI seeds)
    assert "| 0.600 |" in row("T_e, raw reference (m)") and "1.1625" in row("T_e, raw reference (m)")
    assert "0.51087" in row("T_e, raw reference (m)")
    projected = row("T_e, reference projected into the sphere (m)")
    assert "0.300" in projected and projected.endswith("|  |  |  |")  # no paper value
    # one seed left the sphere: the boundary is not maintained
    assert "no 2/3" in row("maintain boundary")
    assert "intervention" not in md  # no shielded controller, no row
    # Case II: the paper's value beside the centre distance only, not the envelope clearance
    centre = row("ground: stable hover, centre distance (m)")
    assert "0.190" in centre and "0.312" in centre
    envelope = row("ground: stable hover, envelope clearance (m)")
    assert "0.150" in envelope and "0.312" not in envelope and envelope.endswith("|  |  |  |")
    assert "0.440" in row("ground: within 5 cm, centre distance (m)")
    assert "collided 1/2 at 0.06 m; no contact 1/2 down to 0.1 m" in row("ground: search ended")


def test_search_end_text():
    one = {"n": 1, "ends": [["collision", 0.06, 0.02]]}
    assert tables._fmt_end(one) == "collided at 0.06 m"
    three = {"n": 3, "ends": [["collision", 0.06, 0.02], ["collision", 0.1, 0.02],
                              ["loss_of_control", 0.04, 0.02]]}
    assert tables._fmt_end(three) == "collided 2/3 at 0.06–0.1 m; lost control 1/3 at 0.04 m"
    assert tables._fmt_end({"n": 1, "ends": [["grid_end", float("nan"), 0.02]]}) == (
        "no contact down to 0.02 m")


def test_paper_columns_only_when_a_row_has_a_paper_value():
    rows = [{"case": "case1", "controller": "mpc_cbf", "seed": 0, "largest_excursion_m": 0.0}]
    md = tables.markdown_table(tables.aggregate(rows, ["mpc_cbf"]), ["mpc_cbf"])
    assert "paper" not in md and md.splitlines()[0] == "| task | metric | mpc_cbf |"


def test_case3_common_horizon_rows():
    rows = [{"case": "case3", "controller": c, "seed": 0, "steps": n, "collision": n < 1000,
             "tracking_error_rms_m": te, "common_horizon_steps": 290,
             "common_tracking_error_rms_m": cte, "common_min_clearance_m": 0.1}
            for c, n, te, cte in (("naive_mpc", 290, 0.14, 0.14), ("mpc_cbf", 1000, 0.22, 0.18))]
    md = tables.markdown_table(tables.aggregate(rows, ["naive_mpc", "mpc_cbf"]), ["naive_mpc", "mpc_cbf"])
    line = next(x for x in md.splitlines() if "| T_e, common horizon (m) |" in x)
    assert "| 0.140 | 0.180 |" in line
    assert "| 290 | 290 |" in next(x for x in md.splitlines() if "| common horizon (steps) |" in x)
    assert "1.38771" in next(x for x in md.splitlines() if "| T_e, whole episode (m) |" in x)


def test_sensitivity_table_from_the_walks():
    searches = [_search(0, 0.2), _search(1, 0.1, "collision", 0.06)]
    rows = tables.sensitivity(searches, (0.02, 0.05, 0.1, 0.2))
    # excess 0, 0.03, 0.08, 0.15 at 0.6, 0.4, 0.2, 0.1 (centre + 0.04); stable down to 0.2 / 0.1
    assert [r["tol_0.02"] for r in rows] == pytest.approx([0.64, 0.64])
    assert [r["tol_0.05"] for r in rows] == pytest.approx([0.44, 0.44])
    assert [r["tol_0.1"] for r in rows] == pytest.approx([0.24, 0.24])
    assert [r["tol_0.2"] for r in rows] == pytest.approx([0.24, 0.14])
    md = tables.sensitivity_table(rows, ["mpc_cbf"], (0.02, 0.05, 0.1, 0.2))
    assert md.splitlines()[0] == ("| controller | surface | stable hover | within 2 cm | within 5 cm "
                                  "| within 10 cm | within 20 cm |")
    assert md.splitlines()[2].startswith("| mpc_cbf | ground | 0.190 | ")


def test_csv_and_json_writers(tmp_path):
    rows = _rows()
    tables.write_csv(rows, tmp_path / "e.csv")
    text = (tmp_path / "e.csv").read_text().splitlines()
    assert len(text) == 1 + len(rows) and "min_stable_centre_distance_m" in text[0]
    assert not list(tmp_path.glob("*.tmp"))  # written through a temporary file
    tables.write_json({"x": rows, "a": np.arange(3)}, tmp_path / "e.json")
    import json

    back = json.loads((tmp_path / "e.json").read_text())
    assert back["x"][0]["intervention_rate"] is None  # NaN -> null, valid JSON
    assert back["a"] == [0, 1, 2]


# ---- the runner on short real episodes -------------------------------------------------------
def test_case1_reports_tracking_error_against_the_projected_reference():
    from tunnel_env.config import TunnelFlightConfig
    from tunnelflight.eval.metrics import project_into_ball_m
    from tunnelflight.eval.runner import run_episode

    (job,) = protocols.episode_jobs("case1", [ControllerSpec("naive_mpc")], [0], 60, record_seed=0)
    res = run_episode(job)
    s, a = res["summary"], res["arrays"]
    r = TunnelFlightConfig().sphere_radius_m
    proj = project_into_ball_m(a["ref_pos_m"], a["sphere_center_m"], r)
    assert np.all(np.linalg.norm(proj - a["sphere_center_m"], axis=1) <= r + 1e-9)
    want = np.sqrt(np.mean(np.sum((a["pos_m"] - proj) ** 2, axis=1)))
    assert s["tracking_error_projected_rms_m"] == pytest.approx(want)
    want_c = np.sqrt(np.mean(np.sum((a["pos_m"] - a["sphere_center_m"]) ** 2, axis=1)))
    assert s["tracking_error_center_rms_m"] == pytest.approx(want_c)
    # the reference leaves the sphere in 60 steps, so the projection moves it
    assert s["tracking_error_projected_rms_m"] != pytest.approx(s["tracking_error_rms_m"])
    assert res["trace"] is None  # Case I keeps no trace


def test_case3_keeps_the_trace_the_common_horizon_needs():
    from tunnelflight.eval.runner import TRACE_FIELDS, run_episode

    (job,) = protocols.episode_jobs("case3", [ControllerSpec("naive_mpc")], [0], 25)
    res = run_episode(job)
    assert set(res["trace"]) == set(TRACE_FIELDS)
    assert all(len(v) == res["summary"]["steps"] for v in res["trace"].values())
    full = protocols.common_horizon_summary(res["trace"], res["summary"]["steps"], 0.24)
    for key in ("tracking_error_rms_m", "control_effort", "control_smoothness", "min_clearance_m"):
        assert full[f"common_{key}"] == pytest.approx(res["summary"][key])  # the whole episode


@pytest.mark.parametrize(("surface", "offset_m"), [("ceiling", 0.04), ("sidewall", 0.2614)])
def test_hover_walk_on_real_episodes(surface, offset_m):
    from tunnelflight.eval.runner import run_hover_search

    grid = (0.6, 0.3, 0.1, 0.04)
    (job,) = protocols.hover_jobs([ControllerSpec("naive_mpc")], [0], surfaces=(surface,),
                                  grid_m=grid, max_episode_steps=40)
    out = run_hover_search(job)
    s, levels = out["summary"], out["levels"]
    n = len(levels)
    assert s["levels_m"] == list(grid[:n])
    # the commanded centre distance is the envelope clearance plus the half extent
    for lv in levels:
        assert lv["centre_distance_cmd_m"] == pytest.approx(lv["hover_clearance_m"] + offset_m, abs=1e-4)
    # the walk ends at the first contact, or at the grid's end without one
    contacts = [lv["contact"] for lv in levels]
    assert all(c is None for c in contacts[:-1])
    if s["search_end"] == "grid_end":
        assert n == len(grid) and contacts[-1] is None and math.isnan(s["end_clearance_m"])
    else:
        assert contacts[-1] == s["search_end"] and s["end_clearance_m"] == grid[n - 1]
    assert s["stable"] == [lv["stable"] for lv in levels]
    # the secondary rule is never below the primary
    if math.isfinite(s["min_tol_clearance_m"]):
        assert s["min_tol_clearance_m"] >= s["min_stable_clearance_m"]
    assert s["min_stable_centre_distance_m"] == pytest.approx(s["min_stable_clearance_m"] + offset_m,
                                                              abs=1e-4, nan_ok=True)


# ---- the README's main command, end to end ----------------------------------------------------
@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):  # about 100 s on two cores
    from tunnelflight.eval.__main__ import main

    out = tmp_path_factory.mktemp("quick")
    assert main(["--quick", "--out", str(out), "--no-progress", "--workers", "2"]) == 0
    import json

    return out, json.loads((out / "results.json").read_text())


def _cell(res, case, field, controller):
    return next(a for a in res["aggregate"]
                if a["case"] == case and a["field"] == field and a["controller"] == controller)


@pytest.mark.slow
def test_quick_writes_table_csv_json_and_figures(quick_run):
    out, res = quick_run
    table = (out / "table.md").read_text()
    assert table.startswith("<!-- python -m eval --quick")
    rows = ["maintain boundary", "T_e, raw reference (m)", "T_e, reference projected into the sphere (m)",
            "c_e", "c_s", "collision", "T_e, whole episode (m)", "T_e, common horizon (m)",
            "common horizon (steps)"]
    for surf in protocols.HOVER_SURFACES:
        rows += [f"{surf}: stable hover, centre distance (m)", f"{surf}: stable hover, envelope clearance (m)",
                 f"{surf}: within 5 cm, centre distance (m)", f"{surf}: search ended"]
    for row in rows:
        assert f"| {row} |" in table, row
    assert "Case II sensitivity" in table and "| within 20 cm |" in table
    assert len(res["case2_sensitivity"]) == 9 and (out / "case2_sensitivity.csv").exists()
    for ctrl in ("naive_mpc", "mpc_hc", "mpc_cbf", "ppo", "ppo+shield", "ppo_shield", "ppo_lag"):
        assert f" {ctrl} " in table.splitlines()[1]
    # (3 MPCs + 4 shipped learned rows) x 2 seeds x (Case I + Case III); 3 MPCs x 3 surfaces x 1 seed
    assert len(res["episodes"]) == 28 and len(res["case2_searches"]) == 9
    for name in ("case1_3d", "case1_position", "case3_position", "case2_min_distance"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000
    # every recorded metric is a real number where it must be
    for ep in res["episodes"]:
        assert ep["steps"] >= 1 and ep["tracking_error_rms_m"] >= 0 and ep["control_effort"] >= 0
        assert ep["collision"] == (ep["termination"] == "collision")
        if ep["case"] == "case1":
            assert ep["tracking_error_projected_rms_m"] >= 0
    # Case III: per seed, everyone is cut at the shortest episode of that seed
    for seed in (0, 1):
        eps = [e for e in res["episodes"] if e["case"] == "case3" and e["seed"] == seed]
        h = min(e["steps"] for e in eps)
        assert all(e["common_horizon_steps"] == h for e in eps)
    for s in res["case2_searches"]:
        assert s["search_end"] in ("grid_end", "collision", "loss_of_control", "left_tunnel")


@pytest.mark.slow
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
@pytest.mark.slow
def test_learned_run_dir_with_shield(tmp_path):
    pytest.importorskip("stable_baselines3")
    from tunnelflight.eval.backends import run_jobs
    from tunnelflight.train.__main__ import main as train_main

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


def test_intervals_only_over_enough_seeds_and_quick_has_the_learned_rows():
    from tunnelflight.eval.__main__ import build_parser, config_from_args
    from tunnelflight.eval.tables import MIN_SEEDS_FOR_CI, _fmt_num

    few = {"mean": 0.5, "ci95": 3.0, "n": MIN_SEEDS_FOR_CI - 1}
    many = {"mean": 0.5, "ci95": 0.1, "n": MIN_SEEDS_FOR_CI}
    assert _fmt_num(few, 3) == "0.500"
    assert _fmt_num(many, 3) == "0.500 ± 0.100"
    cfg = config_from_args(build_parser().parse_args(["--quick"]))
    assert cfg.learned and cfg.seeds == 2
    assert not config_from_args(build_parser().parse_args(["--quick", "--no-learned"])).learned
