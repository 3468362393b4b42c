"""Cluster-stratified sampler (ECL-MAD3PG Sec. 3.2): strata, allocation, layout, masses and reclustering.

Each test checks one claim of the algorithm written out in `common/replay/samplers/clustered.py`.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.replay.samplers import kmeans
from common.replay.samplers.clustered import ClusteredSampler
from common.replay.samplers.strata import DenseStrata
from tests.test_replay_fixtures import batch, filled, set_priorities, table

K = 6


def clustered(capacity: int, rng: np.random.Generator, td: np.ndarray | None = None, **kw: object):
    t = filled("clustered", capacity, rng, n_strata=K, **kw)
    if td is not None:
        set_priorities(t, td)
    t.sample(1, rng)  # first sample clusters
    return t


def brute_force_check(sampler: ClusteredSampler, size: int) -> None:
    """Invariants against a recompute from scratch."""
    sampler.strata.check()
    live = sampler.strata.live()
    assert sorted(live.tolist()) == list(range(size))
    label = sampler.strata.label
    exact = np.bincount(label[live], weights=sampler.p[live], minlength=sampler.k)
    np.testing.assert_allclose(sampler.mass, exact, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(sampler.strata.cnt, np.bincount(label[live], minlength=sampler.k))


def test_strata_ordered_by_characteristic_value_with_top_label_highest() -> None:
    rng = np.random.default_rng(0)
    t = clustered(300, rng, 10.0 ** rng.uniform(-4, 2, 300))
    s = t.sampler
    lam = s.characteristic_values
    nonempty = s.strata.cnt > 0
    assert nonempty[-1] and np.all(np.diff(lam[nonempty]) > 0)
    # empty strata, if any, are at the bottom
    assert np.all(np.diff(nonempty.astype(int)) >= 0)
    # lambda_c is the mean priority of its members
    for c in np.flatnonzero(nonempty):
        members = s.strata.members[c, : s.strata.cnt[c]]
        assert lam[c] == pytest.approx(s.p[members].mean(), rel=1e-12)
    # strata are intervals of priority: every member of c+1 outranks every member of c
    lows = [s.p[s.strata.members[c, : s.strata.cnt[c]]].min() for c in np.flatnonzero(nonempty)]
    highs = [s.p[s.strata.members[c, : s.strata.cnt[c]]].max() for c in np.flatnonzero(nonempty)]
    assert all(h < lo for h, lo in zip(highs[:-1], lows[1:], strict=True))


def test_kmeans_recovers_separated_groups() -> None:
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(m, 0.1, 200) for m in (-5.0, 0.0, 4.0)])
    centroids = kmeans.fit(x, 3, 10)
    np.testing.assert_allclose(centroids, [-5.0, 0.0, 4.0], atol=0.05)
    np.testing.assert_array_equal(kmeans.assign(x, centroids), np.repeat([0, 1, 2], 200))


def test_batch_counts_are_floor_or_ceil_and_average_to_the_mass_share() -> None:
    rng = np.random.default_rng(2)
    t = clustered(400, rng, 10.0 ** rng.uniform(-4, 2, 400))
    s = t.sampler
    b = 64
    share = b * s.mass / s.mass.sum()
    total = np.zeros(K)
    n_batches = 4000
    for _ in range(n_batches):
        counts = s.allocate(b, rng)
        assert counts.sum() == b
        assert np.all((counts == np.floor(share)) | (counts == np.ceil(share)))
        total += counts
    frac = share - np.floor(share)
    stderr = np.sqrt(frac * (1 - frac) / n_batches) + 1e-12
    assert np.all(np.abs(total / n_batches - share) < 5 * stderr + 1e-9)


def test_batch_layout_is_highest_lambda_first_and_counts_match_allocation() -> None:
    rng = np.random.default_rng(3)
    t = clustered(200, rng, 10.0 ** rng.uniform(-3, 1, 200))
    labels = t.sampler.strata.label
    for _ in range(20):
        s = t.sample(128, rng)
        drawn = labels[s.slots]
        assert np.all(np.diff(drawn) <= 0)
        share = 128 * t.sampler.mass / t.sampler.mass.sum()
        counts = np.bincount(drawn, minlength=K)
        assert np.all((counts == np.floor(share)) | (counts == np.ceil(share)))


def test_every_nonempty_stratum_is_reached_even_below_half_a_draw() -> None:
    rng = np.random.default_rng(4)
    # 5 slots with huge priority and 495 tiny ones: with B=8 the tiny strata get far below half a draw each
    td = np.where(np.arange(500) < 5, 1e3, 10.0 ** rng.uniform(-6, -5, 500))
    t = clustered(500, rng, td)
    s = t.sampler
    share = 8 * s.mass / s.mass.sum()
    nonempty = s.strata.cnt > 0
    assert np.any(share[nonempty] < 0.5)  # deterministic rounding would never draw these
    reached = np.zeros(K, dtype=bool)
    for _ in range(20000):
        reached[s.strata.label[t.sample(8, rng).slots]] = True
        if reached[nonempty].all():
            break
    assert reached[nonempty].all()


def test_masses_stay_exact_under_random_inserts_updates_overwrites() -> None:
    rng = np.random.default_rng(5)
    cap = 97
    t = table(kind="clustered", capacity=cap, n_strata=5, recluster_every=7)
    t.insert(batch(60, rng))
    for step in range(300):
        op = rng.integers(3)
        if op == 0:
            t.insert(batch(int(rng.integers(1, 40)), rng))
        elif op == 1 and t.size:
            s = t.sample(int(rng.integers(1, 50)), rng)
            stale = rng.random(len(s.slots)) < 0.2  # some updates refer to older generations
            t.update_priorities(s.slots, s.generations - stale, rng.exponential(1.0, len(s.slots)) ** 3)
        elif t.size:  # duplicates within one update call
            slots = rng.integers(0, t.size, 30)
            t.update_priorities(slots, t.storage.generation[slots], rng.random(30) * 5)
        if step % 10 == 0:
            brute_force_check(t.sampler, t.size)
    brute_force_check(t.sampler, t.size)


def test_duplicate_slots_in_one_update_last_write_wins_and_mass_is_consistent() -> None:
    rng = np.random.default_rng(6)
    t = clustered(20, rng, np.linspace(0.01, 2, 20))
    slots = np.array([3, 3, 7, 3, 7])
    applied = t.update_priorities(slots, t.storage.generation[slots], np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    assert applied == 2
    s = t.sampler
    assert s.p[3] == pytest.approx((4.0 + 1e-6) ** 0.6) and s.p[7] == pytest.approx((5.0 + 1e-6) ** 0.6)
    brute_force_check(s, 20)


def test_new_inserts_land_in_top_stratum_at_max_priority() -> None:
    rng = np.random.default_rng(7)
    t = clustered(100, rng)
    td = 10.0 ** rng.uniform(-3, 0.5, 100)
    td[50] = 2.5
    set_priorities(t, td)
    t.sampler.recluster()
    assert np.count_nonzero(t.sampler.strata.cnt) > 2
    max_raw = t.sampler.max_raw
    assert max_raw == td.max() + 1e-6 and max_raw > 1.0
    slots, _ = t.insert(batch(5, rng))  # overwrites slots 0..4, which sat in various strata
    s = t.sampler
    assert np.all(s.strata.label[slots] == K - 1)
    np.testing.assert_allclose(s.p[slots], max_raw**0.6)
    brute_force_check(s, 100)


def test_max_priority_starts_at_one_and_never_decreases() -> None:
    rng = np.random.default_rng(8)
    t = table(kind="clustered", capacity=10)
    slots, _ = t.insert(batch(4, rng))
    np.testing.assert_allclose(t.sampler.p[slots], 1.0)
    set_priorities(t, np.full(4, 0.01))
    slots, _ = t.insert(batch(2, rng))
    np.testing.assert_allclose(t.sampler.p[slots], 1.0)


def test_reclustering_happens_every_recluster_every_updates_and_at_first_sample() -> None:
    rng = np.random.default_rng(9)
    t = filled("clustered", 50, rng, recluster_every=4)
    assert t.sampler.n_reclusters == 0
    t.sample(8, rng)
    assert t.sampler.n_reclusters == 1
    t.sample(8, rng)
    assert t.sampler.n_reclusters == 1  # only the first sample clusters
    history = []
    for _ in range(12):
        s = t.sample(8, rng)
        t.update_priorities(s.slots, s.generations, rng.random(8))
        history.append(t.sampler.n_reclusters)
    assert history == [1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4]


def test_update_changes_stratum_mass_at_once_without_moving_the_slot() -> None:
    rng = np.random.default_rng(10)
    t = clustered(60, rng, 10.0 ** rng.uniform(-3, 1, 60))
    s = t.sampler
    slot = int(s.strata.members[0, 0])  # a slot in the lowest stratum
    before, old_p = s.mass.copy(), s.p[slot]
    t.update_priorities(np.array([slot]), t.storage.generation[[slot]], np.array([100.0]))
    assert s.strata.label[slot] == 0
    assert s.mass[0] - before[0] == pytest.approx((100.0 + 1e-6) ** 0.6 - old_p, rel=1e-9)
    assert s.mass[0] > before[0] and np.array_equal(s.mass[1:], before[1:])


def test_fit_on_subsample_still_assigns_every_slot() -> None:
    rng = np.random.default_rng(11)
    t = clustered(500, rng, 10.0 ** rng.uniform(-3, 1, 500), cluster_fit_sample=40)
    assert t.sampler.strata.cnt.sum() == 500
    brute_force_check(t.sampler, 500)


def test_all_equal_priorities_give_one_stratum_and_uniform_sampling() -> None:
    rng = np.random.default_rng(12)
    t = clustered(30, rng)
    assert np.count_nonzero(t.sampler.strata.cnt) == 1 and t.sampler.strata.cnt[-1] == 30
    s = t.sample(64, rng, beta=1.0)
    np.testing.assert_allclose(s.probabilities, 1 / 30)
    np.testing.assert_array_equal(s.weights, 1.0)


def test_constructor_validates() -> None:
    with pytest.raises(ValueError, match="eps > 0"):
        ClusteredSampler(10, eps=0.0)
    with pytest.raises(ValueError, match="n_strata"):
        ClusteredSampler(10, n_strata=0)
    with pytest.raises(ValueError, match="recluster_every"):
        ClusteredSampler(10, recluster_every=0)


@pytest.mark.parametrize("k", [1, 2, 5, 32, 40])
def test_assign_equals_searchsorted_on_midpoints(k: int) -> None:
    rng = np.random.default_rng(13)
    x = rng.normal(size=5000)
    centroids = np.sort(rng.normal(size=k))
    centroids[k // 2 :: 7] = centroids[k // 2]  # duplicates, as an empty stratum leaves them
    centroids.sort()
    mids = 0.5 * (centroids[1:] + centroids[:-1])
    np.testing.assert_array_equal(kmeans.assign(x, centroids), np.searchsorted(mids, x))
    np.testing.assert_array_equal(kmeans.assign(mids, centroids), np.searchsorted(mids, mids))


def test_dense_strata_moves_and_rebuilds_stay_consistent_for_any_live_set() -> None:
    rng = np.random.default_rng(14)
    strata = DenseStrata(4, 300)
    live = np.sort(rng.choice(300, 120, replace=False))  # not a prefix
    strata.rebuild(live, rng.integers(0, 4, live.size))
    strata.check()
    for _ in range(200):
        slots = rng.choice(300, int(rng.integers(1, 60)), replace=False)
        strata.move(slots, int(rng.integers(0, 4)))
        strata.check()
    before = set(strata.live().tolist())
    prefix = np.arange(50)
    strata.rebuild(prefix, rng.integers(0, 4, 50))
    strata.check()
    assert set(strata.live().tolist()) == set(range(50)) and len(before) > 120


def test_updates_on_an_empty_table_do_not_count_as_a_clustering() -> None:
    rng = np.random.default_rng(15)
    t = table(kind="clustered", capacity=20, recluster_every=1)
    t.update_priorities(np.zeros(0), np.zeros(0), np.zeros(0))
    assert t.sampler.n_reclusters == 0
    t.insert(batch(20, rng))
    set_priorities(t, 10.0 ** rng.uniform(-3, 1, 20))  # recluster_every=1: clusters right here
    assert t.sampler.n_reclusters == 1 and np.count_nonzero(t.sampler.strata.cnt) > 1
