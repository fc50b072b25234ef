"""Matplotlib rendering: side view (x-z) and cross-section (y-z) of the tunnel.

Shows the tunnel walls, the vehicle (rotor disks and arms, with attitude), its trail,
the reference (past and look-ahead) and, in Case I, the safe sphere. "rgb_array" draws
off-screen (Agg); "human" shows the same figure in a window.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.patches import Circle

from tunnel_env import dynamics as dyn
from tunnel_env.geometry import ARM_SIGN_X, ARM_SIGN_Y, rotation_from_quat
from tunnel_env.scenarios import TASK_CODE, ref_position, sphere_center

_VIEW_HALF_LENGTH_M = 3.0  # side view shows x within this distance of the vehicle


class TunnelRenderer:
    """Draws one env state; ``draw`` returns an (H, W, 3) uint8 array.

    :param config: the env's ``TunnelFlightConfig``.
    :param human: show the figure in a window instead of drawing off-screen only.
    """

    def __init__(self, config, human: bool = False) -> None:
        # "rgb_array" never touches pyplot (no global backend change, no window): a bare
        # Figure on an Agg canvas. "human" uses pyplot's interactive window.
        from matplotlib.figure import Figure

        self.config = config
        self.human = human
        self._plt = None
        if human:
            import matplotlib.pyplot as plt

            self._plt = plt
            plt.ion()
            self.fig = plt.figure(figsize=(10, 4), dpi=80)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            self.fig = Figure(figsize=(10, 4), dpi=80)
            FigureCanvasAgg(self.fig)
        self.ax_side = self.fig.add_subplot(1, 2, 1)
        self.ax_cross = self.fig.add_subplot(1, 2, 2)

    def draw(self, state: np.ndarray, refp: np.ndarray, trail: np.ndarray) -> np.ndarray:
        """Draw the state row, its reference row and the trail (n, 3); return RGB pixels."""
        c = self.config
        w, h = c.tunnel_width_m, c.tunnel_height_m
        task = TASK_CODE[c.task]
        p = state[dyn.S_POS:dyn.S_POS + 3]
        t = state[dyn.S_TIME]
        rot = np.array(rotation_from_quat(*state[dyn.S_QUAT:dyn.S_QUAT + 4])).reshape(3, 3)
        times = np.arange(-50, c.lookahead_steps + 1) * c.control_dt_s + t
        ref = np.array([ref_position(refp, task, max(tt, 0.0)) for tt in times])
        n_past = 50
        d = c.arm_length_m / math.sqrt(2.0)
        hubs = np.array([p + rot @ np.array([d * ARM_SIGN_X[i], d * ARM_SIGN_Y[i], 0.0])
                         for i in range(4)])
        # Rotor disk rims as polylines.
        ang = np.linspace(0, 2 * np.pi, 25)
        rims = [hub[None, :] + c.rotor_radius_m * (np.cos(ang)[:, None] * rot[:, 0]
                + np.sin(ang)[:, None] * rot[:, 1]) for hub in hubs]

        for ax, (i, j), title, span in (
            (self.ax_side, (0, 2), "side view (x-z)", None),
            (self.ax_cross, (1, 2), "cross-section (y-z)", w),
        ):
            ax.clear()
            if span is None:
                ax.set_xlim(p[0] - _VIEW_HALF_LENGTH_M, p[0] + _VIEW_HALF_LENGTH_M)
                ax.axhspan(-0.2, 0.0, color="0.6")
                ax.axhspan(h, h + 0.2, color="0.6")
            else:
                ax.set_xlim(-0.2, w + 0.2)
                ax.axvspan(-0.2, 0.0, color="0.6")
                ax.axvspan(w, w + 0.2, color="0.6")
                ax.axhspan(-0.2, 0.0, color="0.6")
                ax.axhspan(h, h + 0.2, color="0.6")
            ax.set_ylim(-0.2, h + 0.2)
            ax.set_aspect("equal")
            ax.set_title(title, fontsize=9)
            ax.plot(ref[:n_past + 1, i], ref[:n_past + 1, j], ":", color="tab:green", lw=1)
            ax.plot(ref[n_past:, i], ref[n_past:, j], "-", color="tab:green", lw=1.5,
                    label="reference")
            if len(trail) > 1:
                ax.plot(trail[:, i], trail[:, j], "-", color="tab:blue", lw=1, label="trail")
            if task == 0:
                cc = sphere_center(refp, t)
                circ = Circle((cc[i], cc[j]), c.sphere_radius_m, fill=False,
                              color="tab:orange", label="safe sphere")
                ax.add_patch(circ)
            for hub, rim in zip(hubs, rims, strict=True):
                ax.plot([p[i], hub[i]], [p[j], hub[j]], "-", color="k", lw=1.5)
                ax.plot(rim[:, i], rim[:, j], "-", color="tab:red", lw=1)
            ax.plot(p[i], p[j], "o", color="k", ms=3)
        self.ax_side.legend(loc="upper right", fontsize=7)
        self.fig.suptitle(f"TunnelFlight {c.task}  t = {t:5.1f} s", fontsize=10)
        self.fig.canvas.draw()
        rgb = np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            self._plt.pause(1.0 / 10.0)
        return rgb

    def close(self) -> None:
        if self.human:
            self._plt.close(self.fig)
