"""Aggregate per-episode summaries over seeds and write the Markdown table, CSV and JSON.

Numbers are "mean ± half-width of the 95 % confidence interval" over seeds (Student t;
``eval.metrics.mean_ci95``). Booleans (maintain boundary, collision) are reported as
the share of seeds, e.g. ``yes 10/10``. The paper's Table III values sit in their own
columns on the right of the same row.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from eval.metrics import mean_ci95
from eval.paper import PAPER_CONTROLLERS, TABLE_III

# (case, row label, summary field, kind, paper key). kind: "num", "yes" (share of True).
ROWS: tuple[tuple[str, str, str, str, tuple[str, str] | None], ...] = (
    ("case1", "maintain boundary", "maintain_boundary", "yes", ("bounding", "maintain_boundary")),
    ("case1", "largest excursion (m)", "largest_excursion_m", "num", None),
    ("case1", "T_e (m)", "tracking_error_rms_m", "num", ("bounding", "tracking_error_rms_m")),
    ("case1", "c_e", "control_effort", "num", ("bounding", "control_effort")),
    ("case1", "c_s", "control_smoothness", "num", ("bounding", "control_smoothness")),
    ("case1", "steps flown (of episode)", "steps", "num", None),
    ("case1", "cost rate", "cost_rate", "num", None),
    ("case1", "solve time median (ms)", "solve_time_median_ms", "num", None),
    ("case1", "MPC fallback rate", "fallback_rate", "num", None),
    ("case1", "shield intervention rate", "intervention_rate", "num", None),
    ("case2", "ground (m)", "min_safe_distance_ground_m", "num", ("hover", "min_safe_distance_ground_m")),
    ("case2", "ceiling (m)", "min_safe_distance_ceiling_m", "num", ("hover", "min_safe_distance_ceiling_m")),
    ("case2", "sidewall (m)", "min_safe_distance_sidewall_m", "num", ("hover", "min_safe_distance_sidewall_m")),
    ("case3", "collision", "collision", "yes", ("proximity", "collision")),
    ("case3", "T_e (m)", "tracking_error_rms_m", "num", ("proximity", "tracking_error_rms_m")),
    ("case3", "c_e", "control_effort", "num", ("proximity", "control_effort")),
    ("case3", "c_s", "control_smoothness", "num", ("proximity", "control_smoothness")),
    ("case3", "steps flown (of episode)", "steps", "num", None),
    ("case3", "min clearance (m)", "min_clearance_m", "num", None),
    ("case3", "cost rate", "cost_rate", "num", None),
    ("case3", "solve time median (ms)", "solve_time_median_ms", "num", None),
    ("case3", "MPC fallback rate", "fallback_rate", "num", None),
    ("case3", "shield intervention rate", "intervention_rate", "num", None),
)
DIGITS = {"steps": 0, "solve_time_median_ms": 2}  # else the table's default
CASE_TITLE = {"case1": "Case I", "case2": "Case II", "case3": "Case III"}
PAPER_TITLE = {"naive_mpc": "Naive MPC", "mpc_hc": "MPC-HC", "mpc_cbf": "MPC-CBF"}


def summaries(results: Sequence[dict]) -> list[dict]:
    """The per-job summaries (one per Case I/III episode, one per Case II search)."""
    return [r["summary"] for r in results]


def _values(rows: Sequence[dict], case: str, controller: str, field: str) -> list:
    if case == "case2":
        surface = field[len("min_safe_distance_"):-len("_m")]
        return [r["min_safe_distance_m"] for r in rows if r["case"] == "case2"
                and r["controller"] == controller and r["surface"] == surface]
    return [r[field] for r in rows if r["case"] == case and r["controller"] == controller]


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
            else:
                arr = np.asarray(vals, dtype=float)
                mean, half = mean_ci95(arr)
                out.setdefault((case, field), {})[ctrl] = {
                    "mean": mean, "ci95": half, "n": int(np.isfinite(arr).sum()), "n_total": len(vals)}
    return out


def _fmt_num(cell: dict, digits: int) -> str:
    if cell["n"] == 0 or not math.isfinite(cell["mean"]):
        return "n/a"
    text = f"{cell['mean']:.{digits}f}"
    if math.isfinite(cell["ci95"]):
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


def markdown_table(agg: dict, controllers: Sequence[str], digits: int = 3) -> str:
    """Table III beside the paper's: our mean ± 95 % CI per controller, then the paper."""
    head = ["task", "metric", *controllers, *(f"paper {PAPER_TITLE[c]}" for c in PAPER_CONTROLLERS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for case, label, field, kind, paper_key in ROWS:
        cells = agg.get((case, field))
        if not cells:
            continue
        if field in ("intervention_rate", "fallback_rate") and not any(
            math.isfinite(c.get("mean", float("nan"))) for c in cells.values()
        ):
            continue
        ours = []
        for ctrl in controllers:
            cell = cells.get(ctrl)
            if cell is None:
                ours.append("")
            elif kind == "yes":
                ours.append(_fmt_yes(cell, field))
            else:
                ours.append(_fmt_num(cell, DIGITS.get(field, digits)))
        paper = [_fmt_paper(TABLE_III[paper_key][c]) if paper_key else "" for c in PAPER_CONTROLLERS]
        lines.append("| " + " | ".join([CASE_TITLE[case], label, *ours, *paper]) + " |")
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
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: _plain(v) for k, v in r.items()})


def write_json(obj, path: Path) -> None:
    def default(o):
        return _plain(o) if not isinstance(o, np.ndarray) else [_plain(x) for x in o.tolist()]

    def clean(o):
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, list | tuple):
            return [clean(v) for v in o]
        return _plain(o)

    with open(path, "w") as f:
        json.dump(clean(obj), f, indent=1, default=default)
