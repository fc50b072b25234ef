"""The compiled kernel's parameter vector, named by the config fields it copies.

The kernel takes every constant of an env as one float64 vector (a numba function with
sixty scalar arguments would compile slowly and pass them badly). Its entries are named
here once: ``CONFIG_PARAMS`` are ``TunnelFlightConfig`` fields and properties copied as
they are, each at index ``P_<FIELD NAME>``; ``DERIVED_PARAMS`` are quantities computed
once from the config so that the hot loop does no exp, sqrt or trig of constants.
"""

from __future__ import annotations

import math

import numpy as np

from tunnel_env.noise import ou_coeffs
from tunnel_env.scenarios import TASK_CODE

# (config attribute, size) copied as float(s); booleans become 1.0 / 0.0.
CONFIG_PARAMS: tuple[tuple[str, int], ...] = (
    ("mass_kg", 1), ("gravity_mps2", 1), ("inertia_kgm2", 3), ("rotor_radius_m", 1),
    ("yaw_moment_coeff_m", 1), ("rotor_thrust_max_n", 1),
    ("accel_limit_xy_mps2", 1), ("accel_limit_z_mps2", 1), ("yaw_accel_limit_radps2", 1),
    ("att_angle_gain_1ps", 1), ("att_angle_accel_radps2", 1), ("att_rate_limit_radps", 1),
    ("att_rate_gain_1ps", 1), ("att_rate_ki_1ps2", 1), ("att_integral_limit_rad", 1),
    ("att_torque_limit_nm", 1), ("yaw_angle_gain_1ps", 1), ("yaw_angle_accel_radps2", 1),
    ("yaw_rate_kp_nms_per_rad", 1), ("yaw_rate_limit_radps", 1),
    ("tunnel_width_m", 1), ("tunnel_height_m", 1), ("tunnel_length_m", 1),
    ("ground_effect", 1), ("ceiling_effect", 1), ("sidewall_effect", 1),
    ("corner_effect", 1), ("wind", 1),
    ("ceiling_a1", 1), ("ceiling_a2_cm", 1), ("thrust_ratio_cap", 1),
    ("sidewall_max_lateral_n", 1), ("sidewall_max_vertical_n", 1), ("sidewall_range_m", 1),
    ("corner_gain", 1), ("corner_range_m", 1), ("wind_max_mps2", 1),
    ("physics_dt_s", 1), ("n_substeps", 1), ("control_dt_s", 1), ("lookahead_steps", 1),
    ("sphere_radius_m", 1), ("reward_length_scale_m", 1), ("min_clearance_m", 1),
    ("max_speed_mps", 1), ("body_half_extents_m", 3), ("unsafe_clearance_m", 1),
)

# (name, size, meaning) of the quantities derived in pack_params.
DERIVED_PARAMS: tuple[tuple[str, int, str], ...] = (
    ("task_code", 1, "TASK_CODE[config.task]"),
    ("arm_diag_m", 1, "arm_length_m / sqrt(2): rotor hub offset along body x and y"),
    ("cos_max_tilt", 1, "cos(max_tilt_rad): loss of control when R[2, 2] is below it"),
    ("motor_alpha", 1, "1 - exp(-dt / motor_time_constant_s): exact first-order lag step"),
    ("ratio_cap_threshold", 1, "1 - 1 / thrust_ratio_cap: where the ratio models reach the cap"),
    ("wind_ou_a", 1, "wind OU decay per substep"),
    ("wind_ou_b", 1, "wind OU innovation scale per substep, m/s^2"),
    ("sidewall_ou_a_lateral", 1, "sidewall lateral OU decay per substep"),
    ("sidewall_ou_b_lateral", 1, "sidewall lateral OU innovation scale, N"),
    ("sidewall_ou_a_vertical", 1, "sidewall vertical OU decay per substep"),
    ("sidewall_ou_b_vertical", 1, "sidewall vertical OU innovation scale, N"),
    ("lookahead_sin", 3, "sin of each Case I sinusoid's phase advance per control step"),
    ("lookahead_cos", 3, "cos of each Case I sinusoid's phase advance per control step"),
    ("tan_tilt_limit", 1, "tan(tilt_limit_rad)"),
    ("sin_tilt_limit", 1, "sin(tilt_limit_rad)"),
    ("cos_tilt_limit", 1, "cos(tilt_limit_rad)"),
)


def _offsets() -> dict[str, slice]:
    out, start = {}, 0
    for name, size, *_ in CONFIG_PARAMS + DERIVED_PARAMS:
        out[name] = slice(start, start + size)
        start += size
    return out


PARAM_SLICES = _offsets()
PARAM_SIZE = max(sl.stop for sl in PARAM_SLICES.values())

# Indices the kernel reads (module-level ints: numba folds them as constants). A vector
# field's name is the index of its x entry; y and z follow.
P_MASS_KG = PARAM_SLICES["mass_kg"].start
P_GRAVITY_MPS2 = PARAM_SLICES["gravity_mps2"].start
P_INERTIA_KGM2 = PARAM_SLICES["inertia_kgm2"].start
P_ROTOR_RADIUS_M = PARAM_SLICES["rotor_radius_m"].start
P_YAW_MOMENT_COEFF_M = PARAM_SLICES["yaw_moment_coeff_m"].start
P_ROTOR_THRUST_MAX_N = PARAM_SLICES["rotor_thrust_max_n"].start
P_ACCEL_LIMIT_XY_MPS2 = PARAM_SLICES["accel_limit_xy_mps2"].start
P_ACCEL_LIMIT_Z_MPS2 = PARAM_SLICES["accel_limit_z_mps2"].start
P_YAW_ACCEL_LIMIT_RADPS2 = PARAM_SLICES["yaw_accel_limit_radps2"].start
P_ATT_ANGLE_GAIN_1PS = PARAM_SLICES["att_angle_gain_1ps"].start
P_ATT_ANGLE_ACCEL_RADPS2 = PARAM_SLICES["att_angle_accel_radps2"].start
P_ATT_RATE_LIMIT_RADPS = PARAM_SLICES["att_rate_limit_radps"].start
P_ATT_RATE_GAIN_1PS = PARAM_SLICES["att_rate_gain_1ps"].start
P_ATT_RATE_KI_1PS2 = PARAM_SLICES["att_rate_ki_1ps2"].start
P_ATT_INTEGRAL_LIMIT_RAD = PARAM_SLICES["att_integral_limit_rad"].start
P_ATT_TORQUE_LIMIT_NM = PARAM_SLICES["att_torque_limit_nm"].start
P_YAW_ANGLE_GAIN_1PS = PARAM_SLICES["yaw_angle_gain_1ps"].start
P_YAW_ANGLE_ACCEL_RADPS2 = PARAM_SLICES["yaw_angle_accel_radps2"].start
P_YAW_RATE_KP_NMS_PER_RAD = PARAM_SLICES["yaw_rate_kp_nms_per_rad"].start
P_YAW_RATE_LIMIT_RADPS = PARAM_SLICES["yaw_rate_limit_radps"].start
P_TUNNEL_WIDTH_M = PARAM_SLICES["tunnel_width_m"].start
P_TUNNEL_HEIGHT_M = PARAM_SLICES["tunnel_height_m"].start
P_TUNNEL_LENGTH_M = PARAM_SLICES["tunnel_length_m"].start
P_GROUND_EFFECT = PARAM_SLICES["ground_effect"].start
P_CEILING_EFFECT = PARAM_SLICES["ceiling_effect"].start
P_SIDEWALL_EFFECT = PARAM_SLICES["sidewall_effect"].start
P_CORNER_EFFECT = PARAM_SLICES["corner_effect"].start
P_WIND = PARAM_SLICES["wind"].start
P_CEILING_A1 = PARAM_SLICES["ceiling_a1"].start
P_CEILING_A2_CM = PARAM_SLICES["ceiling_a2_cm"].start
P_THRUST_RATIO_CAP = PARAM_SLICES["thrust_ratio_cap"].start
P_SIDEWALL_MAX_LATERAL_N = PARAM_SLICES["sidewall_max_lateral_n"].start
P_SIDEWALL_MAX_VERTICAL_N = PARAM_SLICES["sidewall_max_vertical_n"].start
P_SIDEWALL_RANGE_M = PARAM_SLICES["sidewall_range_m"].start
P_CORNER_GAIN = PARAM_SLICES["corner_gain"].start
P_CORNER_RANGE_M = PARAM_SLICES["corner_range_m"].start
P_WIND_MAX_MPS2 = PARAM_SLICES["wind_max_mps2"].start
P_PHYSICS_DT_S = PARAM_SLICES["physics_dt_s"].start
P_N_SUBSTEPS = PARAM_SLICES["n_substeps"].start
P_CONTROL_DT_S = PARAM_SLICES["control_dt_s"].start
P_LOOKAHEAD_STEPS = PARAM_SLICES["lookahead_steps"].start
P_SPHERE_RADIUS_M = PARAM_SLICES["sphere_radius_m"].start
P_REWARD_LENGTH_SCALE_M = PARAM_SLICES["reward_length_scale_m"].start
P_MIN_CLEARANCE_M = PARAM_SLICES["min_clearance_m"].start
P_MAX_SPEED_MPS = PARAM_SLICES["max_speed_mps"].start
P_BODY_HALF_EXTENTS_M = PARAM_SLICES["body_half_extents_m"].start
P_UNSAFE_CLEARANCE_M = PARAM_SLICES["unsafe_clearance_m"].start
P_TASK_CODE = PARAM_SLICES["task_code"].start
P_ARM_DIAG_M = PARAM_SLICES["arm_diag_m"].start
P_COS_MAX_TILT = PARAM_SLICES["cos_max_tilt"].start
P_MOTOR_ALPHA = PARAM_SLICES["motor_alpha"].start
P_RATIO_CAP_THRESHOLD = PARAM_SLICES["ratio_cap_threshold"].start
P_WIND_OU_A = PARAM_SLICES["wind_ou_a"].start
P_WIND_OU_B = PARAM_SLICES["wind_ou_b"].start
P_SIDEWALL_OU_A_LATERAL = PARAM_SLICES["sidewall_ou_a_lateral"].start
P_SIDEWALL_OU_B_LATERAL = PARAM_SLICES["sidewall_ou_b_lateral"].start
P_SIDEWALL_OU_A_VERTICAL = PARAM_SLICES["sidewall_ou_a_vertical"].start
P_SIDEWALL_OU_B_VERTICAL = PARAM_SLICES["sidewall_ou_b_vertical"].start
P_LOOKAHEAD_SIN = PARAM_SLICES["lookahead_sin"].start
P_LOOKAHEAD_COS = PARAM_SLICES["lookahead_cos"].start
P_TAN_TILT_LIMIT = PARAM_SLICES["tan_tilt_limit"].start
P_SIN_TILT_LIMIT = PARAM_SLICES["sin_tilt_limit"].start
P_COS_TILT_LIMIT = PARAM_SLICES["cos_tilt_limit"].start


def derived_params(config) -> dict[str, float | tuple[float, ...]]:
    """The ``DERIVED_PARAMS`` values of a config."""
    c = config
    dt = c.physics_dt_s
    tau = c.motor_time_constant_s
    v: dict[str, float | tuple[float, ...]] = {
        "task_code": float(TASK_CODE[c.task]),
        "arm_diag_m": c.arm_length_m / math.sqrt(2.0),
        "cos_max_tilt": math.cos(c.max_tilt_rad),
        "motor_alpha": 1.0 if tau <= 0.0 else -math.expm1(-dt / tau),
        "ratio_cap_threshold": 1.0 - 1.0 / c.thrust_ratio_cap,
    }
    v["wind_ou_a"], v["wind_ou_b"] = ou_coeffs(dt, c.wind_time_constant_s, c.wind_std_mps2)
    v["sidewall_ou_a_lateral"], v["sidewall_ou_b_lateral"] = ou_coeffs(
        dt, c.sidewall_time_constant_s, c.sidewall_std_lateral_n)
    v["sidewall_ou_a_vertical"], v["sidewall_ou_b_vertical"] = ou_coeffs(
        dt, c.sidewall_time_constant_s, c.sidewall_std_vertical_n)
    # Case I look-ahead: rotation by one control period of each sinusoid (the periods are
    # configuration constants, copied into every episode's reference row).
    phase_step = [2.0 * math.pi / period for period in c.bounding_period_s]
    v["lookahead_sin"] = tuple(math.sin(w * c.control_dt_s) for w in phase_step)
    v["lookahead_cos"] = tuple(math.cos(w * c.control_dt_s) for w in phase_step)
    v["tan_tilt_limit"] = math.tan(c.tilt_limit_rad)
    v["sin_tilt_limit"] = math.sin(c.tilt_limit_rad)
    v["cos_tilt_limit"] = math.cos(c.tilt_limit_rad)
    return v


def pack_params(config) -> np.ndarray:
    """Flatten a ``TunnelFlightConfig`` into the kernel's parameter vector."""
    out = np.empty(PARAM_SIZE)
    derived = derived_params(config)
    assert set(derived) == {name for name, *_ in DERIVED_PARAMS}
    for name, _ in CONFIG_PARAMS:
        out[PARAM_SLICES[name]] = getattr(config, name)
    for name, value in derived.items():
        out[PARAM_SLICES[name]] = value
    return out


def param_dict(params: np.ndarray) -> dict[str, float | np.ndarray]:
    """Name -> value(s) of a packed parameter vector (for reading and tests)."""
    return {name: (params[sl] if sl.stop - sl.start > 1 else float(params[sl.start]))
            for name, sl in PARAM_SLICES.items()}
