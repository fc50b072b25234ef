"""Physical truths of the simulator: hover, free fall, energy, inner loop, geometry, noise."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import tunnel_env  # noqa: F401
from tunnel_env import dynamics as dyn
from tunnel_env.config import TunnelFlightConfig
from tunnel_env.geometry import envelope_clearance_m, level_half_extents_m
from tunnel_env.noise import innovation, normal_pair, ou_coeffs, uniform, uniforms_reference

NO_EFFECTS = dict(wind=False, ground_effect=False, ceiling_effect=False,
                  sidewall_effect=False, corner_effect=False)
G = 9.81


def _make(**kw):
    return gym.make("TunnelFlight-v1", **kw).unwrapped


def test_hover_thrust_equals_weight_with_effects_off():
    env = _make(task="hover", surface="ground", hover_clearance_m=0.5, **NO_EFFECTS)
    obs, _ = env.reset(seed=0)
    p0 = obs[:3].copy()
    for _ in range(100):  # 10 s
        obs, _, terminated, _, _ = env.step(np.zeros(4, np.float32))
        assert not terminated
    s = env.state_vector
    assert s[dyn.S_ROTOR:dyn.S_ROTOR + 4].sum() == pytest.approx(1.5 * G, rel=1e-12)
    np.testing.assert_allclose(obs[:3], p0, atol=1e-9)
    np.testing.assert_allclose(obs[3:12], 0.0, atol=1e-9)


def test_free_fall_is_exactly_g_with_rotors_off():
    s = np.zeros(dyn.STATE_SIZE)
    s[dyn.S_QUAT] = 1.0
    s[dyn.S_POS + 2] = 10.0
    s[dyn.S_VEL] = 0.3
    dt, n = 0.005, 200
    for _ in range(n):
        dyn._rk4(s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5, G, 0.1, 0.1, 0.2, dt)
    t = dt * n
    assert s[dyn.S_VEL + 2] == pytest.approx(-G * t, abs=1e-12)
    assert s[dyn.S_POS + 2] == pytest.approx(10.0 - 0.5 * G * t * t, abs=1e-12)
    assert s[dyn.S_POS] == pytest.approx(0.3 * t, abs=1e-12)


def test_torque_free_rotation_conserves_energy_and_angular_momentum():
    inertia = np.array([0.1, 0.1, 0.2])
    s = np.zeros(dyn.STATE_SIZE)
    s[dyn.S_QUAT] = 1.0
    s[dyn.S_OMEGA:dyn.S_OMEGA + 3] = (1.0, -2.0, 0.7)

    def invariants(s):
        w = s[dyn.S_OMEGA:dyn.S_OMEGA + 3]
        qw, qx, qy, qz = s[dyn.S_QUAT:dyn.S_QUAT + 4]
        rot = np.array(tunnel_env.geometry.rotation_from_quat(qw, qx, qy, qz)).reshape(3, 3)
        return 0.5 * w @ (inertia * w), rot @ (inertia * w)  # energy, world momentum

    e0, h0 = invariants(s)
    for _ in range(2000):  # 10 s
        dyn._rk4(s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5, 0.0, *inertia, 0.005)
    e1, h1 = invariants(s)
    assert e1 == pytest.approx(e0, rel=1e-8)
    np.testing.assert_allclose(h1, h0, rtol=1e-7, atol=1e-9)
    assert np.linalg.norm(s[dyn.S_QUAT:dyn.S_QUAT + 4]) == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize("axis, action", [(0, 0.4), (1, -0.4), (2, 0.3), (2, -0.3)])
def test_inner_loop_delivers_the_commanded_acceleration(axis, action):
    env = _make(task="bounding", motor_time_constant_s=0.0, **NO_EFFECTS)
    env.reset(seed=0)
    a = np.zeros(4, np.float32)
    a[axis] = action
    vel = []
    for _ in range(12):  # 1.2 s (stays inside the tunnel)
        obs, _, terminated, _, info = env.step(a)
        assert not terminated
        vel.append(obs[3 + axis])
    # After the attitude transient (first 0.4 s) the velocity grows at the command.
    slope = np.polyfit(np.arange(4, 12) * 0.1, vel[4:], 1)[0]
    assert slope == pytest.approx(info["accel_cmd"][axis], rel=0.05)


def test_attitude_respects_the_tilt_limit():
    env = _make(task="bounding", **NO_EFFECTS)
    env.reset(seed=0)
    limit = env.config.tilt_limit_rad
    for k in range(20):
        sign = 1.0 if k < 10 else -1.0
        obs, _, terminated, _, _ = env.step(np.array([sign, 0.15 * sign, 0.0, 0.0], np.float32))
        assert not terminated
        roll, pitch = obs[6], obs[7]
        assert abs(roll) < limit * 1.1 and abs(pitch) < limit * 1.1


def test_yaw_rate_follows_the_integrated_yaw_acceleration():
    env = _make(task="bounding", **NO_EFFECTS)
    env.reset(seed=0)
    for _ in range(10):  # 1 s at 0.5 rad/s^2
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.5], np.float32))
    assert obs[11] == pytest.approx(0.5, rel=0.05)  # body rate r ~ psi_dot


def test_motor_lag_is_first_order():
    env = _make(task="hover", hover_clearance_m=0.5, motor_time_constant_s=0.05, **NO_EFFECTS)
    env.reset(seed=0)
    env.step(np.array([0.0, 0.0, 1.0, 0.0], np.float32))  # 0.1 s = 2 time constants
    s = env.state_vector
    t_hover = 1.5 * G / 4
    t_cmd = 1.5 * (G + 3.0) / 4  # level attitude: collective m (g + a_z)
    frac = (s[dyn.S_ROTOR] - t_hover) / (t_cmd - t_hover)
    assert frac == pytest.approx(1 - math.exp(-0.1 / 0.05), abs=0.02)


def test_symmetric_walls_give_symmetric_forces():
    kw = dict(task="hover", surface="ground", hover_clearance_m=0.8, wind=False,
              sidewall_std_lateral_n=0.0, sidewall_std_vertical_n=0.0)
    forces = []
    for y in (0.30, 2.0 - 0.30):
        env = _make(**kw)
        env.reset(seed=0)
        s = env.state_vector
        s[1] = y
        env.set_state(s)
        _, _, _, _, info = env.step(np.zeros(4, np.float32))
        forces.append(info["force_sidewall_n"])
    assert forces[0][1] < 0 < forces[1][1]
    assert forces[0][1] == pytest.approx(-forces[1][1], rel=1e-9)


def test_wind_is_bounded_and_seeded():
    env = _make(task="hover", hover_clearance_m=0.8)
    env.reset(seed=5)
    norms = []
    for _ in range(300):
        _, _, terminated, _, info = env.step(np.zeros(4, np.float32))
        norms.append(np.linalg.norm(info["force_wind_n"]) / 1.5)
        if terminated:
            break
    assert max(norms) <= 0.8 + 1e-9
    assert np.mean(norms) > 0.1  # gusts are there


def test_clearance_matches_brute_force_sampling_with_attitude():
    cfg = TunnelFlightConfig()
    rng = np.random.default_rng(0)
    ang = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    d = cfg.arm_length_m / math.sqrt(2)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        p = np.array([5.0, rng.uniform(0.6, 1.4), rng.uniform(0.6, 1.4)])
        rot = np.array(tunnel_env.geometry.rotation_from_quat(*q)).reshape(3, 3)
        pts = []
        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            hub = p + rot @ np.array([sx * d, sy * d, 0.0])
            rim = hub + cfg.rotor_radius_m * (np.cos(ang)[:, None] * rot[:, 0]
                                              + np.sin(ang)[:, None] * rot[:, 1])
            pts.append(rim)
        corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
        pts.append(p + (corners * cfg.body_half_extents_m) @ rot.T)
        pts = np.vstack(pts)
        brute = [pts[:, 2].min(), 2.0 - pts[:, 2].max(), pts[:, 1].min(), 2.0 - pts[:, 1].max()]
        np.testing.assert_allclose(envelope_clearance_m(p, q, cfg), brute, atol=2e-6)


def test_level_half_extents():
    cfg = TunnelFlightConfig()
    ext_z, ext_y = level_half_extents_m(cfg)
    assert ext_z == pytest.approx(0.04)
    assert ext_y == pytest.approx(0.2 / math.sqrt(2) + 0.12)


def test_hover_start_has_the_commanded_clearance():
    for surface, idx in (("ground", 0), ("ceiling", 1), ("sidewall", 2)):
        env = _make(task="hover", surface=surface, hover_clearance_m=0.2)
        _, info = env.reset(seed=0)
        assert info["clearance_m"][idx] == pytest.approx(0.2, abs=1e-12)


def test_proximity_reference_demands_contact():
    env = _make(task="proximity")
    env.reset(seed=0)
    from tunnel_env.scenarios import reference_positions

    t = np.arange(0, 100, 0.1)
    ref = reference_positions(env._refp[0], "proximity", t)
    ext_z, ext_y = level_half_extents_m(env.config)
    assert ref[:, 2].min() < ext_z  # the ground visit: below the envelope's reach
    assert ref[:, 2].max() > 2.0 - ext_z  # ceiling
    assert ref[:, 1].min() < ext_y  # wall_left
    assert ref[:, 1].max() > 2.0 - ext_y  # corner with wall_right
    assert np.abs(np.diff(ref, axis=0)).max() < 0.05  # smooth: < 0.5 m/s
    np.testing.assert_allclose(ref[-1], [2.0 + 0.1 * 99.9, 1.0, 1.0], atol=1e-9)


def test_counter_generator_matches_reference_and_is_standard():
    key = np.uint64(123456789)
    counters = np.arange(20000, dtype=np.uint64)
    got = np.array([uniform(key, c) for c in counters])
    np.testing.assert_array_equal(got, uniforms_reference(int(key), counters))
    assert got.min() > 0.0 and got.max() <= 1.0
    xi = np.array([innovation(key, c) for c in counters])
    assert abs(xi.mean()) < 0.03 and abs(xi.std() - 1) < 0.02
    assert abs(np.corrcoef(xi[:-1], xi[1:])[0, 1]) < 0.03
    other = np.array([uniform(np.uint64(123456790), c) for c in counters[:1000]])
    assert abs(np.corrcoef(got[:1000], other)[0, 1]) < 0.1  # keys give unrelated streams
    n = np.array([normal_pair(key, c) for c in counters[:10000]]).ravel()
    assert abs(n.mean()) < 0.03 and abs(n.std() - 1) < 0.03


def test_ou_with_uniform_innovations_is_gaussian_with_the_configured_std():
    # The wind OU at physics rate: stationary std wind_std_mps2, kurtosis ~3 (CLT).
    a, b = ou_coeffs(0.005, 1.0, 0.4)
    key = np.uint64(99)
    n = 400_000
    xi = np.sqrt(3.0) * (2.0 * uniforms_reference(int(key), np.arange(n)) - 1.0)
    x = np.empty(n)
    acc = 0.0
    for i in range(n):  # plain loop: the recursion is sequential
        acc = a * acc + b * xi[i]
        x[i] = acc
    x = x[2000::50]  # drop the transient, thin to near-independent samples
    assert x.std() == pytest.approx(0.4, rel=0.1)
    kurt = ((x - x.mean()) ** 4).mean() / x.var() ** 2
    assert kurt == pytest.approx(3.0, abs=0.3)


@pytest.mark.parametrize("task", ["bounding", "proximity", "hover"])
def test_observation_lookahead_matches_the_reference_function(task):
    from tunnel_env.scenarios import TASK_CODE, ref_position

    env = _make(task=task, randomize=True)
    env.reset(seed=4)
    s = env.state_vector
    for t in np.arange(0.0, 102.0, 0.37):  # crosses every Case III segment boundary
        s[dyn.S_TIME] = t
        obs, info = env.set_state(s)
        p = s[:3]
        ref = np.array([ref_position(env._refp[0], TASK_CODE[task], t + i * 0.1)
                        for i in range(21)])
        # float32 rounding of p_ref - p; the bounding rows use angle addition (~1e-15).
        np.testing.assert_allclose(env.obs_layout.ref_rel(obs), ref - p, atol=2e-6)
        np.testing.assert_allclose(info["ref_pos_m"], ref[0], atol=0)


def test_rk4_converges_at_fourth_order():
    # Constant body thrust and torque with gyroscopic coupling: the exact solution is
    # unknown in closed form, so compare successive halvings (error ratio 2^4 = 16).
    def run(dt):
        s = np.zeros(dyn.STATE_SIZE)
        s[dyn.S_QUAT] = 1.0
        s[dyn.S_OMEGA:dyn.S_OMEGA + 3] = (0.5, -0.3, 0.8)
        for _ in range(round(0.8 / dt)):
            dyn._rk4(s, 16.0, 0.02, -0.01, 0.005, 0.1, 0.0, -0.2, 1.5, G, 0.1, 0.12, 0.2, dt)
        return s[:13].copy()

    x = [run(0.04 / 2**k) for k in range(4)]
    e = [np.abs(x[k] - x[k + 1]).max() for k in range(3)]
    for k in range(2):
        assert 12 < e[k] / e[k + 1] < 20


def test_clearance_is_mirror_symmetric_across_the_tunnel():
    # Reflecting y -> W - y maps attitude (w, x, y, z) -> (w, -x, y, -z) and swaps the
    # walls; ground and ceiling clearances are unchanged.
    cfg = TunnelFlightConfig()
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        p = np.array([3.0, rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)])
        a = envelope_clearance_m(p, q, cfg)
        b = envelope_clearance_m([p[0], 2.0 - p[1], p[2]], [q[0], -q[1], q[2], -q[3]], cfg)
        np.testing.assert_allclose(b, a[[0, 1, 3, 2]], atol=1e-12)
