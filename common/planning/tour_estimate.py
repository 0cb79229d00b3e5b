"""A quick closed-tour estimate (nearest neighbour + 2-opt) for feasibility checks.

Not the onboard GA-TSP solver: this only tells the ground station, at planning time, how
long a UAV's tour through its cluster will be at most, so that a fleet that cannot fly
its shares within its endurance is refused before anything is published.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["estimate_tour"]

FloatArray = NDArray[np.float64]


def estimate_tour(base_m: FloatArray, points_m: FloatArray, *, max_passes: int = 50) -> tuple[
    NDArray[np.intp], float
]:
    """Closed tour base -> points -> base: (visiting order of ``points_m`` rows, length m).

    base_m: (2,) metres; points_m: (n, 2) metres. Nearest-neighbour construction from the
    base, then first-improvement 2-opt (vectorised over the second edge) until no move
    shortens the tour or ``max_passes`` passes.
    """
    n = points_m.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.intp), 0.0
    nodes = np.vstack([base_m[None, :], points_m])
    dist = np.hypot(*(nodes[:, None, :] - nodes[None, :, :]).transpose(2, 0, 1))
    tour = [0]
    free = np.ones(n + 1, dtype=bool)
    free[0] = False
    for _ in range(n):
        row = np.where(free, dist[tour[-1]], np.inf)
        nxt = int(np.argmin(row))
        tour.append(nxt)
        free[nxt] = False
    route = np.array([*tour, 0], dtype=np.intp)
    for _ in range(max_passes):
        improved = False
        for i in range(1, n):
            a, b = route[i - 1], route[i]
            c, d = route[i + 1 : n + 1], route[i + 2 : n + 2]
            gain = dist[a, b] + dist[c, d] - dist[a, c] - dist[b, d]
            j = int(np.argmax(gain))
            if gain[j] > 1e-9:
                k = i + 1 + j
                route[i : k + 1] = route[i : k + 1][::-1]
                improved = True
        if not improved:
            break
    length = float(dist[route[:-1], route[1:]].sum())
    return route[1:-1] - 1, length
