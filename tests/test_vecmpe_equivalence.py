"""The vectorised MPE against the real mpe2 1.1.1: same states, same actions, same observations and rewards.

For each env, 128 episodes run as 128 copies of ONE `VecMPE`: copy k starts from the world of an mpe2
parallel env reset with seed 1000 + k, and both get the same random actions for 30 steps (the 25-step
episode, then 5 steps after the reset). Every observation and reward must agree to 1e-5, every copy must
truncate at step 25 and never terminate, and the auto-reset must draw what mpe2's next `reset()` draws.
A copy whose damping is 1% off must fail the same check (negative control), and reset positions must follow
mpe2's distribution (two-sample KS test per coordinate over 2000 resets with independent seeds).

    .venv/bin/python -m pytest tests/test_vecmpe_equivalence.py -q
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest
from mpe2 import simple_adversary_v3, simple_tag_v3
from scipy.stats import ks_2samp

from common.envs.vecmpe import VecMPE, WorldParams
from common.envs.vecmpe import simple_adversary_v3 as vec_adversary
from common.envs.vecmpe import simple_tag_v3 as vec_tag

pytestmark = pytest.mark.slow  # seconds per test: in `make test`, not `make test-fast`

EPISODES, STEPS, TOL = 128, 25, 1e-5
ENVS = {"simple_tag": (simple_tag_v3, vec_tag), "simple_adversary": (simple_adversary_v3, vec_adversary)}


def _mpe2_rollout(module: ModuleType, vec: VecMPE, actions: np.ndarray, **kwargs: object) -> dict[str, np.ndarray]:
    """One mpe2 env per copy, its reset world copied into that copy, stepped on `actions` [T, N, A]; an ended
    episode is followed by `reset()` without a seed, which the copy's auto-reset must reproduce."""
    horizon, n, a, d = len(actions), vec.num_envs, vec.n_agents, vec.max_obs_dim
    out = {"final": np.zeros((n, horizon, a, d), np.float32), "next": np.zeros((n, horizon, a, d), np.float32),
           "rew": np.zeros((n, horizon, a)), "trunc": np.zeros((n, horizon), bool),
           "term": np.zeros((n, horizon), bool)}
    env = module.parallel_env(max_cycles=STEPS, continuous_actions=False, **kwargs)
    names = env.possible_agents
    for k in range(n):
        env.reset(seed=1000 + k)
        vec.set_state_from(k, env)
        for t in range(horizon):
            obs, rew, term, trunc, _ = env.step({x: int(actions[t, k, i]) for i, x in enumerate(names)})
            out["trunc"][k, t], out["term"][k, t] = all(trunc.values()), any(term.values())
            for i, x in enumerate(names):
                out["final"][k, t, i, : len(obs[x])] = obs[x]
                out["rew"][k, t, i] = rew[x]
            if not env.agents:
                obs, _ = env.reset()  # no seed: continues mpe2's generator
            for i, x in enumerate(names):
                out["next"][k, t, i, : len(obs[x])] = obs[x]
    return out


def _max_gaps(module: ModuleType, vec: VecMPE, horizon: int = STEPS + 5, **kwargs: object) -> dict[str, float]:
    """Step `vec` beside mpe2 on shared random actions; the largest obs and reward gaps and done mismatches."""
    actions = np.random.default_rng(0).integers(0, 5, (horizon, vec.num_envs, vec.n_agents))
    vec.reset(seed=0)
    ref = _mpe2_rollout(module, vec, actions, **kwargs)
    gaps = {"obs": 0.0, "rew": 0.0, "done_mismatch": 0, "terminated": 0, "truncated": 0}
    for t in range(horizon):
        out = vec.step(actions[t])
        obs_gap = max(np.abs(out.final_obs - ref["final"][:, t]).max(), np.abs(out.obs - ref["next"][:, t]).max())
        gaps["obs"] = max(gaps["obs"], float(obs_gap))
        gaps["rew"] = max(gaps["rew"], float(np.abs(out.rewards - ref["rew"][:, t]).max()))
        gaps["done_mismatch"] += int(np.sum(out.truncated.all(axis=1) != ref["trunc"][:, t]))
        gaps["done_mismatch"] += int(np.sum(out.terminated.any(axis=1) != ref["term"][:, t]))
        gaps["terminated"] += int(out.terminated.any(axis=1).sum())
        gaps["truncated"] += int(out.truncated.all(axis=1).sum())
    return gaps


@pytest.mark.parametrize("env_name", sorted(ENVS))
def test_every_obs_and_reward_match_mpe2(env_name: str) -> None:
    """30 steps: the 25-step episode, truncation at step 25, the auto-reset and 5 steps of the next episode."""
    module, vec_module = ENVS[env_name]
    gaps = _max_gaps(module, vec_module.vec_env(EPISODES, max_cycles=STEPS))
    assert gaps["obs"] <= TOL and gaps["rew"] <= TOL, gaps
    assert gaps["done_mismatch"] == 0 and gaps["terminated"] == 0, gaps
    assert gaps["truncated"] == EPISODES, "every copy truncates once, at step 25"


def test_terminate_on_success_matches_mpe2() -> None:
    """simple_tag with `terminate_on_success`: episodes end when the prey is caught, as in mpe2."""
    vec = vec_tag.vec_env(EPISODES, max_cycles=STEPS, terminate_on_success=True)
    gaps = _max_gaps(simple_tag_v3, vec, horizon=40, terminate_on_success=True)
    assert gaps["obs"] <= TOL and gaps["rew"] <= TOL and gaps["done_mismatch"] == 0, gaps
    assert gaps["terminated"] > 0, "the check needs some caught prey"


@pytest.mark.parametrize("env_name", sorted(ENVS))
def test_one_percent_damping_error_is_detected(env_name: str) -> None:
    """Negative control: the same check must see a 1% change of one physics constant."""
    module, vec_module = ENVS[env_name]
    wrong = vec_module.vec_env(EPISODES, max_cycles=STEPS, params=WorldParams(damping=0.25 * 1.01))
    gaps = _max_gaps(module, wrong)
    assert gaps["obs"] > 100 * TOL, gaps


@pytest.mark.parametrize("env_name", sorted(ENVS))
def test_seeded_reset_is_mpe2s_reset(env_name: str) -> None:
    """`reset(seed=[s...])` puts copy k exactly where mpe2's `reset(seed=s_k)` puts its world."""
    module, vec_module = ENVS[env_name]
    seeds = list(range(500, 600))
    vec = vec_module.vec_env(len(seeds))
    obs = vec.reset(seed=seeds)
    env = module.parallel_env()
    for k, s in enumerate(seeds):
        ref, _ = env.reset(seed=s)
        for i, name in enumerate(env.possible_agents):
            np.testing.assert_array_equal(obs[k, i, : len(ref[name])], ref[name])
            assert not obs[k, i, len(ref[name]):].any()  # zero padding
        world = env.unwrapped.world
        np.testing.assert_array_equal(vec.pos[k], [e.state.p_pos for e in world.entities])


@pytest.mark.parametrize("env_name", sorted(ENVS))
def test_reset_distribution_matches_mpe2(env_name: str) -> None:
    """Two-sample KS per position coordinate, vec seeds 0.. against mpe2 seeds 10**6.., 2000 resets each."""
    module, vec_module = ENVS[env_name]
    n = 2000
    vec = vec_module.vec_env(n)
    vec.reset(seed=0)
    env = module.parallel_env()
    ref_pos = np.zeros_like(vec.pos)
    ref_goal = np.zeros(n, np.int64)
    for k in range(n):
        env.reset(seed=10**6 + k)
        world = env.unwrapped.world
        ref_pos[k] = [e.state.p_pos for e in world.entities]
        ref_goal[k] = vec.scenario.goal_from(world)
    flat_vec, flat_ref = vec.pos.reshape(n, -1), ref_pos.reshape(n, -1)
    pvalues = [ks_2samp(flat_vec[:, c], flat_ref[:, c]).pvalue for c in range(flat_vec.shape[1])]
    assert min(pvalues) > 0.01, pvalues
    if env_name == "simple_adversary":  # the goal landmark: both uniform over the landmarks
        assert abs(vec.goal.mean() - ref_goal.mean()) < 0.05
