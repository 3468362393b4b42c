"""The mpe2 adapter: fixed agent order, stacked padded arrays, seeding, terminated vs truncated."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import EnvConfig
from common.envs import make_env


@pytest.mark.parametrize(("name", "dims"), [("simple_tag", (16, 16, 16, 14)), ("simple_adversary", (8, 10, 10))])
def test_spec_and_stacked_arrays(name: str, dims: tuple[int, ...]) -> None:
    env = make_env(EnvConfig(name))
    spec = env.spec
    assert spec.obs_dims == dims and spec.action_fields == (5,) and spec.max_cycles == 25
    obs = env.reset(seed=0)
    assert obs.shape == (spec.n_agents, max(dims)) and obs.dtype == np.float32
    for i, d in enumerate(dims):
        assert np.all(obs[i, d:] == 0), "padding must be zeros"
    raw, _ = env.env.reset(seed=0)
    for i, agent in enumerate(spec.agents):
        np.testing.assert_array_equal(obs[i, : dims[i]], raw[agent])
    assert spec.agents == tuple(env.env.possible_agents)
    assert set(spec.teams) == {"adversary", "good"}


def test_seeded_and_truncated_not_terminated() -> None:
    def run(seed: int) -> list[np.ndarray]:
        env = make_env(EnvConfig("simple_tag"))
        out = [env.reset(seed=seed)]
        rng = np.random.default_rng(0)
        for t in range(25):
            step = env.step(rng.integers(0, 5, (4, 1)))
            out.append(step.obs)
            assert not step.terminated.any()
            assert step.truncated.all() == (t == 24) and step.done == (t == 24)
        return out

    a, b, c = run(3), run(3), run(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[1], c[1])


def test_bad_actions_are_refused() -> None:
    env = make_env(EnvConfig("simple_adversary"))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions shape"):
        env.step(np.zeros((2, 1), np.int64))
