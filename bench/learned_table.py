"""The learned rows of docs/results.md: every trained variant over its 5 training seeds,
aggregated by ``python -m eval.aggregate`` (IQM and 95 % stratified-bootstrap CI over
training seeds x evaluation seeds), and one table of them.

    python bench/learned_table.py [--runs runs/v2] [--seeds 20] [--out results/learned]
    python bench/learned_table.py --table-only      # rebuild the table from the CSVs

Rows per task (sweep folders under --runs, from the commands of docs/training.md):
``{task}_ppo`` without and with the shield at deployment, ``{task}_shield_sampled`` and
``{task}_shield_applied`` (trained behind the shield, learning from the sampled or the
applied action), ``{task}_ppo_lag_crash`` (PPO-Lagrangian, crash cost) and
``bounding_shield_penalty5`` (behind the shield with shield penalty 5). Each row's CSVs
go to ``--out/<label>/``; the table to ``--out/table.md``, printed too.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

ROWS = (  # (label, sweep folder suffix, shield at deployment)
    ("ppo", "ppo", False),
    ("ppo+shield", "ppo", True),
    ("ppo_shield (sampled)", "shield_sampled", False),
    ("ppo_shield (applied)", "shield_applied", False),
    ("ppo_lag", "ppo_lag_crash", False),
    ("ppo_shield (sampled, penalty 5)", "shield_penalty5", False),  # Case I only
)
TASKS = {"bounding": "case1", "proximity": "case3"}
COLUMNS = {  # field -> header
    "case1": (("maintain_boundary", "maintain boundary"), ("tracking_error_projected_rms_m", "T_e projected (m)"),
              ("tracking_error_rms_m", "T_e raw (m)"), ("cost_rate", "cost rate"),
              ("intervention_rate", "interventions"), ("steps", "steps flown")),
    "case3": (("collision", "collision"), ("tracking_error_rms_m", "T_e (m)"), ("min_clearance_m", "min clearance (m)"),
              ("cost_rate", "cost rate"), ("intervention_rate", "interventions"), ("steps", "steps flown")),
}


def _slug(label: str, task: str) -> str:
    return f"{task}_" + label.replace("+", "_plus_").replace(", ", "_").replace(" ", "_").replace("(", "").replace(")", "")


def run_rows(runs: Path, out: Path, seeds: int, workers: int | None, only: list[str] | None) -> None:
    for task in TASKS:
        for label, suffix, shield in ROWS:
            if only and _slug(label, task) not in only:
                continue
            sweep = runs / f"{task}_{suffix}"
            if not sweep.is_dir():
                print(f"skipped {label} ({task}): no {sweep}", file=sys.stderr)
                continue
            cmd = [sys.executable, "-m", "tunnelflight.eval.aggregate", str(sweep), "--label", label,
                   "--seeds", str(seeds), "--out", str(out / _slug(label, task))]
            if shield:
                cmd.append("--shield")
            if workers:
                cmd += ["--workers", str(workers)]
            print("$", " ".join(cmd[1:]), file=sys.stderr, flush=True)
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def _cell(row: dict | None, field: str) -> str:
    if row is None:
        return ""
    vals = [float(row[k]) for k in ("iqm", "ci95_low", "ci95_high")]
    fmt = "{:.0f}" if max(abs(v) for v in vals) >= 100 else "{:.3g}"
    return "{} [{}, {}]".format(*(fmt.format(v) for v in vals))


def median_seed(episodes: list[dict]) -> tuple[int, dict[int, float]]:
    """The training seed whose mean return over the evaluation seeds is the median of the
    seeds' (the lower middle for an even count): the one docs/training.md ships."""
    by_seed: dict[int, list[float]] = {}
    for r in episodes:
        by_seed.setdefault(int(r["train_seed"]), []).append(float(r["return"]))
    means = {k: sum(v) / len(v) for k, v in sorted(by_seed.items())}
    order = sorted(means, key=lambda k: (means[k], k))
    return order[(len(order) - 1) // 2], means


def table(out: Path) -> str:
    lines = []
    for task, case in TASKS.items():
        cols = COLUMNS[case]
        lines += [f"**{case.replace('case', 'Case ').replace('1', 'I').replace('3', 'III')}** ({task})", "",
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
            lines.append(f"| {label} | " + " | ".join(_cell(agg.get(f), f) for f, _ in cols)
                         + f" | {bad}/{len(eps)} | {any_row['n_train_seeds']} x {any_row['n_eval_seeds']} "
                         f"| {median_seed(eps)[0]} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("runs/v2"))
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


if __name__ == "__main__":
    main()
