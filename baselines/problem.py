"""One MPC problem per control step, shared by the QP fast path and the SLSQP paper path.

Decision variables: the stacked inputs U (4 N, axis-major, see baselines.model). All
positions are relative to the vehicle's current position (the observation gives the
reference, the sphere centre and the clearances relative to it).

Cost (paper g1 + g2 plus documented regularisation), exactly quadratic in U:

    J(U) = sum_{i=1..N} wp_i |p_i - p^d_i|^2 + wv_i |v_i|^2 + yaw terms + w_input |U|^2
         = 1/2 U^T H U + f^T U + c0          (i = 0 is a constant and dropped)

Safety rows c(U) >= 0, one per predicted step and barrier (m = 1 sphere, 4 surfaces):

* ``mpc_hc``:  Case I  r - |q_i| >= 0;  Cases II/III  gap_ij = clearance_j + n_j.(p_i - p_0) - d_s >= 0,
  for i = 1..N.
* ``mpc_cbf``, Case I, default preset (``sphere_form = "stopping"``): the stopping point
  after the inner loop's lag, h1d = r - |q + w (lag + |w|_v / (2 a_b))|, with the linear
  condition ``h1d(x_{i+1}) - (1 - t_s stop_gamma) h1d(x_i) - margin_{i+1} >= 0``
  (h1d is a distance, so its decay is linear).
* ``mpc_cbf``, otherwise: the discrete-time condition, for i = 0..N-1,
  ``h(x_{i+1}) - phi(h(x_i)) - margin_{i+1} >= 0`` with ``phi(h) = h - t_s gamma (h^z - lambda)``
  evaluated at h clipped to [-h*, h*], ``h* = (t_s gamma z)^(-1/(z-1))``, where phi has
  its stationary points: the plain discrete condition lets h fall *further* the larger h
  is once t_s gamma z h^(z-1) > 1 (with z = 3: |h| > 1.05), and far outside it would
  demand an ever larger jump back in one step. Clipped, phi is non-decreasing and C1.
  ``margin`` (first row only, robust presets) is the worst drop of h over the applied
  step under the disturbance bound d_max, d_max (|dh/dp| t_s^2 / 2 + |dh/dv| t_s),
  evaluated at the linearisation point of x_1.

:meth:`MPCProblem.rows` returns c(U) and its exact Jacobian; the QP path linearises it
about the previous shifted plan, SLSQP uses it as it is.
"""

from __future__ import annotations

import math

import numpy as np

from tunnel_env.barriers import (
    SURFACE_NORMALS,
    attitude_accel,
    barrier_kind,
    delayed_stopping_point_barrier,
    sphere_barrier,
    surface_barrier,
)
from tunnel_env.config import SURFACES, TunnelFlightConfig
from tunnel_env.layout import ObsLayout
from tunnelflight.baselines.model import N_AXES, condensed_matrices
from tunnelflight.baselines.presets import MPCParams

CEILING = SURFACES.index("ceiling")


class MPCProblem:
    """Matrices built once; :meth:`set_state` refreshes the vectors for a new observation.

    :param config: environment config (geometry, limits, control_dt_s).
    :param params: MPC parameters.
    :param controller: "naive_mpc", "mpc_hc" or "mpc_cbf".
    """

    def __init__(self, config: TunnelFlightConfig, params: MPCParams, controller: str):
        self.config, self.params, self.controller = config, params, controller
        self.layout = ObsLayout(config.lookahead_steps)
        self._sl = self.layout.slices  # built once: the property rebuilds its dict per call
        N, dt = params.horizon_steps, config.control_dt_s
        self.N, self.dt, self.nu = N, dt, N_AXES * N
        self.Gp, self.Gv = condensed_matrices(N, dt)
        self.t = dt * np.arange(N + 1)
        self.limits = np.asarray(config.accel_limits, dtype=float)
        self.lb = np.repeat(-self.limits, N)
        self.ub = np.repeat(self.limits, N)

        # per-step weights on steps 1..N (terminal weights on step N)
        p = params
        wp = np.full(N, p.w_pos)
        wp[-1] = p.w_pos_terminal
        wv = np.full(N, p.w_vel)
        wv[-1] = p.w_vel_terminal
        wy = np.full(N, p.w_yaw)
        wr = np.full(N, p.w_yaw_rate)
        self._w = [(wp, wv)] * 3 + [(wy, wr)]
        G1, V1 = self.Gp[1:], self.Gv[1:]
        self.H = np.zeros((self.nu, self.nu))
        for a, (w1, w2) in enumerate(self._w):
            blk = 2.0 * (G1.T @ (w1[:, None] * G1) + V1.T @ (w2[:, None] * V1))
            blk += 2.0 * p.w_input * np.eye(N)
            if a < 3 and p.w_input_rate > 0:
                Dm = np.eye(N) - np.eye(N, k=-1)  # row i: u_i - u_{i-1}
                blk += 2.0 * p.w_input_rate * Dm.T @ Dm
            self.H[a * N:(a + 1) * N, a * N:(a + 1) * N] = blk
        self.f = np.zeros(self.nu)
        self.c0 = 0.0
        self.coupling_A, self.coupling_b = self._coupling_rows() if p.tilt_coupling else (
            np.zeros((0, 3 * N)), np.zeros(0))

        if controller == "naive_mpc":
            self.kind, self.m = "none", 0
        else:
            self.kind = barrier_kind(config)
            self.m = 1 if self.kind == "sphere" else SURFACE_NORMALS.shape[0]
        self.n_rows = self.N * self.m
        bp = p.barrier
        self.accel_max = bp.accel_max(config)
        self.surface_accel = bp.surface_accel_max(config)  # (4,), SURFACES order
        cbf = controller == "mpc_cbf"
        # MPC-HC keeps d_s = min_clearance_m (its hard constraint is the paper's ||d|| >= d_s)
        self.surface_ds = bp.surface_safe_distance(config) if cbf else np.full(4, config.min_clearance_m)
        self.disturbance = bp.disturbance(config) if bp.robust else 0.0
        # MPC-CBF evaluates the surface barriers at the lag-shifted state (p + lag v, v + lag a):
        # see barriers(). Not the sphere's: inside a sphere the shifted position being inside
        # implies the true one only when every axis has the same lag (here 0.2 s horizontally,
        # 0.02 s vertically), and the shift feeds the attitude (a_0) back into the rows, which
        # on the sphere measured worse (h1: 1 of 100 left by 0.43 m and hit a wall; h1s: its
        # commands oscillated at 2.5 Hz, CHANGELOG). The stopping-point rows carry the lag as a
        # coasting delay before braking instead (delayed_stopping_point_barrier)
        # MPC-CBF's sphere rows on the stopping-point barrier (default preset): h1s sees the
        # tangential speed that h1 is blind to; its condition is linear (metres), see _phi
        self.sphere_stop = cbf and self.kind == "sphere" and bp.sphere_form == "stopping"
        self.lag = bp.lags() if cbf and self.kind == "surface" else np.zeros(3)
        self.a0 = np.zeros(3)
        # per row: the lag and disturbance bound along the barrier's normal (sphere: any direction)
        if self.kind == "surface":
            self.row_lag = np.abs(SURFACE_NORMALS) @ self.lag
            self.row_disturbance = np.array(
                [bp.disturbance_along(config, "vertical")] * 2 + [bp.disturbance_along(config, "lateral")] * 2
            ) if bp.robust else np.zeros(4)
        else:
            self.row_lag = np.full(1, self.lag.max())
            self.row_disturbance = np.full(1, self.disturbance)
        self.suction_row = np.zeros(0)  # ceiling first-row coefficient on u_z(0), set per step
        self.radius = config.sphere_radius_m - (bp.radius_margin_m if controller == "mpc_cbf" else 0.0)
        if self.sphere_stop and not 0.0 < dt * bp.stop_gamma <= 1.0:
            raise ValueError(
                f"barrier.stop_gamma must be in (0, 1 / control_dt_s] = (0, {1.0 / dt:g}] 1/s for the "
                f"discrete sphere rows (h1s may not be asked to fall below 0 in one step), got {bp.stop_gamma!r}")
        z, g = bp.z, bp.gamma
        self._h_star = math.inf if z == 1 else (dt * g * z) ** (-1.0 / (z - 1))
        self.margin = np.zeros((N + 1, max(self.m, 1)))
        # state of the current step
        self.p0_vel = np.zeros(3)
        self.yaw = np.zeros(2)
        self.ref = np.zeros((N + 1, 3))
        self.center_rel = np.zeros((N + 1, 3))
        self.center_vel = np.zeros(3)
        self.clearance = np.zeros(4)
        self.u_prev = np.zeros(4)

    def _coupling_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Tilt coupling of the inputs as rows C U_xyz <= d (4 per step; see MPCParams.tilt_coupling)."""
        N, g = self.N, self.config.gravity_mps2
        t = self.config.tilt_limit_rad
        C = np.zeros((4 * N, 3 * N))
        d = np.zeros(4 * N)
        for i in range(N):
            for r, (axis, sign, k) in enumerate(((0, 1, math.tan(t)), (0, -1, math.tan(t)),
                                                 (1, 1, math.sin(t)), (1, -1, math.sin(t)))):
                row = 4 * i + r  # sign u_axis - k u_z <= k g
                C[row, axis * N + i] = sign
                C[row, 2 * N + i] = -k
                d[row] = k * g
        return C, d

    # ---- per step ----------------------------------------------------------------------
    def set_state(self, obs: np.ndarray, U_lin: np.ndarray | None = None) -> None:
        """Load an observation (1-D, float) and fix the robust margins at U_lin."""
        L, N = self._sl, self.N
        obs = np.asarray(obs, dtype=float)
        v0 = obs[L["vel_mps"]]
        self.p0_vel = v0
        self.yaw = np.array([obs[L["euler_rad"]][2], obs[L["omega_radps"]][2]])
        self.ref = obs[L["ref_rel_m"]].reshape(-1, 3)[: N + 1]
        self.center_vel = obs[L["sphere_vel_mps"]]
        self.center_rel = obs[L["sphere_center_rel_m"]] + self.t[:, None] * self.center_vel
        self.clearance = obs[L["clearance_m"]]
        self.u_prev = obs[L["last_action"]] * self.limits
        if np.any(self.lag > 0):
            self.a0 = attitude_accel(obs[None, :], self.layout, self.config)[0]
            self.a0[2] = self.u_prev[2]

        G1, V1 = self.Gp[1:], self.Gv[1:]
        t1 = self.t[1:]
        c0 = 0.0
        for a, (w1, w2) in enumerate(self._w):
            if a < 3:
                e = t1 * v0[a] - self.ref[1:, a]
                vel0 = v0[a]
            else:  # yaw regulated to 0
                e = self.yaw[0] + t1 * self.yaw[1]
                vel0 = self.yaw[1]
            self.f[a * N:(a + 1) * N] = 2.0 * (G1.T @ (w1 * e) + V1.T @ (w2 * vel0))
            c0 += float(np.sum(w1 * e * e) + np.sum(w2) * vel0 * vel0)
            if a < 3 and self.params.w_input_rate > 0:
                self.f[a * N] -= 2.0 * self.params.w_input_rate * self.u_prev[a]
                c0 += self.params.w_input_rate * self.u_prev[a] ** 2
        self.c0 = c0
        self.margin = np.zeros((N + 1, max(self.m, 1)))
        self.suction_row = np.zeros(0)
        if self.controller == "mpc_cbf" and self.disturbance > 0:
            # robust first row only: it certifies the step that is applied; later rows
            # are predictions, re-solved (with their own first row) at every step
            P, V = self.predict(U_lin if U_lin is not None else np.zeros(self.nu))
            _, dp, dv = self.barriers(P[:2], V[:2])
            dt = self.dt
            # a disturbance d moves the lag-shifted state's velocity by T d and its
            # position by (T^2 / 2 + lag T) d over the step (p~' = v~ + lag d, v~' = u + d)
            lead = 0.5 * dt * dt + self.row_lag * dt
            kappa = np.linalg.norm(dp[1], axis=-1) * lead + np.linalg.norm(dv[1], axis=-1) * dt
            self.margin[1] = self.row_disturbance * kappa
            if self.kind == "surface":
                # ceiling suction: the vertical acceleration delivered for u_z is
                # u_z + eps (g + u_z), eps at the smallest clearance over the step
                c_lo = min(self.clearance[CEILING],
                           float(self.clearance[CEILING] + P[1] @ SURFACE_NORMALS[CEILING]))
                eps = float(self.params.barrier.ceiling_suction(self.config, c_lo))
                self.margin[1, CEILING] += kappa[CEILING] * eps * self.config.gravity_mps2
                self.suction_row = np.array([kappa[CEILING] * eps])

    # ---- model -------------------------------------------------------------------------
    def predict(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted (pos (N+1, 3) relative to p_0, vel (N+1, 3))."""
        Um = U.reshape(N_AXES, self.N)[:3].T
        P = self.t[:, None] * self.p0_vel + self.Gp @ Um
        V = self.p0_vel + self.Gv @ Um
        return P, V

    def first_input(self, U: np.ndarray) -> np.ndarray:
        return U.reshape(N_AXES, self.N)[:, 0].copy()

    def shift(self, U: np.ndarray) -> np.ndarray:
        """Previous plan shifted by one step, its last input repeated."""
        Um = U.reshape(N_AXES, self.N)
        return np.concatenate([Um[:, 1:], Um[:, -1:]], axis=1).ravel()

    def cost(self, U: np.ndarray) -> tuple[float, np.ndarray]:
        HU = self.H @ U
        return float(0.5 * U @ HU + self.f @ U + self.c0), HU + self.f

    # ---- barriers on predicted states ---------------------------------------------------
    def barriers(self, P: np.ndarray, V: np.ndarray):
        """(h (K, m), dh_dp (K, m, 3), dh_dv (K, m, 3)) along predicted steps 0..K-1 (K = len(P)).

        With a lag (MPC-CBF's surface rows, robust presets) h is evaluated at the lag-shifted state
        p + lag v, v + lag a of each predicted step: for a first-order lag it is exactly
        the double integrator in the command that P, V follow, from the shifted start
        (lag v_0, v_0 + lag a_0). Its gradients in (P, V) are unchanged.
        """
        eps = self.params.barrier.eps_m
        if np.any(self.lag > 0):
            t = self.t[: P.shape[0], None]
            P = P + self.lag * self.p0_vel + t * self.lag * self.a0
            V = V + self.lag * self.a0
        if self.kind == "sphere":
            q = P - self.center_rel[: P.shape[0]]  # steps 0..len(P)-1
            w = V - self.center_vel
            if self.sphere_stop:
                # the inner loop's lag as a coasting delay before braking (not as the
                # surfaces' lag shift, which feeds the attitude back; see docs §4)
                bp = self.params.barrier
                h, dq, dw = delayed_stopping_point_barrier(q, w, self.radius, bp.stop_brake_mps2,
                                                           bp.lag_xy_s, eps, bp.stop_speed_eps_mps)
                return h[:, None], dq[:, None, :], dw[:, None, :]
            h, dq, dw = sphere_barrier(q, w, self.radius, self.accel_max, eps)
            return h[:, None], dq[:, None, :], dw[:, None, :]
        gap = self.clearance + P @ SURFACE_NORMALS.T - self.surface_ds
        h, dg, _ = surface_barrier(gap, V @ SURFACE_NORMALS.T, self.surface_accel, eps)
        return h, dg[..., None] * SURFACE_NORMALS, np.broadcast_to(SURFACE_NORMALS, dg.shape + (3,))

    def _phi(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Monotone discrete decay bound phi(h) and its derivative (see module doc)."""
        bp = self.params.barrier
        if self.sphere_stop:  # h1s is a distance: the linear decay h - t_s stop_gamma h
            k = 1.0 - self.dt * bp.stop_gamma
            return k * h, np.full_like(h, k)
        hc = np.clip(h, -self._h_star, self._h_star)
        phi = hc - self.dt * bp.gamma * (hc**bp.z - bp.lam)
        inside = np.abs(h) < self._h_star
        dphi = np.where(inside, 1.0 - self.dt * bp.gamma * bp.z * hc ** (bp.z - 1), 0.0)
        return phi, dphi

    def _jac_steps(self, dp: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """d(quantity at step i)/dU from its position/velocity gradients: (N+1, m, 4N)."""
        D = dp[..., None] * self.Gp[:, None, None, :] + dv[..., None] * self.Gv[:, None, None, :]
        out = np.zeros(D.shape[:2] + (N_AXES, self.N))
        out[:, :, :3] = D
        return out.reshape(D.shape[0], D.shape[1], self.nu)

    def rows(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Safety rows c(U) (n_rows,) >= 0 and their Jacobian (n_rows, 4N)."""
        if self.m == 0:
            return np.zeros(0), np.zeros((0, self.nu))
        P, V = self.predict(U)
        if self.controller == "mpc_hc":
            if self.kind == "sphere":
                q = P[1:] - self.center_rel[1:]
                nq = np.sqrt(np.sum(q * q, axis=-1) + 1e-12)
                c = self.radius - nq
                dp = (-q / nq[:, None])[:, None, :]
                J = self._jac_steps(np.concatenate([np.zeros((1, 1, 3)), dp]), np.zeros((self.N + 1, 1, 3)))
                return c, J[1:].reshape(self.n_rows, self.nu)
            gap = self.clearance + P[1:] @ SURFACE_NORMALS.T - self.config.min_clearance_m
            dp = np.broadcast_to(SURFACE_NORMALS, (self.N + 1, self.m, 3))
            J = self._jac_steps(dp, np.zeros_like(dp))
            return gap.ravel(), J[1:].reshape(self.n_rows, self.nu)
        # mpc_cbf
        h, dp, dv = self.barriers(P, V)
        phi, dphi = self._phi(h[:-1])
        c = h[1:] - phi - self.margin[1:]
        D = self._jac_steps(dp, dv)
        J = D[1:] - dphi[..., None] * D[:-1]
        if self.suction_row.size:  # the ceiling's first row, linear in u_z(0)
            iz = 2 * self.N
            c[0, CEILING] -= self.suction_row[0] * U[iz]
            J[0, CEILING, iz] -= self.suction_row[0]
        return c.ravel(), J.reshape(self.n_rows, self.nu)

    def h_now(self) -> np.ndarray:
        """Barrier values at the current state (m,), empty for naive MPC."""
        if self.m == 0:
            return np.zeros(0)
        return self.barriers(np.zeros((1, 3)), self.p0_vel[None, :])[0][0]  # step 0 = now
