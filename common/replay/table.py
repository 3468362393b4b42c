"""`Table`: Reverb's replay table (storage, sampler, remover, rate limiter) for joint transitions.

One slot holds all agents' step, so a sampled batch is already the joint batch the centralised critics need.
The table owns the bookkeeping every sampler shares: slot generations (priority updates for a slot overwritten
since it was sampled are dropped, as cpprb's `check_for_update` does), duplicate resolution in an update (the
last write wins), counters, importance weights, and the rate limiter. Single-threaded: a refused operation
raises `RateLimiterError` instead of blocking.

    table = make_table(cfg, spec)
    slots, generations = table.insert(batch)
    s = table.sample(256, rng, beta=0.4)
    table.update_priorities(s.slots, s.generations, np.abs(td))
"""

from __future__ import annotations

import numpy as np

from common.replay.batch import SampleBatch, importance_weights
from common.replay.rate_limiter import RateLimiter, RateLimiterError
from common.replay.remover import Fifo
from common.replay.samplers.base import Sampler, check_priorities, last_wins
from common.replay.storage import RingStorage

_EMPTY = np.zeros(0, dtype=np.int64)


class Table:
    """A replay table; see the module docstring. Build one with `make_table(cfg, spec)`."""

    def __init__(
        self, storage: RingStorage, sampler: Sampler, remover: Fifo, rate_limiter: RateLimiter
    ) -> None:
        if sampler.capacity != storage.capacity:
            raise ValueError(f"sampler capacity {sampler.capacity} != storage capacity {storage.capacity}")
        if rate_limiter.min_size_to_sample > storage.capacity:
            raise RateLimiterError(
                f"min_size_to_sample ({rate_limiter.min_size_to_sample}) exceeds capacity "
                f"({storage.capacity}): the table could never be sampled"
            )
        self.storage, self.sampler, self.remover, self.rate_limiter = storage, sampler, remover, rate_limiter
        self.inserts_total = 0
        self.samples_total = 0

    @property
    def capacity(self) -> int:
        return self.storage.capacity

    @property
    def size(self) -> int:
        return self.storage.size

    def can_insert(self, n: int) -> bool:
        return self.rate_limiter.can_insert(n, self.size)

    def can_sample(self, n: int) -> bool:
        return self.rate_limiter.can_sample(n, self.size)

    def insert(self, batch: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Insert B joint transitions; return slots and generations written (the last min(B, capacity))."""
        n = self.storage.validate(batch)
        if n == 0:
            return _EMPTY, _EMPTY
        if not self.can_insert(n):
            self.rate_limiter.check_request(n, inserting=True)
            raise RateLimiterError(f"insert of {n} refused, sample first. {self.rate_limiter.describe()}")
        slots, generations = self.remover.slots_for(self.inserts_total, n, self.capacity)
        self.storage.write(slots, generations, batch)
        self.sampler.insert(slots)
        self.rate_limiter.record_insert(n)
        self.inserts_total += n
        return slots, generations

    def sample(self, batch_size: int, rng: np.random.Generator, beta: float = 0.4) -> SampleBatch:
        """Draw `batch_size` transitions (with replacement) with their sample info and importance weights."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if not self.can_sample(batch_size):
            self.rate_limiter.check_request(batch_size, inserting=False)
            raise RateLimiterError(
                f"sample of {batch_size} refused (size {self.size}). {self.rate_limiter.describe()}"
            )
        slots, probabilities = self.sampler.sample(batch_size, rng)
        weights = importance_weights(probabilities, self.size, beta)
        self.rate_limiter.record_sample(batch_size)
        self.samples_total += batch_size
        return SampleBatch(
            data=self.storage.gather(slots),
            slots=slots,
            generations=self.storage.generation[slots],
            probabilities=probabilities,
            weights=weights,
        )

    def update_priorities(self, slots: np.ndarray, generations: np.ndarray, priorities: np.ndarray) -> int:
        """Set raw priorities |td| for sampled slots; return how many distinct slots were updated.

        Entries whose generation differs from the slot's current one (overwritten since sampling) are ignored;
        for a slot given several times the last entry wins.
        """
        slots = np.asarray(slots, dtype=np.int64).reshape(-1)
        generations = np.asarray(generations, dtype=np.int64).reshape(-1)
        priorities = check_priorities(priorities).reshape(-1)
        if not len(slots) == len(generations) == len(priorities):
            raise ValueError(
                f"lengths differ: {len(slots)} slots, {len(generations)} generations, "
                f"{len(priorities)} priorities"
            )
        if slots.size and (slots.min() < 0 or slots.max() >= self.capacity):
            raise ValueError(f"slots must be in [0, {self.capacity})")
        fresh = self.storage.generation[slots] == generations
        unique, values = last_wins(slots[fresh], priorities[fresh])
        self.sampler.update(unique, values)
        return int(unique.size)

    def state_dict(self) -> dict[str, np.ndarray]:
        """A snapshot (copies) of everything as numpy arrays, so `np.savez(allow_pickle=False)` holds it."""
        out = {
            "table/kind": np.asarray(self.sampler.name),
            "table/capacity": np.asarray(self.capacity, dtype=np.int64),
            "table/inserts_total": np.asarray(self.inserts_total, dtype=np.int64),
            "table/samples_total": np.asarray(self.samples_total, dtype=np.int64),
        }
        for part in (self.storage, self.sampler, self.rate_limiter):
            out.update(part.state_dict())
        return out

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None:
        """Restore exactly what `state_dict` saved; ValueError if it is for another kind or capacity."""
        kind, capacity = str(d["table/kind"]), int(d["table/capacity"])
        if kind != self.sampler.name or capacity != self.capacity:
            raise ValueError(
                f"state is for a {kind!r} table of capacity {capacity}, "
                f"this is {self.sampler.name!r} with capacity {self.capacity}"
            )
        for part in (self.storage, self.sampler, self.rate_limiter):
            part.load_state_dict(d)
        self.inserts_total = int(d["table/inserts_total"])
        self.samples_total = int(d["table/samples_total"])
