"""Environment construction for training and evaluation, one place for both.

Training envs (``make_vec_env``), by ``cfg.vec_env``:

* ``native`` (the default for TunnelFlight): ``tunnelflight.train.vec_env.TunnelFlightSB3VecEnv`` over
  the batched ``TunnelFlightVectorEnv`` (+ ``CBFShieldVector`` when ``shield == "train"``),
  returning what the dummy path returns for the same seeds, several times faster; each
  sub-env's info keeps only the keys the learner reads (``train_info_keys``).
* ``dummy`` (the only choice for other Gymnasium ids): ``gym.make`` (+ ``CBFShield``) +
  ``Monitor`` in a ``FreshInfoDummyVecEnv`` (DummyVecEnv without the per-step deep copy
  of the infos).

The trainer wraps either in VecNormalize. Evaluation envs: the benchmark task as
published (``randomize=False``), shielded when ``shield in ("train", "deploy")``.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym

from tunnelflight.train.config import TrainConfig

EVAL_SEED_OFFSET = 10_000


def env_kwargs(cfg: TrainConfig, training: bool) -> dict:
    """Keywords for ``gym.make``: the task and randomisation for TunnelFlight, else only env_kwargs."""
    if not cfg.is_tunnel:
        return dict(cfg.env_kwargs)
    kw = {"task": cfg.task, "randomize": bool(cfg.randomize and training)}
    kw.update(cfg.env_kwargs)
    return kw


def shielded(cfg: TrainConfig, training: bool) -> bool:
    """Whether the CBF shield wraps the env in this phase."""
    if cfg.shield == "none":
        return False
    return cfg.shield == "train" or not training


def build_env(env_id: str = "TunnelFlight-v1", shield: bool = False, shield_penalty: float = 0.0,
              shield_penalty_mode: str = "subtract", **make_kwargs) -> gym.Env:
    """``gym.make(env_id, **make_kwargs)``, behind the CBF shield when ``shield``: the one
    place a single env is built (training, evaluation, videos, shipped policies).

    :param shield_penalty: reward penalty per unit of shield correction; 0 at deployment,
        where the shield only filters actions.
    :param shield_penalty_mode: how it applies ("subtract" or "scale", ``CBFShield``).
    """
    import tunnel_env  # noqa: F401  (registers TunnelFlight-v1)

    env = gym.make(env_id, **make_kwargs)
    if shield:
        from tunnel_env.shield import CBFShield

        env = CBFShield(env, penalty=shield_penalty, penalty_mode=shield_penalty_mode)
    return env


def make_env(cfg: TrainConfig, training: bool, monitor: bool = True, **overrides) -> gym.Env:
    """One environment as the run uses it (``build_env`` with the run's keywords).

    :param training: the learning env (randomised, penalty) or the evaluation env.
    :param monitor: add SB3's Monitor (episode return, length and, for TunnelFlight, cost).
    :param overrides: extra ``gym.make`` keywords on top of the run's (e.g. ``render_mode``).
    """
    env = build_env(cfg.env_id, shield=shielded(cfg, training),
                    shield_penalty=cfg.shield_penalty if training else 0.0,
                    shield_penalty_mode=cfg.shield_penalty_mode, **{**env_kwargs(cfg, training), **overrides})
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env, info_keywords=("episode_cost",) if cfg.is_tunnel else ())
    return env


def make_vec_env(cfg: TrainConfig, training: bool, n_envs: int | None = None, seed: int | None = None):
    """The SB3 VecEnv of ``n_envs`` envs seeded ``seed + i`` (seeds apply at the first reset).

    :param n_envs: default ``cfg.n_envs``.
    :param seed: default ``cfg.seed``.
    """
    n = cfg.n_envs if n_envs is None else n_envs
    base = cfg.seed if seed is None else seed
    if cfg.resolved_vec_env == "native":
        from tunnelflight.train.vec_env import make_native_sb3_vec_env

        venv = make_native_sb3_vec_env(
            n, env_kwargs(cfg, training), seed=base, shield=shielded(cfg, training),
            shield_penalty=cfg.shield_penalty if training else 0.0, shield_penalty_mode=cfg.shield_penalty_mode,
            info_keys=train_info_keys(cfg))
    else:
        venv = make_dummy_vec_env(cfg, training, n, base)
    if training and cfg.tracking_shaping:
        from tunnelflight.train.shaping import TrackingShaping

        venv = TrackingShaping(venv, cfg.tracking_shaping, cfg.gamma, cfg.tracking_shaping_axes)
    if cfg.yaw_command == "zero":
        from tunnelflight.train.yaw import ZeroYawCommand

        venv = ZeroYawCommand(venv)
    return venv


def train_info_keys(cfg: TrainConfig) -> tuple[str, ...]:
    """The info keys the run's learner reads (on the native vec env each sub-env's info keeps
    only these and SB3's own): Monitor's episode cost, PPO-Lagrangian's step cost (and the
    shield's intervention flag for ``lag_cost="shield"``), the applied-action mode's action."""
    keys = ["episode_cost"]
    if cfg.algo == "ppo_lag":
        keys += ["cost"] + (["shield_intervened"] if cfg.lag_cost == "shield" else [])
    if cfg.shield_learn == "applied":
        keys.append("shield_action")
    return tuple(keys)


def shield_wrappers(venv) -> list:
    """Every CBF shield wrapper (``CBFShield`` or ``CBFShieldVector``) under an SB3 VecEnv, its
    wrappers and sub-envs included."""
    from tunnel_env.shield import CBFShield, CBFShieldVector

    found, stack, seen = [], [venv], set()
    while stack:
        obj = stack.pop()
        if obj is None or id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, (CBFShield, CBFShieldVector)):
            found.append(obj)
        own = getattr(obj, "__dict__", {})  # not __getattr__'s forwarding to the wrapped env
        stack.extend(own.get(name) for name in ("venv", "env"))
        stack.extend(own.get("envs") or ())
    return found


def ramped_penalty(penalty: float, ramp_steps: int, num_timesteps: int) -> float:
    """The shield penalty after ``num_timesteps`` env steps when it rises linearly from 0 to
    ``penalty`` over the first ``ramp_steps`` (``TrainConfig.shield_penalty_ramp``)."""
    return penalty if ramp_steps <= 0 else penalty * min(1.0, num_timesteps / ramp_steps)


def make_dummy_vec_env(cfg: TrainConfig, training: bool, n: int, base: int):
    """FreshInfoDummyVecEnv of ``n`` single envs (``make_env``) seeded ``base + i``."""
    fns: list[Callable[[], gym.Env]] = [
        (lambda: make_env(cfg, training)) for _ in range(n)
    ]
    venv = _fresh_info_dummy_vec_env_class()(fns)
    venv.seed(base)
    return venv


_FRESH_INFO_CLASS = None


def _fresh_info_dummy_vec_env_class():
    """``FreshInfoDummyVecEnv``, defined on first use (stable-baselines3 is imported lazily here).

    SB3's ``DummyVecEnv.step_wait`` returns ``copy.deepcopy`` of all infos every step. For
    TunnelFlight's info (15 entries, 8 arrays, a nested ``forces_n`` dict; about 40 objects)
    that deep copy was the largest single overhead of PPO training: about 1.1 s of 5.1 s in
    a profiled 8192-step learn, i.e. most of the gap to Pendulum-v1, whose info is empty.
    The copy is not needed by the envs made here: TunnelFlight builds a fresh info dict
    per step from a fresh copy of its info row (``TunnelFlightEnv._make_info``), and
    Monitor/TimeLimit/the shield only add fresh entries, so no env mutates an info it
    has returned. The one-level copy of each dict kept below still separates the
    returned dicts from the vec env's own buffer (VecNormalize writes into them).
    Everything else, resets and ``terminal_observation`` included, is DummyVecEnv's.
    """
    global _FRESH_INFO_CLASS
    if _FRESH_INFO_CLASS is not None:
        return _FRESH_INFO_CLASS
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv

    class FreshInfoDummyVecEnv(DummyVecEnv):
        """DummyVecEnv whose ``step_wait`` copies the info dicts one level deep, not deeply."""

        def step_wait(self):
            for i, env in enumerate(self.envs):
                obs, self.buf_rews[i], terminated, truncated, info = env.step(self.actions[i])
                self.buf_dones[i] = terminated or truncated
                # SB3's VecEnv API: the time-limit flag and, at an episode end, the final
                # observation in the info, then an automatic reset.
                info["TimeLimit.truncated"] = truncated and not terminated
                if self.buf_dones[i]:
                    info["terminal_observation"] = obs
                    obs, self.reset_infos[i] = env.reset()
                self.buf_infos[i] = info
                self._save_obs(i, obs)
            return (self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones),
                    [dict(info) for info in self.buf_infos])

    _FRESH_INFO_CLASS = FreshInfoDummyVecEnv
    return FreshInfoDummyVecEnv
