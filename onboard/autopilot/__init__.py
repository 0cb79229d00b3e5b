"""The autopilot port: :class:`Autopilot` (a handful of methods), its domain types, an
in-memory :class:`FakeAutopilot`, and (in :mod:`.mavlink`, imported on demand because it
loads pymavlink) the MAVLink adapter."""

from .base import (
    FENCE_NOT_ENFORCED,
    Autopilot,
    AutopilotError,
    Capture,
    FencePolygon,
    FlightMode,
    ItemKind,
    ItemReached,
    LinkLost,
    MissionCurrent,
    MissionItem,
    StatusText,
    StoredMission,
    TelemetrySample,
    VehicleEvent,
    VehicleStatus,
    flight_mode,
)
from .fake import FakeAutopilot, FakeFaults

__all__ = [
    "FENCE_NOT_ENFORCED",
    "Autopilot",
    "AutopilotError",
    "Capture",
    "FakeAutopilot",
    "FakeFaults",
    "FencePolygon",
    "FlightMode",
    "ItemKind",
    "ItemReached",
    "LinkLost",
    "MissionCurrent",
    "MissionItem",
    "StatusText",
    "StoredMission",
    "TelemetrySample",
    "VehicleEvent",
    "VehicleStatus",
    "flight_mode",
]
