"""Command line: ``python -m train`` (console script ``tunnelflight-train``).

    python -m train --task bounding --shield none --total-timesteps 300000 --seed 1 \\
        --run-dir runs/bounding_none
    python -m train --run-dir runs/bounding_none --resume            # after an interruption
    python -m train --run-dir runs/bounding_none --resume --total-timesteps 500000  # extend
    python -m train --seeds 0-4 --workers 2 --task bounding --run-dir runs/bounding  # sweep

Every ``TrainConfig`` field is an option (``--help`` lists them with their docs).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from train.config import TrainConfig, add_config_arguments, config_from_args
from train.run_dir import CheckpointError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m train",
        description="PPO (stable-baselines3) on TunnelFlight, with or without the CBF shield.",
    )
    parser.add_argument("--run-dir", required=True, help="run directory (created; must not hold a run unless --resume)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    add_config_arguments(parser)
    from train.sweep import add_sweep_arguments

    add_sweep_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), train, print the summary; returns an exit code."""
    from train.trainer import start_or_resume

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if any(getattr(args, a) is not None for a in ("seeds", "workers", "backend", "address")):
            from train.sweep import sweep_main

            return sweep_main(args, config_from_args(args))
        if args.resume:
            overrides = {
                f.name: getattr(args, f.name)
                for f in dataclasses.fields(TrainConfig)
                if getattr(args, f.name) is not None
            }
            summary = start_or_resume(None, args.run_dir, resume=True, overrides=overrides)
        else:
            cfg = config_from_args(args)
            summary = start_or_resume(cfg, args.run_dir, resume=False)
    except (ValueError, TypeError, FileExistsError, CheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
