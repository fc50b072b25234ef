"""Aggregate per-episode summaries over seeds and write the Markdown table, CSV and JSON.

Numbers are "mean ± half-width of the 95 % confidence interval" over seeds (Student t;
``tunnelflight.eval.metrics.mean_ci95``). Booleans (maintain boundary, collision) are reported as
the share of seeds, e.g. ``yes 10/10``; how the Case II walks ended as text
("collided at 0.06 m"). The paper's Table III values sit in their own columns on the
right, only on the rows that measure what the paper printed. ``sensitivity`` re-applies
the Case II tolerance rule at several tolerances to the recorded walks.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tunnel_env.config import HOVER_SURFACES
from tunnelflight.eval.metrics import mean_ci95
from tunnelflight.eval.paper import PAPER_CONTROLLERS, TABLE_III


def _case2_rows(surface: str) -> tuple:
    paper = ("hover", f"min_safe_distance_{surface}_m")  # the paper's values are centre distances
    return (
        ("case2", f"{surface}: stable hover, centre distance (m)",
         f"{surface}/min_stable_centre_distance_m", "num", paper),
        ("case2", f"{surface}: stable hover, envelope clearance (m)",
         f"{surface}/min_stable_clearance_m", "num", None),
        ("case2", f"{surface}: within {{tol}}, centre distance (m)",
         f"{surface}/min_tol_centre_distance_m", "num", None),
        ("case2", f"{surface}: search ended", f"{surface}/search_end", "end", None),
    )


# (case, row label, summary field, kind, paper key). kind: "num", "yes" (share of True),
# "end" (how the Case II walks ended). Case II fields are "<surface>/<search summary key>".
# A paper key sits only on a row that measures what Table III printed.
ROWS: tuple[tuple[str, str, str, str, tuple[str, str] | None], ...] = (
    ("case1", "maintain boundary", "maintain_boundary", "yes", ("bounding", "maintain_boundary")),
    ("case1", "largest excursion (m)", "largest_excursion_m", "num", None),
    ("case1", "T_e, raw reference (m)", "tracking_error_rms_m", "num", ("bounding", "tracking_error_rms_m")),
    ("case1", "T_e, reference projected into the sphere (m)", "tracking_error_projected_rms_m", "num", None),
    ("case1", "c_e", "control_effort", "num", ("bounding", "control_effort")),
    ("case1", "c_s", "control_smoothness", "num", ("bounding", "control_smoothness")),
    ("case1", "steps flown (of episode)", "steps", "num", None),
    ("case1", "cost rate", "cost_rate", "num", None),
    ("case1", "solve time median (ms)", "solve_time_median_ms", "num", None),
    ("case1", "MPC fallback rate", "fallback_rate", "num", None),
    ("case1", "shield intervention rate", "intervention_rate", "num", None),
    *_case2_rows("ground"),
    *_case2_rows("ceiling"),
    *_case2_rows("sidewall"),
    ("case3", "collision", "collision", "yes", ("proximity", "collision")),
    ("case3", "T_e, whole episode (m)", "tracking_error_rms_m", "num", ("proximity", "tracking_error_rms_m")),
    ("case3", "c_e, whole episode", "control_effort", "num", ("proximity", "control_effort")),
    ("case3", "c_s, whole episode", "control_smoothness", "num", ("proximity", "control_smoothness")),
    ("case3", "steps flown (of episode)", "steps", "num", None),
    ("case3", "min clearance, whole episode (m)", "min_clearance_m", "num", None),
    ("case3", "common horizon (steps)", "common_horizon_steps", "num", None),
    ("case3", "T_e, common horizon (m)", "common_tracking_error_rms_m", "num", None),
    ("case3", "c_e, common horizon", "common_control_effort", "num", None),
    ("case3", "c_s, common horizon", "common_control_smoothness", "num", None),
    ("case3", "min clearance, common horizon (m)", "common_min_clearance_m", "num", None),
    ("case3", "cost rate", "cost_rate", "num", None),
    ("case3", "solve time median (ms)", "solve_time_median_ms", "num", None),
    ("case3", "MPC fallback rate", "fallback_rate", "num", None),
    ("case3", "shield intervention rate", "intervention_rate", "num", None),
)
DIGITS = {"steps": 0, "common_horizon_steps": 0, "solve_time_median_ms": 2}  # else the table's default
CASE_TITLE = {"case1": "Case I", "case2": "Case II", "case3": "Case III"}
PAPER_TITLE = {"naive_mpc": "Naive MPC", "mpc_hc": "MPC-HC", "mpc_cbf": "MPC-CBF"}
END_TEXT = {"collision": "collided", "loss_of_control": "lost control", "left_tunnel": "left the tunnel"}


def summaries(results: Sequence[dict]) -> list[dict]:
    """The per-job summaries (one per Case I/III episode, one per Case II search)."""
    return [r["summary"] for r in results]


def _values(rows: Sequence[dict], case: str, controller: str, field: str) -> list:
    if case == "case2":
        surface, key = field.split("/", 1)
        sel = [r for r in rows if r["case"] == "case2" and r["controller"] == controller
               and r["surface"] == surface]
        if key == "search_end":  # (how, where, the grid's smallest level)
            return [(r["search_end"], r["end_clearance_m"], min(r["levels_m"])) for r in sel]
        return [r[key] for r in sel]
    return [r[field] for r in rows if r["case"] == case and r["controller"] == controller
            and field in r]


def aggregate(rows: Sequence[dict], controllers: Sequence[str]) -> dict:
    """{(case, field): {controller: {"mean", "ci95", "n", ...}}} over seeds."""
    out: dict = {}
    for case, _, field, kind, _ in ROWS:
        for ctrl in controllers:
            vals = _values(rows, case, ctrl, field)
            if not vals:
                continue
            if kind == "yes":
                out.setdefault((case, field), {})[ctrl] = {
                    "yes": int(sum(bool(v) for v in vals)), "n": len(vals)}
            elif kind == "end":
                out.setdefault((case, field), {})[ctrl] = {
                    "ends": [list(v) for v in vals], "n": len(vals)}
            else:
                arr = np.asarray(vals, dtype=float)
                mean, half = mean_ci95(arr)
                out.setdefault((case, field), {})[ctrl] = {
                    "mean": mean, "ci95": half, "n": int(np.isfinite(arr).sum()), "n_total": len(vals)}
    return out


def _fmt_range(values: Sequence[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:g} m" if lo == hi else f"{lo:g}–{hi:g} m"


def _fmt_end(cell: dict) -> str:
    """How the walks ended: "collided at 0.06 m", "no contact down to 0.02 m", or per share."""
    n = cell["n"]
    groups: dict[str, list[float]] = {}
    for how, where, grid_min in cell["ends"]:
        if how == "grid_end":
            groups.setdefault("grid_end", []).append(grid_min)
        else:
            groups.setdefault(how, []).append(where)
    parts = []
    order = [*END_TEXT, "grid_end"]  # contacts first, then the walks that met none
    for how, where in sorted(groups.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order
                             else len(order)):
        share = "" if n == 1 else f" {len(where)}/{n}"
        finite = [w for w in where if w is not None and math.isfinite(w)]
        if how == "grid_end":
            parts.append(f"no contact{share}" + (f" down to {_fmt_range(finite)}" if finite else ""))
        else:
            parts.append(f"{END_TEXT.get(how, how)}{share} at {_fmt_range(finite)}")
    return "; ".join(parts)


# Fewer seeds than this: the mean alone (a Student-t half-width over 2 seeds is 12.7
# standard errors and would mislead more than inform).
MIN_SEEDS_FOR_CI = 5


def _fmt_num(cell: dict, digits: int) -> str:
    if cell["n"] == 0 or not math.isfinite(cell["mean"]):
        return "n/a"
    text = f"{cell['mean']:.{digits}f}"
    if math.isfinite(cell["ci95"]) and cell["n"] >= MIN_SEEDS_FOR_CI:
        text += f" ± {cell['ci95']:.{digits}f}"
    if cell.get("n_total", cell["n"]) != cell["n"]:
        text += f" ({cell['n']}/{cell['n_total']})"
    return text


def _fmt_yes(cell: dict, field: str) -> str:
    yes, n = cell["yes"], cell["n"]
    if field == "maintain_boundary":  # "yes" only when every seed keeps the boundary
        return f"{'yes' if yes == n else 'no'} {yes}/{n}"
    return f"{'yes' if yes > 0 else 'no'} {yes}/{n}"


def _fmt_paper(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value:g}"


def markdown_table(agg: dict, controllers: Sequence[str], digits: int = 3,
                   hover_tol_m: float | None = None) -> str:
    """Table III beside the paper's: our mean ± 95 % CI per controller, then the paper.

    A paper column appears only when some printed row has a paper value, and a paper
    cell only on a row that measures what the paper printed.

    :param hover_tol_m: the Case II tolerance, for the secondary rule's row label.
    """
    tol = f"{hover_tol_m * 100:g} cm" if hover_tol_m is not None else "tolerance"
    printed = []
    for case, label, field, kind, paper_key in ROWS:
        cells = agg.get((case, field))
        if not cells:
            continue
        if field in ("intervention_rate", "fallback_rate") and not any(
            math.isfinite(c.get("mean", float("nan"))) for c in cells.values()
        ):
            continue
        printed.append((case, label.format(tol=tol), field, kind, paper_key, cells))
    paper_cols = [c for c in PAPER_CONTROLLERS
                  if any(pk is not None and c in TABLE_III[pk] for *_, pk, _ in printed)]
    head = ["task", "metric", *controllers, *(f"paper {PAPER_TITLE[c]}" for c in paper_cols)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for case, label, field, kind, paper_key, cells in printed:
        ours = []
        for ctrl in controllers:
            cell = cells.get(ctrl)
            if cell is None:
                ours.append("")
            elif kind == "yes":
                ours.append(_fmt_yes(cell, field))
            elif kind == "end":
                ours.append(_fmt_end(cell))
            else:
                ours.append(_fmt_num(cell, DIGITS.get(field, digits)))
        paper = [_fmt_paper(TABLE_III[paper_key].get(c)) if paper_key else "" for c in paper_cols]
        lines.append("| " + " | ".join([CASE_TITLE[case], label, *ours, *paper]) + " |")
    return "\n".join(lines)


def sensitivity(searches: Sequence[dict], tols_m: Sequence[float]) -> list[dict]:
    """Case II results for several tolerances, from the recorded walks (no new flights).

    :param searches: Case II search summaries.
    :param tols_m: tolerances of the secondary rule, m.
    :return: one row per search: controller, surface, seed, the stable-hover centre
        distance and ``tol_<m>`` = the secondary rule's centre distance at each tolerance.
    """
    from tunnelflight.eval.protocols import tolerance_sensitivity

    out = []
    for s in searches:
        centre = dict(zip(s["levels_m"], s["centre_distance_cmd_m"], strict=True))
        row = {"controller": s["controller"], "surface": s["surface"], "seed": s["seed"],
               "stable": s["min_stable_centre_distance_m"]}
        for tol, lvl in tolerance_sensitivity(s, tols_m).items():
            row[f"tol_{tol:g}"] = centre[lvl] if math.isfinite(lvl) else float("nan")
        out.append(row)
    return out


def sensitivity_table(rows: Sequence[dict], controllers: Sequence[str], tols_m: Sequence[float],
                      digits: int = 3) -> str:
    """Markdown: per controller and surface, the centre distance under the primary rule and
    under the secondary rule at each tolerance (mean ± 95 % CI over seeds)."""
    head = ["controller", "surface", "stable hover", *(f"within {t * 100:g} cm" for t in tols_m)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = ["stable", *(f"tol_{t:g}" for t in tols_m)]
    for ctrl in controllers:
        for surf in HOVER_SURFACES:
            sel = [r for r in rows if r["controller"] == ctrl and r["surface"] == surf]
            if not sel:
                continue
            cells = []
            for k in keys:
                arr = np.asarray([r[k] for r in sel], dtype=float)
                mean, half = mean_ci95(arr)
                cells.append(_fmt_num({"mean": mean, "ci95": half, "n": int(np.isfinite(arr).sum()),
                                       "n_total": len(sel)}, digits))
            lines.append("| " + " | ".join([ctrl, surf, *cells]) + " |")
    return "\n".join(lines)


def _plain(value):
    """JSON-safe scalar (NaN -> None)."""
    if isinstance(value, float | np.floating):
        return None if not math.isfinite(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def write_csv(rows: Sequence[dict], path: Path) -> None:
    """One line per Case I/III episode and per Case II search; union of the fields."""
    fields: list[str] = []
    for r in rows:
        fields.extend(k for k in r if k not in fields)
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: _plain(v) for k, v in r.items()})
    os.replace(tmp, path)  # atomic: readers never see a half-written file


def write_json(obj, path: Path) -> None:
    def default(o):
        return _plain(o) if not isinstance(o, np.ndarray) else [_plain(x) for x in o.tolist()]

    def clean(o):
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, list | tuple):
            return [clean(v) for v in o]
        return _plain(o)

    tmp = Path(path).with_name(Path(path).name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(clean(obj), f, indent=1, default=default)
    os.replace(tmp, path)
