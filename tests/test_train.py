"""Training pipeline: configuration, run directory, checkpoints, resume, loading.

Runs train for a few thousand steps only (Pendulum-v1 for the pipeline itself, which
is env-agnostic, and TunnelFlight for the integration with the shield).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from tunnelflight.train import CheckpointError, TrainConfig, load_policy  # noqa: E402
from tunnelflight.train import run_dir as rd  # noqa: E402
from tunnelflight.train.__main__ import build_parser, main  # noqa: E402
from tunnelflight.train.config import config_from_args  # noqa: E402
from tunnelflight.train.evaluate import run_episodes, summarise  # noqa: E402
from tunnelflight.train.trainer import start_or_resume  # noqa: E402

FAST = [
    "--env-id", "Pendulum-v1", "--n-envs", "2", "--n-steps", "256", "--batch-size", "128",
    "--n-epochs", "2", "--eval-freq", "1024", "--checkpoint-freq", "1024",
    "--n-eval-episodes", "1", "--progress-bar", "false",
]


def _params(model) -> np.ndarray:
    return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])


# ---- configuration ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "field,value,match",
    [
        ("shield", "sometimes", "shield must be one of"),
        ("task", "loop", "task must be one of"),
        ("total_timesteps", 0, r"total_timesteps must be an int in \[1"),
        ("n_envs", 1000, r"n_envs must be an int in \[1, 256\]"),
        ("gamma", 1.5, r"gamma must be in \(0, 1\]"),
        ("learning_rate", -1.0, "learning_rate must be in"),
        ("batch_size", 100, "must be divisible by batch_size"),
        ("shield_penalty", 0.5, "shield_penalty only applies with shield='train'"),
        ("net_arch", (64, 0), "net_arch must be positive ints"),
        ("crash_cost", "always", "crash_cost must be one of"),
        ("shield_penalty_mode", "clip", "shield_penalty_mode must be one of"),
        ("shield_penalty_mode", "scale", "shield_penalty_mode 'scale' needs a shield_penalty > 0"),
        ("lag_cost", "shield", "lag_cost 'shield' needs algo='ppo_lag' and shield='train'"),
        ("crash_cost", "remaining", "crash_cost 'remaining' only applies with algo='ppo_lag'"),
    ],
)
def test_bad_config_names_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**{field: value})


def test_shield_needs_tunnelflight():
    with pytest.raises(ValueError, match="shield must be 'none' for env_id 'Pendulum-v1'"):
        TrainConfig(env_id="Pendulum-v1", shield="train")


def test_command_line_fills_the_dataclass():
    args = build_parser().parse_args(
        ["--run-dir", "x", "--task", "proximity", "--shield", "train", "--shield-penalty", "0.1",
         "--net-arch", "32,16", "--env-kwargs", '{"wind": false}', "--normalize", "no"]
    )
    cfg = config_from_args(args)
    assert cfg.task == "proximity" and cfg.shield == "train" and cfg.shield_penalty == 0.1
    assert cfg.net_arch == (32, 16) and cfg.env_kwargs == {"wind": False} and cfg.normalize is False
    assert cfg.seed == TrainConfig().seed  # untouched fields keep their defaults
    assert TrainConfig.from_dict(json.loads(cfg.to_json())) == cfg


def test_unknown_stored_key_is_an_error():
    data = json.loads(TrainConfig().to_json())
    data["learning_rat"] = 1e-3
    with pytest.raises(ValueError, match="unknown training config key"):
        TrainConfig.from_dict(data)


def test_cli_rejects_bad_choice(capsys):
    with pytest.raises(SystemExit):
        main(["--run-dir", "x", "--shield", "maybe"])
    assert "invalid choice" in capsys.readouterr().err


# ---- atomic writes -----------------------------------------------------------------------
def test_atomic_write_keeps_old_file_when_replace_fails(tmp_path, monkeypatch):
    target = tmp_path / "f.json"
    rd.atomic_write_json(target, {"v": 1})

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        rd.atomic_write_json(target, {"v": 2})
    assert json.loads(target.read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["f.json"]  # no temp file left behind


# ---- the whole pipeline on Pendulum --------------------------------------------------------
def test_train_save_load_resume_evaluate(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(FAST + ["--total-timesteps", "2048", "--seed", "3", "--run-dir", str(run)]) == 0
    for name in ("config.json", "model.zip", "vecnormalize.json", "meta.json", "summary.json",
                 "evaluations.json", "rollouts.json", "learning_curve.png"):
        assert (run / name).is_file(), name
    assert [s for s, _ in rd.list_checkpoints(run)] == [1024, 2048]
    assert any((run / "tb").rglob("events.out.tfevents.*"))
    evals = json.loads((run / "evaluations.json").read_text())
    assert [e["num_timesteps"] for e in evals] == [1024, 2048]
    assert json.loads((run / "config.json").read_text())["seed"] == 3

    # Loaded policy = the model applied to normalised observations.
    policy = load_policy(run)
    assert policy.config.seed == 3 and not policy.shield_at_eval
    obs = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, -2.0]], dtype=np.float32)
    act, state = policy.predict(obs)
    ref, _ = policy.model.predict(policy.vecnorm.normalize_obs(obs), deterministic=True)
    assert state is None and act.shape == (2, 1)
    np.testing.assert_array_equal(act, ref)

    env = policy.make_env()
    stats = summarise(run_episodes(policy, env, 2, seed=0))
    env.close()
    assert stats["n_episodes"] == 2 and stats["mean_length"] == 200.0
    assert np.isfinite(stats["mean_return"]) and stats["mean_cost"] is None

    # A new run in the same folder is refused; resume extends and continues the count.
    assert main(FAST + ["--total-timesteps", "2048", "--run-dir", str(run)]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert main(["--run-dir", str(run), "--resume", "--total-timesteps", "3072",
                 "--progress-bar", "false"]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["resumed_from_step"] == 2048 and summary["num_timesteps"] == 3072
    assert [s for s, _ in rd.list_checkpoints(run)] == [1024, 2048, 3072]
    assert json.loads((run / "meta.json").read_text())["num_timesteps"] == 3072
    assert load_policy(run).model.num_timesteps == 3072
    evals = json.loads((run / "evaluations.json").read_text())
    assert [e["num_timesteps"] for e in evals] == [1024, 2048, 3072]

    # Resuming cannot silently change what the run is.
    assert main(["--run-dir", str(run), "--resume", "--seed", "4"]) == 2
    assert "cannot change ['seed'] when resuming" in capsys.readouterr().err


def test_resume_from_interrupted_run_discards_later_history(tmp_path):
    """Simulate a crash after the 1024 checkpoint: later checkpoints and entries vanish."""
    run = tmp_path / "run"
    assert main(FAST + ["--total-timesteps", "2048", "--run-dir", str(run)]) == 0
    import shutil

    shutil.rmtree(rd.checkpoint_dir(run, 2048))
    (run / "model.zip").unlink()
    summary = start_or_resume(None, run, resume=True, overrides={"progress_bar": False})
    assert summary["resumed_from_step"] == 1024 and summary["num_timesteps"] == 2048
    evals = json.loads((run / "evaluations.json").read_text())
    assert [e["num_timesteps"] for e in evals] == [1024, 2048]  # the stale 2048 entry replaced


@pytest.mark.slow
def test_same_seed_same_policy(tmp_path):
    args = FAST + ["--total-timesteps", "512", "--eval-freq", "100000", "--seed", "7"]
    assert main(args + ["--run-dir", str(tmp_path / "a")]) == 0
    assert main(args + ["--run-dir", str(tmp_path / "b")]) == 0
    pa, pb = load_policy(tmp_path / "a"), load_policy(tmp_path / "b")
    np.testing.assert_array_equal(_params(pa.model), _params(pb.model))
    np.testing.assert_array_equal(pa.vecnorm.obs_rms.mean, pb.vecnorm.obs_rms.mean)


# ---- missing and corrupt checkpoints ------------------------------------------------------
@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("corrupt") / "run"
    assert main(FAST + ["--total-timesteps", "1024", "--run-dir", str(run)]) == 0
    return run


def _copy(run, tmp_path):
    import shutil

    dst = tmp_path / "copy"
    shutil.copytree(run, dst)
    return dst


def test_corrupt_checkpoint_model_is_a_clear_error(small_run, tmp_path, capsys):
    run = _copy(small_run, tmp_path)
    model = rd.checkpoint_dir(run, 1024) / "model.zip"
    data = bytearray(model.read_bytes())
    data[len(data) // 2] ^= 0xFF
    model.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"model.zip is corrupt \(SHA-256"):
        start_or_resume(None, run, resume=True, overrides={"total_timesteps": 2048})
    assert main(["--run-dir", str(run), "--resume", "--total-timesteps", "2048"]) == 2
    assert "corrupt" in capsys.readouterr().err


def test_truncated_meta_and_garbage_zip_are_clear_errors(small_run, tmp_path):
    run = _copy(small_run, tmp_path)
    meta = rd.checkpoint_dir(run, 1024) / "meta.json"
    meta.write_text(meta.read_text()[:20])
    with pytest.raises(CheckpointError, match="checkpoint meta is corrupt"):
        start_or_resume(None, run, resume=True, overrides={})
    # A garbage model.zip whose checksum was (re)recorded: the loader names the file.
    (run / "model.zip").write_bytes(b"not a zip")
    m = json.loads((run / "meta.json").read_text())
    m["files"]["model.zip"] = rd.sha256(b"not a zip")
    (run / "meta.json").write_text(json.dumps(m))
    with pytest.raises(CheckpointError, match=r"cannot load .*model.zip"):
        load_policy(run)


def test_missing_checkpoint_and_missing_run_are_clear_errors(small_run, tmp_path):
    run = _copy(small_run, tmp_path)
    import shutil

    shutil.rmtree(run / "checkpoints")
    with pytest.raises(CheckpointError, match="no complete checkpoint"):
        start_or_resume(None, run, resume=True, overrides={})
    with pytest.raises(CheckpointError, match="run config not found"):
        load_policy(tmp_path / "nowhere")
    (run / "model.zip").unlink()
    with pytest.raises(CheckpointError, match="checkpoint file missing: .*model.zip"):
        load_policy(run)


# ---- TunnelFlight with the shield in the loop, and rl-zoo3 as a client ---------------------
@pytest.mark.parametrize("extra", [[], ["--shield-penalty-mode", "scale", "--algo", "ppo_lag", "--lag-cost", "shield",
                                         "--cost-limit", "200"]], ids=["subtract", "scale_lag_shield"])
def test_tunnelflight_shielded_run_saves_loads_and_evaluates(tmp_path, extra):
    run = tmp_path / "tf"
    args = [*extra, "--task", "proximity", "--shield", "train", "--shield-penalty", "0.1", "--n-envs", "2",
            "--n-steps", "256", "--batch-size", "256", "--n-epochs", "1", "--total-timesteps", "1024",
            "--eval-freq", "1024", "--checkpoint-freq", "512", "--n-eval-episodes", "1",
            "--progress-bar", "false", "--env-kwargs", '{"wind_std_mps2": 50.0}', "--run-dir", str(run)]
    assert main(args) == 0
    policy = load_policy(run)
    assert policy.shield_at_eval and policy.config.env_kwargs == {"wind_std_mps2": 50.0}
    env = policy.make_env()
    from tunnel_env.shield import CBFShield

    assert isinstance(env, CBFShield) and env.unwrapped.config.randomize is False
    episodes = run_episodes(policy, env, 1, seed=5)
    env.close()
    assert episodes[0]["length"] >= 1 and np.isfinite(episodes[0]["cost"])
    assert json.loads((run / "summary.json").read_text())["shield_at_eval"] is True
    # The unshielded evaluation env of the same run is a plain TunnelFlight env.
    plain = policy.make_env(shield=False)
    assert not isinstance(plain, CBFShield)
    plain.close()


@pytest.mark.slow
def test_rl_zoo3_trains_tunnelflight_with_the_repo_hyperparameters(tmp_path):
    """The docs' rl-zoo3 command, from a folder outside the repository, with the shipped
    hyperparameter file found by name; then the folder it writes is scored by eval."""
    pytest.importorskip("rl_zoo3")
    import subprocess
    import sys
    from pathlib import Path

    from tunnelflight.train import hyperparams_path

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}
    conf = subprocess.run([sys.executable, "-m", "tunnelflight.train", "--print-hyperparams", "ppo_shield"],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert conf.returncode == 0 and Path(conf.stdout.strip()) == hyperparams_path("ppo_shield")
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "TunnelFlight-v1",
           "--gym-packages", "tunnel_env", "--conf-file", conf.stdout.strip(), "-n", "256",
           "-f", str(tmp_path / "logs"), "--eval-freq", "-1", "--seed", "0",
           "--env-kwargs", "task:'proximity'",
           "--hyperparams", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    saved = list(tmp_path.rglob("TunnelFlight-v1.zip"))
    assert len(saved) == 1
    assert list(tmp_path.rglob("vecnormalize.pkl"))  # normalize: true in the yml
    import tunnelflight.eval as tf_eval

    rows = tf_eval.evaluate(f"run={saved[0].parent}", cases=("case1", "case3"), seeds=1, steps=10,
                            trust_pickle=True)  # rl-zoo3 pickles its statistics
    assert [r["case"] for r in rows] == ["case3"]  # trained for proximity only
    assert rows[0]["shield"] is True and rows[0]["steps"] >= 1  # ppo_shield.yml's env_wrapper


# ---- the shipped policies -----------------------------------------------------------------
def _shipped():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "train" / "policies"
    return sorted(p for p in root.iterdir() if (p / "config.json").is_file()) if root.is_dir() else []


@pytest.mark.parametrize("folder", _shipped(), ids=lambda p: p.name)
def test_shipped_policy_loads_and_matches_its_name(folder):
    policy = load_policy(folder)  # checksums verified on load
    task, _, kind = folder.name.partition("_")
    # <task>_none / _shield_deploy / _shield_train (PPO), <task>_ppo_lag (PPO-Lagrangian)
    algo, mode = ("ppo_lag", "none") if kind == "ppo_lag" else ("ppo", kind.removeprefix("shield_"))
    assert policy.config.task == task and policy.config.shield == mode and policy.config.algo == algo
    assert (folder / "learning_curve.png").stat().st_size > 1000
    evaluation = json.loads((folder / "evaluation.json").read_text())
    assert evaluation["with_shield"]["n_episodes"] >= 1
    env = policy.make_env()
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    env.close()
    assert action.shape == (4,) and np.all(np.abs(action) <= 1.0 + 1e-6)


def test_fresh_info_vec_env_equals_sb3_dummy_vec_env():
    """The training vec env skips DummyVecEnv's deep copy of infos (a PPO-speed fix);
    it must return exactly what DummyVecEnv returns, episode ends included."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    import tunnel_env  # noqa: F401
    from tunnelflight.train.envs import _fresh_info_dummy_vec_env_class

    def fns():  # short episodes so resets and terminal observations occur
        return [lambda: gym.make("TunnelFlight-v1", max_episode_steps=7) for _ in range(2)]

    plain, fresh = DummyVecEnv(fns()), _fresh_info_dummy_vec_env_class()(fns())
    for venv in (plain, fresh):
        venv.seed(5)
    np.testing.assert_array_equal(plain.reset(), fresh.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(20):
        a = rng.uniform(-1, 1, size=(2, 4)).astype(np.float32)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = plain.step(a), fresh.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for x, y in zip(i1, i2, strict=True):
            assert x.keys() == y.keys()
            for k in x:
                if isinstance(x[k], dict):
                    assert all(np.array_equal(x[k][f], y[k][f]) for f in x[k])
                else:
                    assert np.array_equal(x[k], y[k]) or x[k] == y[k]
        ends += int(d1.sum())
    assert ends >= 4  # the comparison covered episode ends (7-step limit, 20 steps, 2 envs)


def test_a_diverged_update_is_a_clear_error(tmp_path, monkeypatch):
    """torch's Normal refusing a NaN mean becomes TrainingDiverged naming the step and the
    last checkpoint (the Case I applied-action runs of docs/training.md ended this way)."""
    from stable_baselines3 import PPO

    from tunnelflight.train.config import config_from_args
    from tunnelflight.train.trainer import TrainingDiverged

    learn = PPO.learn

    def diverging(self, *args, **kwargs):
        kwargs["total_timesteps"] = 1024
        learn(self, *args, **kwargs)  # one checkpoint, then the NaN
        raise ValueError("Expected parameter loc (Tensor of shape (128, 1)) of distribution Normal "
                         "to satisfy the constraint Real(), but found invalid values")

    monkeypatch.setattr(PPO, "learn", diverging)
    cfg = config_from_args(build_parser().parse_args(FAST + ["--total-timesteps", "2048"]))
    with pytest.raises(TrainingDiverged, match=r"diverged at step 1024.*step_0000001024"):
        start_or_resume(cfg, tmp_path / "run", resume=False)


def test_every_option_is_in_the_docs_table():
    """docs/training.md's configuration table lists every TrainConfig field with its help text."""
    import dataclasses
    from pathlib import Path

    from tunnelflight.train.config import field_docs

    text = (Path(__file__).resolve().parents[1] / "docs" / "training.md").read_text()
    docs = field_docs()
    for f in dataclasses.fields(TrainConfig):
        assert f"| `--{f.name.replace('_', '-')}` |" in text and docs[f.name] in text, f.name
