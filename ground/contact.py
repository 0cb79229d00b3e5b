"""When a UAV out of contact is presumed lost (pure: no clock, no I/O).

A radio link drops behind trees and hills and at the edge of its range while the vehicle
flies on under its autopilot, so a UAV whose liveliness or telemetry stops is first *out
of contact*, not lost: the ground keeps its PoIs and waits. It presumes the UAV lost (and
re-plans its unvisited PoIs onto the others) only after a grace period that follows from
what the UAV was doing (:func:`grace_s`): the time its remaining tour takes, converted to
wall seconds with the vehicle clock's measured rate, plus a margin, capped; or at once
when its last word was a fault. See docs/protocol.md, "Out of contact".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from .replan import path_length_m

__all__ = ["ContactPolicy", "grace_s", "remaining_flight_s"]

Point = tuple[float, float]


@dataclass(frozen=True)
class ContactPolicy:
    """How long an out-of-contact UAV keeps its PoIs (wall seconds).

    ``fixed_s``: exactly this long, whatever the UAV was doing (``--lost-after S``; 0 =
    presumed lost at once); None (``--lost-after auto``, the default): its remaining
    flight (:func:`remaining_flight_s`) in wall seconds, plus ``margin_s``, at most
    ``cap_s``.
    """

    fixed_s: float | None = None
    margin_s: float = 60.0
    cap_s: float = 900.0


def remaining_flight_s(position_m: Point, poi_positions_m: Sequence[Point], pad_m: Point,
                       speed_mps: float, hold_s: float = 0.0) -> float:
    """Vehicle seconds a UAV at ``position_m`` still flies: a nearest-neighbour path
    through its unvisited PoIs back to its pad at cruise speed, plus ``hold_s`` at each
    PoI (a camera's hover)."""
    if speed_mps <= 0 or not math.isfinite(speed_mps):
        raise ValueError(f"speed {speed_mps} m/s must be positive")
    path = path_length_m(position_m, list(poi_positions_m), pad_m)
    return path / speed_mps + hold_s * len(poi_positions_m)


def grace_s(policy: ContactPolicy, remaining_vehicle_s: float, vehicle_rate: float,
            failing: bool = False) -> float:
    """Wall seconds an out-of-contact UAV keeps its PoIs: 0 when ``failing`` (its last
    report was a fault); else the policy's fixed time, or ``remaining_vehicle_s`` at
    ``vehicle_rate`` vehicle seconds per wall second (1 in the field; a simulator's
    speedup) plus the margin, capped."""
    if failing:
        return 0.0
    if policy.fixed_s is not None:
        return policy.fixed_s
    rate = vehicle_rate if vehicle_rate > 0 and math.isfinite(vehicle_rate) else 1.0
    return min(policy.cap_s, max(0.0, remaining_vehicle_s) / rate + policy.margin_s)
