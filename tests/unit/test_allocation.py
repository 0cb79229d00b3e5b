"""Allocation: every PoI to exactly one UAV; balanced shares follow autonomy."""

from __future__ import annotations

import numpy as np
import pytest

from uavcov.common.planning.allocation import (
    allocate,
    balanced_kmeans,
    plain_kmeans,
    proportional_sizes,
)

POINTS = np.random.default_rng(0).uniform(0, 2000, size=(150, 2))


def test_plain_kmeans_assigns_every_poi_once_to_a_non_empty_cluster() -> None:
    alloc = plain_kmeans(POINTS, 5, seed=3)
    assert alloc.labels.shape == (150,)
    assert set(alloc.labels.tolist()) == set(range(5))
    assert np.allclose(alloc.centres_m[2], POINTS[alloc.labels == 2].mean(axis=0))


def test_kmeans_is_deterministic_by_seed() -> None:
    a = plain_kmeans(POINTS, 4, seed=1)
    b = plain_kmeans(POINTS, 4, seed=1)
    assert np.array_equal(a.labels, b.labels)


def test_balanced_sizes_are_proportional_to_autonomy() -> None:
    autonomy = np.array([12_000.0, 6_000.0, 6_000.0, 24_000.0])
    alloc = balanced_kmeans(POINTS, autonomy, seed=0)
    sizes = np.bincount(alloc.labels, minlength=4)
    assert sizes.tolist() == proportional_sizes(150, autonomy).tolist()
    assert sizes.sum() == 150
    assert np.allclose(sizes / 150, autonomy / autonomy.sum(), atol=0.02)


def test_balanced_clusters_stay_compact() -> None:
    # Capacitated K-means should cost little more than plain K-means on equal shares.
    autonomy = np.ones(3)
    plain = plain_kmeans(POINTS, 3, seed=0)
    balanced = balanced_kmeans(POINTS, autonomy, seed=0)

    def inertia(labels: np.ndarray, centres: np.ndarray) -> float:
        return float(((POINTS - centres[labels]) ** 2).sum())

    assert inertia(balanced.labels, balanced.centres_m) <= 1.3 * inertia(plain.labels,
                                                                          plain.centres_m)


@pytest.mark.parametrize(("n", "weights"), [(10, [1, 1, 1]), (7, [5, 1]), (4, [1, 1, 1, 1])])
def test_proportional_sizes_sum_to_n_and_give_everyone_one(n: int, weights: list[int]) -> None:
    sizes = proportional_sizes(n, np.asarray(weights, dtype=float))
    assert sizes.sum() == n
    assert (sizes >= 1).all()


def test_allocate_rejects_an_unknown_mode() -> None:
    with pytest.raises(ValueError, match="unknown allocation mode"):
        allocate(POINTS, np.ones(2), 0, "random")
