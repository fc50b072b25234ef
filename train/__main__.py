"""Command line: ``python -m train`` (console script ``tunnelflight-train``).

    python -m train --task bounding --shield none --total-timesteps 300000 --seed 1 \\
        --run-dir runs/bounding_none
    python -m train --run-dir runs/bounding_none --resume            # after an interruption
    python -m train --run-dir runs/bounding_none --resume --total-timesteps 500000  # extend
    python -m train --list-policies                                  # the shipped policies
    python -m train --print-hyperparams ppo                          # rl-zoo3 --conf-file path
    python -m train --seeds 0-4 --workers 2 --task bounding --run-dir runs/bounding  # sweep

Every ``TrainConfig`` field is an option (``--help`` lists them with their docs).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from tunnelflight.train.config import TrainConfig, add_config_arguments, config_from_args
from tunnelflight.train.run_dir import CheckpointError

LEARN_EXTRA = "pip install 'tunnelflight[learn]'"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m train",
        description="PPO (stable-baselines3) on TunnelFlight, with or without the CBF shield. "
                    f"Training needs the learn extra ({LEARN_EXTRA}). The run folder's layout "
                    "and the training setup: python -m pydoc tunnelflight.train.run_dir, tunnelflight.train.config.",
    )
    parser.add_argument("--run-dir", default=None,
                        help="run directory (created; must not hold a run unless --resume); "
                             "required to train")
    parser.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    parser.add_argument("--list-policies", action="store_true",
                        help="print the shipped policies (tunnelflight.train.load_policy(name)) and exit")
    parser.add_argument("--print-hyperparams", metavar="NAME", default=None,
                        help="print the path of the shipped rl-zoo3 hyperparameter file NAME "
                             "(ppo, ppo_shield) and exit, e.g. for --conf-file")
    add_config_arguments(parser)
    from tunnelflight.train.sweep import add_sweep_arguments

    add_sweep_arguments(parser)
    return parser


def _flag_message(err: BaseException) -> str:
    """A TrainConfig message starts with the field name: say the option the user typed."""
    text = " ".join(str(err).split())
    for f in dataclasses.fields(TrainConfig):
        if text.startswith(f.name + " "):
            return "--" + f.name.replace("_", "-") + text[len(f.name):]
    return text


def _list_policies() -> None:
    from tunnelflight.train.shipped import policy_configs

    for name, cfg in policy_configs():
        print(f"{name}\ttask={cfg.get('task')}\tshield={cfg.get('shield')}")


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), train, print the summary; returns an exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list_policies:
        _list_policies()
        return 0
    if args.print_hyperparams is not None:
        from tunnelflight.train.shipped import hyperparams_path

        try:
            print(hyperparams_path(args.print_hyperparams))
        except KeyError as err:
            print(f"error: --print-hyperparams: {err.args[0]}", file=sys.stderr)
            return 2
        return 0
    if args.run_dir is None:
        print("error: --run-dir is required to train (or pass --list-policies / "
              "--print-hyperparams NAME)", file=sys.stderr)
        return 2
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as err:
        print(f"error: training needs the learn extra ({LEARN_EXTRA}): {err}", file=sys.stderr)
        return 2
    from tunnelflight.train.preflight import PreflightError, preflight
    from tunnelflight.train.trainer import start_or_resume

    try:
        if any(getattr(args, a) is not None for a in ("seeds", "workers", "backend", "address")):
            from tunnelflight.train.sweep import sweep_main

            return sweep_main(args, config_from_args(args))
        if args.resume:
            overrides = {
                f.name: getattr(args, f.name)
                for f in dataclasses.fields(TrainConfig)
                if getattr(args, f.name) is not None
            }
            preflight(None, args.run_dir, resume=True, device=overrides.get("device"))
            summary = start_or_resume(None, args.run_dir, resume=True, overrides=overrides)
        else:
            cfg = config_from_args(args)
            preflight(cfg, args.run_dir, resume=False)
            summary = start_or_resume(cfg, args.run_dir, resume=False)
    except (ValueError, TypeError, FileExistsError, CheckpointError, PreflightError) as err:
        print(f"error: {_flag_message(err)}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
