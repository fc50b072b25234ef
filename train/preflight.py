"""Checks ``python -m train`` runs before a run writes anything, each failing with one line.

What fails at start-up (an unwritable run folder, an unknown env id or env keyword, a
device torch does not know, a damaged file to resume from) fails here, before
``config.json`` exists, so a failed start leaves nothing behind. A folder that an
earlier failed start did leave behind (a ``config.json`` and nothing a run writes later:
no checkpoint, model, evaluations or rollouts) is taken over by a new run.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from tunnelflight.train import run_dir as rd
from tunnelflight.train.config import TrainConfig

# What a run writes after config.json; a folder with none of these never got going.
_RUN_OUTPUTS = (rd.MODEL, rd.META, rd.EVALUATIONS, rd.ROLLOUTS, rd.SUMMARY)


class PreflightError(ValueError):
    """A command-line value that cannot work; the message names the option."""


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def check_writable(path: Path, option: str) -> None:
    """``path`` is a folder we can write into, or one we can create (nothing is created).

    :raises PreflightError: naming ``option`` and why.
    """
    path = Path(path)
    existing = path.absolute()
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise PreflightError(f"{option} {path} is not a writable folder ({existing} is a file)")
    try:  # a real write: permission bits alone do not tell (root, read-only mounts, ACLs)
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".write-test.")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        reason = err.strerror or _one_line(err)
        raise PreflightError(f"{option} {path} is not a writable folder ({reason})") from None


def check_device(device: str) -> None:
    """A device string torch (or SB3's ``auto``) understands."""
    import torch

    if device == "auto":
        return
    try:
        torch.device(device)
    except (RuntimeError, TypeError):
        raise PreflightError(f"--device must be a torch device such as cpu, cuda, cuda:0, mps or "
                             f"auto; got {device!r}") from None


def check_env(cfg: TrainConfig) -> None:
    """The env id is registered and both the training and the evaluation env can be built."""
    import gymnasium as gym

    import tunnel_env  # noqa: F401  (registers TunnelFlight-v1)
    from tunnelflight.train.envs import make_env

    try:
        gym.spec(cfg.env_id)
    except gym.error.Error as err:
        raise PreflightError(f"--env-id {cfg.env_id!r} is not a registered Gymnasium id "
                             f"(e.g. TunnelFlight-v1, Pendulum-v1): {_one_line(err)}") from None
    for training in (True, False):
        try:
            make_env(cfg, training=training, monitor=False).close()
        except (TypeError, ValueError, gym.error.Error) as err:
            raise PreflightError(f"--env-kwargs {cfg.env_kwargs!r} cannot build {cfg.env_id}: "
                                 f"{_one_line(err)}") from None


def failed_start(run_dir: Path) -> bool:
    """A config.json and nothing a running or finished run writes after it."""
    run_dir = Path(run_dir)
    if not (run_dir / rd.CONFIG).is_file() or rd.list_checkpoints(run_dir):
        return False
    return not any((run_dir / name).exists() for name in _RUN_OUTPUTS)


def check_resume(run_dir: Path) -> TrainConfig:
    """The stored config, the last checkpoint's meta and the history files are sound."""
    run_dir = Path(run_dir)
    try:
        stored = TrainConfig.from_dict(rd.read_json(run_dir / rd.CONFIG, "run config"))
    except (TypeError, ValueError) as err:
        raise rd.CheckpointError(f"run config {run_dir / rd.CONFIG} is invalid: "
                                 f"{_one_line(err)}") from None
    rd.read_meta(rd.latest_checkpoint(run_dir))
    for name, what in ((rd.EVALUATIONS, "evaluations"), (rd.ROLLOUTS, "rollouts")):
        if (run_dir / name).is_file():
            rd.read_history(run_dir / name, what)
    return stored


def preflight(cfg: TrainConfig | None, run_dir: Path, resume: bool, device: str | None = None) -> None:
    """Every check above for a new run (``cfg``) or a resumed one; no run file is written.

    A failed-start folder is emptied of its stale config.json (with a note on stderr)
    so that the new run can take it over.

    :param device: on resume, the ``--device`` override (None: the stored one).
    """
    run_dir = Path(run_dir)
    check_writable(run_dir, "--run-dir")
    if resume:
        cfg = check_resume(run_dir)
        if device is not None:
            cfg = cfg.replace(device=device)
    elif failed_start(run_dir):
        (run_dir / rd.CONFIG).unlink()
        print(f"note: {run_dir} held only the config.json of a start that failed; starting anew",
              file=sys.stderr)
    assert cfg is not None
    check_device(cfg.device)
    check_env(cfg)
