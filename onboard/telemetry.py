"""The agent's telemetry: each autopilot position sample, filtered, as one record (pure).

:class:`TelemetryTracker` takes the vehicle's events in the order they arrive. A
:class:`~uavcov.onboard.autopilot.base.TelemetrySample` (lat/lon/altitude relative to
home, and its velocity unless ``fuse_velocity`` is False) is converted to the local ENU
frame with :class:`~uavcov.common.geometry.EnuFrame`, fused by
:class:`~uavcov.onboard.estimation.PositionFilter` at the sample's own vehicle timestamp,
and the filtered position is converted back to WGS84 for the :class:`TelemetryRecord`;
a :class:`~uavcov.onboard.autopilot.base.MissionCurrent` updates the current waypoint.
One record per accepted sample: a sample not newer than the last accepted one (duplicate
or out of order) gives none. The records are what the agent publishes (``fly
--telemetry FILE`` writes them as JSON Lines). This module reads no clock and does no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from uavcov.common.geometry import EnuFrame

from .autopilot.base import MissionCurrent, TelemetrySample, VehicleEvent
from .estimation import DEFAULT_SETTINGS, FilterSettings, PositionFilter

__all__ = ["TelemetryRecord", "TelemetryTracker"]


@dataclass(frozen=True)
class TelemetryRecord:
    """The filtered state of one UAV at vehicle time ``t_s``, with its flight status.

    Attributes:
        uav: the UAV's id.
        mission: the mission's name (plan.json ``mission.name``).
        t_s: the position sample's vehicle timestamp (s, ``time_boot_ms`` / 1000).
        lat_deg, lon_deg: filtered position, WGS84 (deg).
        alt_m: filtered altitude relative to home (m).
        vel_enu_mps: filtered velocity (east, north, up) (m/s).
        pos_std_m: horizontal position 1-sigma of the filter (m, see
            :class:`~uavcov.onboard.estimation.FilteredState`).
        vel_std_mps: horizontal velocity 1-sigma of the filter (m/s).
        mode: the autopilot's flight mode (``"GUIDED"``, ``"AUTO"``, ``"RTL"``, ...).
        armed: whether the vehicle is armed.
        battery_pct: remaining battery (%), None while unknown.
        current_seq: the mission item the vehicle is flying to (MISSION_CURRENT seq,
            0 before the vehicle reported one).
        visited: the PoI ids reached so far, in the order they were reached.
    """

    uav: int
    mission: str
    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_enu_mps: tuple[float, float, float]
    pos_std_m: float
    vel_std_mps: float
    mode: str
    armed: bool
    battery_pct: float | None
    current_seq: int
    visited: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        """The record as a JSON-ready dict (tuples as lists, same keys as the fields)."""
        return {
            "uav": self.uav, "mission": self.mission, "t_s": self.t_s,
            "lat_deg": self.lat_deg, "lon_deg": self.lon_deg, "alt_m": self.alt_m,
            "vel_enu_mps": list(self.vel_enu_mps), "pos_std_m": self.pos_std_m,
            "vel_std_mps": self.vel_std_mps, "mode": self.mode, "armed": self.armed,
            "battery_pct": self.battery_pct, "current_seq": self.current_seq,
            "visited": list(self.visited),
        }


class TelemetryTracker:
    """Filters one vehicle's position samples into :class:`TelemetryRecord` s.

    ``frame`` is the local ENU frame the filter works in; its origin should be the
    vehicle's home at ``origin_alt_m = 0``, since sample altitudes are relative to home
    (they are passed through as ENU heights above the origin and come back unchanged).
    """

    def __init__(self, frame: EnuFrame, settings: FilterSettings = DEFAULT_SETTINGS, *,
                 uav: int, mission: str, fuse_velocity: bool = True) -> None:
        self.frame = frame
        self.uav = uav
        self.mission = mission
        self.fuse_velocity = fuse_velocity
        self.filter = PositionFilter(settings)
        self.current_seq = 0
        self.last: TelemetryRecord | None = None

    def observe(self, event: VehicleEvent,
                visited: Sequence[int] = ()) -> TelemetryRecord | None:
        """Take one vehicle event; the record of a newly accepted position sample, else
        None. ``visited`` is the PoIs reached so far (after this event)."""
        if isinstance(event, MissionCurrent):
            self.current_seq = event.seq
            return None
        if isinstance(event, TelemetrySample):
            return self.update(event, visited)
        return None

    def update(self, sample: TelemetrySample,
               visited: Sequence[int] = ()) -> TelemetryRecord | None:
        """Fuse one position sample at ``sample.time_s``; its record, or None when the
        filter ignored it (not newer than the last accepted sample).

        Raises:
            FilterInputError: (a ValueError) a non-finite time, position or velocity.
        """
        enu = self.frame.point_to_enu(sample.lat_deg, sample.lon_deg, sample.rel_alt_m)
        vel = ((sample.vel_east_mps, sample.vel_north_mps, sample.vel_up_mps)
               if self.fuse_velocity else None)
        before = self.filter.state
        state = self.filter.update(sample.time_s, enu, vel)
        if state is before:  # the filter returns its unchanged estimate for a stale sample
            return None
        lat, lon, alt = self.frame.point_to_geodetic(*state.pos_enu_m)
        self.last = TelemetryRecord(
            uav=self.uav, mission=self.mission, t_s=state.t_s, lat_deg=lat, lon_deg=lon,
            alt_m=alt, vel_enu_mps=state.vel_enu_mps, pos_std_m=state.pos_std_m,
            vel_std_mps=state.vel_std_mps, mode=sample.mode, armed=sample.armed,
            battery_pct=sample.battery_pct, current_seq=self.current_seq,
            visited=tuple(visited))
        return self.last
