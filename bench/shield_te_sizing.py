"""What each conservative term of the Case I certificate costs in tracking: MPC-CBF behind
the shield with one term of the shield's model relaxed at a time.

    PYTHONPATH=. python bench/shield_te_sizing.py [--seeds 3] [--steps 1000]

A sizing diagnostic, not a shield: each variant edits the model vector the shield is built
from (tunnel_env.safety.model.build_model) and is NOT safe against the disturbance bound.
Variants: ``default`` (the shield as shipped); ``wind_radial`` (the wind's bound on each
horizontal axis divided by sqrt 2: what a norm-bounded wind weighs when it is shared
evenly between x and y); ``wind_x_only`` / ``wind_y_only`` / ``wind_z_only`` (the wind's
bound on that axis alone, the others' wind removed: a lower bound on any certificate that
treats the wind as a norm-bounded vector); ``no_wind`` (no disturbance at all);
``no_model_error`` (no velocity or tilt-rate allowance); ``no_reserve`` (no reserve and no
sphere margin); ``full_push`` (each horizontal axis brakes with the whole push, not an
equal share). Reported per variant: the projected T_e (m; mean over seeds), the
intervention rate and the episodes inside the sphere. The paper's MPC-CBF alone, for
reference, is the first row.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

import tunnel_env.safety.wrappers as wrappers
from tunnel_env.safety.model import MODEL_FIELDS
from tunnelflight.eval.api import evaluate

_F = {name: i for i, name in enumerate(MODEL_FIELDS)}
_BUILD = wrappers.build_model


def _edit(name: str, m: np.ndarray) -> None:
    wind = m[_F["d_along"]]  # the wind's bound alone (no sidewall term along the tunnel)
    if name == "wind_radial":
        m[_F["d_along"]] -= wind * (1 - 1 / np.sqrt(2))
        m[_F["sphere_d_h"]] -= wind * (1 - 1 / np.sqrt(2))
    elif name in ("wind_x_only", "wind_y_only", "wind_z_only"):
        keep = name.split("_")[1]
        for axis, field in (("x", "d_along"), ("y", "sphere_d_h"), ("z", "sphere_d_v")):
            if axis != keep:
                m[_F[field]] -= wind
    elif name == "no_wind":
        for field in ("d_along", "sphere_d_h", "sphere_d_v"):
            m[_F[field]] = 0.0
    elif name == "no_model_error":
        for field in ("model_err_xy_mps", "model_err_z_mps", "sphere_rate_err_radps"):
            m[_F[field]] = 0.0
    elif name == "no_reserve":
        m[_F["reserve_m"]] = m[_F["sphere_margin"]] = 0.0
    elif name == "full_push":
        m[_F["sphere_push_h"]] *= np.sqrt(2)
    elif name != "default":
        raise ValueError(f"unknown variant {name!r}")


VARIANTS = ("default", "wind_radial", "wind_x_only", "wind_y_only", "wind_z_only", "no_wind",
            "no_model_error", "no_reserve", "full_push")


def run(variant: str | None, seeds: int, steps: int) -> dict:
    def build(config, params):
        m = _BUILD(config, params).copy()
        _edit(variant, m)
        return m

    wrappers.build_model = build
    try:
        rows = evaluate("mpc_cbf", cases=["case1"], seeds=seeds, steps=steps, shield=variant is not None)
    finally:
        wrappers.build_model = _BUILD
    return {"te": statistics.mean(r["tracking_error_projected_rms_m"] for r in rows),
            "interventions": statistics.mean(r["intervention_rate"] for r in rows),
            "inside": sum(bool(r["maintain_boundary"]) for r in rows), "n": len(rows)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3, help="Case I seeds per variant")
    p.add_argument("--steps", type=int, default=1000, help="steps per episode")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    a = p.parse_args()
    print("| shield model | projected T_e (m) | interventions | inside the sphere |")
    print("|---|---|---|---|")
    for v in [None, *a.variants]:
        r = run(v, a.seeds, a.steps)
        rate = "-" if v is None else f"{r['interventions']:.3f}"
        print(f"| {v or 'none (MPC-CBF alone)'} | {r['te']:.3f} | {rate} | "
              f"{r['inside']}/{r['n']} |", flush=True)


if __name__ == "__main__":
    main()
