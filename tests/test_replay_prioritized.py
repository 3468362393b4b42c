"""Proportional PER: max priority for new data (ray#11750), raw |td| priorities (ptan#36), zero leaves."""

from __future__ import annotations

import numpy as np
import pytest

from tests.test_replay_fixtures import batch, filled, set_priorities, table


def test_new_transitions_get_the_max_priority_seen_not_a_constant() -> None:
    rng = np.random.default_rng(0)
    t = table(kind="per", capacity=20, alpha=0.6, eps=1e-6)
    slots, _ = t.insert(batch(5, rng))
    np.testing.assert_array_equal(t.sampler.tree.leaves(slots), 1.0)  # max starts at 1.0
    set_priorities(t, np.array([0.5, 7.0, 0.1, 3.0, 2.0]))
    slots, _ = t.insert(batch(3, rng))
    np.testing.assert_allclose(t.sampler.tree.leaves(slots), (7.0 + 1e-6) ** 0.6)
    set_priorities(t, np.full(8, 0.01))  # max never decreases
    slots, _ = t.insert(batch(1, rng))
    np.testing.assert_allclose(t.sampler.tree.leaves(slots), (7.0 + 1e-6) ** 0.6)


def test_priority_is_raw_abs_td_plus_eps_to_the_alpha() -> None:
    rng = np.random.default_rng(1)
    t = filled("per", 6, rng, alpha=0.5, eps=0.1)
    td = np.array([-2.0, 0.0, 1.0, 4.0, -0.5, 9.0])  # signed td is taken as |td|
    set_priorities(t, td)
    np.testing.assert_allclose(t.sampler.tree.leaves(np.arange(6)), (np.abs(td) + 0.1) ** 0.5)


def test_zero_priority_slots_are_never_sampled() -> None:
    rng = np.random.default_rng(2)
    t = filled("per", 333, rng, eps=0.0)
    td = np.where(rng.random(333) < 0.7, 0.0, rng.random(333) * 1e-8)
    td[7] = 1e-300  # tiny but positive, next to zeros
    set_priorities(t, td)
    for _ in range(200):
        s = t.sample(256, rng)
        assert np.all(td[s.slots] > 0) and np.all(s.probabilities > 0)


def test_non_power_of_two_capacity_gives_correct_indices() -> None:
    rng = np.random.default_rng(3)
    cap = 77
    t = filled("per", cap, rng, eps=0.0)
    td = np.zeros(cap)
    td[cap - 1] = 5.0  # all mass on the last real leaf; padding leaves must never be returned
    td[10] = 1.0
    set_priorities(t, td)
    s = t.sample(1000, rng)
    assert set(s.slots.tolist()) <= {10, cap - 1}
    assert np.all(s.data["rew"][:, 0] == s.slots)  # row ids equal slots for the first fill


def test_all_zero_priorities_raise_a_clear_error() -> None:
    rng = np.random.default_rng(4)
    t = filled("per", 4, rng, eps=0.0)
    set_priorities(t, np.zeros(4))
    with pytest.raises(ValueError, match="total is 0"):
        t.sample(2, rng)


def test_nan_priority_is_rejected() -> None:
    rng = np.random.default_rng(5)
    t = filled("per", 4, rng)
    with pytest.raises(ValueError, match="finite"):
        set_priorities(t, np.array([1.0, np.nan, 1.0, 1.0]))
