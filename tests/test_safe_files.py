"""Run folders are read without unpickling: VecNormalize statistics as JSON, SB3 zips with
every pickled entry replaced, crafted pickles never executed, old folders converted."""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

from tunnelflight.train import CheckpointError, TrainConfig, list_policies, load_policy  # noqa: E402
from tunnelflight.train import run_dir as rd  # noqa: E402
from tunnelflight.train.normstats import (  # noqa: E402
    NormStatsError,
    space_from_dict,
    space_to_dict,
    vecnorm_from_dict,
    vecnorm_to_dict,
)


def _vecnorm(steps: int = 50) -> VecNormalize:
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2), gamma=0.97, clip_obs=5.0)
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(steps):
        venv.step(rng.uniform(-2, 2, size=(2, 1)).astype(np.float32))
    return venv


def _run(tmp_path: Path) -> tuple[Path, PPO, VecNormalize]:
    """A run folder as ``python -m train`` writes it (untrained Pendulum PPO, real statistics)."""
    venv = _vecnorm()
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0, device="cpu")
    run = tmp_path / "run"
    rd.save_artifacts(run, model, venv, {"num_timesteps": 0, "time": 0.0})
    rd.atomic_write_text(run / rd.CONFIG, TrainConfig(env_id="Pendulum-v1").to_json())
    return run, model, venv


OBS = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, -2.0], [-0.3, 0.9, 7.5]], dtype=np.float32)


# ---- statistics and spaces as data ----------------------------------------------------------
def test_vecnorm_json_round_trip_is_exact():
    vn = _vecnorm()
    back = vecnorm_from_dict(json.loads(json.dumps(vecnorm_to_dict(vn))), vn.observation_space,
                             vn.action_space)
    for rms in ("obs_rms", "ret_rms"):
        a, b = getattr(vn, rms), getattr(back, rms)
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.var, b.var)
        assert a.count == b.count and a.mean.dtype == b.mean.dtype
    for name in ("clip_obs", "clip_reward", "gamma", "epsilon", "norm_obs", "norm_reward", "training"):
        assert getattr(vn, name) == getattr(back, name), name
    np.testing.assert_array_equal(vn.normalize_obs(OBS * 10), back.normalize_obs(OBS * 10))
    assert back.gamma == 0.97 and back.clip_obs == 5.0
    # it wraps a new env like an unpickled one, and normalises its steps the same way
    back.set_venv(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    back.training = False
    back.seed(3)
    obs = back.reset()
    assert obs.shape == (1, 3) and np.all(np.abs(obs) <= 5.0)


@pytest.mark.parametrize(
    ("edit", "needle"),
    [(lambda d: d.update(format="pickle"), "'format' must be"),
     (lambda d: d.update(gamma="high"), "'gamma' must be a number"),
     (lambda d: d.update(norm_obs=1), "'norm_obs' must be true or false"),
     (lambda d: d["obs_rms"].update(mean=[0.0, 1.0]), "'mean' has 2 values"),
     (lambda d: d["obs_rms"].update(var="x"), "'var' must be a list"),
     (lambda d: d["ret_rms"].pop("count"), "'count' must be a number"),
     (lambda d: d["obs_rms"].update(shape=[4], mean=[0.0] * 4, var=[1.0] * 4), "shape \\(4,\\)")],
)
def test_malformed_statistics_name_the_field(edit, needle):
    vn = _vecnorm(5)
    d = json.loads(json.dumps(vecnorm_to_dict(vn)))
    edit(d)
    with pytest.raises(NormStatsError, match=needle):
        vecnorm_from_dict(d, vn.observation_space, vn.action_space)


def test_spaces_round_trip_as_data():
    box = gym.spaces.Box(low=np.array([-np.inf, 0.0, -1.5]), high=np.array([np.inf, 2.0, 1.5]),
                         dtype=np.float64)
    for space in (box, gym.spaces.Box(-400.0, 400.0, (90,), np.float32), gym.spaces.Discrete(5, start=1)):
        back = space_from_dict(json.loads(json.dumps(space_to_dict(space), allow_nan=False)))
        assert back == space
    with pytest.raises(NormStatsError, match="only Box and Discrete"):
        space_to_dict(gym.spaces.MultiBinary(3))
    with pytest.raises(NormStatsError, match="'dtype'"):
        space_from_dict({"type": "Box", "shape": [1], "dtype": "object", "low": 0, "high": 1})


# ---- the loader unpickles nothing -------------------------------------------------------------
def test_run_folder_loads_without_any_unpickling(tmp_path, monkeypatch):
    run, model, vn = _run(tmp_path)
    assert not (run / "vecnormalize.pkl").exists() and (run / "vecnormalize.json").is_file()
    import cloudpickle

    def refuse(*args, **kwargs):
        raise AssertionError("something was unpickled")

    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(cloudpickle, "loads", refuse)
    policy = load_policy(run)
    monkeypatch.undo()
    expected, _ = model.predict(vn.normalize_obs(OBS), deterministic=True)
    np.testing.assert_array_equal(policy.predict(OBS)[0], expected)


@pytest.mark.parametrize("name", list_policies())
def test_shipped_policy_safe_load_equals_sb3_full_load(name):
    """The replaced entries rebuild the very network SB3's own (unpickling) load builds."""
    from tunnelflight.train.shipped import policy_dir

    policy = load_policy(name)
    folder = policy_dir(name)
    full = PPO.load(io.BytesIO((folder / "model.zip").read_bytes()), device="cpu")  # our own file
    assert full.observation_space == policy.model.observation_space
    assert full.action_space == policy.model.action_space
    assert type(full.policy) is type(policy.model.policy)
    assert full.clip_range(1.0) == policy.model.clip_range(1.0) and full.learning_rate == policy.model.learning_rate
    rng = np.random.default_rng(1)
    obs = rng.normal(0.0, 3.0, size=(64,) + full.observation_space.shape).astype(np.float32)
    normed = policy.vecnorm.normalize_obs(obs)
    np.testing.assert_array_equal(policy.model.predict(normed, deterministic=True)[0],
                                  full.predict(normed, deterministic=True)[0])
    for a, b in zip(policy.model.policy.parameters(), full.policy.parameters(), strict=True):
        np.testing.assert_array_equal(a.detach().numpy(), b.detach().numpy())


# ---- crafted pickles ------------------------------------------------------------------------
class _Payload:
    """Unpickling this writes a marker file: the proof that a pickle was executed."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pwned')",))


def _payload(marker: Path) -> bytes:
    data = pickle.dumps(_Payload(marker))
    pickle.loads(data)  # the payload is live: it does write the marker when unpickled
    assert marker.is_file()
    marker.unlink()
    return data


def _rewrite_zip(path: Path, edit) -> None:
    with zipfile.ZipFile(path) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    data = json.loads(entries["data"])
    edit(data)
    entries["data"] = json.dumps(data).encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for n, b in entries.items():
            z.writestr(n, b)
    path.write_bytes(buf.getvalue())


def _recompute_checksums(folder: Path) -> None:
    """What an attacker does so that the checksums in meta.json still match."""
    meta = json.loads((folder / rd.META).read_text())
    meta["files"] = {n: rd.sha256((folder / n).read_bytes()) for n in meta["files"]}
    (folder / rd.META).write_text(json.dumps(meta))


def test_pickled_entries_in_the_model_zip_are_never_executed(tmp_path):
    run, model, vn = _run(tmp_path)
    marker = tmp_path / "marker"
    blob = base64.b64encode(_payload(marker)).decode()

    # 1. the payload where SB3 keeps a real pickle (policy_class): replaced, never read
    def poison_known(data):
        data["policy_class"][":serialized:"] = blob
        data["observation_space"][":serialized:"] = blob
        data["clip_range"][":serialized:"] = blob
    _rewrite_zip(run / rd.MODEL, poison_known)
    _recompute_checksums(run)
    policy = load_policy(run)
    assert not marker.exists()
    np.testing.assert_array_equal(policy.predict(OBS)[0],
                                  model.predict(vn.normalize_obs(OBS), deterministic=True)[0])

    # 2. the payload under a new name: refused by name, never read
    _rewrite_zip(run / rd.MODEL, lambda data: data.update(evil={":type:": "x", ":serialized:": blob}))
    _recompute_checksums(run)
    with pytest.raises(CheckpointError, match="entry 'evil'.*stored as a pickle"):
        load_policy(run)
    assert not marker.exists()


def test_pickled_statistics_are_refused_everywhere(tmp_path, capsys):
    """A folder whose meta lists a (malicious) vecnormalize.pkl with a matching checksum:
    load_policy, --resume and eval run=PATH all refuse it; the pickle never runs."""
    run, _, _ = _run(tmp_path)
    marker = tmp_path / "marker"
    (run / "vecnormalize.pkl").write_bytes(_payload(marker))
    (run / rd.VECNORM).unlink()
    meta = json.loads((run / rd.META).read_text())
    meta["files"] = {"model.zip": meta["files"]["model.zip"], "vecnormalize.pkl": ""}
    (run / rd.META).write_text(json.dumps(meta))
    _recompute_checksums(run)
    ckpt = rd.checkpoint_dir(run, 64)
    import shutil

    shutil.copytree(run, ckpt, ignore=shutil.ignore_patterns("checkpoints", "config.json"))

    with pytest.raises(CheckpointError, match="as a pickle.*python -m train.convert"):
        load_policy(run)
    from tunnelflight.train.__main__ import main as train_main

    assert train_main(["--run-dir", str(run), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "as a pickle" in err and len(err.strip().splitlines()) == 1
    from tunnelflight.eval.backends import run_jobs
    from tunnelflight.eval.protocols import episode_jobs
    from tunnelflight.eval.specs import ControllerSpec

    with pytest.raises(CheckpointError, match="as a pickle"):
        run_jobs(episode_jobs("case1", [ControllerSpec.parse(f"run={run}")], [0], 5), "serial")
    assert not marker.exists()


# ---- folders from earlier versions -------------------------------------------------------------
def test_convert_legacy_folder(tmp_path, capsys):
    run, model, vn = _run(tmp_path)
    # the layout earlier versions wrote: a pickled VecNormalize, no spaces in meta.json
    (run / "vecnormalize.pkl").write_bytes(pickle.dumps(vn))
    (run / rd.VECNORM).unlink()
    meta = json.loads((run / rd.META).read_text())
    del meta["spaces"]
    meta["files"] = {"model.zip": meta["files"]["model.zip"], "vecnormalize.pkl": ""}
    (run / rd.META).write_text(json.dumps(meta))
    _recompute_checksums(run)
    from tunnelflight.train.convert import main as convert_main

    assert convert_main([str(run)]) == 2
    assert "--trust-pickle is required" in capsys.readouterr().err
    assert (run / "vecnormalize.pkl").exists()
    assert convert_main([str(run), "--trust-pickle"]) == 0
    assert capsys.readouterr().out.strip() == f"converted {run}"
    assert not (run / "vecnormalize.pkl").exists() and (run / rd.VECNORM).is_file()
    policy = load_policy(run)
    np.testing.assert_array_equal(policy.predict(OBS)[0],
                                  model.predict(vn.normalize_obs(OBS), deterministic=True)[0])
    assert convert_main([str(run), "--trust-pickle"]) == 0  # already converted: nothing to do
    assert "converted" not in capsys.readouterr().out
