"""The paper's controllers (§VI) as policies: Naive MPC, MPC-HC, MPC-CBF.

    from tunnelflight.baselines import make_policy
    policy = make_policy("mpc_cbf", env.unwrapped.config)        # preset "default", solver "qp"
    action, _ = policy.predict(obs)
"""

from __future__ import annotations

from tunnelflight.baselines.policy import MPCPolicy
from tunnelflight.baselines.presets import CONTROLLERS, SOLVERS, MPCParams, get_preset
from tunnel_env.config import TunnelFlightConfig

__all__ = ["CONTROLLERS", "SOLVERS", "MPCParams", "MPCPolicy", "get_preset", "make_policy"]


def make_policy(name: str, config: TunnelFlightConfig, preset: str | MPCParams = "default",
                solver: str = "qp", record: bool = True, **overrides) -> MPCPolicy:
    """Build a controller from the env's config.

    :param name: "naive_mpc", "mpc_hc" or "mpc_cbf".
    :param config: ``env.unwrapped.config``.
    :param preset: "default", "paper" or an MPCParams.
    :param solver: "qp" (fast path, PIQP) or "slsqp" (SciPy SLSQP, the paper's).
    :param record: keep every solve's diagnostics in ``policy.diagnostics``.
    :param overrides: MPCParams fields by name (e.g. ``horizon_steps=10``).
    """
    return MPCPolicy(config, name, get_preset(preset, **overrides), solver=solver, record=record)
