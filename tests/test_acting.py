"""Acting: a population's shared exploration draws exactly what each member would draw alone."""

from __future__ import annotations

import numpy as np
import pytest

from common.acting import explore_actions, explore_members, greedy_from_logits, random_actions
from common.config import ExploreConfig
from common.spec import EnvSpec


def _spec(fields: tuple[int, ...], n_agents: int = 3) -> EnvSpec:
    agents = tuple(f"agent_{i}" for i in range(n_agents))
    return EnvSpec(name="test", agents=agents, obs_dims=(4,) * n_agents, action_fields=fields,
                   teams={"all": agents}, state_dim=4 * n_agents, max_cycles=25)


def _alone(logits, spec, cfg, seeds, members, warm):
    out = np.zeros((len(seeds), spec.n_agents, spec.n_fields), np.int64)
    for k, seed in enumerate(seeds):
        rng = np.random.default_rng(seed)
        if members[k]:
            out[k] = random_actions(spec, rng) if warm[k] else explore_actions(logits[k], spec, cfg, rng)
    return out


@pytest.mark.parametrize("fields", [(5,), (5, 3, 3, 4, 3, 7)])
@pytest.mark.parametrize("kind", ["epsilon", "gumbel"])
def test_explore_members_matches_each_member_alone(fields, kind):
    spec = _spec(fields)
    cfg = ExploreConfig(kind=kind, noise=0.5, warmup_steps=0)
    logits = np.random.default_rng(0).normal(size=(4, spec.n_agents, sum(fields))).astype(np.float32)
    members = np.array([True, True, False, True])
    warm = np.array([False, True, False, False])
    seeds = [11, 12, 13, 14]
    for _ in range(3):  # the streams stay in step across calls, not only on the first
        rngs = [np.random.default_rng(s) for s in seeds]
        got = explore_members(logits, spec, cfg, rngs, members, warm)
        np.testing.assert_array_equal(got, _alone(logits, spec, cfg, seeds, members, warm))
        seeds = [s + 100 for s in seeds]
    assert (got[2] == 0).all()  # a member not acting gets nothing drawn


def test_greedy_from_logits_is_the_per_field_argmax_for_any_leading_shape():
    spec = _spec((5, 3, 4))
    logits = np.random.default_rng(1).normal(size=(2, 3, 12))
    got = greedy_from_logits(logits, spec)
    assert got.shape == (2, 3, 3) and got.dtype == np.int64
    np.testing.assert_array_equal(got[..., 0], logits[..., :5].argmax(-1))
    np.testing.assert_array_equal(got[..., 1], logits[..., 5:8].argmax(-1))
    np.testing.assert_array_equal(got[..., 2], logits[..., 8:].argmax(-1))
