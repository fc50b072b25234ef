"""Record MP4 videos of chosen controllers and seeds on one task.

    python -m eval.video --task bounding --policy mpc_cbf --seed 0 --out video.mp4
    python -m eval.video --task proximity --policy naive_mpc,mpc_cbf --seed 0,1 --out videos/

Controllers are named as in ``python -m eval --controllers`` (``naive_mpc``, ``mpc_hc``,
``mpc_cbf``, ``ppo``, ``ppo_shield``, ``run=PATH``, any with ``+shield``). Each
(controller, seed) flies one episode from ``gym.make(TASK_ID, render_mode="rgb_array")``
(randomize off, as the benchmark's protocols fly) and every step's frame goes into the
MP4 through imageio's FFmpeg writer (the ``video`` extra: ``pip install -e ".[video]"``).
The video plays in real time at the env's 10 Hz control rate unless ``--fps`` says
otherwise. Files are written to a temporary name and renamed when complete.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from tunnelflight.eval.runner import controller_and_env
from tunnelflight.eval.specs import ControllerSpec

TASKS = ("bounding", "hover", "proximity")


def _ints(text: str) -> list[int]:
    try:
        out = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma list of ints >= 0, got {text!r}") from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"expected a comma list of ints >= 0, got {text!r}")
    return out


def _controllers(text: str) -> list[ControllerSpec]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected a comma list of controllers, got {text!r}")
    try:
        return [ControllerSpec.parse(n) for n in names]
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m eval.video", description=__doc__.splitlines()[0],
        epilog="The views and render modes: docs/rendering.md in the TunnelFlight source tree.")
    p.add_argument("--task", choices=TASKS, default="bounding")
    p.add_argument("--policy", "--controllers", dest="controllers", type=_controllers,
                   default=_controllers("mpc_cbf"),
                   help="comma list of controllers as in `python -m eval --controllers` "
                        "(default mpc_cbf)")
    p.add_argument("--seed", "--seeds", dest="seeds", type=_ints, default=[0],
                   help="comma list of seeds (default 0)")
    p.add_argument("--steps", type=int, default=None,
                   help="steps per episode (default: the id's 1000; the episode may end sooner)")
    p.add_argument("--fps", type=float, default=None, help="video frame rate (default 10 = real time)")
    p.add_argument("--env-kwargs", type=json.loads, default={},
                   help='more env keywords as JSON, e.g. \'{"surface": "ceiling"}\'')
    p.add_argument("--out", type=Path, default=Path("videos"),
                   help="an .mp4 file (one controller and seed) or a folder (default videos/), "
                        "files named TASK_CONTROLLER_seedN.mp4")
    args = p.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        p.error(f"--steps must be >= 1, got {args.steps}")
    if args.fps is not None and not args.fps > 0:
        p.error(f"--fps must be > 0, got {args.fps}")
    if not isinstance(args.env_kwargs, dict) or "task" in args.env_kwargs:
        p.error("--env-kwargs must be a JSON object without 'task' (use --task)")
    n_videos = len(args.controllers) * len(args.seeds)
    if args.out.suffix.lower() == ".mp4" and n_videos != 1:
        p.error(f"--out {args.out} names one file but {n_videos} videos were asked for; "
                "give a folder")
    return args


def _writer_module():
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (imageio's FFmpeg plugin needs it)
    except ImportError as err:
        raise SystemExit(f"python -m eval.video needs the `video` extra ({err.name} is missing): "
                         'pip install -e ".[video]"') from None
    return imageio


def _policy_and_env(spec: ControllerSpec, task: str, env_kwargs: dict, steps: int):
    """The env (rgb_array, behind the shield when asked) and the controller, built as
    ``tunnelflight.eval.runner`` builds them for an episode."""
    kwargs = {**env_kwargs, "task": task, "randomize": False, "render_mode": "rgb_array"}
    env, policy, _ = controller_and_env(spec, kwargs, steps)
    return env, policy


def record(spec: ControllerSpec, task: str, seed: int, out: Path, *, steps: int | None = None,
           fps: float | None = None, env_kwargs: dict | None = None) -> dict:
    """Fly one episode and write its frames as an MP4.

    :param spec: the controller.
    :param task: ``bounding``, ``hover`` or ``proximity``.
    :param seed: the episode's reset seed.
    :param out: the .mp4 path (its folder is created).
    :param steps: episode length in control steps (default 1000); it may end sooner.
    :param fps: frame rate (default: the env's ``render_fps``, 10 = real time).
    :param env_kwargs: further ``TunnelFlightConfig`` keywords.
    :return: ``{"path", "frames", "seconds", "ended", "episode_cost", "return"}``.
    """
    imageio = _writer_module()
    steps = 1000 if steps is None else steps
    env, policy = _policy_and_env(spec, task, dict(env_kwargs or {}), steps)
    fps = float(env.metadata.get("render_fps", 10)) if fps is None else fps
    out.parent.mkdir(parents=True, exist_ok=True)
    # beside the target (same file system, so the rename is atomic); ends in .mp4 so that
    # FFmpeg picks the container from the name
    tmp = str(out.with_name(f".{out.stem}.{os.getpid()}.tmp.mp4"))
    frames, total_reward, ended = 0, 0.0, "truncated"
    try:
        # 800 x 320 frames: whole 16-pixel macro blocks, so FFmpeg needs no resize.
        with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                quality=7, macro_block_size=16) as writer:
            obs, info = env.reset(seed=seed)
            if hasattr(policy, "reset"):
                policy.reset()
            writer.append_data(env.render())
            frames = 1
            for _ in range(steps):
                action, _ = policy.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = env.step(action)
                total_reward += float(reward)
                writer.append_data(env.render())
                frames += 1
                if terminated or truncated:
                    if terminated:
                        import tunnel_env

                        ended = tunnel_env.TERMINATION_NAMES[int(info["termination"])]
                    break
        os.replace(tmp, out)
    finally:
        env.close()
        if os.path.exists(tmp):
            os.unlink(tmp)
    return {"path": str(out), "frames": frames, "seconds": frames / fps, "ended": ended,
            "episode_cost": float(info["episode_cost"]), "return": total_reward}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    _writer_module()  # fail before any flying when the extra is missing
    single = args.out.suffix.lower() == ".mp4"
    for spec in args.controllers:
        for seed in args.seeds:
            name = f"{args.task}_{spec.label.replace('=', '-').replace('/', '_')}_seed{seed}.mp4"
            out = args.out if single else args.out / name
            res = record(spec, args.task, seed, out, steps=args.steps, fps=args.fps,
                         env_kwargs=args.env_kwargs)
            print(f"wrote {res['path']}: {res['frames']} frames ({res['seconds']:.1f} s), "
                  f"ended {res['ended']}, episode cost {res['episode_cost']:.0f}, "
                  f"return {res['return']:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
