"""What a sampler must do, and the small helpers every prioritised sampler shares.

A sampler decides which slots a batch draws and reports, for each draw, the probability it used (the number
importance weights are computed from). The `Table` owns staleness: by the time `update` is called, slots are
distinct, live and not overwritten since they were sampled; priorities are raw |td|.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Sampler(Protocol):
    """Reverb's item selector, for a table whose live slots are known to the sampler through `insert`."""

    name: str
    capacity: int

    def insert(self, slots: np.ndarray) -> None:
        """Slots just written (new or overwritten, distinct); prioritised samplers give them max priority."""

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """`n` slots (int64) and the per-draw probability of each (float64)."""

    def update(self, slots: np.ndarray, priorities: np.ndarray) -> None:
        """New raw priorities |td| for distinct live slots."""

    def probabilities(self) -> np.ndarray:
        """Per-draw probability of every slot `[capacity]` (0 for empty slots); sums to 1 over live slots."""

    def state_dict(self) -> dict[str, np.ndarray]: ...

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None: ...


def last_wins(slots: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """De-duplicate `slots`, keeping the value of each slot's last occurrence (a later write wins)."""
    slots = np.asarray(slots, dtype=np.int64)
    values = np.asarray(values)
    rev_unique, rev_first = np.unique(slots[::-1], return_index=True)
    return rev_unique, values[::-1][rev_first]


def check_priorities(priorities: np.ndarray) -> np.ndarray:
    """Raw priorities as float64 |td|; raise ValueError on NaN or infinity (they would poison every sum)."""
    p = np.abs(np.asarray(priorities, dtype=np.float64))
    if not np.isfinite(p).all():
        raise ValueError("priorities must be finite")
    return p


def check_alpha_eps(alpha: float, eps: float) -> None:
    if not (np.isfinite(alpha) and alpha >= 0):
        raise ValueError(f"alpha must be finite and >= 0, got {alpha}")
    if not (np.isfinite(eps) and eps >= 0):
        raise ValueError(f"eps must be finite and >= 0, got {eps}")


def load_array(d: dict[str, np.ndarray], key: str, like: np.ndarray) -> np.ndarray:
    """`d[key]` checked against `like`'s shape and dtype, so a checkpoint from another config fails loudly."""
    arr = np.asarray(d[key])
    if arr.shape != like.shape or arr.dtype != like.dtype:
        raise ValueError(f"{key}: got {arr.shape} {arr.dtype}, expected {like.shape} {like.dtype}")
    return arr
