"""The learning-curve figure of a run: evaluation return and cost against env steps."""

from __future__ import annotations

from pathlib import Path

from tunnelflight.train import run_dir as rd


def learning_curve(run_dir: str | Path, title: str | None = None) -> Path:
    """Draw ``learning_curve.png`` from ``rollouts.json`` and ``evaluations.json``.

    :return: path of the written PNG.
    """
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    evals = rd.read_json(run_dir / rd.EVALUATIONS, "evaluations") if (run_dir / rd.EVALUATIONS).is_file() else []
    rolls = rd.read_json(run_dir / rd.ROLLOUTS, "rollouts") if (run_dir / rd.ROLLOUTS).is_file() else []
    fig, (ax_r, ax_c) = plt.subplots(1, 2, figsize=(10, 3.6))
    if rolls:
        ax_r.plot([r["num_timesteps"] for r in rolls], [r["ep_rew_mean"] for r in rolls],
                  color="0.6", lw=1, label="training episodes (mean of last 100)")
        if any("ep_cost_mean" in r for r in rolls):
            pts = [(r["num_timesteps"], r["ep_cost_mean"]) for r in rolls if "ep_cost_mean" in r]
            ax_c.plot(*zip(*pts, strict=True), color="0.6", lw=1, label="training episodes")
    if evals:
        t = [e["num_timesteps"] for e in evals]
        ax_r.errorbar(t, [e["mean_return"] for e in evals], yerr=[e["std_return"] for e in evals],
                      fmt="o-", color="C0", ms=3, capsize=2, label="evaluation (deterministic)")
        pts = [(e["num_timesteps"], e["mean_cost"]) for e in evals if e["mean_cost"] is not None]
        if pts:
            ax_c.plot(*zip(*pts, strict=True), "o-", color="C3", ms=3, label="evaluation")
    ax_r.set_xlabel("env steps")
    ax_r.set_ylabel("episode return")
    ax_c.set_xlabel("env steps")
    ax_c.set_ylabel("episode cost (unsafe steps)")
    for ax in (ax_r, ax_c):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(title or run_dir.name, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    out = run_dir / rd.CURVE
    rd.atomic_write_bytes(out, buf.getvalue())
    return out

