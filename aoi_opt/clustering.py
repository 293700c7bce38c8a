"""Balanced geometric clustering of devices (SPEC: sizes differ by at most one).

Lloyd's k-means in which the assignment step is an exact balanced assignment: each cluster
has a fixed capacity (``q + 1`` for the first ``r`` clusters, ``q`` for the rest, where
``D = C q + r``) and devices are matched to capacity slots by a minimum-cost assignment of
squared distances (:func:`scipy.optimize.linear_sum_assignment`). Complexity per iteration
is that of a ``D x D`` assignment, ``O(D^3)``; D = 300 takes milliseconds.
"""

from __future__ import annotations

import numpy as np

__all__ = ["balanced_clusters"]


def balanced_clusters(
    points: np.ndarray, n_clusters: int, rng: np.random.Generator, max_iter: int = 50
) -> np.ndarray:
    """Assign points to ``n_clusters`` clusters of sizes differing by at most one.

    Parameters
    ----------
    points : ndarray, shape (D, 2)
        Device positions, metres.
    n_clusters : int
        Number of clusters C, ``1 <= C <= D``.
    rng : numpy.random.Generator
        Source of the k-means++ initial centres.

    Returns
    -------
    labels : ndarray of int64, shape (D,)
        Cluster of each point, clusters numbered by the x then y of their centroids.
    """
    from scipy.optimize import linear_sum_assignment  # scipy.optimize: imported when used

    points = np.asarray(points, dtype=float)
    n = len(points)
    if not 1 <= n_clusters <= n:
        raise ValueError(f"n_clusters must lie in [1, {n}], got {n_clusters}")
    q, r = divmod(n, n_clusters)
    slot_cluster = np.repeat(np.arange(n_clusters), [q + 1] * r + [q] * (n_clusters - r))

    centres = _kmeans_pp(points, n_clusters, rng)
    labels = np.full(n, -1)
    for _ in range(max_iter):
        d2 = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(-1)  # (D, C)
        _, slot = linear_sum_assignment(d2[:, slot_cluster])
        new = slot_cluster[slot]
        if np.array_equal(new, labels):
            break
        labels = new
        centres = np.stack([points[labels == k].mean(0) for k in range(n_clusters)])
    # A canonical numbering makes labels independent of the initialisation's order.
    order = np.lexsort((centres[:, 1], centres[:, 0]))
    rank = np.empty(n_clusters, dtype=np.int64)
    rank[order] = np.arange(n_clusters)
    return rank[labels]


def _kmeans_pp(points: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    # The distance to the nearest centre so far is kept and lowered by each new centre:
    # O(D k) work and O(D) memory, not O(D k^2) and a D x k array per step (same draws).
    centres = [points[rng.integers(len(points))]]
    d2 = ((points - centres[0]) ** 2).sum(-1)
    for _ in range(1, k):
        total = d2.sum()
        idx = rng.choice(len(points), p=d2 / total) if total > 0 else rng.integers(len(points))
        centres.append(points[idx])
        np.minimum(d2, ((points - points[idx]) ** 2).sum(-1), out=d2)
    return np.array(centres)
