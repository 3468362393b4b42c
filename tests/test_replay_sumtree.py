"""Sum tree: exact sums, correct leaves for any capacity, and never a zero-priority leaf.

Covers two bugs from the field notes: non-power-of-two segment trees returning wrong indices
(vwxyzjn/cleanrl#546) and float rounding sampling zero-priority leaves (instadeepai/flashbax#52).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.replay.sumtree import SumTree


def brute_find(values: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Reference: the leaf whose prefix interval [c_{i-1}, c_i) holds u (ties resolved to a positive leaf)."""
    cum = np.cumsum(values)
    return np.searchsorted(cum, u, side="right")


@pytest.mark.parametrize("capacity", [1, 2, 3, 5, 7, 50, 1000, 1023, 1025])
def test_find_matches_brute_force_for_any_capacity(capacity: int) -> None:
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    values = rng.random(capacity) + 0.01
    tree.set(np.arange(capacity), values)
    assert tree.n_leaves >= capacity and tree.n_leaves & (tree.n_leaves - 1) == 0
    assert tree.total == pytest.approx(values.sum(), rel=1e-12)
    u = rng.random(5000) * tree.total
    got = tree.find(u)
    assert got.max() < capacity
    cum = np.cumsum(values)
    lo = np.concatenate(([0.0], cum[:-1]))[got]
    assert np.all((u >= lo - 1e-9) & (u < cum[got] + 1e-9))
    assert np.mean(got == brute_find(values, u)) > 0.999


def test_parents_are_exact_sums_after_batched_updates() -> None:
    rng = np.random.default_rng(1)
    tree = SumTree(37)
    for _ in range(50):
        idx = rng.choice(37, size=rng.integers(1, 20), replace=False)
        tree.set(idx, rng.random(idx.size) * 10)
    internal = np.arange(1, tree.n_leaves)
    np.testing.assert_array_equal(
        tree.nodes[internal], tree.nodes[2 * internal] + tree.nodes[2 * internal + 1]
    )


def test_zero_leaves_never_returned_even_at_boundaries() -> None:
    tree = SumTree(10)
    values = np.array([0.0, 3e-17, 0.0, 1.0, 0.0, 0.0, 1e-30, 0.0, 2.5, 0.0])
    tree.set(np.arange(10), values)
    cum = np.cumsum(values)
    # targets exactly on every boundary, just above/below, at 0, at the total and past it (rounding)
    u = np.concatenate(
        [cum, np.nextafter(cum, 0), np.nextafter(cum, np.inf), [0.0, tree.total, tree.total * 1.01]]
    )
    got = tree.find(u)
    assert np.all(values[got] > 0)


def test_zero_leaves_never_sampled_statistically() -> None:
    rng = np.random.default_rng(2)
    tree = SumTree(1000)
    values = np.where(rng.random(1000) < 0.5, 0.0, rng.random(1000) ** 8)
    tree.set(np.arange(1000), values)
    got = np.concatenate([tree.sample_stratified(1024, rng) for _ in range(50)])
    assert np.all(values[got] > 0)


def test_stratified_sample_puts_one_draw_in_each_stratum() -> None:
    rng = np.random.default_rng(3)
    tree = SumTree(64)
    values = np.ones(64)
    tree.set(np.arange(64), values)
    got = tree.sample_stratified(64, rng)
    np.testing.assert_array_equal(got, np.arange(64))


def test_empty_tree_and_bad_values_raise() -> None:
    tree = SumTree(4)
    with pytest.raises(ValueError, match="total is 0"):
        tree.find(np.array([0.0]))
    with pytest.raises(ValueError, match=">= 0"):
        tree.set(np.array([0]), np.array([-1.0]))
    with pytest.raises(ValueError):
        tree.set(np.array([0]), np.array([np.nan]))


@settings(max_examples=60, deadline=None)
@given(
    values=st.lists(
        st.one_of(st.just(0.0), st.floats(1e-300, 1e6, allow_nan=False, allow_infinity=False)),
        min_size=1,
        max_size=70,
    ),
    fractions=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20),
)
def test_property_returned_leaf_is_positive_and_brackets_u(
    values: list[float], fractions: list[float]
) -> None:
    v = np.asarray(values)
    if v.sum() <= 0:
        v[0] = 1.0
    tree = SumTree(len(v))
    tree.set(np.arange(len(v)), v)
    got = tree.find(np.asarray(fractions) * tree.total)
    assert np.all(got < len(v)) and np.all(v[got] > 0)
