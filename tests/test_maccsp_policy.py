"""Task completion degree sigma_D (Eq. 39) of the scripted policy beats the random one on fixed seeds."""

from __future__ import annotations

import numpy as np
import pytest

from common.envs.maccsp import parallel_env
from common.envs.maccsp.scripted import random_policy, route_radars, scripted_policy

SEEDS = range(10)


def completion(policy: str, **kwargs: object) -> tuple[float, list[int]]:
    """sigma_D = n / N over the seeds, and the episode lengths."""
    env = parallel_env(**kwargs)
    rng = np.random.default_rng(0)
    done, lengths = 0, []
    for seed in SEEDS:
        obs, _ = env.reset(seed=seed)
        info: dict = {}
        while env.agents:
            act = scripted_policy(env, obs) if policy == "scripted" else random_policy(env, obs, rng)
            obs, _, _, _, info = env.step(act)
        done += int(next(iter(info.values()))["task_completed"])
        lengths.append(env.sim.steps)
    return done / len(SEEDS), lengths


def test_route_radars_of_the_default_layout() -> None:
    assert route_radars(parallel_env()) == [1, 2, 4, 5]


def test_scripted_beats_random() -> None:
    scripted, s_len = completion("scripted")
    rand, r_len = completion("random")
    print(f"\nMACCSP task completion sigma_D over {len(SEEDS)} seeds: scripted {scripted:.2f} "
          f"(episode lengths {s_len}), random {rand:.2f} (lengths {r_len})")
    assert scripted > rand
    assert scripted >= 0.8


@pytest.mark.parametrize("kwargs", [{"factored_actions": True}, {"n_uavs": 3}])
def test_scripted_policy_in_other_configurations(kwargs: dict) -> None:
    scripted, _ = completion("scripted", **kwargs)
    assert scripted >= 0.8
