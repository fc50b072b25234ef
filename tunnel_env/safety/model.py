"""What the shield assumes about the vehicle, as numbers derived once from the env's config.

The shield's certificate (``certificate.py``, docs/shield.md) reasons about a per-axis
double integrator behind a first-order lag, with bounded commands, a bounded disturbance
and an envelope that covers every attitude the inner loop allows. This module turns a
``TunnelFlightConfig`` and a ``ShieldParams`` into those numbers: the limits on the
vehicle centre, the push each backup can deliver, the disturbance along each axis, and
the lags; they are packed into one float vector the compiled kernel reads by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from tunnel_env.aero import ceiling_effect_ratio, ground_effect_ratio
from tunnel_env.barriers import BarrierParams
from tunnel_env.config import SURFACES, TunnelFlightConfig
from tunnel_env.geometry import envelope_clearance_m


@dataclass(frozen=True)
class ShieldParams:
    """The shield's tunable assumptions (defaults: measured, see docs/shield.md).

    :param lag_z_s: the same for the vertical (s, [0, 1]; motor lag, 0.018 s measured).
    :param model_err_xy_mps: the rollout's error of the horizontal velocity against the
        inner loop, added toward every surface (m/s, [0, 2]; measured at most 0.03 m/s
        over 0.1-0.8 s of full commands, docs/shield.md).
    :param model_err_z_mps: the same, vertical (m/s, [0, 2]).
    :param model_err_rate_radps: the rollout's error of the tilt rate at the end of the
        candidate period, added toward each wall at the start of the walls' backups (rad/s,
        [0, 2]; measured, docs/shield.md).
    :param sphere_rate_err_radps: the same allowance in the Case I sphere's backups (rad/s,
        [0, 2]; 0.3 as for the walls: Case I's measured error behind this shield is
        0.18-0.20 rad/s at the 99.9th percentile, docs/shield.md).
    :param margin_m: distance kept on top of each surface's safe distance and inside
        the Case I sphere (m, [0, 0.2]).
    :param reserve_m: the agent's action (and the closest replacement) must keep this much
        more than the limits (m, [0, 0.2]); it absorbs one step of model error, so the
        braking the certificate relied on is still certified at the next step.
    :param tilt_margin_rad: the envelope covers roll and pitch up to the tilt limit plus
        this (rad, [0, 0.3]); a state tilted beyond it is reported uncertified.
    :param yaw_rate_max_radps: the yaw rate the shield allows (rad/s, (0, 2]): the lag
        model was measured with the yaw held; yaw commands that would exceed it are cut.
    :param hold_yaw_rad: beyond this |yaw| (rad, (0, pi]) the shield also cuts yaw
        commands that turn further away from yaw 0.
    :param yaw_band_rad: once the yaw and its reference are further apart than this (rad,
        (0, 0.3)), yaw commands that would widen the gap are cut (the reference's rate is
        brought to the yaw's), ahead of the hold.
    :param speed_along_max_mps: Cases II and III: the speed along the tunnel the shield's
        governor holds to (m/s, (0, 10], below the env's max_speed_mps; the open ends are
        not surfaces, but a held push would end the episode by loss of control).
    :param sphere_push_v_mps2: Case I: the vertical push the sphere's backup uses (m/s^2,
        (0, 10], capped at the env's accel_limit_z_mps2). Less leaves more thrust to tilt:
        the horizontal push is sin(tilt limit) (g - this), shared by x and y; 2.0 balances
        the net braking of the three axes at the default config (docs/shield.md).
    """

    lag_z_s: float = 0.03
    model_err_xy_mps: float = 0.1
    model_err_z_mps: float = 0.05
    model_err_rate_radps: float = 0.3
    sphere_rate_err_radps: float = 0.3
    margin_m: float = 0.02
    reserve_m: float = 0.03
    tilt_margin_rad: float = 0.05
    yaw_rate_max_radps: float = 0.2
    hold_yaw_rad: float = 0.2
    yaw_band_rad: float = 0.1
    speed_along_max_mps: float = 3.0
    sphere_push_v_mps2: float = 2.0

    _RANGES = {
        "lag_z_s": (0.0, 1.0, True),
        "model_err_xy_mps": (0.0, 2.0, True), "model_err_z_mps": (0.0, 2.0, True),
        "model_err_rate_radps": (0.0, 2.0, True), "sphere_rate_err_radps": (0.0, 2.0, True), "margin_m": (0.0, 0.2, True), "reserve_m": (0.0, 0.2, True),
        "tilt_margin_rad": (0.0, 0.3, True), "yaw_rate_max_radps": (0.0, 2.0, False),
        "hold_yaw_rad": (0.0, math.pi, False), "yaw_band_rad": (0.0, 0.3, False),
        "speed_along_max_mps": (0.0, 10.0, False), "sphere_push_v_mps2": (0.0, 10.0, False),
    }

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi, closed = self._RANGES[f.name]
            ok = (isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
                  and math.isfinite(v) and (lo <= v if closed else lo < v) and v <= hi)
            if not ok:
                bracket = "[" if closed else "("
                raise ValueError(f"ShieldParams.{f.name} must be a number in {bracket}{lo}, {hi}], got {v!r}")

    def with_(self, **kw) -> ShieldParams:
        return replace(self, **kw)


# Horizontal rollout step (s) and longest braking time it follows (s), assumptions: the
# attitude loop's fastest mode is the 25 1/s rate loop; 2.5 s stops 2 m/s at 0.8 m/s^2.
ROLLOUT_STEP_S = 0.01
BRAKE_STEP_S = 0.02  # after the candidate period (the counts of docs/shield.md were taken with it)
ROLLOUT_HORIZON_S = 2.5
# Names of the entries of the model vector, in order; the kernel indexes by M_<NAME>.
MODEL_FIELDS = (
    "dt_s", "gravity_mps2", "act_x", "act_y", "act_z", "act_yaw",  # control period, action scale
    "tan_pitch", "sin_roll", "cos_roll", "tilt_limit_rad",  # the inner loop's tilt limits
    # the attitude loop the horizontal rollout reproduces (config att_* fields, mixer headroom)
    "att_gain", "att_accel", "att_rate_limit", "att_rate_gain", "att_torque_accel", "motor_lag_s",
    "mix_arm_m", "rotor_max_n", "mass_kg", "inertia_xy",
    "lag_z_s", "model_err_xy_mps", "model_err_z_mps", "model_err_rate_radps", "sphere_rate_err_radps",
    # limits on the centre position (m): walls (y) and ground/ceiling (z)
    "y_lo", "y_hi", "z_lo", "z_hi",
    # disturbance toward each side (m/s^2) and the net braking away from it
    "d_along", "d_wall", "brake_wall", "d_ground", "brake_ground", "d_ceiling", "brake_ceiling",
    "suction_ceiling",  # extra thrust fraction at the ceiling's limit: push up eps (g + u_z)
    "climb_max_mps2",  # the upward acceleration the rotors deliver at the tilt limit
    # Case I sphere: horizontal and vertical backup push, disturbance along each, radius kept
    "sphere_push_h", "sphere_push_v", "sphere_d_h", "sphere_d_v", "sphere_margin",
    # real-state checks
    "min_clear_ground", "min_clear_ceiling", "min_clear_wall", "tilt_max_rad",
    "yaw_rate_max", "hold_yaw", "yaw_band", "reserve_m",
    "speed_along_max",  # Cases II and III: the speed along the tunnel kept (m/s)
    "sphere_inside_limits",  # 1: the Case I sphere lies inside the surfaces' limits on the centre
    # the backups' settled tail (settle_terms): the tilt error it allows (rad, 0: off), bounds
    # per unit (e, w, al) on every later |tilt error| and |torque command|, and the largest
    # and smallest later sum of tilt errors
    "settle_eps", "settle_ge0", "settle_ge1", "settle_ge2", "settle_gc0", "settle_gc1", "settle_gc2",
    "settle_up0", "settle_up1", "settle_up2", "settle_lo0", "settle_lo1", "settle_lo2",
)
M = {name: i for i, name in enumerate(MODEL_FIELDS)}


# Config fields whose defaults the shield's measured claims (docs/shield.md) were taken at;
# changing them changes the inner loop the model reduces, and the red-team sweep found
# violations (with honest flags) for larger motor lags, low thrust-to-weight, a 0.5 s
# control period, a 10x inertia, a stronger wind bound or sidewall, no yaw-rate gain and
# a 0.9 m tunnel.
MEASURED_AT_DEFAULTS = (
    "motor_time_constant_s", "thrust_to_weight", "control_dt_s", "inertia_kgm2", "mass_kg",
    "wind_max_mps2", "sidewall_max_lateral_n", "yaw_rate_kp_nms_per_rad", "tunnel_width_m",
    "att_angle_gain_1ps", "att_angle_accel_radps2", "att_rate_limit_radps", "att_rate_gain_1ps",
    "att_torque_limit_nm",
)


def unmeasured_fields(config: TunnelFlightConfig) -> list[str]:
    """The MEASURED_AT_DEFAULTS fields that ``config`` sets away from their defaults."""
    default = type(config)()
    return [f for f in MEASURED_AT_DEFAULTS if getattr(config, f) != getattr(default, f)]


def hover_inside_margin(config: TunnelFlightConfig, model: np.ndarray) -> bool:
    """Whether a Case II hover reference lies outside the centre limits of ``model``."""
    from tunnel_env.scenarios import hover_point_m

    _, y, z = hover_point_m(config)
    return not (model[M["y_lo"]] <= y <= model[M["y_hi"]] and model[M["z_lo"]] <= z <= model[M["z_hi"]])


def envelope_extents_m(config: TunnelFlightConfig, tilt_rad: float) -> tuple[float, float]:
    """(vertical, lateral) largest distance from the centre to the envelope over roll and
    pitch in [-tilt, tilt] and every yaw (m), on a grid plus the corners."""
    w, h = config.tunnel_width_m, config.tunnel_height_m
    p = (0.0, w / 2, h / 2)
    ev = el = 0.0
    angles = np.linspace(-tilt_rad, tilt_rad, 9)
    for yaw in np.linspace(0.0, math.pi / 2, 13):  # the X layout repeats every 90 degrees
        for roll in angles:
            for pitch in angles:
                cr, sr = math.cos(roll / 2), math.sin(roll / 2)
                cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
                cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
                q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
                g, c, wl, wr = envelope_clearance_m(p, q, config)
                ev = max(ev, h / 2 - g, h / 2 - c)
                el = max(el, w / 2 - wl, w / 2 - wr)
    return ev, el


def _sphere_terms(config: TunnelFlightConfig, params: ShieldParams, ev: float) -> dict:
    """Case I's backup pushes and disturbance bounds, where the sphere lets the vehicle be.

    While the certified trajectory stays in the sphere (centre on the tunnel's axis), every
    rotor disk keeps at least W/2 - r - arm - rotor radius from a wall (and H/2 - r - arm
    - rotor radius from ground and ceiling): the sidewall pull is bounded there, and the
    corner gain applies only if both can come within its range. The vertical backup uses
    at most ``params.sphere_push_v_mps2``, so the collective stays within g -+ that, and
    the horizontal push is what the tilt limit delivers at its low end.
    """
    r = config.sphere_radius_m
    reach = config.arm_length_m + config.rotor_radius_m
    d_wall = config.tunnel_width_m / 2 - r - reach
    d_floor = config.tunnel_height_m / 2 - r - reach
    corner = config.corner_effect and d_wall <= config.corner_range_m and d_floor <= config.corner_range_m
    k = config.corner_gain if corner else 1.0
    strength = max(0.0, 1.0 - max(d_wall, 0.0) / config.sidewall_range_m) if config.sidewall_effect else 0.0
    wind = config.wind_max_mps2 * config.wind
    d_h = wind + 4.0 * config.sidewall_max_lateral_n * strength * k / config.mass_kg
    d_v = wind + 4.0 * config.sidewall_max_vertical_n * strength * k / config.mass_kg
    zc = config.tunnel_height_m / 2
    low = max(zc - r - ev, 1e-3)
    top = max(config.tunnel_height_m - zc - r - ev, 1e-3)
    extra = 0.0
    if config.ground_effect:
        extra += float(ground_effect_ratio(low, config.rotor_radius_m, config.thrust_ratio_cap)) - 1.0
    if config.ceiling_effect:
        extra += float(ceiling_effect_ratio(top, config.rotor_radius_m, config.ceiling_a1,
                                            config.ceiling_a2_cm, config.thrust_ratio_cap)) - 1.0
    d_v += extra * k * (config.gravity_mps2 + config.accel_limit_z_mps2)
    push_v = min(params.sphere_push_v_mps2, config.accel_limit_z_mps2)
    push_h = min(config.accel_limit_xy_mps2, math.sin(config.tilt_limit_rad) * (config.gravity_mps2 - push_v))
    return {"sphere_push_h": push_h, "sphere_push_v": push_v, "sphere_d_h": d_h, "sphere_d_v": d_v}


# The settled tail's largest tilt error (rad) and the inflation of its linear bounds: the angle
# law's sin(e) and the geometric error's sin(a) / a are linearised there (gain change at most
# eps^2 / 3; the bounds are taken at both ends of that range and inflated). A larger eps
# stops the rollouts sooner but loosens the bound (`bench/shield_settle.py --eps 0.1 0.01
# 0.005` compares them; docs/shield.md).
SETTLE_EPS_RAD, SETTLE_INFLATE = 0.01, 1.02


def _rollout_matrix(gain: float, rate_gain: float, km: float, h: float) -> np.ndarray:
    """One BRAKE_STEP_S rollout step of one tilt axis (certificate._att_step) without its
    clips: (e, w, al) -> (e, w, al), e the tilt error to a held target."""
    al = np.array([-km * rate_gain * gain, -km * rate_gain, 1.0 - km])
    w = np.array([0.0, 1.0, 0.0]) + h * al
    e = np.array([1.0, 0.0, 0.0]) + h * w
    return np.array([e, w, al])


def settle_terms(config: TunnelFlightConfig) -> dict:
    """Bounds that let a backup's rollout stop once its tilt axes are *settled*.

    While no clip binds (angle law linear, rate and torque commands inside their limits) a
    tilt axis follows x_{k+1} = A x_k, x = (tilt error, rate, motor state). For every later
    step: |e_k| <= ge . |x_0|, |c_k| <= gc . |x_0| (c the rate loop's torque command), and
    the sum of e_1..e_k lies between lo . x_0 and up . x_0 taken per component (x_i up_i
    for x_i >= 0, x_i lo_i otherwise). The certificate uses them once these bounds keep the
    clips from binding: the rest of the backup is then a deceleration in closed form
    (docs/shield.md). ``settle_eps`` is 0 (the tail is off) when A is not stable.
    """
    h = BRAKE_STEP_S
    lag = config.motor_time_constant_s
    km = 1.0 - math.exp(-h / lag) if lag > 0 else 1.0
    gain, rate_gain = config.att_angle_gain_1ps, config.att_rate_gain_1ps
    eps = min(SETTLE_EPS_RAD, 0.9 * config.att_angle_accel_radps2 / gain ** 2,
              0.9 * config.att_rate_limit_radps / gain)
    ge, gc, up, lo = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    stable = True
    for g in (gain, gain * (1.0 - eps ** 2 / 3.0)):
        a = _rollout_matrix(g, rate_gain, km, h)
        if max(abs(np.linalg.eigvals(a))) >= 0.999:
            stable = False
            break
        ak, total = np.eye(3), np.zeros(3)
        for _ in range(100000):
            ge = np.maximum(ge, np.abs(ak[0]))
            gc = np.maximum(gc, rate_gain * np.abs(-g * ak[0] - ak[1]))
            ak = a @ ak
            total = total + ak[0]
            up, lo = np.maximum(up, total), np.minimum(lo, total)
            if np.abs(ak).max() < 1e-13:
                break
    out = {"settle_eps": eps if stable else 0.0}
    for name, vec in (("ge", ge), ("gc", gc), ("up", up), ("lo", lo)):
        for i in range(3):
            out[f"settle_{name}{i}"] = SETTLE_INFLATE * vec[i]
    return out


def build_model(config: TunnelFlightConfig, params: ShieldParams) -> np.ndarray:
    """The model vector (MODEL_FIELDS order) for ``config`` under ``params``.

    Safe distances, pushes and disturbance bounds are the barriers' robust preset
    (``BarrierParams.default()``): ceiling suction, sidewall pull of four rotors, the
    corner gain and the wind bound (docs/shield.md lists each).
    """
    bp = BarrierParams.default()
    ds = bp.surface_safe_distance(config)
    brake = bp.surface_accel_max(config)
    idx = {s: SURFACES.index(s) for s in SURFACES}
    push_h = brake[idx["wall_left"]] + bp.disturbance_along(config, "lateral")
    # What the collective can climb at the tilt limit (all four rotors at full): a low
    # thrust-to-weight caps the ground's backup below accel_limit_z_mps2.
    climb = min(config.accel_limit_z_mps2, config.gravity_mps2 * (
        config.thrust_to_weight * math.cos(config.tilt_limit_rad + params.tilt_margin_rad) - 1.0))
    if climb <= bp.disturbance_along(config, "vertical"):
        raise ValueError(f"thrust_to_weight={config.thrust_to_weight} leaves {climb:.3f} m/s^2 of climb, "
                         f"not more than the vertical disturbance bound "
                         f"{bp.disturbance_along(config, 'vertical'):.3f} m/s^2: the shield cannot brake a fall")
    brake_ground = min(brake[idx["ground"]], climb - bp.disturbance_along(config, "vertical"))
    tilt = config.tilt_limit_rad + params.tilt_margin_rad
    ev, el = envelope_extents_m(config, tilt)
    mg = params.margin_m
    m = np.zeros(len(MODEL_FIELDS))
    L = config.accel_limits
    vals = {
        "dt_s": config.control_dt_s, "gravity_mps2": config.gravity_mps2,
        "act_x": L[0], "act_y": L[1], "act_z": L[2], "act_yaw": L[3],
        "tan_pitch": math.tan(config.tilt_limit_rad), "sin_roll": math.sin(config.tilt_limit_rad),
        "cos_roll": math.cos(config.tilt_limit_rad), "tilt_limit_rad": config.tilt_limit_rad,
        "att_gain": config.att_angle_gain_1ps, "att_accel": config.att_angle_accel_radps2,
        "att_rate_limit": config.att_rate_limit_radps, "att_rate_gain": config.att_rate_gain_1ps,
        "att_torque_accel": config.att_torque_limit_nm / config.inertia_kgm2[0],
        "motor_lag_s": config.motor_time_constant_s, "mix_arm_m": config.arm_length_m / math.sqrt(2.0),
        "rotor_max_n": config.rotor_thrust_max_n, "mass_kg": config.mass_kg,
        "inertia_xy": config.inertia_kgm2[0],
        # the motor lag, unless the parameter says more
        "lag_z_s": max(params.lag_z_s, 1.5 * config.motor_time_constant_s),
        "model_err_xy_mps": params.model_err_xy_mps, "model_err_z_mps": params.model_err_z_mps,
        "model_err_rate_radps": params.model_err_rate_radps,
        "sphere_rate_err_radps": params.sphere_rate_err_radps,
        "y_lo": ds[idx["wall_left"]] + el + mg,
        "y_hi": config.tunnel_width_m - ds[idx["wall_right"]] - el - mg,
        "z_lo": ds[idx["ground"]] + ev + mg,
        "z_hi": config.tunnel_height_m - ds[idx["ceiling"]] - ev - mg,
        # The walls' backup gets the horizontal push delivered at any vertical command; along
        # the tunnel (open ends, not a surface) only the wind acts.
        "d_along": config.wind_max_mps2 * config.wind,
        "d_wall": bp.disturbance_along(config, "lateral"),
        "brake_wall": push_h - bp.disturbance_along(config, "lateral"),
        "d_ground": bp.disturbance_along(config, "vertical"), "brake_ground": brake_ground,
        "d_ceiling": bp.disturbance_along(config, "vertical"), "brake_ceiling": brake[idx["ceiling"]],
        "suction_ceiling": float(bp.ceiling_suction(config, ds[idx["ceiling"]])),
        "climb_max_mps2": climb,
        "min_clear_ground": ds[idx["ground"]], "min_clear_ceiling": ds[idx["ceiling"]],
        "min_clear_wall": ds[idx["wall_left"]], "tilt_max_rad": tilt,
        "yaw_rate_max": params.yaw_rate_max_radps, "hold_yaw": params.hold_yaw_rad,
        "yaw_band": params.yaw_band_rad, "speed_along_max": params.speed_along_max_mps,
        "reserve_m": params.reserve_m,
    }
    if config.task == "bounding":
        vals.update(_sphere_terms(config, params, ev))
    else:  # no sphere: the entries are unused
        vals.update(sphere_push_h=push_h, sphere_push_v=config.accel_limit_z_mps2,
                    sphere_d_h=bp.disturbance_along(config, "lateral"),
                    sphere_d_v=bp.disturbance_along(config, "vertical"))
    vals["sphere_margin"] = mg
    vals.update(settle_terms(config))
    if config.task == "bounding":
        zc, yc, r = config.tunnel_height_m / 2, config.tunnel_width_m / 2, config.sphere_radius_m
        vals["sphere_inside_limits"] = float(vals["y_lo"] <= yc - r and yc + r <= vals["y_hi"]
                                             and vals["z_lo"] <= zc - r and zc + r <= vals["z_hi"])
    for k, v in vals.items():
        m[M[k]] = v
    if params.speed_along_max_mps >= config.max_speed_mps:
        raise ValueError(f"ShieldParams.speed_along_max_mps={params.speed_along_max_mps} must be below the env's "
                         f"max_speed_mps={config.max_speed_mps} (beyond it the episode ends by loss of control)")
    if vals["brake_wall"] <= 0:
        raise ValueError(f"no braking left toward the walls after the disturbance: "
                         f"{vals['brake_wall']:.3f} m/s^2")
    if vals["y_lo"] >= vals["y_hi"] or vals["z_lo"] >= vals["z_hi"]:
        raise ValueError(
            "the tunnel leaves no room for the shield's envelope: centre limits "
            f"y [{vals['y_lo']:.3f}, {vals['y_hi']:.3f}], z [{vals['z_lo']:.3f}, {vals['z_hi']:.3f}] m "
            "(lower ShieldParams.margin_m or tilt_margin_rad, or widen the tunnel)")
    for push, d in (("sphere_push_h", "sphere_d_h"), ("sphere_push_v", "sphere_d_v")):
        if vals[push] <= vals[d]:
            raise ValueError(f"no braking authority left in the sphere: {push} {vals[push]:.3f} "
                             f"<= {d} {vals[d]:.3f} m/s^2")
    return m


def describe(model: np.ndarray) -> str:
    """Markdown table of a model vector (docs/shield.md prints the default one)."""
    rows = ["| quantity | value |", "|---|---|"]
    rows += [f"| `{n}` | {model[i]:.4g} |" for i, n in enumerate(MODEL_FIELDS)]
    return "\n".join(rows)
