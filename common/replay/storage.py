"""Ring storage for joint transitions: arrays `[capacity, n_agents, ...]` plus a generation per slot.

A slot's generation is the global insert number of the row written there (unique, increasing), so a priority
update carrying the generation seen at sample time can tell whether the slot has been overwritten since.
Arrays are allocated with `np.zeros`, which the OS maps lazily: a 1M-slot table costs memory only as it fills.
"""

from __future__ import annotations

import numpy as np

from common.replay.schema import fields_for, validate_batch
from common.spec import EnvSpec


class RingStorage:
    """Fixed-capacity columnar storage; the remover picks slots, this class validates, writes and gathers."""

    def __init__(self, spec: EnvSpec, capacity: int) -> None:
        if int(capacity) != capacity or not 1 <= capacity < 2**31:
            raise ValueError(f"capacity must be an integer in [1, 2**31), got {capacity}")
        self.action_fields = spec.action_fields
        self.fields = fields_for(spec)
        fields = self.fields
        self.capacity = int(capacity)
        self.columns = {k: np.zeros((self.capacity, *f.shape), dtype=f.stored) for k, f in fields.items()}
        self.generation = np.full(self.capacity, -1, dtype=np.int64)
        self.size = 0

    def validate(self, rows: dict[str, np.ndarray]) -> int:
        """Leading size of a batch that fits this layout; ValueError saying what is wrong otherwise."""
        return validate_batch(rows, self.fields, self.action_fields)

    def write(self, slots: np.ndarray, generations: np.ndarray, rows: dict[str, np.ndarray]) -> None:
        """Write the last `len(slots)` rows of `rows` into `slots` (slots are distinct)."""
        n = len(slots)
        self.size += int(np.count_nonzero(self.generation[slots] < 0))
        for key, col in self.columns.items():
            src = np.asarray(rows[key])
            col[slots] = src[len(src) - n :]
        self.generation[slots] = generations

    def gather(self, slots: np.ndarray) -> dict[str, np.ndarray]:
        """Copies of the rows at `slots`, in the dtypes callers use (actions back to int64)."""
        return {
            k: np.take(col, slots, axis=0).astype(self.fields[k].returned, copy=False)
            for k, col in self.columns.items()
        }

    def state_dict(self) -> dict[str, np.ndarray]:
        """Copies of the written rows only (up to the highest slot ever written: a table that is not yet full
        saves what it holds, not its capacity), the full generation array and the size."""
        written = np.flatnonzero(self.generation >= 0)
        rows = int(written[-1]) + 1 if written.size else 0
        out = {f"storage/{k}": col[:rows].copy() for k, col in self.columns.items()}
        out["storage/generation"] = self.generation.copy()
        out["storage/size"] = np.asarray(self.size, dtype=np.int64)
        return out

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None:
        for key, col in self.columns.items():
            src = np.asarray(d[f"storage/{key}"])
            if src.ndim != col.ndim or src.shape[0] > col.shape[0] or src.shape[1:] != col.shape[1:] \
                    or src.dtype != col.dtype:
                raise ValueError(
                    f"storage/{key}: got {src.shape} {src.dtype}, expected at most {col.shape} {col.dtype}"
                )
            col[: len(src)] = src
            col[len(src) :] = 0
        gen = np.asarray(d["storage/generation"])
        if gen.shape != self.generation.shape:
            raise ValueError(f"storage/generation: got shape {gen.shape}, expected {self.generation.shape}")
        written = np.flatnonzero(gen >= 0)
        if written.size and int(written[-1]) >= len(np.asarray(d["storage/obs"])):
            raise ValueError("storage: the generation array marks slots written that the saved rows do not hold")
        self.generation[...] = gen
        self.size = int(d["storage/size"])
