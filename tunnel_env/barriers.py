"""Control barrier functions of TunnelFlight, as MPC-CBF uses them (the shield's certificate,
tunnel_env.safety, takes its safe distances, pushes and disturbance bounds from here).

h >= 0 is safe. Both barriers are the braking-distance form of Wang, Ames and
Egerstedt (2017), which is what the paper's printed h1/h2 intend (the printed h1 is
negative inside the sphere and treats a_max as a vector; see docs/controllers.md):

* sphere (Case I), q = p - c, w = v - v_c::

      h1 = s(r - |q|) - q.w / |q|

* surface j (Cases II/III), gap = clearance_j - d_s, vn = n_j . v (n_j inward normal)::

      h2 = s(gap) + vn

with ``s(d) = sqrt(2 a_max d)`` smoothed (below). The condition (paper eqs.
``invariance`` / ``disturbance_invariance``) is ``hdot + gamma (h^z - lambda) >= 0``.

Smoothing (so that every value and gradient is finite and h keeps its sign):

* ``s(d) = sqrt(2 a) (sqrt(d + eps) - sqrt(eps))`` for d >= 0 and its tangent line
  ``s(d) = sqrt(2 a) d / (2 sqrt(eps))`` for d < 0. C1, s(0) = 0 exactly, s(d) <=
  sqrt(2 a d) (conservative by at most sqrt(2 a eps)), and strictly increasing for all
  d, so outside the safe set h < 0 and grows as the vehicle returns: the condition
  then asks to steer back instead of being undefined.
* ``|q|`` is replaced by ``sqrt(|q|^2 + eps^2)`` (>= |q|, so r - |q| is conservative)
  and the direction by ``q / sqrt(|q|^2 + eps^2)``: finite at the centre.

A third form (``BarrierParams.sphere_form = "stopping"``: MPC-CBF's in its default
preset, after the lag's delay; the paper preset keeps the braking form), is the
stopping-point barrier of the sphere::

      h1s = r - |q + w |w|_v / (2 a_b)|

(``|w|_v = sqrt(|w|^2 + v_eps^2)``): the point where the vehicle stops if it brakes at
a_b against its velocity lies inside the sphere. The braking path is the straight
segment from q to that point, and the sphere is convex, so {h1s >= 0} is viable for a
deceleration a_b (net of the disturbance) whatever the tangential speed; h1s is in
metres and its condition is linear, ``hdot + stop_gamma h1s >= 0``.

Every function accepts leading batch dimensions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from tunnel_env.aero import ceiling_effect_ratio
from tunnel_env.config import SURFACES, TunnelFlightConfig
from tunnel_env.layout import ObsLayout

# Inward unit normals in SURFACES order: ground z=0 (+z), ceiling z=H (-z),
# wall_left y=0 (+y), wall_right y=W (-y). d clearance / d p = normal.
SURFACE_NORMALS = np.array(
    [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]
)
assert len(SURFACES) == SURFACE_NORMALS.shape[0]
SPHERE_FORMS = ("braking", "stopping")


@dataclass(frozen=True)
class BarrierParams:
    """Parameters of the barriers and of the condition hdot + gamma (h^z - lambda) >= 0.

    :param gamma: relaxation coefficient gamma > 0 (1/s; paper Table II: 3).
    :param z: exponent, an odd positive integer so h^z keeps the sign of h (paper: 3).
    :param lam: disturbance-rejection lambda >= 0 (paper Table II: 8; default 0.05,
        assumption: a 3 cm margin). At rest the condition keeps h >= lam^(1/z), a
        margin lam^(2/z) / (2 a_max) metres.
    :param accel_max_mps2: a_max of the braking distance, > 0. ``None`` means "the
        smallest axis limit minus the disturbance bound" (derived from the config).
    :param disturbance_mps2: declared disturbance bound (m/s^2, norm) used by the
        robust rows. ``None`` means config.wind_max_mps2 + sidewall force / mass.
    :param robust: add the worst case of the disturbance bound to the rows (default
        True, assumption: the default accounts for the declared bound).
    :param radius_margin_m: Case I, shrink the sphere radius by this much (>= 0).
    :param eps_m: smoothing length of the square root and of the centre direction
        (m, in (0, 0.1]; 1 mm, assumption).
    :param sphere_form: Case I barrier, "braking" (h1 above; the paper preset of MPC-CBF)
        or "stopping" (the stopping-point barrier h1s; after the lag's delay,
        :func:`delayed_stopping_point_barrier`, in MPC-CBF's default preset).
    :param stop_brake_mps2: a_b of h1s, the deceleration the vehicle is trusted to
        deliver on top of the disturbance (m/s^2, > 0; assumption, 1.5: with the
        wind bound 0.8 the inner loop must produce 2.3 m/s^2 in any direction, which
        it can even while the vertical command lowers the thrust, see
        docs/controllers.md).
    :param stop_gamma: gamma of h1s's linear condition (1/s, > 0; assumption: 2 here;
        MPC-CBF's default preset uses 3, the paper's gamma, see docs/controllers.md §5).
    :param stop_speed_eps_mps: v_eps of h1s (m/s, > 0; assumption): keeps the
        control authority dh/dw nonzero at rest, at the price of v_eps |w| / (2 a_b)
        of extra stopping distance.
    :param lag_xy_s: first-order lag (s, >= 0) of the delivered horizontal acceleration
        behind the command, as MPC-CBF's rows model it (assumption: the inner loop's
        equivalent lag for a full reversal, measured 0.21 s; 0.14 s for a step).
        The surface rows evaluate h at the lag-shifted state (p + lag v, v + lag a), which
        obeys a double integrator in the command exactly (docs/controllers.md §4); the
        sphere's stopping-point rows take it as the delay before braking.
    :param lag_z_s: the same for the vertical (s, >= 0; the motor lag, measured 0.018 s).
    :param min_brake_mps2: robust presets: the ceiling's safe distance is raised until
        the push-down left after ceiling suction, the disturbance bound and gamma lambda
        is at least this (m/s^2, > 0; assumption).
    """

    gamma: float = 3.0
    z: int = 3
    lam: float = 0.05
    accel_max_mps2: float | None = None
    disturbance_mps2: float | None = None
    robust: bool = True
    radius_margin_m: float = 0.0
    eps_m: float = 1e-3
    sphere_form: str = "braking"
    stop_brake_mps2: float = 1.5
    stop_gamma: float = 2.0
    stop_speed_eps_mps: float = 0.05
    lag_xy_s: float = 0.2
    lag_z_s: float = 0.02
    min_brake_mps2: float = 0.8

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gamma) and self.gamma > 0):
            raise ValueError(f"gamma must be a finite number > 0, got {self.gamma!r}")
        if not (isinstance(self.z, int) and self.z >= 1 and self.z % 2 == 1):
            raise ValueError(f"z must be an odd integer >= 1 (so h^z keeps sign), got {self.z!r}")
        if not (math.isfinite(self.lam) and self.lam >= 0):
            raise ValueError(f"lam must be a finite number >= 0, got {self.lam!r}")
        for name in ("accel_max_mps2",):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be None or a finite number > 0, got {v!r}")
        d = self.disturbance_mps2
        if d is not None and not (math.isfinite(d) and d >= 0):
            raise ValueError(f"disturbance_mps2 must be None or a finite number >= 0, got {d!r}")
        if not (math.isfinite(self.radius_margin_m) and self.radius_margin_m >= 0):
            raise ValueError(f"radius_margin_m must be a finite number >= 0, got {self.radius_margin_m!r}")
        if not (math.isfinite(self.eps_m) and 0 < self.eps_m <= 0.1):
            raise ValueError(f"eps_m must be in (0, 0.1] m, got {self.eps_m!r}")
        if self.sphere_form not in SPHERE_FORMS:
            raise ValueError(f"sphere_form must be one of {SPHERE_FORMS}, got {self.sphere_form!r}")
        for name in ("lag_xy_s", "lag_z_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 1.0):
                raise ValueError(f"{name} must be a number in [0, 1] s, got {v!r}")
        for name in ("stop_brake_mps2", "stop_gamma", "stop_speed_eps_mps", "min_brake_mps2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")

    @classmethod
    def paper(cls) -> BarrierParams:
        """Table II exactly: gamma = 3, lambda = 8, z = 3; a_max = the smallest axis limit, nominal rows."""
        return cls(gamma=3.0, z=3, lam=8.0, accel_max_mps2=None, disturbance_mps2=0.0,
                   robust=False, radius_margin_m=0.0, lag_xy_s=0.0, lag_z_s=0.0)

    @classmethod
    def default(cls) -> BarrierParams:
        """Tuned for our geometry: small lambda, a_max tightened by the disturbance bound, robust rows."""
        return cls()

    def with_(self, **kw) -> BarrierParams:
        return replace(self, **kw)

    # ---- values derived from the config ---------------------------------------------
    def disturbance(self, config: TunnelFlightConfig) -> float:
        """Declared bound of the unmodelled acceleration (m/s^2, norm): the wind's norm bound
        plus the sidewall pull of all four rotors at full strength, times the corner gain.
        Ceiling suction is not in it: it is modelled in the rows (:meth:`ceiling_suction`)."""
        if self.disturbance_mps2 is not None:
            return self.disturbance_mps2
        return config.wind_max_mps2 * config.wind + sidewall_bound_mps2(config)

    def lags(self) -> np.ndarray:
        """Per-axis lag (x, y, z) of the delivered acceleration behind the command, s."""
        return np.array([self.lag_xy_s, self.lag_xy_s, self.lag_z_s])

    def accel_max(self, config: TunnelFlightConfig) -> float:
        """a_max of the sphere's braking distance (m/s^2).

        Robust: the radius of the ball of accelerations the inner loop delivers in every
        direction (box limits and the tilt coupling, :func:`authority_radius_mps2`) less
        the disturbance bound (docs/controllers.md §4: what braking at a_max asks).
        Nominal (paper): the smallest axis limit less the declared disturbance.
        """
        if self.accel_max_mps2 is not None:
            return self.accel_max_mps2
        if self.robust:
            a = authority_radius_mps2(config) - self.disturbance(config)
        else:
            a = min(config.accel_limit_xy_mps2, config.accel_limit_z_mps2) - self.disturbance(config)
        if a <= 0:
            raise ValueError(
                "accel limits must exceed the disturbance bound for a braking "
                f"barrier: left {a:.3f} m/s^2 (disturbance {self.disturbance(config):.3f} m/s^2)"
            )
        return a

    def ceiling_suction(self, config: TunnelFlightConfig, clearance_m) -> np.ndarray:
        """epsilon(c): the ceiling effect's extra thrust fraction at envelope clearance c, corner
        gain included; the rotor planes are at least c from the ceiling and the ratio falls
        with distance, so it bounds every rotor's. The vertical acceleration delivered for a
        command u_z is u_z + epsilon (g + u_z) (collective compensated for tilt)."""
        c = np.asarray(clearance_m, dtype=float)
        if not (self.robust and config.ceiling_effect):
            return np.zeros_like(c)
        k = config.corner_gain if config.corner_effect else 1.0
        ratio = ceiling_effect_ratio(np.maximum(c, 0.0), config.rotor_radius_m, config.ceiling_a1,
                                     config.ceiling_a2_cm, config.thrust_ratio_cap)
        return k * (np.asarray(ratio) - 1.0)

    def surface_safe_distance(self, config: TunnelFlightConfig) -> np.ndarray:
        """d_s per surface (SURFACES order, m): config.min_clearance_m, the ceiling's raised
        (robust presets) to the smallest clearance whose push-down budget
        u_z,max - epsilon(c) (g - u_z,max) - d_vertical is >= min_brake_mps2."""
        ds = np.full(len(SURFACES), config.min_clearance_m)
        if not (self.robust and config.ceiling_effect) or self.accel_max_mps2 is not None:
            return ds

        def budget(c):
            return self._push_down(config, c) - self.disturbance_along(config, "vertical")

        lo = config.min_clearance_m
        if budget(lo) < self.min_brake_mps2:
            hi = 0.5 * config.tunnel_height_m
            if budget(hi) < self.min_brake_mps2:
                raise ValueError(
                    f"min_brake_mps2={self.min_brake_mps2} cannot be met below the ceiling: the "
                    f"push-down budget is {budget(hi):.3f} m/s^2 even at mid-height"
                )
            for _ in range(60):  # bisection on a monotone budget
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if budget(mid) < self.min_brake_mps2 else (lo, mid)
            lo = hi
        ds[SURFACES.index("ceiling")] = lo
        return ds

    def surface_accel_max(self, config: TunnelFlightConfig) -> np.ndarray:
        """a_max of each surface barrier (SURFACES order, m/s^2): the push away from it that
        the inner loop delivers at its safe distance, less the disturbance along its normal.

        ground: u_z,max; ceiling: u_z,max - epsilon(d_s) (g - u_z,max); walls: the lateral
        authority left while pushing down at full (a ceiling corner),
        min(u_xy,max, sin(tilt) (g - u_z,max)). Nominal presets: :meth:`accel_max` on all.
        """
        if self.accel_max_mps2 is not None or not self.robust:
            return np.full(len(SURFACES), self.accel_max(config))
        ds = self.surface_safe_distance(config)
        ceil = SURFACES.index("ceiling")
        push = np.array([
            config.accel_limit_z_mps2,
            self._push_down(config, ds[ceil]),
            _wall_push_mps2(config),
            _wall_push_mps2(config),
        ])
        d = np.array([self.disturbance_along(config, "vertical")] * 2
                     + [self.disturbance_along(config, "lateral")] * 2)
        a = push - d
        if np.any(a <= 0):
            bad = SURFACES[int(np.argmin(a))]
            raise ValueError(
                f"no braking authority left at the {bad}: {a.min():.3f} m/s^2 after the disturbance "
                f"bound {d[int(np.argmin(a))]:.3f} m/s^2"
            )
        return a

    def disturbance_along(self, config: TunnelFlightConfig, axis: str) -> float:
        """Bound of the unmodelled acceleration along one world axis (m/s^2): the wind's norm
        bound plus the sidewall pull's "lateral" or "vertical" component (four rotors,
        corner gain). A declared ``disturbance_mps2`` applies as it is."""
        if self.disturbance_mps2 is not None:
            return self.disturbance_mps2
        return config.wind_max_mps2 * config.wind + sidewall_bound_mps2(config, axis)

    def _push_down(self, config: TunnelFlightConfig, clearance_m: float) -> float:
        """Downward acceleration delivered at full push-down, u_z = -u_z,max, under suction."""
        uz = config.accel_limit_z_mps2
        return uz - float(self.ceiling_suction(config, clearance_m)) * (config.gravity_mps2 - uz)


def sidewall_bound_mps2(config: TunnelFlightConfig, axis: str = "norm") -> float:
    """Largest sidewall acceleration (m/s^2): four rotors at full pull, corner gain; its
    "norm", or its "lateral" or "vertical" component."""
    if not config.sidewall_effect:
        return 0.0
    k = config.corner_gain if config.corner_effect else 1.0
    per_rotor = {"norm": math.hypot(config.sidewall_max_lateral_n, config.sidewall_max_vertical_n),
                 "lateral": config.sidewall_max_lateral_n,
                 "vertical": config.sidewall_max_vertical_n}[axis]
    return 4.0 * per_rotor * k / config.mass_kg


def _wall_push_mps2(config: TunnelFlightConfig) -> float:
    """Lateral acceleration delivered in any horizontal direction while pushing down at full."""
    fz = config.gravity_mps2 - config.accel_limit_z_mps2
    return min(config.accel_limit_xy_mps2, math.sin(config.tilt_limit_rad) * fz)


def authority_radius_mps2(config: TunnelFlightConfig) -> float:
    """Radius of the largest ball of world accelerations the inner loop delivers in every direction.

    Box |u_i| <= limit_i, and the tilt limits of the thrust vector (g + u_z): |u_x| <=
    tan(tilt) (g + u_z), |u_y| <= sin(tilt) (g + u_z) conservatively (yaw frame). For the
    roll bound, a n_y <= sin (g + a n_z) for all unit n iff a <= sin g / sqrt(1 + sin^2)
    (the maximum of |n_y| + sin |n_z|); likewise tan for pitch.
    """
    g, t = config.gravity_mps2, config.tilt_limit_rad
    s, tn = math.sin(t), math.tan(t)
    return min(config.accel_limit_xy_mps2, config.accel_limit_z_mps2,
               s * g / math.sqrt(1.0 + s * s), tn * g / math.sqrt(1.0 + tn * tn))


# ---- smoothed braking-distance term ----------------------------------------------------
def braking_term(d_m, accel_max_mps2: float, eps: float):
    """Smoothed s(d) = sqrt(2 a d) and its derivative ds/dd.

    :param d_m: distance to the boundary (m), any shape; negative outside the safe set.
    :param accel_max_mps2: a_max > 0 (scalar, or an array broadcasting with d_m).
    :param eps: smoothing length (m) > 0.
    :return: (s, ds_dd), same shape as d_m.
    """
    d = np.asarray(d_m, dtype=float)
    k = np.sqrt(2.0 * np.asarray(accel_max_mps2, dtype=float))
    se = math.sqrt(eps)
    root = np.sqrt(np.maximum(d, 0.0) + eps)
    s = np.where(d >= 0.0, k * (root - se), k * d / (2.0 * se))
    ds = np.where(d >= 0.0, k / (2.0 * root), k / (2.0 * se))
    return s, ds


def sphere_barrier(q, w, radius_m: float, accel_max_mps2: float, eps: float = 1e-3):
    """Stay-inside-a-sphere barrier h1 = s(r - |q|) - q.w / |q| (smoothed).

    :param q: (..., 3) position relative to the centre, p - c (m).
    :param w: (..., 3) velocity relative to the centre's, v - v_c (m/s).
    :param radius_m: sphere radius r > 0 (m).
    :param accel_max_mps2: braking deceleration a_max > 0.
    :param eps: smoothing length (m) > 0.
    :return: (h (...), dh_dq (..., 3), dh_dw (..., 3)).
    """
    q = np.asarray(q, dtype=float)
    w = np.asarray(w, dtype=float)
    nq = np.sqrt(np.sum(q * q, axis=-1) + eps * eps)
    u = q / nq[..., None]
    s, ds = braking_term(radius_m - nq, accel_max_mps2, eps)
    uw = np.sum(u * w, axis=-1)
    h = s - uw
    # d|q|_s/dq = u;  d(u.w)/dq = (w - u (u.w)) / |q|_s
    dh_dq = -ds[..., None] * u - (w - u * uw[..., None]) / nq[..., None]
    dh_dw = -u
    return h, dh_dq, dh_dw


@njit(cache=True)
def _stopping_point_one(q0, q1, q2, w0, w1, w2, r, ab, eps, veps):
    """h1s and its gradients for one state (the one coding of the formula)."""
    sw = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2 + veps * veps)
    k = 0.5 / ab
    p0, p1, p2 = q0 + k * sw * w0, q1 + k * sw * w1, q2 + k * sw * w2
    npn = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2 + eps * eps)
    n0, n1, n2 = p0 / npn, p1 / npn, p2 / npn
    wn = (w0 * n0 + w1 * n1 + w2 * n2) / sw
    # d p_s / d w = k (|w|_v I + w w^T / |w|_v), symmetric
    return (r - npn, -n0, -n1, -n2,
            -k * (sw * n0 + w0 * wn), -k * (sw * n1 + w1 * wn), -k * (sw * n2 + w2 * wn))


@njit(cache=True)
def _stopping_point_batch(Q, W, r, ab, eps, veps, H, DQ, DW):
    for i in range(Q.shape[0]):
        H[i], DQ[i, 0], DQ[i, 1], DQ[i, 2], DW[i, 0], DW[i, 1], DW[i, 2] = _stopping_point_one(
            Q[i, 0], Q[i, 1], Q[i, 2], W[i, 0], W[i, 1], W[i, 2], r, ab, eps, veps)


def stopping_point_barrier(q, w, radius_m: float, brake_mps2: float, eps: float = 1e-3,
                           speed_eps_mps: float = 0.05):
    """Stopping-point barrier h1s = r - |p_s|, p_s = q + w |w|_v / (2 a_b) (smoothed).

    :param q: (..., 3) position relative to the centre, p - c (m).
    :param w: (..., 3) velocity relative to the centre's, v - v_c (m/s).
    :param radius_m: sphere radius r > 0 (m).
    :param brake_mps2: deceleration a_b > 0 the vehicle delivers (m/s^2).
    :param eps: smoothing length of |p_s| (m) > 0: |p_s| -> sqrt(|p_s|^2 + eps^2).
    :param speed_eps_mps: v_eps > 0 (m/s), |w|_v = sqrt(|w|^2 + v_eps^2).
    :return: (h (...), dh_dq (..., 3), dh_dw (..., 3)).
    """
    q, w = np.broadcast_arrays(np.asarray(q, dtype=float), np.asarray(w, dtype=float))
    shape = q.shape[:-1]
    Q = np.array(q.reshape(-1, 3), order="C")  # copies: broadcast views are read-only
    W = np.array(w.reshape(-1, 3), order="C")
    H, DQ, DW = np.empty(Q.shape[0]), np.empty_like(Q), np.empty_like(Q)
    _stopping_point_batch(Q, W, float(radius_m), float(brake_mps2), float(eps), float(speed_eps_mps), H, DQ, DW)
    return H.reshape(shape), DQ.reshape(shape + (3,)), DW.reshape(shape + (3,))


def delayed_stopping_point_barrier(q, w, radius_m: float, brake_mps2: float, delay_s: float,
                                   eps: float = 1e-3, speed_eps_mps: float = 0.05):
    """Stopping point after a delay: h1d = r - |p_d|, p_d = q + w (T + |w|_v / (2 a_b)) (smoothed).

    The vehicle coasts at w for the delay T, then brakes at a_b against w: both legs lie
    on the ray from q along w, so the path is the segment [q, p_d] and the sphere being
    convex, p_d inside means the whole path is. A first-order lag of time constant T,
    starting from zero delivered acceleration, decelerates at least as fast as the delay
    (its cumulative deceleration a_b (t - T (1 - e^(-t/T))) >= a_b max(t - T, 0)), so it
    stops short of p_d. T = 0 is :func:`stopping_point_barrier`.

    :param q: (..., 3) position relative to the centre, p - c (m).
    :param w: (..., 3) velocity relative to the centre's, v - v_c (m/s).
    :param radius_m: sphere radius r > 0 (m).
    :param brake_mps2: deceleration a_b > 0 the vehicle delivers (m/s^2).
    :param delay_s: T >= 0 (s), the coasting time before braking.
    :param eps: smoothing length of |p_d| (m) > 0.
    :param speed_eps_mps: v_eps > 0 (m/s), |w|_v = sqrt(|w|^2 + v_eps^2).
    :return: (h (...), dh_dq (..., 3), dh_dw (..., 3)).
    """
    if not (math.isfinite(delay_s) and delay_s >= 0):
        raise ValueError(f"delay_s must be a finite number >= 0 s, got {delay_s!r}")
    q, w = np.broadcast_arrays(np.asarray(q, dtype=float), np.asarray(w, dtype=float))
    k = 0.5 / float(brake_mps2)
    sw = np.sqrt(np.sum(w * w, axis=-1) + speed_eps_mps**2)
    lead = delay_s + k * sw  # s: p_d = q + lead w
    pd = q + lead[..., None] * w
    npd = np.sqrt(np.sum(pd * pd, axis=-1) + eps * eps)
    n = pd / npd[..., None]
    wn = np.sum(w * n, axis=-1) / sw
    # d p_d / d w = lead I + k w w^T / |w|_v, symmetric
    dh_dw = -(lead[..., None] * n + k * w * wn[..., None])
    return radius_m - npd, -n, dh_dw


def surface_barrier(gap_m, vn_mps, accel_max_mps2: float, eps: float = 1e-3):
    """Keep-away-from-a-surface barrier h2 = s(gap) + vn (smoothed).

    :param gap_m: clearance minus the safe distance d_s (m), any shape.
    :param vn_mps: velocity along the surface's inward normal (m/s), same shape.
    :param accel_max_mps2: braking deceleration a_max > 0.
    :param eps: smoothing length (m) > 0.
    :return: (h, dh_dgap, dh_dvn), each the shape of gap_m.
    """
    s, ds = braking_term(gap_m, accel_max_mps2, eps)
    vn = np.asarray(vn_mps, dtype=float)
    return s + vn, ds, np.ones_like(s + vn)


# ---- from the observation ----------------------------------------------------------------
def barrier_kind(config: TunnelFlightConfig) -> str:
    """"sphere" for Case I, "surface" for Cases II and III."""
    return "sphere" if config.task == "bounding" else "surface"


def barriers_from_obs(obs, layout: ObsLayout, config: TunnelFlightConfig, params: BarrierParams):
    """Every barrier active in the task, with gradients in world position and velocity.

    Case I: one sphere barrier (radius shrunk by params.radius_margin_m). Cases II and
    III: one surface barrier per surface in SURFACES order, gap = clearance - d_s_j
    (``params.surface_safe_distance``, a_max_j ``params.surface_accel_max``); d clearance / d p is the inward normal (the
    attitude-dependent envelope offset frozen at its current value).

    :param obs: (..., obs_dim) observation(s).
    :return: (h (..., m), dh_dp (..., m, 3), dh_dv (..., m, 3)), m = 1 or 4.
    """
    obs = np.asarray(obs, dtype=float)
    a = params.accel_max(config)
    v = obs[..., layout["vel_mps"]]
    if barrier_kind(config) == "sphere":
        q = -obs[..., layout["sphere_center_rel_m"]]
        w = v - obs[..., layout["sphere_vel_mps"]]
        r = config.sphere_radius_m - params.radius_margin_m
        if params.sphere_form == "stopping":
            h, dq, dw = stopping_point_barrier(q, w, r, params.stop_brake_mps2, params.eps_m,
                                               params.stop_speed_eps_mps)
        else:
            h, dq, dw = sphere_barrier(q, w, r, a, params.eps_m)
        return h[..., None], dq[..., None, :], dw[..., None, :]
    gap = obs[..., layout["clearance_m"]] - params.surface_safe_distance(config)
    vn = v @ SURFACE_NORMALS.T
    h, dg, _ = surface_barrier(gap, vn, params.surface_accel_max(config), params.eps_m)
    dh_dp = dg[..., None] * SURFACE_NORMALS
    dh_dv = np.broadcast_to(SURFACE_NORMALS, dh_dp.shape).copy()
    return h, dh_dp, dh_dv


def relative_velocity(obs, layout: ObsLayout, config: TunnelFlightConfig):
    """Velocity that drives the barrier's position argument: v - v_c (Case I) or v."""
    obs = np.asarray(obs, dtype=float)
    v = obs[..., layout["vel_mps"]]
    if barrier_kind(config) == "sphere":
        return v - obs[..., layout["sphere_vel_mps"]]
    return v


def cbf_rows(obs, layout: ObsLayout, config: TunnelFlightConfig, params: BarrierParams):
    """Continuous-time condition hdot + gamma (h^z - lambda) >= 0 as rows A @ u >= b
    (with ``sphere_form = "stopping"`` in Case I: hdot + stop_gamma h1s >= 0).

    hdot = dh_dp . w + dh_dv . (u + d) with w the relative velocity (the sphere's
    centre moves at constant velocity) and d the disturbance. With params.robust, the
    worst case |dh_dv| * d_max of a disturbance of norm <= d_max is added to b.

    :param obs: (..., obs_dim) observation(s).
    :return: (A (..., m, 3), b (..., m)) in world acceleration u (m/s^2).
    """
    h, dh_dp, dh_dv = barriers_from_obs(obs, layout, config, params)
    w = relative_velocity(obs, layout, config)
    if params.sphere_form == "stopping" and barrier_kind(config) == "sphere":
        relax = params.stop_gamma * h  # h1s is in metres: a linear condition
    else:
        relax = params.gamma * (h**params.z - params.lam)
    b = -np.einsum("...mi,...i->...m", dh_dp, w) - relax
    if params.robust:
        b = b + np.linalg.norm(dh_dv, axis=-1) * params.disturbance(config)
    return dh_dv, b


def attitude_accel(obs: np.ndarray, layout, config: TunnelFlightConfig) -> np.ndarray:
    """Horizontal world acceleration the present attitude produces (z entry 0).

    Thrust along body z (ZYX Euler angles), its vertical part balancing gravity plus the
    last vertical command (that command acts within a physics step or two).

    :param obs: (n, obs_dim) observations.
    :return: (n, 3) m/s^2.
    """
    euler = obs[:, layout["euler_rad"]]
    (cr, cp, cy), (sr, sp, sy) = np.cos(euler).T, np.sin(euler).T
    zz = np.maximum(cp * cr, 0.2)
    lift = (config.gravity_mps2 + obs[:, layout["last_action"].start + 2] * config.accel_limit_z_mps2) / zz
    acc = np.zeros((obs.shape[0], 3))
    acc[:, 0] = lift * (cy * sp * cr + sy * sr)
    acc[:, 1] = lift * (sy * sp * cr - cy * sr)
    return acc
