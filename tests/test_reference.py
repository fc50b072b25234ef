"""The compiled kernel computes the physics that tunnel_env/reference.py states in vectors.

Random states (attitude, rates, rotor thrusts, controller memory, noise states, step
counter) near the walls and corners so that every effect acts, random actions
(clipping included), all effects on: the kernel's next state and effect forces equal
the NumPy reference's to 1e-12.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import tunnel_env  # noqa: F401
from tunnel_env import reference
from tunnel_env.state import S_STEP, S_TIME, STATE_SLICES

ALL_EFFECTS = dict(ground_effect=True, ceiling_effect=True, sidewall_effect=True,
                   corner_effect=True, wind=True)


def _random_state(rng, env, near_corner: bool) -> np.ndarray:
    c = env.config
    s = env.state_vector
    sl = STATE_SLICES
    W, H = c.tunnel_width_m, c.tunnel_height_m
    if near_corner:  # within range of a wall and of the ground or ceiling
        y = rng.choice([rng.uniform(0.32, 0.45), W - rng.uniform(0.32, 0.45)])
        z = rng.choice([rng.uniform(0.14, 0.30), H - rng.uniform(0.14, 0.30)])
    else:
        y, z = rng.uniform(0.35, W - 0.35), rng.uniform(0.3, H - 0.3)
    s[sl["pos_m"]] = (rng.uniform(5.0, 30.0), y, z)
    s[sl["vel_mps"]] = rng.uniform(-0.3, 0.3, 3)
    roll, pitch, yaw = rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(-3, 3)
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                  cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])
    s[sl["quat_wxyz"]] = q / np.linalg.norm(q)
    s[sl["omega_radps"]] = rng.uniform(-0.5, 0.5, 3)
    s[sl["rotor_thrust_n"]] = rng.uniform(2.0, 6.0, 4)
    s[sl["rate_integral_rad"]] = rng.uniform(-0.1, 0.1, 2)
    s[sl["yaw_rate_ref_radps"]] = rng.choice([0.0, rng.uniform(-1.9, 1.9)])
    s[sl["yaw_ref_rad"]] = yaw + rng.uniform(-0.2, 0.2)
    s[sl["wind_ou_mps2"]] = rng.uniform(-0.6, 0.6, 3)
    s[sl["sidewall_ou_n"]] = rng.uniform(-0.06, 0.06, 8)
    s[S_TIME] = rng.uniform(0.0, 90.0)
    s[S_STEP] = float(rng.integers(0, 1000))
    return s


def _reference_step(s, action, env):
    """n_substeps reference substeps; returns the state and the step-mean forces (5, 3)."""
    c = env.config
    cmd = np.clip(action, -1.0, 1.0) * np.array(c.accel_limits)
    forces = np.zeros((5, 3))
    step = int(s[S_STEP])
    for sub in range(c.n_substeps):
        s, f = reference.substep(s, cmd, c, int(env._keys[0]), step, sub)
        forces += f
    return s, forces / c.n_substeps


def _check(env, rng, near_corner):
    s0 = _random_state(rng, env, near_corner)
    action = rng.uniform(-1.2, 1.2, 4)
    env.set_state(s0)
    *_, info = env.step(action.astype(np.float32))
    if info["collision"]:  # the kernel stops at contact, the reference does not
        return False
    want, forces = _reference_step(s0, action.astype(np.float32).astype(np.float64), env)
    got = env.state_vector
    phys = np.r_[0:S_TIME + 1]  # everything the physics writes (the counters are the step's)
    np.testing.assert_allclose(got[phys], want[phys], rtol=0, atol=1e-12)
    for j, name in enumerate(reference.FORCE_ROWS):
        np.testing.assert_allclose(info[f"force_{name}_n"], forces[j], rtol=0, atol=1e-12)
    return True


@pytest.mark.parametrize("task", ["bounding", "proximity"])
def test_one_substep_matches_the_vector_reference(task):
    # control_dt_s = physics_dt_s: one env step is one physics substep.
    env = gym.make("TunnelFlight-v1", task=task, control_dt_s=0.005, **ALL_EFFECTS).unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    checked = sum(_check(env, rng, near_corner=k % 2 == 0) for k in range(60))
    assert checked >= 50


def test_a_whole_control_step_matches_the_vector_reference():
    env = gym.make("TunnelFlight-v1", **ALL_EFFECTS).unwrapped  # 20 substeps
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    checked = sum(_check(env, rng, near_corner=k % 2 == 0) for k in range(16))
    assert checked >= 10


def test_the_random_states_exercise_every_effect():
    """Guards the two tests above: near the corners all four proximity forces act."""
    env = gym.make("TunnelFlight-v1", control_dt_s=0.005, **ALL_EFFECTS).unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    seen = np.zeros(5, bool)
    for _ in range(20):
        env.set_state(_random_state(rng, env, near_corner=True))
        *_, info = env.step(np.zeros(4, np.float32))
        seen |= [np.any(info[f"force_{n}_n"] != 0.0) for n in reference.FORCE_ROWS]
    assert seen.all()
