"""Picklable descriptions of what to run: a controller, and one job for a worker.

Specs hold only names and keyword values, so they cross process and Ray boundaries;
the env and the controller are built inside the worker (``tunnelflight.eval.runner``).

Controller text syntax (the CLI's ``--controllers``)::

    naive_mpc | mpc_hc | mpc_cbf        scripted MPC (tunnelflight.baselines.make_policy)
    mpc_cbf:slsqp                       ... with the paper's SciPy SLSQP solver (default qp)
    mpc_cbf@paper                       ... with the paper's printed CBF parameters
    ppo | ppo_shield | ppo_lag          a learned policy shipped with the train package
    run=PATH                            a python -m train run folder, an rl-zoo3 run folder
                                        or a plain SB3 model zip (tunnelflight.eval.policies)
    module.path:attr                    any policy object, callable obs -> action or
                                        zero-argument factory, imported in the worker
    <any of the above>+shield           wrapped in the CBF shield at deployment

(``object`` specs stand for a policy object handed to ``tunnelflight.eval.evaluate`` in-process.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tunnelflight.baselines.names import CONTROLLERS as SCRIPTED
from tunnelflight.baselines.names import PRESETS, SOLVERS

# Shipped learned controller -> the (shield mode, algorithm) of its shipped config.json.
SHIPPED_KIND = {"ppo": ("none", "ppo"), "ppo_shield": ("train", "ppo"), "ppo_lag": ("none", "ppo_lag")}
SHIPPED_LEARNED = tuple(SHIPPED_KIND)


def is_shipped_kind(name: str, config: dict) -> bool:
    """Whether the shipped policy with ``config`` (its config.json) is controller ``name``'s."""
    return (config.get("shield", "none"), config.get("algo", "ppo")) == SHIPPED_KIND[name]
OUTSIDE = ("import", "object")  # a policy named by module:attr, or handed over in-process


@dataclass(frozen=True)
class ControllerSpec:
    """One controller, by name.

    :param name: ``naive_mpc``, ``mpc_hc``, ``mpc_cbf``, ``ppo``, ``ppo_shield``, ``ppo_lag``, ``run``,
        ``import`` or ``object``.
    :param solver: scripted only: ``qp`` (PIQP fast path) or ``slsqp`` (paper path).
    :param preset: scripted only: CBF parameters, ``default`` or ``paper``.
    :param run_dir: ``run`` only: the run folder or model zip to load.
    :param shield: wrap the env in the CBF shield at deployment.
    :param target: ``import``: ``module:attr``; ``object``: the label of the in-process policy.
    :param trust_pickle: ``run`` only: allow reading pickles (rl-zoo3's vecnormalize.pkl,
        pickled entries of a model zip); not part of the label.
    """

    name: str
    solver: str = "qp"
    preset: str = "default"
    run_dir: str | None = None
    shield: bool = False
    target: str | None = None
    trust_pickle: bool = False

    def __post_init__(self) -> None:
        allowed = SCRIPTED + SHIPPED_LEARNED + ("run",) + OUTSIDE
        if self.name not in allowed:
            raise ValueError(f"controller name must be one of {allowed}, got {self.name!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"controller solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.preset not in PRESETS:
            raise ValueError(f"controller preset must be one of {PRESETS}, got {self.preset!r}")
        if self.name == "run" and not self.run_dir:
            raise ValueError("controller 'run' needs a run directory: run=PATH")
        if self.name != "run" and self.run_dir is not None:
            raise ValueError(f"run_dir is only for 'run' controllers, got it for {self.name!r}")
        if self.name not in SCRIPTED and (self.solver, self.preset) != ("qp", "default"):
            raise ValueError(f"solver and preset apply to scripted controllers only, not {self.name!r}")
        if (self.name in OUTSIDE) != bool(self.target):
            raise ValueError(f"controller target (module:attr or label) is for import/object "
                             f"controllers only; got target={self.target!r} for {self.name!r}")
        if self.trust_pickle and self.name != "run":
            raise ValueError(f"trust_pickle applies to run=PATH controllers only, not {self.name!r}")

    @property
    def scripted(self) -> bool:
        return self.name in SCRIPTED

    @property
    def label(self) -> str:
        """Canonical text form; ``ControllerSpec.parse(spec.label) == spec``."""
        if self.name == "run":
            text = f"run={self.run_dir}"
        elif self.name in OUTSIDE:
            text = str(self.target)
        else:
            text = self.name
        if self.solver != "qp":
            text += f":{self.solver}"
        if self.preset != "default":
            text += f"@{self.preset}"
        if self.shield:
            text += "+shield"
        return text

    @classmethod
    def parse(cls, text: str, trust_pickle: bool = False) -> ControllerSpec:
        """Parse the syntax in the module docstring; errors name the allowed forms.

        :param trust_pickle: set it on ``run=PATH`` specs (ignored for the others).
        """
        rest = text.strip()
        shield = rest.endswith("+shield")
        if shield:
            rest = rest[: -len("+shield")]
        if rest.startswith("run="):
            return cls(name="run", run_dir=rest[len("run="):], shield=shield, trust_pickle=trust_pickle)
        head = rest.split(":", 1)[0]
        if ":" in rest and "@" not in rest and head not in SCRIPTED + SHIPPED_LEARNED:
            return cls(name="import", target=rest, shield=shield)
        preset = "default"
        if "@" in rest:
            rest, preset = rest.split("@", 1)
        solver = "qp"
        if ":" in rest:
            rest, solver = rest.split(":", 1)
        return cls(name=rest, solver=solver, preset=preset, shield=shield)


@dataclass(frozen=True)
class EpisodeJob:
    """One episode: controller, env keywords, seed, length.

    :param controller: what acts.
    :param task_kwargs: keywords for ``gym.make("TunnelFlight-v1", ...)``, as sorted items.
    :param seed: the episode's seed (``env.reset(seed=seed)``), >= 0.
    :param max_episode_steps: episode length in control steps, >= 1.
    :param record: keep per-step arrays in the result (for figures).
    :param case: protocol name for tables (``case1``, ``case3``, or ``case2``).
    :param steady_fraction: tail share of the episode for the steady-state error, (0, 1].
    :param trace: return the per-step arrays the Case III common-horizon metrics need
        (``tunnelflight.eval.protocols.add_common_horizon`` consumes and drops them).
    """

    controller: ControllerSpec
    task_kwargs: tuple[tuple[str, object], ...]
    seed: int
    max_episode_steps: int
    record: bool = False
    case: str = ""
    steady_fraction: float = 0.5
    trace: bool = False

    def __post_init__(self) -> None:
        if not 0.0 < self.steady_fraction <= 1.0:
            raise ValueError(f"steady_fraction must be in (0, 1], got {self.steady_fraction}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be an int >= 0, got {self.seed!r}")
        if not (isinstance(self.max_episode_steps, int) and self.max_episode_steps >= 1):
            raise ValueError(f"max_episode_steps must be an int >= 1, got {self.max_episode_steps!r}")

    @property
    def kwargs(self) -> dict:
        return dict(self.task_kwargs)


@dataclass(frozen=True)
class HoverSearchJob:
    """Case II for one (controller, surface, seed): the descending clearance search.

    :param controller: what acts.
    :param surface: ``ground``, ``ceiling`` or ``sidewall``.
    :param seed: one seed for every level (common random numbers across levels).
    :param grid_m: commanded clearances, m, strictly descending.
    :param max_episode_steps: hover episode length per level, >= 1.
    :param tol_m: secondary rule: RMS deviation from the reference hover allowed, m, > 0.
    :param steady_fraction: tail share of the hold that is judged, (0, 1].
    :param extra_kwargs: further env keywords, as sorted items.
    :param bound_m: primary rule: largest deviation from the reference hover, m, > 0.
    :param growth_ratio: primary rule: late/early RMS deviation ratio that counts as
        growth, >= 1.
    :param growth_slack_m: primary rule: growth always allowed, m, >= 0.
    """

    controller: ControllerSpec
    surface: str
    seed: int
    grid_m: tuple[float, ...]
    max_episode_steps: int = 200
    tol_m: float = 0.05
    steady_fraction: float = 0.5
    extra_kwargs: tuple[tuple[str, object], ...] = field(default_factory=tuple)
    bound_m: float = 0.24
    growth_ratio: float = 1.5
    growth_slack_m: float = 0.05

    def __post_init__(self) -> None:
        from tunnel_env.config import HOVER_SURFACES

        if self.surface not in HOVER_SURFACES:
            raise ValueError(f"surface must be one of {HOVER_SURFACES}, got {self.surface!r}")
        g = self.grid_m
        if len(g) == 0 or any(not b < a for a, b in zip(g, g[1:], strict=False)) or min(g) <= 0:
            raise ValueError(f"grid_m must be non-empty, > 0 and strictly descending, got {g}")
        if not self.tol_m > 0:
            raise ValueError(f"tol_m must be > 0, got {self.tol_m}")
        if not 0.0 < self.steady_fraction <= 1.0:
            raise ValueError(f"steady_fraction must be in (0, 1], got {self.steady_fraction}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be an int >= 0, got {self.seed!r}")
        if not (isinstance(self.max_episode_steps, int) and self.max_episode_steps >= 2):
            raise ValueError(f"max_episode_steps must be an int >= 2, got {self.max_episode_steps!r}")
        if not self.bound_m > 0:
            raise ValueError(f"bound_m must be > 0, got {self.bound_m}")
        if not self.growth_ratio >= 1:
            raise ValueError(f"growth_ratio must be >= 1, got {self.growth_ratio}")
        if not self.growth_slack_m >= 0:
            raise ValueError(f"growth_slack_m must be >= 0, got {self.growth_slack_m}")

    case = "case2"
