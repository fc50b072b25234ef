"""Copy a finished run into ``train/policies/<name>/`` (small files only) and evaluate it.

    python -m train.ship /tmp/runs/bounding_none train/policies/bounding_none
    python -m train.ship /tmp/runs/bounding_none train/policies/bounding_shield_deploy --shield deploy
    python -m train.ship --reevaluate train/policies/bounding_none     # after a change of the env

Copied: model.zip, vecnormalize.json, meta.json (checksums, spaces), config.json, summary.json,
evaluations.json, rollouts.json, learning_curve.png. ``--shield deploy`` ships a policy
trained without the shield as the "shield at deployment" variant: the same model files,
``config.json`` with ``shield = "deploy"``. Then the shipped policy is evaluated on the
benchmark task (``randomize=False``) with and without the shield, ``--episodes``
episodes from ``--seed``, and the numbers are written to ``evaluation.json`` there.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from tunnelflight.train import run_dir as rd
from tunnelflight.train.config import TrainConfig
from tunnelflight.train.evaluate import run_episodes, summarise
from tunnelflight.train.policy import load_policy

FILES = (rd.MODEL, rd.VECNORM, rd.META, rd.CONFIG, rd.SUMMARY, rd.EVALUATIONS, rd.ROLLOUTS, rd.CURVE)


def ship(src: Path, dst: Path, shield: str | None, episodes: int, seed: int) -> dict:
    rd.verified_files(src)  # refuse to ship a corrupt or unfinished run
    dst.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        if (src / name).is_file():
            shutil.copyfile(src / name, dst / name)
    if shield is not None:
        cfg = TrainConfig.from_dict(rd.read_json(src / rd.CONFIG, "run config"))
        if cfg.shield != "none" and shield == "deploy":
            raise ValueError(f"--shield deploy needs a run trained without the shield, got {cfg.shield!r}")
        rd.atomic_write_text(dst / rd.CONFIG, cfg.replace(shield=shield).to_json() + "\n")
    return evaluate_shipped(dst, episodes, seed, source_run=str(src))


def evaluate_shipped(dst: Path, episodes: int, seed: int, source_run: str | None = None) -> dict:
    """Evaluate the policy in ``dst`` with and without the shield; write ``evaluation.json``.

    :param source_run: recorded as the run it was shipped from (None keeps the recorded one).
    """
    if source_run is None and (dst / "evaluation.json").is_file():
        source_run = json.loads((dst / "evaluation.json").read_text()).get("source_run")
    policy = load_policy(dst)
    result = {"seed": seed, "episodes": episodes, "source_run": source_run}
    for shielded in (False, True):
        env = policy.make_env(shield=shielded)
        result["with_shield" if shielded else "without_shield"] = summarise(
            run_episodes(policy, env, episodes, seed))
        env.close()
    rd.atomic_write_json(dst / "evaluation.json", result)
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.ship", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src", type=Path, help="finished run directory (with --reevaluate: the shipped folder)")
    p.add_argument("dst", type=Path, nargs="?", default=None,
                   help="destination, e.g. train/policies/bounding_none")
    p.add_argument("--reevaluate", action="store_true",
                   help="only re-run the evaluation of the shipped folder SRC (after a change of the env)")
    p.add_argument("--shield", choices=("none", "train", "deploy"), default=None,
                   help="rewrite the shipped config's shield mode (deploy: trained without, shielded at evaluation)")
    p.add_argument("--episodes", type=int, default=5, help="evaluation episodes (default 5)")
    p.add_argument("--seed", type=int, default=20_000, help="seed of the first evaluation episode")
    args = p.parse_args(argv)
    if (args.dst is None) != args.reevaluate:
        p.error("give SRC and DST, or --reevaluate with the shipped folder SRC alone")
    try:
        if args.reevaluate:
            result = evaluate_shipped(args.src, args.episodes, args.seed)
        else:
            result = ship(args.src, args.dst, args.shield, args.episodes, args.seed)
    except (ValueError, rd.CheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
