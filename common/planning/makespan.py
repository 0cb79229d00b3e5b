"""Makespan-aware allocation: move PoIs between UAVs until the longest tour is as short as it gets.

Starts from a clustering (K-means) and the GA tours of its clusters. A round repeatedly
takes the UAV whose tour takes longest and moves one of its PoIs into another UAV's tour,
at that tour's cheapest insertion point, choosing the move that most lowers the larger
of the two tour times; a move must keep the receiving UAV within its time limit. When no
move helps, every changed tour is re-solved by the GA and a new round starts, until the
longest tour stops improving. All times are seconds (tour length / cruise speed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .tsp_ga import TourResult, solve_enhanced, tour_length

__all__ = ["BalancedTours", "balance_makespan", "solve_cluster_tours", "sweep_labels"]

FloatArray = NDArray[np.float64]
TourSolver = Callable[[FloatArray, np.random.Generator], TourResult]


@dataclass(frozen=True)
class BalancedTours:
    """labels: (n,) UAV index of each PoI; tours: per UAV the GA result on its sub-problem
    (node 0 = base, node i = the i-th of its PoIs in ascending PoI order); orders: per UAV
    the PoI indices (0-based, into the n PoIs) in flight order; times_s: (k,) tour times."""

    labels: NDArray[np.intp]
    tours: tuple[TourResult, ...]
    orders: tuple[NDArray[np.intp], ...]
    times_s: FloatArray


def _default_solver(dist: FloatArray, rng: np.random.Generator) -> TourResult:
    return solve_enhanced(dist, rng)


def solve_cluster_tours(
    dist: FloatArray, labels: NDArray[np.intp], k: int, rng: np.random.Generator,
    solver: TourSolver = _default_solver,
) -> tuple[tuple[TourResult, ...], tuple[NDArray[np.intp], ...]]:
    """GA tour of every cluster. ``dist`` is (n+1, n+1) with node 0 the base, node i+1 PoI i."""
    tours, orders = [], []
    for j in range(k):
        members = np.flatnonzero(labels == j)
        nodes = np.concatenate([[0], members + 1])
        if members.size == 0:
            tours.append(TourResult(np.zeros(1, np.intp), 0.0, np.zeros(1), 0, 0.0))
            orders.append(np.zeros(0, np.intp))
            continue
        result = solver(dist[np.ix_(nodes, nodes)], rng)
        tours.append(result)
        orders.append(members[result.order[1:] - 1])
    return tuple(tours), tuple(orders)


def _cycle(order: NDArray[np.intp]) -> NDArray[np.intp]:
    """Node ids (base 0, PoI i -> i + 1) of the closed tour, base first."""
    return np.concatenate([[0], order + 1]).astype(np.intp)


def sweep_labels(dist: FloatArray, angles_rad: FloatArray, speeds_mps: FloatArray,
                 ) -> NDArray[np.intp]:
    """Angular sectors around the base, one per UAV, sized so tour times come out even.

    The classic sweep: PoIs sorted by bearing from the base (cut at the widest empty
    gap) are dealt to UAVs in turn, each taking PoIs while its cheapest-insertion tour
    stays within a threshold time, found by bisection. Petal-shaped tours like these are
    what a fleet needs when the base is far from the region. Returns labels (n,).
    """
    n, k = angles_rad.shape[0], speeds_mps.shape[0]
    order = np.argsort(angles_rad, kind="stable")
    gaps = np.diff(np.concatenate([angles_rad[order], [angles_rad[order[0]] + 2 * np.pi]]))
    order = np.roll(order, -(int(np.argmax(gaps)) + 1))
    nodes = order + 1

    def deal(limit_s: float) -> NDArray[np.intp] | None:
        labels = np.empty(n, dtype=np.intp)
        j, tour, length = 0, [0], 0.0
        for node in nodes:
            cycle = np.asarray(tour)
            nxt = np.roll(cycle, -1)
            cost = dist[cycle, node] + dist[node, nxt] - dist[cycle, nxt]
            e = int(np.argmin(cost))
            if len(tour) > 1 and (length + cost[e]) / speeds_mps[j] > limit_s:
                j += 1
                if j >= k:
                    return None
                tour, length = [0], 0.0
                cost = np.array([2.0 * dist[0, node]])
                e = 0
            tour.insert(e + 1, int(node))
            length += float(cost[e])
            labels[node - 1] = j
        return labels

    lo = 2.0 * float(dist[0, 1:].max()) / float(speeds_mps.max())
    hi = lo
    found = deal(hi)
    while found is None:
        hi *= 1.5
        found = deal(hi)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        attempt = deal(mid)
        if attempt is None:
            lo = mid
        else:
            hi, found = mid, attempt
        if hi - lo < 1e-3 * hi:
            break
    return found


def balance_makespan(
    dist: FloatArray,
    labels: NDArray[np.intp],
    speeds_mps: FloatArray,
    limits_s: FloatArray,
    rng: np.random.Generator,
    *,
    rounds: int = 8,
    solver: TourSolver = _default_solver,
    angles_rad: FloatArray | None = None,
) -> BalancedTours:
    """Rebalance ``labels`` (n,) among k = len(speeds_mps) UAVs to minimise the longest tour.

    dist: (n+1, n+1) flyable distances, node 0 the base; limits_s: (k,) each UAV's usable
    flight time (a move never pushes a tour past it, though the start may already be).
    With ``angles_rad`` (n,), the PoIs' bearings from the base, a second start from
    :func:`sweep_labels` is improved the same way and the better outcome is kept.
    """
    best = _improve(dist, labels, speeds_mps, limits_s, rng, rounds, solver)
    if angles_rad is not None and speeds_mps.shape[0] > 1:
        sweep = sweep_labels(dist, angles_rad, speeds_mps)
        other = _improve(dist, sweep, speeds_mps, limits_s, rng, rounds, solver)
        if other.times_s.max() < best.times_s.max() - 1e-9:
            best = other
    return best


def _improve(
    dist: FloatArray, labels: NDArray[np.intp], speeds_mps: FloatArray, limits_s: FloatArray,
    rng: np.random.Generator, rounds: int, solver: TourSolver,
) -> BalancedTours:
    """PoI moves from one start, as described in the module docstring."""
    k = speeds_mps.shape[0]
    labels = labels.copy()
    tours, orders = solve_cluster_tours(dist, labels, k, rng, solver)
    best = _snapshot(labels, tours, orders, speeds_mps)
    for _ in range(rounds):
        cycles = [_cycle(o) for o in orders]
        lengths = np.array([tour_length(dist, c) if c.size > 1 else 0.0 for c in cycles])
        changed = np.zeros(k, dtype=bool)
        for _ in range(20 * dist.shape[0]):
            move = None
            for a in np.argsort(-(lengths / speeds_mps), kind="stable"):
                move = _best_move(dist, cycles, lengths, speeds_mps, limits_s, int(a))
                if move is not None:
                    break
            if move is None:
                break
            a, b, pos_a, pos_b, new_len_a, new_len_b = move
            node = cycles[a][pos_a]
            cycles[a] = np.delete(cycles[a], pos_a)
            cycles[b] = np.insert(cycles[b], pos_b + 1, node)
            lengths[a], lengths[b] = new_len_a, new_len_b
            changed[a] = changed[b] = True
        if not changed.any():
            break
        for j in range(k):
            labels[cycles[j][1:] - 1] = j
        tours, orders = solve_cluster_tours(dist, labels, k, rng, solver)
        candidate = _snapshot(labels, tours, orders, speeds_mps)
        if candidate.times_s.max() >= best.times_s.max() - 1e-9:
            break
        best = candidate
    return best


def _snapshot(labels: NDArray[np.intp], tours: tuple[TourResult, ...],
              orders: tuple[NDArray[np.intp], ...], speeds_mps: FloatArray) -> BalancedTours:
    times = np.array([t.length for t in tours]) / speeds_mps
    return BalancedTours(labels.copy(), tours, orders, times)


#: Moves are judged first on the fleet's longest tour time, then on the sum of tour times
#: to this power: a smooth stand-in for the maximum that lets a PoI cascade from a long
#: tour through a middling one. The pair is a strict potential, so moves cannot cycle.
_POWER = 8.0


def _best_move(
    dist: FloatArray, cycles: list[NDArray[np.intp]], lengths: FloatArray,
    speeds_mps: FloatArray, limits_s: FloatArray, a: int,
) -> tuple[int, int, int, int, float, float] | None:
    """The best single PoI move out of tour ``a``: (from, to, position in a, insertion edge
    in the receiver, new length of a, new length of the receiver), or None when no move
    lowers (longest tour time, sum of (T_i / T_max)^8) lexicographically."""
    ca = cycles[a]
    if ca.size <= 1:
        return None
    times = lengths / speeds_mps
    scale = float(times.max())
    if scale <= 0.0:
        return None
    nodes = ca[1:]  # candidate PoIs (not the base)
    prev = ca[:-1]
    nxt = np.roll(ca, -1)[1:]
    saving = dist[prev, nodes] + dist[nodes, nxt] - dist[prev, nxt]  # (m,)
    new_a = (lengths[a] - saving) / speeds_mps[a]
    best: tuple[int, int, int, int, float, float] | None = None
    best_key = (scale * (1.0 - 1e-12), 0.0)
    for b, cb in enumerate(cycles):
        if b == a:
            continue
        others = np.delete(times, [a, b])
        rest_max = float(others.max()) if others.size else 0.0
        u, v = cb, np.roll(cb, -1)
        insert = dist[np.ix_(nodes, u)] + dist[np.ix_(nodes, v)] - dist[u, v][None, :]
        edge = np.argmin(insert, axis=1)
        cost = insert[np.arange(nodes.size), edge]
        new_b = (lengths[b] + cost) / speeds_mps[b]
        new_max = np.maximum(rest_max, np.maximum(new_a, new_b))
        delta = ((new_a / scale) ** _POWER + (new_b / scale) ** _POWER
                 - (times[a] / scale) ** _POWER - (times[b] / scale) ** _POWER)
        ok = (new_b <= limits_s[b]) & (
            (new_max < scale * (1.0 - 1e-9)) | ((new_max <= scale) & (delta < -1e-12)))
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        pick = idx[np.lexsort((delta[idx], new_max[idx]))[0]]
        key = (float(new_max[pick]), float(delta[pick]))
        if best is None or key < best_key:
            best_key = key
            best = (a, b, int(pick) + 1, int(edge[pick]), float(lengths[a] - saving[pick]),
                    float(lengths[b] + cost[pick]))
    return best
