"""``python -m train`` fails safely: one-line errors naming the option, nothing written on a
failed start, failed-start folders taken over, shipped files by name from any directory,
and a clear message without the ``learn`` extra."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FAST = [
    "--env-id", "Pendulum-v1", "--n-envs", "2", "--n-steps", "256", "--batch-size", "128",
    "--n-epochs", "1", "--eval-freq", "512", "--checkpoint-freq", "512",
    "--n-eval-episodes", "1", "--progress-bar", "false",
]


def _env(*first: Path) -> dict:
    """Subprocess environment importing this checkout (after ``first``), from any cwd."""
    paths = [str(p) for p in first] + [str(ROOT)]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


def _one_line_error(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    assert len(lines) == 1, text
    assert lines[0].startswith("error: ") and "Traceback" not in text
    return lines[0]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [(["--env-id", "Foo-v0"], "--env-id 'Foo-v0' is not a registered Gymnasium id"),
     (["--device", "bogus"], "--device must be a torch device such as cpu"),
     (["--env-kwargs", '{"task": "proximity"}', "--task", "bounding"], "--env-kwargs must not set 'task'"),
     (["--env-kwargs", '{"randomize": false}'], "--env-kwargs must not set 'randomize'"),
     (["--env-kwargs", '{"wind_stdd": 1.0}'], "--env-kwargs {'wind_stdd': 1.0} cannot build TunnelFlight-v1"),
     (["--n-envs", "1000"], r"--n-envs must be an int in [1, 256]")],
)
def test_start_errors_are_one_line_and_write_nothing(argv, needle, tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from tunnelflight.train.__main__ import main

    run = tmp_path / "run"
    assert main(argv + ["--run-dir", str(run), "--progress-bar", "false"]) == 2
    assert needle in _one_line_error(capsys.readouterr().err)
    assert not run.exists()  # a failed start leaves nothing behind


def test_unwritable_run_dir_is_one_line(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from tunnelflight.train.__main__ import main

    (tmp_path / "file").write_text("")
    assert main(FAST + ["--run-dir", str(tmp_path / "file" / "run")]) == 2
    assert "--run-dir" in _one_line_error(capsys.readouterr().err)
    if os.geteuid() != 0:  # root writes through permission bits
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert main(FAST + ["--run-dir", str(locked / "run")]) == 2
        assert "not a writable folder" in _one_line_error(capsys.readouterr().err)


def test_failed_start_folder_is_taken_over_and_malformed_files_refuse_resume(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from tunnelflight.train import run_dir as rd
    from tunnelflight.train.__main__ import main

    run = tmp_path / "run"
    run.mkdir()
    # what an earlier version left after a start that failed: config.json alone
    (run / "config.json").write_text(json.dumps({"env_id": "Pendulum-v1", "seed": 9}))
    assert main(["--run-dir", str(run), "--resume"]) == 2
    assert "no complete checkpoint" in _one_line_error(capsys.readouterr().err)
    assert main(FAST + ["--total-timesteps", "512", "--run-dir", str(run)]) == 0
    assert "start that failed" in capsys.readouterr().err
    assert json.loads((run / "config.json").read_text())["seed"] == 0  # the new run's
    # a real run is never taken over
    assert main(FAST + ["--total-timesteps", "512", "--run-dir", str(run)]) == 2
    assert "pass --resume" in _one_line_error(capsys.readouterr().err)

    good = (run / rd.EVALUATIONS).read_text()
    (run / rd.EVALUATIONS).write_text(json.dumps({"num_timesteps": 512}))
    assert main(["--run-dir", str(run), "--resume", "--total-timesteps", "1024"]) == 2
    assert "evaluations.json must be a JSON list" in _one_line_error(capsys.readouterr().err)
    (run / rd.EVALUATIONS).write_text(json.dumps([{"step": 512}]))
    assert main(["--run-dir", str(run), "--resume", "--total-timesteps", "1024"]) == 2
    assert "entry 0 needs an int 'num_timesteps'" in _one_line_error(capsys.readouterr().err)
    (run / rd.EVALUATIONS).write_text(good)

    meta_path = rd.latest_checkpoint(run) / rd.META
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({k: v for k, v in meta.items() if k != "num_timesteps"}))
    assert main(["--run-dir", str(run), "--resume", "--total-timesteps", "1024"]) == 2
    assert "'num_timesteps' must be an int >= 0" in _one_line_error(capsys.readouterr().err)
    meta_path.write_text(json.dumps(dict(meta, files=["model.zip"])))
    assert main(["--run-dir", str(run), "--resume", "--total-timesteps", "1024"]) == 2
    assert "'files' must map file names" in _one_line_error(capsys.readouterr().err)
    (run / "config.json").write_text("[1, 2]")
    assert main(["--run-dir", str(run), "--resume"]) == 2
    assert "run config" in _one_line_error(capsys.readouterr().err)


@pytest.mark.slow
def test_shipped_files_by_name_from_any_directory(tmp_path):
    """From a folder outside the repository: list and load the shipped policies by name,
    and find the rl-zoo3 hyperparameter files (the commands docs/training.md gives)."""
    out = subprocess.run([sys.executable, "-m", "tunnelflight.train", "--print-hyperparams", "ppo_shield"],
                         cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    path = Path(out.stdout.strip())
    assert path.is_absolute() and path.name == "ppo_shield.yml" and "TunnelFlight-v1:" in path.read_text()
    out = subprocess.run([sys.executable, "-m", "tunnelflight.train", "--list-policies"], cwd=tmp_path, env=_env(),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "bounding_none\ttask=bounding\tshield=none" in out.stdout
    pytest.importorskip("stable_baselines3")
    code = ("import tunnelflight.train as train, numpy as np; names = train.list_policies(); print(names); "
            "p = train.load_policy('bounding_none'); env = p.make_env(); obs, _ = env.reset(seed=0); "
            "a, _ = p.predict(obs); print(p.config.task, a.shape)")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(), capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "'proximity_shield_train'" in out.stdout and "bounding (4,)" in out.stdout


def test_name_lookup_rules(tmp_path):
    from tunnelflight.train import list_policies
    from tunnelflight.train.policy import resolve_run_dir
    from tunnelflight.train.shipped import hyperparams_path, policy_dir

    assert len(list_policies()) == 8
    assert resolve_run_dir("bounding_none") == policy_dir("bounding_none")
    assert resolve_run_dir("./bounding_none") == Path("./bounding_none")  # a path stays a path
    assert resolve_run_dir(Path("bounding_none")) == Path("bounding_none")
    with pytest.raises(KeyError, match="shipped: \\['bounding_none'"):
        policy_dir("nope")
    assert hyperparams_path("ppo.yml") == hyperparams_path("ppo")


def _no_learn_extra(tmp_path: Path) -> Path:
    """A folder whose ``stable_baselines3`` fails to import, as without the learn extra."""
    fake = tmp_path / "fake_site" / "stable_baselines3"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('No module named stable_baselines3 (simulated)')\n")
    return fake.parent


def test_train_without_the_learn_extra_says_which_to_install(tmp_path):
    env = _env(_no_learn_extra(tmp_path))
    run = [sys.executable, "-m", "tunnelflight.train"]
    out = subprocess.run(run + ["--run-dir", str(tmp_path / "r")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "pip install 'tunnelflight[learn]'" in _one_line_error(out.stderr)
    out = subprocess.run(run + ["--help"], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and "tunnelflight[learn]" in out.stdout
    out = subprocess.run(run + ["--list-policies"], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0 and "bounding_none" in out.stdout
