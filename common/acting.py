"""Turning actor logits into env actions: greedy for evaluation, with exploration for collection.

Exploration kinds (config `explore.kind`), both applied per agent and per action field:
- epsilon: with probability `noise` a uniformly random index, else the greedy one (the paper's "noise 0.1");
- gumbel: a sample from softmax(logits), the stochastic policy the straight-through Gumbel actor loss implies.
Before `warmup_steps` env steps every action is uniformly random.
"""

from __future__ import annotations

import numpy as np
import torch

from common.config import ExploreConfig
from common.networks import StackedActor
from common.spec import EnvSpec


def random_actions(spec: EnvSpec, rng: np.random.Generator) -> np.ndarray:
    """Uniform random indices [n_agents, n_fields]."""
    return rng.integers(0, np.array(spec.action_fields), size=(spec.n_agents, spec.n_fields))


@torch.no_grad()
def actor_logits(actor: StackedActor, obs: np.ndarray) -> np.ndarray:
    """obs [n_agents, O] -> logits [n_agents, action_dim] (one batched forward, B = 1), on the actor's device."""
    x = torch.from_numpy(np.asarray(obs, np.float32)).unsqueeze(1)
    return actor(x.to(next(actor.parameters()).device)).squeeze(1).cpu().numpy()


def _split(logits: np.ndarray, spec: EnvSpec) -> list[np.ndarray]:
    return np.split(logits, np.cumsum(spec.action_fields)[:-1], axis=-1)


def greedy_from_logits(logits: np.ndarray, spec: EnvSpec) -> np.ndarray:
    return np.stack([p.argmax(-1) for p in _split(logits, spec)], axis=-1).astype(np.int64)


def sample_from_logits(logits: np.ndarray, spec: EnvSpec, rng: np.random.Generator) -> np.ndarray:
    """Gumbel-max: argmax(logits + Gumbel noise) is a sample of softmax(logits)."""
    gumbel = -np.log(-np.log(rng.uniform(1e-10, 1.0, size=logits.shape)))
    return greedy_from_logits(logits + gumbel, spec)


def explore_actions(logits: np.ndarray, spec: EnvSpec, cfg: ExploreConfig, rng: np.random.Generator) -> np.ndarray:
    if cfg.kind == "gumbel":
        return sample_from_logits(logits, spec, rng)
    greedy = greedy_from_logits(logits, spec)
    flip = rng.random(greedy.shape) < cfg.noise
    return np.where(flip, random_actions(spec, rng), greedy)


class Policy:
    """Acting policy around a StackedActor: `greedy(obs)` or `explore(obs, env_step)`."""

    def __init__(self, actor: StackedActor, spec: EnvSpec, cfg: ExploreConfig, rng: np.random.Generator) -> None:
        self.actor, self.spec, self.cfg, self.rng = actor, spec, cfg, rng

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        return greedy_from_logits(actor_logits(self.actor, obs), self.spec)

    def explore(self, obs: np.ndarray, env_step: int) -> np.ndarray:
        if env_step < self.cfg.warmup_steps:
            return random_actions(self.spec, self.rng)
        return explore_actions(actor_logits(self.actor, obs), self.spec, self.cfg, self.rng)
