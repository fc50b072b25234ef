"""The run directory: configuration, checkpoints, evaluations, final model; atomic writes.

Layout::

    run_dir/config.json                 TrainConfig, written at the start
    run_dir/checkpoints/step_<N>/       model.zip, vecnormalize.json, meta.json (written last)
    run_dir/evaluations.json            periodic evaluations (list of dicts)
    run_dir/rollouts.json               training-episode means per rollout (for the curve)
    run_dir/tb/                         TensorBoard logs
    run_dir/model.zip, vecnormalize.json, summary.json, learning_curve.png   at the end

Every file is written to a temporary name in the same folder, flushed, then moved into
place with ``os.replace``, so an interrupted write never leaves a half file under the
real name. A checkpoint counts only once its ``meta.json`` exists; the meta holds the
SHA-256 of the other two files and the observation and action spaces as data, so a
damaged checkpoint is detected, not loaded. Nothing here is a pickle: the VecNormalize
statistics are JSON (``tunnelflight.train.normstats``) and the model zip is read without
unpickling (``tunnelflight.train.sb3_files``).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import tempfile
from pathlib import Path

CHECKPOINTS = "checkpoints"
CONFIG = "config.json"
EVALUATIONS = "evaluations.json"
ROLLOUTS = "rollouts.json"
MODEL = "model.zip"
VECNORM = "vecnormalize.json"
LEGACY_VECNORM = "vecnormalize.pkl"  # written by earlier versions; read only by tunnelflight.train.convert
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
    """VecNormalize statistics as JSON data (``tunnelflight.train.normstats``), or None without one."""
    from tunnelflight.train.normstats import vecnorm_to_dict

    if vecnorm is None:
        return None
    return (json.dumps(vecnorm_to_dict(vecnorm), indent=1, sort_keys=True) + "\n").encode("utf-8")


def spaces_meta(observation_space, action_space) -> dict:
    """The ``spaces`` entry of meta.json: both spaces as data."""
    from tunnelflight.train.normstats import space_to_dict

    return {"observation": space_to_dict(observation_space), "action": space_to_dict(action_space)}


def save_artifacts(folder: Path, model, vecnorm, meta: dict) -> None:
    """model.zip + vecnormalize.json, then meta.json (checksums and spaces) last."""
    folder.mkdir(parents=True, exist_ok=True)
    blobs = {MODEL: model_bytes(model)}
    vn = vecnorm_bytes(vecnorm)
    if vn is not None:
        blobs[VECNORM] = vn
    for name, data in blobs.items():
        atomic_write_bytes(folder / name, data)
    meta = dict(meta, files={name: sha256(data) for name, data in blobs.items()},
                spaces=spaces_meta(model.observation_space, model.action_space))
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


def read_meta(folder: str | os.PathLike) -> dict:
    """meta.json of a checkpoint or final model, its structure checked.

    :raises CheckpointError: unreadable, or a field missing or of the wrong type (named).
    """
    path = Path(folder) / META
    meta = read_json(path, "checkpoint meta")
    if not isinstance(meta, dict):
        raise CheckpointError(f"checkpoint meta {path} must be a JSON object, got {type(meta).__name__}")
    files = meta.get("files")
    if not (isinstance(files, dict) and MODEL in files
            and all(isinstance(k, str) and isinstance(v, str) for k, v in files.items())):
        raise CheckpointError(f"checkpoint meta {path}: 'files' must map file names to SHA-256 "
                              f"strings and list {MODEL}; it is corrupt")
    bad = [n for n in files if n != Path(n).name or n in ("", ".", "..")]
    if bad:
        raise CheckpointError(f"checkpoint meta {path}: 'files' may name files in its own folder "
                              f"only, got {bad}")
    steps = meta.get("num_timesteps")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise CheckpointError(f"checkpoint meta {path}: 'num_timesteps' must be an int >= 0, "
                              f"got {steps!r}")
    if LEGACY_VECNORM in files:
        raise CheckpointError(
            f"{Path(folder)} stores its VecNormalize statistics as a pickle ({LEGACY_VECNORM}, "
            "written by an earlier version); a pickle can run code, so it is not loaded. If you "
            f"trust this folder, convert it once: python -m train.convert {Path(folder)} --trust-pickle")
    return meta


def read_history(path: str | os.PathLike, what: str) -> list[dict]:
    """evaluations.json / rollouts.json: a list of objects, each with int ``num_timesteps``.

    :raises CheckpointError: unreadable or malformed (the file and the entry named).
    """
    path = Path(path)
    data = read_json(path, what)
    if not isinstance(data, list):
        raise CheckpointError(f"{what} file {path} must be a JSON list, got {type(data).__name__}")
    for i, entry in enumerate(data):
        steps = entry.get("num_timesteps") if isinstance(entry, dict) else None
        if isinstance(steps, bool) or not isinstance(steps, int):
            raise CheckpointError(f"{what} file {path}: entry {i} needs an int 'num_timesteps', "
                                  f"got {entry!r:.80}")
    return data


def verified_files(folder: str | os.PathLike) -> tuple[dict, dict[str, bytes]]:
    """Read meta.json and the files it lists, checking each checksum.

    :return: (meta, {file name: bytes})
    :raises CheckpointError: missing meta or file, unreadable meta, checksum mismatch.
    """
    folder = Path(folder)
    meta = read_meta(folder)
    files = meta["files"]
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


def read_spaces(meta: dict, where: str):
    """(observation space, action space) from meta.json's ``spaces`` entry, or None."""
    from tunnelflight.train.normstats import NormStatsError, space_from_dict

    spaces = meta.get("spaces")
    if spaces is None:
        return None
    try:
        return (space_from_dict(spaces["observation"], f"{where} observation space"),
                space_from_dict(spaces["action"], f"{where} action space"))
    except (KeyError, TypeError, NormStatsError) as err:
        raise CheckpointError(f"{where}/{META}: 'spaces' is malformed: {err}") from None


def load_vecnorm(data: bytes | None, where: str, observation_space=None, action_space=None):
    """VecNormalize from vecnormalize.json bytes (no unpickling), or None without one."""
    from tunnelflight.train.normstats import NormStatsError, vecnorm_from_dict

    if data is None:
        return None
    try:
        return vecnorm_from_dict(json.loads(data.decode("utf-8")), observation_space, action_space,
                                 where=f"{where}/{VECNORM}")
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{where}: {VECNORM} is not JSON: {err}") from None
    except NormStatsError as err:
        raise CheckpointError(str(err)) from None
