"""MPC parameters and the two presets, ``paper`` (Table II exactly) and ``default``.

Every difference between the presets is listed in docs/controllers.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from tunnel_env.barriers import BarrierParams
from tunnelflight.baselines.names import CONTROLLERS, PRESETS, SOLVERS  # noqa: F401  (re-exported)


def default_barrier() -> BarrierParams:
    """The default preset's barrier: ``BarrierParams.default()`` with the Case I sphere rows on
    the stopping-point barrier (``sphere_form = "stopping"``) and the paper's gamma = 3 /s in
    its linear condition (``stop_gamma``; the shield keeps 2). The braking form h1 is blind to
    tangential speed and let 2 of 100 Case I episodes leave the sphere with the wind at its
    bound; see docs/controllers.md §4-5. (The paper preset keeps h1.)"""
    return BarrierParams.default().with_(sphere_form="stopping", stop_gamma=3.0)


@dataclass(frozen=True)
class MPCParams:
    """Weights and numerics of the MPC (cost g1 + g2 of paper §VI-A).

    :param horizon_steps: prediction horizon N (steps of control_dt_s), 1..200.
        Paper: not given; 20 (2 s, assumption).
    :param w_pos: W1 = w_pos I on position error, steps 0..N-1 (paper: 10).
    :param w_pos_terminal: Ws1 on the terminal position error (paper: 50).
    :param w_vel: W2 on velocity, steps 0..N-1 (paper: 2).
    :param w_vel_terminal: Ws2 on the terminal velocity (paper: 10).
    :param w_yaw: weight on yaw angle (rad^-2), regularisation; assumption (paper has
        no yaw term, yet yaw is in the model and must be held).
    :param w_yaw_rate: weight on yaw rate, regularisation; assumption.
    :param w_input: weight on |u|^2 (input regularisation, >= 0); assumption, 0 = paper.
    :param w_input_rate: weight on |u_i - u_{i-1}|^2 (xyz, (m/s^2)^-2), u_{-1} the
        previously applied command (obs ``last_action``); assumption, 0 = paper. It
        damps the limit cycle that a bang-bang plan excites through the inner loop's lag.
    :param slack_linear: linear penalty per unit slack of a safety row (exact penalty).
    :param slack_quadratic: quadratic penalty per unit^2 slack (keeps the QP strictly convex).
    :param qp_backend: QP path backend: "auto" (DAQP when installed, else PIQP),
        "daqp", "piqp" (dense) or "piqp_sparse"; see tunnelflight.baselines.qp.
    :param daqp_rho_soft: DAQP backend: soft-row slack penalty |s|^2 / rho (> 0).
        The PIQP backends use slack_linear and slack_quadratic instead. 1e-8: row violations
        below ~1e-8 x multiplier when the rows can be met (1e-6, DAQP's default, left 1e-5).
    :param sqp_iters: QP path: number of SQP iterations per control step (1 = real-time iteration).
    :param sqp_damping: step length in (0, 1] of SQP iterations after the first.
    :param ball_sqp_iters: QP path, MPC-HC in Case I: at least this many SQP iterations
        (>= 1). The tangent plane of the ball ||q|| <= r is an outer relaxation of it, so a
        single linearisation (real-time iteration) let plans that needed no slack leave the
        ball by up to 0.42 m (measured, Case I seed 0); iterated, the plan meets the ball
        itself. 20 damped iterations: the first value tried, see docs/controllers.md.
    :param hc_slack_is_infeasible: MPC-HC (QP path): a plan that needs slack beyond row_tol
        means the hard constraint cannot be met, i.e. an infeasible solve, which goes to
        the fallback as it does on the SLSQP path. False applies the
        least-violating plan instead (the earlier behaviour; it ended in a wall on 20/20
        Case I seeds, docs/controllers.md). MPC-CBF always applies the least-violating plan
        (its rows are built to steer back from h < 0).
    :param tilt_coupling: constrain the horizontal inputs to what the inner loop delivers
        under its tilt limits, |u_x| <= tan(tilt) (g + u_z) and |u_y| <= sin(tilt) (g + u_z)
        (linear rows; conservative in the roll bound, exact in yaw frame with yaw held at 0).
        Without it a plan may ask for 3 m/s^2 sideways while descending at 3 m/s^2, which
        the inner loop delivers as 2.1 (docs/model.md §3). Default True; paper preset False.
    :param slsqp_maxiter: SLSQP iteration limit.
    :param slsqp_ftol: SLSQP tolerance on the objective (SciPy default 1e-6).
    :param row_tol: a safety row counts as violated below -row_tol (fallback checks, slack reports).
    :param barrier: barrier and CBF-condition parameters (shared with the shield).
    """

    horizon_steps: int = 20
    w_pos: float = 10.0
    w_pos_terminal: float = 50.0
    w_vel: float = 2.0
    w_vel_terminal: float = 10.0
    w_yaw: float = 1.0
    w_yaw_rate: float = 1.0
    w_input: float = 0.0
    w_input_rate: float = 1.0
    slack_linear: float = 1e4
    slack_quadratic: float = 1e2
    qp_backend: str = "auto"
    daqp_rho_soft: float = 1e-8
    sqp_iters: int = 1
    sqp_damping: float = 0.5
    ball_sqp_iters: int = 20
    hc_slack_is_infeasible: bool = True
    tilt_coupling: bool = True
    slsqp_maxiter: int = 200
    slsqp_ftol: float = 1e-6
    row_tol: float = 1e-4
    barrier: BarrierParams = field(default_factory=default_barrier)

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon_steps, int) and 1 <= self.horizon_steps <= 200):
            raise ValueError(f"horizon_steps must be an int in [1, 200], got {self.horizon_steps!r}")
        for name in ("w_pos", "w_pos_terminal", "w_vel", "w_vel_terminal", "w_yaw",
                     "w_yaw_rate", "w_input", "w_input_rate", "slack_quadratic", "row_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if not (math.isfinite(self.slack_linear) and self.slack_linear > 0):
            raise ValueError(f"slack_linear must be a finite number > 0, got {self.slack_linear!r}")
        if self.w_vel + self.w_vel_terminal + self.w_input <= 0:
            raise ValueError("w_vel, w_vel_terminal and w_input cannot all be 0 (cost not strictly convex)")
        if self.w_yaw_rate + self.w_input <= 0:
            raise ValueError("w_yaw_rate and w_input cannot both be 0 (yaw cost not strictly convex)")
        if not isinstance(self.tilt_coupling, bool):
            raise ValueError(f"tilt_coupling must be a bool, got {self.tilt_coupling!r}")
        if not isinstance(self.hc_slack_is_infeasible, bool):
            raise ValueError(f"hc_slack_is_infeasible must be a bool, got {self.hc_slack_is_infeasible!r}")
        for name in ("sqp_iters", "ball_sqp_iters", "slsqp_maxiter"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if self.qp_backend not in ("auto", "daqp", "piqp", "piqp_sparse"):
            raise ValueError(
                f"qp_backend must be one of ('auto', 'daqp', 'piqp', 'piqp_sparse'), got {self.qp_backend!r}"
            )
        if not (math.isfinite(self.daqp_rho_soft) and self.daqp_rho_soft > 0):
            raise ValueError(f"daqp_rho_soft must be a finite number > 0, got {self.daqp_rho_soft!r}")
        if not (0 < self.sqp_damping <= 1):
            raise ValueError(f"sqp_damping must be in (0, 1], got {self.sqp_damping!r}")
        if not (math.isfinite(self.slsqp_ftol) and self.slsqp_ftol > 0):
            raise ValueError(f"slsqp_ftol must be a finite number > 0, got {self.slsqp_ftol!r}")
        if not isinstance(self.barrier, BarrierParams):
            raise ValueError(f"barrier must be a BarrierParams, got {type(self.barrier).__name__}")

    def with_(self, **kw) -> MPCParams:
        return replace(self, **kw)


def get_preset(preset: str | MPCParams, **overrides) -> MPCParams:
    """``paper``, ``default`` or an MPCParams; keyword overrides replace fields by name.

    :param preset: "paper" (Table II: gamma 3, lambda 8, z 3, the weights, nominal
        barrier with a_max = axis limit, no input-rate term) or "default" (the same
        weights plus w_input_rate = 1; barrier with small lambda, a_max tightened by
        the disturbance bound, robust rows, Case I on the stopping-point barrier).
    """
    if isinstance(preset, MPCParams):
        params = preset
    elif preset == "paper":
        params = MPCParams(w_input_rate=0.0, tilt_coupling=False, barrier=BarrierParams.paper())
    elif preset == "default":
        params = MPCParams(barrier=default_barrier())
    else:
        raise ValueError(f"preset must be one of {PRESETS} or an MPCParams, got {preset!r}")
    if overrides:
        allowed = set(MPCParams.__dataclass_fields__)
        unknown = sorted(set(overrides) - allowed)
        if unknown:
            raise TypeError(f"unknown MPC parameter(s) {unknown}; allowed: {sorted(allowed)}")
        params = params.with_(**overrides)
    return params
