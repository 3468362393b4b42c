"""What a sample returns: the joint transitions plus Reverb-style sample info, and the importance weights.

Each draw carries its slot, the slot's generation (to send back with the new priority, so updates to a slot
overwritten meanwhile are dropped) and the probability the sampler used for it. Weights are
w_i = (N * P_i)^-beta / max_j w_j (Schaul et al. 2016), so they only ever scale a loss down; the learner must
multiply its per-sample TD loss by them (forgetting to is tensorforce#267) and send back raw |td|, not the
weighted loss (Shmuma/ptan#36).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SampleBatch:
    """A sampled batch. `data` has the insert keys, each with leading dim B."""

    data: dict[str, np.ndarray]
    slots: np.ndarray  # int64[B]
    generations: np.ndarray  # int64[B]
    probabilities: np.ndarray  # float64[B], per-draw probability of each drawn slot
    weights: np.ndarray  # float32[B], importance weights, max == 1


def importance_weights(probabilities: np.ndarray, n_live: int, beta: float) -> np.ndarray:
    """(N * P)^-beta normalised by the batch max; all ones when P is uniform or beta == 0."""
    if not (np.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta must be finite and >= 0, got {beta}")
    log_w = -beta * np.log(n_live * np.asarray(probabilities, dtype=np.float64))
    return np.exp(log_w - log_w.max()).astype(np.float32)
