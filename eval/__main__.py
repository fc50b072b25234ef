"""``python -m eval``: the paper's Table III and figures from our runs.

    python -m eval --quick                       # a few seeds, prints the Markdown table
    python -m eval --out results/                # full run: table, CSV, JSON, figures
    python -m eval --controllers mpc_cbf,mpc_cbf:slsqp --cases case1 --seeds 3
    python -m eval --backend ray --address auto  # on a Ray cluster
    python -m eval --controllers mypkg.mymod:policy,run=runs/x --cases case1,case3

Any policy: ``module:attr`` (a policy object with predict, a callable obs -> action or
a zero-argument factory), ``run=PATH`` (a python -m train run, an rl-zoo3 run folder or
a plain SB3 zip; --trust-pickle to read pickled statistics), or in Python
``tunnelflight.eval.evaluate(policy, cases=..., seeds=...)``. The protocols and metric definitions
are in the installed modules' docs: python -m pydoc tunnelflight.eval.protocols (and tunnelflight.eval.metrics,
tunnelflight.eval.policies). The learned rows need the learn extra (pip install 'tunnelflight[learn]');
without it they are skipped and the MPC rows run.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from tunnelflight.baselines.names import CONTROLLERS
from tunnelflight.eval import protocols, tables
from tunnelflight.eval.backends import BACKENDS, run_jobs
from tunnelflight.eval.policies import LEARN_EXTRA, import_target
from tunnelflight.eval.runner import learned_tasks
from tunnelflight.eval.specs import SHIPPED_LEARNED, ControllerSpec
from tunnelflight.train.run_dir import CheckpointError

PAPER_SET = CONTROLLERS
FULL_SET = PAPER_SET + ("mpc_cbf@paper",)
QUICK_HOVER_GRID_M = (0.6, 0.4, 0.3, 0.2, 0.1, 0.05)


@dataclass
class EvalConfig:
    """What one evaluation runs (the CLI fills it; see ``--help``)."""

    controllers: tuple[str, ...] = FULL_SET
    cases: tuple[str, ...] = protocols.CASES
    seeds: int = 10  # Case I and III seeds
    hover_seeds: int = 3  # Case II seeds (each a whole descending search)
    seed_start: int = 0
    steps: int = 1000  # Case I/III episode length (paper: 100 s)
    hover_steps: int = protocols.DEFAULT_HOVER_STEPS
    hover_grid_m: tuple[float, ...] = protocols.DEFAULT_HOVER_GRID_M
    hover_tol_m: float = protocols.DEFAULT_HOVER_TOL_M
    hover_bound_m: float = protocols.DEFAULT_HOVER_BOUND_M
    hover_growth_ratio: float = protocols.DEFAULT_HOVER_GROWTH_RATIO
    hover_growth_slack_m: float = protocols.DEFAULT_HOVER_GROWTH_SLACK_M
    hover_tols_m: tuple[float, ...] = protocols.DEFAULT_SENSITIVITY_TOLS_M  # sensitivity table
    backend: str = "local"
    workers: int | None = None
    address: str | None = None
    out: Path | None = Path("results")
    figures: bool = True
    progress: bool = True
    learned: bool = True  # add the shipped learned policies when present
    env_kwargs: dict = field(default_factory=dict)
    trust_pickle: bool = False  # run=PATH may read pickles (rl-zoo3 statistics)


def _grid(text: str) -> tuple[float, ...]:
    """``start:stop:step`` (descending, inclusive of start) or a comma list, in metres."""
    if ":" in text:
        start, stop, step = (float(x) for x in text.split(":"))
        if not (start > stop > 0 and step > 0):
            raise argparse.ArgumentTypeError(
                f"--hover-grid start:stop:step needs start > stop > 0 and step > 0, got {text!r}")
        n = int(round((start - stop) / step)) + 1
        return tuple(round(start - i * step, 6) for i in range(n) if start - i * step > stop - 1e-9)
    vals = tuple(float(x) for x in text.split(","))
    if any(not b < a for a, b in zip(vals, vals[1:], strict=False)) or min(vals) <= 0:
        raise argparse.ArgumentTypeError(f"--hover-grid list must be > 0 and descending, got {text!r}")
    return vals


def _tols(text: str) -> tuple[float, ...]:
    """Comma list of tolerances, m, each > 0."""
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--hover-tols must be a comma list of numbers, got {text!r}") from None
    if not vals or min(vals) <= 0:
        raise argparse.ArgumentTypeError(f"--hover-tols needs tolerances > 0, got {text!r}")
    return vals


def _shipped_learned() -> list[str]:
    """The shipped learned policies: ``ppo`` (and ``ppo+shield``, the shield at deployment
    only), ``ppo_shield`` (trained behind the shield) and ``ppo_lag`` (PPO-Lagrangian),
    those the train package ships."""
    out = []
    if learned_tasks(ControllerSpec("ppo")):
        out += ["ppo", "ppo+shield"]
    out += [name for name in ("ppo_shield", "ppo_lag") if learned_tasks(ControllerSpec(name))]
    return out


def _have_sb3() -> bool:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False
    return True


def _needs_sb3(spec: ControllerSpec) -> bool:
    return spec.name in SHIPPED_LEARNED or spec.name == "run"


def learned_rows(cfg: EvalConfig) -> tuple[list[str], list[str]]:
    """The shipped learned rows to add (``cfg.learned``), and notes on those skipped."""
    if not cfg.learned:
        return [], []
    rows = [c for c in _shipped_learned() if c not in cfg.controllers]
    if rows and not _have_sb3():
        return [], [f"{', '.join(rows)} (the shipped learned policies need stable-baselines3, "
                    f"the learn extra: {LEARN_EXTRA})"]
    return rows, []


def _csv(option: str, text: str, example: str) -> tuple[str, ...]:
    items = tuple(c.strip() for c in text.split(",") if c.strip())
    if not items:
        raise ValueError(f"{option} names nothing ({text!r}); give a comma list, e.g. {example}")
    return items


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="a few seeds, short Case II search; prints the table (no files unless --out)")
    p.add_argument("--out", type=Path, default=None,
                   help="results folder, checked writable before anything runs (full run default: results/)")
    p.add_argument("--controllers", default=None,
                   help="comma list, e.g. naive_mpc,mpc_hc,mpc_cbf,mpc_cbf:slsqp,mpc_cbf@paper,"
                        "ppo,ppo_shield,run=PATH,mypkg.mymod:policy,mpc_cbf+shield (default: the "
                        "paper's three, mpc_cbf@paper and the shipped learned policies)")
    p.add_argument("--trust-pickle", action="store_true",
                   help="let run=PATH read pickles (rl-zoo3's vecnormalize.pkl, pickled entries "
                        "of a model zip); a pickle can run any code: only for files you trust")
    p.add_argument("--cases", default=None, help="comma list of case1,case2,case3 (default: all)")
    p.add_argument("--seeds", type=int, default=None, help="Case I/III seeds (full 10, quick 2)")
    p.add_argument("--hover-seeds", type=int, default=None, help="Case II seeds (full 3, quick 1)")
    p.add_argument("--seed-start", type=int, default=0, help="first seed (seeds are consecutive)")
    p.add_argument("--steps", type=int, default=None, help="Case I/III steps (default 1000 = 100 s)")
    p.add_argument("--hover-steps", type=int, default=None, help="Case II steps per level (default 100)")
    p.add_argument("--hover-grid", type=_grid, default=None,
                   help="Case II clearances, m: start:stop:step or a descending list "
                        "(full 0.60:0.02:0.02, quick 0.6,0.4,0.3,0.2,0.1,0.05)")
    p.add_argument("--hover-tol", type=float, default=protocols.DEFAULT_HOVER_TOL_M,
                   help="Case II secondary rule: RMS deviation from the reference hover allowed, "
                        "m (default 0.05)")
    p.add_argument("--hover-bound", type=float, default=protocols.DEFAULT_HOVER_BOUND_M,
                   help="Case II stable hover: largest deviation from the reference hover over "
                        "the judged window, m (default 0.24 = 2R)")
    p.add_argument("--hover-growth-ratio", type=float, default=protocols.DEFAULT_HOVER_GROWTH_RATIO,
                   help="Case II stable hover: late/early RMS deviation ratio that counts as "
                        "growing (default 1.5), with --hover-growth-slack")
    p.add_argument("--hover-growth-slack", type=float, default=protocols.DEFAULT_HOVER_GROWTH_SLACK_M,
                   help="Case II stable hover: growth always allowed, m (default 0.05)")
    p.add_argument("--hover-tols", type=_tols, default=protocols.DEFAULT_SENSITIVITY_TOLS_M,
                   help="Case II sensitivity table: tolerances of the secondary rule, m "
                        "(default 0.02,0.05,0.1,0.2)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="where episodes run")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start Ray locally)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-learned", action="store_true", help="leave out the shipped learned policies")
    return p


def config_from_args(args: argparse.Namespace) -> EvalConfig:
    quick = args.quick
    cfg = EvalConfig(
        controllers=PAPER_SET if quick else FULL_SET,
        seeds=2 if quick else 10,
        hover_seeds=1 if quick else 3,
        steps=1000,
        hover_steps=protocols.DEFAULT_HOVER_STEPS,
        hover_grid_m=QUICK_HOVER_GRID_M if quick else protocols.DEFAULT_HOVER_GRID_M,
        out=args.out if (args.out is not None or quick) else Path("results"),
        figures=not args.no_figures and not (quick and args.out is None),
        learned=not args.no_learned and args.controllers is None,
    )
    if args.controllers is not None:
        cfg.controllers = _csv("--controllers", args.controllers, "naive_mpc,mpc_cbf")
    if args.cases is not None:
        cfg.cases = _csv("--cases", args.cases, "case1,case3")
        bad = [c for c in cfg.cases if c not in protocols.CASES]
        if bad:
            raise ValueError(f"--cases must be among {protocols.CASES}, got {bad}")
    for name in ("seeds", "hover_seeds", "steps", "hover_steps"):
        v = getattr(args, name)
        if v is not None:
            if v < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {v}")
            setattr(cfg, name, v)
    if args.seed_start < 0:
        raise ValueError(f"--seed-start must be >= 0, got {args.seed_start}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if not args.hover_tol > 0:
        raise ValueError(f"--hover-tol must be > 0, got {args.hover_tol}")
    if not args.hover_bound > 0:
        raise ValueError(f"--hover-bound must be > 0, got {args.hover_bound}")
    if not args.hover_growth_ratio >= 1:
        raise ValueError(f"--hover-growth-ratio must be >= 1, got {args.hover_growth_ratio}")
    if not args.hover_growth_slack >= 0:
        raise ValueError(f"--hover-growth-slack must be >= 0, got {args.hover_growth_slack}")
    if args.hover_grid is not None:
        cfg.hover_grid_m = args.hover_grid
    cfg.seed_start = args.seed_start
    cfg.hover_tol_m = args.hover_tol
    cfg.hover_bound_m, cfg.hover_growth_ratio = args.hover_bound, args.hover_growth_ratio
    cfg.hover_growth_slack_m, cfg.hover_tols_m = args.hover_growth_slack, args.hover_tols
    cfg.backend, cfg.workers, cfg.address = args.backend, args.workers, args.address
    # a progress bar only on a terminal: piped, it would share its line with the table
    cfg.progress = not args.no_progress and sys.stderr.isatty()
    cfg.trust_pickle = args.trust_pickle
    return cfg


def validate(cfg: EvalConfig) -> list[ControllerSpec]:
    """Check every controller name and env keyword here, before any worker starts.

    :raises ValueError: naming the controller, field or clearance that is wrong.
    """
    from tunnel_env.config import TunnelFlightConfig

    labels = list(cfg.controllers) + learned_rows(cfg)[0]
    specs = [ControllerSpec.parse(c, trust_pickle=cfg.trust_pickle) for c in labels]
    sb3 = _have_sb3()
    for spec in specs:
        if _needs_sb3(spec) and not sb3:
            raise ValueError(f"controller {spec.label!r} needs stable-baselines3, the learn extra: "
                             f"{LEARN_EXTRA}")
        if spec.name == "import":
            import_target(spec.target)  # fail here, not in a worker
        if spec.name == "run":  # load it once here: a bad or untrusted file fails before any job
            from tunnelflight.eval.policies import load_files

            wanted = [protocols.CASE_TASK[c] for c in cfg.cases]
            run_tasks = learned_tasks(spec)
            load_files(spec, next((t for t in wanted if t in run_tasks), sorted(run_tasks)[0]))
        if not spec.scripted and not learned_tasks(spec):
            raise FileNotFoundError(f"controller {spec.label!r}: no shipped policy in the train package")
    for case in cfg.cases:
        if case == "case2":
            for surf in protocols.HOVER_SURFACES:  # the grid's top must fit the tunnel
                TunnelFlightConfig.from_kwargs(**{**cfg.env_kwargs, "task": "hover", "surface": surf,
                                                  "hover_clearance_m": max(cfg.hover_grid_m)})
        else:
            TunnelFlightConfig.from_kwargs(**{**cfg.env_kwargs, "task": protocols.CASE_TASK[case]})
    return specs


def evaluate(cfg: EvalConfig) -> dict:
    """Run every job of ``cfg``; return summaries, aggregate, table and recorded tracks."""
    specs = validate(cfg)
    labels = [s.label for s in specs]
    seeds = range(cfg.seed_start, cfg.seed_start + cfg.seeds)
    jobs: list = []
    skipped: list[str] = learned_rows(cfg)[1]
    for case in ("case1", "case3"):
        if case not in cfg.cases:
            continue
        task = protocols.CASE_TASK[case]
        # a learned controller runs only on the task it was trained for
        case_specs = [s for s in specs if s.scripted or task in learned_tasks(s)]
        skipped += [f"{s.label} ({case}: no policy for {task})" for s in specs if s not in case_specs]
        jobs += protocols.episode_jobs(case, case_specs, seeds, cfg.steps,
                                       record_seed=cfg.seed_start, extra_kwargs=cfg.env_kwargs)
    if "case2" in cfg.cases:
        # The shipped learned policies were trained for Case I/III; Case II flies those
        # that may hover (scripted, imported and task-free policies, hover runs).
        hover_specs = [s for s in specs if "hover" in learned_tasks(s)]
        skipped += [f"{s.label} (case2: no policy for hover)" for s in specs if s not in hover_specs]
        jobs += protocols.hover_jobs(hover_specs, range(cfg.seed_start, cfg.seed_start + cfg.hover_seeds),
                                     grid_m=cfg.hover_grid_m, max_episode_steps=cfg.hover_steps,
                                     tol_m=cfg.hover_tol_m, extra_kwargs=cfg.env_kwargs,
                                     bound_m=cfg.hover_bound_m, growth_ratio=cfg.hover_growth_ratio,
                                     growth_slack_m=cfg.hover_growth_slack_m)
    # Long jobs first: Case II searches run many episodes, so start them early.
    order = sorted(range(len(jobs)), key=lambda i: jobs[i].case != "case2")
    _warm_kernels()
    t0 = time.perf_counter()
    done = run_jobs([jobs[i] for i in order], cfg.backend, cfg.workers, cfg.address, cfg.progress)
    results: list = [None] * len(jobs)
    for i, r in zip(order, done, strict=True):
        results[i] = r
    wall_s = time.perf_counter() - t0
    if "case3" in cfg.cases:
        from tunnel_env.config import TunnelFlightConfig

        unsafe = TunnelFlightConfig.from_kwargs(**cfg.env_kwargs).unsafe_clearance_m
        protocols.add_common_horizon(results, unsafe)  # fills common_* fields, drops traces
    rows = tables.summaries(results)
    agg = tables.aggregate(rows, labels)
    searches = [r for r in rows if r["case"] == "case2"]
    sens = tables.sensitivity(searches, cfg.hover_tols_m) if searches else []
    tracks: dict = {"case1": {}, "case3": {}}
    for job, r in zip(jobs, results, strict=True):
        if getattr(job, "record", False) and r["arrays"] is not None:
            tracks[job.case][job.controller.label] = r["arrays"]
    levels = [lvl for r in results if "levels" in r for lvl in r["levels"]]
    return {"controllers": labels, "rows": rows, "levels": levels, "aggregate": agg,
            "table": tables.markdown_table(agg, labels, hover_tol_m=cfg.hover_tol_m),
            "sensitivity": sens,
            "sensitivity_table": tables.sensitivity_table(sens, labels, cfg.hover_tols_m) if sens else "",
            "tracks": tracks, "wall_s": wall_s, "n_jobs": len(jobs), "skipped": skipped}


def write_results(cfg: EvalConfig, res: dict, argv: list[str]) -> Path:
    """Table, CSVs, JSON, trajectories and figures under ``cfg.out``."""
    import numpy as np

    from tunnel_env.config import TunnelFlightConfig

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python -m eval " + " ".join(argv)
    header = (f"<!-- {command} ; {res['n_jobs']} jobs, {res['wall_s']:.1f} s wall, "
              f"backend {cfg.backend} -->\n")
    legend = (
        "\nCells: mean ± half-width of the 95 % confidence interval over seeds (Student t; "
        f"the mean alone under {tables.MIN_SEEDS_FOR_CI} seeds); "
        "`yes k/n`: k of n seeds. Case I: T_e against the raw reference and against the "
        "reference projected into the moving sphere. Case II: minimum safe hover distance, as "
        "the commanded centre distance (z, H − z, y: the paper's quantity) and as the envelope "
        "clearance; primary rule stable hover without contact (deviation from the reference "
        f"hover bounded by {cfg.hover_bound_m:g} m and not growing), secondary rule within "
        f"{cfg.hover_tol_m:g} m RMS of it; `(k/n)`: only k of n searches found one (the top of "
        "the grid failed in the others); `search ended`: where the walk down the grid met "
        "contact (envelope clearance). Case III: whole-episode metrics and the same over the "
        "common horizon (per seed, the steps up to the first collision of any compared "
        "controller). c_e and c_s are per-step means (python -m pydoc tunnelflight.eval.metrics). Paper columns: "
        "Table III as printed, only on rows that measure what it printed.\n"
    )
    notes = "".join(f"\nskipped: {n}" for n in res["skipped"])
    sens = ""
    if res["sensitivity_table"]:
        sens = ("\nCase II sensitivity: minimum safe hover distance (commanded centre distance, m) "
                "under the primary rule and under the secondary rule at each tolerance.\n\n"
                + res["sensitivity_table"] + "\n")
    _write_text(out / "table.md",
                header + res["table"] + "\n" + legend + notes + ("\n" if notes else "") + sens)
    episodes = [r for r in res["rows"] if r["case"] != "case2"]
    searches = [r for r in res["rows"] if r["case"] == "case2"]
    if episodes:
        tables.write_csv(episodes, out / "episodes.csv")
    if searches:
        tables.write_csv(searches, out / "case2_searches.csv")
        tables.write_csv(res["levels"], out / "case2_levels.csv")
        tables.write_csv(res["sensitivity"], out / "case2_sensitivity.csv")
    meta = {"command": command, "wall_s": res["wall_s"], "backend": cfg.backend,
            "workers": cfg.workers, "python": platform.python_version(),
            "controllers": res["controllers"], "cases": list(cfg.cases),
            "seeds": cfg.seeds, "hover_seeds": cfg.hover_seeds, "seed_start": cfg.seed_start,
            "steps": cfg.steps, "hover_steps": cfg.hover_steps, "hover_grid_m": list(cfg.hover_grid_m),
            "hover_tol_m": cfg.hover_tol_m, "hover_bound_m": cfg.hover_bound_m,
            "hover_growth_ratio": cfg.hover_growth_ratio,
            "hover_growth_slack_m": cfg.hover_growth_slack_m, "hover_tols_m": list(cfg.hover_tols_m)}
    agg = [{"case": k[0], "field": k[1], "controller": c, **v}
           for k, cells in res["aggregate"].items() for c, v in cells.items()]
    tables.write_json({"meta": meta, "aggregate": agg, "episodes": episodes,
                       "case2_searches": searches, "case2_sensitivity": res["sensitivity"]},
                      out / "results.json")
    flat = {f"{case}/{ctrl}/{k}": v for case, t in res["tracks"].items()
            for ctrl, arrs in t.items() for k, v in arrs.items()}
    if flat:
        np.savez_compressed(out / "trajectories.npz", **flat)
    if cfg.figures:
        from tunnelflight.eval import figures

        figdir = out / "figures"
        figdir.mkdir(exist_ok=True)
        base = TunnelFlightConfig.from_kwargs(**cfg.env_kwargs)
        if res["tracks"]["case1"]:
            figures.fig_case1_3d(res["tracks"]["case1"], base.sphere_radius_m, figdir / "case1_3d.png")
            figures.fig_position_time(res["tracks"]["case1"], "case1", base.control_dt_s,
                                      figdir / "case1_position.png", base.sphere_radius_m)
        if res["tracks"]["case3"]:
            figures.fig_position_time(res["tracks"]["case3"], "case3", base.control_dt_s,
                                      figdir / "case3_position.png")
        if searches:
            figures.fig_case2_bars(searches, res["controllers"], figdir / "case2_min_distance.png",
                                   grid_top_m=max(cfg.hover_grid_m))
    return out


def _warm_kernels() -> None:
    """Load (first use: compile and cache) the simulator and shield kernels once, before the
    workers start, so that they load the cache instead of each compiling; say so on stderr."""
    from tunnelflight.train.envs import build_env

    print("python -m eval: loading the compiled kernels (the first run compiles them, up to "
          "a minute)...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    for task in ("bounding", "proximity"):
        env = build_env(shield=True, task=task)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.close()
    print(f"python -m eval: kernels ready in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)


def _fail(message: str) -> None:
    """One line on stderr, exit status 2, no traceback."""
    print(f"python -m eval: error: {' '.join(message.split())}", file=sys.stderr)
    raise SystemExit(2)
def _write_text(path: Path, text: str) -> None:
    """Write atomically: a temporary file beside the target, then rename."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def working_dir_on_path() -> None:
    """Let ``--controllers module:attr`` name a module in the working directory.

    ``python -m`` puts the working directory on ``sys.path``, the ``tunnelflight-eval``
    console script does not; it goes last, so it shadows nothing installed.
    """
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    working_dir_on_path()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args)
        validate(cfg)
        if cfg.out is not None:  # before the evaluation, not after it has run
            from tunnelflight.train.preflight import check_writable

            check_writable(cfg.out, "--out")
    except (ValueError, TypeError, FileNotFoundError, KeyError, CheckpointError) as err:
        _fail(str(err.args[0]) if isinstance(err, KeyError) else str(err))
    res = evaluate(cfg)
    print(res["table"])
    if min(cfg.seeds, cfg.hover_seeds) < tables.MIN_SEEDS_FOR_CI:
        print(f"(intervals shown only over {tables.MIN_SEEDS_FOR_CI} or more seeds: this run has "
              f"{cfg.seeds} for Cases I/III and {cfg.hover_seeds} for Case II; --seeds N for more)")
    if res["sensitivity_table"]:
        print("\nCase II sensitivity (commanded centre distance, m):\n" + res["sensitivity_table"])
    for note in res["skipped"]:
        print(f"skipped: {note}")
    print(f"\n{res['n_jobs']} jobs in {res['wall_s']:.1f} s ({cfg.backend} backend)")
    if cfg.out is not None:
        out = write_results(cfg, res, argv)
        print(f"results written to {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
