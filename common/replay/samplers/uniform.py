"""Uniform sampler: every live slot equally likely, P = 1/size, so importance weights are all ones."""

from __future__ import annotations

import numpy as np


class UniformSampler:
    """Draws with replacement among live slots; FIFO storage keeps them at `[0, size)`."""

    name = "uniform"

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self.live = np.zeros(self.capacity, dtype=bool)
        self.size = 0
        self.prefix = True  # live slots are exactly [0, size), as FIFO storage keeps them

    def insert(self, slots: np.ndarray) -> None:
        self.size += int(np.count_nonzero(~self.live[slots]))
        self.live[slots] = True
        self.prefix = self.prefix and bool((slots < self.size).all())

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        if self.size == 0:
            raise ValueError("cannot sample from an empty table")
        slots = rng.integers(0, self.size, n)
        if not self.prefix:
            slots = np.flatnonzero(self.live)[slots]
        return slots, np.full(n, 1.0 / self.size)

    def update(self, slots: np.ndarray, priorities: np.ndarray) -> None:
        """Priorities do not change uniform sampling."""

    def probabilities(self) -> np.ndarray:
        return np.where(self.live, 1.0 / max(self.size, 1), 0.0)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"sampler/live": self.live.copy()}

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None:
        live = np.asarray(d["sampler/live"], dtype=bool)
        if live.shape != self.live.shape:
            raise ValueError(f"sampler/live: got shape {live.shape}, expected {self.live.shape}")
        self.live[...] = live
        self.size = int(np.count_nonzero(live))
        self.prefix = bool(live[: self.size].all())
