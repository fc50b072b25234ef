"""The paper's figures from our runs (PNG, matplotlib's Agg backend, no display needed).

- ``fig_case1_3d``: Fig. 3 analogue, the 3-D path with the moving safe region, one
  panel per controller.
- ``fig_position_time``: Fig. 4 (Case I) and Fig. 5 (Case III) analogues, position
  against time per controller with the reference; Case I shades the sphere's extent
  per axis, Case III marks a collision.
- ``fig_case2_bars``: Case II minimum safe distance per surface (stable hover, centre
  distance), ours (mean and 95 % CI over seeds) beside the paper's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from tunnel_env.config import HOVER_SURFACES
from tunnelflight.eval.paper import PAPER_CONTROLLERS, TABLE_III

DPI = 64  # small PNGs: they are committed under docs/figures/


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    """PNG with an adaptive 256-colour palette: a third of the size, same look (line art)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, dpi=DPI, format="png")
    buf.seek(0)
    Image.open(buf).convert("RGB").quantize(colors=256).save(path, optimize=True)


def fig_case1_3d(tracks: Mapping[str, dict], radius_m: float, path: Path) -> Path:
    """3-D path of the centre, the reference and the swept safe sphere, per controller.

    :param tracks: controller label -> recorded arrays of one Case I episode.
    :param radius_m: safe-sphere radius, m.
    """
    plt = _plt()
    n = len(tracks)
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig = plt.figure(figsize=(4.2 * ncols, 3.8 * nrows))
    u = np.linspace(0, 2 * np.pi, 24)
    for i, (label, a) in enumerate(tracks.items()):
        ax = fig.add_subplot(nrows, ncols, i + 1, projection="3d")
        c, p, r = a["sphere_center_m"], a["pos_m"], a["ref_pos_m"]
        # the sphere swept along its centre path: circles of radius r in the y-z plane
        for k in np.linspace(0, len(c) - 1, 12).astype(int):
            ax.plot(np.full_like(u, c[k, 0]), c[k, 1] + radius_m * np.cos(u),
                    c[k, 2] + radius_m * np.sin(u), color="tab:green", lw=0.6, alpha=0.6)
        ax.plot(*r.T, color="tab:orange", lw=0.8, label="reference")
        ax.plot(*p.T, color="tab:blue", lw=1.0, label="UAV centre")
        out = a["sphere_excursion_m"] > 0
        if out.any():
            ax.scatter(*p[out].T, color="tab:red", s=2, label="outside sphere")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        if i == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Case I: path and safe region (green)", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def fig_position_time(tracks: Mapping[str, dict], case: str, dt_s: float, path: Path,
                      radius_m: float | None = None) -> Path:
    """Position against time per controller (rows) and axis (columns), with the reference.

    :param case: ``case1`` (shades centre ± radius per axis) or ``case3``.
    :param dt_s: control period, s.
    """
    plt = _plt()
    n = len(tracks)
    fig, axes = plt.subplots(n, 3, figsize=(11, 2.0 * n + 0.6), squeeze=False, sharex=True)
    for i, (label, a) in enumerate(tracks.items()):
        t = dt_s * np.arange(1, len(a["pos_m"]) + 1)
        for j, name in enumerate("xyz"):
            ax = axes[i, j]
            if case == "case1" and radius_m is not None:
                c = a["sphere_center_m"][:, j]
                ax.fill_between(t, c - radius_m, c + radius_m, color="tab:green", alpha=0.2, lw=0)
            ax.plot(t, a["ref_pos_m"][:, j], color="tab:orange", lw=0.8)
            ax.plot(t, a["pos_m"][:, j], color="tab:blue", lw=1.0)
            if a["collision"].any():
                ax.axvline(t[np.argmax(a["collision"])], color="tab:red", ls="--", lw=1)
            if j == 0:
                ax.set_ylabel(f"{label}\n{name} (m)", fontsize=8)
            else:
                ax.set_ylabel(f"{name} (m)", fontsize=8)
            ax.tick_params(labelsize=7)
    for j in range(3):
        axes[-1, j].set_xlabel("t (s)", fontsize=8)
    title = {"case1": "Case I: position (blue), reference (orange), safe region (green)",
             "case3": "Case III: position (blue), reference (orange), collision (red)"}[case]
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def fig_case2_bars(rows: Sequence[dict], controllers: Sequence[str], path: Path,
                   grid_top_m: float | None = None) -> Path:
    """Minimum safe hover distance per surface (stable hover, commanded centre distance,
    the paper's quantity): ours beside the paper's.

    Bars: mean over seeds; error bars: 95 % CI; dots: each seed's search. A search that
    fails at the top of the grid has no distance: drawn as a cross above the grid top.

    :param rows: the Case II search summaries (``case == "case2"``).
    :param grid_top_m: the grid's largest clearance, m (where the crosses go).
    """
    from tunnelflight.eval.metrics import mean_ci95

    plt = _plt()
    surfaces = HOVER_SURFACES
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6), sharey=True)
    for ax, surf in zip(axes, surfaces, strict=True):
        labels, means, errs, colors, seeds = [], [], [], [], []
        for ctrl in controllers:
            vals = [r["min_stable_centre_distance_m"] for r in rows
                    if r["case"] == "case2" and r["controller"] == ctrl and r["surface"] == surf]
            if not vals:
                continue
            mean, half = mean_ci95(vals)
            labels.append(ctrl)
            means.append(mean)
            errs.append(half if math.isfinite(half) else 0.0)
            colors.append("tab:blue")
            seeds.append(np.asarray(vals, dtype=float))
        for c in PAPER_CONTROLLERS:
            labels.append(f"paper {c}")
            means.append(TABLE_III[("hover", f"min_safe_distance_{surf}_m")][c])
            errs.append(0.0)
            colors.append("tab:gray")
            seeds.append(np.array([]))
        x = np.arange(len(labels))
        ax.bar(x, np.nan_to_num(means), yerr=errs, color=colors, capsize=3, alpha=0.85)
        for i, v in enumerate(seeds):
            ok = np.isfinite(v)
            ax.scatter(np.full(ok.sum(), x[i]), v[ok], color="k", s=8, zorder=3)
            if (~ok).any() and grid_top_m is not None:
                ax.scatter([x[i]], [grid_top_m * 1.05], marker="x", color="tab:red", s=30, zorder=3)
        ax.axhline(0.24, color="tab:red", ls=":", lw=1, label="2R = 0.24 m")
        ax.set_xticks(x)
        ax.set_xticklabels(labels, rotation=60, ha="right", fontsize=7)
        ax.set_title(surf, fontsize=9)
        ax.set_ylim(bottom=0.0)
    axes[0].set_ylabel("min. safe distance, centre (m)")
    axes[0].legend(fontsize=7)
    fig.suptitle("Case II: minimum safe hover distance (blue: ours, mean, 95 % CI, dots = seeds; "
                 "red x: top of grid fails; grey: paper)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path
