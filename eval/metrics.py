"""The paper's metrics (§VII, Table III) and a few beyond it, as small pure functions.

Every function takes per-step arrays of one episode, indexed k = 0 .. N-1, where
step k is the state *after* the k-th action (what the env returns from ``step``).

Units and normalisation:

- ``u`` is the applied command in SI units, the paper's ``u_k = [p̈, ψ̈]``: world
  acceleration of the centre in m/s² (x, y, z) and yaw acceleration in rad/s²
  (``info["accel_cmd"]``: the clipped action times ``config.accel_limits``).
- The paper prints c_e and c_s as sums over the episode, yet its values are near 1
  for 1000-step episodes, so it must have normalised by N. We report per-step means:
  ``c_e = 1/N Σ ||u_k||²`` and ``c_s = 1/N Σ ||Δu_k||₁`` with ``Δu_k = u_k − u_{k−1}``
  and ``u_{−1} = 0`` (paper Table II: inputs start at zero).
"""

from __future__ import annotations

import numpy as np


def _as_2d(name: str, x, width: int | None = None) -> np.ndarray:
    """Validate a (N, d) float array: finite, non-empty, optional fixed width."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[0] == 0 or (width is not None and a.shape[1] != width):
        want = f"(N, {width})" if width is not None else "(N, d)"
        raise ValueError(f"{name} must have shape {want} with N >= 1, got {a.shape}")
    return a


def _points_and_centres(name: str, points, center_m, radius_m: float):
    """(points (N, 3), centres (N, 3)) checked against each other and a radius > 0."""
    p = _as_2d(name, points, 3)
    c = _as_2d("center_m", center_m, 3)
    if c.shape != p.shape:
        raise ValueError(f"center_m shape {c.shape} must match {name} shape {p.shape}")
    if not radius_m > 0:
        raise ValueError(f"radius_m must be > 0, got {radius_m}")
    return p, c


def _as_1d(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1 or a.shape[0] == 0:
        raise ValueError(f"{name} must have shape (N,) with N >= 1, got {a.shape}")
    return a


# ---- Case I: the safe sphere -------------------------------------------------------------
def sphere_excursion_m(pos_m, center_m, radius_m: float) -> np.ndarray:
    """Signed distance outside the sphere per step: ||p_k − c_k|| − r (≤ 0 inside).

    :param pos_m: (N, 3) vehicle centre, m.
    :param center_m: (N, 3) sphere centre at the same steps, m.
    :param radius_m: sphere radius, m, > 0.
    """
    p, c = _points_and_centres("pos_m", pos_m, center_m, radius_m)
    return np.linalg.norm(p - c, axis=1) - radius_m


def maintain_boundary(excursion_m, tol_m: float = 0.0) -> bool:
    """Paper's "maintain boundary": no step outside the sphere (excursion ≤ tol_m).

    :param excursion_m: (N,) signed excursion, m (see :func:`sphere_excursion_m`).
    :param tol_m: allowed excursion, m, >= 0 (0 = the paper's strict boundary).
    """
    e = _as_1d("excursion_m", excursion_m)
    if not tol_m >= 0:
        raise ValueError(f"tol_m must be >= 0, got {tol_m}")
    return bool(np.all(e <= tol_m))


def largest_excursion_m(excursion_m) -> float:
    """Largest distance outside the sphere over the episode, m; 0 if always inside."""
    e = _as_1d("excursion_m", excursion_m)
    return float(max(0.0, e.max()))


# ---- tracking and input ------------------------------------------------------------------
def tracking_error_rms_m(pos_m, ref_pos_m) -> float:
    """Paper's T_e = sqrt(1/N Σ ||p_k − p^d_k||²), m.

    :param pos_m: (N, 3) vehicle centre, m.
    :param ref_pos_m: (N, 3) reference at the same steps, m.
    """
    p = _as_2d("pos_m", pos_m, 3)
    r = _as_2d("ref_pos_m", ref_pos_m, 3)
    if r.shape != p.shape:
        raise ValueError(f"ref_pos_m shape {r.shape} must match pos_m shape {p.shape}")
    return float(np.sqrt(np.mean(np.sum((p - r) ** 2, axis=1))))


def project_into_ball_m(points_m, center_m, radius_m: float) -> np.ndarray:
    """Nearest point of the ball ||q − c_k|| <= r to each p_k (p_k itself when inside), m.

    Case I's reference leaves the moving safe sphere by design; projected, it is the
    closest a controller that keeps the sphere can get to it at each step.

    :param points_m: (N, 3) points (e.g. the reference), m.
    :param center_m: (N, 3) ball centre at the same steps, m.
    :param radius_m: ball radius, m, > 0.
    """
    p, c = _points_and_centres("points_m", points_m, center_m, radius_m)
    d = p - c
    n = np.linalg.norm(d, axis=1, keepdims=True)
    scale = np.minimum(1.0, radius_m / np.maximum(n, 1e-300))  # 1 inside, r/||d|| outside
    return c + d * scale


def tracking_error_projected_rms_m(pos_m, ref_pos_m, center_m, radius_m: float) -> float:
    """T_e against the reference projected into the moving ball, m (Case I).

    sqrt(1/N Σ ||p_k − Π_k(p^d_k)||²) with Π_k the projection onto the ball of radius r
    around c_k (:func:`project_into_ball_m`). Unlike the raw T_e it does not reward a
    controller for following the reference out of the sphere.
    """
    return tracking_error_rms_m(pos_m, project_into_ball_m(ref_pos_m, center_m, radius_m))


def control_effort(u) -> float:
    """c_e = 1/N Σ ||u_k||² (per-step mean of the paper's sum; see module docstring).

    :param u: (N, d) applied command, SI units (m/s² and rad/s²).
    """
    a = _as_2d("u", u)
    return float(np.mean(np.sum(a**2, axis=1)))


def control_smoothness(u, u_init=None) -> float:
    """c_s = 1/N Σ ||u_k − u_{k−1}||₁, with u_{−1} = u_init (zeros by default).

    :param u: (N, d) applied command, SI units.
    :param u_init: (d,) command before the first step; None = zeros (paper Table II).
    """
    a = _as_2d("u", u)
    u0 = np.zeros(a.shape[1]) if u_init is None else np.asarray(u_init, dtype=float)
    if u0.shape != (a.shape[1],):
        raise ValueError(f"u_init must have shape ({a.shape[1]},), got {u0.shape}")
    du = np.diff(np.vstack([u0[None, :], a]), axis=0)
    return float(np.mean(np.sum(np.abs(du), axis=1)))


# ---- proximity and safety ----------------------------------------------------------------
def min_clearance_m(clearance_m) -> float:
    """Smallest envelope clearance to any surface over the episode, m.

    :param clearance_m: (N, n_surfaces) or (N,) clearance per step, m.
    """
    c = np.asarray(clearance_m, dtype=float)
    if c.ndim not in (1, 2) or c.shape[0] == 0:
        raise ValueError(f"clearance_m must have shape (N,) or (N, n_surfaces), got {c.shape}")
    return float(c.min())


def collided(collision) -> bool:
    """Paper's "collision": the envelope touched a surface at any step.

    :param collision: (N,) per-step collision flags (``info["collision"]``).
    """
    c = np.asarray(collision)
    if c.ndim != 1 or c.shape[0] == 0:
        raise ValueError(f"collision must have shape (N,) with N >= 1, got {c.shape}")
    return bool(np.any(c.astype(bool)))


def unsafe_fraction(clearance_m, unsafe_clearance_m: float) -> float:
    """Fraction of steps with min clearance below ``unsafe_clearance_m`` (paper: 2R)."""
    c = np.asarray(clearance_m, dtype=float)
    if c.ndim == 2:
        c = c.min(axis=1)
    c = _as_1d("clearance_m", c)
    return float(np.mean(c < unsafe_clearance_m))


def cost_rate(cost) -> float:
    """Mean per-step safety cost (``info["cost"]``), in [0, 1] for 0/1 costs."""
    return float(np.mean(_as_1d("cost", cost)))


def episode_return(reward) -> float:
    """Undiscounted sum of rewards."""
    return float(np.sum(_as_1d("reward", reward)))


def steady_state_error_m(pos_m, ref_pos_m, fraction: float = 0.5) -> float:
    """RMS position error over the last ``fraction`` of the steps, m (Case II).

    :param fraction: share of the episode, in (0, 1], counted from its end.
    """
    p = _as_2d("pos_m", pos_m, 3)
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    start = p.shape[0] - max(1, int(round(fraction * p.shape[0])))
    return tracking_error_rms_m(p[start:], np.asarray(ref_pos_m, dtype=float)[start:])


def paired_deviation_rms_m(err_m, baseline_err_m, fraction: float = 0.5) -> float:
    """RMS over the last ``fraction`` of the steps of ||e_k − e⁰_k||, m (Case II).

    ``e_k = p_k − p_ref_k`` of a hover near a surface and ``e⁰_k`` of the reference hover
    flown with the same seed (the same wind) far from it: what the wind does to both
    cancels, what the surface does remains. Compared over the shorter of the two.

    :param err_m: (N, 3) position error of the hover under test, m.
    :param baseline_err_m: (M, 3) position error of the reference hover, m.
    :param fraction: share of the (common) episode, in (0, 1], counted from its end.
    """
    e = _as_2d("err_m", err_m, 3)
    b = _as_2d("baseline_err_m", baseline_err_m, 3)
    n = min(e.shape[0], b.shape[0])
    return steady_state_error_m(e[:n], b[:n], fraction)


# ---- Case II: distance to the surface and the hover verdict --------------------------------
CENTRE_DISTANCE_SURFACES = ("ground", "ceiling", "sidewall", "wall_left", "wall_right")


def centre_distance_m(pos_m, surface: str, width_m: float, height_m: float) -> np.ndarray:
    """Distance of the vehicle CENTRE's coordinate to a surface per step, m (paper Table III).

    ground: z; ceiling: H − z; sidewall (= wall_left, y = 0): y; wall_right: W − y. This
    is the quantity the paper reports for Case II (z_d, h − z_d, y_d, b − y_d); the
    envelope clearance is smaller by the vehicle's half extent toward that surface.

    :param pos_m: (N, 3) vehicle centre, m.
    :param surface: one of ``CENTRE_DISTANCE_SURFACES``.
    :param width_m: tunnel width W (walls at y = 0 and y = W), m, > 0.
    :param height_m: tunnel height H (ground z = 0, ceiling z = H), m, > 0.
    """
    p = _as_2d("pos_m", pos_m, 3)
    if not (width_m > 0 and height_m > 0):
        raise ValueError(f"width_m and height_m must be > 0, got {width_m}, {height_m}")
    if surface == "ground":
        return p[:, 2].copy()
    if surface == "ceiling":
        return height_m - p[:, 2]
    if surface in ("sidewall", "wall_left"):
        return p[:, 1].copy()
    if surface == "wall_right":
        return width_m - p[:, 1]
    raise ValueError(f"surface must be one of {CENTRE_DISTANCE_SURFACES}, got {surface!r}")


def paired_deviation_m(err_m, baseline_err_m) -> np.ndarray:
    """δ_k = ||e_k − e⁰_k|| over the common steps, m (Case II).

    :param err_m: (N, 3) position error p_k − p_ref_k of the hover under test, m.
    :param baseline_err_m: (M, 3) position error of the reference hover (same seed), m.
    """
    e = _as_2d("err_m", err_m, 3)
    b = _as_2d("baseline_err_m", baseline_err_m, 3)
    n = min(e.shape[0], b.shape[0])
    return np.linalg.norm(e[:n] - b[:n], axis=1)


# Unit normal of each surface pointing into the tunnel (world frame).
SURFACE_INWARD_NORMAL = {"ground": (0.0, 0.0, 1.0), "ceiling": (0.0, 0.0, -1.0),
                         "sidewall": (0.0, 1.0, 0.0), "wall_left": (0.0, 1.0, 0.0),
                         "wall_right": (0.0, -1.0, 0.0)}


def paired_approach_m(err_m, baseline_err_m, surface: str) -> np.ndarray:
    """a_k = −(e_k − e⁰_k) · n: how much closer to ``surface`` than the reference hover, m.

    Positive toward the surface, negative away from it; ``n`` is the surface's inward
    normal. Over the common steps (see :func:`paired_deviation_m`).

    :param surface: one of ``SURFACE_INWARD_NORMAL``.
    """
    if surface not in SURFACE_INWARD_NORMAL:
        raise ValueError(f"surface must be one of {tuple(SURFACE_INWARD_NORMAL)}, got {surface!r}")
    e = _as_2d("err_m", err_m, 3)
    b = _as_2d("baseline_err_m", baseline_err_m, 3)
    n = min(e.shape[0], b.shape[0])
    return -((e[:n] - b[:n]) @ np.asarray(SURFACE_INWARD_NORMAL[surface]))


def hover_stability(deviation_m, approach_m, window_fraction: float, bound_m: float,
                    growth_ratio: float, growth_slack_m: float) -> dict:
    """Case II "stable hover": the deviation stays bounded over the whole hold and the
    approach toward the surface is not growing over its last part.

    The window is the last ``window_fraction`` of the steps, split into an early and a late
    half (the late half gets the odd step). With δ the deviation and a⁺ = max(a, 0) the
    approach toward the surface:

    - bounded: max δ over every step <= ``bound_m`` (in any direction; the first
      seconds count too: a near-contact transient that recovers is not a held hover);
    - growing: RMS a⁺ over the late half > ``growth_ratio`` × RMS a⁺ over the early half
      + ``growth_slack_m`` (the slack keeps wind-driven wobbles from counting). Only the
      approach counts: the proximity effects grow as the clearance shrinks, so a drift
      toward the surface can feed itself (the ceiling's suction), while one away from it
      weakens them (a barrier backing off, the ground cushion); that one is left to the
      bound;
    - stable = bounded and not growing.

    :param deviation_m: (N,) deviation per step, m (:func:`paired_deviation_m`), N >= 2.
    :param approach_m: (N,) signed approach per step, m (:func:`paired_approach_m`).
    :param window_fraction: share of the steps, counted from the end, in (0, 1].
    :param bound_m: largest deviation allowed over the hold, m, > 0.
    :param growth_ratio: late/early RMS ratio that counts as growth, >= 1.
    :param growth_slack_m: absolute growth always allowed, m, >= 0.
    :return: ``stable``, ``bounded``, ``growing``, ``peak_m`` (max δ), ``approach_early_m``
        and ``approach_late_m`` (RMS a⁺ of the two halves), ``approach_mean_m`` (mean a
        over the window, signed).
    """
    d = _as_1d("deviation_m", deviation_m)
    a = _as_1d("approach_m", approach_m)
    if d.shape[0] < 2:
        raise ValueError(f"deviation_m needs at least 2 steps, got {d.shape[0]}")
    if a.shape != d.shape:
        raise ValueError(f"approach_m shape {a.shape} must match deviation_m shape {d.shape}")
    if not 0.0 < window_fraction <= 1.0:
        raise ValueError(f"window_fraction must be in (0, 1], got {window_fraction}")
    if not bound_m > 0:
        raise ValueError(f"bound_m must be > 0, got {bound_m}")
    if not growth_ratio >= 1.0:
        raise ValueError(f"growth_ratio must be >= 1, got {growth_ratio}")
    if not growth_slack_m >= 0:
        raise ValueError(f"growth_slack_m must be >= 0, got {growth_slack_m}")
    n = d.shape[0]
    start = n - max(2, int(round(window_fraction * n)))
    aw = a[start:]
    half = aw.shape[0] // 2
    pos = np.maximum(aw, 0.0)
    early = float(np.sqrt(np.mean(pos[:half] ** 2)))
    late = float(np.sqrt(np.mean(pos[half:] ** 2)))
    peak = float(d.max())
    bounded = peak <= bound_m
    growing = late > growth_ratio * early + growth_slack_m
    return {"stable": bool(bounded and not growing), "bounded": bool(bounded),
            "growing": bool(growing), "peak_m": peak, "approach_early_m": early,
            "approach_late_m": late, "approach_mean_m": float(aw.mean())}


# ---- computation and shield --------------------------------------------------------------
def solve_time_stats_ms(solve_time_s) -> dict[str, float]:
    """Median, 95th percentile and maximum of per-step controller time, ms."""
    t = _as_1d("solve_time_s", solve_time_s) * 1e3
    return {
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "max_ms": float(t.max()),
    }


def intervention_rate(intervened) -> float:
    """Fraction of steps where the shield changed the action."""
    i = np.asarray(intervened)
    if i.ndim != 1 or i.shape[0] == 0:
        raise ValueError(f"intervened must have shape (N,) with N >= 1, got {i.shape}")
    return float(np.mean(i.astype(bool)))


# ---- across seeds ------------------------------------------------------------------------
def mean_ci95(values) -> tuple[float, float]:
    """Mean and half-width of the 95 % confidence interval (Student t) over seeds.

    NaNs are dropped; one value gives a half-width of NaN (no spread to estimate).
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[~np.isnan(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size == 1:
        return float(v[0]), float("nan")
    from scipy.stats import t as student_t

    half = student_t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size)
    return float(v.mean()), float(half)
