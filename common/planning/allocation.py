"""Allocation (paper step 2): split the PoIs into one cluster per UAV.

``kmeans`` is the paper's plain K-means (scikit-learn, seeded). ``balanced`` sizes each
cluster by the UAV's autonomy (speed x endurance): cluster ``j`` gets a share of the PoIs
proportional to ``autonomy_j`` and the PoIs are assigned to centres by a min-cost
transportation problem (scipy's HiGHS), alternating with centre updates — capacitated
K-means (Bradley, Bennett and Demiriz, 2000).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog
from scipy.sparse import coo_matrix, vstack

__all__ = [
    "AllocateFn",
    "Allocation",
    "allocate",
    "balanced_kmeans",
    "plain_kmeans",
    "proportional_sizes",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Allocation:
    """labels: (n,) cluster of each PoI in [0, k); centres_m: (k, 2) cluster centres (m)."""

    labels: NDArray[np.intp]
    centres_m: FloatArray


#: ``allocate``'s signature, for injecting an implementation (e.g. one in a worker process).
AllocateFn = Callable[[NDArray[np.float64], NDArray[np.float64], int, str], "Allocation"]


def allocate(
    points_m: FloatArray, autonomy_m: FloatArray, seed: int, mode: str
) -> Allocation:
    """Split ``points_m`` (n, 2) among len(autonomy_m) UAVs: ``mode`` kmeans or balanced.

    For ``balanced``, cluster j is UAV j's; for ``kmeans`` the clusters come unordered.
    """
    if mode == "balanced":
        return balanced_kmeans(points_m, autonomy_m, seed)
    if mode == "kmeans":
        return plain_kmeans(points_m, autonomy_m.shape[0], seed)
    raise ValueError(f"unknown allocation mode {mode!r}")


def plain_kmeans(points_m: FloatArray, k: int, seed: int) -> Allocation:
    """The paper's K-means: ``k`` clusters minimising the within-cluster squared distance."""
    from sklearn.cluster import KMeans  # heavy import, kept off the start-up path

    if not 1 <= k <= points_m.shape[0]:
        raise ValueError(f"cannot split {points_m.shape[0]} PoIs into {k} clusters")
    km = KMeans(n_clusters=k, n_init=10, random_state=seed).fit(points_m)
    labels = np.asarray(km.labels_, dtype=np.intp)
    return Allocation(labels=labels, centres_m=_centres(points_m, labels, k))


def proportional_sizes(n: int, weights: FloatArray) -> NDArray[np.intp]:
    """Split ``n`` items into integer sizes proportional to ``weights`` (k,), each >= 1.

    Largest-remainder rounding; ties go to the earlier index.
    """
    k = weights.shape[0]
    if n < k:
        raise ValueError(f"cannot give each of {k} clusters a PoI out of {n}")
    share = weights / weights.sum() * (n - k)
    sizes = np.floor(share).astype(np.intp) + 1
    remainder = share - np.floor(share)
    short = n - int(sizes.sum())
    order = np.lexsort((np.arange(k), -remainder))
    sizes[order[:short]] += 1
    return np.asarray(sizes, dtype=np.intp)


def balanced_kmeans(
    points_m: FloatArray, weights: FloatArray, seed: int, *, rounds: int = 30
) -> Allocation:
    """K-means whose cluster ``j`` holds exactly ``proportional_sizes(n, weights)[j]`` PoIs.

    Starts from plain K-means, then alternates an optimal capacitated assignment (squared
    distances to the centres) with centre updates until the labels stop changing.
    Clusters keep the order of ``weights``: cluster j is for UAV j.
    """
    n, k = points_m.shape[0], weights.shape[0]
    sizes = proportional_sizes(n, weights)
    start = plain_kmeans(points_m, k, seed)
    # Give the biggest plain cluster to the biggest share, so the first assignment is close.
    by_size = np.argsort(-np.bincount(start.labels, minlength=k), kind="stable")
    by_share = np.argsort(-sizes, kind="stable")
    centres = np.empty((k, 2))
    centres[by_share] = start.centres_m[by_size]
    labels = np.full(n, -1, dtype=np.intp)
    for _ in range(rounds):
        new = _capacitated_assignment(points_m, centres, sizes)
        if np.array_equal(new, labels):
            break
        labels = new
        centres = _centres(points_m, labels, k)
    return Allocation(labels=labels, centres_m=np.asarray(centres, dtype=float))


def _capacitated_assignment(
    points_m: FloatArray, centres_m: FloatArray, sizes: NDArray[np.intp]
) -> NDArray[np.intp]:
    """Assign points to centres minimising total squared distance with exact cluster sizes."""
    n, k = points_m.shape[0], centres_m.shape[0]
    d2 = ((points_m[:, None, :] - centres_m[None, :, :]) ** 2).sum(axis=2)
    # Variables x[i, j] (point i in cluster j), flattened row-major.
    rows = np.repeat(np.arange(n), k)
    cols = np.arange(n * k)
    each_point = coo_matrix((np.ones(n * k), (rows, cols)), shape=(n, n * k))
    each_cluster = coo_matrix(
        (np.ones(n * k), (np.tile(np.arange(k), n), cols)), shape=(k, n * k)
    )
    res = linprog(
        d2.ravel() / max(float(d2.max()), 1.0),
        A_eq=vstack([each_point, each_cluster]).tocsr(),
        b_eq=np.concatenate([np.ones(n), sizes.astype(float)]),
        bounds=(0.0, 1.0),
        method="highs",
    )
    if not res.success:
        raise RuntimeError(f"capacitated assignment failed: {res.message}")
    # The transportation polytope is integral: the optimum vertex is a 0/1 assignment.
    x = np.asarray(res.x).reshape(n, k)
    return np.asarray(np.argmax(x, axis=1), dtype=np.intp)


def _centres(points_m: FloatArray, labels: NDArray[np.intp], k: int) -> FloatArray:
    """Mean position of each cluster's points, (k, 2)."""
    counts = np.bincount(labels, minlength=k).astype(float)
    sums = np.column_stack([np.bincount(labels, weights=points_m[:, d], minlength=k)
                            for d in range(2)])
    centres: FloatArray = sums / np.maximum(counts, 1.0)[:, None]
    return centres
