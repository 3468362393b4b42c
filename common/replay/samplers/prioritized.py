"""Proportional prioritised sampler (Schaul et al. 2016), the PerMAD3 baseline.

P(i) = p_i / sum_k p_k with p_i = (|td_i| + eps)^alpha, held in a float64 `SumTree`. A minibatch is drawn by
stratified sampling (target j in [j, j+1) * total / n). New transitions get the largest raw priority seen
so far, `max(|td| + eps)` (starting at 1.0), raised to alpha: a constant there instead of the max is a bug
reported against RLlib (ray-project/ray#11750); the max never decreases, so fresh data is drawn soon.
"""

from __future__ import annotations

import numpy as np

from common.replay.samplers.base import check_alpha_eps, check_priorities, load_array
from common.replay.sumtree import SumTree


class PrioritizedSampler:
    """Sum-tree sampler; the per-draw probability of slot i is leaf_i / total."""

    name = "per"

    def __init__(self, capacity: int, alpha: float = 0.6, eps: float = 1e-6) -> None:
        check_alpha_eps(alpha, eps)
        self.alpha = float(alpha)
        self.eps = float(eps)
        self.capacity = int(capacity)
        self.tree = SumTree(capacity)
        self.max_raw = 1.0

    def insert(self, slots: np.ndarray) -> None:
        self.tree.set(slots, np.full(len(slots), self.max_raw**self.alpha))

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        slots = self.tree.sample_stratified(n, rng)
        return slots, self.tree.leaves(slots) / self.tree.total

    def update(self, slots: np.ndarray, priorities: np.ndarray) -> None:
        raw = check_priorities(priorities) + self.eps
        if raw.size:
            self.max_raw = max(self.max_raw, float(raw.max()))
        self.tree.set(slots, raw**self.alpha)

    def probabilities(self) -> np.ndarray:
        total = self.tree.total
        return self.tree.leaves().copy() / total if total > 0 else np.zeros(self.tree.capacity)

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"sampler/tree": self.tree.nodes.copy(), "sampler/max_raw": np.asarray(self.max_raw)}

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None:
        self.tree.nodes[...] = load_array(d, "sampler/tree", self.tree.nodes)
        self.max_raw = float(d["sampler/max_raw"])
