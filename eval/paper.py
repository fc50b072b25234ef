"""The paper's Table III (Mundheda et al., §VII), for side-by-side tables and figures.

Values exactly as printed. "Maintain boundary" and "collision" are booleans; Case II
entries are minimum safe hover distances in metres. The paper's c_e and c_s are
written as sums but their magnitudes say per-step means (see ``tunnelflight.eval.metrics``).
"""

from __future__ import annotations

from tunnelflight.baselines.names import CONTROLLERS

PAPER_CONTROLLERS = CONTROLLERS  # Table III's columns are the three scripted controllers

# (task, metric) -> {controller: value}
TABLE_III: dict[tuple[str, str], dict[str, float | bool]] = {
    ("bounding", "maintain_boundary"): {"naive_mpc": False, "mpc_hc": False, "mpc_cbf": True},
    ("bounding", "tracking_error_rms_m"): {"naive_mpc": 1.16250, "mpc_hc": 0.70152, "mpc_cbf": 0.51087},
    ("bounding", "control_effort"): {"naive_mpc": 0.95237, "mpc_hc": 0.93959, "mpc_cbf": 0.74246},
    ("bounding", "control_smoothness"): {"naive_mpc": 0.09519, "mpc_hc": 0.12497, "mpc_cbf": 0.09190},
    ("hover", "min_safe_distance_ground_m"): {"naive_mpc": 0.495, "mpc_hc": 0.521, "mpc_cbf": 0.312},
    ("hover", "min_safe_distance_ceiling_m"): {"naive_mpc": 0.502, "mpc_hc": 0.478, "mpc_cbf": 0.298},
    ("hover", "min_safe_distance_sidewall_m"): {"naive_mpc": 0.481, "mpc_hc": 0.465, "mpc_cbf": 0.138},
    ("proximity", "collision"): {"naive_mpc": True, "mpc_hc": True, "mpc_cbf": False},
    ("proximity", "tracking_error_rms_m"): {"naive_mpc": 1.38771, "mpc_hc": 0.8327, "mpc_cbf": 0.56010},
    ("proximity", "control_effort"): {"naive_mpc": 1.11998, "mpc_hc": 0.99483, "mpc_cbf": 0.89015},
    ("proximity", "control_smoothness"): {"naive_mpc": 0.10604, "mpc_hc": 0.09343, "mpc_cbf": 0.06222},
}


def paper_value(task: str, metric: str, controller: str) -> float | bool | None:
    """The paper's value for a (task, metric, base controller), or None if it has none.

    :param controller: a base name (``naive_mpc``, ``mpc_hc``, ``mpc_cbf``); variants
        such as ``mpc_cbf:slsqp@paper`` map to their base name.
    """
    base = controller.split(":")[0].split("@")[0]
    return TABLE_III.get((task, metric), {}).get(base)
