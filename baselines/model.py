"""The MPC's prediction model: four decoupled double integrators (x, y, z, yaw), exact ZOH.

State x = [p (3), v (3), psi, psi_dot], input u = [p_ddot (3), psi_ddot] (paper §VI).
With a zero-order hold over t_s the discretisation is exact:

    p_{k+1} = p_k + t_s v_k + t_s^2 / 2 u_k,    v_{k+1} = v_k + t_s u_k.

The stacked inputs are ordered axis-major, ``U = [u_x(0..N-1), u_y(..), u_z(..), u_psi(..)]``,
so the cost Hessian is block diagonal. Predictions are condensed: for every axis
``pos_i = pos_0 + t_i vel_0 + Gp[i] @ U_axis`` and ``vel_i = vel_0 + Gv[i] @ U_axis``.
"""

from __future__ import annotations

import numpy as np

N_AXES = 4  # x, y, z, yaw


def zoh_matrices(dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of one double integrator: (A (2, 2), B (2,)) on [position, velocity]."""
    return np.array([[1.0, dt_s], [0.0, 1.0]]), np.array([0.5 * dt_s * dt_s, dt_s])


def condensed_matrices(horizon: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Gp, Gv of shape (N + 1, N): the effect of the inputs on position and velocity.

    Row i is predicted step i (row 0 = now, all zeros). Built by rolling the exact
    ZOH recursion forward, so it is the same model as :func:`zoh_matrices`.
    """
    A, B = zoh_matrices(dt_s)
    Gp = np.zeros((horizon + 1, horizon))
    Gv = np.zeros((horizon + 1, horizon))
    for i in range(horizon):
        # x_{i+1} = A x_i + B u_i, applied to the sensitivity columns
        Gp[i + 1] = A[0, 0] * Gp[i] + A[0, 1] * Gv[i]
        Gv[i + 1] = A[1, 1] * Gv[i]
        Gp[i + 1, i] += B[0]
        Gv[i + 1, i] += B[1]
    return Gp, Gv


def free_response(pos0, vel0, horizon: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-input prediction: (pos (N + 1, k), vel (N + 1, k)) for k-dimensional pos0/vel0."""
    t = dt_s * np.arange(horizon + 1)[:, None]
    pos0, vel0 = np.asarray(pos0, float), np.asarray(vel0, float)
    return pos0 + t * vel0, np.broadcast_to(vel0, (horizon + 1, vel0.size)).copy()


def predict(x0: np.ndarray, U: np.ndarray, Gp: np.ndarray, Gv: np.ndarray, dt_s: float):
    """Predicted trajectory of all four axes.

    :param x0: (8,) state [p, v, psi, psi_dot].
    :param U: (4 N,) axis-major stacked inputs.
    :return: (pos (N + 1, 4), vel (N + 1, 4)); column 3 is yaw and yaw rate.
    """
    horizon = Gp.shape[1]
    pos0 = np.concatenate([x0[0:3], x0[6:7]])
    vel0 = np.concatenate([x0[3:6], x0[7:8]])
    P, V = free_response(pos0, vel0, horizon, dt_s)
    Um = U.reshape(N_AXES, horizon).T  # (N, 4)
    return P + Gp @ Um, V + Gv @ Um


def simulate(x0: np.ndarray, u_seq: np.ndarray, dt_s: float, disturbance=None) -> np.ndarray:
    """Step the exact discrete model with inputs (K, 4) (+ optional (K, 4) disturbances).

    :return: states (K + 1, 8).
    """
    A, B = zoh_matrices(dt_s)
    xs = [np.asarray(x0, float)]
    for k, u in enumerate(np.asarray(u_seq, float)):
        a = u + (0.0 if disturbance is None else disturbance[k])
        x = xs[-1]
        pos = np.concatenate([x[0:3], x[6:7]])
        vel = np.concatenate([x[3:6], x[7:8]])
        pos_n = A[0, 0] * pos + A[0, 1] * vel + B[0] * a
        vel_n = A[1, 1] * vel + B[1] * a
        xs.append(np.concatenate([pos_n[:3], vel_n[:3], pos_n[3:], vel_n[3:]]))
    return np.array(xs)
