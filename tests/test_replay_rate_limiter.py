"""Rate limiters: Reverb's MinSize and SampleToInsertRatio semantics; constructors that refuse deadlocks."""

from __future__ import annotations

import numpy as np
import pytest

from common.replay import MinSize, RateLimiterError, SampleToInsertRatio, make_table
from tests.test_replay_fixtures import SPEC, batch, cfg, table


def test_min_size_blocks_sampling_until_size_and_never_blocks_inserts() -> None:
    lim = MinSize(3)
    assert lim.can_insert(10**6, 0)
    assert not lim.can_sample(1, 2) and lim.can_sample(1000, 3)


def test_sample_to_insert_ratio_thresholds_follow_the_documented_formula() -> None:
    lim = SampleToInsertRatio(samples_per_insert=2.0, min_size_to_sample=10, error_buffer=4.0)
    assert (lim.min_diff, lim.max_diff) == (16.0, 24.0)
    # stage 1: inserts up to min_size are free, sampling is blocked
    assert lim.can_insert(10, 0) and not lim.can_sample(1, 9)
    lim.record_insert(10)
    assert lim.diff == 20.0
    # stage 2: insert of n allowed iff (inserts + n) * spi - samples <= 24
    assert lim.can_insert(2, 10) and not lim.can_insert(3, 10)
    # sample of n allowed iff inserts * spi - (samples + n) >= 16
    assert lim.can_sample(4, 10) and not lim.can_sample(5, 10)
    lim.record_sample(4)
    assert lim.can_insert(4, 10) and not lim.can_insert(5, 10) and not lim.can_sample(1, 10)


@pytest.mark.parametrize(
    "spi, min_size, eb, message",
    [
        (2.0, 10, 1.5, "deadlock"),  # error_buffer < max(1, spi)
        (0.5, 10, 0.5, "deadlock"),  # error_buffer < 1
        (1.0, 10, -1.0, "deadlock"),
        (0.0, 10, 5.0, "samples_per_insert"),
        (-1.0, 10, 5.0, "samples_per_insert"),
        (float("nan"), 10, 5.0, "samples_per_insert"),
        (1.0, 0, 5.0, "min_size_to_sample"),
        (1.0, -3, 5.0, "min_size_to_sample"),
        (1.0, 2.5, 5.0, "min_size_to_sample"),
    ],
)
def test_settings_that_would_deadlock_are_rejected_with_a_reason(spi, min_size, eb, message: str) -> None:
    with pytest.raises(RateLimiterError, match=message):
        SampleToInsertRatio(spi, min_size, eb)


def test_min_size_must_be_positive() -> None:
    with pytest.raises(RateLimiterError, match="positive"):
        MinSize(0)


def test_make_table_validates_limiter_settings() -> None:
    with pytest.raises(RateLimiterError, match="error_buffer must be set"):
        make_table(cfg(samples_per_insert=4.0, error_buffer=None), SPEC)
    with pytest.raises(RateLimiterError, match="exceeds capacity"):
        make_table(cfg(capacity=10, min_size_to_sample=11), SPEC)


def test_table_raises_when_the_limiter_refuses() -> None:
    rng = np.random.default_rng(0)
    t = table(capacity=100, min_size_to_sample=10, samples_per_insert=1.0, error_buffer=8.0)
    with pytest.raises(RateLimiterError, match="refused"):
        t.sample(1, rng)
    t.insert(batch(10, rng))
    t.insert(batch(8, rng))
    with pytest.raises(RateLimiterError, match="refused"):
        t.insert(batch(1, rng))
    assert t.inserts_total == 18  # the refused insert wrote nothing
    t.sample(16, rng)
    with pytest.raises(RateLimiterError, match="refused"):
        t.sample(11, rng)


def test_requests_larger_than_the_window_are_reported_as_never_possible() -> None:
    rng = np.random.default_rng(1)
    t = table(capacity=100, min_size_to_sample=10, samples_per_insert=2.0, error_buffer=8.0)
    with pytest.raises(RateLimiterError, match="never"):
        t.insert(batch(20, rng))  # free in stage 1 but larger than the window: refused up front
    t.insert(batch(10, rng))
    with pytest.raises(RateLimiterError, match="never"):
        t.sample(17, rng)


def test_alternating_loop_keeps_the_ratio_within_the_error_buffer() -> None:
    rng = np.random.default_rng(2)
    spi, eb, min_size = 4.0, 40.0, 20
    t = table(capacity=64, min_size_to_sample=min_size, samples_per_insert=spi, error_buffer=eb)
    for _ in range(2000):
        progressed = False
        if t.can_insert(1):
            t.insert(batch(1, rng))
            progressed = True
        if t.can_sample(8):
            t.sample(8, rng)
            progressed = True
        assert progressed
        if t.inserts_total > min_size:
            err = (t.inserts_total - min_size) * spi - t.samples_total
            assert -eb - 8 <= err <= eb + spi
    assert t.samples_total > 0


def test_limiter_counters_survive_state_dict() -> None:
    rng = np.random.default_rng(3)
    t = table(capacity=50, min_size_to_sample=5, samples_per_insert=2.0, error_buffer=20.0)
    t.insert(batch(12, rng))
    t.sample(9, rng)
    restored = table(capacity=50, min_size_to_sample=5, samples_per_insert=2.0, error_buffer=20.0)
    restored.load_state_dict(t.state_dict())
    lim = restored.rate_limiter
    assert (lim.inserts, lim.samples) == (12, 9)
    assert restored.can_sample(5) == t.can_sample(5) and restored.can_insert(3) == t.can_insert(3)
