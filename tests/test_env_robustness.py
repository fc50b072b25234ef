"""Robustness: 10^5 random and extreme actions, random valid configs, invalid configs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tunnel_env  # noqa: F401
from tunnel_env.info import TERMINATION_NAMES

TASKS = [
    {"task": "bounding", "randomize": True},
    {"task": "hover", "surface": "ceiling", "hover_clearance_m": 0.05},
    {"task": "proximity", "randomize": True},
]


@pytest.mark.parametrize("kwargs", TASKS)
def test_random_and_extreme_actions_never_raise_or_give_nan(kwargs):
    n_steps = 34_000  # x 3 tasks > 10^5 steps
    env = gym.make("TunnelFlight-v1", **kwargs)
    rng = np.random.default_rng(0)
    extremes = np.array([-1e6, -1.0, 0.0, 1.0, 1e6, 1e30], dtype=np.float32)
    obs, _ = env.reset(seed=1)
    episodes, clipped = 0, 0
    obs_seen = np.zeros((n_steps, obs.size), np.float32)
    for k in range(n_steps):
        r = rng.uniform()
        if r < 0.3:
            a = rng.choice(extremes, size=4)
        elif r < 0.6:
            a = rng.uniform(-1, 1, size=4).astype(np.float32)
        else:
            a = np.sign(rng.normal(size=4)).astype(np.float32)  # bang-bang
        obs, rew, term, trunc, info = env.step(a)
        obs_seen[k] = obs
        assert 0.0 <= rew <= 1.0
        clipped += info["action_clipped"]
        if term or trunc:
            assert TERMINATION_NAMES[info["termination"]] in (
                "collision", "loss_of_control", "left_tunnel") or trunc
            obs, _ = env.reset()
            episodes += 1
    assert np.isfinite(obs_seen).all()
    assert episodes > 10 and clipped > 0


@settings(max_examples=25, deadline=None)
@given(
    mass=st.floats(0.5, 5.0),
    # radius <= 0.14 m: at width 1.5 m and radius 0.15 m the default 0.4 m sphere would
    # touch the walls (half-width 0.75 - arm 0.2 - radius 0.15 = 0.4), an invalid config
    radius=st.floats(0.05, 0.14),
    width=st.floats(1.5, 4.0),
    physics_hz=st.sampled_from([100, 200, 400]),
    task=st.sampled_from(["bounding", "hover", "proximity"]),
)
def test_random_valid_configs_run(mass, radius, width, physics_hz, task):
    env = gym.make("TunnelFlight-v1", task=task, mass_kg=mass, rotor_radius_m=radius,
                   tunnel_width_m=width, physics_dt_s=1.0 / physics_hz)
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs, rew, term, _, info = env.step(np.zeros(4, np.float32))
        assert np.isfinite(obs).all() and np.isfinite(info["min_clearance_m"])
        if term:
            break


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"rotor_radius_m": 0.0}, "rotor_radius_m"),
        ({"inertia_kgm2": (0.1, -0.1, 0.2)}, "inertia_kgm2"),
        ({"tunnel_height_m": 0.6}, "tunnel_height_m"),
        ({"physics_dt_s": 0.003}, "control_dt_s"),
        ({"thrust_to_weight": 0.9}, "thrust_to_weight"),
        ({"thrust_ratio_cap": 1.0}, "thrust_ratio_cap"),
        ({"sphere_radius_m": 0.9}, "sphere_radius_m"),
        ({"task": "hover", "hover_clearance_m": 1.5}, "hover_clearance_m"),
        ({"wind_std_mps2": float("nan")}, "wind_std_mps2"),
        ({"lookahead_steps": 0}, "lookahead_steps"),
        ({"start_x_m": 50.0}, "start_x_m"),
        ({"ground_effect": "yes"}, "ground_effect"),
    ],
)
def test_invalid_values_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        gym.make("TunnelFlight-v1", **kwargs)


def test_invalid_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("TunnelFlight-v1", render_mode="ascii")
