"""Re-planning after a UAV loss (pure): give the lost UAV's unvisited PoIs to the UAVs
still flying, within what their batteries have left.

:func:`reallocate` is a greedy cheapest-makespan insertion: orphan PoIs are taken nearest
to the fleet first; each goes to the recipient whose estimated remaining flight (from
where it is, through its remaining PoIs and the new ones, to its pad) grows least in
time, among those that stay within their remaining endurance. Route lengths are
estimated with nearest-neighbour paths in straight lines (the agents then solve their
real tours onboard, around the no-fly zones); PoIs no recipient can take are returned
as ``unassigned``. No I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = ["Reallocation", "Recipient", "path_length_m", "reallocate"]

Point = tuple[float, float]


@dataclass(frozen=True)
class Recipient:
    """A UAV that can take work: where it is and what it still has to do (ENU m).

    ``remaining_endurance_s``: flight time its battery still allows, reserve excluded.
    """

    uav: int
    position_m: Point
    pad_m: Point
    remaining_poi_ids: tuple[int, ...]
    speed_mps: float
    remaining_endurance_s: float


@dataclass(frozen=True)
class Reallocation:
    """``gained``: PoI ids each recipient takes over (in the order given); ``unassigned``:
    PoIs nobody can fly; ``estimated_s``: each recipient's remaining flight time after."""

    gained: dict[int, tuple[int, ...]]
    unassigned: tuple[int, ...]
    estimated_s: dict[int, float]


def path_length_m(start: Point, points: Sequence[Point], end: Point) -> float:
    """Length of a nearest-neighbour path start -> every point -> end (m)."""
    left = list(points)
    here = start
    total = 0.0
    while left:
        k = min(range(len(left)), key=lambda i: math.dist(here, left[i]))
        total += math.dist(here, left[k])
        here = left.pop(k)
    return total + math.dist(here, end)


def reallocate(orphans: Sequence[int], pois_m: Mapping[int, Point],
               recipients: Sequence[Recipient]) -> Reallocation:
    """Spread ``orphans`` (PoI ids, positions in ``pois_m``) over ``recipients``."""
    plans = {r.uav: [pois_m[i] for i in r.remaining_poi_ids] for r in recipients}
    times = {r.uav: path_length_m(r.position_m, plans[r.uav], r.pad_m) / r.speed_mps
             for r in recipients}
    gained: dict[int, list[int]] = {r.uav: [] for r in recipients}
    unassigned: list[int] = []

    def nearest_m(pid: int) -> float:
        p = pois_m[pid]
        return min((math.dist(p, r.position_m) for r in recipients), default=math.inf)

    for pid in sorted(orphans, key=nearest_m):
        best: tuple[float, float, int] | None = None  # (fleet makespan, own time, uav)
        for r in recipients:
            t = path_length_m(r.position_m, [*plans[r.uav], pois_m[pid]], r.pad_m) / r.speed_mps
            if t > r.remaining_endurance_s:
                continue
            score = max(t, max((v for u, v in times.items() if u != r.uav), default=0.0))
            if best is None or (score, t) < best[:2]:
                best = (score, t, r.uav)
        if best is None:
            unassigned.append(pid)
            continue
        uav = best[2]
        plans[uav].append(pois_m[pid])
        gained[uav].append(pid)
        r = next(x for x in recipients if x.uav == uav)
        times[uav] = path_length_m(r.position_m, plans[uav], r.pad_m) / r.speed_mps
    return Reallocation({u: tuple(g) for u, g in gained.items() if g}, tuple(unassigned),
                        times)
