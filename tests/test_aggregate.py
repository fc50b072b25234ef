"""Learned rows over training seeds: IQM and stratified-bootstrap CI (rliable), the score
matrix, and ``python -m eval.aggregate`` on runs built from a shipped policy."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rliable")

from tunnelflight.eval.aggregate import (  # noqa: E402
    aggregate_rows,
    expand_run_dirs,
    iqm,
    iqm_ci,
    main,
    score_matrix,
)

SHIPPED = Path(__file__).resolve().parents[1] / "train" / "policies" / "bounding_none"


def test_iqm_is_the_25_percent_trimmed_mean():
    from scipy.stats import trim_mean

    x = np.arange(40.0).reshape(5, 8) ** 1.5
    assert iqm(x) == pytest.approx(trim_mean(x.ravel(), 0.25))
    # 8 values: the middle four (3, 4, 5, 6) -> 4.5; outliers do not move it
    assert iqm(np.array([[0.0, 1e6, 3.0, 4.0], [5.0, 6.0, 7.0, -1e6]])) == pytest.approx(4.5)


def test_stratified_bootstrap_ci_reflects_training_seed_spread():
    rng = np.random.default_rng(0)
    same = np.tile(rng.normal(size=(1, 10)), (5, 1))  # 5 training seeds that behave alike
    point, lo, hi = iqm_ci(same, reps=500)
    # Resampling training seeds within each evaluation seed changes nothing.
    assert lo == pytest.approx(point) and hi == pytest.approx(point)
    spread = same + np.arange(5.0)[:, None]  # seeds differ by a constant offset each
    point, lo, hi = iqm_ci(spread, reps=500)
    assert lo < point < hi and hi - lo > 1.0
    assert iqm_ci(spread, reps=500, seed=0) == iqm_ci(spread, reps=500, seed=0)  # reproducible
    with pytest.raises(ValueError, match=r"training seeds >= 2"):
        iqm_ci(np.ones((1, 4)))
    with pytest.raises(ValueError, match="finite"):
        iqm_ci(np.array([[1.0, np.nan], [1.0, 2.0]]))


def _rows(train_seeds, eval_seeds, f=lambda t, e: 10 * t + e, **extra):
    return [{"case": "case1", "label": "ppo", "train_seed": t, "seed": e, "return": f(t, e),
             "maintain_boundary": bool(e % 2), "intervention_rate": float("nan"), **extra}
            for t in train_seeds for e in eval_seeds]


def test_score_matrix_and_aggregate_rows():
    m, train, evals = score_matrix(_rows([2, 0, 1], [5, 3]), "return")
    assert train == [0, 1, 2] and evals == [3, 5]
    np.testing.assert_array_equal(m, [[3, 5], [13, 15], [23, 25]])
    with pytest.raises(ValueError, match=r"no episode for \(training seed, evaluation seed\) \[\(1, 5\)\]"):
        score_matrix([r for r in _rows([0, 1], [3, 5]) if (r["train_seed"], r["seed"]) != (1, 5)], "return")
    with pytest.raises(ValueError, match="two rows for training seed 0"):
        score_matrix(_rows([0, 1], [3]) + _rows([0], [3]), "return")
    agg = aggregate_rows(_rows([0, 1, 2], [0, 1, 2, 3]), reps=200)
    by_field = {a["field"]: a for a in agg}
    assert "intervention_rate" not in by_field  # NaN without a shield: not aggregated
    assert by_field["maintain_boundary"]["iqm"] == pytest.approx(0.5)  # booleans as a rate
    assert by_field["return"]["n_train_seeds"] == 3 and by_field["return"]["n_eval_seeds"] == 4
    assert by_field["return"]["seed_means_min"] == 1.5 and by_field["return"]["seed_means_max"] == 21.5


@pytest.fixture
def sweep(tmp_path):
    """Two "training seeds" (the shipped model under two seeds): enough for the pipeline."""
    if not (SHIPPED / "config.json").is_file():
        pytest.skip("no shipped bounding_none policy")
    root = tmp_path / "bounding_ppo"
    for s in (0, 1):
        d = root / f"seed_{s}"
        shutil.copytree(SHIPPED, d)
        cfg = json.loads((d / "config.json").read_text())
        cfg["seed"] = s
        (d / "config.json").write_text(json.dumps(cfg))
    return root


@pytest.mark.slow
def test_cli_evaluates_each_training_seed_and_writes_both_csvs(sweep, tmp_path, capsys):
    assert expand_run_dirs([sweep]) == [sweep / "seed_0", sweep / "seed_1"]
    out = tmp_path / "out"
    assert main([str(sweep), "--seeds", "2", "--seed-start", "4", "--steps", "15", "--backend", "serial",
                 "--reps", "200", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| case1 | bounding_ppo | return |" in printed
    with open(out / "learned_episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["train_seed"], r["seed"]) for r in rows) == [("0", "4"), ("0", "5"), ("1", "4"), ("1", "5")]
    assert {r["case"] for r in rows} == {"case1"} and all(r["steps"] == "15" for r in rows)
    with open(out / "learned_aggregate.csv") as f:
        agg = {r["field"]: r for r in csv.DictReader(f)}
    assert {"return", "tracking_error_rms_m", "maintain_boundary"} <= set(agg)
    # Same model under both seeds: per evaluation seed the two runs fly the same episode.
    ret = agg["return"]
    assert float(ret["ci95_low"]) <= float(ret["iqm"]) <= float(ret["ci95_high"])
    assert ret["n_train_seeds"] == "2" and ret["n_eval_seeds"] == "2"


def test_cli_errors_name_the_problem(sweep, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main([str(sweep / "seed_0"), "--backend", "serial"])
    assert "needs >= 2 runs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(tmp_path / "nowhere"), str(sweep)])
    assert "neither a run" in capsys.readouterr().err
    d = sweep / "seed_1" / "config.json"
    cfg = json.loads(d.read_text())
    cfg["seed"] = 0
    d.write_text(json.dumps(cfg))
    with pytest.raises(SystemExit):
        main([str(sweep), "--steps", "5", "--seeds", "1", "--backend", "serial"])
    assert "same training seed 0" in capsys.readouterr().err
