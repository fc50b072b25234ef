"""The info dict of both envs, built from the kernel's info rows by one table.

Every value is a NumPy number or array of numbers (``float64``, ``int64`` or ``bool``;
never ``None``, a string or a nested dict), so that clients which batch infos can
stack them: Tianshou's buffer preallocates non-numeric entries as ``None`` and then
refuses the buffer as holding NaNs, TorchRL's info reader reads ``.dtype`` of every
value and has no spec for strings. The two categorical fields are therefore codes into
fixed name tuples whose entry 0 is ``"none"`` (nothing happened):
``TERMINATION_NAMES[info["termination"]]`` and
``COLLISION_SURFACE_NAMES[info["collision_surface"]]``. The vector env's value of a key
is the single env's values stacked over envs: same keys, same dtypes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tunnel_env import dynamics as dyn
from tunnel_env.config import SURFACES

NOTHING = "none"  # name of code 0 of both categorical fields: nothing happened
# info["termination"] -> name; the code is the kernel's (its 0 is "no termination").
TERMINATION_NAMES = tuple(NOTHING if t is None else t for t in dyn.TERMINATIONS)
# info["collision_surface"] -> name; the code is the SURFACES index + 1 (0: no collision).
COLLISION_SURFACE_NAMES = (NOTHING, *SURFACES)

# One flat key per proximity effect (a nested dict would not batch: TorchRL's info
# reader reads ``.dtype`` of every value).
FORCE_NAMES = dyn.FORCE_NAMES  # ("ground", "ceiling", "sidewall", "corner", "wind")
FORCE_KEYS = tuple(f"force_{name}_n" for name in FORCE_NAMES)

# The info table, in key order: (key, kind, info-row index or slice). Kinds: "f" float64,
# "b" bool (row entry != 0), "a" float64 array, "i" int64 code (row entry as written),
# "s" collision-surface code (row entry + 1 when a collision happened, else 0).
_FIELDS: tuple[tuple[str, str, int | slice], ...] = (
    ("cost", "f", dyn.I_COST),
    ("episode_cost", "f", dyn.I_EPCOST),
    ("clearance_m", "a", slice(dyn.I_CLEAR, dyn.I_CLEAR + 4)),
    ("min_clearance_m", "f", dyn.I_MINCLEAR),
    ("unsafe", "b", dyn.I_UNSAFE),
    ("sphere_excursion_m", "f", dyn.I_EXCURSION),
    ("collision", "b", dyn.I_COLLISION),
    ("collision_surface", "s", dyn.I_SURFACE),
    ("termination", "i", dyn.I_TERM),
    ("action_clipped", "b", dyn.I_CLIPPED),
    ("accel_cmd", "a", slice(dyn.I_ACCEL, dyn.I_ACCEL + 4)),
    ("ref_pos_m", "a", slice(dyn.I_REFPOS, dyn.I_REFPOS + 3)),
    ("tracking_error_m", "f", dyn.I_TRACKERR),
    *((key, "a", slice(dyn.I_FORCES + 3 * j, dyn.I_FORCES + 3 * j + 3))
      for j, key in enumerate(FORCE_KEYS)),
)
INFO_KEYS = tuple(k for k, _, _ in _FIELDS)
_FORCE_ITEMS = tuple((k, w) for k, _, w in _FIELDS if k in FORCE_KEYS)
_NO_SURFACE = np.int64(0)
_DTYPES = {"f": np.dtype(np.float64), "a": np.dtype(np.float64), "b": np.dtype(bool),
           "i": np.dtype(np.int64), "s": np.dtype(np.int64)}
# key -> (shape of one env's value, dtype): the contract both envs keep (tested), for
# clients that want specs up front (e.g. TorchRL's ``default_info_dict_reader(keys, spec)``).
INFO_SPEC: dict[str, tuple[tuple[int, ...], np.dtype]] = {
    k: ((w.stop - w.start,) if kind == "a" else (), _DTYPES[kind]) for k, kind, w in _FIELDS
}


def build_info(row: np.ndarray) -> dict[str, Any]:
    """One env's info from its info row: NumPy scalars (``float64``, ``int64``, ``bool``)
    and ``float64`` arrays (see ``INFO_SPEC``).

    :param row: ``(INFO_SIZE,)`` info row written by the kernel; arrays in the result
        are views into it, so pass an array the caller owns (a fresh copy).
    """
    # Row 0 of build_infos, written out: the table loop costs ~25 % more per call, and
    # this runs every step of every single env (a test checks both agree key by key).
    collided = row[dyn.I_COLLISION] != 0.0
    info = {
        "cost": row[dyn.I_COST],
        "episode_cost": row[dyn.I_EPCOST],
        "clearance_m": row[dyn.I_CLEAR:dyn.I_CLEAR + 4],
        "min_clearance_m": row[dyn.I_MINCLEAR],
        "unsafe": row[dyn.I_UNSAFE] != 0.0,
        "sphere_excursion_m": row[dyn.I_EXCURSION],
        "collision": collided,
        "collision_surface": np.int64(row[dyn.I_SURFACE] + 1.0) if collided else _NO_SURFACE,
        "termination": np.int64(row[dyn.I_TERM]),
        "action_clipped": row[dyn.I_CLIPPED] != 0.0,
        "accel_cmd": row[dyn.I_ACCEL:dyn.I_ACCEL + 4],
        "ref_pos_m": row[dyn.I_REFPOS:dyn.I_REFPOS + 3],
        "tracking_error_m": row[dyn.I_TRACKERR],
    }
    for k, sl in _FORCE_ITEMS:
        info[k] = row[sl]
    return info


def build_infos(rows: np.ndarray) -> dict[str, Any]:
    """Info arrays over N envs from their info rows (no ``_key`` masks): the value of
    each key is ``build_info``'s for each row, stacked (same dtype, a leading N axis).

    :param rows: ``(N, INFO_SIZE)`` info rows; the result holds views into them.
    """
    collided = rows[:, dyn.I_COLLISION] != 0.0
    info: dict[str, Any] = {}
    for k, kind, w in _FIELDS:
        col = rows[:, w]
        if kind == "b":
            info[k] = col != 0.0
        elif kind == "i":
            info[k] = col.astype(np.int64)
        elif kind == "s":
            info[k] = np.where(collided, col.astype(np.int64) + 1, 0)
        else:
            info[k] = col
    return info
