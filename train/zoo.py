"""The rl-zoo3 hyperparameter files (``train/hyperparams/*.yml``), written from ``TrainConfig``.

rl-zoo3 reads its hyperparameters from YAML, ``python -m train`` from ``TrainConfig``'s
defaults; writing the files from the dataclass keeps the two clients training the same PPO.
After changing a default, rewrite them (tests/test_zoo.py fails until then):

    python -m tunnelflight.train.zoo --write
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tunnelflight.train.config import TUNNEL_ENV_ID, TrainConfig

# file name -> (shield wrapper or None, the header comment after the first line)
FILES = {
    "ppo": (None, "With the CBF shield in the loop use ppo_shield.yml (the same values plus env_wrapper)."),
    "ppo_shield": ("tunnel_env.shield.CBFShield",
                   "The CBF shield (default barrier preset) wraps every training env: the --shield\n"
                   "train mode of tunnelflight-train."),
}
_TASK = {"ppo": "bounding", "ppo_shield": "proximity"}  # the example command's task


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):  # PyYAML reads 6e-4 as a string: tag it
        return f"!!float {v:g}"
    if isinstance(v, str):
        return f"'{v}'"
    return str(v)


def hyperparams(cfg: TrainConfig) -> dict[str, object]:
    """rl-zoo3's PPO hyperparameters for ``cfg``, under rl-zoo3's names."""
    return {
        "n_envs": cfg.n_envs,
        "n_timesteps": cfg.total_timesteps,
        "policy": "MlpPolicy",
        "normalize": cfg.normalize,
        "n_steps": cfg.n_steps,
        "batch_size": cfg.batch_size,
        "n_epochs": cfg.n_epochs,
        "learning_rate": cfg.learning_rate,
        "gamma": cfg.gamma,
        "gae_lambda": cfg.gae_lambda,
        "clip_range": cfg.clip_range,
        "ent_coef": cfg.ent_coef,
        "policy_kwargs": f"dict(net_arch={list(cfg.net_arch)})",
    }


def render(name: str, cfg: TrainConfig | None = None) -> str:
    """The text of ``<name>.yml`` for ``cfg`` (default: ``TrainConfig()``)."""
    wrapper, note = FILES[name]
    cfg = TrainConfig() if cfg is None else cfg
    lines = [f"# rl-zoo3 hyperparameters for {TUNNEL_ENV_ID}: TrainConfig's defaults (tunnelflight-train),",
             "# written by python -m tunnelflight.train.zoo --write; do not edit by hand.",
             "#",
             f"#   python -m rl_zoo3.train --algo ppo --env {TUNNEL_ENV_ID} --gym-packages tunnel_env \\",
             f"#       --conf-file $(tunnelflight-train --print-hyperparams {name}) "
             f"--env-kwargs task:\"'{_TASK[name]}'\" randomize:True",
             "#",
             *(f"# {line}" for line in note.splitlines()),
             f"{TUNNEL_ENV_ID}:"]
    if wrapper is not None:
        lines += ["  env_wrapper:", f"    - {wrapper}"]
    lines += [f"  {k}: {_value(v)}" for k, v in hyperparams(cfg).items()]
    return "\n".join(lines) + "\n"


def folder() -> Path:
    """``train/hyperparams/`` of this package (where the shipped files live)."""
    return Path(__file__).resolve().parent / "hyperparams"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tunnelflight.train.zoo", description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help="rewrite the files (default: print them)")
    args = p.parse_args(argv)
    for name in FILES:
        if args.write:
            (folder() / f"{name}.yml").write_text(render(name))
            print(folder() / f"{name}.yml")
        else:
            sys.stdout.write(f"--- {name}.yml\n{render(name)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
