"""Every physical, scenario and interface parameter of TunnelFlight, in one place.

Each field has a unit in its name and a source in its comment: ``paper`` (Mundheda
et al., Tables I-II or the section named), ``ref`` (a reference the paper cites,
listed in docs/model.md) or ``assumption`` (our choice, listed in docs/model.md).
Derived quantities are properties, never stored twice.

Construction validates every field and raises ``ValueError`` naming the field and
its allowed range; an unknown keyword raises ``TypeError`` in Python's own wording
(``unexpected keyword argument 'NAME'``, which wrappers such as TorchRL's ``GymEnv``
recognise) followed by the allowed ones. Numeric fields take Python or NumPy numbers
(stored as Python ``float``/``int``) and refuse ``bool``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

TASKS = ("bounding", "hover", "proximity")
HOVER_SURFACES = ("ground", "ceiling", "sidewall")
# Surface order used everywhere (observation, info, barriers): index -> name.
SURFACES = ("ground", "ceiling", "wall_left", "wall_right")


@dataclass(frozen=True)
class TunnelFlightConfig:
    # ---- scenario -------------------------------------------------------------------
    task: str = "bounding"  # Case I "bounding" | Case II "hover" | Case III "proximity"
    surface: str = "ground"  # Case II only: which surface to hover near
    hover_clearance_m: float = 0.30  # Case II commanded clearance of the envelope (assumption)
    randomize: bool = False  # randomise start, reference phase (for learning)
    start_x_m: float = 2.0  # assumption: start / reference origin along the tunnel axis
    proximity_speed_mps: float = 0.10  # Case III forward speed along +x (assumption)
    proximity_hold_s: float = 8.0  # Case III hold at each surface (assumption)
    proximity_transition_s: float = 6.0  # Case III cosine-blended move between points (assumption)
    proximity_first_hold_s: float = 4.0  # Case III hold at the centre before the first visit (assumption)
    proximity_wall_center_m: float = 0.15  # Case III centre-to-wall distance (< 0.26 m reach)
    proximity_floor_center_m: float = 0.03  # Case III centre-to-ground/ceiling (< 0.04 m reach)

    # ---- vehicle (paper Table I unless marked) ---------------------------------------
    mass_kg: float = 1.5  # paper Table I
    arm_length_m: float = 0.20  # paper Table I
    rotor_radius_m: float = 0.12  # paper Table I (diameter 0.24 m)
    inertia_kgm2: tuple[float, float, float] = (0.1, 0.1, 0.2)  # paper Table I
    tilt_limit_rad: float = math.pi / 10  # paper Table I, |roll|, |pitch|
    thrust_to_weight: float = 2.0  # assumption: total max thrust / weight
    yaw_moment_coeff_m: float = 0.016  # assumption: rotor drag torque / thrust
    motor_time_constant_s: float = 0.02  # assumption: first-order rotor lag, 0 = none
    body_half_extents_m: tuple[float, float, float] = (0.08, 0.08, 0.04)  # assumption
    gravity_mps2: float = 9.81

    # ---- action scaling: action in [-1, 1]^4 -> desired world accel and yaw accel ----
    accel_limit_xy_mps2: float = 3.0  # assumption, below g*tan(tilt_limit) = 3.19
    accel_limit_z_mps2: float = 3.0  # assumption
    yaw_accel_limit_radps2: float = 1.0  # assumption, within the rotors' yaw authority

    # ---- inner loop (paper §VI-B: thrust and attitude control), at physics rate -------
    # Cascaded angle -> rate loop with a thrust-priority mixer (docs/model.md §3).
    att_angle_gain_1ps: float = 8.0  # assumption: angle loop, rate per rad of error near 0
    att_angle_accel_radps2: float = 10.0  # assumption: braking budget of the sqrt angle loop (half the rotors' ~20 rad/s^2 at hover)
    att_rate_limit_radps: float = 4.0  # assumption: roll/pitch rate command limit
    att_rate_gain_1ps: float = 25.0  # assumption: rate loop bandwidth (zeta ~0.7 with 20 ms motor lag)
    att_rate_ki_1ps2: float = 20.0  # assumption: rate-loop integral gain
    att_integral_limit_rad: float = 0.1  # assumption: anti-windup bound of the rate integral
    att_torque_limit_nm: float = 2.0  # assumption: roll/pitch torque limit (~ the rotors' authority at hover)
    yaw_angle_gain_1ps: float = 2.0  # assumption: yaw hold, rate per rad of yaw error near 0
    yaw_angle_accel_radps2: float = 0.5  # assumption: braking budget of the sqrt yaw loop
    yaw_rate_kp_nms_per_rad: float = 1.0  # assumption: yaw-rate loop torque per rad/s
    yaw_rate_limit_radps: float = 2.0  # assumption: integrated yaw-rate reference is clipped

    # ---- tunnel (assumption: the paper gives no dimensions) ---------------------------
    tunnel_width_m: float = 2.0  # walls at y = 0 and y = width
    tunnel_height_m: float = 2.0  # ground z = 0, ceiling z = height
    tunnel_length_m: float = 40.0  # open ends at x = 0 and x = length

    # ---- aerodynamic proximity effects (paper §IV-C), each switchable -----------------
    ground_effect: bool = True  # Cheeseman-Bennett, paper eq. (ground_effect_eq)
    ceiling_effect: bool = True  # paper eq. (ceiling_effect_eq)
    sidewall_effect: bool = True  # paper §IV-C3, stochastic pull toward the wall
    corner_effect: bool = True  # paper §IV-C4 (ILoCE / IUpCE)
    wind: bool = True  # paper Table II d_m
    ceiling_a1: float = 6.924  # ref Sanchez-Cuevas et al. 2017, unverified
    ceiling_a2_cm: float = 3.782  # ref Sanchez-Cuevas et al. 2017 (R, z in cm), unverified
    thrust_ratio_cap: float = 1.5  # assumption: caps both singular thrust-ratio models
    sidewall_max_lateral_n: float = 0.052  # ref force_torque: max lateral variation
    sidewall_std_lateral_n: float = 0.022  # ref force_torque
    sidewall_max_vertical_n: float = 0.062  # ref force_torque
    sidewall_std_vertical_n: float = 0.065  # ref force_torque
    sidewall_range_m: float = 0.48  # assumption: effect fades to zero at 4R clearance
    sidewall_time_constant_s: float = 0.05  # assumption: correlation time of the pull
    corner_gain: float = 1.5  # assumption: corner effect = gain x sum of the two effects
    corner_range_m: float = 0.24  # assumption: both surfaces within 2R
    wind_max_mps2: float = 0.8  # paper Table II, d_m (norm bound, as acceleration)
    wind_std_mps2: float = 0.4  # assumption: stationary std per axis before clipping
    wind_time_constant_s: float = 1.0  # assumption: Ornstein-Uhlenbeck correlation time

    # ---- timing -----------------------------------------------------------------------
    physics_dt_s: float = 0.005  # 200 Hz (assumption: 20 substeps per control step)
    control_dt_s: float = 0.1  # paper Table II t_s
    lookahead_steps: int = 20  # reference look-ahead in obs = default MPC horizon

    # ---- Case I: moving safe sphere and a reference that leaves it ---------------------
    sphere_radius_m: float = 0.40  # assumption: largest keeping 2R clearance in 2 m
    sphere_speed_mps: float = 0.10  # assumption: centre moves along +x
    bounding_amplitude_m: tuple[float, float, float] = (0.6, 0.6, 0.6)  # assumption, > r
    bounding_period_s: tuple[float, float, float] = (20.0, 13.0, 17.0)  # assumption

    # ---- reward and cost --------------------------------------------------------------
    reward_length_scale_m: float = 0.5  # reward = exp(-(|p - p_ref| / scale)^2)
    min_clearance_m: float = 0.05  # assumption: d_s, cost when clearance below it (II, III)

    # ---- termination ------------------------------------------------------------------
    max_tilt_rad: float = math.radians(60.0)  # loss of control beyond this tilt
    max_speed_mps: float = 10.0  # loss of control beyond this speed

    # ------------------------------------------------------------------------------------
    def __post_init__(self) -> None:
        _normalize_types(self)
        _check_choice("task", self.task, TASKS)
        for name in ("randomize", "ground_effect", "ceiling_effect", "sidewall_effect",
                     "corner_effect", "wind"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        _check_choice("surface", self.surface, HOVER_SURFACES)
        for name in (
            "mass_kg", "arm_length_m", "rotor_radius_m", "thrust_to_weight", "gravity_mps2",
            "accel_limit_xy_mps2", "accel_limit_z_mps2", "yaw_accel_limit_radps2",
            "tunnel_width_m", "tunnel_height_m", "tunnel_length_m", "ceiling_a1",
            "physics_dt_s", "control_dt_s", "sphere_radius_m", "reward_length_scale_m",
            "max_tilt_rad", "max_speed_mps", "wind_time_constant_s", "sidewall_time_constant_s",
            "hover_clearance_m", "thrust_ratio_cap", "proximity_hold_s", "yaw_moment_coeff_m",
            "proximity_transition_s",
            "proximity_wall_center_m", "proximity_floor_center_m", "yaw_rate_limit_radps",
            "att_angle_gain_1ps", "att_angle_accel_radps2", "att_rate_limit_radps",
            "att_rate_gain_1ps", "att_torque_limit_nm", "yaw_angle_gain_1ps",
            "yaw_angle_accel_radps2",
        ):
            _check_positive(name, getattr(self, name))
        for name in (
            "motor_time_constant_s", "att_rate_ki_1ps2", "yaw_rate_kp_nms_per_rad",
            "ceiling_a2_cm", "sidewall_max_lateral_n", "sidewall_std_lateral_n",
            "sidewall_max_vertical_n", "sidewall_std_vertical_n", "sidewall_range_m",
            "corner_range_m", "wind_max_mps2", "wind_std_mps2", "sphere_speed_mps",
            "min_clearance_m", "start_x_m", "proximity_speed_mps", "att_integral_limit_rad",
            "proximity_first_hold_s",
        ):
            _check_nonnegative(name, getattr(self, name))
        _check_vector("inertia_kgm2", self.inertia_kgm2, positive=True)
        _check_vector("body_half_extents_m", self.body_half_extents_m, positive=True)
        _check_vector("bounding_amplitude_m", self.bounding_amplitude_m, positive=False)
        _check_vector("bounding_period_s", self.bounding_period_s, positive=True)
        if self.thrust_ratio_cap <= 1.0:
            raise ValueError(f"thrust_ratio_cap must be > 1, got {self.thrust_ratio_cap}")
        if self.corner_gain < 1.0:
            raise ValueError(f"corner_gain must be >= 1, got {self.corner_gain}")
        if not (0.0 < self.tilt_limit_rad < math.pi / 2):
            raise ValueError(f"tilt_limit_rad must be in (0, pi/2), got {self.tilt_limit_rad}")
        if self.accel_limit_z_mps2 >= self.gravity_mps2:
            raise ValueError(
                f"accel_limit_z_mps2 must be < gravity_mps2={self.gravity_mps2} (the thrust "
                f"vector must point up), got {self.accel_limit_z_mps2}"
            )
        if self.thrust_to_weight <= 1.0:
            raise ValueError(f"thrust_to_weight must be > 1 to hover, got {self.thrust_to_weight}")
        ratio = self.control_dt_s / self.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(
                "control_dt_s must be a whole multiple (>= 1) of physics_dt_s, got "
                f"control_dt_s={self.control_dt_s}, physics_dt_s={self.physics_dt_s}"
            )
        if not isinstance(self.lookahead_steps, int) or not 1 <= self.lookahead_steps <= 200:
            raise ValueError(f"lookahead_steps must be an int in [1, 200], got {self.lookahead_steps}")
        span = 2.0 * self.horizontal_extent_m
        for name in ("tunnel_width_m", "tunnel_height_m"):
            if getattr(self, name) <= span + 2.0 * self.min_clearance_m:
                raise ValueError(
                    f"{name} must exceed the vehicle span plus twice min_clearance_m "
                    f"({span + 2.0 * self.min_clearance_m:.3f} m), got {getattr(self, name)}"
                )
        if not self.start_x_m < self.tunnel_length_m:
            raise ValueError(
                f"start_x_m must be in [0, tunnel_length_m={self.tunnel_length_m}), got {self.start_x_m}"
            )
        for name, limit in (
            ("proximity_wall_center_m", self.tunnel_width_m / 2),
            ("proximity_floor_center_m", self.tunnel_height_m / 2),
        ):
            if getattr(self, name) >= limit:
                raise ValueError(f"{name} must be in (0, {limit}) m, got {getattr(self, name)}")
        if self.task == "bounding":
            half = min(self.tunnel_width_m, self.tunnel_height_m) / 2.0 - self.horizontal_extent_m
            if self.sphere_radius_m >= half:
                raise ValueError(
                    f"sphere_radius_m must be < {half:.3f} m so the sphere fits the tunnel, "
                    f"got {self.sphere_radius_m}"
                )
        if self.task == "hover":
            limit = (self.tunnel_width_m if self.surface == "sidewall" else self.tunnel_height_m) / 2
            if self.hover_clearance_m >= limit:
                raise ValueError(
                    f"hover_clearance_m must be < {limit:.3f} m (half the tunnel), "
                    f"got {self.hover_clearance_m}"
                )

    # ---- derived (never stored) -------------------------------------------------------
    @property
    def n_substeps(self) -> int:
        """Physics steps per control step (control_dt_s / physics_dt_s)."""
        return round(self.control_dt_s / self.physics_dt_s)

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def rotor_thrust_max_n(self) -> float:
        return self.thrust_to_weight * self.hover_thrust_n / 4.0

    @property
    def horizontal_extent_m(self) -> float:
        """Largest horizontal distance from the centre to the envelope (arm + rotor)."""
        return self.arm_length_m + self.rotor_radius_m

    @property
    def unsafe_clearance_m(self) -> float:
        """Clearance below which the region is unsafe: 2R (paper §I)."""
        return 2.0 * self.rotor_radius_m

    @property
    def accel_limits(self) -> tuple[float, float, float, float]:
        """Scale from action in [-1, 1]^4 to (ax, ay, az) m/s^2 and yaw accel rad/s^2."""
        return (
            self.accel_limit_xy_mps2,
            self.accel_limit_xy_mps2,
            self.accel_limit_z_mps2,
            self.yaw_accel_limit_radps2,
        )

    @classmethod
    def from_kwargs(cls, **kwargs) -> TunnelFlightConfig:
        """Build from keywords (see ``from_mapping`` for the errors)."""
        return cls.from_mapping(kwargs)

    @classmethod
    def from_mapping(cls, kwargs: Mapping[str, Any],
                     caller: str = "TunnelFlightConfig") -> TunnelFlightConfig:
        """Build from a mapping of field names to values.

        :param kwargs: ``TunnelFlightConfig`` fields.
        :param caller: class named at the front of the error message (the env class).
        :raises TypeError: an unknown keyword, worded as Python words it
            (``X.__init__() got an unexpected keyword argument 'NAME'``) so that
            wrappers which retry without an optional keyword (TorchRL's ``GymEnv`` with
            ``frameskip``) recognise it, followed by every unknown and allowed keyword.
        :raises ValueError: a value out of its range (the field is named).
        """
        allowed = sorted(f.name for f in dataclasses.fields(cls))
        unknown = [k for k in kwargs if k not in allowed]
        if unknown:
            raise TypeError(
                f"{caller}.__init__() got an unexpected keyword argument {unknown[0]!r} "
                f"(unknown TunnelFlight keyword(s) {unknown}; allowed: {allowed})"
            )
        return cls(**kwargs)


def _is_number(value) -> bool:
    """A real number that is not a bool (Python's ``bool`` is an ``int``; NumPy's is neither)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _normalize_types(config: TunnelFlightConfig) -> None:
    """Store NumPy scalars as the Python type of their field, and refuse bools where
    a number is expected (``mass_kg=True`` would otherwise pass as 1 kg).

    Values of a wrong kind that are not numbers (a string, None) are left for the
    range checks, which name the field and the allowed range.
    """
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if f.type == "float" or f.type == "int":
            if isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{f.name} must be a number, got the bool {value!r}")
            if not _is_number(value):
                raise ValueError(f"{f.name} must be a number, got {value!r}")
            if f.type == "float":
                new = float(value)
            elif isinstance(value, numbers.Integral):
                new = int(value)
            else:  # a float for an int field: left for the field's own check
                continue
        elif f.type == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{f.name} must be a bool, got {value!r}")
            new = bool(value)
        elif f.type == "str":
            if not isinstance(value, str):
                raise ValueError(f"{f.name} must be a str, got {value!r}")
            new = str(value)
        elif f.type.startswith("tuple"):
            if isinstance(value, np.ndarray):
                value = value.tolist()
            if not (isinstance(value, (tuple, list)) and all(_is_number(v) for v in value)):
                raise ValueError(f"{f.name} must be a tuple of numbers, got {value!r}")
            new = tuple(float(v) for v in value)
        else:  # pragma: no cover - a field of a new type must be added above
            raise AssertionError(f"no type normalisation for field {f.name}: {f.type}")
        object.__setattr__(config, f.name, new)


def _check_choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def _check_positive(name: str, value) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _check_nonnegative(name: str, value) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def _check_vector(name: str, value, positive: bool) -> None:
    ok = isinstance(value, (tuple, list)) and len(value) == 3
    if ok:
        ok = all(
            isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 if positive else v >= 0)
            for v in value
        )
    if not ok:
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"{name} must be 3 finite numbers {bound}, got {value!r}")

