"""The paper's controllers (§VI) as policies: Naive MPC, MPC-HC, MPC-CBF.

    from tunnelflight.baselines import make_policy
    policy = make_policy("mpc_cbf", env.unwrapped.config)        # preset "default", solver "qp"
    action, _ = policy.predict(obs)

The names (``CONTROLLERS``, ``SOLVERS``, ``PRESETS``) load at once; the MPC stack (SciPy,
the QP solvers) loads on first use of ``make_policy`` or the classes, so code that only
checks a controller's name does not pay for it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tunnelflight.baselines.names import CONTROLLERS, PRESETS, SOLVERS

if TYPE_CHECKING:
    from tunnel_env.config import TunnelFlightConfig
    from tunnelflight.baselines.policy import MPCPolicy
    from tunnelflight.baselines.presets import MPCParams

__all__ = ["CONTROLLERS", "PRESETS", "SOLVERS", "MPCParams", "MPCPolicy", "get_preset", "make_policy"]

_LAZY = {"MPCPolicy": "tunnelflight.baselines.policy", "MPCParams": "tunnelflight.baselines.presets",
         "get_preset": "tunnelflight.baselines.presets"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_policy(name: str, config: TunnelFlightConfig, preset: str | MPCParams = "default",
                solver: str = "qp", record: bool = True, **overrides) -> MPCPolicy:
    """Build a controller from the env's config.

    :param name: one of ``CONTROLLERS``: "naive_mpc", "mpc_hc" or "mpc_cbf".
    :param config: ``env.unwrapped.config``.
    :param preset: one of ``PRESETS`` ("default", "paper") or an MPCParams.
    :param solver: one of ``SOLVERS``: "qp" (fast path, DAQP/PIQP) or "slsqp" (SciPy SLSQP,
        the paper's).
    :param record: keep every solve's diagnostics in ``policy.diagnostics``.
    :param overrides: MPCParams fields by name (e.g. ``horizon_steps=10``).
    """
    from tunnelflight.baselines.policy import MPCPolicy
    from tunnelflight.baselines.presets import get_preset

    return MPCPolicy(config, name, get_preset(preset, **overrides), solver=solver, record=record)
