"""A tiny closed-loop simulator of the MPC's own model that emits TunnelFlight observations.

Used by the tests and the benchmark to exercise the controllers without the full
environment: the state moves by the exact ZOH double integrator plus an optional
bounded disturbance, and the observation is filled in the published layout.
Clearances use the env's envelope at level attitude (tunnel_env.geometry), so they
match the environment's for a level vehicle.
"""

from __future__ import annotations

import numpy as np

from tunnel_env.config import TunnelFlightConfig
from tunnel_env.geometry import level_half_extents_m
from tunnel_env.layout import ObsLayout
from tunnelflight.baselines.model import simulate


def level_clearance(config: TunnelFlightConfig, pos: np.ndarray) -> np.ndarray:
    """Clearance (4,) of a level vehicle at pos: ground, ceiling, wall_left, wall_right."""
    hz, hy = level_half_extents_m(config)
    return np.array([
        pos[2] - hz, config.tunnel_height_m - pos[2] - hz,
        pos[1] - hy, config.tunnel_width_m - pos[1] - hy,
    ])


def make_obs(config: TunnelFlightConfig, layout: ObsLayout, x: np.ndarray, ref_world: np.ndarray,
             center=None, center_vel=None) -> np.ndarray:
    """Observation of model state x (8,) with world reference rows (lookahead + 1, 3)."""
    o = np.zeros(layout.size, dtype=np.float32)
    p = x[0:3]
    o[layout["pos_m"]] = p
    o[layout["vel_mps"]] = x[3:6]
    o[layout["euler_rad"]] = (0.0, 0.0, x[6])
    o[layout["omega_radps"]] = (0.0, 0.0, x[7])
    o[layout["clearance_m"]] = level_clearance(config, p)
    if center is not None:
        o[layout["sphere_center_rel_m"]] = np.asarray(center) - p
        o[layout["sphere_vel_mps"]] = center_vel
        o[layout["sphere_radius_m"]] = config.sphere_radius_m
    o[layout["ref_rel_m"]] = (np.asarray(ref_world) - p).ravel()
    return o


def step(x: np.ndarray, u: np.ndarray, dt_s: float, disturbance: np.ndarray | None = None) -> np.ndarray:
    """One exact ZOH step of the model with acceleration disturbance (3,) on p."""
    d = None if disturbance is None else np.concatenate([disturbance, [0.0]])[None, :]
    return simulate(x, np.asarray(u)[None, :], dt_s, d)[1]
