"""The vehicle's photo confirmations, matched to the mission's PoIs and told to the ground.

:func:`match_capture` is the one rule (pure): a photo shows the PoI whose waypoint is
nearest to where it was taken (horizontally), if that lies within the tolerance (5 m by
default, :attr:`~uavcov.onboard.flight.FlightLimits.capture_tolerance_m`). The
:class:`~uavcov.onboard.flight.FlightCore` applies it to every
:class:`~uavcov.onboard.autopilot.base.Capture` and keeps the :class:`CaptureMatch`
results; :class:`CapturePublisher` turns the new ones into
:class:`~uavcov.common.schema.Capture` messages, one per photo.

:class:`ShotWatch` decides when a shot was missed (pure, on the vehicle's own clock): once
a PoI's waypoint completes (its CAMERA_TRIGGER runs then), its photo must be confirmed
before the vehicle's telemetry is stamped ``wait_s`` later (the feedback comes on the same
link, ahead of that telemetry); otherwise the PoI is due for a retake, at most
``max_retakes`` times, then given up (reported). See docs/flight.md "Photos".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from uavcov.common.schema import Capture as CaptureMessage

from .autopilot.base import Capture
from .mission_items import distance_m

__all__ = ["CaptureMatch", "CapturePublisher", "Miss", "PhotoBook", "ShotWatch",
           "capture_message", "match_capture"]


@dataclass(frozen=True)
class CaptureMatch:
    """A confirmed photo and what it shows: ``nearest_poi_id`` and ``distance_m``, the
    nearest PoI and its horizontal distance (both None: the mission has no PoI);
    :attr:`poi_id` is that PoI when it lies within the tolerance."""

    capture: Capture
    nearest_poi_id: int | None
    distance_m: float | None
    within: bool

    @property
    def poi_id(self) -> int | None:
        """The PoI the photo shows, None when it is at none."""
        return self.nearest_poi_id if self.within else None


def match_capture(capture: Capture, pois: Mapping[int, tuple[float, float]],
                  tolerance_m: float) -> CaptureMatch:
    """The PoI of ``pois`` (id -> (lat_deg, lon_deg)) that ``capture`` shows."""
    if not pois:
        return CaptureMatch(capture, None, None, within=False)
    where = (capture.lat_deg, capture.lon_deg)
    poi, d = min(((p, distance_m(where, pos)) for p, pos in pois.items()),
                 key=lambda pd: pd[1])
    return CaptureMatch(capture, poi, d, within=d <= tolerance_m)


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(hi, max(lo, x)) if math.isfinite(x) else 0.0


def capture_message(uav: int, mission_id: str, m: CaptureMatch) -> CaptureMessage:
    """The message of one matched photo (a vehicle's out-of-range stamp or angle is
    clamped into the schema's range rather than lost)."""
    c = m.capture
    return CaptureMessage(
        uav=uav, mission_id=mission_id, poi_id=m.poi_id, image_index=max(0, c.image_index),
        t_s=_clamp(c.time_s, 0.0, math.inf), lat_deg=c.lat_deg, lon_deg=c.lon_deg,
        alt_m=_clamp(c.alt_m, -math.inf, math.inf), roll_deg=_clamp(c.roll_deg, -180, 180),
        pitch_deg=_clamp(c.pitch_deg, -180, 180), yaw_deg=_clamp(c.yaw_deg, -360, 360),
        distance_m=m.distance_m)


class CapturePublisher:
    """Sends each match of a growing list once: :meth:`send_new` after every step."""

    def __init__(self, uav: int, mission_id: str,
                 send: Callable[[CaptureMessage], None]) -> None:
        self.uav, self.mission_id, self._send = uav, mission_id, send
        self.sent = 0

    def send_new(self, matches: Sequence[CaptureMatch]) -> int:
        """Send the matches past the ones already sent; how many were sent now."""
        new = matches[self.sent:]
        for m in new:
            self._send(capture_message(self.uav, self.mission_id, m))
        self.sent = len(matches)
        return len(new)


@dataclass(frozen=True)
class Miss:
    """PoI ``poi_id`` (its waypoint at mission seq ``seq``) has no confirmed photo after
    ``attempts`` shots: ``retake`` says whether to fly back to it for another."""

    poi_id: int
    seq: int
    attempts: int
    retake: bool


class ShotWatch:
    """Which PoIs' shots are awaited, and which were missed; times are the vehicle's
    telemetry stamps (s, ``TelemetrySample.time_s``)."""

    def __init__(self, wait_s: float, max_retakes: int) -> None:
        self.wait_s, self.max_retakes = wait_s, max_retakes
        self._due: dict[int, tuple[int, float]] = {}  # PoI -> (seq, deadline stamp)
        self._shots: dict[int, int] = {}              # PoI -> shots triggered
        self.given_up: list[int] = []                 # PoIs missed past max_retakes

    def shot(self, poi_id: int, seq: int, stamp_s: float) -> bool:
        """PoI ``poi_id``'s waypoint (seq ``seq``) completed after telemetry stamped
        ``stamp_s``: its shot runs now. False (nothing to watch) while one is already
        awaited, or once the PoI is given up."""
        if poi_id in self._due or poi_id in self.given_up:
            return False
        self._shots[poi_id] = self._shots.get(poi_id, 0) + 1
        self._due[poi_id] = (seq, stamp_s + self.wait_s)
        return True

    def confirmed(self, poi_id: int) -> None:
        """A photo of ``poi_id`` was confirmed: nothing awaited there any more."""
        self._due.pop(poi_id, None)
        if poi_id in self.given_up:
            self.given_up.remove(poi_id)

    def overdue(self, stamp_s: float) -> list[Miss]:
        """The shots still unconfirmed at telemetry stamped ``stamp_s`` past their
        deadline (no longer awaited: a retake's shot is watched again by :meth:`shot`)."""
        misses = []
        for poi, (seq, deadline) in list(self._due.items()):
            if stamp_s < deadline:
                continue
            del self._due[poi]
            shots = self._shots[poi]
            retake = shots <= self.max_retakes
            if not retake:
                self.given_up.append(poi)
            misses.append(Miss(poi, seq, shots, retake))
        return misses

    def give_up(self, poi_id: int) -> None:
        """No more retakes for ``poi_id`` (the vehicle refused one, or a re-plan)."""
        self._due.pop(poi_id, None)
        if poi_id not in self.given_up:
            self.given_up.append(poi_id)

    def clear(self) -> None:
        """Forget what is awaited (a new mission: its seqs differ); given-up PoIs stay."""
        self._due.clear()


class PhotoBook:
    """One flight's photos: what each confirmed photo shows (:func:`match_capture` against
    the PoIs of every mission flown), the PoIs captured, the shots awaited
    (:class:`ShotWatch`) and the retakes due (``retakes``: (PoI, mission seq), in order).
    Each method returns the progress lines to show."""

    def __init__(self, pois: Mapping[int, tuple[float, float]], tolerance_m: float,
                 wait_s: float, max_retakes: int) -> None:
        self.tolerance_m = tolerance_m
        self.positions = dict(pois)
        self.matches: list[CaptureMatch] = []
        self.captured: set[int] = set()
        self.watch = ShotWatch(wait_s, max_retakes)
        self.retakes: list[tuple[int, int]] = []

    def new_mission(self, pois: Mapping[int, tuple[float, float]]) -> None:
        """A re-plan: its PoIs are matched too; the awaited shots (old seqs) are forgotten."""
        self.positions.update(pois)
        self.watch.clear()

    def photo(self, c: Capture) -> list[str]:
        """A photo the vehicle confirmed: which PoI it shows, if one lies within the
        tolerance."""
        m = match_capture(c, self.positions, self.tolerance_m)
        self.matches.append(m)
        if m.distance_m is None:
            return [f"photo {c.image_index} taken (no PoI on this mission)"]
        if m.poi_id is None:
            return [f"photo {c.image_index} at no PoI (the nearest, PoI {m.nearest_poi_id}, "
                    f"is {m.distance_m:.1f} m away)"]
        self.captured.add(m.poi_id)
        self.watch.confirmed(m.poi_id)
        return [f"photo {c.image_index} at PoI {m.poi_id} ({m.distance_m:.1f} m from it)"]

    def shot_taken(self, poi: int, seq: int, stamp_s: float) -> None:
        """PoI ``poi``'s waypoint (seq ``seq``) completed after telemetry stamped
        ``stamp_s``: its shot runs now; watch for its photo unless it has one."""
        if poi not in self.captured:
            self.watch.shot(poi, seq, stamp_s)

    def check(self, stamp_s: float, can_retake: bool) -> list[str]:
        """The shots not confirmed by telemetry stamped ``stamp_s``: each queued for a
        retake (if ``can_retake``: flying the mission in AUTO) or given up."""
        lines = []
        for miss in self.watch.overdue(stamp_s):
            shots = f"{miss.attempts} shot{'s' if miss.attempts > 1 else ''}"
            if miss.retake and can_retake:
                self.retakes.append((miss.poi_id, miss.seq))
                lines.append(f"no photo confirmed at PoI {miss.poi_id} after {shots}: "
                             "retaking it")
            else:
                self.watch.give_up(miss.poi_id)
                lines.append(f"warning: no photo confirmed at PoI {miss.poi_id} after "
                             f"{shots}; flying on without it")
        return lines

    def refused(self) -> int:
        """The first retake due could not be made: the PoI is given up; its id."""
        poi, _ = self.retakes.pop(0)
        self.watch.give_up(poi)
        return poi

    def summary(self, poi_ids: Sequence[int]) -> list[str]:
        """How many of ``poi_ids`` (in tour order) have a confirmed photo, and which not."""
        missing = [p for p in poi_ids if p not in self.captured]
        line = f"photos: {len(poi_ids) - len(missing)}/{len(poi_ids)} PoIs captured " \
               f"({len(self.matches)} photos confirmed)"
        if not missing:
            return [line]
        return [line, "warning: no confirmed photo at PoI " + ", ".join(map(str, missing))]
