"""The inner loop delivers what it is commanded: physical statements, effects off, at rest at (2, 1, z)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import tunnel_env  # noqa: F401
from tunnel_env import dynamics as dyn
from tunnel_env import inner_loop as il
from tunnel_env.geometry import ARM_SIGN_X, ARM_SIGN_Y, SPIN_SIGN

NO_EFFECTS = dict(wind=False, ground_effect=False, ceiling_effect=False,
                  sidewall_effect=False, corner_effect=False)
TILT = math.pi / 10


def _env(z_m=1.0, **kw):
    env = gym.make("TunnelFlight-v1", task="bounding", **NO_EFFECTS, **kw).unwrapped
    env.reset(seed=0)
    s = env.state_vector
    s[0:3] = (2.0, 1.0, z_m)
    env.set_state(s)
    return env


def _fine_env(z_m=1.0):
    """One physics substep per env step, so that every substep can be observed."""
    return _env(z_m, control_dt_s=0.005)


def test_vertical_command_is_delivered_under_lateral_bang_bang():
    env = _env(z_m=1.6)
    vz = []
    for k in range(5):
        obs, *_ = env.step(np.array([1.0 if k % 2 else -1.0, 0.0, -1.0, 0.0], np.float32))
        vz.append(obs[5])
    assert (vz[-1] - vz[0]) / 0.4 == pytest.approx(-3.0, rel=0.02)


@pytest.mark.parametrize("az", [-2.4, 0.0, 2.4])
def test_horizontal_command_is_delivered_whatever_the_vertical(az):
    env = _env(z_m=1.5 if az < 0 else 0.5)
    a = np.array([1.8 / 3.0, 0.0, az / 3.0, 0.0], np.float32)
    vx, vz = [], []
    for _ in range(6):
        obs, *_ = env.step(a)
        vx.append(obs[3])
        vz.append(obs[5])
    t = np.arange(3) * 0.1
    assert np.polyfit(t, vx[3:], 1)[0] == pytest.approx(1.8, rel=0.04)
    assert np.polyfit(t, vz[3:], 1)[0] == pytest.approx(az, abs=0.05)


def test_per_axis_tilt_limit_holds_at_every_substep_and_altitude_is_held():
    env = _fine_env()
    z0 = env.state_vector[2]
    worst = 0.0
    for k in range(18):  # +-1 on x and y, flipped every 0.3 s
        sign = 1.0 if (k // 3) % 2 == 0 else -1.0
        for _ in range(20):
            obs, _, terminated, _, _ = env.step(np.array([sign, sign, 0.0, 0.0], np.float32))
            assert not terminated
            worst = max(worst, abs(obs[6]), abs(obs[7]))
    assert worst <= TILT
    assert worst > 0.9 * TILT  # the command does ask for the limit
    assert abs(env.state_vector[2] - z0) < 0.03  # altitude held within 3 cm


def test_yaw_angle_is_held_at_zero_command_and_recovers():
    env = _fine_env()
    worst = 0.0
    for k in range(18):
        sign = 1.0 if (k // 3) % 2 == 0 else -1.0
        for _ in range(20):
            obs, *_ = env.step(np.array([sign, -sign, 0.0, 0.0], np.float32))
            worst = max(worst, abs(obs[8]))
    for _ in range(400):  # 2 s of hover
        obs, *_ = env.step(np.zeros(4, np.float32))
    assert worst < 0.06
    assert abs(obs[8]) < 2e-3


def test_yaw_follows_the_integral_of_the_yaw_acceleration_command():
    env = _env()
    for _ in range(10):  # 1 s at 0.5 rad/s^2: rate 0.5 rad/s, angle 0.25 rad
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.5], np.float32))
    for _ in range(20):  # 2 s coasting at 0.5 rad/s: angle 1.25 rad
        obs, *_ = env.step(np.zeros(4, np.float32))
    assert obs[11] == pytest.approx(0.5, rel=0.03)
    assert obs[8] == pytest.approx(1.25, abs=0.05)


@pytest.mark.parametrize("fxb, fyb", [(0.0, 0.0), (1.0, 0.5), (5.0, 0.0), (0.0, -5.0),
                                      (4.0, 4.0), (-9.0, 3.0), (0.1, 20.0)])
@pytest.mark.parametrize("fz", [6.81, 9.81, 12.81])
def test_tilt_scale_is_the_largest_that_keeps_both_angles(fxb, fyb, fz):
    s = il.tilt_scale(fxb, fyb, fz, math.tan(TILT), math.sin(TILT), math.cos(TILT))
    assert 0.0 < s <= 1.0

    def angles(k):
        x, y = k * fxb, k * fyb
        return abs(math.atan2(x, fz)), abs(math.asin(y / math.sqrt(x * x + y * y + fz * fz)))

    pitch, roll = angles(s)
    assert pitch <= TILT + 1e-12 and roll <= TILT + 1e-12
    if s < 1.0:  # binding: one angle sits on the limit
        assert max(pitch, roll) == pytest.approx(TILT, abs=1e-9)


def test_target_rotation_is_a_rotation_with_the_thrust_axis_and_yaw():
    rng = np.random.default_rng(0)
    for _ in range(50):
        fxb, fyb = rng.uniform(-3, 3, 2)
        fz = rng.uniform(6.8, 12.8)
        psi = rng.uniform(-math.pi, math.pi)
        Rd = np.array(il.target_rotation(fxb, fyb, fz, math.cos(psi), math.sin(psi))).reshape(3, 3)
        np.testing.assert_allclose(Rd.T @ Rd, np.eye(3), atol=1e-12)
        assert np.linalg.det(Rd) == pytest.approx(1.0, abs=1e-12)
        c, s = math.cos(psi), math.sin(psi)
        f_world = np.array([c * fxb - s * fyb, s * fxb + c * fyb, fz])
        np.testing.assert_allclose(Rd[:, 2], f_world / np.linalg.norm(f_world), atol=1e-12)
        assert math.atan2(Rd[1, 0], Rd[0, 0]) == pytest.approx(psi, abs=1e-12)  # ZYX yaw


def _torques(t, d, km):
    t = np.asarray(t)
    tx = d * sum(ARM_SIGN_Y[i] * t[i] for i in range(4))
    ty = -d * sum(ARM_SIGN_X[i] * t[i] for i in range(4))
    tz = km * sum(SPIN_SIGN[i] * t[i] for i in range(4))
    return t.sum(), tx, ty, tz


@pytest.mark.parametrize("coll, tx, ty, tz", [
    (14.7, 0.2, -0.1, 0.05),   # feasible: delivered exactly
    (14.7, 5.0, 3.0, 0.0),     # roll/pitch saturate: scaled, collective kept
    (27.0, 1.0, 1.0, 0.2),     # near full thrust
    (3.0, -1.0, 0.5, -0.3),    # near zero thrust
    (14.7, 0.0, 0.0, 5.0),     # yaw saturates last
])
def test_thrust_priority_mixer_keeps_collective_and_torque_direction(coll, tx, ty, tz):
    d, km, tmax = 0.2 / math.sqrt(2), 0.016, 2.0 * 14.715 / 4
    t = il.mix(coll, tx, ty, tz, d, km, tmax)
    assert all(0.0 <= ti <= tmax for ti in t)
    c, ox, oy, oz = _torques(t, d, km)
    assert c == pytest.approx(coll, rel=1e-12)
    rp = np.array([ox, oy])
    want = np.array([tx, ty])
    if np.linalg.norm(want) > 0:
        cos = rp @ want / (np.linalg.norm(rp) * np.linalg.norm(want))
        assert cos == pytest.approx(1.0, abs=1e-12)
        assert np.linalg.norm(rp) <= np.linalg.norm(want) * (1 + 1e-12)
    assert abs(oz) <= abs(tz) + 1e-12 and oz * tz >= 0.0
    if coll == 14.7 and tx == 0.2:
        np.testing.assert_allclose((ox, oy, oz), (tx, ty, tz), rtol=1e-12)


def test_yaw_reference_state_integrates():
    env = _env()
    env.step(np.array([0.0, 0.0, 0.0, 1.0], np.float32))
    s = env.state_vector
    assert s[dyn.S_YAWREF] == pytest.approx(0.1, rel=1e-9)
    assert s[dyn.S_YAWANG] == pytest.approx(sum(0.005 * 0.005 * k for k in range(1, 21)), rel=1e-9)
