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


def greedy_from_logits(logits: np.ndarray, spec: EnvSpec) -> np.ndarray:
    """Per-field argmax: logits [..., action_dim] -> indices [..., n_fields] (any leading shape)."""
    if spec.n_fields == 1:
        return logits.argmax(-1)[..., None].astype(np.int64)
    out = np.empty((*logits.shape[:-1], spec.n_fields), np.int64)
    lo = 0
    for f, width in enumerate(spec.action_fields):
        out[..., f] = logits[..., lo:lo + width].argmax(-1)
        lo += width
    return out


def sample_from_logits(logits: np.ndarray, spec: EnvSpec, rng: np.random.Generator) -> np.ndarray:
    """Gumbel-max: argmax(logits + Gumbel noise) is a sample of softmax(logits)."""
    return greedy_from_logits(logits + _gumbel(logits.shape, rng), spec)


def _gumbel(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    return -np.log(-np.log(rng.uniform(1e-10, 1.0, size=shape)))


def _epsilon(greedy: np.ndarray, spec: EnvSpec, noise: float, rng: np.random.Generator) -> np.ndarray:
    """Each index of `greedy` [n_agents, n_fields] replaced by a uniform one with probability `noise`."""
    flip = rng.random(greedy.shape) < noise
    return np.where(flip, random_actions(spec, rng), greedy)


def explore_actions(logits: np.ndarray, spec: EnvSpec, cfg: ExploreConfig, rng: np.random.Generator) -> np.ndarray:
    if cfg.kind == "gumbel":
        return sample_from_logits(logits, spec, rng)
    return _epsilon(greedy_from_logits(logits, spec), spec, cfg.noise, rng)


def explore_members(logits: np.ndarray, spec: EnvSpec, cfg: ExploreConfig, rngs: list[np.random.Generator],
                    members: np.ndarray, warm: np.ndarray) -> np.ndarray:
    """A population's exploring actions [S, n_agents, n_fields] from its logits [S, n_agents, action_dim].

    Member k (where `members[k]`) acts uniformly at random while `warm[k]`, else as `explore_actions` would
    with its own generator `rngs[k]`: each member draws the same numbers in the same order as there, so its
    actions do not depend on the other members; only the argmax work is shared (one call for all of them).
    Members not acting get zeros."""
    s = len(rngs)
    out = np.zeros((s, spec.n_agents, spec.n_fields), np.int64)
    learned = np.flatnonzero(members & ~warm)
    for k in np.flatnonzero(members & warm):
        out[k] = random_actions(spec, rngs[k])
    if not len(learned):
        return out
    if cfg.kind == "gumbel":
        gumbel = np.stack([_gumbel(logits.shape[1:], rngs[k]) for k in learned])
        out[learned] = greedy_from_logits(logits[learned] + gumbel, spec)
        return out
    greedy = greedy_from_logits(logits[learned], spec)
    for i, k in enumerate(learned):
        out[k] = _epsilon(greedy[i], spec, cfg.noise, rngs[k])
    return out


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
