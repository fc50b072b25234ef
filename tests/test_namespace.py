"""The installed names cannot collide: ``baselines/``, ``train/`` and ``eval/`` are imported
only as ``tunnelflight.baselines``, ``tunnelflight.train`` and ``tunnelflight.eval``, so a
user's own ``train.py``/``eval.py`` or another distribution's ``baselines`` cannot shadow
them; pyproject.toml installs every package folder of the tree under that name."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
MAPPED = {"baselines": "tunnelflight.baselines", "train": "tunnelflight.train",
          "eval": "tunnelflight.eval"}
SOURCES = ("tunnel_env", "tunnelflight", "baselines", "train", "eval", "bench", "tests")


def _top_level_imports(path: Path) -> list[str]:
    """Top-level package names a file imports absolutely (``import x.y``, ``from x import``)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names += [alias.name.split(".")[0] for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module.split(".")[0])
    return names


def test_no_file_imports_the_unprefixed_names():
    offenders = [f"{path.relative_to(ROOT)}: {name}"
                 for folder in SOURCES for path in sorted((ROOT / folder).rglob("*.py"))
                 for name in _top_level_imports(path) if name in MAPPED]
    assert offenders == []


def test_pyproject_installs_every_package_folder_under_its_name():
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    to_dir = {MAPPED[k]: k for k in MAPPED} | tool.get("package-dir", {})
    folders = {p.parent.relative_to(ROOT).as_posix()
               for top in ("tunnel_env", "tunnelflight", *MAPPED)
               for p in (ROOT / top).rglob("__init__.py")}

    def folder(package: str) -> str:
        for name in sorted(to_dir, key=len, reverse=True):  # longest mapping wins
            if package == name or package.startswith(name + "."):
                return to_dir[name] + package[len(name):].replace(".", "/")
        return package.replace(".", "/")

    assert tool["package-dir"] == {v: k for k, v in MAPPED.items()}
    assert sorted(folder(p) for p in tool["packages"]) == sorted(folders)


def _user_folder(tmp_path: Path) -> Path:
    """A working directory holding a user's ``train.py``, ``eval.py`` and a ``baselines``
    package (as OpenAI's would be), each failing loudly if anything imports it."""
    for name in ("train.py", "eval.py"):
        (tmp_path / name).write_text(f"raise SystemExit('the user\\'s {name} was imported')\n")
    (tmp_path / "baselines").mkdir()
    (tmp_path / "baselines" / "__init__.py").write_text(
        "raise SystemExit('another distribution\\'s baselines was imported')\n")
    return tmp_path


def _run(argv: list[str], cwd: Path, *pythonpath: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(str(p) for p in pythonpath)}
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("module", ["tunnelflight.train", "tunnelflight.eval"])
def test_commands_run_beside_a_users_train_py_and_eval_py(tmp_path, module):
    out = _run([sys.executable, "-m", module, "--help"], _user_folder(tmp_path), ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("usage: ")


def test_imports_beside_a_users_files_come_from_this_checkout(tmp_path):
    code = ("import sys, tunnelflight.baselines, tunnelflight.train, tunnelflight.eval; "
            "print(tunnelflight.eval.__file__); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('baselines', 'train', 'eval')))")
    out = _run([sys.executable, "-c", code], _user_folder(tmp_path), ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    where, loaded = out.stdout.splitlines()
    assert Path(where) == ROOT / "eval" / "__init__.py" and loaded == "[]"


@pytest.mark.parametrize("script", ["tunnelflight-train", "tunnelflight-eval"])
def test_console_scripts_run_beside_a_users_files(tmp_path, script):
    """The installed entry points (pip install -e .), from a user's folder."""
    exe = Path(sys.executable).with_name(script)
    if not exe.is_file():
        pytest.skip(f"{script} is not installed here (pip install -e .)")
    entry = f"from tunnelflight.{script.split('-')[1]}.__main__ import main"
    if entry not in exe.read_text(errors="replace"):
        pytest.skip(f"{exe} was installed from an older checkout; pip install -e . to test it")
    out = _run([str(exe), "--help"], _user_folder(tmp_path), ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("usage: ")


def test_the_console_script_finds_policies_in_the_working_directory(tmp_path, monkeypatch):
    """``tunnelflight-eval --controllers mymod:policy`` from the folder holding mymod.py
    (the console script, unlike python -m, has no working directory on sys.path)."""
    from tunnelflight.eval.__main__ import working_dir_on_path
    from tunnelflight.eval.policies import import_target

    (tmp_path / "my_policy_here.py").write_text("def policy(obs):\n    return obs[:4] * 0\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    working_dir_on_path()
    assert sys.path[-1] == str(tmp_path)
    assert callable(import_target("my_policy_here:policy").predict)


def test_only_a_checkout_extends_the_namespace_and_ships_as_ray_working_dir(tmp_path):
    import shutil

    import tunnelflight

    assert tunnelflight.SOURCE_ROOT == str(ROOT)
    assert tunnelflight.ray_runtime_env(["runs"]) == {"working_dir": str(ROOT), "excludes": ["runs"]}
    # as a wheel lays it out: tunnelflight/ in site-packages, beside another eval package
    site = tmp_path / "site"
    (site / "tunnelflight").mkdir(parents=True)
    shutil.copy(ROOT / "tunnelflight" / "__init__.py", site / "tunnelflight" / "__init__.py")
    (site / "eval").mkdir()
    (site / "eval" / "__init__.py").write_text("")
    code = "import tunnelflight; print(tunnelflight.SOURCE_ROOT, list(tunnelflight.__path__))"
    out = _run([sys.executable, "-c", code], tmp_path, site)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split(" ", 1) == ["None", f"[{str(site / 'tunnelflight')!r}]\n"]
