"""A UAV's share longer than one battery, split into sorties from its pad and back (pure).

Issue 17. :func:`solve_sorties` partitions a UAV's PoIs into *sorties*, each a closed,
flyable tour pad -> PoIs -> pad whose energy (:func:`.energy.tour_energy_wh`: climb,
tour, holds, descent, in the model's wind) is within the battery's ``usable_wh``, and
minimises the UAV's *mission time*: the sorties' flight times (wind-aware, the holds at
the PoIs with a camera) plus ``swap_s`` for each battery swap between two sorties.

The method is route-first, cluster-second (docs/sorties.md):

1. *giant orders* of all the share's PoIs: the share's closed tour from the pad (the GA's,
   or ``giant_order``), parallel lanes from the pad flown out and back in turn, and
   petals about the pad (as many as the tour's energy needs, and one or two more), each
   petal a closed tour of its own;
2. an exact *split* of each (Prins' split): a shortest path over its positions where a
   sortie is a run of consecutive PoIs, costing its flight time plus one swap, allowed
   while its energy fits; flown forward and backward in wind (which makes them differ),
   with each leg's energy and time taken from the same model on the flyable path
   (exact with a camera, every PoI then being flown rest to rest; close without);
3. on the best two splits, each sortie re-ordered as its own closed tour from the pad
   (2-opt and Or-opt), kept only when its exact time is no worse and its energy fits;
4. the sorties, read as a new giant order by their bearing from the pad, split again (a
   boundary may move between two neighbours) while the mission shortens;
5. each sortie of the best plan solved once more by the memetic GA, kept when faster.

Every sortie returned is verified on its final flyable path with the exact model; one
the split's estimate let through above the budget makes the split run again with a
smaller budget (and, at worst, is halved). :func:`naive_sorties` is the benchmark's
reference: the share's tour flown in its order and cut where the battery runs out.

Deterministic given ``rng`` (the GA's tour when no ``giant_order`` is given, and step 5).
ENU metres, seconds, joules inside, Wh in the plan.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from uavcov.common.mission import RoutingSettings

from .energy import (
    EnergyModel,
    ground_speeds_mps,
    longest_out_and_back_m,
    tour_energy_wh,
    tour_leg_costs,
)
from .flyable import FlyableSpace
from .progress import ProgressFn
from .routing import BASE_VERTEX, DETOUR_VERTEX, tour_solver
from .tour_time import WPNAV_ACCEL_MPS2
from .tsp_ga import neighbour_lists, solve_enhanced

__all__ = ["SortiePlan", "naive_sorties", "solve_sorties"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

_J_PER_WH = 3600.0
_MAX_MARGIN_ROUNDS = 8  # re-splits with a smaller budget before halving what still exceeds
_MAX_RESPLITS = 1  # rounds of step 4 (more seldom pay)
_LANE_WIDTHS = (1.0,)
_IMPROVED = 2  # the best splits improved (steps 3 and 4)
_POLISH_POPULATION = 4  # the GA's population in step 5
_POLISH_STALL = 30  # and the generations without a better tour it stops after
_SPLIT_CELLS = 1 << 18  # runs whose costs the split holds at once (memory)
_TOL_J = 0.5  # J: the vectorised sums may differ from tour_energy_j by rounding (~1e-4 J)


@dataclass(frozen=True)
class SortiePlan:
    """A UAV's share split into sorties, each from the pad back to the pad.

    ``poi_orders``: the PoI ids of each sortie in flight order; ``paths_m``: each (m_k, 2)
    ENU m, pad -> ... -> pad, no-fly detour points included; ``path_pois``: each (m_k,)
    the PoI id per vertex, :data:`~.routing.BASE_VERTEX` (-2) at both pad ends,
    :data:`~.routing.DETOUR_VERTEX` (-1) at detour points; ``leg_speeds_mps``: each
    (m_k - 1,) the ground speed (m/s) to command on each leg so that the vehicle keeps its
    airspeed in the wind (all the airspeed in still air); ``energy_wh``: predicted energy
    per sortie, climb and descent included; ``flight_s``: predicted flight time per sortie
    (s), wind-aware, holds at the PoIs with a camera, climb and descent excluded;
    ``lengths_m``: each path's length (m); ``swap_s``: the battery swap between two
    sorties (s); ``solve_s``: wall time of the whole split (s); ``generations`` and
    ``history_m`` (generations,): the GA's tour solve (0 and empty when the giant tour was
    given); ``pad_m``: the pad (ENU m), for the paths of a plan with no sortie.
    """

    poi_orders: tuple[tuple[int, ...], ...]
    paths_m: tuple[FloatArray, ...]
    path_pois: tuple[IntArray, ...]
    leg_speeds_mps: tuple[FloatArray, ...]
    energy_wh: tuple[float, ...]
    flight_s: tuple[float, ...]
    lengths_m: tuple[float, ...]
    swap_s: float
    solve_s: float
    generations: int
    history_m: FloatArray
    pad_m: tuple[float, float] | None = None

    @property
    def count(self) -> int:
        """Number of sorties."""
        return len(self.poi_orders)

    @property
    def mission_s(self) -> float:
        """The UAV's mission time (s): every sortie's flight plus a swap between two."""
        return float(sum(self.flight_s)) + self.swap_s * max(self.count - 1, 0)

    @property
    def poi_order(self) -> tuple[int, ...]:
        """Every PoI id in flight order, sortie after sortie."""
        return tuple(p for order in self.poi_orders for p in order)

    @property
    def length_m(self) -> float:
        """Total path length (m)."""
        return float(sum(self.lengths_m))

    @property
    def path_m(self) -> FloatArray:
        """(m, 2) every sortie's path, one after the other, the pad between two kept once;
        with no sortie the pad twice (as :func:`~.routing.solve_route` routes no PoI)."""
        if not self.paths_m:
            pad = np.zeros((0, 2)) if self.pad_m is None else np.array([self.pad_m] * 2)
            return np.asarray(pad, dtype=np.float64)
        parts = [self.paths_m[0], *(p[1:] for p in self.paths_m[1:])]
        return np.vstack(parts)

    @property
    def path_poi(self) -> IntArray:
        """(m,) the tags of :attr:`path_m` (as ``path_pois``)."""
        if not self.path_pois:
            size = 0 if self.pad_m is None else 2
            return np.full(size, BASE_VERTEX, dtype=np.intp)
        parts = [self.path_pois[0], *(p[1:] for p in self.path_pois[1:])]
        return np.concatenate(parts).astype(np.intp)


def _meets_box(pts: FloatArray, diff: FloatArray, box: FloatArray) -> NDArray[np.bool_]:
    """(k, k) whether the segment ``pts[j] -> pts[i]`` (``diff[i, j]`` = ``pts[i] -
    pts[j]``) meets the closed rectangle ``box`` (x0, y0, x1, y1): Liang-Barsky clipping."""
    enter = np.zeros(diff.shape[:2])
    leave = np.ones(diff.shape[:2])
    ok = np.ones(diff.shape[:2], dtype=bool)
    for axis in (0, 1):
        start = pts[None, :, axis]  # from pts[j]
        d = diff[..., axis]
        lo, hi = float(box[axis]), float(box[axis + 2])
        still = d == 0.0
        ok &= ~still | ((start >= lo) & (start <= hi))
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (lo - start) / d
            t1 = (hi - start) / d
        near = np.where(still, -np.inf, np.minimum(t0, t1))
        far = np.where(still, np.inf, np.maximum(t0, t1))
        enter = np.maximum(enter, near)
        leave = np.minimum(leave, far)
    return ok & (enter <= leave)


@dataclass(frozen=True)
class _Flown:
    """One sortie verified on its flyable path: ``run`` (PoI indices, flight order)."""

    run: tuple[int, ...]
    path_m: FloatArray
    path_poi: IntArray
    energy_j: float
    flight_s: float
    length_m: float


class _Share:
    """A share's PoIs, the flyable space, the model, and what is cached between steps."""

    def __init__(self, pad_m: ArrayLike, pois_m: ArrayLike, poi_ids: Sequence[int],
                 no_fly: Sequence[Polygon | Sequence[tuple[float, float]]],
                 routing: RoutingSettings, *, model: EnergyModel, swap_s: float,
                 speed_mps: float, alt_m: float, hold_s: float | None) -> None:
        self.pad = np.asarray(pad_m, dtype=np.float64).reshape(2)
        self.pois = np.asarray(pois_m, dtype=np.float64).reshape(-1, 2)
        self.ids = np.asarray([int(i) for i in poi_ids], dtype=np.intp)
        if self.ids.shape[0] != self.pois.shape[0]:
            raise ValueError(f"{self.ids.shape[0]} poi_ids for {self.pois.shape[0]} "
                             "PoI positions")
        if not (math.isfinite(swap_s) and swap_s >= 0):
            raise ValueError(f"swap_s must be a finite number >= 0, got {swap_s!r}")
        if not (math.isfinite(alt_m) and alt_m >= 0):
            raise ValueError(f"alt_m must be a finite number >= 0, got {alt_m!r}")
        if hold_s is not None and not (math.isfinite(hold_s) and hold_s >= 0):
            raise ValueError(f"hold_s must be a finite number >= 0 or None, got {hold_s!r}")
        zones = [z if isinstance(z, Polygon) else Polygon(z) for z in no_fly]
        self.space = FlyableSpace(zones, clearance_m=routing.clearance_m)
        self.nodes = np.vstack([self.pad[None, :], self.pois])  # node 0 the pad
        self.names = ["pad", *(f"PoI {i}" for i in self.ids.tolist())]
        self.space.check_points(self.nodes, self.names)
        self.model, self.swap_s, self.speed = model, float(swap_s), float(speed_mps)
        self.alt, self.hold = float(alt_m), hold_s
        self.camera = hold_s is not None
        self.budget_j = model.usable_wh * _J_PER_WH
        self.climb_j = alt_m * model.climb_j_per_m * (1.0 + model.descent_fraction)
        self.dist: FloatArray | None = None  # all flyable distances, when computed
        self.zone_boxes = np.array([z.bounds for z in zones], dtype=np.float64).reshape(-1, 4)
        self._flown: dict[tuple[int, ...], _Flown] = {}
        self.reordered: dict[tuple[int, ...], _Flown] = {}

    @property
    def n(self) -> int:
        """Number of PoIs."""
        return int(self.ids.shape[0])

    def costs(self, path: FloatArray, vertex_node: IntArray,
              extra_stops: NDArray[np.bool_] | None = None) -> tuple[FloatArray, FloatArray]:
        """Energy (J) and time (s) of each *link* of a route between two nodes (its legs
        and detours, and the hold at its end when that is a PoI), (k - 1,) for the k node
        vertices of ``vertex_node`` (m,) (>= 0: a node, -1: a detour point)."""
        stops = (vertex_node >= 1) if self.camera else np.zeros(path.shape[0], dtype=bool)
        if extra_stops is not None:
            stops = stops | extra_stops
        leg_j, leg_s, hold_j, hold_t = tour_leg_costs(
            path, stops, speed_mps=self.speed, model=self.model,
            hold_s=self.hold if self.hold is not None else 0.0)
        at_node = np.flatnonzero(vertex_node >= 0)
        poi_end = vertex_node[at_node[1:]] >= 1
        link_j = np.add.reduceat(leg_j, at_node[:-1]) + np.where(poi_end, hold_j[at_node[1:]], 0)
        link_s = np.add.reduceat(leg_s, at_node[:-1]) + np.where(poi_end, hold_t[at_node[1:]], 0)
        return link_j, link_s

    def star(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(n,) energy (J) and time (s) out from the pad to each PoI (its hold included)
        and back from it, each from rest to rest, as a one-PoI sortie flies them."""
        n = self.n
        order = np.zeros(2 * n, dtype=np.intp)
        order[1::2] = np.arange(1, n + 1)
        path, vertex_node = self.space.route(self.nodes, order.tolist())
        # a sortie stops at its pad, and at the last vertex before it (the way home)
        at_pad = vertex_node == 0
        stops = at_pad | np.roll(at_pad, -1)
        link_j, link_s = self.costs(path, vertex_node, stops)
        return link_j[0::2], link_s[0::2], link_j[1::2], link_s[1::2]

    def fly(self, run: Sequence[int]) -> _Flown:
        """The sortie visiting the PoIs ``run`` (indices) in order, on its flyable path,
        with its exact energy and time (cached)."""
        key = tuple(int(i) for i in run)
        hit = self._flown.get(key)
        if hit is not None:
            return hit
        sub = np.asarray(key, dtype=np.intp)
        nodes = np.vstack([self.pad[None, :], self.pois[sub]])
        path, vertex_node = self.space.route(nodes, list(range(len(key) + 1)))
        tags = np.where(vertex_node > 0, self.ids[sub][np.clip(vertex_node - 1, 0, None)],
                        np.where(vertex_node == 0, BASE_VERTEX, DETOUR_VERTEX))
        stops = (vertex_node > 0) if self.camera else np.zeros(path.shape[0], dtype=bool)
        hold = self.hold if self.hold is not None else 0.0
        leg_j, leg_s, hold_j, hold_t = tour_leg_costs(path, stops, speed_mps=self.speed,
                                                      model=self.model, hold_s=hold)
        energy = float(leg_j.sum() + hold_j.sum()) + self.climb_j  # tour_energy_j's sum
        length = float(np.hypot(*np.diff(path, axis=0).T).sum())
        flown = _Flown(key, path, np.asarray(tags, dtype=np.intp), energy,
                       float(leg_s.sum() + hold_t.sum()), length)
        self._flown[key] = flown
        return flown

    def fits(self, flown: _Flown) -> bool:
        """Whether a sortie is within the battery's usable energy (less a rounding's
        worth, so that :func:`.energy.tour_energy_j`'s own sum agrees)."""
        return flown.energy_j <= self.budget_j - _TOL_J

    def distances(self, sub: IntArray) -> FloatArray:
        """(k + 1, k + 1) flyable distances between the pad and the PoIs ``sub``: straight
        where a leg misses every zone's bounding box, else the flyable space's."""
        idx = np.concatenate([[0], sub + 1])
        if self.dist is not None:
            return np.ascontiguousarray(self.dist[np.ix_(idx, idx)])
        pts = self.nodes[idx]
        diff = pts[:, None, :] - pts[None, :, :]
        out: FloatArray = np.hypot(diff[..., 0], diff[..., 1])
        maybe = np.zeros(out.shape, dtype=bool)
        for box in self.zone_boxes:
            maybe |= _meets_box(pts, diff, box)
        np.fill_diagonal(maybe, False)
        near = np.flatnonzero(maybe.any(axis=1))
        if near.size:
            names = [self.names[i] for i in idx[near].tolist()]
            flyable = np.asarray(self.space.distances(pts[near], names), dtype=np.float64)
            block = np.ix_(near, near)
            out[block] = np.where(maybe[block], flyable, out[block])
        return out


# ---------------------------------------------------------------------------- the split


@dataclass(frozen=True)
class _Tables:
    """What the split needs for one order of the PoIs (``seq`` (n,), indices): the energy
    (J) and time (s) out to and back from each PoI (by index) and, by position, of each
    link ``seq[k] -> seq[k + 1]`` as flown in that order, as prefix sums (n,)."""

    seq: IntArray
    out_j: FloatArray
    out_s: FloatArray
    back_j: FloatArray
    back_s: FloatArray
    cum_j: FloatArray
    cum_s: FloatArray


def _tables(share: _Share, seq: IntArray, star: tuple[FloatArray, ...]) -> _Tables:
    """The split's tables for the order ``seq``, from the flyable path pad -> seq -> pad."""
    n = seq.shape[0]
    cum_j, cum_s = np.zeros(n), np.zeros(n)
    if n > 1:
        path, vertex_node = share.space.route(share.nodes, [0, *(seq + 1).tolist()])
        link_j, link_s = share.costs(path, vertex_node)
        cum_j[1:] = np.cumsum(link_j[1:n])  # PoI to PoI: links 1 .. n - 1
        cum_s[1:] = np.cumsum(link_s[1:n])
    out_j, out_s, back_j, back_s = star
    return _Tables(seq, out_j, out_s, back_j, back_s, cum_j, cum_s)


def _split(share: _Share, t: _Tables, budget_j: float) -> tuple[list[IntArray], float]:
    """Prins' split of ``t.seq``: the runs of consecutive PoIs whose estimated time plus a
    swap each is least, each estimated within ``budget_j`` (a one-PoI run is always
    allowed: it was checked exactly); and that estimate (s, swaps between sorties only)."""
    seq, n = t.seq, t.seq.shape[0]
    cum_j = t.cum_j
    start_j = t.out_j[seq] - cum_j  # a run i..j needs start_j[i] + end_j[j]
    end_j = cum_j + t.back_j[seq]
    start_s = t.out_s[seq] - t.cum_s + share.swap_s
    end_s = t.cum_s + t.back_s[seq]
    best = np.full(n + 1, np.inf)
    best[0] = 0.0
    pred = np.zeros(n + 1, dtype=np.intp)
    left = budget_j - share.climb_j - start_j  # (n,) what a run from i may spend after it
    # the inner links only grow along the run: past ``ends[i]`` no run from i fits
    ends = np.maximum(np.searchsorted(cum_j, left, side="right"), np.arange(1, n + 1))
    width = int((ends - np.arange(n)).max())
    rows = max(1, _SPLIT_CELLS // width)  # the runs' costs, a block of rows at a time
    for top in range(0, n, rows):
        first = np.arange(top, min(top + rows, n))
        ahead = np.minimum(first[:, None] + np.arange(width)[None, :], n - 1)
        ok = end_j[ahead] <= left[first, None]
        ok[:, 0] = True  # one PoI always fits: checked exactly beforehand
        cost = np.where(ok, end_s[ahead] + start_s[first, None], np.inf)
        for row, i in enumerate(first.tolist()):
            end = int(ends[i])
            cand = cost[row, :end - i] + best[i]
            here = best[i + 1:end + 1]  # a view: written through
            better = cand < here
            here[better] = cand[better]
            pred[i + 1:end + 1][better] = i
    runs: list[IntArray] = []
    k = n
    while k > 0:
        runs.append(seq[pred[k]:k])
        k = int(pred[k])
    return runs[::-1], float(best[n] - share.swap_s)


def _feasible_split(share: _Share, t: _Tables) -> tuple[list[_Flown], float]:
    """:func:`_split` made safe: re-split with the budget lowered by what the exact model
    found above it, and at last halve a sortie that still exceeds."""
    budget = share.budget_j
    estimate = math.inf
    runs: list[IntArray] = []
    for _ in range(_MAX_MARGIN_ROUNDS):
        runs, estimate = _split(share, t, budget)
        flown = [share.fly(r.tolist()) for r in runs]
        over = max(f.energy_j - share.budget_j for f in flown)
        if over <= 0:
            return flown, estimate
        budget -= over + _TOL_J + 1e-3 * share.budget_j
    out: list[_Flown] = []
    stack = [r.tolist() for r in runs][::-1]
    while stack:
        run = stack.pop()
        f = share.fly(run)
        if share.fits(f) or len(run) == 1:
            out.append(f)
        else:
            half = len(run) // 2
            stack.extend([run[half:], run[:half]])
    return out, estimate


def _mission_s(share: _Share, flown: Sequence[_Flown]) -> float:
    return float(sum(f.flight_s for f in flown)) + share.swap_s * max(len(flown) - 1, 0)


# ----------------------------------------------------------------------- improvement


def _proxy(share: _Share, dist: FloatArray) -> FloatArray:
    """A symmetric cost of each leg for the local search: its still-air time from rest to
    rest with a camera (every PoI a stop), else its length."""
    if not share.camera:
        return dist
    v, a = share.speed, WPNAV_ACCEL_MPS2
    long = dist >= v * v / a
    return np.asarray(np.where(long, dist / v + v / a, 2.0 * np.sqrt(dist / a)),
                      dtype=np.float64)


def _local_tour(share: _Share, run: Sequence[int]) -> tuple[int, ...]:
    """``run`` (PoI indices) improved as a closed tour from the pad by 2-opt and Or-opt on
    :func:`_proxy`, starting from its own order."""
    from . import tsp_kernels as kernels

    k = len(run)
    if k < 4:
        return tuple(int(i) for i in run)
    sub = np.asarray(run, dtype=np.intp)
    cost = np.ascontiguousarray(_proxy(share, share.distances(sub)))
    nbr = neighbour_lists(cost, 10)
    tour = np.arange(k + 1, dtype=np.int64)
    pos = tour.copy()
    active = np.ones(k + 1, dtype=np.bool_)
    queue = np.zeros(4 * (k + 1) + 16, dtype=np.int64)
    queue[:k + 1] = tour
    kernels.local_search(cost, nbr, tour, pos, active, queue, k + 1)
    start = int(np.flatnonzero(tour == 0)[0])
    ring = np.roll(tour, -start)[1:] - 1
    return tuple(int(i) for i in sub[ring])


def _reorder(share: _Share, flown: _Flown) -> _Flown:
    """The sortie re-ordered as its own closed tour from the pad (:func:`_local_tour`), in
    the better of its two directions: kept when no slower and within the budget."""
    done = share.reordered.get(flown.run)
    if done is not None:
        return done
    order = _local_tour(share, flown.run)
    best = flown
    for candidate in (flown.run[::-1], order, order[::-1]):
        f = share.fly(candidate)
        if share.fits(f) and f.flight_s < best.flight_s - 1e-9:
            best = f
    share.reordered[flown.run] = best
    return best


def _polish(share: _Share, flown: _Flown, rng: np.random.Generator) -> _Flown:
    """Step 5: the sortie's tour solved again by the memetic GA (:func:`.tsp_ga.solve_enhanced`)
    from the pad, on :func:`_proxy`; kept when its exact time is shorter and it fits."""
    k = len(flown.run)
    if k < 4:
        return flown
    sub = np.asarray(flown.run, dtype=np.intp)
    cost = np.ascontiguousarray(_proxy(share, share.distances(sub)))
    result = solve_enhanced(cost, rng, population=_POLISH_POPULATION,
                            stall_generations=_POLISH_STALL)
    order = tuple(int(i) for i in sub[np.asarray(result.order[1:], dtype=np.intp) - 1])
    best = flown
    for candidate in (order, order[::-1]):
        f = share.fly(candidate)
        if share.fits(f) and f.flight_s < best.flight_s - 1e-9:
            best = f
    return best


def _bearing_order(share: _Share, flown: Sequence[_Flown]) -> IntArray:
    """The sorties as one giant order: sorted by the bearing of their centroid from the
    pad, each run so that it turns anticlockwise about the pad."""
    keyed = []
    for f in flown:
        pts = share.pois[np.asarray(f.run, dtype=np.intp)] - share.pad
        c = pts.mean(axis=0)
        first, last = pts[0], pts[-1]
        turn = first[0] * last[1] - first[1] * last[0]
        run = f.run if turn >= 0 else f.run[::-1]
        keyed.append((math.atan2(float(c[1]), float(c[0])), run))
    keyed.sort(key=lambda item: item[0])
    return np.asarray([i for _, run in keyed for i in run], dtype=np.intp)


def _improve(share: _Share, flown: list[_Flown],
             star: tuple[FloatArray, ...]) -> list[_Flown]:
    """Steps 3 and 4: re-order each sortie; split the sorties again as one giant order
    (from two places in it) while the mission gets shorter."""
    flown = [_reorder(share, f) for f in flown]
    best_s = _mission_s(share, flown)
    for _ in range(_MAX_RESPLITS):
        if len(flown) < 2:
            break
        giant = _bearing_order(share, flown)
        half = sum(len(f.run) for f in flown[: len(flown) // 2])
        found: list[_Flown] | None = None
        for seq in (giant, np.roll(giant, -half)):
            cand, _ = _feasible_split(share, _tables(share, np.ascontiguousarray(seq), star))
            cand = [_reorder(share, f) for f in cand]
            cand_s = _mission_s(share, cand)
            if cand_s < best_s - 1e-6:
                best_s, found = cand_s, cand
        if found is None:
            break
        flown = found
    return flown


def _spacing_m(share: _Share) -> float:
    """The PoIs' typical spacing (m): the median distance to the nearest other PoI."""
    if share.n < 2:
        return 1.0
    tree = cKDTree(share.pois)
    d, _ = tree.query(share.pois, k=2)
    return max(float(np.median(d[:, 1])), 1e-3)


def _lane_orders(share: _Share, widths: Sequence[float]) -> list[IntArray]:
    """Giant orders made of parallel lanes flown out from the pad and back in turn.

    The lanes run from the pad toward the PoIs' centroid, each ``width`` PoI spacings
    wide: the PoIs ahead of the pad are flown lane by lane, outward and inward in turn,
    from one side to the other, then those behind it the same way back. The order comes
    back near the pad's line every second lane, so that the split cuts sorties shaped as
    fingers from the pad, which fly over PoIs all the way instead of flying out to a far
    part of the tour and back. Both pairings of the lanes.
    """
    rel = share.pois - share.pad
    centre = rel.mean(axis=0)
    phi = math.atan2(float(centre[1]), float(centre[0]))
    spacing = _spacing_m(share)
    along = rel @ np.array([math.cos(phi), math.sin(phi)])
    across = rel @ np.array([-math.sin(phi), math.cos(phi)])
    ahead = along >= 0
    dist = np.abs(along)
    orders = []
    for width in widths:
        lane = np.floor(across / (width * spacing)).astype(np.intp)
        # ahead: lanes by ascending ``across``; behind: descending, after them
        rank = np.where(ahead, lane - lane.min(), 2 * (lane.max() - lane.min() + 1) - lane)
        _, rank = np.unique(rank, return_inverse=True)
        for parity in (0, 1):
            out = (rank % 2) == parity
            orders.append(np.lexsort((np.where(out, dist, -dist), rank)).astype(np.intp))
    return orders


def _petal_orders(share: _Share, counts: Sequence[int]) -> list[IntArray]:
    """Giant orders made of petals about the pad, each already a good tour of its own.

    For each count ``k``, the PoIs are cut at their bearings from the pad (counted from
    the widest empty bearing) into ``k`` sectors of as many PoIs each; a petal is flown
    out along one half of its sector and back along the other, then improved by
    :func:`_local_tour`; the giant order is the petals in turn. The split then moves the
    petals' boundaries where the battery asks.
    """
    rel = share.pois - share.pad
    r = np.hypot(rel[:, 0], rel[:, 1])
    theta = np.arctan2(rel[:, 1], rel[:, 0])
    ordered = np.sort(theta)
    gaps = np.diff(np.concatenate([ordered, [ordered[0] + 2 * np.pi]]))
    origin = ordered[(int(np.argmax(gaps)) + 1) % ordered.shape[0]]
    by_angle = np.argsort(np.mod(theta - origin, 2 * np.pi), kind="stable")
    orders = []
    for k in counts:
        if 1 < k <= share.n:
            tours = [_petal_tour(share, g, r) for g in np.array_split(by_angle, k)]
            orders.append(np.concatenate(tours))
    return orders


def _petal_tour(share: _Share, petal: IntArray, r: FloatArray) -> IntArray:
    """A petal's PoIs out along the first half of its bearings and back along the other,
    improved by :func:`_local_tour`."""
    half = petal.shape[0] // 2
    out, back = petal[:half], petal[half:]
    first = np.concatenate([out[np.argsort(r[out], kind="stable")],
                            back[np.argsort(-r[back], kind="stable")]])
    return np.asarray(_local_tour(share, first.tolist()), dtype=np.intp)


def _petal_counts(share: _Share, t: _Tables) -> tuple[int, ...]:
    """How many petals to try: what the giant tour's own energy needs, and one or two more."""
    need = float(t.cum_j[-1] + t.out_j[t.seq[0]] + t.back_j[t.seq[-1]])
    fewest = max(math.ceil(need / max(share.budget_j - share.climb_j, 1e-9)), 2)
    return (fewest, fewest + 1, fewest + 2)


# --------------------------------------------------------------------------- the API


def _giant(share: _Share, routing: RoutingSettings, rng: np.random.Generator,
           progress: ProgressFn | None,
           giant_order: Sequence[int] | None) -> tuple[IntArray, int, FloatArray]:
    """The giant tour (PoI indices in order), the GA's generations and history."""
    if giant_order is not None:
        index = {int(p): k for k, p in enumerate(share.ids.tolist())}
        seq = [index.get(int(p), -1) for p in giant_order]
        if sorted(seq) != list(range(share.n)):
            raise ValueError("giant_order must list every PoI id of poi_ids exactly once")
        return np.asarray(seq, dtype=np.intp), 0, np.zeros(0)
    share.dist = np.asarray(share.space.distances(share.nodes, share.names), dtype=np.float64)
    result = tour_solver(routing, progress)(share.dist, rng)
    order = np.asarray(result.order[1:], dtype=np.intp) - 1
    return order, result.generations, np.asarray(result.history, dtype=np.float64)


def _check_reach(share: _Share, star: tuple[FloatArray, ...]) -> None:
    """ValueError naming ``battery_wh`` and the PoI when a PoI cannot be flown out to and
    back within one battery."""
    out_j, _, back_j, _ = star
    alone = share.climb_j + out_j + back_j
    bad = np.flatnonzero(alone > share.budget_j)
    if not bad.size:
        return
    i = int(bad[np.argmax(alone[bad])])
    m = share.model
    straight = float(np.hypot(*(share.pois[i] - share.pad)))
    reach = longest_out_and_back_m(speed_mps=share.speed, model=m, hold_s=share.hold or 0.0,
                                   alt_m=share.alt)
    raise ValueError(
        f"battery_wh {m.battery_wh!r} (usable {m.usable_wh:.1f} Wh) cannot fly out to PoI "
        f"{int(share.ids[i])}, {straight:.0f} m from the pad, and back: that alone needs "
        f"{alone[i] / _J_PER_WH:.1f} Wh (climb and descent {share.climb_j / _J_PER_WH:.1f} "
        f"Wh included); the reach is {reach:.0f} m at {share.speed:g} m/s in this wind"
        f"{f' ({len(bad)} PoIs beyond it)' if len(bad) > 1 else ''}")


def _exact_wh(share: _Share, flown: _Flown) -> float:
    """The sortie's energy (Wh) by :func:`.energy.tour_energy_wh`, checked once more."""
    stops = flown.path_poi >= 0 if share.camera else np.zeros(flown.path_poi.shape, bool)
    wh = tour_energy_wh(flown.path_m, stops, speed_mps=share.speed, model=share.model,
                        hold_s=share.hold or 0.0, alt_m=share.alt)
    if wh > share.model.usable_wh:  # pragma: no cover - the search verified every sortie
        raise AssertionError(f"a sortie needs {wh:.6f} Wh > usable {share.model.usable_wh} Wh")
    return wh


def _plan(share: _Share, flown: Sequence[_Flown], t0: float, generations: int,
          history: FloatArray) -> SortiePlan:
    legs = [np.diff(f.path_m, axis=0) for f in flown]
    return SortiePlan(
        poi_orders=tuple(tuple(int(share.ids[i]) for i in f.run) for f in flown),
        paths_m=tuple(f.path_m for f in flown),
        path_pois=tuple(f.path_poi for f in flown),
        leg_speeds_mps=tuple(ground_speeds_mps(leg, speed_mps=share.speed, model=share.model)
                             for leg in legs),
        energy_wh=tuple(_exact_wh(share, f) for f in flown),
        flight_s=tuple(f.flight_s for f in flown),
        lengths_m=tuple(f.length_m for f in flown),
        swap_s=share.swap_s,
        solve_s=time.perf_counter() - t0,
        generations=generations,
        history_m=history,
        pad_m=(float(share.pad[0]), float(share.pad[1])),
    )


def _start(pad_m: ArrayLike, pois_m: ArrayLike, poi_ids: Sequence[int],
           no_fly: Sequence[Polygon | Sequence[tuple[float, float]]],
           routing: RoutingSettings, rng: np.random.Generator, *, model: EnergyModel,
           swap_s: float, speed_mps: float, alt_m: float, hold_s: float | None,
           progress: ProgressFn | None, giant_order: Sequence[int] | None,
           ) -> tuple[_Share, IntArray, int, FloatArray, tuple[FloatArray, ...]] | None:
    """The share, its giant tour and the out-and-back tables; None with no PoI."""
    share = _Share(pad_m, pois_m, poi_ids, no_fly, routing, model=model, swap_s=swap_s,
                   speed_mps=speed_mps, alt_m=alt_m, hold_s=hold_s)
    ground_speeds_mps(np.zeros((1, 2)), speed_mps=speed_mps, model=model)  # checks them
    if share.n == 0:
        return None
    star = share.star()
    _check_reach(share, star)
    seq, generations, history = _giant(share, routing, rng, progress, giant_order)
    return share, seq, generations, history, star


def _empty(pad_m: ArrayLike, swap_s: float, t0: float) -> SortiePlan:
    pad = np.asarray(pad_m, dtype=np.float64).reshape(2)
    return SortiePlan((), (), (), (), (), (), (), float(swap_s), time.perf_counter() - t0, 0,
                      np.zeros(0), (float(pad[0]), float(pad[1])))


def solve_sorties(pad_m: ArrayLike, pois_m: ArrayLike, poi_ids: Sequence[int],
                  no_fly: Sequence[Polygon | Sequence[tuple[float, float]]],
                  routing: RoutingSettings, rng: np.random.Generator, *,
                  model: EnergyModel, swap_s: float, speed_mps: float, alt_m: float,
                  hold_s: float | None, progress: ProgressFn | None = None,
                  giant_order: Sequence[int] | None = None) -> SortiePlan:
    """A UAV's share split into sorties from ``pad_m`` (2,) that minimise its mission time.

    ``pois_m`` (n, 2) ENU m and their ``poi_ids`` (n,); ``no_fly`` and ``routing`` as
    :func:`~.routing.solve_route`; ``model``: the battery, power and wind; ``swap_s``: a
    battery swap (s); ``speed_mps``: the airspeed flown; ``alt_m``: the altitude climbed
    to from the pad; ``hold_s``: the camera's hold at each PoI (s), None without a camera
    (no stop at the PoIs); ``giant_order``: the PoI ids in an already solved closed-tour
    order from the pad (else solved here by the GA of ``routing`` with ``rng``, reporting
    to ``progress``). Every sortie fits ``model.usable_wh`` by the exact model; a share
    that fits one battery is one sortie; no PoI, no sortie. Raises ValueError naming
    ``battery_wh`` and the PoI when a PoI cannot be flown out to and back on one battery,
    or naming the point when the pad or a PoI is in a no-fly zone or cut off.
    """
    t0 = time.perf_counter()
    started = _start(pad_m, pois_m, poi_ids, no_fly, routing, rng, model=model,
                     swap_s=swap_s, speed_mps=speed_mps, alt_m=alt_m, hold_s=hold_s,
                     progress=progress, giant_order=giant_order)
    if started is None:
        return _empty(pad_m, swap_s, t0)
    share, seq, generations, history, star = started
    whole = share.fly(seq.tolist())
    if share.fits(whole):  # one battery: the tour itself (re-ordered when faster)
        return _plan(share, [_reorder(share, whole)], t0, generations, history)
    # step 2 on every giant order, by its estimate; steps 3 and 4 on the best few
    both_ways = share.model.wind_mps > 0  # in still air a split reads the same backwards
    estimates: list[tuple[float, int, _Tables]] = []
    first = _tables(share, seq, star)
    petals = _petal_orders(share, _petal_counts(share, first))
    for giant in (seq, *_lane_orders(share, _LANE_WIDTHS), *petals):
        for order in (giant, giant[::-1]) if both_ways or giant is seq else (giant,):
            tables = first if order is seq else _tables(share, np.ascontiguousarray(order),
                                                        star)
            estimates.append((_split(share, tables, share.budget_j)[1], len(estimates), tables))
    estimates.sort(key=lambda item: item[:2])
    best = [_improve(share, _feasible_split(share, tables)[0], star)
            for _, _, tables in estimates[:_IMPROVED]]
    chosen = min(best, key=lambda f: _mission_s(share, f))
    return _plan(share, [_polish(share, f, rng) for f in chosen], t0, generations, history)


def naive_sorties(pad_m: ArrayLike, pois_m: ArrayLike, poi_ids: Sequence[int],
                  no_fly: Sequence[Polygon | Sequence[tuple[float, float]]],
                  routing: RoutingSettings, rng: np.random.Generator, *,
                  model: EnergyModel, swap_s: float, speed_mps: float, alt_m: float,
                  hold_s: float | None, progress: ProgressFn | None = None,
                  giant_order: Sequence[int] | None = None) -> SortiePlan:
    """The benchmark's reference, as issue 17 defines it: the UAV's single giant tour (the
    same as :func:`solve_sorties`'s), flown in its order and cut where the battery runs out
    (the next PoI and the way home from it would no longer fit), back to the pad, a swap,
    and out again to where it stopped. Same arguments, checks and errors."""
    t0 = time.perf_counter()
    started = _start(pad_m, pois_m, poi_ids, no_fly, routing, rng, model=model,
                     swap_s=swap_s, speed_mps=speed_mps, alt_m=alt_m, hold_s=hold_s,
                     progress=progress, giant_order=giant_order)
    if started is None:
        return _empty(pad_m, swap_s, t0)
    share, seq, generations, history, star = started
    t = _tables(share, seq, star)
    out_j, back_j = t.out_j[seq], t.back_j[seq]
    room = share.budget_j - share.climb_j
    flown: list[_Flown] = []
    i, n = 0, seq.shape[0]
    while i < n:
        # the farthest j such that every PoI up to it was flown with the way home in hand
        used = out_j[i] + t.cum_j[i:] - t.cum_j[i] + back_j[i:]
        over = np.flatnonzero(used > room)
        j = max(int(over[0]) if over.size else n - i, 1) + i
        while True:  # the estimate may be a little short without a camera: check
            f = share.fly(seq[i:j].tolist())
            if share.fits(f) or j == i + 1:
                break
            j -= 1
        flown.append(f)
        i = j
    return _plan(share, flown, t0, generations, history)
