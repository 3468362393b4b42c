"""Ring storage and FIFO remover: overwrite order, wrap-around, oversized batches, generations, validation."""

from __future__ import annotations

import numpy as np
import pytest

from tests.test_replay_fixtures import FACTORED, KINDS, batch, table


def row_ids(t, slots: np.ndarray) -> np.ndarray:
    return t.storage.columns["rew"][slots, 0].astype(np.int64)


@pytest.mark.parametrize("kind", KINDS)
def test_fifo_overwrites_oldest_and_wraps(kind: str) -> None:
    rng = np.random.default_rng(0)
    t = table(kind=kind, capacity=10)
    s1, g1 = t.insert(batch(7, rng, start=0))
    np.testing.assert_array_equal(s1, np.arange(7))
    s2, g2 = t.insert(batch(6, rng, start=7))  # crosses the end: slots 7, 8, 9, 0, 1, 2
    np.testing.assert_array_equal(s2, [7, 8, 9, 0, 1, 2])
    np.testing.assert_array_equal(np.concatenate([g1, g2]), np.arange(13))
    assert t.size == 10 and t.inserts_total == 13
    # the live rows are the 10 newest: ids 3..12; slot 0 holds id 10
    assert sorted(row_ids(t, np.arange(10))) == list(range(3, 13))
    assert row_ids(t, np.array([0]))[0] == 10
    np.testing.assert_array_equal(t.storage.generation, row_ids(t, np.arange(10)))


@pytest.mark.parametrize("kind", KINDS)
def test_batch_larger_than_capacity_keeps_the_last_capacity_rows(kind: str) -> None:
    rng = np.random.default_rng(1)
    t = table(kind=kind, capacity=8)
    t.insert(batch(3, rng, start=0))
    slots, gens = t.insert(batch(21, rng, start=3))  # rows 3..23; only 16..23 survive
    assert len(slots) == 8 and len(set(slots.tolist())) == 8
    np.testing.assert_array_equal(gens, np.arange(16, 24))
    np.testing.assert_array_equal(slots, gens % 8)
    np.testing.assert_array_equal(row_ids(t, slots), gens)
    assert t.size == 8 and t.inserts_total == 24
    s = t.sample(32, rng)
    assert np.all(s.data["rew"][:, 0] >= 16)


def test_generations_unique_and_monotonic_across_wraps() -> None:
    rng = np.random.default_rng(2)
    t = table(capacity=5)
    seen = []
    for n in [2, 4, 5, 1, 7, 3]:
        seen.append(t.insert(batch(n, rng))[1])
    gens = np.concatenate(seen)
    assert np.all(np.diff(gens) > 0)


def test_gather_returns_insert_dtypes_and_values() -> None:
    rng = np.random.default_rng(3)
    t = table(spec=FACTORED, capacity=6)
    b = batch(6, rng, spec=FACTORED)
    t.insert(b)
    assert t.storage.columns["act"].dtype == np.int16
    s = t.sample(20, rng)
    assert s.data["act"].dtype == np.int64 and s.data["act"].shape == (20, 2, 3)
    assert s.data["obs"].shape == (20, 2, 5) and s.data["obs"].dtype == np.float32
    for key, arr in b.items():
        np.testing.assert_array_equal(s.data[key], arr[s.slots].astype(s.data[key].dtype))


def test_empty_insert_is_a_no_op() -> None:
    t = table(capacity=4)
    slots, gens = t.insert(batch(0, np.random.default_rng(4)))
    assert slots.size == 0 and gens.size == 0 and t.size == 0 and t.inserts_total == 0


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda b: b.pop("rew"), "keys"),
        (lambda b: b.update(extra=np.zeros(3)), "keys"),
        (lambda b: b.update(obs=b["obs"][:, :, :5]), "shape"),
        (lambda b: b.update(rew=b["rew"][:2]), "leading size"),
        (lambda b: b.update(act=b["act"].astype(np.float32)), "dtype"),
        (lambda b: b.update(terminated=b["terminated"].astype(np.int8)), "dtype"),
        (lambda b: b["act"].__setitem__((0, 0, 0), 5), "outside"),
        (lambda b: b["act"].__setitem__((0, 0, 0), -1), "outside"),
        (lambda b: b["obs"].__setitem__((1, 1, 1), np.nan), "non-finite"),
        (lambda b: b["rew"].__setitem__((1, 1), np.inf), "non-finite"),
    ],
)
def test_invalid_batches_are_rejected_before_anything_is_written(mutate, message: str) -> None:
    t = table(capacity=4)
    b = batch(3, np.random.default_rng(5))
    mutate(b)
    with pytest.raises(ValueError, match=message):
        t.insert(b)
    assert t.size == 0 and t.inserts_total == 0


def test_capacity_must_be_positive() -> None:
    with pytest.raises(ValueError, match="capacity"):
        table(capacity=0)
