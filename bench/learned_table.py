"""The learned rows of docs/results.md: every trained variant over its 5 training seeds,
aggregated by ``python -m eval.aggregate`` (IQM and 95 % stratified-bootstrap CI over
training seeds x evaluation seeds), and one table of them.

    python bench/learned_table.py [--runs runs/v2 [runs/v4 ...]] [--seeds 20] [--out results/learned]
    python bench/learned_table.py --table-only      # rebuild the table from the CSVs

Rows per task: ``ROWS`` below (label, sweep folder suffix, shield at deployment); a row's
sweep is the folder ``{task}_{suffix}`` in the first ``--runs`` folder that has it (the
sweeps' commands are in docs/training.md and docs/results.md). Each row's CSVs
go to ``--out/<label>/``; the table to ``--out/table.md``, printed too; the figure
``--out/learned_rows.png`` (learning curves per row, median and range over the training
seeds; the aggregate's T_e and intervention rate with their CIs).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROWS = (  # (label, sweep folder suffix, shield at deployment)
    ("ppo", "ppo", False),
    ("ppo+shield", "ppo", True),
    ("ppo_shield (sampled)", "shield_sampled", False),
    ("ppo_shield (applied)", "shield_applied", False),
    ("ppo_lag", "ppo_lag_crash", False),
    ("ppo_shield (sampled, penalty 5)", "shield_penalty5", False),  # Case I only
    ("ppo_shield (sampled, penalty 0.1)", "shield_penalty0_1", False),  # Case III only
    ("ppo_shield (sampled, scaled penalty 5)", "shield_scale5", False),  # Case I only
    ("ppo_shield (sampled, scaled penalty 20)", "shield_scale20", False),  # Case III only
    ("ppo_shield (sampled, scaled penalty 50)", "shield_scale50", False),  # Case III only
    ("ppo_shield (sampled, scaled penalty 50, 2M steps)", "shield_scale50_2m", False),  # Case III, runs/v4
    ("ppo_shield (sampled, scaled penalty 5, present shield)", "shield_scale5_v4", False),  # Case I, runs/v4
    ("ppo_shield (sampled, scaled penalty 20, present shield)", "shield_scale20_v4", False),  # Case I, runs/v4
    ("ppo_shield (sampled, scaled penalty 100)", "shield_scale100", False),  # Case III, runs/v5
    ("ppo_shield (sampled, scaled penalty 200)", "shield_scale200", False),  # Case III, runs/v5
    ("ppo_shield (sampled, scaled penalty 100, tracking shaping 1)", "shield_scale100_shape1", False),  # III, v6
    ("ppo_shield (sampled, scaled penalty 100, along-tunnel shaping 1)", "shield_scale100_shapex1", False),  # v6
    ("ppo_shield (sampled, scaled penalty 100, along-tunnel + yaw shaping 1)", "shield_scale100_shapexyaw1",
     False),  # Case III, runs/v6
    ("ppo_shield (sampled, scaled penalty 200, along-tunnel + yaw shaping 1)", "shield_scale200_shapexyaw1",
     False),  # Case III, runs/v6
    ("ppo_shield (sampled, scaled penalty 400, along-tunnel + yaw shaping 1)", "shield_scale400_shapexyaw1",
     False),  # Case III, runs/v6
    ("ppo_shield (sampled, scaled penalty 300, along-tunnel + yaw shaping 1)", "shield_scale300_shapexyaw1",
     False),  # Case III, runs/v7
    ("ppo_shield (sampled, scaled penalty 5 ramped over half the steps)", "shield_scale5_ramp05", False),  # I, v7
    ("ppo_shield (sampled, scaled penalty 20 ramped over half the steps)", "shield_scale20_ramp05", False),  # I, v7
    ("ppo_shield (sampled, scaled penalty 200 ramped over half the steps, along-tunnel + yaw shaping 1)",
     "shield_scale200_shapexyaw1_ramp05", False),  # Case III, runs/v7
    ("ppo_shield (sampled, scaled penalty 200, along-tunnel + yaw shaping 1, yaw command 0)",
     "shield_scale200_shapexyaw1_yaw0", False),  # Case III, runs/v8
    ("ppo_shield (sampled, scaled penalty 5 ramped over half the steps, yaw command 0)", "shield_scale5_ramp05_yaw0",
     False),  # Case I, runs/v8
)
TASKS = {"bounding": "case1", "proximity": "case3"}
CASE_NAMES = {"case1": "Case I", "case3": "Case III"}
COLUMNS = {  # field -> header
    "case1": (("maintain_boundary", "maintain boundary"), ("tracking_error_projected_rms_m", "T_e projected (m)"),
              ("tracking_error_rms_m", "T_e raw (m)"), ("cost_rate", "cost rate"),
              ("intervention_rate", "interventions"), ("steps", "steps flown")),
    "case3": (("collision", "collision"), ("tracking_error_rms_m", "T_e (m)"), ("min_clearance_m", "min clearance (m)"),
              ("cost_rate", "cost rate"), ("intervention_rate", "interventions"), ("steps", "steps flown")),
}


def _slug(label: str, task: str) -> str:
    return f"{task}_" + label.replace("+", "_plus_").replace(", ", "_").replace(" ", "_").replace("(", "").replace(")", "")


def _sweep(runs: list[Path], task: str, suffix: str) -> Path | None:
    """The first of the ``runs`` folders holding the row's sweep."""
    return next((r / f"{task}_{suffix}" for r in runs if (r / f"{task}_{suffix}").is_dir()), None)


def run_rows(runs: list[Path], out: Path, seeds: int, workers: int | None, only: list[str] | None) -> None:
    for task in TASKS:
        for label, suffix, shield in ROWS:
            if only and _slug(label, task) not in only:
                continue
            sweep = _sweep(runs, task, suffix)
            if sweep is None:
                if not only:
                    print(f"skipped {label} ({task}): no {task}_{suffix} under {', '.join(map(str, runs))}",
                          file=sys.stderr)
                continue
            cmd = [sys.executable, "-m", "tunnelflight.eval.aggregate", str(sweep), "--label", label,
                   "--seeds", str(seeds), "--out", str(out / _slug(label, task))]
            if shield:
                cmd.append("--shield")
            if workers:
                cmd += ["--workers", str(workers)]
            print("$", " ".join(cmd[1:]), file=sys.stderr, flush=True)
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def _cell(row: dict | None) -> str:
    if row is None:
        return ""
    vals = [float(row[k]) for k in ("iqm", "ci95_low", "ci95_high")]
    fmt = "{:.0f}" if max(abs(v) for v in vals) >= 100 else "{:.3g}"
    return "{} [{}, {}]".format(*(fmt.format(v) for v in vals))


def median_seed(episodes: list[dict]) -> int:
    """The training seed whose mean return over the evaluation seeds is the median of the
    seeds' (the lower middle for an even count): the one docs/training.md ships."""
    by_seed: dict[int, list[float]] = {}
    for r in episodes:
        by_seed.setdefault(int(r["train_seed"]), []).append(float(r["return"]))
    means = {k: sum(v) / len(v) for k, v in sorted(by_seed.items())}
    order = sorted(means, key=lambda k: (means[k], k))
    return order[(len(order) - 1) // 2]


def table(out: Path) -> str:
    lines = []
    for task, case in TASKS.items():
        cols = COLUMNS[case]
        lines += [f"**{CASE_NAMES[case]}** ({task})", "",
                  "| row | " + " | ".join(h for _, h in cols) + " | violating episodes | train x eval seeds | median seed |",
                  "|---|" + "---|" * (len(cols) + 3)]
        for label, _, _ in ROWS:
            folder = out / _slug(label, task)
            if not (folder / "learned_aggregate.csv").is_file():
                continue
            with open(folder / "learned_aggregate.csv") as f:
                agg = {r["field"]: r for r in csv.DictReader(f)}
            with open(folder / "learned_episodes.csv") as f:
                eps = list(csv.DictReader(f))
            bad_key = "maintain_boundary" if case == "case1" else "collision"
            bad = sum((r[bad_key] == "False") if case == "case1" else (r[bad_key] == "True") for r in eps)
            any_row = next(iter(agg.values()))
            lines.append(f"| {label} | " + " | ".join(_cell(agg.get(f)) for f, _ in cols)
                         + f" | {bad}/{len(eps)} | {any_row['n_train_seeds']} x {any_row['n_eval_seeds']} "
                         f"| {median_seed(eps)} |")
        lines.append("")
    return "\n".join(lines)


def _curves(runs: list[Path], task: str, suffix: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(steps, returns (seeds x evaluations)) of a sweep's periodic evaluations."""
    sweep = _sweep(runs, task, suffix)
    per_seed = []
    for seed_dir in sorted(sweep.glob("seed_*")) if sweep else []:
        f = seed_dir / "evaluations.json"
        if f.is_file():
            per_seed.append([(e["num_timesteps"], e["mean_return"]) for e in json.loads(f.read_text())])
    if not per_seed:
        return None
    n = min(len(p) for p in per_seed)
    steps = np.array([p[0] for p in per_seed[0][:n]])
    return steps, np.array([[r for _, r in p[:n]] for p in per_seed])


def _short(label: str) -> str:
    """A row's label without the shared "ppo_shield (sampled, ...)" wrapper, for the figure."""
    prefix = "ppo_shield (sampled, "
    return label[len(prefix):-1] if label.startswith(prefix) else label


def figure(runs: list[Path], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(16, 9), gridspec_kw={"width_ratios": [1.4, 1, 1]})
    for row, (task, case) in enumerate(TASKS.items()):
        te = "tracking_error_projected_rms_m" if case == "case1" else "tracking_error_rms_m"
        labels, te_cells, iv_cells = [], [], []
        for label, suffix, shield in ROWS:
            curves = None if shield else _curves(runs, task, suffix)
            if curves is not None:
                steps, ret = curves
                line, = axes[row, 0].plot(steps / 1e3, np.median(ret, axis=0), label=_short(label))
                axes[row, 0].fill_between(steps / 1e3, ret.min(axis=0), ret.max(axis=0), color=line.get_color(),
                                          alpha=0.15)
            agg_file = out / _slug(label, task) / "learned_aggregate.csv"
            if agg_file.is_file():
                with open(agg_file) as f:
                    agg = {r["field"]: r for r in csv.DictReader(f)}
                labels.append(_short(label))
                te_cells.append([float(agg[te][k]) for k in ("iqm", "ci95_low", "ci95_high")])
                iv = agg.get("intervention_rate")
                iv_cells.append([float(iv[k]) for k in ("iqm", "ci95_low", "ci95_high")] if iv else [np.nan] * 3)
        axes[row, 0].set(title=f"{task}: evaluations while training",
                         xlabel="env steps (k)", ylabel="return (3 episodes)")
        axes[row, 0].legend(fontsize=6, loc="lower right")
        y = np.arange(len(labels))
        for col, cells, name in ((1, te_cells, "T_e projected (m)" if case == "case1" else "T_e (m)"),
                                 (2, iv_cells, "shield intervention rate")):
            c = np.array(cells, dtype=float).reshape(-1, 3)
            ok = ~np.isnan(c[:, 0])
            axes[row, col].errorbar(c[ok, 0], y[ok], xerr=[c[ok, 0] - c[ok, 1], c[ok, 2] - c[ok, 0]], fmt="o")
            axes[row, col].set_yticks(y, labels, fontsize=8)
            axes[row, col].set(title=f"{task}: IQM, 95 % CI", xlabel=name)
            if col == 2:
                axes[row, col].set_xlim(-0.02, 1.02)
                axes[row, col].axvline(0.2, color="grey", ls="--", lw=0.8)  # the learned rows' goal: below 20 %
            if col == 1 and case == "case3":
                axes[row, col].set_xscale("log")
    fig.tight_layout()
    path = out / "learned_rows.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, nargs="+", default=[Path("runs/v2")],
                    help="folders holding the sweeps (a row's sweep: the first that has it)")
    ap.add_argument("--out", type=Path, default=Path("results/learned"))
    ap.add_argument("--seeds", type=int, default=20, help="evaluation seeds per training seed")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--only", nargs="+", default=None, metavar="ROW",
                    help="aggregate only these rows (folder names under --out, e.g. bounding_ppo)")
    args = ap.parse_args()
    if not args.table_only:
        run_rows(args.runs, args.out, args.seeds, args.workers, args.only)
    text = table(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(text + "\n")
    print(text)
    print(f"figure: {figure(args.runs, args.out)}")


if __name__ == "__main__":
    main()
