"""Table behaviour shared by every sampler: weights, stale updates, newest sampleable, checkpoints, scale."""

from __future__ import annotations

import os

import numpy as np
import pytest

from common.replay import MinSize, RateLimiterError, SampleToInsertRatio, Table, make_table
from common.replay.remover import Fifo
from common.replay.samplers import ClusteredSampler, PrioritizedSampler, UniformSampler
from common.replay.storage import RingStorage
from tests.test_replay_fixtures import KINDS, SPEC, batch, cfg, filled, set_priorities, table


@pytest.mark.parametrize("kind", ["per", "clustered"])
@pytest.mark.parametrize("beta", [0.0, 0.4, 1.0])
def test_importance_weights_are_n_p_to_minus_beta_over_the_max(kind: str, beta: float) -> None:
    rng = np.random.default_rng(0)
    t = filled(kind, 40, rng, n_strata=4)
    set_priorities(t, 10.0 ** rng.uniform(-3, 1, 40))
    t.sample(1, rng)
    s = t.sample(256, rng, beta=beta)
    w = (40 * s.probabilities) ** -beta
    np.testing.assert_allclose(s.weights, w / w.max(), rtol=1e-6)
    assert s.weights.dtype == np.float32 and s.weights.max() == 1.0
    if beta > 0:
        assert s.weights.min() < 1.0


def test_uniform_weights_are_all_ones() -> None:
    rng = np.random.default_rng(1)
    t = filled("uniform", 30, rng)
    s = t.sample(64, rng, beta=1.0)
    np.testing.assert_array_equal(s.weights, 1.0)
    np.testing.assert_allclose(s.probabilities, 1 / 30)


@pytest.mark.parametrize("kind", ["per", "clustered"])
def test_stale_priority_updates_are_ignored(kind: str) -> None:
    rng = np.random.default_rng(2)
    t = filled(kind, 10, rng)
    s = t.sample(10, rng)
    t.insert(batch(3, rng))  # overwrites slots 0, 1, 2
    applied = t.update_priorities(s.slots, s.generations, np.full(10, 50.0))
    fresh = s.slots >= 3
    assert applied == len(np.unique(s.slots[fresh]))
    p = t.sampler.tree.leaves(np.arange(10)) if kind == "per" else t.sampler.p[:10]
    np.testing.assert_array_equal(p[:3], 1.0)  # still the insert priority, not 50
    np.testing.assert_allclose(p[np.unique(s.slots[fresh])], (50.0 + 1e-6) ** 0.6)
    assert t.update_priorities(s.slots, s.generations - 1, np.ones(10)) == 0


@pytest.mark.parametrize("kind", KINDS)
def test_newest_transition_is_sampleable(kind: str) -> None:
    rng = np.random.default_rng(3)
    for fill in (63, 64):  # one short of full, and full (the new row wraps onto slot 0)
        t = table(kind=kind, capacity=64)
        t.insert(batch(fill, rng, start=0))
        set_priorities(t, rng.random(t.size))
        slots, _ = t.insert(batch(1, rng, start=1000))
        seen = False
        for _ in range(200):
            s = t.sample(64, rng)
            hit = s.slots == slots[0]
            if hit.any():
                assert np.all(s.data["rew"][hit, 0] == 1000)
                seen = True
                break
        assert seen, f"newest slot {slots[0]} never drawn (fill={fill})"


@pytest.mark.parametrize("kind", KINDS)
def test_state_dict_round_trip_gives_identical_samples(kind: str, tmp_path) -> None:
    rng = np.random.default_rng(4)
    t = table(kind=kind, capacity=50, n_strata=4, recluster_every=3)
    t.insert(batch(70, rng))
    for _ in range(5):
        s = t.sample(16, rng)
        t.update_priorities(s.slots, s.generations, rng.random(16) * 3)
    path = tmp_path / "replay.npz"
    np.savez(path, allow_pickle=False, **t.state_dict())
    with np.load(path, allow_pickle=False) as z:
        restored = table(kind=kind, capacity=50, n_strata=4, recluster_every=3)
        restored.load_state_dict(dict(z))
    for tab in (t, restored):
        tab_rng = np.random.default_rng(99)
        out = []
        for _ in range(6):  # crosses at least one recluster
            s = tab.sample(32, tab_rng)
            tab.update_priorities(s.slots, s.generations, tab_rng.random(32))
            tab.insert(batch(4, tab_rng))
            out.append((s.slots, s.probabilities, s.weights, s.data["obs"]))
        tab.out = out
    for a, b in zip(t.out, restored.out, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    assert (t.size, t.inserts_total, t.samples_total) == (
        restored.size,
        restored.inserts_total,
        restored.samples_total,
    )


def test_load_state_dict_rejects_another_kind_or_capacity() -> None:
    rng = np.random.default_rng(5)
    state = filled("per", 10, rng).state_dict()
    with pytest.raises(ValueError, match="'per'"):
        table(kind="clustered", capacity=10).load_state_dict(state)
    with pytest.raises(ValueError, match="capacity"):
        table(kind="per", capacity=11).load_state_dict(state)


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc")
@pytest.mark.parametrize("kind", KINDS)
def test_capacity_one_million_constructs_and_samples_without_touching_all_memory(kind: str) -> None:
    rng = np.random.default_rng(6)
    before = rss_bytes()
    t = table(kind=kind, capacity=1_000_000)
    t.insert(batch(5000, rng))
    s = t.sample(256, rng)
    t.update_priorities(s.slots, s.generations, rng.random(256))
    assert s.slots.max() < 5000
    # a full table would hold ~550 MB of transitions; an empty one must not commit that up front
    assert rss_bytes() - before < 150e6


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("limiter", ["min_size", "ratio"])
def test_every_sampler_with_every_rate_limiter_runs_a_training_loop(kind: str, limiter: str) -> None:
    rng = np.random.default_rng(7)
    extra = {"samples_per_insert": 8.0, "error_buffer": 64.0} if limiter == "ratio" else {}
    t = table(kind=kind, capacity=200, min_size_to_sample=50, recluster_every=5, **extra)
    steps = 0
    while t.inserts_total < 1000 and steps < 10_000:
        steps += 1
        inserted = t.can_insert(4)
        if inserted:
            t.insert(batch(4, rng))
        sampled = t.can_sample(32)
        if sampled:
            s = t.sample(32, rng)
            t.update_priorities(s.slots, s.generations, rng.random(32))
        assert inserted or sampled, "rate limiter deadlocked"
    assert t.inserts_total >= 1000 and t.size == 200
    if limiter == "ratio":
        assert abs(t.samples_total - 8.0 * (t.inserts_total - 50)) <= 64 + 8 * 4 + 32


def test_update_priorities_validates_its_arguments() -> None:
    rng = np.random.default_rng(8)
    t = filled("per", 10, rng)
    with pytest.raises(ValueError, match="lengths"):
        t.update_priorities(np.arange(3), np.arange(2), np.ones(3))
    with pytest.raises(ValueError, match="slots must be in"):
        t.update_priorities(np.array([10]), np.array([0]), np.ones(1))
    assert t.update_priorities(np.zeros(0), np.zeros(0), np.zeros(0)) == 0


def test_counters_and_table_parts() -> None:
    rng = np.random.default_rng(9)
    t = Table(RingStorage(SPEC, 16), ClusteredSampler(16, n_strata=3), Fifo(), MinSize(2))
    assert not t.can_sample(1)
    t.insert(batch(20, rng))
    t.sample(5, rng)
    t.sample(7, rng)
    assert (t.size, t.capacity, t.inserts_total, t.samples_total) == (16, 16, 20, 12)
    with pytest.raises(ValueError, match="capacity"):
        Table(RingStorage(SPEC, 16), UniformSampler(8), Fifo(), MinSize(1))
    with pytest.raises(RateLimiterError, match="exceeds capacity"):
        Table(RingStorage(SPEC, 16), PrioritizedSampler(16), Fifo(), SampleToInsertRatio(1.0, 17, 2.0))


def test_make_table_rejects_unknown_kind() -> None:
    with pytest.raises(ValueError, match="unknown replay kind"):
        make_table(cfg(kind="lifo"), SPEC)
