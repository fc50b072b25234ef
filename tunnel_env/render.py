"""Matplotlib rendering: side view (x-z) and cross-section (y-z) of the tunnel.

Shows the tunnel walls, the vehicle (rotor disks and arms, with attitude), its trail, the
reference (past dotted, look-ahead solid) and, in Case I, the safe sphere. The side view
follows the vehicle: its horizontal axis is x - x_vehicle, so that nothing static ever
moves and frames can be blitted: the walls, axes, ticks and legend are drawn once into a
cached background, and each frame restores it and draws only the moving artists (lines
whose data are updated in place). "rgb_array" draws off-screen on an Agg canvas (no
pyplot, no window); "human" draws the same frames into a pyplot window, paced to
``render_fps``, and warns once, without pacing, when there is no display to show it on.
See docs/rendering.md.
"""

from __future__ import annotations

import math
import time

import numpy as np
from matplotlib.patches import Circle
from numba import njit

from tunnel_env.geometry import ARM_SIGN_X, ARM_SIGN_Y, rotation_from_quat
from tunnel_env.scenarios import TASK_BOUNDING, TASK_CODE, ref_position, sphere_center
from tunnel_env.state import S_POS, S_QUAT, S_TIME

VIEW_HALF_LENGTH_M = 3.0  # the side view shows x within this distance of the vehicle
PAST_REFERENCE_STEPS = 50  # control steps of reference drawn behind the vehicle
_WALL_M = 0.2  # drawn thickness of the tunnel surfaces
_RIM_POINTS = 25  # polyline points per rotor-disk rim
# Matplotlib backends that draw to files or memory only: "human" there shows nothing.
_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


@njit(cache=True)
def _rgba_to_rgb(src: np.ndarray, dst: np.ndarray) -> None:
    """Copy the RGB channels of an (H, W, 4) buffer into (H, W, 3) (NumPy's strided
    ``src[..., :3].copy()`` took ~5 ms a frame; this ~0.6 ms)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j, 0] = src[i, j, 0]
            dst[i, j, 1] = src[i, j, 1]
            dst[i, j, 2] = src[i, j, 2]


class GlyphText:
    """A line of monospace text pasted from glyph tiles rendered once.

    Drawing a Matplotlib ``Text`` rasterises its glyphs on every draw (~10 ms for the
    clock line, more than everything else in a frame); pasting pre-rendered tiles
    costs microseconds. Only the characters in ``CHARS`` can be shown.

    :param fontsize: points.
    :param dpi: the figure's dots per inch (tiles are made at that resolution).
    :param facecolor: RGBA background the tiles are rendered on (the figure's).
    """

    CHARS = "0123456789.-+ =:abcdefghijklmnopqrstuvwxyz"

    def __init__(self, fontsize: float, dpi: float, facecolor) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.font_manager import FontProperties

        prop = FontProperties(family="DejaVu Sans Mono", size=fontsize)
        probe = FigureCanvasAgg(Figure(dpi=dpi)).get_renderer()
        ten, height, _ = probe.get_text_width_height_descent("0" * 10, prop, ismath=False)
        self.cell_w = int(math.ceil(ten / 10))  # the font's advance, rounded up to a pixel
        self.cell_h = int(math.ceil(height)) + 4
        n = len(self.CHARS)
        fig = Figure(figsize=(n * self.cell_w / dpi, self.cell_h / dpi), dpi=dpi,
                     facecolor=facecolor)
        canvas = FigureCanvasAgg(fig)
        for k, ch in enumerate(self.CHARS):  # one Text per character, each in its own cell
            fig.text((k * self.cell_w + 1) / (n * self.cell_w), 0.5, ch, fontproperties=prop,
                     va="center_baseline", ha="left")
        canvas.draw()
        strip = np.asarray(canvas.buffer_rgba())
        self._tiles = {ch: strip[:self.cell_h, k * self.cell_w:(k + 1) * self.cell_w].copy()
                       for k, ch in enumerate(self.CHARS)}

    def paste(self, buf: np.ndarray, text: str, x_px: int, y_px: int) -> None:
        """Write ``text`` into the RGBA buffer ``buf`` with its top-left at (x_px, y_px)."""
        for k, ch in enumerate(text):
            x = x_px + k * self.cell_w
            tile = self._tiles[ch]
            h = min(tile.shape[0], buf.shape[0] - y_px)
            w = min(tile.shape[1], buf.shape[1] - x)
            if h > 0 and w > 0:
                buf[y_px:y_px + h, x:x + w] = tile[:h, :w]


def display_available(backend: str) -> bool:
    """Whether the matplotlib ``backend`` (name as ``matplotlib.get_backend()`` gives it)
    can show a window: False for the file/memory backends (Agg, PDF, ...)."""
    return backend.lower() not in _NON_INTERACTIVE


class TunnelRenderer:
    """Draws one env state; ``draw`` returns an (H, W, 3) uint8 array.

    :param config: the env's ``TunnelFlightConfig``.
    :param human: show the frames in a pyplot window (paced to ``render_fps``).
    :param render_fps: frame rate of "human" playback (the env's ``metadata``).
    """

    def __init__(self, config, human: bool = False, render_fps: float = 10.0) -> None:
        from matplotlib.figure import Figure

        self.config = config
        self.human = human
        self.shows_window = False
        self._frame_period_s = 1.0 / render_fps
        self._next_frame_s = 0.0
        self._plt = None
        if human:
            import matplotlib
            import matplotlib.pyplot as plt

            self._plt = plt
            backend = matplotlib.get_backend()
            self.shows_window = display_available(backend)
            if not self.shows_window:
                from gymnasium import logger

                logger.warn(
                    f"render_mode='human' found no display (matplotlib backend {backend!r}): "
                    "no window opens and frames are not paced. To see episodes, use "
                    "render_mode='rgb_array' (e.g. `python -m eval.video`, or "
                    "gymnasium.wrappers.RecordVideo)."
                )
            plt.ion()
            self.fig = plt.figure(figsize=(10, 4), dpi=80)
        else:
            # A bare Figure on an Agg canvas: no global backend change, no window.
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            self.fig = Figure(figsize=(10, 4), dpi=80)
            FigureCanvasAgg(self.fig)
        self._task = TASK_CODE[config.task]
        self._build()
        self._background = None  # cached by every full draw (_on_draw)
        self._background_size: tuple[int, int] | None = None
        self._own_draw = False  # True while _blit itself asks for a full draw
        self._has_frame = False
        # Every full draw (ours, or a window's expose/resize in "human") recaches the
        # background, which a full draw paints without the animated artists.
        self.fig.canvas.mpl_connect("draw_event", self._on_draw)
        if self.shows_window:
            self._plt.show(block=False)

    # ------------------------------------------------------------------------------
    def _build(self) -> None:
        """Create every artist once: static ones drawn into the background, moving ones
        ``animated`` (left out of the background, drawn per frame)."""
        c = self.config
        w, h = c.tunnel_width_m, c.tunnel_height_m
        self.ax_side = self.fig.add_subplot(1, 2, 1)
        self.ax_cross = self.fig.add_subplot(1, 2, 2)
        views = (
            ("side", self.ax_side, (-VIEW_HALF_LENGTH_M, VIEW_HALF_LENGTH_M),
             "x - x_vehicle (m)", "side view (x-z), following the vehicle"),
            ("cross", self.ax_cross, (-_WALL_M, w + _WALL_M), "y (m)", "cross-section (y-z)"),
        )
        self._moving: list = []  # every animated artist, in drawing order
        self._artists: dict[str, list] = {}  # per view: lines (and the sphere) drawn per frame
        for view, ax, xlim, xlabel, title in views:
            ax.set_xlim(*xlim)
            ax.set_ylim(-_WALL_M, h + _WALL_M)
            ax.set_aspect("equal")
            ax.set_title(title, fontsize=9)
            ax.set_xlabel(xlabel, fontsize=8)
            ax.set_ylabel("z (m)", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.axhspan(-_WALL_M, 0.0, color="0.6")
            ax.axhspan(h, h + _WALL_M, color="0.6")
            if ax is self.ax_cross:
                ax.axvspan(-_WALL_M, 0.0, color="0.6")
                ax.axvspan(w, w + _WALL_M, color="0.6")

            def line(*style, ax=ax, **kw):
                (ln,) = ax.plot([], [], *style, animated=True, **kw)
                self._moving.append(ln)
                return ln

            # One line per kind (the four arms, and the four rims, as one polyline each
            # broken by NaN): each artist drawn has a fixed cost (~0.2 ms measured).
            lines = [
                line(":", color="tab:green", lw=1),  # reference, past
                line("-", color="tab:green", lw=1.5, label="reference"),  # look-ahead
                line("-", color="tab:blue", lw=1, label="trail"),
                line("-", color="k", lw=1.5),  # arms
                line("-", color="tab:red", lw=1),  # rotor rims
                line("o", color="k", ms=3),  # centre
            ]
            self._artists[view] = lines
            if self._task == TASK_BOUNDING:
                circ = Circle((0.0, 0.0), c.sphere_radius_m, fill=False, color="tab:orange",
                              label="safe sphere", animated=True)
                ax.add_patch(circ)
                self._moving.append(circ)
                lines.append(circ)
        self.ax_side.legend(loc="upper right", fontsize=7)
        # Static title in the background; the clock beside it is pasted from glyph tiles
        # each frame (GlyphText), at this place in figure coordinates (top-left).
        self.fig.suptitle(f"TunnelFlight {c.task}", fontsize=10, x=0.35)
        self._clock_xy = (0.55, 0.985)
        self._clock: GlyphText | None = None  # made with the background (it needs the dpi)
        self._clock_dpi = 0.0
        self._clock_text = ""

    # ------------------------------------------------------------------------------
    def draw(self, state: np.ndarray, refp: np.ndarray, trail: np.ndarray) -> np.ndarray:
        """Draw the state row, its reference row and the trail (n, 3); return RGB pixels."""
        c = self.config
        p = state[S_POS:S_POS + 3]
        t = float(state[S_TIME])
        rot = np.array(rotation_from_quat(*state[S_QUAT:S_QUAT + 4])).reshape(3, 3)
        times = np.arange(-PAST_REFERENCE_STEPS, c.lookahead_steps + 1) * c.control_dt_s + t
        ref = np.array([ref_position(refp, self._task, max(tt, 0.0)) for tt in times])
        d = c.arm_length_m / math.sqrt(2.0)
        arms = np.array([[d * ARM_SIGN_X[i], d * ARM_SIGN_Y[i], 0.0] for i in range(4)])
        hubs = p + arms @ rot.T
        ang = np.linspace(0.0, 2.0 * np.pi, _RIM_POINTS)
        circle = (c.rotor_radius_m * (np.cos(ang)[:, None] * rot[:, 0]
                                      + np.sin(ang)[:, None] * rot[:, 1]))
        gap = np.full((4, 1, 3), np.nan)  # breaks the polylines between rotors
        arm_pts = np.concatenate([np.broadcast_to(p, (4, 1, 3)), hubs[:, None], gap], 1)
        rim_pts = np.concatenate([hubs[:, None] + circle[None], gap], 1)
        arm_pts, rim_pts = arm_pts.reshape(-1, 3), rim_pts.reshape(-1, 3)
        sphere = np.array(sphere_center(refp, t)) if self._task == TASK_BOUNDING else None
        trail = np.asarray(trail).reshape(-1, 3)
        n = PAST_REFERENCE_STEPS
        for view, (i, j) in (("side", (0, 2)), ("cross", (1, 2))):
            shift = np.zeros(3)  # the side view is drawn relative to the vehicle's x
            if view == "side":
                shift[0] = p[0]
            past, ahead, trail_ln, arms_ln, rims_ln, centre, *sphere_patch = self._artists[view]
            for ln, pts in ((past, ref[:n + 1]), (ahead, ref[n:]), (trail_ln, trail),
                            (arms_ln, arm_pts), (rims_ln, rim_pts), (centre, p[None])):
                ln.set_data(pts[:, i] - shift[i], pts[:, j] - shift[j])
            if sphere is not None:
                sphere_patch[0].center = (sphere[i] - shift[i], sphere[j] - shift[j])
        self._clock_text = f"t = {t:5.1f} s   x = {p[0]:5.2f} m"
        return self._blit()

    def _on_draw(self, event) -> None:
        """After a full draw: cache the background; when the draw was not ours (a window
        exposed or resized), put the moving artists back on it."""
        canvas = self.fig.canvas
        self._background = canvas.copy_from_bbox(self.fig.bbox)
        self._background_size = canvas.get_width_height(physical=True)
        if self._clock is None or self._clock_dpi != self.fig.dpi:
            self._clock = GlyphText(10, self.fig.dpi, self.fig.get_facecolor())
            self._clock_dpi = self.fig.dpi
        if not self._own_draw and self._has_frame:
            self._paint()

    def _paint(self) -> np.ndarray:
        """Draw the moving artists and the clock onto the canvas; return its RGBA buffer."""
        for artist in self._moving:
            self.fig.draw_artist(artist)
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        height, width = buf.shape[:2]
        self._clock.paste(buf, self._clock_text, int(self._clock_xy[0] * width),
                          int((1.0 - self._clock_xy[1]) * height))
        return buf

    def _blit(self) -> np.ndarray:
        """Restore the cached background, draw the moving artists, return the pixels."""
        canvas = self.fig.canvas
        if self._background is None or (
                self._background_size != canvas.get_width_height(physical=True)):
            self._own_draw = True
            try:
                canvas.draw()  # everything not animated: walls, axes, ticks, legend
            finally:
                self._own_draw = False
        else:
            canvas.restore_region(self._background)
        buf = self._paint()
        self._has_frame = True
        rgb = np.empty((buf.shape[0], buf.shape[1], 3), dtype=np.uint8)
        _rgba_to_rgb(buf, rgb)
        if self.human:
            self._show()
        return rgb

    def _show(self) -> None:
        """Push the frame to the window and hold it for one frame period (human mode)."""
        if not self.shows_window:
            return  # nothing to show: no pacing either (see the warning)
        canvas = self.fig.canvas
        canvas.blit(self.fig.bbox)
        canvas.flush_events()
        # Pace to render_fps, counting the time spent stepping. A plain sleep, not
        # plt.pause: pause redraws a stale figure whole, and a whole draw leaves the
        # animated (moving) artists out.
        now = time.perf_counter()
        if now < self._next_frame_s:
            time.sleep(self._next_frame_s - now)
        self._next_frame_s = max(now, self._next_frame_s) + self._frame_period_s

    def close(self) -> None:
        if self.human:
            self._plt.close(self.fig)
