"""Load a stable-baselines3 model zip without unpickling anything that can run code.

An SB3 zip holds ``data`` (JSON; some entries are base64 cloudpickle marked
``":serialized:"``), ``policy.pth``/``*.optimizer.pth``/``pytorch_variables.pth``
(read by SB3 with ``torch.load(weights_only=True)``, PyTorch's restricted unpickler
that builds only tensors and plain containers) and two text files. ``BaseAlgorithm.load``
cloudpickles every ``":serialized:"`` entry unless ``custom_objects`` supplies it. This
loader supplies every one of them, so no cloudpickle runs:

- ``observation_space``, ``action_space``: the caller's (from the run's data files or
  the env it will fly in), checked against the shape and dtype SB3 writes as text;
- ``policy_class``: an SB3 policy class named by the text SB3 writes beside the
  pickle, imported only from ``stable_baselines3.*`` and only if it is a ``BasePolicy``;
- schedules (``lr_schedule``, ``learning_rate``, ``clip_range``, ``clip_range_vf``,
  ``exploration_schedule``): rebuilt from their text (``ConstantSchedule(val=...)``,
  ``LinearSchedule(...)``); any other schedule (a pickled function, e.g. rl-zoo3's
  ``lin_3e-4``) is refused, or with ``predict_only`` replaced by a constant, which
  ``predict`` never reads;
- rollout state (``_last_obs``, episode buffers, buffer classes, action noise):
  dropped; SB3 rebuilds them at the next ``learn``.

Any other pickled entry is refused with its name. ``trust_pickle=True`` is plain
``Algorithm.load`` (the user's explicit choice for a file they trust).
"""

from __future__ import annotations

import importlib
import io
import json
import re
import zipfile
from typing import Any

_SCHEDULES = ("lr_schedule", "learning_rate", "clip_range", "clip_range_vf", "exploration_schedule")
# None: SB3 rebuilds these (auto buffer class, new deque, reset before learning)
_DROPPED = {
    "_last_obs": None, "_last_episode_starts": None, "_last_original_obs": None,
    "ep_info_buffer": None, "ep_success_buffer": None, "rollout_buffer_class": None,
    "replay_buffer_class": None, "action_noise": None,
    "rollout_buffer_kwargs": {}, "replay_buffer_kwargs": {},
}
_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_CONSTANT = re.compile(rf"^ConstantSchedule\(val=({_FLOAT})\)$")
_LINEAR = re.compile(rf"^LinearSchedule\(start=({_FLOAT}), end=({_FLOAT}), end_fraction=({_FLOAT})\)$")
_QUALNAME = re.compile(r"^<function ([A-Za-z_][A-Za-z0-9_]*)\.")


class UnsafeModelError(ValueError):
    """The zip needs an unpickle this loader will not do (the message names the entry)."""


def read_data(zip_bytes: bytes, where: str) -> dict[str, Any]:
    """The zip's ``data`` entry as JSON, nothing deserialised."""
    try:
        with zipfile.ZipFile(io.BytesIO(zip_bytes)) as archive:
            return json.loads(archive.read("data").decode("utf-8"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise UnsafeModelError(f"cannot load {where}: not a stable-baselines3 model zip ({err})") from None


def pickled_entries(data: dict[str, Any]) -> list[str]:
    """Names of the entries SB3 would cloudpickle on load."""
    return sorted(k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v)


# this package's own policy classes (PPO-Lagrangian's cost critic), imported like SB3's; the
# key is the module name a zip names, the value the module imported ("train.ppo_lag" is the
# name runs saved before the package was installed as tunnelflight.train)
_OWN_POLICY_MODULES = {"tunnelflight.train.ppo_lag": "tunnelflight.train.ppo_lag",
                       "train.ppo_lag": "tunnelflight.train.ppo_lag"}


def _policy_class(entry: dict, where: str):
    from stable_baselines3.common.policies import BasePolicy

    module = entry.get("__module__", "")
    names = {m.group(1) for v in entry.values() if isinstance(v, str) and (m := _QUALNAME.match(v))}
    trusted = module in _OWN_POLICY_MODULES or (
        isinstance(module, str) and (module == "stable_baselines3" or module.startswith("stable_baselines3.")))
    if not trusted:
        raise UnsafeModelError(f"{where}: policy_class comes from module {module!r}, not from "
                               "stable_baselines3; loading it means unpickling it (trust_pickle)")
    if len(names) != 1:
        raise UnsafeModelError(f"{where}: cannot tell the policy class from its text {sorted(names)}")
    (name,) = names
    try:
        cls = getattr(importlib.import_module(_OWN_POLICY_MODULES.get(module, module)), name)
    except (ImportError, AttributeError):
        raise UnsafeModelError(f"{where}: policy class {module}.{name} not found in this "
                               "stable-baselines3") from None
    if not (isinstance(cls, type) and issubclass(cls, BasePolicy)):
        raise UnsafeModelError(f"{where}: {module}.{name} is not an SB3 policy class")
    return cls


def _schedule(entry: dict):
    """An SB3 schedule rebuilt from its text, or None when the text is not one we know."""
    from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

    kind = str(entry.get(":type:", ""))
    try:
        if kind.endswith(".LinearSchedule'>"):  # bare, its fields written one by one
            return LinearSchedule(float(entry["start"]), float(entry["end"]),
                                  float(entry["end_fraction"]))
        if kind.endswith(".ConstantSchedule'>"):
            return ConstantSchedule(float(entry["val"]))
    except (KeyError, ValueError):
        return None
    if not kind.endswith(".FloatSchedule'>"):
        return None
    text = str(entry.get("value_schedule", ""))  # FloatSchedule: the repr of what it wraps
    if m := _CONSTANT.match(text):
        return FloatSchedule(ConstantSchedule(float(m.group(1))))
    if m := _LINEAR.match(text):
        return FloatSchedule(LinearSchedule(float(m.group(1)), float(m.group(2)), float(m.group(3))))
    return None


def _check_space(entry: dict, space, key: str, where: str) -> None:
    """The space SB3 wrote as text must have the caller's shape and dtype."""
    shape = entry.get("_shape")
    dtype = entry.get("dtype")
    try:
        stored = tuple(json.loads(shape)) if isinstance(shape, str) else None
    except json.JSONDecodeError:
        stored = None
    if stored is not None and stored != tuple(space.shape):
        raise UnsafeModelError(f"{where}: the model's {key} has shape {stored}, the env's "
                               f"{tuple(space.shape)}")
    if isinstance(dtype, str) and space.dtype is not None and dtype != str(space.dtype):
        raise UnsafeModelError(f"{where}: the model's {key} has dtype {dtype}, the env's {space.dtype}")


def custom_objects(data: dict[str, Any], observation_space, action_space, where: str,
                   predict_only: bool = False) -> dict[str, Any]:
    """Replacements for every pickled entry of ``data`` (see the module docstring).

    :param predict_only: replace schedules that cannot be rebuilt by constants (the
        model then predicts exactly, but must not be trained further).
    :raises UnsafeModelError: an entry that only an unpickle could restore.
    """
    out: dict[str, Any] = {}
    for key in pickled_entries(data):
        entry = data[key]
        if key == "observation_space":
            _check_space(entry, observation_space, key, where)
            out[key] = observation_space
        elif key == "action_space":
            _check_space(entry, action_space, key, where)
            out[key] = action_space
        elif key == "policy_class":
            out[key] = _policy_class(entry, where)
        elif key in _SCHEDULES:
            sched = _schedule(entry)
            if sched is None and predict_only:
                sched = None if key == "clip_range_vf" else 0.0
            elif sched is None:
                raise UnsafeModelError(f"{where}: schedule {key!r} is a pickled function "
                                       f"({entry.get(':type:')}); loading it means unpickling it")
            out[key] = sched
        elif key in _DROPPED:
            out[key] = _DROPPED[key]
        else:
            raise UnsafeModelError(f"{where}: entry {key!r} ({entry.get(':type:')}) is stored as a "
                                   "pickle; loading it means unpickling it")
    return out


def load_model(zip_bytes: bytes, algo, observation_space=None, action_space=None,
               device: str = "cpu", where: str = "model.zip", trust_pickle: bool = False,
               predict_only: bool = False):
    """An SB3 model from zip bytes, with no cloudpickle run unless ``trust_pickle``.

    :param algo: the algorithm class, e.g. ``stable_baselines3.PPO``.
    :param observation_space: the env's observation space (needed unless trust_pickle).
    :param action_space: the env's action space (needed unless trust_pickle).
    :param trust_pickle: load with SB3's own unpickling (the file must be trusted).
    :param predict_only: see :func:`custom_objects`.
    :raises UnsafeModelError: the zip needs an unpickle this loader refuses.
    """
    if trust_pickle:
        return algo.load(io.BytesIO(zip_bytes), device=device)
    if observation_space is None or action_space is None:
        raise ValueError("load_model needs observation_space and action_space unless trust_pickle")
    data = read_data(zip_bytes, where)
    objects = custom_objects(data, observation_space, action_space, where, predict_only)
    return algo.load(io.BytesIO(zip_bytes), device=device, custom_objects=objects)
