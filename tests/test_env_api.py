"""Interface of TunnelFlight-v1: spaces, checkers, info keys, seeding, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tunnel_env  # noqa: F401  (registers TunnelFlight-v1)
from tunnel_env.config import SURFACES
from tunnel_env.info import COLLISION_SURFACE_NAMES, INFO_SPEC, TERMINATION_NAMES

TASK_KWARGS = [
    {"task": "bounding"},
    {"task": "hover", "surface": "ground"},
    {"task": "hover", "surface": "ceiling"},
    {"task": "hover", "surface": "sidewall"},
    {"task": "proximity"},
]
INFO_KEYS = {
    "cost", "episode_cost", "clearance_m", "min_clearance_m", "unsafe", "sphere_excursion_m",
    "collision", "collision_surface", "termination", "action_clipped", "accel_cmd",
    "ref_pos_m", "tracking_error_m", "force_ground_n", "force_ceiling_n", "force_sidewall_n",
    "force_corner_n", "force_wind_n",
}


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("kwargs", TASK_KWARGS)
def test_gymnasium_checker_passes(kwargs):
    check_env(gym.make("TunnelFlight-v1", **kwargs).unwrapped, skip_render_check=True)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("kwargs", TASK_KWARGS)
def test_sb3_checker_passes(kwargs):
    """stable-baselines3's own checker (the learn extra; skipped without it)."""
    env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env_checker.check_env(gym.make("TunnelFlight-v1", **kwargs).unwrapped, warn=False)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_gymnasium_checker_with_rgb_array_rendering():
    check_env(gym.make("TunnelFlight-v1", render_mode="rgb_array").unwrapped)


def test_spaces_and_layout():
    env = gym.make("TunnelFlight-v1")
    assert env.action_space == gym.spaces.Box(-1, 1, (4,), np.float32)
    layout = env.unwrapped.obs_layout
    assert env.observation_space.shape == (layout.size,)
    assert env.observation_space.dtype == np.float32
    obs, info = env.reset(seed=0)
    p = obs[layout["pos_m"]]
    np.testing.assert_allclose(p, [2.0, 1.0, 1.0], atol=1e-6)
    # Look-ahead row 0 is the current reference minus position.
    np.testing.assert_allclose(layout.ref_rel(obs)[0] + p, info["ref_pos_m"], atol=1e-5)
    np.testing.assert_allclose(obs[layout["clearance_m"]], info["clearance_m"], atol=1e-6)
    assert obs[layout["sphere_radius_m"]][0] == pytest.approx(0.40)


def test_info_keys_and_types_every_step():
    env = gym.make("TunnelFlight-v1", task="proximity")
    _, info = env.reset(seed=3)
    assert set(info) == INFO_KEYS
    for _ in range(5):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert set(info) == INFO_KEYS
        assert isinstance(reward, float) and 0.0 <= reward <= 1.0
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        assert isinstance(info["cost"], float) and info["cost"] in (0.0, 1.0)
        assert info["clearance_m"].shape == (4,)
        assert info["min_clearance_m"] == pytest.approx(info["clearance_m"].min())
        assert all(info[f"force_{k}_n"].shape == (3,)
                   for k in ("ground", "ceiling", "sidewall", "corner", "wind"))
        assert info["sphere_excursion_m"] == -np.inf  # no sphere outside Case I
    # Reward is the tracking kernel of the reported error.
    assert reward == pytest.approx(np.exp(-(info["tracking_error_m"] / 0.5) ** 2))


def test_same_seed_same_episode_bit_for_bit_and_different_seeds_differ():
    def run(seed):
        env = gym.make("TunnelFlight-v1", randomize=True)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(30):
            obs, _, terminated, _, _ = env.step(0.3 * env.action_space.sample())
            out.append(obs)
            if terminated:
                break
        return np.array(out)

    a, b, c = run(7), run(7), run(8)
    assert a.shape == b.shape and np.array_equal(a, b)
    n = min(len(a), len(c))
    assert not np.allclose(a[:n], c[:n])


def test_bad_actions():
    env = gym.make("TunnelFlight-v1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\[1, 3\]"):
        env.step(np.array([0.0, np.nan, 0.0, np.inf], dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.unwrapped.step(np.zeros(3))
    _, _, _, _, info = env.step(np.array([2.0, -5.0, 0.5, 0.0], dtype=np.float32))
    assert info["action_clipped"]
    np.testing.assert_allclose(info["accel_cmd"], [3.0, -3.0, 1.5, 0.0])
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert not info["action_clipped"]


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"mass_kg": -1.0}, "mass_kg"),
        ({"tunnel_width_m": 0.5}, "tunnel_width_m"),
        ({"control_dt_s": 0.0123}, "control_dt_s"),
        ({"task": "loop"}, "task"),
        ({"surface": "roof"}, "surface"),
    ],
)
def test_invalid_keywords_fail_at_construction_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        gym.make("TunnelFlight-v1", **kwargs)


def test_reset_options_are_rejected_not_ignored():
    env = gym.make("TunnelFlight-v1")
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"start": 1})
    env.reset(seed=0, options={})  # empty is fine


def test_unknown_keyword_names_allowed_ones():
    with pytest.raises(TypeError, match="mass_kg"):
        gym.make("TunnelFlight-v1", mas_kg=1.0)


@pytest.mark.parametrize("entry", ["TunnelFlight-v1", "vector"])
def test_unknown_keyword_is_pythons_own_type_error(entry):
    # TorchRL's GymEnv passes frameskip and retries without it only on this wording.
    with pytest.raises(TypeError) as err:
        if entry == "vector":
            gym.make_vec("TunnelFlight-v1", num_envs=2, vectorization_mode="vector_entry_point",
                         frameskip=1)
        else:
            gym.make(entry, frameskip=1, mas_kg=1.0)
    msg = str(err.value)
    assert "got an unexpected keyword argument 'frameskip'" in msg
    assert "mass_kg" in msg and "tunnel_width_m" in msg  # the allowed keywords follow
    if entry != "vector":
        assert "'mas_kg'" in msg  # every unknown one is named


def _assert_batchable(value, spec, n=None):
    """A NumPy number or array with the declared dtype and (per-env) shape."""
    shape, dtype = spec
    assert isinstance(value, np.generic | np.ndarray), type(value)
    assert value.dtype == dtype and value.shape == ((n, *shape) if n else shape)


def test_info_values_are_numpy_numbers_with_the_declared_spec_in_both_envs():
    # No None, strings, Python scalars or nested dicts: Tianshou's buffer and TorchRL's
    # info reader stack every value. Single and vector envs keep the same keys and dtypes.
    kw = dict(task="hover", surface="ground", hover_clearance_m=0.3, wind=False)
    env = gym.make("TunnelFlight-v1", **kw)
    envs = gym.make_vec("TunnelFlight-v1", num_envs=3, vectorization_mode="vector_entry_point",
                        **kw)
    _, info = env.reset(seed=0)
    _, vinfo = envs.reset(seed=0)
    assert list(info) == list(INFO_SPEC)
    assert [k for k in vinfo if not k.startswith("_")] == list(INFO_SPEC)
    down = np.array([0.0, 0.0, -1.0, 0.0], np.float32)
    for step in range(100):
        for k, spec in INFO_SPEC.items():
            _assert_batchable(info[k], spec)
            _assert_batchable(vinfo[k], spec, n=3)
        if step and info["collision"]:
            break
        _, _, terminated, _, info = env.step(down)
        _, _, vterm, _, vinfo = envs.step(np.tile(down, (3, 1)))
    assert terminated and vterm.all()
    for k in INFO_SPEC:  # sub-env 0 (seed 0) is the single env (seed 0)
        np.testing.assert_array_equal(vinfo[k][0], info[k])
    assert TERMINATION_NAMES[info["termination"]] == "collision"
    assert COLLISION_SURFACE_NAMES[vinfo["collision_surface"][2]] == "ground"


def test_nothing_happened_is_code_zero_named_none():
    env = gym.make("TunnelFlight-v1", task="hover", wind=False)
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4, np.float32))
    assert info["termination"] == 0 and info["collision_surface"] == 0
    assert TERMINATION_NAMES[0] == COLLISION_SURFACE_NAMES[0] == "none"
    assert COLLISION_SURFACE_NAMES[1:] == SURFACES


@pytest.mark.parametrize("kwargs, value", [
    ({"mass_kg": np.float32(1.5)}, 1.5),
    ({"lookahead_steps": np.int64(10)}, 10),
    ({"wind": np.bool_(False)}, False),
    ({"inertia_kgm2": np.array([0.1, 0.1, 0.2])}, (0.1, 0.1, 0.2)),
])
def test_numpy_scalars_are_accepted_and_stored_as_python_values(kwargs, value):
    env = gym.make("TunnelFlight-v1", **kwargs)
    (name, _), = kwargs.items()
    stored = getattr(env.unwrapped.config, name)
    assert stored == value and type(stored) is type(value)


@pytest.mark.parametrize("kwargs, field", [
    ({"mass_kg": True}, "mass_kg"),
    ({"corner_gain": np.True_}, "corner_gain"),
    ({"lookahead_steps": True}, "lookahead_steps"),
    ({"tilt_limit_rad": "0.3"}, "tilt_limit_rad"),
    ({"inertia_kgm2": (0.1, True, 0.2)}, "inertia_kgm2"),
])
def test_bools_and_non_numbers_are_refused_for_numeric_fields(kwargs, field):
    with pytest.raises(ValueError, match=field):
        gym.make("TunnelFlight-v1", **kwargs)


def test_collision_terminates_and_names_the_surface():
    env = gym.make("TunnelFlight-v1", task="hover", surface="ground", hover_clearance_m=0.3,
                   wind=False)
    env.reset(seed=0)
    for _ in range(100):
        _, _, terminated, _, info = env.step(np.array([0.0, 0.0, -1.0, 0.0], np.float32))
        if terminated:
            break
    assert terminated
    assert TERMINATION_NAMES[info["termination"]] == "collision" and info["collision"]
    assert COLLISION_SURFACE_NAMES[info["collision_surface"]] == "ground"
    assert info["clearance_m"][SURFACES.index("ground")] <= 0.0


def test_episode_cost_accumulates_and_time_limit_truncates():
    # Start 0.03 m above the ground (below min_clearance_m = 0.05: cost 1); the ground
    # effect then lifts the vehicle out of the cost region, so the cost sequence varies.
    env = gym.make("TunnelFlight-v1", task="hover", hover_clearance_m=0.03, wind=False,
                   max_episode_steps=20)
    env.reset(seed=0)
    costs = []
    for _ in range(20):
        _, _, terminated, truncated, info = env.step(np.zeros(4, np.float32))
        costs.append(info["cost"])
        assert info["cost"] == float(info["min_clearance_m"] < 0.05)
        assert info["episode_cost"] == pytest.approx(sum(costs))
        assert not terminated
    assert truncated
    assert 0 < sum(costs) < 20


def test_render_rgb_array():
    env = gym.make("TunnelFlight-v1", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.std() > 0  # something was drawn
    env.close()


def test_render_human_returns_none_and_draws(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")  # no display in tests; "human" drives the same figure
    import time

    import matplotlib.pyplot as plt

    waits = []
    monkeypatch.setattr(plt, "pause", lambda *a: waits.append(a))
    monkeypatch.setattr(time, "sleep", lambda *a: waits.append(a))
    env = gym.make("TunnelFlight-v1", task="proximity", render_mode="human")
    with pytest.warns(UserWarning, match="found no display"):
        env.reset(seed=0)
    _, _, _, _, _ = env.step(np.zeros(4, np.float32))
    assert env.render() is None
    renderer = env.unwrapped._renderer
    assert not renderer.shows_window and waits == []  # no window: no pacing sleeps
    assert len(renderer.ax_side.lines) >= 6  # reference, trail, arms, rims, centre
    env.close()
    assert env.unwrapped._renderer is None


def test_blitted_frames_equal_a_fresh_full_draw():
    # The renderer restores a cached background and redraws only the moving artists;
    # every frame must equal what a new renderer draws from scratch for the same state.
    from tunnel_env.render import TunnelRenderer

    env = gym.make("TunnelFlight-Bounding-v1", render_mode="rgb_array", randomize=True)
    env.reset(seed=2)
    u = env.unwrapped
    frames = [env.render()]
    for k in range(12):
        env.step(np.array([0.3, -0.2, 0.1, 0.0], np.float32))
        frames.append(env.render())
        if k in (0, 11):
            fresh = TunnelRenderer(u.config).draw(u.state_vector, u._refp[0], np.array(u._trail))
            np.testing.assert_array_equal(frames[-1], fresh)
    assert not np.array_equal(frames[0], frames[-1])  # the picture moves
    # A full draw the renderer did not ask for (a window expose or resize in "human")
    # must leave the last frame on the canvas, moving artists included.
    renderer = u._renderer
    renderer.fig.canvas.draw()
    np.testing.assert_array_equal(np.asarray(renderer.fig.canvas.buffer_rgba())[..., :3],
                                  frames[-1])
    env.close()


def test_case_one_cost_is_leaving_the_sphere():
    env = gym.make("TunnelFlight-v1", task="bounding", wind=False)
    obs, info = env.reset(seed=0)
    layout = env.unwrapped.obs_layout
    seen = set()
    for _ in range(40):  # drift with a constant command: starts inside, ends outside
        obs, _, terminated, _, info = env.step(np.array([0.0, 0.1, 0.0, 0.0], np.float32))
        dist = np.linalg.norm(obs[layout["sphere_center_rel_m"]])
        assert info["sphere_excursion_m"] == pytest.approx(dist - 0.40, abs=1e-5)
        assert info["cost"] == float(info["sphere_excursion_m"] > 0)
        seen.add(info["cost"])
        if terminated:
            break
    assert seen == {0.0, 1.0}


def test_set_state_of_its_own_state_changes_nothing():
    """set_state(state_vector) returns the observation the last step returned and the
    episode goes on exactly as without it (reference, noise key and counters stay)."""
    envs = [gym.make("TunnelFlight-v1", randomize=True).unwrapped for _ in range(2)]
    for e in envs:
        e.reset(seed=7)
    a = np.array([0.3, -0.2, 0.1, 0.2], np.float32)
    for _ in range(5):
        obs, *_ = envs[0].step(a)
        envs[1].step(a)
    obs_set, info_set = envs[1].set_state(envs[1].state_vector)
    np.testing.assert_array_equal(obs_set, obs)
    assert set(info_set) == set(INFO_SPEC)
    for _ in range(5):
        np.testing.assert_array_equal(envs[0].step(a)[0], envs[1].step(a)[0])


def test_set_state_puts_the_vehicle_where_asked():
    env = gym.make("TunnelFlight-v1").unwrapped
    env.reset(seed=0)
    s = env.state_vector
    s[0:3] = (5.0, 0.5, 1.5)
    s[3:6] = (0.1, 0.0, -0.2)
    obs, info = env.set_state(s)
    np.testing.assert_allclose(obs[env.obs_layout["pos_m"]], (5.0, 0.5, 1.5), rtol=1e-7)
    np.testing.assert_allclose(obs[env.obs_layout["vel_mps"]], (0.1, 0.0, -0.2), rtol=1e-7)
    np.testing.assert_array_equal(env.state_vector, s)
    assert info["min_clearance_m"] == pytest.approx(min(info["clearance_m"]))
    s[0:3] = (5.0, 1.0, 0.01)  # through the ground: the next step reports the collision
    env.set_state(s)
    *_, terminated, _, info = env.step(np.zeros(4, np.float32))
    assert terminated and TERMINATION_NAMES[info["termination"]] == "collision"


@pytest.mark.parametrize("change, message", [
    (lambda s: s[:-1], r"shape \(40,\)"),
    (lambda s: np.where(np.arange(s.size) == 4, np.nan, s), r"finite.*entry 4 \(vel_mps\)"),
    (lambda s: np.where(np.arange(s.size) == 6, 0.5, s), r"quat_wxyz.*unit norm"),
    (lambda s: np.where(np.arange(s.size) == 37, 2.5, s), r"step.*whole number"),
    (lambda s: np.where(np.arange(s.size) == 37, -1.0, s), r"step.*whole number"),
])
def test_set_state_refuses_bad_rows_naming_the_entry(change, message):
    env = gym.make("TunnelFlight-v1").unwrapped
    env.reset(seed=0)
    before = env.state_vector
    with pytest.raises(ValueError, match=message):
        env.set_state(change(env.state_vector))
    np.testing.assert_array_equal(env.state_vector, before)  # untouched


def test_set_state_before_reset_is_a_clear_runtime_error():
    env = gym.make("TunnelFlight-v1").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.set_state(np.zeros(40))


def test_single_and_vector_info_builders_agree_key_by_key():
    """build_info (generated from the info table for speed) is row i of build_infos."""
    from tunnel_env.info import (
        I_COLLISION,
        I_SURFACE,
        INFO_KEYS,
        INFO_SIZE,
        build_info,
        build_infos,
    )

    rng = np.random.default_rng(0)
    rows = rng.uniform(-2.0, 2.0, (6, INFO_SIZE))
    rows[:, I_COLLISION] = (0.0, 1.0, 0.0, 1.0, 1.0, 0.0)
    rows[:, I_SURFACE] = (-1.0, 0.0, 2.0, 3.0, 1.0, -1.0)
    many = build_infos(rows)
    for i in range(len(rows)):
        one = build_info(rows[i].copy())
        assert tuple(one) == INFO_KEYS
        for k in INFO_KEYS:
            assert np.asarray(one[k]).dtype == np.asarray(many[k][i]).dtype, k
            np.testing.assert_array_equal(one[k], many[k][i], err_msg=k)
