"""Time per ``rgb_array`` frame of TunnelFlight's renderer.

    python bench/render.py [--repeats 5] [--frames 100] [--tasks bounding,hover,proximity]

Each repeat makes a fresh ``gym.make(id, render_mode="rgb_array")`` env per task, flies
it with the bench's tracking law (as bench/env_step.py) and times ``env.render()`` only
(not the step or the policy). The first frame of each env builds the figure and is
reported apart ("first frame"); the median over the remaining frames is each repeat's
number, and the median over repeats is the result. Wall time and CPU time
(``process_time``) are both given: on a shared machine the CPU time is the steadier one.
Target: <= 30 ms per frame (the per-frame median).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from env_step import tracking_law  # noqa: E402  (the same flying law as the step bench)

import tunnel_env  # noqa: E402, F401


def time_frames(task: str, frames: int, seed: int) -> tuple[float, float, float]:
    """(first-frame ms, median wall ms, median CPU ms) of ``frames`` renders."""
    env = gym.make(tunnel_env.TASK_IDS[task], render_mode="rgb_array")
    obs, _ = env.reset(seed=seed)
    t0 = time.perf_counter()
    env.render()
    first = time.perf_counter() - t0
    wall, cpu = [], []
    for _ in range(frames):
        obs, _, terminated, truncated, _ = env.step(tracking_law(obs))
        if terminated or truncated:
            obs, _ = env.reset()
        t0, c0 = time.perf_counter(), time.process_time()
        frame = env.render()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    assert frame.dtype == np.uint8 and frame.ndim == 3
    env.close()
    return 1e3 * first, 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--frames", type=int, default=100)
    p.add_argument("--tasks", default="bounding,hover,proximity")
    args = p.parse_args()
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    unknown = sorted(set(tasks) - set(tunnel_env.TASK_IDS))
    if unknown or args.repeats < 1 or args.frames < 1:
        p.error(f"--tasks from {sorted(tunnel_env.TASK_IDS)} (got {unknown}); "
                "--repeats and --frames >= 1")
    print(f"rgb_array frame time, {args.frames} frames x {args.repeats} repeats per task")
    print("| task | first frame (ms) | per frame, wall (ms) | per frame, CPU (ms) | runs (wall ms) |")
    print("|---|---|---|---|---|")
    for task in tasks:
        runs = [time_frames(task, args.frames, seed) for seed in range(args.repeats)]
        first = statistics.median(r[0] for r in runs)
        wall = statistics.median(r[1] for r in runs)
        cpu = statistics.median(r[2] for r in runs)
        each = ", ".join(f"{r[1]:.1f}" for r in runs)
        print(f"| {task} | {first:.0f} | {wall:.1f} | {cpu:.1f} | {each} |")


if __name__ == "__main__":
    main()
