"""Rate limiters with Reverb's semantics: when a table may be sampled, and when it may take more data.

Counters: `inserts` (rows ever inserted) and `samples` (rows ever drawn; a batch of B counts B), and the
table's live `size`. With spi = samples_per_insert, the tracked error is D = inserts * spi - samples.

`MinSize(n)`: inserts always allowed; a sample is allowed once size >= n.

`SampleToInsertRatio(spi, min_size_to_sample, error_buffer)`: with offset = spi * min_size_to_sample,
min_diff = offset - error_buffer and max_diff = offset + error_buffer,
- insert of n rows is allowed iff size + n <= min_size_to_sample (stage 1: filling up is free), or
  (inserts + n) * spi - samples <= max_diff;
- sample of n rows is allowed iff size >= min_size_to_sample and inserts * spi - (samples + n) >= min_diff.
So after the first `min_size_to_sample` rows, each inserted row pays for spi sampled rows, give or take
`error_buffer`. The constructor rejects settings that could deadlock (Reverb does the same): spi must be > 0,
min_size_to_sample >= 1, and error_buffer >= max(1, spi), else one insert could push D past max_diff while
one sample would push it below min_diff. A single request larger than the window (n * spi > 2 * error_buffer
for inserts past stage 1, n > 2 * error_buffer for samples) can never be granted; when the table is refused
such a request, `check_request` says so instead of "not now".

The table is single-threaded, so it does not block: `Table.insert` / `Table.sample` raise `RateLimiterError`
when the limiter refuses, and callers ask `can_insert` / `can_sample` first.
"""

from __future__ import annotations

import math

import numpy as np


class RateLimiterError(Exception):
    """A rate limiter refused an operation, or its settings would deadlock."""


class _Counting:
    """Counters and checkpointing shared by both limiters."""

    def __init__(self, min_size_to_sample: int) -> None:
        if int(min_size_to_sample) != min_size_to_sample or min_size_to_sample < 1:
            raise RateLimiterError(f"min_size_to_sample ({min_size_to_sample}) must be a positive integer")
        self.min_size_to_sample = int(min_size_to_sample)
        self.inserts = 0
        self.samples = 0

    def record_insert(self, n: int) -> None:
        self.inserts += int(n)

    def record_sample(self, n: int) -> None:
        self.samples += int(n)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {
            "limiter/inserts": np.asarray(self.inserts, np.int64),
            "limiter/samples": np.asarray(self.samples, np.int64),
        }

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None:
        self.inserts = int(d["limiter/inserts"])
        self.samples = int(d["limiter/samples"])


class MinSize(_Counting):
    """Block sampling until the table holds `min_size_to_sample` rows; never block inserts."""

    def can_insert(self, n: int, size: int) -> bool:
        return True

    def can_sample(self, n: int, size: int) -> bool:
        return size >= self.min_size_to_sample

    def check_request(self, n: int, inserting: bool) -> None:
        """Raise RateLimiterError if a refused request of `n` rows could never be granted (MinSize: never)."""

    def describe(self) -> str:
        return f"MinSize({self.min_size_to_sample}): inserts={self.inserts}, samples={self.samples}"


class SampleToInsertRatio(_Counting):
    """Keep samples per insert near `samples_per_insert`, within `error_buffer` (see the module docstring)."""

    def __init__(self, samples_per_insert: float, min_size_to_sample: int, error_buffer: float) -> None:
        super().__init__(min_size_to_sample)
        spi, eb = float(samples_per_insert), float(error_buffer)
        if not (math.isfinite(spi) and spi > 0):
            raise RateLimiterError(f"samples_per_insert ({samples_per_insert}) must be finite and > 0")
        if not math.isfinite(eb) or eb < max(1.0, spi):
            raise RateLimiterError(
                f"error_buffer ({error_buffer}) must be >= max(1, samples_per_insert) = {max(1.0, spi)}: "
                "with a smaller buffer a single insert can block sampling and a single sample can block "
                "inserts, which deadlocks"
            )
        self.samples_per_insert = spi
        self.error_buffer = eb
        offset = spi * self.min_size_to_sample
        self.min_diff = offset - eb
        self.max_diff = offset + eb

    @property
    def diff(self) -> float:
        return self.inserts * self.samples_per_insert - self.samples

    def can_insert(self, n: int, size: int) -> bool:
        if size + n <= self.min_size_to_sample:
            return True
        return (self.inserts + n) * self.samples_per_insert - self.samples <= self.max_diff

    def can_sample(self, n: int, size: int) -> bool:
        return size >= self.min_size_to_sample and self.diff - n >= self.min_diff

    def check_request(self, n: int, inserting: bool) -> None:
        need = n * self.samples_per_insert if inserting else float(n)
        if need > 2 * self.error_buffer:
            what = f"an insert of {n} rows" if inserting else f"a sample of {n} rows"
            raise RateLimiterError(
                f"{what} can never be granted: it moves inserts*spi - samples by {need}, more than the "
                f"whole window 2 * error_buffer = {2 * self.error_buffer}; raise error_buffer or use "
                "smaller batches"
            )

    def describe(self) -> str:
        return (
            f"SampleToInsertRatio(spi={self.samples_per_insert}, min_size={self.min_size_to_sample}, "
            f"error_buffer={self.error_buffer}): inserts*spi - samples = {self.diff}, "
            f"allowed window [{self.min_diff}, {self.max_diff}]"
        )


RateLimiter = MinSize | SampleToInsertRatio
