"""``eval`` scores any policy: objects and callables (``eval.evaluate``), ``module:attr``
specs, rl-zoo3 folders and plain SB3 zips; its command fails safely and runs the MPC rows
without the ``learn`` extra."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest

import tunnelflight.eval as tf_eval
from tunnelflight.eval.runner import TIMING_FIELDS

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--cases", "case1", "--seeds", "1", "--steps", "10", "--no-progress", "--backend", "serial",
         "--no-figures"]


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS + ("controller",)} for r in rows]


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b))


def _assert_rows_equal(x, y):
    assert len(x) == len(y)
    for r, s in zip(_strip(x), _strip(y), strict=True):
        assert r.keys() == s.keys()
        assert all(_same(r[k], s[k]) for k in r), [k for k in r if not _same(r[k], s[k])]


def _one_line_error(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


# ---- eval.evaluate on objects -------------------------------------------------------------
class Hover:
    """Full thrust up, nothing else (an SB3-style object that counts its resets)."""

    def __init__(self):
        self.resets = 0

    def reset(self):
        self.resets += 1

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.array([0.0, 0.0, 0.3, 0.0], dtype=np.float32), state


def test_evaluate_callable_and_predict_object_agree():
    obj = Hover()
    rows = tf_eval.evaluate(obj, cases=("case1", "case3"), seeds=[0, 1], steps=15, label="hover")
    assert [(r["case"], r["seed"]) for r in rows] == [("case1", 0), ("case1", 1), ("case3", 0), ("case3", 1)]
    assert all(r["controller"] == "hover" and r["steps"] >= 1 for r in rows)
    assert obj.resets == 4  # reset at every episode start
    same = tf_eval.evaluate(lambda obs: np.array([0.0, 0.0, 0.3, 0.0]), cases=("case1", "case3"),
                            seeds=2, steps=15)
    assert {r["controller"] for r in same} == {"policy"}
    _assert_rows_equal(rows, same)


def test_evaluate_object_equals_the_builtin_controller():
    """An MPC handed over as an object scores exactly what its built-in name scores."""
    from tunnel_env.config import TunnelFlightConfig
    from tunnelflight import baselines

    mpc = baselines.make_policy("mpc_cbf", TunnelFlightConfig.from_kwargs(task="bounding", randomize=False))
    mine = tf_eval.evaluate(mpc, cases=("case1",), seeds=2, steps=20, label="mine")
    builtin = tf_eval.evaluate("mpc_cbf", cases=("case1",), seeds=2, steps=20)
    assert builtin[0]["controller"] == "mpc_cbf" and mine[0]["controller"] == "mine"
    _assert_rows_equal(mine, builtin)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [({"cases": ("case4",)}, "cases must be"), ({"seeds": 0}, "seeds must be >= 1"),
     ({"steps": 0}, "steps must be an int >= 1"), ({"backend": "gpu"}, "backend must be one of")],
)
def test_evaluate_rejects_bad_arguments(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        tf_eval.evaluate(Hover(), **kwargs)
    with pytest.raises(TypeError, match="needs a predict"):
        tf_eval.evaluate(42, cases=("case1",), seeds=1)
    with pytest.raises(TypeError, match="pass an instance"):
        tf_eval.evaluate(Hover, cases=("case1",), seeds=1)


# ---- module:attr on the command line ----------------------------------------------------------
@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "my_tf_policies.py").write_text(textwrap.dedent("""
        import numpy as np

        class Up:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                return np.array([0.0, 0.0, 0.3, 0.0], dtype=np.float32), state

        policy = Up()                                    # an object
        def make():                                      # a zero-argument factory
            return Up()
        def act(obs):                                    # a callable obs -> action
            return np.array([0.0, 0.0, 0.3, 0.0])
        not_a_policy = 3
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_module_attr_specs_on_the_command_line(user_module, tmp_path, capsys):
    from tunnelflight.eval.__main__ import main

    out = tmp_path / "out"
    ctrls = "my_tf_policies:policy,my_tf_policies:make,my_tf_policies:act,my_tf_policies:Up"
    assert main(SHORT + ["--controllers", ctrls, "--out", str(out)]) == 0
    header = (out / "table.md").read_text().splitlines()[1]
    for c in ctrls.split(","):
        assert f" {c} " in header
    import json

    eps = json.loads((out / "results.json").read_text())["episodes"]
    assert sorted(e["controller"] for e in eps) == sorted(ctrls.split(","))
    _assert_rows_equal(eps[:1], eps[1:2])
    _assert_rows_equal(eps[:1], eps[2:3])
    _assert_rows_equal(eps[:1], eps[3:4])  # a class is a factory
    # and in Python, by the same string
    rows = tf_eval.evaluate("my_tf_policies:act", cases=("case1",), seeds=1, steps=10)
    assert rows[0]["controller"] == "my_tf_policies:act"


@pytest.mark.parametrize(
    ("ctrl", "needle"),
    [("my_tf_policies:nope", "has no attribute 'nope'"),
     ("no_such_module_xyz:policy", "cannot import module 'no_such_module_xyz'"),
     ("my_tf_policies:not_a_policy", "is neither a policy")],
)
def test_module_attr_errors_are_one_line(ctrl, needle, user_module, capsys):
    from tunnelflight.eval.__main__ import main

    with pytest.raises(SystemExit) as exc:
        main(SHORT + ["--controllers", ctrl])
    assert exc.value.code == 2
    assert needle in _one_line_error(capsys.readouterr().err)


# ---- command-line errors before any work ------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "needle"),
    [(["--controllers", ","], "--controllers names nothing"),
     (["--controllers", " "], "--controllers names nothing"),
     (["--cases", ","], "--cases names nothing"),
     (["--cases", "case9"], "--cases must be among"),
     (["--seeds", "0"], "--seeds must be >= 1")],
)
def test_cli_errors_are_one_line(argv, needle, capsys, monkeypatch):
    import tunnelflight.eval.__main__ as cli

    monkeypatch.setattr(cli, "evaluate", lambda cfg: pytest.fail("the evaluation ran"))
    with pytest.raises(SystemExit) as exc:
        cli.main(argv + ["--no-progress"])
    assert exc.value.code == 2
    assert needle in _one_line_error(capsys.readouterr().err)


def test_unwritable_out_fails_before_the_evaluation(tmp_path, capsys, monkeypatch):
    import tunnelflight.eval.__main__ as cli

    (tmp_path / "file").write_text("")
    monkeypatch.setattr(cli, "evaluate", lambda cfg: pytest.fail("the evaluation ran"))
    with pytest.raises(SystemExit) as exc:
        cli.main(SHORT + ["--controllers", "naive_mpc", "--out", str(tmp_path / "file" / "out")])
    assert exc.value.code == 2
    assert "--out" in _one_line_error(capsys.readouterr().err)


def test_help_points_to_installed_docs():
    from tunnelflight.eval.__main__ import build_parser

    text = build_parser().format_help()
    assert "docs/" not in text and "python -m pydoc tunnelflight.eval.protocols" in text


# ---- files from other tools: rl-zoo3 folders and plain SB3 zips ------------------------------
def _sb3_model(task: str = "proximity"):
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import tunnel_env  # noqa: F401

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("TunnelFlight-v1", task=task)]))
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(30):
        venv.step(rng.uniform(-0.2, 0.2, size=(1, 4)).astype(np.float32))
    return PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0, device="cpu"), venv


def _zoo_folder(root: Path, shield: bool) -> Path:
    """The layout ``python -m rl_zoo3.train`` writes (YAML with its OrderedDict tags)."""
    import yaml

    model, venv = _sb3_model()
    run = root / "ppo" / "TunnelFlight-v1_1"
    (run / "TunnelFlight-v1").mkdir(parents=True)
    model.save(run / "TunnelFlight-v1.zip")
    venv.save(str(run / "TunnelFlight-v1" / "vecnormalize.pkl"))
    args = OrderedDict([("algo", "ppo"), ("env", "TunnelFlight-v1"),
                        ("env_kwargs", {"task": "proximity", "randomize": True}), ("seed", 0)])
    config = OrderedDict([("normalize", True), ("policy", "MlpPolicy")])
    if shield:
        config["env_wrapper"] = "tunnel_env.shield.CBFShield"
    (run / "TunnelFlight-v1" / "args.yml").write_text(yaml.dump(args))
    (run / "TunnelFlight-v1" / "config.yml").write_text(yaml.dump(config))
    assert "python/object/apply:collections.OrderedDict" in (run / "TunnelFlight-v1" / "args.yml").read_text()
    return run, model, venv


@pytest.mark.slow
def test_rl_zoo3_folder_needs_trust_for_its_pickle_then_scores(tmp_path, capsys):
    from tunnelflight.eval.__main__ import main

    run, model, venv = _zoo_folder(tmp_path, shield=True)
    argv = ["--controllers", f"run={run}", "--cases", "case3", "--seeds", "1", "--steps", "10",
            "--no-progress", "--backend", "serial", "--no-figures", "--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "pass --trust-pickle" in _one_line_error(capsys.readouterr().err)
    rows = tf_eval.evaluate(f"run={run}", cases=("case3",), seeds=1, steps=10, trust_pickle=True)
    assert rows[0]["task"] == "proximity" and rows[0]["shield"] is True  # config.yml's wrapper
    # its actions are the model's on normalised observations
    from tunnelflight.eval.policies import load_files
    from tunnelflight.eval.specs import ControllerSpec

    loaded = load_files(ControllerSpec.parse(f"run={run}", trust_pickle=True), "proximity")
    obs = np.asarray(venv.get_original_obs(), dtype=np.float32)
    np.testing.assert_array_equal(loaded.policy.predict(obs)[0],
                                  model.predict(venv.normalize_obs(obs), deterministic=True)[0])
    # a run trained for proximity is not flown in Case I
    assert tf_eval.evaluate(f"run={run}", cases=("case1", "case3"), seeds=1, steps=5,
                            trust_pickle=True)[0]["case"] == "case3"
    # converted once to data, it needs no trust
    from tunnelflight.train.convert import main as convert_main

    assert convert_main([str(run / "TunnelFlight-v1" / "vecnormalize.pkl"), "--trust-pickle"]) == 0
    capsys.readouterr()
    assert main(argv) == 0
    assert f"run={run}" in capsys.readouterr().out
    again = tf_eval.evaluate(f"run={run}", cases=("case3",), seeds=1, steps=10)
    _assert_rows_equal(rows, again)


def test_plain_sb3_zip_scores_on_any_case(tmp_path):
    model, venv = _sb3_model()
    model.save(tmp_path / "mine.zip")
    rows = tf_eval.evaluate(f"run={tmp_path / 'mine.zip'}", cases=("case1", "case3"), seeds=1, steps=5)
    assert [r["case"] for r in rows] == ["case1", "case3"]  # no task recorded: flies both
    venv.save(str(tmp_path / "vecnormalize.pkl"))  # statistics beside it: a pickle
    from tunnelflight.eval.policies import PolicyLoadError

    with pytest.raises(PolicyLoadError, match="trust_pickle"):
        tf_eval.evaluate(f"run={tmp_path / 'mine.zip'}", cases=("case1",), seeds=1, steps=5)
    assert tf_eval.evaluate(f"run={tmp_path / 'mine.zip'}", cases=("case1",), seeds=1, steps=5,
                            trust_pickle=True)[0]["steps"] >= 1


def test_plain_zip_with_a_pickled_payload_is_refused_unrun(tmp_path):
    import base64
    import io
    import json
    import pickle
    import zipfile

    model, _ = _sb3_model()
    buf = io.BytesIO()
    model.save(buf)
    marker = tmp_path / "marker"

    class Payload:
        def __reduce__(self):
            return (exec, (f"open({str(marker)!r}, 'w').write('pwned')",))

    blob = base64.b64encode(pickle.dumps(Payload())).decode()
    with zipfile.ZipFile(io.BytesIO(buf.getvalue())) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    data = json.loads(entries["data"])
    data["policy_class"][":serialized:"] = blob       # replaced: never read
    data["surprise"] = {":type:": "x", ":serialized:": blob}  # unknown: refused
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(tmp_path / "evil.zip", "w") as z:
        for n, b in entries.items():
            z.writestr(n, b)
    from tunnelflight.eval.policies import PolicyLoadError

    with pytest.raises(PolicyLoadError, match="'surprise'.*stored as a pickle"):
        tf_eval.evaluate(f"run={tmp_path / 'evil.zip'}", cases=("case1",), seeds=1, steps=5)
    assert not marker.exists()


# ---- without the learn extra -----------------------------------------------------------------
@pytest.mark.slow
def test_eval_without_the_learn_extra_runs_the_mpc_rows(tmp_path):
    fake = tmp_path / "fake_site" / "stable_baselines3"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('No module named stable_baselines3 (simulated)')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(fake.parent), str(ROOT)])}
    cmd = [sys.executable, "-m", "tunnelflight.eval", "--cases", "case1", "--seeds", "1", "--steps", "10",
           "--no-progress", "--workers", "1", "--no-figures", "--out", str(tmp_path / "out")]
    out = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert ("skipped: ppo, ppo+shield, ppo_shield, ppo_lag (the shipped learned policies need "
            "stable-baselines3, the learn extra: pip install 'tunnelflight[learn]')") in out.stdout
    header = (tmp_path / "out" / "table.md").read_text().splitlines()[1]
    assert " mpc_cbf " in header and " ppo " not in header
    out = subprocess.run(cmd[:3] + ["--controllers", "ppo"] + cmd[3:], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2
    assert "controller 'ppo' needs stable-baselines3" in _one_line_error(out.stderr)


@pytest.mark.parametrize(
    ("edit", "needle"),
    [(lambda m: m.write_text("{not json"), "checkpoint meta is corrupt"),
     (lambda m: m.write_text('{"files": {"model.zip": "00"}}'), "'num_timesteps' must be an int"),
     (lambda m: m.write_text("[]"), "must be a JSON object")],
)
def test_malformed_run_folder_is_one_line_before_any_job(edit, needle, tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    import shutil

    from tunnelflight.eval.__main__ import main
    from tunnelflight.train.shipped import policy_dir

    run = tmp_path / "run"
    shutil.copytree(policy_dir("bounding_none"), run)
    edit(run / "meta.json")
    with pytest.raises(SystemExit) as exc:
        main(SHORT + ["--controllers", f"run={run}"])
    assert exc.value.code == 2
    assert needle in _one_line_error(capsys.readouterr().err)
