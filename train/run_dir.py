"""The run directory: configuration, checkpoints, evaluations, final model; atomic writes.

Layout (``docs/training.md``)::

    run_dir/config.json                 TrainConfig, written at the start
    run_dir/checkpoints/step_<N>/       model.zip, vecnormalize.pkl, meta.json (written last)
    run_dir/evaluations.json            periodic evaluations (list of dicts)
    run_dir/rollouts.json               training-episode means per rollout (for the curve)
    run_dir/tb/                         TensorBoard logs
    run_dir/model.zip, vecnormalize.pkl, summary.json, learning_curve.png   at the end

Every file is written to a temporary name in the same folder, flushed, then moved into
place with ``os.replace``, so an interrupted write never leaves a half file under the
real name. A checkpoint counts only once its ``meta.json`` exists; the meta holds the
SHA-256 of the other two files, so a damaged checkpoint is detected, not loaded.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import re
import tempfile
from pathlib import Path

CHECKPOINTS = "checkpoints"
CONFIG = "config.json"
EVALUATIONS = "evaluations.json"
ROLLOUTS = "rollouts.json"
MODEL = "model.zip"
VECNORM = "vecnormalize.pkl"
META = "meta.json"
SUMMARY = "summary.json"
CURVE = "learning_curve.png"
_STEP_DIR = re.compile(r"^step_(\d+)$")
_UMASK = os.umask(0)
os.umask(_UMASK)


class CheckpointError(RuntimeError):
    """A checkpoint (or final model) is missing, incomplete or corrupt."""


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder + os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would.
        os.chmod(tmp, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def read_json(path: str | os.PathLike, what: str):
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{what} not found: {path}")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{what} is corrupt ({path}): {err}") from None


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def model_bytes(model) -> bytes:
    """An SB3 model serialised to zip bytes (in memory, so the write can be atomic)."""
    buf = io.BytesIO()
    model.save(buf)
    return buf.getvalue()


def vecnorm_bytes(vecnorm) -> bytes | None:
    """VecNormalize statistics pickled the way ``VecNormalize.save`` does (venv excluded)."""
    return None if vecnorm is None else pickle.dumps(vecnorm)


def save_artifacts(folder: Path, model, vecnorm, meta: dict) -> None:
    """model.zip + vecnormalize.pkl, then meta.json (with their checksums) last."""
    folder.mkdir(parents=True, exist_ok=True)
    blobs = {MODEL: model_bytes(model)}
    vn = vecnorm_bytes(vecnorm)
    if vn is not None:
        blobs[VECNORM] = vn
    for name, data in blobs.items():
        atomic_write_bytes(folder / name, data)
    meta = dict(meta, files={name: sha256(data) for name, data in blobs.items()})
    atomic_write_json(folder / META, meta)


def checkpoint_dir(run_dir: Path, step: int) -> Path:
    return Path(run_dir) / CHECKPOINTS / f"step_{step:010d}"


def list_checkpoints(run_dir: str | os.PathLike) -> list[tuple[int, Path]]:
    """Complete checkpoints (those with meta.json), oldest first."""
    root = Path(run_dir) / CHECKPOINTS
    out = []
    if root.is_dir():
        for d in root.iterdir():
            m = _STEP_DIR.match(d.name)
            if m and (d / META).is_file():
                out.append((int(m.group(1)), d))
    return sorted(out)


def latest_checkpoint(run_dir: str | os.PathLike) -> Path:
    found = list_checkpoints(run_dir)
    if not found:
        raise CheckpointError(
            f"no complete checkpoint in {Path(run_dir) / CHECKPOINTS} (a checkpoint is "
            f"complete once its {META} is written); start a new run instead of --resume"
        )
    return found[-1][1]


def verified_files(folder: str | os.PathLike) -> tuple[dict, dict[str, bytes]]:
    """Read meta.json and the files it lists, checking each checksum.

    :return: (meta, {file name: bytes})
    :raises CheckpointError: missing meta or file, unreadable meta, checksum mismatch.
    """
    folder = Path(folder)
    meta = read_json(folder / META, "checkpoint meta")
    files = meta.get("files") if isinstance(meta, dict) else None
    if not isinstance(files, dict) or MODEL not in files:
        raise CheckpointError(f"checkpoint meta {folder / META} lists no {MODEL}; it is corrupt")
    blobs = {}
    for name, digest in files.items():
        path = folder / name
        if not path.is_file():
            raise CheckpointError(f"checkpoint file missing: {path}")
        data = path.read_bytes()
        if sha256(data) != digest:
            raise CheckpointError(
                f"checkpoint file {path} is corrupt (SHA-256 does not match {META}); "
                "delete this checkpoint folder to resume from the one before"
            )
        blobs[name] = data
    return meta, blobs


def load_vecnorm(data: bytes | None, where: str):
    """Unpickle VecNormalize statistics saved by this module (our own files only)."""
    if data is None:
        return None
    try:
        return pickle.loads(data)
    except Exception as err:  # a damaged pickle can raise almost anything
        raise CheckpointError(f"{where}: cannot read {VECNORM}: {err}") from None
