"""MACCSP env speed: joint steps/s of the default scene with random actions, next to mpe2 simple_tag_v3.

Both envs are stepped with uniformly random actions drawn up front (so drawing them is not timed), reset
whenever an episode ends, in rounds that alternate between the two so they share machine noise; each
figure is the best round. simple_tag is the parallel env with max_cycles=25 and discrete actions (an
aec_to_parallel wrapper, as mpe2 ships it). Also reported: MACCSP under the scripted policy (env time
only; UAVs inside radar discs take the slower detection path), and how often the path certificate
forced a full grid search. Target (issue): at least 5000 joint steps/s for MACCSP.

    python -m bench.bench_maccsp_env            # full run, prints JSON
    python -m bench.bench_maccsp_env --quick
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import numpy as np

from common.envs.maccsp import parallel_env
from common.envs.maccsp.scripted import scripted_policy

TARGET_STEPS_PER_S = 5000


def _random_rate(env: Any, actions: np.ndarray, seed: int) -> float:
    """Joint steps/s stepping `env` with the rows of `actions` (one column per possible agent)."""
    agents = list(env.possible_agents)
    env.reset(seed=seed)
    rows = actions.tolist()
    t0 = time.perf_counter()
    for row in rows:
        env.step({a: row[i] for i, a in enumerate(agents) if a in env.agents})
        if not env.agents:
            env.reset()
    return len(rows) / (time.perf_counter() - t0)


def _scripted_rate(steps: int) -> tuple[float, float]:
    """(env steps/s under the scripted policy, policy time excluded; task completion over the episodes)."""
    env = parallel_env()
    obs, _ = env.reset(seed=0)
    spent, done, episodes, seed = 0.0, 0, 0, 0
    for _ in range(steps):
        act = scripted_policy(env, obs)
        t0 = time.perf_counter()
        obs, _, _, _, info = env.step(act)
        spent += time.perf_counter() - t0
        if not env.agents:
            done += int(next(iter(info.values()))["task_completed"])
            episodes += 1
            seed += 1
            obs, _ = env.reset(seed=seed)
    return steps / spent, done / max(episodes, 1)


def run(quick: bool = False) -> dict[str, Any]:
    from mpe2 import simple_tag_v3

    steps = 2000 if quick else 10000
    rounds = 3 if quick else 5
    rng = np.random.default_rng(0)
    maccsp = parallel_env()
    tag = simple_tag_v3.parallel_env(max_cycles=25, continuous_actions=False)
    m_act = rng.integers(0, maccsp.action_space("uav_0").n, (steps, maccsp.max_num_agents))
    t_act = rng.integers(0, 5, (steps, tag.max_num_agents))
    m_rates, t_rates = [], []
    searches0 = maccsp.path.searches
    for k in range(rounds):
        m_rates.append(_random_rate(maccsp, m_act, seed=k))
        t_rates.append(_random_rate(tag, t_act, seed=k))
    searches = maccsp.path.searches - searches0
    scripted_rate, scripted_done = _scripted_rate(steps // 2)
    best_m, best_t = max(m_rates), max(t_rates)
    return {
        "maccsp_random_steps_per_s": round(best_m),
        "simple_tag_random_steps_per_s": round(best_t),
        "ratio_maccsp_over_simple_tag": round(best_m / best_t, 2),
        "maccsp_random_steps_per_s_rounds": [round(r) for r in m_rates],
        "simple_tag_random_steps_per_s_rounds": [round(r) for r in t_rates],
        "maccsp_scripted_env_steps_per_s": round(scripted_rate),
        "maccsp_scripted_task_completion": round(scripted_done, 2),
        "maccsp_grid_searches_per_1k_steps": round(1000 * searches / (steps * rounds), 1),
        "target_steps_per_s": TARGET_STEPS_PER_S,
        "meets_target": best_m >= TARGET_STEPS_PER_S,
        "steps_per_round": steps,
    }


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv[1:]), indent=1))
