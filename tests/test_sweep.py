"""Seed sweeps (``python -m train --seeds ...``): parsing, parallel local runs, skip and
resume on a second call, refusal of a folder of another configuration, the Ray backend."""

from __future__ import annotations

import json
import shutil

import pytest

pytest.importorskip("stable_baselines3")

from tunnelflight.train import run_dir as rd  # noqa: E402
from tunnelflight.train.__main__ import main  # noqa: E402
from tunnelflight.train.config import TrainConfig  # noqa: E402
from tunnelflight.train.sweep import (  # noqa: E402
    SeedJob,
    parse_seeds,
    seed_run_dir,
    seed_state,
    sweep_jobs,
    train_seed,
)

FAST = ["--env-id", "Pendulum-v1", "--n-envs", "2", "--n-steps", "128", "--batch-size", "128",
        "--n-epochs", "1", "--eval-freq", "512", "--checkpoint-freq", "256",
        "--n-eval-episodes", "1", "--total-timesteps", "512"]


def test_parse_seeds():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("3,1, 5") == [1, 3, 5]
    assert parse_seeds("0-2,7,1") == [0, 1, 2, 7]
    for bad, match in (("4-0", "runs backwards"), ("a", "not a seed or range"), ("1,,2", "not a seed")):
        with pytest.raises(ValueError, match=match):
            parse_seeds(bad)


def _seed_lines(out: str) -> list[tuple[int, str]]:
    """(seed, action) of the sweep's one-line-per-seed reports, in the order printed."""
    rows = (json.loads(line) for line in out.splitlines() if line.startswith('{"seed"'))
    return [(r["seed"], r["action"]) for r in rows]


@pytest.mark.slow
def test_sweep_trains_each_seed_skips_finished_and_resumes_unfinished(tmp_path, capsys):
    root = tmp_path / "sweep"
    assert main(FAST + ["--seeds", "0-1", "--workers", "1", "--run-dir", str(root)]) == 0
    assert _seed_lines(capsys.readouterr().out) == [(0, "new"), (1, "new")]
    for s in (0, 1):
        d = seed_run_dir(root, s)
        assert json.loads((d / "config.json").read_text())["seed"] == s
        assert json.loads((d / "summary.json").read_text())["num_timesteps"] == 512
    # Different seeds, different policies.
    assert (seed_run_dir(root, 0) / "model.zip").read_bytes() != (seed_run_dir(root, 1) / "model.zip").read_bytes()

    # Seed 1 "crashed" after its 256 checkpoint; seed 0 is done. Rerunning the command
    # with one more seed skips 0, resumes 1 from its checkpoint and starts 2.
    d1 = seed_run_dir(root, 1)
    shutil.rmtree(rd.checkpoint_dir(d1, 512))
    (d1 / "summary.json").unlink()
    assert main(FAST + ["--seeds", "0-2", "--workers", "1", "--run-dir", str(root)]) == 0
    assert _seed_lines(capsys.readouterr().out) == [(0, "finished"), (1, "resume"), (2, "new")]
    summary = json.loads((d1 / "summary.json").read_text())
    assert summary["resumed_from_step"] == 256 and summary["num_timesteps"] == 512


@pytest.mark.slow
def test_sweep_runs_seeds_in_parallel_processes(tmp_path, capsys):
    root = tmp_path / "sweep"
    assert main(FAST + ["--seeds", "3-4", "--workers", "2", "--run-dir", str(root)]) == 0
    assert sorted(_seed_lines(capsys.readouterr().out)) == [(3, "new"), (4, "new")]
    for s in (3, 4):
        assert json.loads((seed_run_dir(root, s) / "summary.json").read_text())["num_timesteps"] == 512


def test_sweep_refuses_a_folder_of_another_configuration(tmp_path, capsys):
    root = tmp_path / "sweep"
    cfg = TrainConfig(env_id="Pendulum-v1", total_timesteps=512, n_envs=2, n_steps=128, batch_size=128)
    d = seed_run_dir(root, 0)
    d.mkdir(parents=True)
    rd.atomic_write_text(d / "config.json", cfg.replace(seed=0, learning_rate=1e-3).to_json())
    with pytest.raises(ValueError, match=r"holds a run with other settings \(\['learning_rate'\]"):
        seed_state(cfg.replace(seed=0), d)
    assert main(FAST + ["--seeds", "0-1", "--run-dir", str(root)]) == 2
    assert "other settings" in capsys.readouterr().err
    assert not seed_run_dir(root, 1).exists()  # checked before any training started


def test_sweep_arguments_are_checked(capsys):
    assert main(FAST + ["--seeds", "0-1", "--seed", "3", "--run-dir", "x"]) == 2
    assert "drop --resume and --seed" in capsys.readouterr().err
    assert main(FAST + ["--workers", "2", "--run-dir", "x"]) == 2
    assert "give --seeds" in capsys.readouterr().err
    assert main(FAST + ["--seeds", "0", "--address", "auto", "--run-dir", "x"]) == 2
    assert "--address applies to --backend ray only" in capsys.readouterr().err


def test_a_failing_seed_is_reported_not_raised(tmp_path):
    job = SeedJob(TrainConfig(env_id="NoSuchEnv-v0").to_json(), str(tmp_path / "s"))
    out = train_seed(job)
    assert out["seed"] == 0 and "error" in out and "NoSuchEnv" in out["error"]


@pytest.mark.slow
def test_ray_backend_runs_the_sweep_on_a_local_ray_instance(tmp_path):
    ray = pytest.importorskip("ray")
    from tunnelflight.train.sweep import run_sweep

    cfg = TrainConfig(env_id="Pendulum-v1", total_timesteps=256, n_envs=2, n_steps=128,
                      batch_size=128, n_epochs=1, eval_freq=256, checkpoint_freq=256, n_eval_episodes=1)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        results = run_sweep(cfg, [0], tmp_path / "r", backend="ray")
    finally:
        ray.shutdown()
    assert results[0].get("error") is None, results[0].get("error")
    assert results[0]["action"] == "new" and results[0]["summary"]["num_timesteps"] == 256
    assert (seed_run_dir(tmp_path / "r", 0) / "model.zip").is_file()
    assert [j.config.seed for j in sweep_jobs(cfg, [0, 1], tmp_path)] == [0, 1]
