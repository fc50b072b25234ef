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

from tunnel_env.config import SURFACES

NOTHING = "none"  # name of code 0 of both categorical fields: nothing happened
# info["termination"] -> name; the code is the kernel's (its 0 is "no termination").
TERMINATIONS = (None, "collision", "loss_of_control", "left_tunnel")
TERMINATION_NAMES = tuple(NOTHING if t is None else t for t in TERMINATIONS)
TERM_NONE, TERM_COLLISION, TERM_LOSS_OF_CONTROL, TERM_LEFT_TUNNEL = range(len(TERMINATIONS))
# info["collision_surface"] -> name; the code is the SURFACES index + 1 (0: no collision).
COLLISION_SURFACE_NAMES = (NOTHING, *SURFACES)

# One flat key per proximity effect (a nested dict would not batch: TorchRL's info
# reader reads ``.dtype`` of every value).
FORCE_NAMES = ("ground", "ceiling", "sidewall", "corner", "wind")
FORCE_KEYS = tuple(f"force_{name}_n" for name in FORCE_NAMES)

# The info table: the kernel's info row, entry by entry in row order, and the info dict
# built from it, in key order. (key, kind, size). Kinds: "f" float64, "b" bool (row
# entry != 0), "a" float64 array, "i" int64 code (row entry as written), "s"
# collision-surface code (row entry + 1 when a collision happened, else 0), "-" a row
# entry the envs read themselves and do not put in the dict.
INFO_ROW_FIELDS: tuple[tuple[str, str, int], ...] = (
    ("cost", "f", 1),
    ("episode_cost", "f", 1),
    ("clearance_m", "a", 4),
    ("min_clearance_m", "f", 1),
    ("unsafe", "b", 1),
    ("sphere_excursion_m", "f", 1),
    ("collision", "b", 1),
    ("collision_surface", "s", 1),  # kernel: SURFACES index, -1 none
    ("termination", "i", 1),  # kernel: TERM_* code
    ("action_clipped", "b", 1),
    ("accel_cmd", "a", 4),
    ("ref_pos_m", "a", 3),
    ("tracking_error_m", "f", 1),
    # world, N, mean over the step's substeps; the kernel writes them as one block
    *((key, "a", 3) for key in FORCE_KEYS),
    ("reward", "-", 1),
    ("bad_action_mask", "-", 1),  # bit i set when action entry i is NaN/inf (state untouched)
)


def _row_offsets() -> dict[str, int | slice]:
    out, start = {}, 0
    for key, kind, size in INFO_ROW_FIELDS:
        out[key] = slice(start, start + size) if kind == "a" else start
        start += size
    return out


INFO_ROW = _row_offsets()  # key -> row index (scalars) or slice (arrays)
INFO_SIZE = sum(size for _, _, size in INFO_ROW_FIELDS)

# Row offsets the kernel indexes by (module-level ints: numba folds them as constants).
I_COST = INFO_ROW["cost"]
I_EPCOST = INFO_ROW["episode_cost"]
I_CLEAR = INFO_ROW["clearance_m"].start
I_MINCLEAR = INFO_ROW["min_clearance_m"]
I_UNSAFE = INFO_ROW["unsafe"]
I_EXCURSION = INFO_ROW["sphere_excursion_m"]
I_COLLISION = INFO_ROW["collision"]
I_SURFACE = INFO_ROW["collision_surface"]
I_TERM = INFO_ROW["termination"]
I_CLIPPED = INFO_ROW["action_clipped"]
I_ACCEL = INFO_ROW["accel_cmd"].start
I_REFPOS = INFO_ROW["ref_pos_m"].start
I_TRACKERR = INFO_ROW["tracking_error_m"]
I_FORCES = INFO_ROW[FORCE_KEYS[0]].start  # the 5 x 3 block, in FORCE_NAMES order
N_FORCE_ENTRIES = 3 * len(FORCE_KEYS)
I_REWARD = INFO_ROW["reward"]
I_BADMASK = INFO_ROW["bad_action_mask"]
assert INFO_ROW[FORCE_KEYS[-1]].stop == I_FORCES + N_FORCE_ENTRIES  # one contiguous block

_FIELDS = tuple((k, kind, INFO_ROW[k]) for k, kind, _ in INFO_ROW_FIELDS if kind != "-")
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


# build_info is generated from the table (as dataclasses generates __init__): a loop over
# the table costs ~60 % more per call, and this runs every step of every single env.
_ONE_ENV_EXPR = {
    "f": "row[{w}]",
    "a": "row[{w.start}:{w.stop}]",
    "b": "row[{w}] != 0.0",
    "i": "_int64(row[{w}])",
    "s": "_int64(row[{w}] + 1.0) if row[{collision}] != 0.0 else _NO_SURFACE",
}
_BUILD_INFO_SOURCE = "def build_info(row):\n    return {\n" + "".join(
    f"        {k!r}: {_ONE_ENV_EXPR[kind].format(w=w, collision=I_COLLISION)},\n"
    for k, kind, w in _FIELDS
) + "    }\n"
_namespace: dict[str, Any] = {"_int64": np.int64, "_NO_SURFACE": _NO_SURFACE}
exec(_BUILD_INFO_SOURCE, _namespace)  # noqa: S102 (source built above from constants)
build_info = _namespace["build_info"]
build_info.__module__ = __name__
build_info.__doc__ = """One env's info from its info row: NumPy scalars (``float64``, ``int64``,
``bool``) and ``float64`` arrays (see ``INFO_SPEC``); row 0 of :func:`build_infos`.

:param row: ``(INFO_SIZE,)`` info row written by the kernel; arrays in the result are
    views into it, so pass an array the caller owns (a fresh copy).
"""
del _namespace


def info_fields(keys=None) -> tuple:
    """The rows of the info table that ``build_infos`` turns into keys: all (None) or those
    of ``keys`` (in the table's order).

    :raises ValueError: a key that is not an info key (named, with the allowed ones).
    """
    if keys is None:
        return _FIELDS
    unknown = sorted(set(keys) - set(INFO_KEYS))
    if unknown:
        raise ValueError(f"unknown info keys {unknown}; allowed: {list(INFO_KEYS)}")
    return tuple(f for f in _FIELDS if f[0] in set(keys))


def build_infos(rows: np.ndarray, fields: tuple = _FIELDS) -> dict[str, Any]:
    """Info arrays over N envs from their info rows (no ``_key`` masks): the value of
    each key is ``build_info``'s for each row, stacked (same dtype, a leading N axis).

    :param rows: ``(N, INFO_SIZE)`` info rows; the result holds views into them.
    :param fields: ``info_fields(keys)``: only those keys (default: every key).
    """
    collided = rows[:, I_COLLISION] != 0.0
    info: dict[str, Any] = {}
    for k, kind, w in fields:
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
