"""Remover: which slot the next insert overwrites. FIFO is the only policy the ring storage needs.

Reverb names the removal policy separately from storage and sampler; keeping it as its own small object makes
the choice visible in `Table(...)` and leaves room for another (e.g. LIFO) without touching the samplers.
"""

from __future__ import annotations

import numpy as np


class Fifo:
    """First in, first out: global insert number g goes to slot g % capacity, overwriting the oldest."""

    name = "fifo"

    def slots_for(self, inserts_total: int, n: int, capacity: int) -> tuple[np.ndarray, np.ndarray]:
        """Slots and generations for `n` rows inserted after `inserts_total` earlier ones.

        Row i of the batch has generation `inserts_total + i`. When `n > capacity` only the last `capacity`
        rows survive (the earlier ones would be overwritten within the same call), so only their slots and
        generations are returned; the returned slots are always distinct.
        """
        first = inserts_total + max(0, n - capacity)
        generations = np.arange(first, inserts_total + n, dtype=np.int64)
        return generations % capacity, generations
