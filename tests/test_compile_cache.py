"""Freshly compiled and cache-loaded kernels give the same numbers, bit for bit.

numba compiles on first use and caches the machine code (``cache=True``). The eval's
worker processes and every later run load that cache, so a kernel whose fresh and
cached builds disagree would make the same seed give different episodes depending on
whether the cache was warm. It happened twice while tuning the kernel (the "reassoc"
fast-math flag; a 22-entry parameter tuple passed into an inlined helper), and no
in-process test can see it: this one runs two interpreters on one empty cache folder,
the first compiling, the second loading.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_SCRIPT = """
import hashlib
import gymnasium as gym
import numpy as np
import tunnel_env  # noqa: F401

h = hashlib.sha256()
for task in ("bounding", "proximity"):
    env = gym.make("TunnelFlight-v1", task=task)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(300):
        obs, _, term, _, info = env.step(rng.uniform(-0.5, 0.5, 4).astype(np.float32))
        h.update(obs.tobytes())
        h.update(np.asarray(info["force_sidewall_n"]).tobytes())
        if term:
            obs, _ = env.reset()
envs = gym.make_vec("TunnelFlight-v1", num_envs=256, vectorization_mode="vector_entry_point")
obs, _ = envs.reset(seed=0)
for _ in range(20):
    obs, *_ = envs.step(rng.uniform(-0.5, 0.5, (256, 4)).astype(np.float32))
    h.update(obs.tobytes())
print(h.hexdigest())
"""


def _run(cache_dir) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    done = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.slow
def test_fresh_and_cached_kernels_agree(tmp_path):
    fresh = _run(tmp_path)
    assert any(p.suffix == ".nbc" for p in tmp_path.rglob("*")), "first run wrote no cache"
    assert _run(tmp_path) == fresh
