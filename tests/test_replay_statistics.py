"""Every sampler draws each slot as often as the probability it reports (chi-square), and those sum to 1."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chisquare

from tests.test_replay_fixtures import KINDS, filled, set_priorities

CAPACITY = 50
BATCH = 256
N_BATCHES = 800  # 204,800 draws


def skewed_priorities(rng: np.random.Generator) -> np.ndarray:
    """|td| spread over four orders of magnitude, so strata and tree leaves differ a lot."""
    return 10.0 ** rng.uniform(-3, 1, CAPACITY)


@pytest.mark.parametrize("kind", KINDS)
def test_empirical_frequencies_match_reported_probabilities(kind: str) -> None:
    rng = np.random.default_rng(11)
    t = filled(kind, CAPACITY, rng, n_strata=5)
    set_priorities(t, skewed_priorities(rng))
    first = t.sample(BATCH, rng)  # the clustered sampler clusters here, before anything is counted
    p = t.sampler.probabilities()
    assert p.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(first.probabilities, p[first.slots], rtol=1e-12)
    if kind != "uniform":
        assert p.max() / p.min() > 5  # genuinely non-uniform
    counts = np.zeros(CAPACITY, dtype=np.int64)
    for _ in range(N_BATCHES):
        s = t.sample(BATCH, rng)
        np.testing.assert_allclose(s.probabilities, p[s.slots], rtol=1e-12)
        counts += np.bincount(s.slots, minlength=CAPACITY)
    expected = p * counts.sum()
    assert chisquare(counts, expected * (counts.sum() / expected.sum())).pvalue > 1e-3


def test_per_probabilities_are_proportional_to_priority_to_the_alpha() -> None:
    rng = np.random.default_rng(12)
    t = filled("per", CAPACITY, rng, alpha=0.7, eps=0.01)
    td = skewed_priorities(rng)
    set_priorities(t, td)
    p = t.sampler.probabilities()
    target = (td + 0.01) ** 0.7
    np.testing.assert_allclose(p, target / target.sum(), rtol=1e-12)


def test_clustered_probability_is_stratum_mass_over_total_mass_times_count() -> None:
    rng = np.random.default_rng(13)
    t = filled("clustered", CAPACITY, rng, n_strata=4)
    set_priorities(t, skewed_priorities(rng))
    t.sample(1, rng)
    sampler = t.sampler
    p = sampler.probabilities()
    label = sampler.strata.label[:CAPACITY]
    mass, cnt = sampler.mass, sampler.strata.cnt
    np.testing.assert_allclose(p, mass[label] / (mass.sum() * cnt[label]), rtol=1e-12)
