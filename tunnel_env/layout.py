"""The observation's named layout: one float32 vector, published so no one counts indices.

All vectors are in the world frame (x along the tunnel, z up). ``*_rel_m`` fields are
relative to the vehicle centre: add ``pos_m`` to get world positions.

    from tunnel_env.layout import ObsLayout
    layout = env.unwrapped.obs_layout        # ObsLayout
    p = obs[layout["pos_m"]]                 # slice by name
    ref = layout.ref_rel(obs)                # (lookahead_steps + 1, 3), row i = p_ref(k+i) - p(k)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

# (name, size, meaning); the reference look-ahead goes last, its size set by the horizon.
_FIXED_FIELDS: tuple[tuple[str, int, str], ...] = (
    ("pos_m", 3, "vehicle centre position, world frame"),
    ("vel_mps", 3, "vehicle centre velocity, world frame"),
    ("euler_rad", 3, "roll, pitch, yaw (ZYX convention)"),
    ("omega_radps", 3, "body angular rates p, q, r"),
    ("last_action", 4, "previous (clipped) action in [-1, 1]"),
    ("clearance_m", 4, "envelope clearance to ground, ceiling, wall_left (y=0), wall_right (y=W)"),
    ("sphere_center_rel_m", 3, "Case I safe-sphere centre minus pos_m (zeros when no sphere)"),
    ("sphere_vel_mps", 3, "Case I safe-sphere centre velocity (zeros when no sphere)"),
    ("sphere_radius_m", 1, "Case I safe-sphere radius, 0 when the task has no sphere"),
)


@dataclass(frozen=True)
class ObsLayout:
    lookahead_steps: int

    @property
    def fields(self) -> tuple[tuple[str, int, str], ...]:
        n = self.lookahead_steps + 1
        return _FIXED_FIELDS + (
            ("ref_rel_m", 3 * n, f"reference p_ref(k+i) - pos_m for i = 0..{n - 1}, row-major (i, xyz)"),
        )

    @cached_property  # built once: lookups sit on every controller's hot path
    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, size, _ in self.fields:
            out[name] = slice(start, start + size)
            start += size
        return out

    @cached_property
    def size(self) -> int:
        return sum(size for _, size, _ in self.fields)

    def __getitem__(self, name: str) -> slice:
        try:
            return self.slices[name]
        except KeyError:
            raise KeyError(f"no observation field {name!r}; fields: {list(self.slices)}") from None

    def ref_rel(self, obs: np.ndarray) -> np.ndarray:
        """Reference look-ahead as (..., lookahead_steps + 1, 3), relative to pos_m."""
        obs = np.asarray(obs)
        return obs[..., self["ref_rel_m"]].reshape(*obs.shape[:-1], self.lookahead_steps + 1, 3)

    def describe(self) -> str:
        """Markdown table of the layout (used in docs)."""
        rows = ["| field | indices | meaning |", "|---|---|---|"]
        for name, _, meaning in self.fields:
            s = self[name]
            rows.append(f"| `{name}` | {s.start}:{s.stop} | {meaning} |")
        return "\n".join(rows)
