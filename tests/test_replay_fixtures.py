"""Shared helpers for the replay tests: a tiny config dataclass, an MPE-shaped spec, random joint batches.

Named test_replay_*.py so it sits with the replay tests; it defines no tests itself.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from common.replay import Table, make_table
from common.spec import EnvSpec

SPEC = EnvSpec(
    name="simple_tag_like",
    agents=("adversary_0", "adversary_1", "adversary_2", "agent_0"),
    obs_dims=(16, 16, 16, 14),
    action_fields=(5,),
    teams={"adversaries": ("adversary_0", "adversary_1", "adversary_2"), "agents": ("agent_0",)},
    state_dim=62,
    max_cycles=25,
)
FACTORED = EnvSpec(
    name="factored",
    agents=("a", "b"),
    obs_dims=(3, 5),
    action_fields=(5, 3, 7),
    teams={"blue": ("a", "b")},
    state_dim=8,
    max_cycles=10,
)
KINDS = ("uniform", "per", "clustered")


@dataclass(frozen=True)
class _Cfg:
    kind: str = "uniform"
    capacity: int = 100
    alpha: float = 0.6
    eps: float = 1e-6
    n_strata: int = 8
    recluster_every: int = 1000
    cluster_fit_sample: int = 65536
    kmeans_iters: int = 10
    min_size_to_sample: int = 1
    samples_per_insert: float | None = None
    error_buffer: float | None = None


def cfg(**kw: object) -> _Cfg:
    return replace(_Cfg(), **kw)


def table(spec: EnvSpec = SPEC, **kw: object) -> Table:
    return make_table(cfg(**kw), spec)


def batch(n: int, rng: np.random.Generator, spec: EnvSpec = SPEC, start: int = 0) -> dict[str, np.ndarray]:
    """Random joint transitions; `rew[:, 0]` holds a running id (start, start+1, ...) to identify rows."""
    a, d = spec.n_agents, spec.max_obs_dim
    rew = rng.standard_normal((n, a)).astype(np.float32)
    rew[:, 0] = np.arange(start, start + n)
    return {
        "obs": rng.standard_normal((n, a, d)).astype(np.float32),
        "act": rng.integers(0, np.asarray(spec.action_fields), size=(n, a, spec.n_fields)),
        "rew": rew,
        "next_obs": rng.standard_normal((n, a, d)).astype(np.float32),
        "terminated": rng.random((n, a)) < 0.1,
        "truncated": rng.random((n, a)) < 0.1,
    }


def filled(kind: str, capacity: int, rng: np.random.Generator, **kw: object) -> Table:
    """A table of `kind` filled to capacity with random rows."""
    t = table(kind=kind, capacity=capacity, **kw)
    t.insert(batch(capacity, rng))
    return t


def set_priorities(t: Table, priorities: np.ndarray) -> None:
    """Give every live slot 0..size-1 the raw priority `priorities[slot]` through the public API."""
    slots = np.arange(t.size)
    t.update_priorities(slots, t.storage.generation[slots], priorities)
