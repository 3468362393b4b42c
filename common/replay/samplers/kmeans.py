"""1-D k-means (Lloyd's algorithm) for clustering log-priorities into strata; vectorised, no per-point loop.

In one dimension each cluster is an interval between midpoints of sorted centroids, so assignment is
`np.searchsorted(mids, x)` and the update is two `np.bincount`s. For the few strata used here (K <= 32) the
same labels are computed as "how many midpoints lie below x", K-1 vectorised comparisons, which is about ten
times faster than `searchsorted`'s per-element binary search on a million unsorted values. Centroids start
at the (c + 0.5)/k quantiles, which spreads them over the data and makes the fit deterministic.
"""

from __future__ import annotations

import numpy as np

_COMPARE_UP_TO = 31  # midpoints; above this, binary search wins


def assign(x: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """Index of the nearest centroid for every x; `centroids` sorted ascending; ties go to the lower."""
    mids = 0.5 * (centroids[1:] + centroids[:-1])
    if len(mids) > _COMPARE_UP_TO:
        return np.searchsorted(mids, x)
    labels = np.zeros(np.shape(x), dtype=np.int16)
    for m in mids:
        labels += x > m
    return labels


def fit(x: np.ndarray, k: int, iters: int) -> np.ndarray:
    """Sorted centroids of `k` clusters of the values `x` after at most `iters` Lloyd steps.

    An empty cluster keeps its previous centroid (duplicated centroids simply leave one cluster empty,
    which the caller allows). Stops early once the centroids no longer move.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        raise ValueError("k-means needs at least one value")
    centroids = np.quantile(x, (np.arange(k) + 0.5) / k)
    for _ in range(iters):
        labels = assign(x, centroids)
        sums = np.bincount(labels, weights=x, minlength=k)
        counts = np.bincount(labels, minlength=k)
        moved = np.sort(np.where(counts > 0, sums / np.maximum(counts, 1), centroids))
        if np.array_equal(moved, centroids):
            break
        centroids = moved
    return centroids
