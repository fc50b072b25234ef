"""Tunnel geometry: the vehicle's envelope and its clearance to each surface.

Envelope = four rotor disks of radius R centred at the arm ends (X configuration, arms
at 45 degrees to body x) plus the body box ``body_half_extents_m``, all with attitude.
Surfaces, in the order used everywhere (``config.SURFACES``): ground z = 0 (inward normal
+z), ceiling z = H (-z), wall_left y = 0 (+y), wall_right y = W (-y).

A disk with centre c and unit axis u has, towards a plane with inward normal n, its
nearest point at distance  n.c - offset - R sqrt(1 - (n.u)^2)  (the rim point tilted
furthest towards the plane). A box with rotation Rm has its nearest point at
n.c - offset - sum_j h_j |n . Rm e_j|.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Body-frame unit directions of the four arms (X configuration) and rotor spin signs
# (+1: reaction torque +z on the body per unit thrust). Rotors: 0 front-left,
# 1 rear-left, 2 rear-right, 3 front-right (body x forward, y left, z up).
ARM_SIGN_X = (1.0, -1.0, -1.0, 1.0)
ARM_SIGN_Y = (1.0, 1.0, -1.0, -1.0)
SPIN_SIGN = (1.0, -1.0, 1.0, -1.0)


@njit(cache=True)
def rotation_from_quat(qw: float, qx: float, qy: float, qz: float):
    """Body-to-world rotation matrix entries (r00..r22) of a unit quaternion (w, x, y, z)."""
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    return r00, r01, r02, r10, r11, r12, r20, r21, r22


@njit(cache=True)
def disk_clearances(hx: float, hy: float, hz: float, uy: float, uz: float,
                    radius_m: float, width_m: float, height_m: float):
    """Clearance of one rotor disk (hub h, axis u) to ground, ceiling, wall_left, wall_right."""
    sz = radius_m * math.sqrt(max(0.0, 1.0 - uz * uz))
    sy = radius_m * math.sqrt(max(0.0, 1.0 - uy * uy))
    return hz - sz, height_m - hz - sz, hy - sy, width_m - hy - sy


@njit(cache=True)
def envelope_clearances(px: float, py: float, pz: float, qw: float, qx: float, qy: float,
                        qz: float, arm_diag_m: float, radius_m: float, bx: float, by: float,
                        bz: float, width_m: float, height_m: float):
    """Envelope clearance (ground, ceiling, wall_left, wall_right) in m at pose (p, q).

    :param arm_diag_m: arm length / sqrt(2), the rotor hub offset along body x and y.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_from_quat(qw, qx, qy, qz)
    # Body box: support along +-z and +-y.
    ez = bx * abs(r20) + by * abs(r21) + bz * abs(r22)
    ey = bx * abs(r10) + by * abs(r11) + bz * abs(r12)
    g = pz - ez
    c = height_m - pz - ez
    wl = py - ey
    wr = width_m - py - ey
    for i in range(4):
        sx = arm_diag_m * ARM_SIGN_X[i]
        sy = arm_diag_m * ARM_SIGN_Y[i]
        hy = py + r10 * sx + r11 * sy
        hz = pz + r20 * sx + r21 * sy
        dg, dc, dl, dr = disk_clearances(0.0, hy, hz, r12, r22, radius_m, width_m, height_m)
        g = min(g, dg)
        c = min(c, dc)
        wl = min(wl, dl)
        wr = min(wr, dr)
    return g, c, wl, wr


def envelope_clearance_m(pos_m, quat_wxyz, config) -> np.ndarray:
    """Clearance of the envelope to (ground, ceiling, wall_left, wall_right), m.

    :param pos_m: centre position (3,), world frame, m.
    :param quat_wxyz: unit attitude quaternion (4,), body to world, (w, x, y, z).
    :param config: a ``TunnelFlightConfig``.
    :return: array (4,) in the order of ``config.SURFACES``; <= 0 means contact.
    """
    p = np.asarray(pos_m, dtype=np.float64)
    q = np.asarray(quat_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q)
    bx, by, bz = config.body_half_extents_m
    return np.array(envelope_clearances(
        p[0], p[1], p[2], q[0], q[1], q[2], q[3], config.arm_length_m / math.sqrt(2.0),
        config.rotor_radius_m, bx, by, bz, config.tunnel_width_m, config.tunnel_height_m,
    ))


def level_half_extents_m(config) -> tuple[float, float]:
    """(vertical, lateral) distance from the centre to the envelope at level attitude, m."""
    w, h = config.tunnel_width_m, config.tunnel_height_m
    g, _, wl, _ = envelope_clearance_m((0.0, w / 2, h / 2), (1.0, 0.0, 0.0, 0.0), config)
    return h / 2 - g, w / 2 - wl
