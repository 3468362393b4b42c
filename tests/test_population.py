"""A population of seeds in one stacked forward computes, per member, what each seed computes alone."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from common.config import AlgoConfig, ConfigError, EnvConfig, RunConfig
from common.learner import make_learner, update
from common.population import check_population, make_population, member, stack_batches, update_population
from tests.test_learner import ECL, MADDPG, SPEC, random_batch

SEEDS = (11, 12, 13)
ECL_NOISY = replace(ECL, target_noise=0.2)  # per-seed target noise and Gumbel draws both exercised


def _cfgs(algo: AlgoConfig) -> list[RunConfig]:
    return [RunConfig(seed=s, algo=algo) for s in SEEDS]


def _close(a: torch.nn.Module, b: torch.nn.Module, atol: float) -> float:
    worst = max((x - y).abs().max().item() for x, y in zip(a.parameters(), b.parameters(), strict=True))
    assert worst <= atol, f"max parameter difference {worst:.3g} > {atol}"
    return worst


@pytest.mark.slow  # in `make test`, not `make test-fast` (it takes seconds)
@pytest.mark.parametrize("algo", [MADDPG, ECL_NOISY], ids=["maddpg", "ecl_mad3pg_dueling"])
def test_seed_k_in_a_population_of_3_matches_seed_k_alone_after_500_updates(algo: AlgoConfig) -> None:
    torch.set_num_threads(1)
    pop = make_population(SPEC, _cfgs(algo))
    alone = [make_learner(SPEC, algo, s) for s in SEEDS]
    for t in range(500):
        batches = [random_batch(SPEC, 16, seed=1000 * k + t % 50) for k in range(len(SEEDS))]
        _, metrics, prio = update_population(pop, stack_batches(batches))
        for k, state in enumerate(alone):
            _, m, p = update(state, batches[k])
            if t % 100 == 0:
                np.testing.assert_allclose(prio[k], p, atol=1e-5)
                assert metrics[k].keys() == m.keys()
    for k, state in enumerate(alone):
        got = member(pop, k)
        for name in ("actor", "critic", "target_actor", "target_critic"):
            _close(getattr(got, name), getattr(state, name), atol=1e-6)
        assert got.updates == state.updates == 500


def test_member_of_stacked_members_is_the_member_itself() -> None:
    pop = make_population(SPEC, _cfgs(ECL))
    for k, s in enumerate(SEEDS):
        fresh, got = make_learner(SPEC, ECL, s), member(pop, k)
        for name in ("actor", "critic", "target_actor", "target_critic"):
            _close(getattr(got, name), getattr(fresh, name), atol=0.0)
        assert torch.equal(got.generator.get_state(), fresh.generator.get_state())


def test_optimiser_moments_survive_a_round_trip_through_member() -> None:
    """After training, member(k) carries seed k's Adam moments: one more update alone matches the population's."""
    pop = make_population(SPEC, _cfgs(MADDPG))
    batches = [random_batch(SPEC, 8, seed=k) for k in range(3)]
    for _ in range(3):
        update_population(pop, stack_batches(batches))
    one = member(pop, 1)
    update_population(pop, stack_batches(batches))
    update(one, batches[1])
    _close(member(pop, 1).critic, one.critic, atol=1e-6)


@pytest.mark.parametrize("key,change", [
    ("algo.hidden", lambda c: replace(c, algo=replace(c.algo, hidden=32))),
    ("algo.dueling_form", lambda c: replace(c, algo=replace(c.algo, dueling_form="mean"))),
    ("algo.gamma", lambda c: replace(c, algo=replace(c.algo, gamma=0.9))),
    ("env.name", lambda c: replace(c, env=EnvConfig("simple_adversary"))),
])
def test_a_population_that_does_not_share_env_algo_and_shapes_is_refused_naming_the_key(key, change) -> None:
    cfgs = _cfgs(ECL)
    cfgs[2] = change(cfgs[2])
    with pytest.raises(ConfigError, match=rf"^{key}: population member 2"):
        check_population(cfgs)
    with pytest.raises(ConfigError, match=key):
        make_population(SPEC, cfgs)


def test_seeds_and_run_ids_may_differ() -> None:
    check_population([replace(c, run_id=f"r{c.seed}") for c in _cfgs(ECL)])


def test_the_single_seed_update_refuses_a_population() -> None:
    pop = make_population(SPEC, _cfgs(MADDPG))
    with pytest.raises(TypeError, match="update_population"):
        update(pop, random_batch(SPEC, 8))
    with pytest.raises(ValueError, match="stacked batch for 3 seeds"):
        update_population(pop, random_batch(SPEC, 8))
