"""Table 8's six action fields and the flat index <-> fields mapping (mixed radix, first field most significant).

flat = ((((fly * 3 + speed) * 3 + recon) * 4 + intensity) * 3 + band) * n_radars + target

so with 7 radars `flat` runs over 5*3*3*4*3*7 = 3780 values, the paper's action count. The env decodes a
whole joint action with one table lookup (`decode_table`), which is why the table is built once per radar count.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from gymnasium import spaces

FIELD_NAMES = ("fly", "speed", "recon", "intensity", "band", "target")
FLY_NAMES = ("forward", "backward", "left", "right", "hover")
SPEED_NAMES = ("low", "medium", "high")
RECON_NAMES = ("left_front", "front", "right_front")
INTENSITY_NAMES = ("off", "low", "medium", "high")
BAND_NAMES = ("low", "medium", "high")

FORWARD, BACKWARD, LEFT, RIGHT, HOVER = range(5)


def field_sizes(n_radars: int) -> tuple[int, ...]:
    """Sizes of (fly, speed, recon, intensity, band, target)."""
    return (5, 3, 3, 4, 3, int(n_radars))


def n_actions(n_radars: int) -> int:
    return int(np.prod(field_sizes(n_radars)))


def encode_action(fields: np.ndarray | tuple[int, ...] | list[int], n_radars: int) -> np.ndarray | int:
    """Fields -> flat index. `fields` is (6,) or (..., 6); returns an int or an int64 array of shape (...)."""
    f = np.asarray(fields, dtype=np.int64)
    sizes = field_sizes(n_radars)
    if f.shape[-1] != len(sizes) or np.any(f < 0) or np.any(f >= np.asarray(sizes)):
        raise ValueError(f"action fields {f.tolist()} out of range for sizes {sizes}")
    flat = np.zeros(f.shape[:-1], np.int64)
    for k, size in enumerate(sizes):
        flat = flat * size + f[..., k]
    return int(flat) if flat.ndim == 0 else flat


def decode_action(flat: int | np.ndarray, n_radars: int) -> np.ndarray:
    """Flat index (or array of them) -> int64 fields of shape (..., 6)."""
    a = np.asarray(flat, dtype=np.int64)
    if np.any(a < 0) or np.any(a >= n_actions(n_radars)):
        raise ValueError(f"flat action {a.tolist()} out of range [0, {n_actions(n_radars)})")
    return decode_table(n_radars)[a]


@lru_cache(maxsize=8)
def decode_table(n_radars: int) -> np.ndarray:
    """(n_actions, 6) int64 table: row `flat` holds its fields. Read-only, shared between envs."""
    sizes = field_sizes(n_radars)
    grids = np.meshgrid(*[np.arange(s) for s in sizes], indexing="ij")
    table = np.stack([g.ravel() for g in grids], axis=1).astype(np.int64)
    table.setflags(write=False)
    return table


def action_space(n_radars: int, factored: bool) -> spaces.Space:
    sizes = field_sizes(n_radars)
    return spaces.MultiDiscrete(np.array(sizes, np.int64)) if factored else spaces.Discrete(n_actions(n_radars))


def noop_fields() -> np.ndarray:
    """The action an agent missing from the step's dict gets: hover, low speed, look ahead, no jamming."""
    return np.array([HOVER, 0, 1, 0, 0, 0], np.int64)
