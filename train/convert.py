"""Convert folders written by earlier versions (pickled ``vecnormalize.pkl``) to data files.

    python -m train.convert runs/bounding_none --trust-pickle
    python -m train.convert path/to/vecnormalize.pkl --trust-pickle   # e.g. rl-zoo3's

A run folder (its final files and every checkpoint under ``checkpoints/``) or a
checkpoint folder: the pickled VecNormalize becomes ``vecnormalize.json``, meta.json
gains the observation and action spaces as data and the new checksums (written last,
atomically), and the pickle is removed. A bare ``.pkl`` file gets a ``.json`` beside it
(the pickle is kept). Reading the pickle runs whatever code it holds, which is why
``--trust-pickle`` is required: convert only files you (or someone you trust) wrote.
After conversion nothing in the folder is unpickled again.
"""

from __future__ import annotations

import argparse
import io
import pickle
import sys
from pathlib import Path

from tunnelflight.train import run_dir as rd


def _unpickle_vecnorm(data: bytes, where: str):
    from stable_baselines3.common.vec_env import VecNormalize

    obj = pickle.loads(data)  # noqa: S301 -- the user passed --trust-pickle for this file
    if not isinstance(obj, VecNormalize):
        raise rd.CheckpointError(f"{where} holds a {type(obj).__name__}, not a VecNormalize")
    return obj


def convert_pickle_file(path: Path) -> Path:
    """``<name>.pkl`` -> ``<name>.json`` beside it (statistics only, see tunnelflight.train.normstats)."""
    out = path.with_suffix(".json")
    rd.atomic_write_bytes(out, rd.vecnorm_bytes(_unpickle_vecnorm(path.read_bytes(), str(path))))
    return out


def convert_folder(folder: Path) -> bool:
    """One folder holding meta.json (+ model.zip, maybe vecnormalize.pkl); True if changed."""
    from stable_baselines3 import PPO

    meta = rd.read_json(folder / rd.META, "checkpoint meta")
    files = dict(meta.get("files") or {})
    if rd.LEGACY_VECNORM not in files and "spaces" in meta:
        return False  # already in the data format
    blobs = {}
    for name, digest in files.items():
        data = (folder / name).read_bytes()
        if rd.sha256(data) != digest:
            raise rd.CheckpointError(f"{folder / name} does not match the checksum in {folder / rd.META}")
        blobs[name] = data
    vecnorm = None
    if rd.LEGACY_VECNORM in blobs:
        vecnorm = _unpickle_vecnorm(blobs.pop(rd.LEGACY_VECNORM), str(folder / rd.LEGACY_VECNORM))
        blobs[rd.VECNORM] = rd.vecnorm_bytes(vecnorm)
    if "spaces" not in meta:  # the spaces the model was built on (trusted load, see --trust-pickle)
        model = PPO.load(io.BytesIO(blobs[rd.MODEL]), device="cpu")
        meta["spaces"] = rd.spaces_meta(model.observation_space, model.action_space)
    if rd.VECNORM in blobs:
        rd.atomic_write_bytes(folder / rd.VECNORM, blobs[rd.VECNORM])
    meta["files"] = {name: rd.sha256(data) for name, data in blobs.items()}
    rd.atomic_write_json(folder / rd.META, meta)
    if (folder / rd.LEGACY_VECNORM).exists():
        (folder / rd.LEGACY_VECNORM).unlink()
    return True


def convert(path: Path) -> list[Path]:
    """Convert a run folder (and its checkpoints), a checkpoint folder or a .pkl file."""
    path = Path(path)
    if path.is_file() and path.suffix == ".pkl":
        return [convert_pickle_file(path)]
    if not path.is_dir():
        raise rd.CheckpointError(f"{path} is neither a folder nor a .pkl file")
    folders = [path] if (path / rd.META).is_file() else []
    folders += [d for _, d in rd.list_checkpoints(path)]
    if not folders:
        raise rd.CheckpointError(f"{path} holds no {rd.META} (not a run or checkpoint folder)")
    return [f for f in folders if convert_folder(f)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.convert", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", type=Path, help="run folders, checkpoint folders or .pkl files")
    p.add_argument("--trust-pickle", action="store_true",
                   help="required: reading the pickles runs the code they hold")
    args = p.parse_args(argv)
    if not args.trust_pickle:
        print("error: --trust-pickle is required: converting reads pickles, which can run code; "
              "pass it only for files you trust", file=sys.stderr)
        return 2
    try:
        for path in args.paths:
            for out in convert(path):
                print(f"converted {out}")
    except (rd.CheckpointError, OSError, pickle.UnpicklingError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
