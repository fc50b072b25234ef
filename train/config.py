"""The training configuration: one typed, documented dataclass that the command line fills.

Each field's docstring (the string literal under it) is its ``--help`` text, CleanRL
style. Validation happens at construction and names the field and its allowed range.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field

SHIELD_MODES = ("none", "train", "deploy")
VEC_ENVS = ("auto", "native", "dummy")
ALGOS = ("ppo", "ppo_lag")
SHIELD_LEARN = ("sampled", "applied")
SHIELD_PENALTY_MODES = ("subtract", "scale")
CRASH_COSTS = ("none", "remaining")
LAG_COSTS = ("env", "shield")
SHAPING_AXES = ("xyz", "x", "x_yaw")
YAW_COMMANDS = ("policy", "zero")
TUNNEL_ENV_ID = "TunnelFlight-v1"


@dataclass(frozen=True)
class TrainConfig:
    """PPO (stable-baselines3) on TunnelFlight, with or without the CBF shield."""

    task: str = "bounding"
    """TunnelFlight task: bounding (Case I), hover (Case II) or proximity (Case III)"""
    shield: str = "none"
    """none: no shield; train: shield while learning and at evaluation; deploy: only at evaluation"""
    shield_penalty: float = 0.0
    """reward penalty per unit of shield correction (action-space norm), >= 0; only with --shield train"""
    shield_penalty_mode: str = "subtract"
    """how --shield-penalty p applies to a step's reward r with correction c: subtract (r - p c) or scale (r max(0, 1 - p c): a non-negative reward stays non-negative, so ending an episode early never pays)"""
    shield_penalty_ramp: float = 0.0
    """fraction of --total-timesteps over which the shield penalty rises linearly from 0 to --shield-penalty (a curriculum: tracking is learned before the penalty bites), in [0, 1]; 0: the whole penalty from the first step"""
    tracking_shaping: float = 0.0
    """training reward shaping k (reward per m of tracking error), >= 0: adds gamma Phi(s') - Phi(s) with Phi = -k times the distance to the reference (m), potential-based, so the optimal policy is unchanged (train.shaping); 0: off; TunnelFlight only"""
    tracking_shaping_axes: str = "xyz"
    """the tracking error's axes for --tracking-shaping: xyz, x (along the tunnel only) or x_yaw (along the tunnel, plus the yaw angle's magnitude in rad)"""
    yaw_command: str = "policy"
    """the yaw command the env receives: policy (the policy's 4th output) or zero (always 0, the heading held as the MPC baselines hold it; the 4th output is ignored while learning and by TrainedPolicy.predict); TunnelFlight only"""
    shield_learn: str = "sampled"
    """with --shield train, the action PPO learns from: sampled (its own Gaussian sample, as without a shield) or applied (the shield's action where it changed it, with its log-probability; train.applied_action, far-tail rows keep the sample; docs/training.md)"""
    algo: str = "ppo"
    """ppo: PPO; ppo_lag: PPO-Lagrangian (cost critic, Lagrange multiplier; needs --cost-limit)"""
    cost_limit: float | None = None
    """ppo_lag only (required there): per-episode cost limit d (sum of info['cost'] over an episode), >= 0"""
    lagrange_init: float = 0.0
    """ppo_lag: initial Lagrange multiplier, >= 0"""
    lagrange_ki: float = 0.01
    """ppo_lag: integral gain K_i of the PID multiplier update; with K_p = K_d = 0 the step of lambda <- max(0, lambda + K_i (J_c - d)), >= 0"""
    lagrange_kp: float = 0.0
    """ppo_lag: proportional gain K_p of the PID multiplier update, >= 0"""
    lagrange_kd: float = 0.0
    """ppo_lag: derivative gain K_d of the PID multiplier update (on cost increases), >= 0"""
    lag_cost: str = "env"
    """ppo_lag: the per-step cost the limit applies to: env (info['cost'], the env's safety cost) or shield (1 on a step where the shield changed the action or the env's cost is 1: a limit on the intervention rate; needs --shield train)"""
    crash_cost: str = "none"
    """ppo_lag: cost of an episode that terminates before its time limit (a crash): none, or remaining (each step left to the limit counts as a cost step, so that ending an episode early never lowers its cost)"""
    env_id: str = TUNNEL_ENV_ID
    """Gymnasium id; anything but TunnelFlight-v1 (e.g. Pendulum-v1) ignores task/shield/env_kwargs"""
    env_kwargs: dict[str, typing.Any] = field(default_factory=dict)
    """extra keywords for gym.make, as JSON, e.g. '{"wind": false}'"""
    randomize: bool = True
    """TunnelFlight randomize=True while learning (random start and reference phase)"""
    total_timesteps: int = 200_000
    """environment steps to train for, summed over all envs (> 0)"""
    seed: int = 0
    """seed of the policy, the training envs (seed + i) and the evaluation env (seed + 10_000)"""
    vec_env: str = "auto"
    """training vec env: native (batched TunnelFlight, one numba call per step), dummy (SB3 DummyVecEnv of single envs), auto (native for TunnelFlight-v1, else dummy)"""
    n_envs: int = 32
    """parallel environments (sub-envs of the training vec env), 1..256"""
    n_steps: int = 64
    """PPO rollout length per env (n_steps * n_envs must be divisible by batch_size)"""
    batch_size: int = 512
    """PPO minibatch size"""
    n_epochs: int = 10
    """PPO epochs per rollout"""
    learning_rate: float = 6e-4
    """Adam step size, (0, 1)"""
    gamma: float = 0.99
    """discount factor, (0, 1]"""
    gae_lambda: float = 0.95
    """GAE lambda, [0, 1]"""
    clip_range: float = 0.2
    """PPO clipping, (0, 1)"""
    ent_coef: float = 0.0
    """entropy bonus, >= 0"""
    net_arch: tuple[int, ...] = (64, 64)
    """hidden layer sizes of the policy and value MLPs, e.g. 64,64"""
    normalize: bool = True
    """VecNormalize observations and rewards (statistics saved with the model)"""
    eval_freq: int = 20_000
    """evaluate every this many total env steps (> 0)"""
    n_eval_episodes: int = 3
    """episodes per periodic evaluation (>= 1), deterministic policy"""
    checkpoint_freq: int = 20_000
    """save a checkpoint every this many total env steps (> 0)"""
    device: str = "cpu"
    """torch device for the policy"""
    torch_threads: int = 1
    """torch intra-op threads (1 is fastest for small MLPs on a shared CPU), 1..64"""
    progress_bar: bool = True
    """show a progress bar while training"""

    def __post_init__(self) -> None:
        _choice("shield", self.shield, SHIELD_MODES)
        _choice("vec_env", self.vec_env, VEC_ENVS)
        _choice("algo", self.algo, ALGOS)
        _choice("shield_learn", self.shield_learn, SHIELD_LEARN)
        _choice("shield_penalty_mode", self.shield_penalty_mode, SHIELD_PENALTY_MODES)
        _choice("tracking_shaping_axes", self.tracking_shaping_axes, SHAPING_AXES)
        _choice("yaw_command", self.yaw_command, YAW_COMMANDS)
        if self.shield_learn == "applied" and self.shield != "train":
            raise ValueError(f"shield_learn 'applied' needs shield='train' (the shield in the "
                             f"training env), got shield={self.shield!r}")
        if self.algo == "ppo_lag":
            c = self.cost_limit
            if isinstance(c, bool) or not isinstance(c, (int, float)) or not (math.isfinite(c) and c >= 0):
                raise ValueError(f"cost_limit must be a finite number >= 0 with algo='ppo_lag' "
                                 f"(per-episode cost), got {c!r}")
        elif self.cost_limit is not None:
            raise ValueError("cost_limit only applies with algo='ppo_lag'")
        _choice("crash_cost", self.crash_cost, CRASH_COSTS)
        if self.crash_cost != "none" and self.algo != "ppo_lag":
            raise ValueError(f"crash_cost {self.crash_cost!r} only applies with algo='ppo_lag'")
        _choice("lag_cost", self.lag_cost, LAG_COSTS)
        if self.lag_cost != "env" and (self.algo != "ppo_lag" or self.shield != "train"):
            raise ValueError(f"lag_cost {self.lag_cost!r} needs algo='ppo_lag' and shield='train', "
                             f"got algo={self.algo!r}, shield={self.shield!r}")
        if self.vec_env == "native" and self.env_id != TUNNEL_ENV_ID:
            raise ValueError(f"vec_env 'native' needs env_id {TUNNEL_ENV_ID!r}, got {self.env_id!r}; "
                             "use vec_env 'dummy' or 'auto'")
        if self.env_id == TUNNEL_ENV_ID:
            from tunnel_env.config import TASKS

            _choice("task", self.task, TASKS)
        elif self.shield != "none":
            raise ValueError(f"shield must be 'none' for env_id {self.env_id!r} (the shield needs TunnelFlight)")
        elif self.yaw_command != "policy":
            raise ValueError(f"yaw_command must be 'policy' for env_id {self.env_id!r} (it is TunnelFlight's 4th action)")
        if self.shield_penalty and self.shield != "train":
            raise ValueError("shield_penalty only applies with shield='train'")
        if self.shield_penalty_mode != "subtract" and not self.shield_penalty:
            raise ValueError(f"shield_penalty_mode {self.shield_penalty_mode!r} needs a shield_penalty > 0")
        r = self.shield_penalty_ramp
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 <= r <= 1.0:
            raise ValueError(f"shield_penalty_ramp must be a number in [0, 1], got {self.shield_penalty_ramp!r}")
        if self.shield_penalty_ramp and not self.shield_penalty:
            raise ValueError("shield_penalty_ramp needs a shield_penalty > 0")
        if not isinstance(self.env_kwargs, dict):
            raise ValueError(f"env_kwargs must be a dict, got {self.env_kwargs!r}")
        if self.env_id == TUNNEL_ENV_ID:  # each said once: a second copy could disagree
            for key in ("task", "randomize"):
                if key in self.env_kwargs:
                    raise ValueError(f"env_kwargs must not set {key!r} (got {self.env_kwargs[key]!r}): "
                                     f"it is the {key} field itself (--{key})")
        _int_range("total_timesteps", self.total_timesteps, 1, 10**10)
        _int_range("seed", self.seed, 0, 2**31 - 1)
        _int_range("n_envs", self.n_envs, 1, 256)
        _int_range("n_steps", self.n_steps, 2, 10**6)
        _int_range("batch_size", self.batch_size, 2, 10**7)
        _int_range("n_epochs", self.n_epochs, 1, 1000)
        _int_range("eval_freq", self.eval_freq, 1, 10**10)
        _int_range("n_eval_episodes", self.n_eval_episodes, 1, 10_000)
        _int_range("checkpoint_freq", self.checkpoint_freq, 1, 10**10)
        _int_range("torch_threads", self.torch_threads, 1, 64)
        _open("learning_rate", self.learning_rate, 0.0, 1.0)
        _open("clip_range", self.clip_range, 0.0, 1.0)
        if not (0.0 < self.gamma <= 1.0):
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if not (0.0 <= self.gae_lambda <= 1.0):
            raise ValueError(f"gae_lambda must be in [0, 1], got {self.gae_lambda}")
        if self.tracking_shaping_axes != "xyz" and not self.tracking_shaping:
            raise ValueError(f"tracking_shaping_axes {self.tracking_shaping_axes!r} needs a tracking_shaping > 0")
        if self.tracking_shaping and not self.is_tunnel:
            raise ValueError(f"tracking_shaping needs env_id {TUNNEL_ENV_ID!r} (it reads the tracking error), "
                             f"got {self.env_id!r}")
        for name in ("ent_coef", "shield_penalty", "tracking_shaping", "lagrange_init", "lagrange_ki", "lagrange_kp",
                     "lagrange_kd"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if (self.n_steps * self.n_envs) % self.batch_size:
            raise ValueError(
                f"n_steps * n_envs ({self.n_steps * self.n_envs}) must be divisible by "
                f"batch_size ({self.batch_size})"
            )
        if not self.net_arch or any(not isinstance(n, int) or n < 1 for n in self.net_arch):
            raise ValueError(f"net_arch must be positive ints, got {self.net_arch!r}")

    @property
    def is_tunnel(self) -> bool:
        return self.env_id == TUNNEL_ENV_ID

    @property
    def resolved_vec_env(self) -> str:
        """``native`` or ``dummy`` (``auto`` resolved by env_id)."""
        if self.vec_env == "auto":
            return "native" if self.is_tunnel else "dummy"
        return self.vec_env

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """Rebuild from ``config.json``; unknown keys are an error, not ignored."""
        allowed = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"unknown training config key(s) {unknown}; allowed: {sorted(allowed)}")
        data = dict(data)
        if "net_arch" in data:
            data["net_arch"] = tuple(data["net_arch"])
        return cls(**data)

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)


def field_docs() -> dict[str, str]:
    """Field name -> the docstring under it (read from the source, so help never drifts)."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(TrainConfig)))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = nxt.value.value
    return docs


def _bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def _json_dict(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"env_kwargs must be a JSON object: {err}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"env_kwargs must be a JSON object, got {text!r}")
    return value


def _int_tuple(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated ints, got {text!r}") from None


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """One ``--field-name`` option per TrainConfig field, typed, with its docstring as help."""
    docs = field_docs()
    hints = typing.get_type_hints(TrainConfig)
    defaults = TrainConfig()
    for f in dataclasses.fields(TrainConfig):
        hint = hints[f.name]
        kind = {bool: _bool, int: int, float: float, str: str}.get(hint)
        if f.name == "env_kwargs":
            kind = _json_dict
        elif f.name == "net_arch":
            kind = _int_tuple
        elif f.name == "cost_limit":
            kind = float
        default = getattr(defaults, f.name)
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            dest=f.name,
            type=kind,
            default=None,  # None = not given, so --resume can tell overrides apart
            metavar=f.name.upper() if hint is not bool else "BOOL",
            choices={"shield": SHIELD_MODES, "vec_env": VEC_ENVS, "algo": ALGOS,
                     "shield_learn": SHIELD_LEARN}.get(f.name),
            help=f"{docs.get(f.name, '')} (default: {default!r})",
        )


def config_from_args(args: argparse.Namespace, base: TrainConfig | None = None) -> TrainConfig:
    """Fields given on the command line override ``base`` (default: the dataclass defaults)."""
    base = base or TrainConfig()
    given = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(TrainConfig)
        if getattr(args, f.name, None) is not None
    }
    return dataclasses.replace(base, **given)


def _choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def _int_range(name: str, value, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an int in [{lo}, {hi}], got {value!r}")


def _open(name: str, value, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo < value < hi):
        raise ValueError(f"{name} must be in ({lo}, {hi}), got {value!r}")
