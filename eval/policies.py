"""Any policy as a benchmark controller: objects, callables, ``module:attr``, run folders,
rl-zoo3 folders and plain stable-baselines3 zips.

The evaluation loop needs ``predict(obs, deterministic=True) -> (action, state)`` and,
optionally, ``reset()`` at each episode start. :func:`as_policy` gives any object with
``predict`` (SB3 style) or any callable ``obs -> action`` that shape. :func:`load` builds
the policy of a ``ControllerSpec`` inside a worker:

- ``module:attr``: the attribute is imported; a policy object (it has ``predict``), a
  callable taking one observation, or a zero-argument factory returning either;
- ``run=PATH``: a folder written by ``python -m train`` (``tunnelflight.train.load_policy``), an
  rl-zoo3 run folder (``<log>/ppo/TunnelFlight-v1_1``, its ``args.yml`` says the env,
  task and algorithm, its ``config.yml`` the CBF shield wrapper) or a plain SB3 model
  zip, with VecNormalize statistics beside it as ``vecnormalize.json`` (data) or
  ``vecnormalize.pkl`` (a pickle, read only with ``trust_pickle``).

SB3 zips are read with every pickled entry replaced (``tunnelflight.train.sb3_files``) unless
``trust_pickle`` is set; the rl-zoo3 YAML files are read with a safe YAML loader that
knows only the ``OrderedDict`` tag rl-zoo3 writes.
"""

from __future__ import annotations

import importlib
import inspect
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tunnelflight.eval.specs import ControllerSpec

ALL_TASKS = frozenset(("bounding", "hover", "proximity"))
LEARN_EXTRA = "pip install 'tunnelflight[learn]'"
_TARGET = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")
# The policy classes SB3 writes into a zip, and the algorithm that predicts with them.
_ALGO_BY_POLICY_MODULE = {
    "stable_baselines3.common.policies": "PPO",  # ActorCriticPolicy: PPO and A2C predict alike
    "stable_baselines3.sac.policies": "SAC",
    "stable_baselines3.td3.policies": "TD3",
}
_ZOO_ALGOS = {"ppo": "PPO", "a2c": "A2C", "sac": "SAC", "td3": "TD3", "ddpg": "DDPG"}


class PolicyLoadError(ValueError):
    """A policy that cannot be built from its spec; the message names the spec and why."""


# ---- any object -------------------------------------------------------------------------
class CallablePolicy:
    """A callable ``obs -> action`` with SB3's ``predict`` call shape.

    :param fn: takes one observation (a float32 array), returns the action.
    """

    def __init__(self, fn):
        self.fn = fn

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return np.asarray(self.fn(observation), dtype=np.float32), state

    def reset(self) -> None:
        reset = getattr(self.fn, "reset", None)
        if callable(reset):
            reset()


def as_policy(obj: Any):
    """``obj`` itself when it has ``predict``, else a :class:`CallablePolicy` around it.

    :raises TypeError: neither a ``predict`` method nor callable.
    """
    if isinstance(obj, type):
        raise TypeError(f"got the class {obj.__name__}, not a policy: pass an instance")
    if callable(getattr(obj, "predict", None)):
        return obj
    if callable(obj):
        return CallablePolicy(obj)
    raise TypeError(f"a policy needs a predict(obs) method or must be callable obs -> action, "
                    f"got {type(obj).__name__}")


def _required_positional(fn) -> int | None:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return None
    return sum(1 for p in sig.parameters.values()
               if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD))


def import_target(target: str):
    """The policy named ``module:attr`` (see the module docstring).

    :raises PolicyLoadError: bad syntax, module or attribute missing, or not a policy.
    """
    if not _TARGET.match(target):
        raise PolicyLoadError(f"controller {target!r}: expected module:attr, e.g. mypkg.mymod:policy")
    module_name, attr = target.split(":", 1)
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as err:
        raise PolicyLoadError(f"controller {target!r}: cannot import module {module_name!r}: {err}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PolicyLoadError(f"controller {target!r}: module {module_name!r} has no "
                                  f"attribute {attr!r}") from None
    if not isinstance(obj, type) and callable(getattr(obj, "predict", None)):
        return obj
    # a class, or a function without required arguments, is a factory; one argument: obs -> action
    if isinstance(obj, type) or (callable(obj) and _required_positional(obj) == 0):
        made = obj()
        try:
            return as_policy(made)
        except TypeError as err:
            raise PolicyLoadError(f"controller {target!r}: the factory returned no policy: {err}") from None
    if callable(obj):
        return CallablePolicy(obj)
    raise PolicyLoadError(f"controller {target!r}: {type(obj).__name__} is neither a policy "
                          "(predict), a callable obs -> action nor a factory")


# ---- learned policies from files ------------------------------------------------------------
@dataclass
class LoadedPolicy:
    """A policy built from files, and how the benchmark must fly it.

    :param policy: SB3 call shape.
    :param task: the task it was trained for, or None (it may fly any).
    :param shield: evaluate it behind the CBF shield (the run says so).
    :param env_kwargs: the env keywords it was trained with (e.g. ``lookahead_steps``).
    """

    policy: Any
    task: str | None
    shield: bool = False
    env_kwargs: dict = field(default_factory=dict)


class SB3Policy:
    """An SB3 model with frozen VecNormalize observation statistics (raw observations in).

    :param model: any SB3 algorithm.
    :param vecnorm: VecNormalize with the statistics, or None.
    """

    def __init__(self, model, vecnorm=None):
        self.model = model
        self.vecnorm = vecnorm

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float32)
        if self.vecnorm is not None and self.vecnorm.norm_obs:
            obs = self.vecnorm.normalize_obs(obs)
        return self.model.predict(obs, state=state, episode_start=episode_start,
                                  deterministic=deterministic)

    def reset(self) -> None:
        """Stateless (MLP) policy: nothing to reset."""


def _need_sb3(spec: ControllerSpec) -> None:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise PolicyLoadError(f"controller {spec.label!r} needs stable-baselines3, the learn "
                              f"extra: {LEARN_EXTRA}") from None


def run_kind(path: Path) -> str:
    """``train`` (python -m train), ``zoo`` (rl-zoo3) or ``zip`` (a plain SB3 model zip)."""
    if path.is_file() and path.suffix == ".zip":
        return "zip"
    if path.is_dir():
        if (path / "config.json").is_file():
            return "train"
        if _zoo_args_file(path) is not None:
            return "zoo"
    raise PolicyLoadError(
        f"run={path}: no run config at {path / 'config.json'} (python -m train), no rl-zoo3 "
        "<env>/args.yml, and not an SB3 model .zip")


def _zoo_args_file(path: Path) -> Path | None:
    found = sorted(path.glob("*/args.yml"))
    return found[0] if found else None


def _yaml_load(path: Path) -> Any:
    """rl-zoo3's args.yml/config.yml: YAML with only the OrderedDict tag it writes."""
    try:
        import yaml
    except ImportError:
        raise PolicyLoadError(f"reading {path} needs PyYAML (pip install pyyaml; rl-zoo3 "
                              "installs it)") from None

    class _ZooLoader(yaml.SafeLoader):
        pass

    def _ordered_dict(loader, node):
        args = loader.construct_sequence(node, deep=True)
        return dict(args[0]) if args else {}

    _ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
                               _ordered_dict)
    try:
        return yaml.load(path.read_text(), Loader=_ZooLoader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as err:
        raise PolicyLoadError(f"{path} is not YAML a safe loader can read: "
                              f"{' '.join(str(err).split())}") from None


def zoo_run(path: Path) -> dict:
    """What an rl-zoo3 run folder says: env id, algorithm, env keywords, shield, files."""
    args_file = _zoo_args_file(path)
    assert args_file is not None
    args = _yaml_load(args_file) or {}
    config_file = args_file.parent / "config.yml"
    config = _yaml_load(config_file) if config_file.is_file() else {}
    env_id = args.get("env")
    algo = str(args.get("algo", "")).lower()
    if algo not in _ZOO_ALGOS:
        raise PolicyLoadError(f"run={path}: algorithm {algo!r} is not one of {sorted(_ZOO_ALGOS)}")
    model = path / f"{env_id}.zip"
    if not model.is_file():
        model = path / "best_model.zip"
    if not model.is_file():
        raise PolicyLoadError(f"run={path}: no {env_id}.zip or best_model.zip in the folder")
    wrapper = config.get("env_wrapper")
    shield = False
    for name in ([wrapper] if isinstance(wrapper, (str, dict)) else list(wrapper or [])):
        key = next(iter(name)) if isinstance(name, dict) else name
        if key == "tunnel_env.shield.CBFShield":
            shield = True
        else:
            raise PolicyLoadError(f"run={path}: env_wrapper {key!r} is not supported (only "
                                  "tunnel_env.shield.CBFShield)")
    if config.get("frame_stack"):
        raise PolicyLoadError(f"run={path}: frame_stack is not supported")
    return {"env_id": env_id, "algo": _ZOO_ALGOS[algo], "env_kwargs": dict(args.get("env_kwargs") or {}),
            "shield": shield, "model": model, "stats_dir": args_file.parent,
            "normalize": bool(config.get("normalize", False))}


def _task_of(env_id: str, env_kwargs: dict, where: str) -> tuple[str, dict]:
    """The TunnelFlight task of an env id + keywords, and the keywords without it."""
    import gymnasium as gym

    import tunnel_env  # noqa: F401

    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        raise PolicyLoadError(f"{where}: env {env_id!r} is not registered") from None
    if not str(spec.entry_point).startswith("tunnel_env."):
        raise PolicyLoadError(f"{where}: env {env_id!r} is not a TunnelFlight env")
    kwargs = {**spec.kwargs, **env_kwargs}
    return kwargs.pop("task", "bounding"), kwargs


def _stats(folder: Path, where: str, trust_pickle: bool, observation_space, action_space):
    """VecNormalize from ``vecnormalize.json`` (data) or, trusted, ``vecnormalize.pkl``."""
    import json

    from tunnelflight.train.normstats import NormStatsError, vecnorm_from_dict

    data_file, pickle_file = folder / "vecnormalize.json", folder / "vecnormalize.pkl"
    if data_file.is_file():
        try:
            return vecnorm_from_dict(json.loads(data_file.read_text()), observation_space,
                                     action_space, where=str(data_file))
        except (json.JSONDecodeError, NormStatsError) as err:
            raise PolicyLoadError(str(err)) from None
    if pickle_file.is_file():
        if not trust_pickle:
            raise PolicyLoadError(
                f"{where}: {pickle_file} holds the VecNormalize statistics as a pickle, and "
                "reading a pickle can run any code it holds: pass --trust-pickle "
                "(trust_pickle=True) if you trust this file, or convert it once to data with "
                f"python -m train.convert {pickle_file} --trust-pickle")
        import pickle

        from stable_baselines3.common.vec_env import VecNormalize

        vecnorm = pickle.loads(pickle_file.read_bytes())  # noqa: S301 -- the user's explicit choice
        if not isinstance(vecnorm, VecNormalize):
            raise PolicyLoadError(f"{pickle_file} holds a {type(vecnorm).__name__}, not a VecNormalize")
        return vecnorm
    return None


def _sb3_model(zip_path: Path, algo: str | None, spaces, trust_pickle: bool):
    import stable_baselines3

    from tunnelflight.train.sb3_files import UnsafeModelError, load_model, read_data

    blob = zip_path.read_bytes()
    try:
        if algo is None:  # a plain zip: the policy class tells which algorithm wrote it
            module = read_data(blob, str(zip_path)).get("policy_class", {}).get("__module__")
            algo = _ALGO_BY_POLICY_MODULE.get(module)
            if algo is None:
                raise PolicyLoadError(f"{zip_path}: policy from {module!r}; supported: PPO/A2C, SAC, TD3")
        return load_model(blob, getattr(stable_baselines3, algo), *spaces, device="cpu",
                          where=str(zip_path), trust_pickle=trust_pickle, predict_only=True)
    except UnsafeModelError as err:
        raise PolicyLoadError(f"{err}; pass --trust-pickle (trust_pickle=True) only if you trust "
                              "the file") from None


def _spaces(task: str, env_kwargs: dict):
    """Observation and action space of the TunnelFlight task the model will fly."""
    from tunnelflight.train.envs import build_env

    env = build_env(task=task, **env_kwargs)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def load_files(spec: ControllerSpec, task: str) -> LoadedPolicy:
    """The policy of a ``run=PATH`` spec, to fly on ``task``."""
    _need_sb3(spec)
    path = Path(spec.run_dir)
    kind = run_kind(path)
    if kind == "train":
        from tunnelflight.train import load_policy

        policy = load_policy(path)
        return LoadedPolicy(policy, policy.config.task, bool(policy.shield_at_eval),
                            dict(policy.config.env_kwargs))
    if kind == "zoo":
        info = zoo_run(path)
        run_task, kwargs = _task_of(info["env_id"], info["env_kwargs"], f"run={path}")
        kwargs.pop("randomize", None)  # the benchmark flies the task as published
        spaces = _spaces(run_task, kwargs)
        model = _sb3_model(info["model"], info["algo"], spaces, spec.trust_pickle)
        vecnorm = _stats(info["stats_dir"], f"run={path}", spec.trust_pickle, *spaces)
        if info["normalize"] and vecnorm is None:
            raise PolicyLoadError(f"run={path}: config.yml says normalize but "
                                  f"{info['stats_dir']} holds no vecnormalize statistics")
        return LoadedPolicy(SB3Policy(model, vecnorm), run_task, info["shield"], kwargs)
    spaces = _spaces(task, {})
    model = _sb3_model(path, None, spaces, spec.trust_pickle)
    vecnorm = _stats(path.parent, f"run={path}", spec.trust_pickle, *spaces)
    return LoadedPolicy(SB3Policy(model, vecnorm), None)


def tasks(spec: ControllerSpec) -> frozenset[str]:
    """Tasks a controller may fly: all for scripted, imported and task-free policies,
    the training task for a run folder, the shipped tasks for ``ppo``/``ppo_shield``/``ppo_lag``."""
    if spec.scripted or spec.name in ("import", "object"):
        return ALL_TASKS
    if spec.name == "run":
        path = Path(spec.run_dir)
        kind = run_kind(path)
        if kind == "train":
            import json

            cfg = json.loads((path / "config.json").read_text())
            return frozenset((cfg.get("task", "bounding"),)) if isinstance(cfg, dict) else frozenset()
        if kind == "zoo":
            info = zoo_run(path)
            return frozenset((_task_of(info["env_id"], info["env_kwargs"], f"run={path}")[0],))
        return ALL_TASKS
    from tunnelflight.eval.specs import is_shipped_kind
    from tunnelflight.train.shipped import policy_configs

    return frozenset(c.get("task", "bounding") for _, c in policy_configs() if is_shipped_kind(spec.name, c))
