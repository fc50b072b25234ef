"""VecNormalize statistics and Gymnasium spaces as plain JSON data, never pickle.

A pickle can run any code when it is read, so a run folder that stored
``vecnormalize.pkl`` could not be opened safely. This module writes what VecNormalize
needs to normalise (running mean, variance and count of observations and returns,
clip values, gamma, epsilon, the norm flags) as JSON, and rebuilds a fresh
``VecNormalize`` from it without unpickling anything. The observation and action
spaces travel as data too (``space_to_dict``), so a model can be rebuilt without
reading the pickled spaces SB3 keeps in its zip.

Floats are written with Python's shortest round-trip repr, so every float64
statistic reads back bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

VECNORM_FORMAT = "tunnelflight-vecnormalize/1"
_SCALARS = ("clip_obs", "clip_reward", "gamma", "epsilon")
_FLAGS = ("norm_obs", "norm_reward", "training")


class NormStatsError(ValueError):
    """A statistics or space record that is malformed (the message names the field)."""


def _float(x: float) -> float | str:
    """JSON has no inf/nan: write them as the strings Python's float() reads back."""
    x = float(x)
    return x if math.isfinite(x) else repr(x)


def _floats(a) -> list:
    return [_float(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def _bound(a) -> float | str | list:
    """A space bound: one number when every entry is the same (readable meta.json)."""
    a = np.asarray(a, dtype=np.float64)
    if a.size and np.all(a == a.flat[0]):
        return _float(a.flat[0])
    return _floats(a)


def _array(d: dict, key: str, shape: tuple[int, ...], where: str, scalar_ok: bool = False) -> np.ndarray:
    raw = d.get(key)
    if scalar_ok and isinstance(raw, (int, float, str)) and not isinstance(raw, bool):
        raw = [raw] * int(np.prod(shape))
    if not isinstance(raw, list):
        raise NormStatsError(f"{where}: {key!r} must be a list of numbers, got {type(raw).__name__}")
    try:
        arr = np.array([float(v) for v in raw], dtype=np.float64)
    except (TypeError, ValueError):
        raise NormStatsError(f"{where}: {key!r} holds a value that is not a number") from None
    if arr.size != int(np.prod(shape)):
        raise NormStatsError(f"{where}: {key!r} has {arr.size} values, the shape {shape} needs "
                             f"{int(np.prod(shape))}")
    return arr.reshape(shape)


def _shape(d: dict, where: str) -> tuple[int, ...]:
    raw = d.get("shape")
    if not (isinstance(raw, list) and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0
                                          for n in raw)):
        raise NormStatsError(f"{where}: 'shape' must be a list of ints >= 0, got {raw!r}")
    return tuple(raw)


# ---- spaces -------------------------------------------------------------------------------
def space_to_dict(space) -> dict[str, Any]:
    """A Box or Discrete space as JSON data.

    :raises NormStatsError: any other space type.
    """
    from gymnasium import spaces

    if isinstance(space, spaces.Box):
        return {"type": "Box", "shape": list(space.shape), "dtype": str(space.dtype),
                "low": _bound(space.low), "high": _bound(space.high)}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    raise NormStatsError(f"only Box and Discrete spaces can be stored as data, got {space}")


def space_from_dict(d: dict, where: str = "space"):
    """Inverse of :func:`space_to_dict`."""
    from gymnasium import spaces

    if not isinstance(d, dict):
        raise NormStatsError(f"{where} must be a JSON object, got {type(d).__name__}")
    kind = d.get("type")
    if kind == "Box":
        shape = _shape(d, where)
        dtype = d.get("dtype")
        if dtype not in ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8"):
            raise NormStatsError(f"{where}: 'dtype' must be a numeric dtype name, got {dtype!r}")
        low = _array(d, "low", shape, where, scalar_ok=True).astype(dtype)
        high = _array(d, "high", shape, where, scalar_ok=True).astype(dtype)
        return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)
    if kind == "Discrete":
        n, start = d.get("n"), d.get("start", 0)
        if not (isinstance(n, int) and n >= 1 and isinstance(start, int)):
            raise NormStatsError(f"{where}: Discrete needs int 'n' >= 1 and int 'start', got {d!r}")
        return spaces.Discrete(n, start=start)
    raise NormStatsError(f"{where}: 'type' must be 'Box' or 'Discrete', got {kind!r}")


# ---- VecNormalize -------------------------------------------------------------------------
def _rms_to_dict(rms) -> dict[str, Any]:
    mean = np.asarray(rms.mean, dtype=np.float64)
    return {"shape": list(mean.shape), "mean": _floats(mean), "var": _floats(rms.var),
            "count": _float(rms.count)}


def _rms_from_dict(d, where: str):
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    if not isinstance(d, dict):
        raise NormStatsError(f"{where} must be a JSON object, got {type(d).__name__}")
    shape = _shape(d, where)
    rms = RunningMeanStd(shape=shape)
    rms.mean = _array(d, "mean", shape, where)
    rms.var = _array(d, "var", shape, where)
    try:
        rms.count = float(d["count"])
    except (KeyError, TypeError, ValueError):
        raise NormStatsError(f"{where}: 'count' must be a number, got {d.get('count')!r}") from None
    return rms


def vecnorm_to_dict(vecnorm) -> dict[str, Any]:
    """Everything ``VecNormalize.normalize_obs``/``normalize_reward`` and training use.

    :param vecnorm: a ``stable_baselines3`` VecNormalize over Box observations.
    :raises NormStatsError: dict observations (``norm_obs_keys``), not supported here.
    """
    if isinstance(vecnorm.obs_rms, dict):
        raise NormStatsError("VecNormalize over dict observations cannot be stored as data here")
    out: dict[str, Any] = {"format": VECNORM_FORMAT}
    for name in _FLAGS:
        out[name] = bool(getattr(vecnorm, name))
    for name in _SCALARS:
        out[name] = _float(getattr(vecnorm, name))
    out["obs_rms"] = _rms_to_dict(vecnorm.obs_rms)
    out["ret_rms"] = _rms_to_dict(vecnorm.ret_rms)
    return out


def vecnorm_from_dict(d: dict, observation_space, action_space, where: str = "vecnormalize.json"):
    """A fresh ``VecNormalize`` holding the statistics of ``d``, not yet wrapping an env.

    Built the way SB3 restores one from its pickle (``__setstate__``, then
    ``set_venv(venv)`` by the caller before stepping), with the attributes taken
    from data. ``normalize_obs`` works at once.

    :param observation_space: the space the statistics were gathered on.
    :param action_space: the action space of the same env.
    :raises NormStatsError: a missing or malformed field, or statistics whose shape
        differs from ``observation_space``.
    """
    from stable_baselines3.common.vec_env import VecNormalize

    if not isinstance(d, dict) or d.get("format") != VECNORM_FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise NormStatsError(f"{where}: 'format' must be {VECNORM_FORMAT!r}, got {got!r}")
    state: dict[str, Any] = {}
    for name in _FLAGS:
        if not isinstance(d.get(name), bool):
            raise NormStatsError(f"{where}: {name!r} must be true or false, got {d.get(name)!r}")
        state[name] = d[name]
    for name in _SCALARS:
        try:
            state[name] = float(d[name])
        except (KeyError, TypeError, ValueError):
            raise NormStatsError(f"{where}: {name!r} must be a number, got {d.get(name)!r}") from None
    state["obs_rms"] = _rms_from_dict(d.get("obs_rms"), f"{where} obs_rms")
    state["ret_rms"] = _rms_from_dict(d.get("ret_rms"), f"{where} ret_rms")
    if state["obs_rms"].mean.shape != tuple(observation_space.shape):
        raise NormStatsError(
            f"{where}: observation statistics have shape {state['obs_rms'].mean.shape}, the "
            f"observation space {tuple(observation_space.shape)}")
    state.update(
        num_envs=1, observation_space=observation_space, action_space=action_space,
        reset_infos=[{}], _seeds=[None], _options=[{}], render_mode=None,
        metadata={"render_modes": []}, norm_obs_keys=None, old_reward=np.array([]),
    )
    vecnorm = VecNormalize.__new__(VecNormalize)
    vecnorm.__setstate__(state)
    return vecnorm
