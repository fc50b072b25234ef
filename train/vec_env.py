"""Training on the native batched TunnelFlight env through stable-baselines3's VecEnv API.

    from tunnelflight.train.vec_env import make_native_sb3_vec_env
    venv = make_native_sb3_vec_env(n_envs=64, env_kwargs={"task": "bounding"}, seed=0)

Two layers:

* ``SameStepTunnelFlightVectorEnv``: ``TunnelFlightVectorEnv`` (one numba call steps every
  sub-env) whose sub-envs reset *in the step that ends them*, as SB3 expects, instead of
  in the next one (the native env's ``NEXT_STEP``). Its metadata says ``SAME_STEP``, so a
  ``CBFShieldVector`` around it filters every step's action against the observation it
  returned (the reset one where a sub-env just reset). The finished step's observation
  is in ``info["final_obs"]`` (rows valid where ``info["_final_obs"]``); unlike
  Gymnasium's ``SAME_STEP`` convention the other info rows stay those of the finished
  step (what SB3 puts in the info), and the reset rows' infos are in
  ``last_reset_infos`` (rows ``last_reset_rows``; built on access from ``last_reset_buf``).
* ``TunnelFlightSB3VecEnv``: an SB3 ``VecEnv`` over such a (possibly shielded) vector
  env with exactly what ``DummyVecEnv([Monitor(gym.make(...)) ...])`` returns for the
  same seeds: float32 rewards, ``dones = terminated | truncated``, one info dict per
  sub-env with the env's (and shield's) keys, ``TimeLimit.truncated``,
  ``terminal_observation`` and Monitor's ``episode`` dict (``r``, ``l``, ``t`` and the
  ``info_keywords``, by default ``episode_cost``) at episode ends. Tested against
  DummyVecEnv rollouts in ``tests/test_sb3_vec_env.py``.

Sub-env i of a reset seeded ``s`` (``VecEnv.seed(s)`` then ``reset()``) draws exactly what
a single env reset with ``s + i`` draws, and later episodes continue that env's stream,
as in DummyVecEnv.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from tunnel_env import dynamics as dyn
from tunnel_env.info import INFO_KEYS, info_fields
from tunnel_env.vector_env import TunnelFlightVectorEnv

TUNNEL_ENV_ID = "TunnelFlight-v1"


class SameStepTunnelFlightVectorEnv(TunnelFlightVectorEnv):
    """``TunnelFlightVectorEnv`` with same-step autoreset (see the module docstring).

    The immediate reset draws the same episode the native env would draw one step
    later (the same per-sub-env generator), so trajectories are unchanged; only when
    the reset observation is returned moves. This uses the native env's row-reset
    internals (``_reset_row``, ``_needs_reset``, ``_elapsed``); the equality test
    against single envs guards that coupling.
    """

    metadata = {**TunnelFlightVectorEnv.metadata, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, *args: Any, info_keys: Sequence[str] | None = None, **kwargs: Any) -> None:
        """:param info_keys: the env's info keys to build each step (None: all; the SB3
        adapter keeps only its ``info_keys``, so building the others would be wasted)."""
        super().__init__(*args, **kwargs)
        self._info_fields = info_fields(info_keys)
        self.last_reset_rows = np.zeros(0, dtype=np.int64)
        self.last_reset_buf: np.ndarray | None = None  # info rows of the rows reset last step

    @property
    def last_reset_infos(self) -> dict[str, Any]:
        """Vector info (no masks) of the sub-envs reset in the last step, rows ``last_reset_rows``."""
        return {} if self.last_reset_buf is None else reset_infos_of(self, self.last_reset_buf)

    def step(self, actions):
        obs, rewards, terminated, truncated, infos = super().step(actions)
        done = terminated | truncated
        rows = np.flatnonzero(done)
        self.last_reset_rows = rows
        if rows.size == 0:
            self.last_reset_buf = None
            return obs, rewards, terminated, truncated, infos
        infos["final_obs"] = obs.copy()
        infos["_final_obs"] = done
        for i in rows:
            self._reset_row(int(i))
        # The base step already counted these rows as needing a reset next step: they
        # are reset now, so the next step advances them like every other row.
        self._needs_reset[rows] = False
        self._elapsed[rows] = 0
        r_obs, r_buf = (np.empty((rows.size, obs.shape[1]), dtype=np.float32),
                        np.empty((rows.size, dyn.INFO_SIZE)))
        dyn.observe_batch(self._states[rows], self._params, self._refps[rows], r_obs, r_buf)
        obs[rows] = r_obs
        self.last_reset_buf = r_buf
        return obs, rewards, terminated, truncated, infos


def reset_infos_of(env: TunnelFlightVectorEnv, buf: np.ndarray) -> dict[str, Any]:
    """The vector info (masks dropped) of info rows ``buf`` just after a reset."""
    return _strip_masks(env._make_infos(buf))


def _strip_masks(infos: dict) -> dict:
    return {k: (_strip_masks(v) if isinstance(v, dict) else v)
            for k, v in infos.items() if not k.startswith("_")}


def _all_set(mask, seen: dict[int, bool]) -> bool:
    """Whether a ``_key`` mask is all True; envs share one mask object across keys
    (the native env one per env, the shield one per step), so each is checked once."""
    key = id(mask)
    if key not in seen:
        seen[key] = bool(np.all(mask))
    return seen[key]


def _columns(infos: dict, n: int, seen: dict[int, bool]) -> tuple[list[str], list[list], list]:
    """Vector info (arrays over sub-envs) -> keys, one per-sub-env column per key, and
    the (key, mask, values) of keys present for only some sub-envs.

    Scalar arrays become NumPy scalars and row arrays row views, as a single env's info
    holds them (views of its fresh row).
    """
    keys, cols, partial = [], [], []
    for k, v in infos.items():
        if k.startswith("_") or k == "final_obs":
            continue
        mask = infos.get("_" + k)
        if mask is not None and not _all_set(mask, seen):
            partial.append((k, np.asarray(mask), v))
            continue
        if isinstance(v, dict):
            sub_keys, sub_cols, sub_partial = _columns(v, n, seen)
            col = [dict(zip(sub_keys, row, strict=True)) for row in zip(*sub_cols, strict=True)] \
                if sub_keys else [{} for _ in range(n)]
            for sk, smask, sv in sub_partial:
                for i in np.flatnonzero(smask):
                    col[i][sk] = _item(sv, i)
        else:
            col = list(np.asarray(v))  # NumPy scalars or row views: what a single env's info holds
        keys.append(k)
        cols.append(col)
    return keys, cols, partial


def _item(v, i: int):
    return v[i]


def split_infos(infos: dict, n: int, extra: Sequence[tuple[str, list]] = ()) -> list[dict]:
    """Gymnasium vector info -> one dict per sub-env (what a single env would return):
    a key whose ``_key`` mask is False for a sub-env is absent from that sub-env's dict.

    :param extra: (key, per-sub-env values) added after the env's keys.
    """
    keys, cols, partial = _columns(infos, n, {})
    if not partial:  # the usual case: every key for every sub-env, one zip for all
        keys += [k for k, _ in extra]
        cols += [col for _, col in extra]
    out = [dict(zip(keys, row, strict=True)) for row in zip(*cols, strict=True)] if keys \
        else [{} for _ in range(n)]
    if partial:
        for k, mask, v in partial:
            for i in np.flatnonzero(mask):
                out[i][k] = _item(v, i)
        for k, col in extra:
            for i in range(n):
                out[i][k] = col[i]
    return out


def _base(env) -> SameStepTunnelFlightVectorEnv:
    base = env.unwrapped
    if not isinstance(base, SameStepTunnelFlightVectorEnv):
        raise TypeError(
            f"TunnelFlightSB3VecEnv needs a SameStepTunnelFlightVectorEnv (optionally wrapped, "
            f"e.g. by CBFShieldVector), got {type(base).__name__}"
        )
    return base


class TunnelFlightSB3VecEnv(VecEnv):
    """SB3 VecEnv over a same-step-autoreset TunnelFlight vector env (module docstring).

    :param venv: ``SameStepTunnelFlightVectorEnv``, optionally wrapped by Gymnasium vector
        wrappers that keep same-step semantics (``CBFShieldVector``).
    :param info_keywords: info keys copied into Monitor's ``episode`` dict at episode ends.
    :param info_keys: None (every key the env and shield return, as DummyVecEnv has them), or
        the env's info keys each sub-env's dict keeps (with ``info_keywords`` and SB3's own:
        ``TimeLimit.truncated``, ``episode``, ``terminal_observation``). Training keeps what its
        learner reads (``train.envs.train_info_keys``): PPO behind the shield ran 1.04-1.09x
        faster than with all 22 keys (``bench/train_throughput.py``).
    """

    def __init__(self, venv: gym.vector.VectorEnv, info_keywords: Sequence[str] = ("episode_cost",),
                 info_keys: Sequence[str] | None = None):
        self.venv = venv
        self._base = _base(venv)
        self.info_keywords = tuple(info_keywords)
        if info_keys is not None and (isinstance(info_keys, str) or not all(isinstance(k, str) for k in info_keys)):
            raise ValueError(f"info_keys must be None or a sequence of key names, got {info_keys!r}")
        self.info_keys = None if info_keys is None else tuple(dict.fromkeys((*info_keys, *self.info_keywords)))
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        n = self.num_envs
        self._ep_return = np.zeros(n)  # float64 running sums, as Monitor sums Python floats
        self._ep_length = np.zeros(n, dtype=np.int64)
        self._t_start = time.time()
        self._actions: np.ndarray | None = None
        self._shielded = _is_shielded(venv)

    @property
    def reset_infos(self) -> list[dict]:
        """Per-sub-env info of its last reset, as DummyVecEnv keeps it. Autoreset infos are
        built here, on access, not every step (PPO never reads them)."""
        if self._pending_reset:
            groups: dict[int, tuple[np.ndarray, list[tuple[int, int]]]] = {}
            for i, (buf, j) in self._pending_reset.items():
                groups.setdefault(id(buf), (buf, []))[1].append((i, j))
            for buf, pairs in groups.values():
                infos = split_infos(reset_infos_of(self._base, buf), buf.shape[0])
                for i, j in pairs:
                    self._reset_infos[i] = infos[j]
            self._pending_reset = {}
        return self._reset_infos

    @reset_infos.setter
    def reset_infos(self, value: list[dict]) -> None:
        self._reset_infos = value
        self._pending_reset: dict[int, tuple[np.ndarray, int]] = {}  # env -> (info rows, row)

    # -- the VecEnv protocol --------------------------------------------------------------
    def reset(self):
        seeds = self._seeds
        if any(s is not None for s in seeds) and any(s is None for s in seeds):
            raise ValueError(f"seed every sub-env or none (VecEnv.seed does); got seeds {seeds}")
        if any(self._options):
            raise ValueError(f"reset options are not supported by TunnelFlight, got {self._options}")
        obs, infos = self.venv.reset(seed=None if seeds[0] is None else [int(s) for s in seeds])
        self.reset_infos = split_infos(infos, self.num_envs)
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        self._reset_seeds()
        self._reset_options()
        return np.array(obs, dtype=np.float32, copy=True)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_async must be called before step_wait")
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        self._actions = None
        rewards = np.asarray(rewards, dtype=np.float64)
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        self._ep_return += rewards
        self._ep_length += 1
        timeouts = (truncated & ~terminated).tolist()
        per_env = split_infos(self._kept(infos), self.num_envs, extra=(("TimeLimit.truncated", timeouts),))
        ended = np.flatnonzero(dones)
        if ended.size:
            t = round(time.time() - self._t_start, 6)
            final_obs = infos["final_obs"]
            for i in ended.tolist():
                info = per_env[i]
                ep = {"r": round(float(self._ep_return[i]), 6), "l": int(self._ep_length[i]), "t": t}
                for key in self.info_keywords:
                    ep[key] = info[key]
                # Monitor's key order: the env's keys, episode, then DummyVecEnv's two.
                del info["TimeLimit.truncated"]
                info["episode"] = ep
                info["TimeLimit.truncated"] = timeouts[i]
                info["terminal_observation"] = final_obs[i]
                self._ep_return[i] = 0.0
                self._ep_length[i] = 0
            buf = self._base.last_reset_buf
            for j, i in enumerate(self._base.last_reset_rows.tolist()):
                self._pending_reset[i] = (buf, j)
        return (np.array(obs, dtype=np.float32, copy=True), rewards.astype(np.float32),
                dones, per_env)

    def _kept(self, infos: dict) -> dict:
        """The vector info with only ``info_keys`` (and their masks), in the env's order."""
        if self.info_keys is None:
            return infos
        keep = set(self.info_keys)
        return {k: v for k, v in infos.items() if (k[1:] if k.startswith("_") else k) in keep}

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the vector env (first wrapper that has it): shared by all sub-envs."""
        value = _find_attr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the vector env; only for all sub-envs at once."""
        if len(list(self._get_indices(indices))) != self.num_envs:
            raise ValueError("the native vector env holds one attribute for all sub-envs; "
                             f"set_attr({attr_name!r}) must target every index")
        setattr(self._base, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs):
        raise NotImplementedError(
            f"env_method({method_name!r}): the native vector env has no per-sub-env env objects; "
            "use --vec-env dummy for code that calls methods of single envs"
        )

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Monitor: True (this VecEnv adds Monitor's episode info); CBFShield: True when shielded."""
        from stable_baselines3.common.monitor import Monitor

        from tunnel_env.shield import CBFShield

        wrapped = (issubclass(Monitor, wrapper_class)
                   or (self._shielded and issubclass(CBFShield, wrapper_class)))
        return [wrapped for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs


def _find_attr(env, name: str):
    while True:
        if name in getattr(env, "__dict__", {}) or hasattr(type(env), name):
            return getattr(env, name)
        inner = getattr(env, "env", None)
        if inner is None or inner is env:
            raise AttributeError(f"the vector env has no attribute {name!r}")
        env = inner


def _is_shielded(venv) -> bool:
    from tunnel_env.shield import CBFShieldVector

    env = venv
    while env is not None:
        if isinstance(env, CBFShieldVector):
            return True
        env = getattr(env, "env", None)
    return False


def make_native_sb3_vec_env(n_envs: int, env_kwargs: dict, seed: int | None = None,
                            shield: bool = False, shield_penalty: float = 0.0,
                            shield_penalty_mode: str = "subtract",
                            info_keywords: Sequence[str] = ("episode_cost",),
                            info_keys: Sequence[str] | None = None) -> TunnelFlightSB3VecEnv:
    """The SB3 VecEnv of ``n_envs`` native TunnelFlight sub-envs, optionally shielded.

    :param env_kwargs: ``gym.make`` keywords of the single env: ``TunnelFlightConfig``
        fields and ``max_episode_steps`` (default: the registration's 1000).
    :param seed: sub-env i is seeded ``seed + i`` at the first reset (None: unseeded).
    :param shield: wrap in ``CBFShieldVector`` (default barrier preset) with ``shield_penalty``
        applied as ``shield_penalty_mode`` says.
    :param info_keys: the info keys each sub-env's dict keeps (``TunnelFlightSB3VecEnv``).
    """
    import tunnel_env  # noqa: F401  (registers TunnelFlight-v1)

    kw = dict(env_kwargs)
    max_steps = kw.pop("max_episode_steps", gym.spec(TUNNEL_ENV_ID).max_episode_steps)
    env_keys = None
    if info_keys is not None and not isinstance(info_keys, str):
        from tunnel_env.safety.wrappers import INFO_KEYS as SHIELD_KEYS

        unknown = sorted(set(info_keys) - set(INFO_KEYS) - (set(SHIELD_KEYS) if shield else set()))
        if unknown:
            raise ValueError(f"info_keys {unknown} are not keys of this env's info; allowed: "
                             f"{list(INFO_KEYS) + (list(SHIELD_KEYS) if shield else [])}")
        # the env builds only the keys the adapter keeps
        env_keys = [k for k in (*info_keys, *info_keywords) if k in INFO_KEYS]
    env: gym.vector.VectorEnv = SameStepTunnelFlightVectorEnv(
        num_envs=n_envs, max_episode_steps=max_steps, info_keys=env_keys, **kw)
    if shield:
        from tunnel_env.shield import CBFShieldVector

        env = CBFShieldVector(env, penalty=shield_penalty, penalty_mode=shield_penalty_mode)
    venv = TunnelFlightSB3VecEnv(env, info_keywords=info_keywords, info_keys=info_keys)
    if seed is not None:
        venv.seed(seed)
    return venv
