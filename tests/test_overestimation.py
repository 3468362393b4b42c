"""The overestimation measurement: true returns by hand, the rollout past the horizon, no off-by-one."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import EnvConfig
from common.envs import make_env
from common.overestimation import discounted_returns, extra_steps, measure


def test_discounted_returns_by_hand() -> None:
    r = np.array([[1.0], [2.0], [3.0]])
    g = discounted_returns(r, 0.5)
    np.testing.assert_allclose(g[:, 0], [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3])
    g_term = discounted_returns(np.array([[1.0], [2.0], [3.0]]), 0.5, terminated_at=1)
    np.testing.assert_allclose(g_term[:2, 0], [2.0, 2.0])


def test_extra_steps_make_the_neglected_tail_small() -> None:
    for gamma in (0.85, 0.9, 0.95):
        k = extra_steps(gamma)
        assert gamma**k < 0.01 <= gamma ** (k - 1)
    with pytest.raises(ValueError):
        extra_steps(1.0)


def test_measure_pairs_pre_step_state_with_its_action_and_rolls_past_the_horizon() -> None:
    cfg = EnvConfig("simple_adversary", max_cycles=25)
    seen: list[tuple[np.ndarray, np.ndarray]] = []

    def policy(obs: np.ndarray) -> np.ndarray:
        return np.full((obs.shape[0], 1), 1 + int(abs(obs[0, 0]) * 100) % 4)

    def q_fn(obs: np.ndarray, act: np.ndarray) -> dict[str, np.ndarray]:
        seen.append((obs, act))
        return {"q1": np.zeros(obs.shape[:2])}

    gamma = 0.9
    m = measure(lambda h: make_env(cfg, max_cycles=h), policy, q_fn, gamma, horizon=25, episodes=2, seed=11)
    k = extra_steps(gamma)
    ep = m.episodes[0]
    assert ep.rewards.shape == (25 + k, 3), "rollout must continue past the training horizon"
    assert ep.returns.shape == (25, 3)
    np.testing.assert_allclose(ep.returns, discounted_returns(ep.rewards, gamma)[:25])
    env = make_env(cfg)
    obs0 = env.reset(seed=11)
    np.testing.assert_array_equal(seen[0][0][0], obs0)  # Q at s_0, the pre-step state
    np.testing.assert_array_equal(seen[0][1][0], policy(obs0))  # with the action taken there
    step = env.step(policy(obs0))
    np.testing.assert_array_equal(seen[0][0][1], step.obs)
    np.testing.assert_allclose(ep.rewards[0], step.rew)
    fig = m.per_agent("q1")["agent_0"]
    g = np.concatenate([e.returns[:, 1] for e in m.episodes])
    assert fig["bias"] == pytest.approx(-g.mean()) and fig["rmse"] == pytest.approx(np.sqrt((g**2).mean()))
    summary = m.summary()
    assert set(summary["reward_per_team"]) == {"adversary", "good"}
