"""Routing (paper step 3): each UAV's closed tour from the base, by a genetic algorithm.

Node 0 is the base station; a tour starts and ends there. Two solvers:

* :func:`solve_paper` — the paper's GA as its reference describes it (Pham et al. 2017,
  after Kirk's ``tsp_ga``): the population is shuffled into groups of four each
  generation; the best of a group survives and is copied three times, the copies mutated
  once each by flip (reverse a segment), swap (exchange two cities) and slide (rotate a
  segment) with one random pair of cut points shared by the three; no crossover.
* :func:`solve_enhanced` — the same frame (population, groups of four, flip/swap/slide
  style moves) made memetic: individuals start from nearest-neighbour tours and every
  child is improved by 2-opt and Or-opt with neighbour lists and don't-look bits
  (compiled with numba, cached on disk). Stops on stall, generations or a time budget.

Both take a dense distance matrix (any unit; metres in uavcov) and an injected
``numpy.random.Generator``; :func:`solve_enhanced` also an injected clock.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .progress import ProgressFn

__all__ = [
    "TourResult",
    "nearest_neighbour_order",
    "neighbour_lists",
    "solve_enhanced",
    "solve_paper",
    "tour_length",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: :func:`solve_paper` reports its progress every this many generations (one generation
#: is tens of microseconds for the paper's populations).
PAPER_PROGRESS_EVERY = 50


@dataclass(frozen=True)
class TourResult:
    """A closed tour: ``order`` (n,) node indices starting with 0 (the base), each once;
    ``length`` of the closed tour (back to 0); ``history`` (generations,) best length
    after each generation; ``generations`` run; ``seconds`` of wall time."""

    order: NDArray[np.intp]
    length: float
    history: FloatArray
    generations: int
    seconds: float


def tour_length(dist: FloatArray, order: NDArray[np.integer]) -> float:
    """Length of the closed tour visiting ``order`` then returning to ``order[0]``."""
    idx = np.asarray(order)
    return float(dist[idx, np.roll(idx, -1)].sum())


def _anchored(tour: NDArray[np.integer]) -> NDArray[np.intp]:
    """Rotate a cyclic tour so that it starts at node 0."""
    k = int(np.flatnonzero(tour == 0)[0])
    return np.asarray(np.roll(tour, -k), dtype=np.intp)


def _check(dist: FloatArray) -> int:
    if dist.ndim != 2 or dist.shape[0] != dist.shape[1]:
        raise ValueError(f"distance matrix must be square, got shape {dist.shape}")
    if dist.shape[0] < 2:
        raise ValueError("a tour needs the base and at least one PoI (2 nodes)")
    if not np.isfinite(dist).all():
        raise ValueError("distance matrix has NaN or infinite entries")
    return int(dist.shape[0])


def _trivial(dist: FloatArray, start: float) -> TourResult:
    order = np.arange(dist.shape[0], dtype=np.intp)
    length = tour_length(dist, order)
    return TourResult(order, length, np.array([length]), 0, time.perf_counter() - start)


# --------------------------------------------------------------------------- paper GA


def solve_paper(dist: FloatArray, rng: np.random.Generator, *, population: int = 20,
                generations: int = 100, progress: ProgressFn | None = None) -> TourResult:
    """The paper's GA (groups of 4, flip / swap / slide, no crossover), node 0 anchored.

    ``population`` is rounded up to a multiple of 4. Vectorised with numpy over groups.
    ``progress(generation, generations, {"best_m", "n_nodes"})`` is called every
    :data:`PAPER_PROGRESS_EVERY` generations and after the last.
    """
    t0 = time.perf_counter()
    n = _check(dist)
    m = n - 1  # cities other than the base
    if m < 2:
        return _trivial(dist, t0)
    size = 4 * max(1, math.ceil(population / 4))
    pop = np.argsort(rng.random((size, m)), axis=1) + 1  # random permutations of 1..m
    groups = size // 4
    positions = np.arange(m)
    history = np.empty(generations)
    best_route = pop[0].copy()
    best_len = math.inf

    def lengths(routes: IntArray) -> FloatArray:
        legs = dist[routes[:, :-1], routes[:, 1:]].sum(axis=1)
        return np.asarray(dist[0, routes[:, 0]] + legs + dist[routes[:, -1], 0], dtype=float)

    for g in range(generations):
        d = lengths(pop)
        i_best = int(np.argmin(d))
        if d[i_best] < best_len:
            best_len, best_route = float(d[i_best]), pop[i_best].copy()
        history[g] = best_len
        if progress is not None and (g + 1) % PAPER_PROGRESS_EVERY == 0:
            progress(g + 1, generations, {"best_m": best_len, "n_nodes": n})
        order = rng.permutation(size).reshape(groups, 4)
        winners = pop[order[np.arange(groups), np.argmin(d[order], axis=1)]]  # (groups, m)
        # One pair of cut points I <= J per group, shared by its three mutations (Kirk:
        # sort(ceil(n * rand(1, 2))), so I == J happens).
        cuts = np.sort(rng.integers(0, m, size=(groups, 2)), axis=1)
        i_cut, j_cut = cuts[:, :1], cuts[:, 1:]
        inside = (positions >= i_cut) & (positions <= j_cut)
        flip = np.where(inside, i_cut + j_cut - positions, positions)
        swap = np.where(positions == i_cut, j_cut, np.where(positions == j_cut, i_cut, positions))
        slide = np.where((positions >= i_cut) & (positions < j_cut), positions + 1,
                         np.where(positions == j_cut, i_cut, positions))
        children = np.empty((groups, 4, m), dtype=pop.dtype)
        children[:, 0] = winners
        children[:, 1] = np.take_along_axis(winners, flip, axis=1)
        children[:, 2] = np.take_along_axis(winners, swap, axis=1)
        children[:, 3] = np.take_along_axis(winners, slide, axis=1)
        pop = children.reshape(size, m)
    d = lengths(pop)
    i_best = int(np.argmin(d))
    if d[i_best] < best_len:
        best_len, best_route = float(d[i_best]), pop[i_best].copy()
        history[-1] = best_len
    if progress is not None:
        progress(generations, generations, {"best_m": best_len, "n_nodes": n})
    order_out = np.concatenate([[0], best_route]).astype(np.intp)
    return TourResult(order_out, tour_length(dist, order_out), history, generations,
                      time.perf_counter() - t0)


# --------------------------------------------------------------------------- enhanced GA


def neighbour_lists(dist: FloatArray, k: int) -> IntArray:
    """(n, min(k, n-1)) nearest other nodes of each node, nearest first."""
    n = dist.shape[0]
    k = min(k, n - 1)
    masked = dist + np.diag(np.full(n, np.inf))
    part = np.argpartition(masked, k - 1, axis=1)[:, :k]
    order = np.argsort(np.take_along_axis(masked, part, axis=1), axis=1, kind="stable")
    return np.ascontiguousarray(np.take_along_axis(part, order, axis=1), dtype=np.int64)


def nearest_neighbour_order(dist: FloatArray, start: int = 0) -> IntArray:
    """Greedy nearest-neighbour cycle from ``start`` (n,)."""
    n = dist.shape[0]
    free = np.ones(n, dtype=bool)
    tour = np.empty(n, dtype=np.int64)
    here = start
    for i in range(n):
        tour[i] = here
        free[here] = False
        if i + 1 < n:
            row = np.where(free, dist[here], np.inf)
            here = int(np.argmin(row))
    return tour


def solve_enhanced(
    dist: FloatArray,
    rng: np.random.Generator,
    *,
    population: int = 8,
    max_generations: int = 100_000,
    stall_generations: int | None = None,
    time_budget_s: float | None = None,
    neighbours: int = 10,
    clock: Callable[[], float] = time.perf_counter,
    progress: ProgressFn | None = None,
) -> TourResult:
    """Memetic GA: the paper's frame with locally optimised children (see module doc).

    Stops after ``stall_generations`` generations without a better tour (default
    ``50 + n``), ``max_generations``, or once ``time_budget_s`` seconds have passed on
    ``clock``. ``population`` is rounded up to a multiple of 4. ``progress(generations,
    None, {"best_m", "n_nodes"})`` is called after every block of generations (up to 64;
    the total is open: the GA stops on stall).
    """
    from . import tsp_kernels as k

    t0 = clock()
    n = _check(dist)
    if n <= 3:
        return _trivial(dist, time.perf_counter())
    dist = np.ascontiguousarray(dist, dtype=np.float64)
    size = 4 * max(1, math.ceil(population / 4))
    stall = 50 + n if stall_generations is None else stall_generations
    nbr = neighbour_lists(dist, neighbours)
    k.seed_kernel_rng(int(rng.integers(0, 2**31 - 1)))

    pop = np.empty((size, n), dtype=np.int64)
    starts = np.concatenate([[0], rng.choice(np.arange(1, n), size=min(size - 1, n - 1),
                                             replace=False)])
    for i in range(size):
        tour = nearest_neighbour_order(dist, int(starts[i % starts.shape[0]]))
        pos = np.empty(n, dtype=np.int64)
        pos[tour] = np.arange(n)
        active = np.ones(n, dtype=np.bool_)
        queue = np.empty(4 * n + 16, dtype=np.int64)
        queue[:n] = rng.permutation(n)
        k.local_search(dist, nbr, tour, pos, active, queue, n)
        pop[i] = tour
    lengths = np.array([k.closed_length(dist, t) for t in pop])

    window = max(8, min(50, n // 4))
    history: list[FloatArray] = []
    generations = 0
    since_better = 0
    best = float(lengths.min())
    chunk = max(1, min(64, 20_000 // max(n, 1)))
    while generations < max_generations and since_better < stall:
        if time_budget_s is not None and clock() - t0 >= time_budget_s:
            break
        steps = min(chunk, max_generations - generations)
        block = np.empty(steps)
        k.evolve(dist, nbr, pop, lengths, block, window)
        history.append(block)
        generations += steps
        improved = np.flatnonzero(block < best - 1e-9)
        if improved.size:
            since_better = steps - 1 - int(improved[-1])
            best = float(block[improved[-1]])
        else:
            since_better += steps
        if progress is not None:
            progress(generations, None, {"best_m": best, "n_nodes": n})
    winner = pop[int(np.argmin(lengths))]
    order = _anchored(winner)
    # no generation (the budget went on the initial population): an empty history
    return TourResult(order, tour_length(dist, order),
                      np.concatenate(history) if history else np.zeros(0),
                      generations, clock() - t0)
