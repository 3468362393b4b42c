"""AgileRL's side of bench/bench_agilerl.py: updates/s of AgileRL 2.58 `MATD3.learn()` / `MADDPG.learn()`.

Run with the AgileRL venv, never the project's: it imports nothing from the project.

    /work/agilerl-venv/bin/python bench/agilerl_side.py --algo matd3 --seconds 5

mpe2 simple_tag_v3 (3 adversaries, 1 good agent, 2 obstacles, discrete actions, max_cycles 25); one torch
thread; AgileRL's `ReplayBuffer` (2.58 has no separate MultiAgentReplayBuffer: its multi-agent training loop,
agilerl/training/train_multi_agent_off_policy.py, stores `MultiAgentTransition`s in the plain `ReplayBuffer`)
filled with random-action transitions from the env; then `agent.learn(buffer.sample(256))` is timed, with a
pool of batches sampled before the timed region so that only `learn()` is inside it. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
import torch
from agilerl.algorithms import MADDPG, MATD3
from agilerl.components.data import MultiAgentTransition, transition_to_tensordict
from agilerl.components.replay_buffer import ReplayBuffer
from mpe2 import simple_tag_v3

BATCH = 256
HIDDEN = [64, 64]
# AgileRL networks are encoder -> latent -> head (EvolvableMLP needs >= 1 hidden layer in each). The closest
# to "2 hidden layers of 64": encoder hidden [64] -> latent 64 -> head hidden [64] -> output, no layer norm.
# Actor: obs -> 64 -> 64 (latent) -> 64 -> 5 logits. Critic: concat(all obs) -> 64 -> 64 (latent), then
# concat(latent, all actions) -> 64 -> 1 (ContinuousQNetwork / EvolvableMultiInput with vector_space_mlp).
NET_CONFIG = {"encoder_config": {"hidden_size": [64], "layer_norm": False},
              "head_config": {"hidden_size": [64], "layer_norm": False}, "latent_dim": 64}


def make_env():  # noqa: ANN201 - a pettingzoo ParallelEnv
    return simple_tag_v3.parallel_env(num_good=1, num_adversaries=3, num_obstacles=2, max_cycles=25,
                                      continuous_actions=False)


def agent_id(name: str, share: bool) -> str:
    """AgileRL groups agents by the prefix before the last '_' (adversary_0..2 -> one shared "adversary" actor
    and critic, one learn counter). Unless `share`, drop the '_' so every agent has its own networks, as ours."""
    return name if share else name.replace("_", "")


def fill_buffer(env, n: int, share: bool, seed: int = 0) -> ReplayBuffer:  # noqa: ANN001
    """n random-action transitions; actions stored as one-hot floats, the shape MATD3/MADDPG's raw actions have."""
    rng = np.random.default_rng(seed)
    agents = list(env.possible_agents)
    cols: dict[str, dict[str, list]] = {k: {a: [] for a in agents} for k in ("obs", "action", "reward",
                                                                            "next_obs", "done")}
    obs, _ = env.reset(seed=seed)
    for _ in range(n):
        act = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        next_obs, rew, term, trunc, _ = env.step(act)
        for a in agents:
            cols["obs"][a].append(obs[a])
            cols["action"][a].append(np.eye(env.action_space(a).n, dtype=np.float32)[act[a]])
            cols["reward"][a].append(np.float32(rew[a]))
            cols["next_obs"][a].append(next_obs[a])
            cols["done"][a].append(np.float32(term[a]))
        obs = next_obs
        if any(term.values()) or any(trunc.values()):
            obs, _ = env.reset()
    data = {k: {agent_id(a, share): np.stack(v).astype(np.float32) for a, v in per.items()}
            for k, per in cols.items()}
    td = transition_to_tensordict(MultiAgentTransition(**data, batch_size=[n]))
    buf = ReplayBuffer(max_size=n)
    buf.add(td)
    return buf


def make_agent(algo: str, env, share: bool, compiler: str | None = None):  # noqa: ANN001, ANN201
    agents = list(env.possible_agents)
    kw = {"observation_spaces": [env.observation_space(a) for a in agents],
          "action_spaces": [env.action_space(a) for a in agents],
          "agent_ids": [agent_id(a, share) for a in agents], "net_config": NET_CONFIG,
          "batch_size": BATCH, "lr_actor": 1e-3, "lr_critic": 1e-4, "gamma": 0.85, "tau": 0.01, "device": "cpu",
          "torch_compiler": compiler}
    return MATD3(**kw, policy_freq=2) if algo == "matd3" else MADDPG(**kw)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--algo", choices=("matd3", "maddpg"), required=True)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--warmup", type=int, default=10, help="learn() calls before timing")
    p.add_argument("--fill", type=int, default=5000, help="random transitions in the buffer")
    p.add_argument("--pool", type=int, default=64, help="batches sampled up front, cycled through when timing")
    p.add_argument("--share", action="store_true",
                   help="AgileRL's default grouping: adversary_0..2 share one actor and critic")
    p.add_argument("--describe", action="store_true", help="also print the networks")
    p.add_argument("--compile", action="store_true", help="AgileRL's own torch_compiler='default'")
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    warnings.filterwarnings("ignore")

    env = make_env()
    buf = fill_buffer(env, args.fill, args.share)
    agent = make_agent(args.algo, env, args.share, "default" if args.compile else None)
    agent.set_training_mode(True)
    if args.describe:
        print(agent.actors, agent.critics_1 if args.algo == "matd3" else agent.critics)
    pool = [buf.sample(BATCH) for _ in range(args.pool)]  # sampling stays outside the timed region
    for i in range(args.warmup):
        agent.learn(pool[i % len(pool)])
    count, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < args.seconds:
        agent.learn(pool[count % len(pool)])
        count += 1
    grouped = {g: list(v) for g, v in agent.grouped_agents.items()}
    print(json.dumps({
        "algo": args.algo, "updates_per_s": round(count / elapsed, 2), "seconds": round(elapsed, 2),
        "calls": count, "batch": BATCH, "hidden": HIDDEN, "torch_threads": torch.get_num_threads(),
        "policy_freq": getattr(agent, "policy_freq", 1), "shared_networks": args.share,
        "torch_compiler": "default" if args.compile else None,
        "learn_includes": (
            "one agent.learn(TensorDict) call on a pre-sampled batch of 256 (buffer.sample() is outside the timed "
            "region, done once for a pool of batches cycled through): target actors on next obs, then per agent "
            "(learn_individual) a critic step (both twin critics for MATD3) on all agents' obs + actions, an actor "
            "forward, and an actor step when that network's learn counter is a multiple of policy_freq (MATD3; "
            "every call for MADDPG); Polyak updates of all targets when every counter is a multiple of policy_freq. "
            "Unshared networks: every agent's counter moves once per call, so one call = one critic step for every "
            "agent and an actor step for every agent every policy_freq-th call"),
        "net_config": NET_CONFIG, "network_groups": grouped,
        "agilerl_version": __import__("agilerl").__version__ if hasattr(__import__("agilerl"), "__version__")
        else "2.58.0", "torch": torch.__version__}))


if __name__ == "__main__":
    main()
