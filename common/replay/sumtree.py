"""Vectorised float64 sum tree for proportional prioritised replay.

Layout: an implicit binary tree in one array of `2 * L` floats, `L` the next power of two >= capacity; node 1
is the root, node i has children 2i and 2i+1, leaf k sits at `L + k`. Padding leaves beyond capacity stay 0.

Two bugs seen in real libraries shape this file:
- non-power-of-two segment trees returning wrong indices (vwxyzjn/cleanrl#546): here the leaf count is always
  a power of two and the padding leaves hold 0, so they can never be chosen;
- float32 rounding sampling zero-priority leaves (instadeepai/flashbax#52): sums are float64, every parent is
  recomputed as the exact sum of its two children (no incremental drift), and the descent goes right only if
  `u >= left_sum` AND `right_sum > 0`, so it can never end on a zero leaf while the root is positive.
"""

from __future__ import annotations

import numpy as np


class SumTree:
    """Batched set and batched stratified find over non-negative leaf values."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.n_leaves = 1 << max(0, (self.capacity - 1).bit_length())
        self.depth = self.n_leaves.bit_length() - 1
        self.nodes = np.zeros(2 * self.n_leaves, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.nodes[1])

    def leaves(self, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Leaf values (a copy for index arrays, a view for slices)."""
        return self.nodes[self.n_leaves : self.n_leaves + self.capacity][idx]

    def set(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Set leaves `idx` (distinct, in [0, capacity)) to `values`; recompute ancestors level by level.

        A parent shared by several updated leaves is written several times with the same value, which is
        harmless, so no de-duplication is needed above the leaves.
        """
        idx = np.asarray(idx, dtype=np.int64)
        values = np.asarray(values, dtype=np.float64)
        if idx.size == 0:
            return
        if (values < 0).any() or not np.isfinite(values).all():
            raise ValueError("sum-tree values must be finite and >= 0")
        node = idx + self.n_leaves
        self.nodes[node] = values
        for _ in range(self.depth):
            node >>= 1
            self.nodes[node] = self.nodes[2 * node] + self.nodes[2 * node + 1]

    def find(self, u: np.ndarray) -> np.ndarray:
        """Leaf index for each prefix-sum target `u` in [0, total); never a zero-valued leaf."""
        if self.total <= 0.0:
            raise ValueError("cannot sample from a sum tree whose total is 0")
        u = np.array(u, dtype=np.float64)
        node = np.ones(u.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = 2 * node
            left_sum = self.nodes[left]
            go_right = (u >= left_sum) & (self.nodes[left + 1] > 0.0)
            u -= np.where(go_right, left_sum, 0.0)
            node = left + go_right
        return node - self.n_leaves

    def sample_stratified(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """`n` leaves by stratified sampling: target j is `(j + U_j) / n * total`, U_j ~ U[0, 1)."""
        u = (np.arange(n, dtype=np.float64) + rng.random(n)) * (self.total / n)
        return self.find(u)
