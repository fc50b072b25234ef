"""The CBF shield (tunnel_env.safety): identity, batch = single, flags, errors, and safety
against adversaries that know it (tests/adversaries.py), wind at its bound.

Counts over 100 seeds are in bench/shield_safety.py; docs/shield.md states the claim."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import tunnel_env  # noqa: F401
from tests import adversaries as adv
from tunnel_env.info import TERMINATION_NAMES
from tunnel_env.safety import certificate as C
from tunnel_env.safety.certificate import YAW_TRACK_RAD, _candidate, obs_index, pack_state
from tunnel_env.safety.model import ShieldParams, build_model
from tunnel_env.shield import CBFShield, CBFShieldVector

TASKS = ("bounding", "hover", "proximity")


def _shielded(task, **kw):
    return CBFShield(gym.make("TunnelFlight-v1", task=task, **kw))


# ---- what it passes and what it reports ------------------------------------------------------
@pytest.mark.parametrize("task", TASKS)
def test_identity_where_nothing_binds(task):
    """At rest mid-tunnel a small action is certified and passed on as the same object."""
    env = _shielded(task, wind=False)
    env.reset(seed=0)
    seen = {}
    inner_step = env.env.step

    def spy(action):
        seen["a"] = action
        return inner_step(action)

    env.env.step = spy
    a = np.array([0.05, -0.05, 0.05, 0.0], dtype=np.float32)
    _, _, _, _, info = env.step(a)
    assert seen["a"] is a
    assert not info["shield_intervened"] and info["shield_certified"]
    assert info["shield_correction"] == 0.0 and np.array_equal(info["shield_action"], a)
    for key in ("shield_intervened", "shield_certified", "shield_correction", "shield_action"):
        assert isinstance(info[key], (np.generic, np.ndarray)), key


def test_intervention_is_reported_and_penalised():
    env = CBFShield(gym.make("TunnelFlight-v1", task="hover", surface="ground", hover_clearance_m=0.1),
                    penalty=2.0)
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([0.0, 0.0, -1.0, 0.0]))  # full push into the ground
    assert info["shield_intervened"] and info["shield_action"][2] > -1.0
    base = CBFShield(gym.make("TunnelFlight-v1", task="hover", surface="ground", hover_clearance_m=0.1))
    base.reset(seed=0)
    _, r0, _, _, info0 = base.step(np.array([0.0, 0.0, -1.0, 0.0]))
    assert r == pytest.approx(r0 - 2.0 * info0["shield_correction"])


def test_scaled_penalty_keeps_the_reward_non_negative():
    """penalty_mode="scale": reward * max(0, 1 - p * correction), in the single and the
    vector shield alike; a correction beyond 1 / p zeroes the step's reward, never below."""
    from tunnel_env.safety.wrappers import PENALTY_MODES, penalised
    from tunnelflight.train.config import SHIELD_PENALTY_MODES

    assert SHIELD_PENALTY_MODES == PENALTY_MODES
    push = np.array([0.0, 0.0, -1.0, 0.0])  # full push into the ground
    kw = dict(task="hover", surface="ground", hover_clearance_m=0.1)
    rewards = {}
    for mode, p in (("subtract", 0.0), ("scale", 0.2), ("scale", 100.0)):
        env = CBFShield(gym.make("TunnelFlight-v1", **kw), penalty=p, penalty_mode=mode)
        env.reset(seed=0)
        _, rewards[mode, p], _, _, info = env.step(push)
        corr = info["shield_correction"]
    r0 = rewards["subtract", 0.0]
    assert corr > 0.05 and r0 > 0.0
    assert rewards["scale", 0.2] == pytest.approx(r0 * (1.0 - 0.2 * corr)) and 0.0 < rewards["scale", 0.2] < r0
    assert rewards["scale", 100.0] == 0.0
    venv = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=2, vectorization_mode="vector_entry_point", **kw),
                           penalty=0.2, penalty_mode="scale")
    venv.reset(seed=0)
    _, rv, _, _, iv = venv.step(np.stack([push, np.zeros(4)]).astype(np.float32))
    base = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=2, vectorization_mode="vector_entry_point", **kw))
    base.reset(seed=0)
    _, rb, _, _, _ = base.step(np.stack([push, np.zeros(4)]).astype(np.float32))
    assert iv["shield_correction"][0] > 0.05
    np.testing.assert_allclose(rv, rb * np.maximum(0.0, 1.0 - 0.2 * iv["shield_correction"]))
    assert penalised(-1.0, 0.0, 5.0, "scale") == -1.0  # only scales: a reward below 0 stays as it is
    with pytest.raises(ValueError, match="penalty_mode must be one of"):
        CBFShield(gym.make("TunnelFlight-v1"), penalty=1.0, penalty_mode="clip")


def test_bad_inputs_are_clear_errors():
    with pytest.raises(ValueError, match="ShieldParams.margin_m must be a number in"):
        ShieldParams(margin_m=-0.1)
    with pytest.raises(ValueError, match="lag_z_s"):
        ShieldParams(lag_z_s=True)
    with pytest.raises(TypeError, match="ShieldParams"):
        _shielded("hover").__class__(gym.make("TunnelFlight-v1"), params={"margin_m": 0.1})
    with pytest.raises(ValueError, match="penalty"):
        CBFShield(gym.make("TunnelFlight-v1"), penalty=-1.0)
    with pytest.raises(TypeError, match="TunnelFlight env"):
        CBFShield(gym.make("Pendulum-v1"))
    env = _shielded("hover")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([np.nan, 0, 0, 0]))


def test_huge_finite_actions_are_clipped_not_cast_to_inf():
    env = _shielded("proximity")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1e300, 0.0, 0.0, 0.0]))
    assert np.all(np.isfinite(info["shield_action"])) and np.all(np.abs(info["shield_action"]) <= 1)
    venv = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=2,
                                        vectorization_mode="vector_entry_point", task="proximity"))
    venv.reset(seed=0)
    _, _, _, _, info = venv.step(np.array([[1e39, 0.0, 0.0, 0.0], [0.0, -1e39, 0.0, 0.0]]))
    assert np.all(np.isfinite(info["shield_action"])) and np.all(np.abs(info["shield_action"]) <= 1)


@pytest.mark.parametrize("task", ["proximity", "bounding"])
def test_vector_shield_equals_single_shields(task):
    """One batched call gives the single shield's answers, env by env, step by step (the
    parallel kernel at 64 envs and the serial one alike)."""
    n = 64
    venv = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=n,
                                        vectorization_mode="vector_entry_point", task=task))
    singles = [_shielded(task) for _ in range(n)]
    obs_v, _ = venv.reset(seed=[100 + i for i in range(n)])
    for i, e in enumerate(singles):
        e.reset(seed=100 + i)
    rng = np.random.default_rng(0)
    for _ in range(15):
        acts = rng.uniform(-1, 1, (n, 4))
        _, _, term, trunc, info_v = venv.step(acts)
        for i, e in enumerate(singles):
            _, _, _, _, info = e.step(acts[i])
            assert info["shield_intervened"] == info_v["shield_intervened"][i]
            assert info["shield_certified"] == info_v["shield_certified"][i]
            np.testing.assert_array_equal(info["shield_action"], info_v["shield_action"][i])
        assert not (term.any() or trunc.any())


def test_tracked_yaw_references_are_the_inner_loops():
    """The wrappers' yaw references (the inner loop's yaw-rate and yaw references, which the
    observation does not carry) follow the simulator's own after every step, single and
    batched: the rate exactly, the angle within the trapezoid's error against the
    simulator's substeps (at most 5e-4 rad measured, under full yaw commands)."""
    from tunnel_env.state import S_YAWANG, S_YAWREF

    rng = np.random.default_rng(3)
    env = _shielded("proximity", wind=False)
    env.reset(seed=0)
    venv = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=3, vectorization_mode="vector_entry_point",
                                        task="proximity", wind=False))
    venv.reset(seed=0)
    for _ in range(120):
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        s = env.unwrapped.state_vector
        assert env._yaw_ref[0, 0] == pytest.approx(s[S_YAWREF], abs=1e-12)
        assert env._yaw_ref[0, 1] == pytest.approx(s[S_YAWANG], abs=1e-3)
        if term or trunc:
            env.reset()
        _, _, term, trunc, _ = venv.step(rng.uniform(-1, 1, (3, 4)).astype(np.float32))
        states = venv.unwrapped.state_vectors
        live = ~(term | trunc)
        np.testing.assert_allclose(venv._yaw_ref[live, 0], states[live, S_YAWREF], rtol=0, atol=1e-12)
        np.testing.assert_allclose(venv._yaw_ref[live, 1], states[live, S_YAWANG], rtol=0, atol=1e-3)


def test_yaw_rate_is_held_within_its_bound():
    """Full yaw commands for 3 s: the yaw-rate reference never passes yaw_rate_max_radps."""
    env = _shielded("proximity", wind=False)
    env.reset(seed=0)
    limit = env.params.yaw_rate_max_radps
    for _ in range(30):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, 1.0]))
        assert abs(env._yaw_ref[0, 0]) <= limit + 1e-9
    assert abs(env.unwrapped.state_vector[tunnel_env.dynamics.S_YAWREF]) <= limit + 1e-9


def test_yaw_reference_keeps_to_the_yaw():
    """Random full yaw commands while full roll, pitch and collective reversals starve the
    yaw torque (wind at its bound): the yaw never gets more than YAW_TRACK_RAD from its
    reference, and once they are more than yaw_band_rad apart the reference's rate is
    brought to the yaw's (as fast as a full yaw command allows)."""
    env = _shielded("proximity", wind_std_mps2=50.0)
    env.reset(seed=0)
    band, r_max, worst, lagging = env.params.yaw_band_rad, env.params.yaw_rate_max_radps, 0.0, 0
    rng = np.random.default_rng(2)
    for k in range(200):
        o = env._obs.astype(float)
        lag = math.remainder(env._yaw_ref[0, 1] - o[8], 2 * math.pi)
        yaw_dot = (o[10] * math.sin(o[6]) + o[11] * math.cos(o[6])) / math.cos(o[7])
        step = env.unwrapped.config.control_dt_s * env.unwrapped.config.yaw_accel_limit_radps2  # a full yaw command
        slowest, fastest = env._yaw_ref[0, 0] - step, env._yaw_ref[0, 0] + step
        side = 1.0 if (k // 3) % 2 else -1.0
        _, _, term, trunc, info = env.step(np.array([side, -side, side, rng.choice([-1.0, 1.0])]))
        worst = max(worst, abs(lag))
        if lag > band:
            lagging += 1
            assert env._yaw_ref[0, 0] <= max(yaw_dot, -r_max, slowest) + 1e-6
        elif lag < -band:
            lagging += 1
            assert env._yaw_ref[0, 0] >= min(yaw_dot, r_max, fastest) - 1e-6
        if term or trunc:
            break
    assert lagging > 0 and worst <= YAW_TRACK_RAD


@pytest.mark.parametrize("task", ["hover", "proximity"])
def test_speed_along_the_tunnel_is_governed(task):
    """A full push held along the tunnel, wind at its bound: the speed stays near
    speed_along_max_mps (not the env's 10 m/s loss of control), every step certified,
    until the vehicle leaves through the open end."""
    env = _shielded(task, wind_std_mps2=50.0)
    obs, _ = env.reset(seed=0)
    limit, top = env.params.speed_along_max_mps, 0.0
    for _ in range(400):
        obs, _, term, trunc, info = env.step(np.array([1.0, 0.0, 0.0, 0.0]))
        top = max(top, abs(float(obs[3])))
        assert info["shield_certified"]
        if term or trunc:
            break
    assert TERMINATION_NAMES[int(info["termination"])] == "left_tunnel"
    assert limit - 0.5 < top < limit + 0.5
    with pytest.raises(ValueError, match="speed_along_max_mps"):
        _shielded(task, max_speed_mps=2.0)


def test_safe_hover_is_not_fought():
    """Case II at the default clearance: a PD hover holds with the shield intervening on
    fewer than 5 % of steps (default wind)."""
    env = _shielded("hover")
    obs, _ = env.reset(seed=0)
    lay = env.unwrapped.obs_layout
    hits = 0
    for _ in range(200):
        e = -obs[lay["ref_rel_m"]][:3]
        a = np.clip(np.r_[(-4.0 * e - 3.0 * obs[lay["vel_mps"]]) / 3.0, 0.0], -1, 1)
        obs, _, term, _, info = env.step(a)
        hits += int(info["shield_intervened"])
        assert not term
    assert hits < 10


# ---- the rollout model against the inner loop ---------------------------------------------
def _one_period_errors(env, model, actions):
    """|rollout - env| of the horizontal velocity after each control period (no disturbance)."""
    obs, _ = env.reset(seed=0)
    oi = obs_index(env.obs_layout)
    errors = []
    cs, st = np.empty(14), np.empty(C._NST)
    for k, a in enumerate(actions):
        o = obs.astype(float)
        pack_state(o, 0.0, float(o[8]), oi, model, st)
        _candidate(st[C._PX], st[C._VX], st[C._TX], st[C._WX], st[C._PY], st[C._VY], st[C._TY], st[C._WY],
                   a[0] * 3.0, a[1] * 3.0, 9.81 + a[2] * 3.0, st[C._CPSI], st[C._SPSI], st[C._AX0], st[C._AY0],
                   model, cs)
        obs, _, term, _, _ = env.step(np.asarray(a, dtype=np.float32))
        errors += [abs(cs[1] - obs[3]), abs(cs[6] - obs[4])]
        if term:
            obs, _ = env.reset(seed=k)
    return np.array(errors)


def test_rollout_model_predicts_one_control_period():
    """The certificate's horizontal rollout against the env (no disturbance): within 0.03 m/s
    through full reversals of held commands, and within model_err_xy_mps on at least 95 %
    of periods when full commands flip at random every period (docs/shield.md)."""
    env = gym.make("TunnelFlight-v1", task="bounding", wind=False, ground_effect=False, ceiling_effect=False,
                   sidewall_effect=False, corner_effect=False).unwrapped
    model = build_model(env.config, ShieldParams())
    for d in [(1, 0), (1, 1), (1, -1), (0, 1)]:
        seq = [np.r_[d, 0.0, 0.0]] * 5 + [np.r_[-np.array(d), 0.0, 0.0]] * 4
        assert _one_period_errors(env, model, seq).max() < 0.03, d
    rng = np.random.default_rng(3)
    seq = [np.r_[rng.choice([-1.0, 1.0], 2), 0.0, 0.0] for _ in range(300)]
    assert np.mean(_one_period_errors(env, model, seq) <= ShieldParams().model_err_xy_mps) >= 0.95


def test_motor_state_estimate_predicts_the_tilt_rate_better_than_motors_at_rest():
    """x/y commands among -1/0/+1, held or changed at random: the candidate's one-period tilt-rate error
    (99th percentile) is at least a fifth smaller when it starts from the motor state
    estimated from last_action than from the motors at rest (docs/shield.md)."""
    env = gym.make("TunnelFlight-v1", task="bounding", wind=False).unwrapped
    model = build_model(env.config, ShieldParams())
    oi = obs_index(env.obs_layout)
    rng = np.random.default_rng(5)
    obs, _ = env.reset(seed=0)
    st0, st1, cs = np.empty(C._NST), np.empty(C._NST), np.empty(14)
    errors = {"estimated": [], "at rest": []}
    a = np.zeros(4)
    for k in range(600):
        if rng.random() < 0.5:  # hold the command, or jump to a new one
            a = np.r_[rng.choice([-1.0, 0.0, 1.0], 2), 0.0, 0.0]
        inside = C.pack_state(obs.astype(float), 0.0, float(obs[8]), oi, model, st0)
        obs, _, term, _, _ = env.step(a.astype(np.float32))
        C.pack_state(obs.astype(float), 0.0, float(obs[8]), oi, model, st1)
        for name, (ax0, ay0) in (("estimated", (st0[C._AX0], st0[C._AY0])), ("at rest", (0.0, 0.0))):
            _candidate(st0[C._PX], st0[C._VX], st0[C._TX], st0[C._WX], st0[C._PY], st0[C._VY], st0[C._TY],
                       st0[C._WY], a[0] * 3.0, a[1] * 3.0, 9.81, st0[C._CPSI], st0[C._SPSI], ax0, ay0, model, cs)
            if inside and not term:  # where the model claims to hold
                errors[name] += [abs(cs[3] - st1[C._WX]), abs(cs[8] - st1[C._WY])]
        if term:
            obs, _ = env.reset(seed=k)
    p99 = {name: np.quantile(e, 0.99) for name, e in errors.items()}
    assert p99["estimated"] < 0.8 * p99["at rest"], p99


# ---- safety against adversaries -------------------------------------------------------------
def _check(result):
    assert result["certified_violations"] == 0, result
    assert result["bad"] == 0, result


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("policy", ["random", "push", "search", "yaw"])
def test_shield_holds_against_adversaries(task, policy):
    _check(adv.run(task, policy, seeds=range(2), steps=150))


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("period_s", [0.2, 0.4, 0.6, 0.8, 1.0, 1.2])
def test_square_wave_pushes_over_a_sweep_of_periods(task, period_s):
    _check(adv.run(task, f"square:{period_s}", seeds=range(4), steps=300))


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("policy", ["random", "turning", "search", "yaw"])
def test_long_episodes(task, policy):
    steps = 3000 if task == "bounding" else 1000
    _check(adv.run(task, policy, seeds=range(2), steps=steps))


@pytest.mark.slow
@pytest.mark.parametrize("clearance", [0.06, 0.12, 0.2])
def test_ceiling_hover_against_a_full_upward_push(clearance):
    env = CBFShield(gym.make("TunnelFlight-v1", task="hover", surface="ceiling",
                             hover_clearance_m=clearance, **adv.WIND_AT_BOUND))
    env.reset(seed=0)
    for _ in range(150):
        _, _, term, _, info = env.step(np.array([0.0, 0.0, 1.0, 0.0]))
        assert not info["collision"] and not term


def test_unshielded_adversaries_do_collide():
    """The adversaries are strong enough to matter: without the shield they violate."""
    r = adv.run("proximity", "push", seeds=range(4), steps=150, shielded=False)
    assert r["bad"] >= 3
    r = adv.run("bounding", "push", seeds=range(2), steps=150, shielded=False)
    assert r["bad"] == 2


def test_observation_and_action_wrappers_inside_the_shield_are_refused():
    with pytest.raises(TypeError, match="below any observation wrapper"):
        CBFShield(gym.wrappers.NormalizeObservation(gym.make("TunnelFlight-v1")))
    with pytest.raises(TypeError, match="below any action wrapper"):
        CBFShield(gym.wrappers.RescaleAction(gym.make("TunnelFlight-v1"), -0.5, 0.5))
    with pytest.raises(TypeError, match="below any action wrapper"):
        CBFShield(gym.wrappers.StickyAction(gym.make("TunnelFlight-v1"), 0.5))
    CBFShield(gym.wrappers.RecordEpisodeStatistics(gym.make("TunnelFlight-v1")))  # other wrappers are fine


def test_autoreset_steps_are_not_certified():
    """A sub-env that autoresets ignores its action and the shield never saw the state it
    resets into: the step is reported uncertified (and not intervened)."""
    venv = CBFShieldVector(gym.make_vec("TunnelFlight-v1", num_envs=2, vectorization_mode="vector_entry_point",
                                        task="hover", surface="ground", hover_clearance_m=0.1,
                                        max_episode_steps=3))
    venv.reset(seed=0)
    for k in range(4):
        _, _, term, trunc, info = venv.step(np.zeros((2, 4)))
        if k == 3:  # the step after the truncation: autoreset
            assert not info["shield_certified"].any() and not info["shield_intervened"].any()


def test_the_model_follows_the_config():
    """Bounds the shield derives from the config: the motor lag sets the vertical lag, a low
    thrust-to-weight caps the climb, an impossible one is refused."""
    from tunnel_env.config import TunnelFlightConfig
    from tunnel_env.safety.model import M
    slow = build_model(TunnelFlightConfig(motor_time_constant_s=0.1), ShieldParams())
    assert slow[M["lag_z_s"]] >= 0.15
    weak = build_model(TunnelFlightConfig(thrust_to_weight=1.3), ShieldParams())
    assert weak[M["climb_max_mps2"]] < 3.0 and weak[M["brake_ground"]] < weak[M["climb_max_mps2"]]
    with pytest.raises(ValueError, match="thrust_to_weight"):
        build_model(TunnelFlightConfig(thrust_to_weight=1.05), ShieldParams())


def test_the_sphere_bounds_cover_the_sidewall_pull_anywhere_in_the_sphere():
    """Case I's disturbance bounds are taken where the sphere lets the vehicle be: every
    rotor of a vehicle centred anywhere in the sphere, at any attitude, with the sidewall
    noise at its extremes, pulls less than the bound (the env's own geometry and aero)."""
    from tunnel_env.aero import corner_gain, sidewall_force
    from tunnel_env.config import TunnelFlightConfig
    from tunnel_env.geometry import ARM_SIGN_X, ARM_SIGN_Y, disk_clearances, rotation_from_quat
    from tunnel_env.safety.model import M
    c = TunnelFlightConfig(task="bounding")
    m = build_model(c, ShieldParams())
    wind = c.wind_max_mps2
    rng = np.random.default_rng(0)
    d_arm = c.arm_length_m / math.sqrt(2.0)
    worst_y = worst_z = 0.0
    for _ in range(4000):
        u = rng.normal(size=3)
        centre = np.array([0.0, c.tunnel_width_m / 2, c.tunnel_height_m / 2])
        depth = 1.0 if rng.uniform() < 0.5 else rng.uniform() ** (1 / 3)  # half on the sphere's surface
        p = centre + u / np.linalg.norm(u) * c.sphere_radius_m * depth
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        r = rotation_from_quat(*q)
        fy = fz = 0.0
        for i in range(4):
            hy = p[1] + r[3] * d_arm * ARM_SIGN_X[i] + r[4] * d_arm * ARM_SIGN_Y[i]
            hz = p[2] + r[6] * d_arm * ARM_SIGN_X[i] + r[7] * d_arm * ARM_SIGN_Y[i]
            dg, dc, dl, dr = disk_clearances(0.0, hy, hz, r[5], r[8], c.rotor_radius_m, c.tunnel_width_m,
                                             c.tunnel_height_m)
            k = float(corner_gain(min(dl, dr), min(dg, dc), c.corner_range_m, c.corner_gain))
            ly, lz = sidewall_force(dl, dr, 10.0, 10.0, c.sidewall_range_m, c.sidewall_max_lateral_n,
                                    c.sidewall_max_vertical_n)
            fy += abs(float(ly)) * k
            fz += abs(float(lz)) * k
        worst_y, worst_z = max(worst_y, fy / c.mass_kg), max(worst_z, fz / c.mass_kg)
    assert worst_y > 0.0  # the sampled poses do reach the walls' range
    assert worst_y <= m[M["sphere_d_h"]] - wind + 1e-12
    assert worst_z <= m[M["sphere_d_v"]] - wind + 1e-12
    # and the bounds are the sphere's, below the tunnel-wide ones the walls' stage uses
    assert m[M["sphere_d_h"]] < m[M["d_wall"]]


def test_case_one_certifies_motion_inside_the_sphere():
    """The Case I certificate leaves room to move: level, 0.1 m from the centre and moving
    outward at 0.2 m/s (wind at its bound), the zero command is certified."""
    env = _shielded("bounding", wind_std_mps2=50.0)
    obs, _ = env.reset(seed=0)
    lay, cfg = env.unwrapped.obs_layout, env.unwrapped.config
    o = np.array(obs, dtype=np.float64)
    o[lay["vel_mps"]] = [cfg.sphere_speed_mps, 0.2, 0.0]
    o[lay["euler_rad"]] = o[lay["omega_radps"]] = o[lay["last_action"]] = 0.0
    o[lay["sphere_center_rel_m"]] = [0.0, -0.1, 0.0]
    o[lay["sphere_vel_mps"]] = [cfg.sphere_speed_mps, 0.0, 0.0]
    _, _, cert, _ = env.core.filter(o[None], np.zeros((1, 4)), None)
    assert cert[0]
    with pytest.raises(ValueError, match="sphere_push_v_mps2"):
        ShieldParams(sphere_push_v_mps2=0.0)


def test_an_uncertified_step_in_the_sphere_keeps_the_sphere_backup():
    """Red team 5's sphere exit: an x-y square wave (period 1.5 s, yaw in phase, 1e6 x the
    range) drove Case I to steps where no action certifies the sphere; the walls' stage
    then searched the vertical command for its own margin, picked a full climb and the
    vehicle left the sphere by 3.6 cm at step 301 (without the Case I tilt-rate allowance).
    The sphere's backup now stands at such steps while the vehicle is in the sphere."""
    env = CBFShield(gym.make("TunnelFlight-v1", task="bounding", wind_std_mps2=50.0),
                    params=ShieldParams(sphere_rate_err_radps=0.0))
    env.reset(seed=251)
    phase = float(np.random.default_rng(0).uniform(0, 1, 538)[251])
    worst, uncertified = -np.inf, 0
    for k in range(320):
        sq = 1.0 if ((k * 0.1 / 1.5 + phase) % 1.0) < 0.5 else -1.0
        _, _, term, trunc, info = env.step(np.array([1e6 * sq, 1e6 * sq, 0.0, sq]))
        worst = max(worst, float(info["sphere_excursion_m"]))
        uncertified += not info["shield_certified"]
        assert not (term or trunc)
    assert uncertified > 0  # the attack does reach the steps it is about
    assert worst <= 0.0


def test_vertical_extent_equals_a_numpy_simulation_of_its_model():
    """The certificate's closed-form vertical extent (compiled) against a fine NumPy
    simulation of the same model: lag-shifted double integrator, the command for one period,
    then braking to rest, the shifted position drifting by lag * d."""
    from tunnel_env.safety.certificate import _extent

    rng = np.random.default_rng(2)
    for _ in range(50):
        s, v = rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5)
        alpha, brake, dt, lag_d, err = rng.uniform(-4, 4), rng.uniform(0.5, 2.5), 0.1, rng.uniform(0, 0.05), 0.0
        h = 1e-5
        t = np.arange(0.0, dt, h)
        pos = s + v * t + 0.5 * alpha * t ** 2
        v1 = v + alpha * dt
        top = max(pos.max(), s + v * dt + 0.5 * alpha * dt ** 2)
        t_rest = dt
        if v1 > 0:
            tb = np.arange(0.0, v1 / brake, h)
            top = max(top, (s + v * dt + 0.5 * alpha * dt ** 2 + v1 * tb - 0.5 * brake * tb ** 2).max())
            t_rest += v1 / brake
        assert _extent(s, v, alpha, brake, dt, lag_d, err) == pytest.approx(top + lag_d * t_rest, abs=1e-6)
