"""What ships inside the ``train`` package, found by name through package resources.

    from tunnelflight.train import list_policies, load_policy
    list_policies()                      # ['bounding_none', 'bounding_shield_deploy', ...]
    policy = load_policy("bounding_none")
    python -m train --print-hyperparams ppo     # the rl-zoo3 file's path, from any directory

The files live in the installed package (``importlib.resources``), not at a path
relative to the repository, so these work from any directory and from a wheel.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

POLICIES = "policies"
HYPERPARAMS = "hyperparams"


def _package_dir(sub: str) -> Path:
    """A folder of the installed ``train`` package as a filesystem path."""
    # A regular install (wheel or editable) is on the file system, so the Traversable is
    # a path; zip imports are not supported (the run-folder checks read real files).
    return Path(str(resources.files("tunnelflight.train").joinpath(sub)))


def list_policies() -> list[str]:
    """Names of the shipped policies (folders holding a config.json), sorted."""
    root = _package_dir(POLICIES)
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "config.json").is_file())


def policy_dir(name: str) -> Path:
    """The folder of the shipped policy ``name``.

    :raises KeyError: no shipped policy of that name (the message lists them).
    """
    if name not in list_policies():
        raise KeyError(f"no shipped policy named {name!r}; shipped: {list_policies()}")
    return _package_dir(POLICIES) / name


def policy_configs() -> list[tuple[str, dict]]:
    """(name, config.json as a dict) of every shipped policy, by name (no SB3 needed)."""
    out = []
    for name in list_policies():
        out.append((name, json.loads((_package_dir(POLICIES) / name / "config.json").read_text())))
    return out


def list_hyperparams() -> list[str]:
    """Names of the shipped rl-zoo3 hyperparameter files (``ppo`` for ``ppo.yml``)."""
    root = _package_dir(HYPERPARAMS)
    return sorted(p.stem for p in root.glob("*.yml")) if root.is_dir() else []


def hyperparams_path(name: str) -> Path:
    """Path of the shipped rl-zoo3 hyperparameter file ``<name>.yml`` (``--conf-file``).

    :raises KeyError: no such file (the message lists them).
    """
    if name.endswith(".yml"):
        name = name[: -len(".yml")]
    if name not in list_hyperparams():
        raise KeyError(f"no shipped hyperparameter file {name!r}; shipped: {list_hyperparams()}")
    return _package_dir(HYPERPARAMS) / f"{name}.yml"
