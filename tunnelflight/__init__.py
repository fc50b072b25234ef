"""TunnelFlight's installed namespace: ``tunnelflight.baselines``, ``.train`` and ``.eval``.

The source tree keeps ``baselines/``, ``train/`` and ``eval/`` at its top level; installed,
they live under this one package (``pyproject.toml`` maps them), so neither a user's own
``train.py``/``eval.py`` nor another distribution's ``baselines`` can shadow them. Inside a
source checkout this package also searches the checkout's root, so ``tunnelflight.eval`` is
the checkout's ``eval/`` even where another copy is installed. The environment itself is
the top-level package ``tunnel_env``.
"""

from pathlib import Path as _Path

# A checkout: this file is <root>/tunnelflight/__init__.py beside <root>/pyproject.toml. An
# installed wheel has no pyproject.toml beside its package, so its __path__ stays as built.
_ROOT = _Path(__file__).resolve().parent.parent
SOURCE_ROOT: str | None = None  # the checkout's root, None when installed from a wheel
if (_ROOT / "pyproject.toml").is_file() and (_ROOT / "eval" / "__init__.py").is_file():
    SOURCE_ROOT = str(_ROOT)
    __path__.append(SOURCE_ROOT)  # type: ignore[name-defined]  # noqa: F821

del _Path, _ROOT


def ray_runtime_env(excludes: list[str]) -> dict:
    """Ray ``runtime_env`` that ships this code to a remote cluster's workers: the checkout
    (minus ``excludes``) as their working directory, or the installed packages."""
    if SOURCE_ROOT is not None:
        return {"working_dir": SOURCE_ROOT, "excludes": list(excludes)}
    import tunnel_env
    import tunnelflight

    return {"py_modules": [tunnelflight, tunnel_env]}
