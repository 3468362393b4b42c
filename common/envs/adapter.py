"""One small adapter from a PettingZoo ParallelEnv to stacked arrays in a fixed agent order.

Agents are ordered as `possible_agents`; observations are zero-padded to the widest agent (the stacked
networks need one width; zeros meet zero weights, so each agent still sees only its own features); actions go
in as an int array [n_agents, n_fields] and come out to the env as an int (Discrete) or a vector
(MultiDiscrete). Terminated and truncated stay apart so the learner can bootstrap through time limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from common.spec import EnvSpec


@dataclass(frozen=True)
class Step:
    """One joint step: arrays in agent order."""

    obs: np.ndarray  # float32 [n_agents, max_obs_dim]: observation after the step
    rew: np.ndarray  # float32 [n_agents]
    terminated: np.ndarray  # bool [n_agents]
    truncated: np.ndarray  # bool [n_agents]
    info: dict[str, Any]  # the first agent's info dict (env-wide facts such as MACCSP task completion)

    @property
    def done(self) -> bool:
        return bool(np.any(self.terminated) or np.any(self.truncated))


def _action_fields(space: spaces.Space) -> tuple[int, ...]:
    if isinstance(space, spaces.Discrete):
        return (int(space.n),)
    if isinstance(space, spaces.MultiDiscrete):
        return tuple(int(n) for n in np.asarray(space.nvec).ravel())
    raise TypeError(f"only Discrete and MultiDiscrete action spaces are supported, got {space}")


class StackedEnv:
    """Wrap a ParallelEnv; `reset` and `step` speak [n_agents, ...] arrays."""

    def __init__(self, env: Any, name: str, teams: dict[str, tuple[str, ...]], max_cycles: int) -> None:
        self.env = env
        agents = tuple(env.possible_agents)
        fields = {_action_fields(env.action_space(a)) for a in agents}
        if len(fields) != 1:
            raise ValueError(f"{name}: agents have different action structures {fields}")
        obs_dims = tuple(int(np.prod(env.observation_space(a).shape)) for a in agents)
        state_space = getattr(env, "state_space", None)
        state_dim = int(np.prod(state_space.shape)) if state_space is not None else sum(obs_dims)
        self.spec = EnvSpec(name=name, agents=agents, obs_dims=obs_dims, action_fields=fields.pop(),
                            teams=teams, state_dim=state_dim, max_cycles=max_cycles)
        self._discrete = isinstance(env.action_space(agents[0]), spaces.Discrete)
        self._last_obs = np.zeros((self.spec.n_agents, self.spec.max_obs_dim), np.float32)

    def _stack(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        out = np.zeros((self.spec.n_agents, self.spec.max_obs_dim), np.float32)
        for i, agent in enumerate(self.spec.agents):
            if agent in obs:
                out[i, : self.spec.obs_dims[i]] = np.asarray(obs[agent], np.float32).ravel()
            else:  # an agent that already left keeps its last observation
                out[i] = self._last_obs[i]
        self._last_obs = out
        return out

    def reset(self, seed: int | None = None) -> np.ndarray:
        obs, _ = self.env.reset(seed=seed)
        self._last_obs = np.zeros_like(self._last_obs)
        return self._stack(obs)

    def step(self, actions: np.ndarray) -> Step:
        actions = np.asarray(actions)
        if actions.shape != (self.spec.n_agents, self.spec.n_fields):
            raise ValueError(f"actions shape {actions.shape} != {(self.spec.n_agents, self.spec.n_fields)}")
        live = set(self.env.agents)
        act = {a: (int(actions[i, 0]) if self._discrete else actions[i].astype(np.int64))
               for i, a in enumerate(self.spec.agents) if a in live}
        obs, rew, term, trunc, infos = self.env.step(act)
        agents = self.spec.agents
        return Step(
            obs=self._stack(obs),
            rew=np.array([rew.get(a, 0.0) for a in agents], np.float32),
            terminated=np.array([bool(term.get(a, a not in live)) for a in agents]),
            truncated=np.array([bool(trunc.get(a, False)) for a in agents]),
            info=dict(infos.get(agents[0], {})) if infos else {},
        )

    def state(self) -> np.ndarray:
        return np.asarray(self.env.state(), np.float32)

    def close(self) -> None:
        self.env.close()
