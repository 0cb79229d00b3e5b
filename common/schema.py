"""Every message exchanged over Zenoh: its fields, units and msgpack encoding.

A message is a msgpack map with ``"v"`` (:data:`SCHEMA_VERSION`), ``"kind"`` and the
fields of one of the dataclasses below; units are in the field names (``_m``, ``_s``,
``_deg``, ``_mps``, ``_pct``). ENU coordinates are metres east/north of the mission frame's
origin (``origin_*`` of the :class:`Assignment`). :func:`encode` packs one, :func:`decode`
checks size, version, kind and every field, and raises :class:`SchemaError` (naming the
key, the field and the value) for anything else: a receiver logs it and drops the message.
docs/protocol.md describes the same fields for people.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, TypeVar, cast

import msgpack

from .errors import InputError

__all__ = [
    "AGENT_STATES",
    "CAMERA_TRIGGERS",
    "COMMANDS",
    "GA_KINDS",
    "MAX_MESSAGE_BYTES",
    "MAX_TRACK_POINTS",
    "MISSION_STATES",
    "SCHEMA_VERSION",
    "SORTIE_STATES",
    "Assignment",
    "AssignmentCamera",
    "AssignmentEnergy",
    "Capture",
    "Command",
    "CommandAck",
    "Message",
    "MissionSummary",
    "Progress",
    "SchemaError",
    "Sortie",
    "Telemetry",
    "Tour",
    "Track",
    "decode",
    "decode_as",
    "encode",
]

SCHEMA_VERSION = 1

#: Larger payloads are refused before decoding (an assignment of 10,000 PoIs is ~300 kB).
MAX_MESSAGE_BYTES = 4 * 1024 * 1024

#: A ``track`` message carries at most this many points (~25 kB); a longer track is split
#: into several messages.
MAX_TRACK_POINTS = 1000

#: An agent's states, in the order a normal flight goes through them (then ``failed``).
#: ``paused`` (an operator's pause, in the air or before take-off) may come between
#: ``ready``/``flying`` and the next state; ``recalled`` ends a run the operator's ``rtl``
#: cut short (landed and disarmed, or never flown). ``swapping`` (missions with an energy
#: model): landed on its pad between two sorties, waiting for its battery to be swapped.
AGENT_STATES = ("waiting", "solving", "uploading", "ready", "flying", "paused", "returning",
                "holding", "landing", "landed", "swapping", "done", "recalled", "failed")

#: Ground -> agent commands (``Command.command``): ``land`` is the ground's landing
#: clearance; ``rtl``, ``pause``, ``resume`` and ``battery_swapped`` (the battery of a UAV
#: in ``swapping`` was changed: fly the next sortie) are the operator's.
COMMANDS = ("land", "rtl", "pause", "resume", "battery_swapped")

#: :class:`Sortie` states: ``flying`` (it started), ``done`` (landed, every PoI of it
#: visited), ``cut`` (landed early: low battery, the operator's rtl; its PoIs left go to
#: the next sorties).
SORTIE_STATES = ("flying", "done", "cut")

MISSION_STATES = ("planning", "assigning", "flying", "complete", "failed")

GA_KINDS = ("paper", "enhanced")

#: How a camera is triggered (``AssignmentCamera.trigger``): ``digicam`` is
#: MAV_CMD_DO_DIGICAM_CONTROL, the one the vehicle side flies.
CAMERA_TRIGGERS = ("digicam",)

Point2 = tuple[float, float]


class SchemaError(InputError):
    """A message that is not a valid uavcov message: ``source`` is its key."""


# ---- field checks -----------------------------------------------------------------------------

Check = Callable[[Any, str, str], Any]


def _fail(source: str, name: str, value: Any, what: str) -> SchemaError:
    try:
        text = repr(value)
    except RecursionError:  # msgpack nests up to 1024 levels, more than repr() can
        text = f"<a {type(value).__name__} nested too deep to show>"
    if len(text) > 60:
        text = text[:57] + "..."
    return SchemaError(source, name, f"{text} {what}")


def _int(lo: int | None = None) -> Check:
    def check(v: Any, source: str, name: str) -> int:
        if not isinstance(v, int) or isinstance(v, bool):
            raise _fail(source, name, v, "is not an integer")
        if lo is not None and v < lo:
            raise _fail(source, name, v, f"is below {lo}")
        return v
    return check


def _float(lo: float | None = None, hi: float | None = None, *, positive: bool = False) -> Check:
    def check(v: Any, source: str, name: str) -> float:
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise _fail(source, name, v, "is not a finite number")
        x = float(v)
        if positive and not x > 0:
            raise _fail(source, name, v, "must be positive")
        if lo is not None and x < lo:
            raise _fail(source, name, v, f"is below {lo}" if hi is None
                        else f"is outside [{lo}, {hi}]")
        if hi is not None and x > hi:
            raise _fail(source, name, v, f"is above {hi}" if lo is None
                        else f"is outside [{lo}, {hi}]")
        return x
    return check


def _str(choices: tuple[str, ...] | None = None, max_len: int = 200) -> Check:
    def check(v: Any, source: str, name: str) -> str:
        if not isinstance(v, str) or len(v) > max_len:
            raise _fail(source, name, v, f"is not a string of at most {max_len} characters")
        if choices is not None and v not in choices:
            raise _fail(source, name, v, f"is not one of {', '.join(choices)}")
        return v
    return check


def _bool(v: Any, source: str, name: str) -> bool:
    if not isinstance(v, bool):
        raise _fail(source, name, v, "is not true/false")
    return v


def _optional(inner: Check) -> Check:
    def check(v: Any, source: str, name: str) -> Any:
        return None if v is None else inner(v, source, name)
    return check


def _seq(inner: Check, length: int | None = None, min_len: int = 0,
         max_len: int | None = None) -> Check:
    def check(v: Any, source: str, name: str) -> tuple[Any, ...]:
        if not isinstance(v, (list, tuple)):
            raise _fail(source, name, v, "is not a list")
        if length is not None and len(v) != length:
            raise _fail(source, name, v, f"must have {length} elements")
        if len(v) < min_len:
            raise _fail(source, name, v, f"must have at least {min_len} elements")
        if max_len is not None and len(v) > max_len:
            raise SchemaError(source, name, f"{len(v)} elements is over the limit of "
                              f"{max_len}")
        return tuple(inner(x, source, f"{name}[{i}]") for i, x in enumerate(v))
    return check


_POINT = _seq(_float(), length=2)
_IDS = _seq(_int(0))


def _points(min_len: int = 0) -> Check:
    return _seq(_POINT, min_len=min_len)


# ---- messages ---------------------------------------------------------------------------------


class _Message:
    """Base of every message: ``KIND`` and a check per field in ``CHECKS``."""

    KIND: ClassVar[str]
    CHECKS: ClassVar[Mapping[str, Check]]
    #: Fields added after a kind was first sent: left out of the map when None, and None
    #: when a message leaves them out (so older and newer peers still understand each
    #: other whenever the field is unused).
    ADDED: ClassVar[frozenset[str]] = frozenset()

    def to_map(self) -> dict[str, Any]:
        """The msgpack map, ``v`` and ``kind`` first (tuples become lists, a nested
        dataclass a map)."""
        doc: dict[str, Any] = {"v": SCHEMA_VERSION, "kind": self.KIND}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if value is None and f.name in self.ADDED:
                continue
            doc[f.name] = (asdict(value) if isinstance(value, AssignmentCamera | AssignmentEnergy)
                           else value)
        return doc

    def _validate(self, source: str) -> None:
        """Cross-field checks (none by default); raise SchemaError."""


@dataclass(frozen=True)
class AssignmentCamera:
    """The photo at each PoI of a camera mission, as the vehicle flies it: hover
    ``hold_s`` at the PoI facing ``yaw_deg`` (from north), then shoot with ``trigger``
    (:data:`CAMERA_TRIGGERS`); ``altitude_m`` (above the base) and ``gsd_cm`` (cm per
    pixel there) are the plan's, for display."""

    hold_s: float
    yaw_deg: float
    trigger: str
    altitude_m: float
    gsd_cm: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "hold_s": _float(0), "yaw_deg": _float(0, 360), "trigger": _str(CAMERA_TRIGGERS),
        "altitude_m": _float(positive=True), "gsd_cm": _float(positive=True),
    }


@dataclass(frozen=True)
class AssignmentEnergy:
    """The energy model of a mission longer than one battery
    (:class:`~uavcov.common.planning.energy.EnergyModel`'s fields, docs/energy.md) and
    ``swap_s``, the time a battery swap takes on the pad (s). The agent splits its share
    into sorties with it (:mod:`uavcov.common.planning.sorties`), as the ground did."""

    battery_wh: float
    reserve_fraction: float
    p_hover_w: float
    p_cruise_w: float
    cruise_mps: float
    climb_j_per_m: float
    descent_fraction: float
    wind_mps: float
    wind_from_deg: float
    swap_s: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "battery_wh": _float(positive=True), "reserve_fraction": _float(0, 1),
        "p_hover_w": _float(positive=True), "p_cruise_w": _float(positive=True),
        "cruise_mps": _float(positive=True), "climb_j_per_m": _float(0),
        "descent_fraction": _float(0, 1), "wind_mps": _float(0),
        "wind_from_deg": _float(-360, 360), "swap_s": _float(0),
    }


def _nested(cls: Any, what: str) -> Check:
    """The check of a nested map that is the dataclass ``cls`` (its own ``CHECKS``)."""

    def check(v: Any, source: str, name: str) -> Any:
        if not isinstance(v, dict):
            raise _fail(source, name, v, "is not a map")
        checks = cls.CHECKS
        unknown = sorted(str(k) for k in v if k not in checks)
        if unknown:
            raise SchemaError(source, f"{name}.{unknown[0]}", f"unknown field in {what}")
        values = {}
        for key, inner in checks.items():
            if key not in v:
                raise SchemaError(source, f"{name}.{key}", f"missing from {what}")
            values[key] = inner(v[key], source, f"{name}.{key}")
        return cls(**values)

    return check


_camera = _nested(AssignmentCamera, "a camera")
_energy = _nested(AssignmentEnergy, "an energy model")


@dataclass(frozen=True)
class Assignment(_Message):
    """The ground's work order for one UAV (revision 0 at the start; re-plans count up).

    ``pois_enu_m``: (n, 2) PoI positions, ``poi_ids`` their ids; ``no_fly_enu_m``: the
    no-fly polygons (open rings, >= 3 vertices); ``base_enu_m``: the base (take-off and
    landing); the frame's origin is ``origin_lat_deg``/``origin_lon_deg``/``origin_alt_m``
    (WGS84, ellipsoidal altitude). ``pad_enu_m`` is this UAV's own take-off and landing
    spot at the base (its tour starts and ends there). ``altitude_m`` is the cruise
    altitude above the base (distinct per UAV), ``takeoff_delay_s`` (vehicle seconds after
    the agent is ready) the take-off stagger. With ``land_on_clearance`` the UAV ends its
    tour holding over its pad at cruise altitude until the ground sends a ``land``
    :class:`Command` (or ``hold_timeout_s`` vehicle seconds pass), so that landings are
    one at a time. The GA settings are the mission's ``[routing]``; ``seed`` its seed.
    ``camera``: the photo at each PoI of a camera mission (None, and left out of the
    message, without a camera: :attr:`ADDED`). ``energy``: the battery model and swap time
    of a mission flown in sorties (None, left out: one flight within ``endurance_s``).
    """

    KIND: ClassVar[str] = "assignment"
    uav: int
    mission: str
    mission_id: str
    revision: int
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    base_enu_m: Point2
    pad_enu_m: Point2
    poi_ids: tuple[int, ...]
    pois_enu_m: tuple[Point2, ...]
    no_fly_enu_m: tuple[tuple[Point2, ...], ...]
    altitude_m: float
    speed_mps: float
    endurance_s: float
    takeoff_delay_s: float
    land_on_clearance: bool
    hold_timeout_s: float
    ga: str
    population: int | None
    generations: int | None
    time_budget_s: float | None
    clearance_m: float
    seed: int
    camera: AssignmentCamera | None = None
    energy: AssignmentEnergy | None = None

    ADDED: ClassVar[frozenset[str]] = frozenset({"camera", "energy"})
    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission": _str(), "mission_id": _str(max_len=100),
        "revision": _int(0),
        "origin_lat_deg": _float(-90, 90), "origin_lon_deg": _float(-180, 180),
        "origin_alt_m": _float(-1000, 10000), "base_enu_m": _POINT, "pad_enu_m": _POINT,
        "poi_ids": _IDS, "pois_enu_m": _points(),
        "no_fly_enu_m": _seq(_points(3)),
        "altitude_m": _float(positive=True), "speed_mps": _float(positive=True),
        "endurance_s": _float(positive=True), "takeoff_delay_s": _float(0),
        "land_on_clearance": _bool, "hold_timeout_s": _float(positive=True),
        "ga": _str(GA_KINDS), "population": _optional(_int(1)),
        "generations": _optional(_int(1)), "time_budget_s": _optional(_float(positive=True)),
        "clearance_m": _float(0), "seed": _int(0), "camera": _optional(_camera),
        "energy": _optional(_energy),
    }

    def _validate(self, source: str) -> None:
        if len(self.poi_ids) != len(self.pois_enu_m):
            raise SchemaError(source, "pois_enu_m", f"{len(self.pois_enu_m)} positions for "
                              f"{len(self.poi_ids)} poi_ids")
        if len(set(self.poi_ids)) != len(self.poi_ids):
            raise SchemaError(source, "poi_ids", "has duplicate ids")


@dataclass(frozen=True)
class Tour(_Message):
    """The tour an agent solved onboard for its assignment ``revision``.

    ``poi_order``: PoI ids in flight order; ``path_enu_m``: the flown polyline base -> ...
    -> base with detour points; ``length_m`` its length; ``flight_time_s`` its
    estimated duration (s; with a camera the stops and holds included, see
    :func:`~uavcov.common.planning.tour_time.estimated_flight_s`); ``solve_s``: GA wall
    time; ``history_m``: best length after each generation (the convergence curve, at
    most a few hundred points). With an energy model, ``sorties`` splits ``poi_order``
    into the flights from the pad and back, in order (``path_enu_m`` is their paths one
    after the other, through the pad), ``sortie_energy_wh`` the predicted energy of each
    (climb and descent included); both None (left out) otherwise.
    """

    KIND: ClassVar[str] = "tour"
    uav: int
    mission_id: str
    revision: int
    poi_order: tuple[int, ...]
    path_enu_m: tuple[Point2, ...]
    length_m: float
    flight_time_s: float
    solve_s: float
    generations: int
    history_m: tuple[float, ...]
    sorties: tuple[tuple[int, ...], ...] | None = None
    sortie_energy_wh: tuple[float, ...] | None = None

    ADDED: ClassVar[frozenset[str]] = frozenset({"sorties", "sortie_energy_wh"})
    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission_id": _str(max_len=100), "revision": _int(0),
        "poi_order": _IDS, "path_enu_m": _points(), "length_m": _float(0),
        "flight_time_s": _float(0), "solve_s": _float(0), "generations": _int(0),
        "history_m": _seq(_float(0)), "sorties": _optional(_seq(_IDS, min_len=1)),
        "sortie_energy_wh": _optional(_seq(_float(0))),
    }

    def _validate(self, source: str) -> None:
        if self.sorties is None:
            return
        flat = [i for s in self.sorties for i in s]
        if flat != list(self.poi_order):
            raise SchemaError(source, "sorties", "does not split poi_order in its order")
        if self.sortie_energy_wh is None or len(self.sortie_energy_wh) != len(self.sorties):
            raise SchemaError(source, "sortie_energy_wh", "does not give one energy per sortie")


@dataclass(frozen=True)
class Telemetry(_Message):
    """One UAV's Kalman-filtered state at vehicle time ``t_s`` (published >= 10 Hz).

    ``lat_deg``/``lon_deg`` WGS84, ``alt_m`` above home; ``vel_enu_mps`` (east, north,
    up); ``pos_std_m``/``vel_std_mps`` the filter's horizontal 1-sigma; ``battery_pct``
    None while unknown; ``current_seq`` the mission item flown to; ``visited`` the PoI ids
    reached so far; ``sent_unix_s`` the agent's wall clock when published (for latency).
    """

    KIND: ClassVar[str] = "telemetry"
    uav: int
    mission: str
    mission_id: str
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
    sent_unix_s: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission": _str(), "mission_id": _str(max_len=100),
        "t_s": _float(0), "lat_deg": _float(-90, 90), "lon_deg": _float(-180, 180),
        "alt_m": _float(), "vel_enu_mps": _seq(_float(), length=3), "pos_std_m": _float(0),
        "vel_std_mps": _float(0), "mode": _str(max_len=40), "armed": _bool,
        "battery_pct": _optional(_float(0, 100)), "current_seq": _int(0), "visited": _IDS,
        "sent_unix_s": _float(0),
    }


@dataclass(frozen=True)
class Progress(_Message):
    """An agent's state change or event, numbered ``seq`` = 1, 2, ... per UAV and mission
    (``mission_id``), the numbering kept across agent restarts (the agent's on-disk
    outbox, :mod:`uavcov.onboard.outbox`, holds the last number): ``(uav, mission_id,
    seq)`` names one message, and a copy delivered again is the same message.

    ``event``: ``"state"`` (``state`` changed), ``"visited"`` (PoI ``poi_id`` reached),
    ``"warning"`` or ``"failed"`` (``message`` says what, in the vehicle's words);
    ``visited``: every PoI id reached so far; ``t_s``: vehicle time (s).
    """

    KIND: ClassVar[str] = "progress"
    EVENTS: ClassVar[tuple[str, ...]] = ("state", "visited", "warning", "failed")
    uav: int
    mission_id: str
    revision: int
    seq: int
    event: str
    state: str
    poi_id: int | None
    visited: tuple[int, ...]
    message: str
    t_s: float
    sent_unix_s: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission_id": _str(max_len=100), "revision": _int(0),
        "seq": _int(1), "event": _str(("state", "visited", "warning", "failed")),
        "state": _str(AGENT_STATES), "poi_id": _optional(_int(0)), "visited": _IDS,
        "message": _str(max_len=500), "t_s": _float(0), "sent_unix_s": _float(0),
    }


@dataclass(frozen=True)
class Capture(_Message):
    """A photo the vehicle confirmed (CAMERA_FEEDBACK / CAMERA_IMAGE_CAPTURED), one per
    shot: image ``image_index`` at ``lat_deg``/``lon_deg`` (WGS84), ``alt_m`` above home,
    with the vehicle's ``roll_deg``/``pitch_deg``/``yaw_deg`` then (yaw from north);
    ``t_s`` the vehicle's stamp of the image. ``poi_id`` is the PoI of the agent's mission
    it shows (the nearest, within the 5 m capture tolerance), None when it is at none;
    ``distance_m`` its horizontal distance to the nearest PoI (None: no PoI on the
    mission)."""

    KIND: ClassVar[str] = "capture"
    uav: int
    mission_id: str
    poi_id: int | None
    image_index: int
    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    distance_m: float | None

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission_id": _str(max_len=100), "poi_id": _optional(_int(0)),
        "image_index": _int(0), "t_s": _float(0), "lat_deg": _float(-90, 90),
        "lon_deg": _float(-180, 180), "alt_m": _float(), "roll_deg": _float(-180, 180),
        "pitch_deg": _float(-180, 180), "yaw_deg": _float(-360, 360),
        "distance_m": _optional(_float(0)),
    }


TrackPoint = tuple[float, float, float, float]
_POINT_CHECKS = (_float(0), _float(-90, 90), _float(-180, 180), _float())


def _track_point(v: Any, source: str, name: str) -> TrackPoint:
    if not isinstance(v, (list, tuple)) or len(v) != 4:
        raise _fail(source, name, v, "is not a [t_s, lat_deg, lon_deg, alt_m] point")
    t, lat, lon, alt = (check(x, source, f"{name}[{i}]")
                        for i, (check, x) in enumerate(zip(_POINT_CHECKS, v, strict=True)))
    return (t, lat, lon, alt)


@dataclass(frozen=True)
class Track(_Message):
    """The track an agent kept of its flight (decimated), sent once the ground station is
    back after having been out of its reach: the live telemetry of that time never arrived,
    and the ground fills the holes of its flown track with these positions. ``points``: 1
    to :data:`MAX_TRACK_POINTS` of ``[t_s, lat_deg, lon_deg, alt_m]`` (vehicle time, WGS84,
    altitude above home, as in :class:`Telemetry`) in strictly increasing ``t_s``;
    ``sent_unix_s`` the agent's wall clock when published. A longer track comes as several
    messages; the same point may come again (the ground keeps it once)."""

    KIND: ClassVar[str] = "track"
    uav: int
    mission_id: str
    points: tuple[TrackPoint, ...]
    sent_unix_s: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission_id": _str(max_len=100),
        "points": _seq(_track_point, min_len=1, max_len=MAX_TRACK_POINTS),
        "sent_unix_s": _float(0),
    }

    def _validate(self, source: str) -> None:
        for i in range(1, len(self.points)):
            if not self.points[i][0] > self.points[i - 1][0]:
                raise SchemaError(source, f"points[{i}][0]", f"t_s {self.points[i][0]!r} is "
                                  f"not after the previous point's {self.points[i - 1][0]!r}")


@dataclass(frozen=True)
class Sortie(_Message):
    """One flight of a UAV's share from its pad and back (missions with an energy model),
    sent when it starts (``state`` ``flying``) and when it ends (``done`` or ``cut``,
    :data:`SORTIE_STATES`). ``index``: 1, 2, ... per UAV and mission, kept across agent
    restarts; ``poi_ids``: the PoIs it flies, in flight order; ``visited``: those it
    reached; ``predicted_wh``: the planned energy (climb and descent included);
    ``used_wh``: what the battery gave (from its remaining percentage), None while flying
    or when the vehicle does not say; ``start_t_s``/``end_t_s``: vehicle time (s), the
    end None while flying; ``sent_unix_s``: the agent's wall clock when published. A copy
    delivered again is the same message (``uav``, ``mission_id``, ``index``, ``state``)."""

    KIND: ClassVar[str] = "sortie"
    uav: int
    mission_id: str
    revision: int
    index: int
    state: str
    poi_ids: tuple[int, ...]
    visited: tuple[int, ...]
    predicted_wh: float
    used_wh: float | None
    start_t_s: float
    end_t_s: float | None
    sent_unix_s: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission_id": _str(max_len=100), "revision": _int(0),
        "index": _int(1), "state": _str(SORTIE_STATES), "poi_ids": _IDS, "visited": _IDS,
        "predicted_wh": _float(0), "used_wh": _optional(_float(0)), "start_t_s": _float(0),
        "end_t_s": _optional(_float(0)), "sent_unix_s": _float(0),
    }


@dataclass(frozen=True)
class MissionSummary(_Message):
    """The ground station's mission: name, id, fleet, PoI count and state."""

    KIND: ClassVar[str] = "mission"
    mission: str
    mission_id: str
    uav_ids: tuple[int, ...]
    poi_count: int
    state: str
    started_unix_s: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "mission": _str(), "mission_id": _str(max_len=100), "uav_ids": _seq(_int(1)),
        "poi_count": _int(0), "state": _str(MISSION_STATES), "started_unix_s": _float(0),
    }


@dataclass(frozen=True)
class Command(_Message):
    """A ground -> agent command, numbered ``seq`` per ground run: ``land`` (the landing
    clearance of a UAV holding over its pad), ``rtl`` (go home and land now), ``pause``
    (hold position: BRAKE in the air, stay on the ground before take-off), ``resume``.
    The ground resends it with the same ``seq`` until a :class:`CommandAck` comes."""

    KIND: ClassVar[str] = "command"
    uav: int
    mission_id: str
    seq: int
    command: str
    sent_unix_s: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission_id": _str(max_len=100), "seq": _int(1),
        "command": _str(COMMANDS), "sent_unix_s": _float(0),
    }


@dataclass(frozen=True)
class CommandAck(_Message):
    """An agent's answer to the :class:`Command` numbered ``seq`` (one per command received,
    again for each resend): ``accepted`` or not, ``message`` saying what it does or why not;
    ``sent_unix_s`` the agent's wall clock when published."""

    KIND: ClassVar[str] = "command_ack"
    uav: int
    mission_id: str
    seq: int
    command: str
    accepted: bool
    message: str
    sent_unix_s: float

    CHECKS: ClassVar[Mapping[str, Check]] = {
        "uav": _int(1), "mission_id": _str(max_len=100), "seq": _int(1),
        "command": _str(COMMANDS), "accepted": _bool, "message": _str(max_len=500),
        "sent_unix_s": _float(0),
    }


Message = (Assignment | Tour | Telemetry | Progress | Capture | Track | Sortie
           | MissionSummary | Command | CommandAck)
_KINDS: dict[str, type[_Message]] = {
    cls.KIND: cls for cls in (Assignment, Tour, Telemetry, Progress, MissionSummary, Command,
                              CommandAck, Capture, Track, Sortie)}

M = TypeVar("M", Assignment, Tour, Telemetry, Progress, Capture, Track, Sortie,
            MissionSummary, Command, CommandAck)


# ---- encoding ---------------------------------------------------------------------------------


def encode(message: Message) -> bytes:
    """The msgpack bytes of ``message``."""
    return msgpack.packb(message.to_map(), use_bin_type=True)


def decode(data: bytes, source: str = "message") -> Message:
    """The message in ``data``; SchemaError (``source`` = the key it came on) if the size,
    the msgpack, ``v``, ``kind`` or any field is wrong."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise SchemaError(source, "size", f"{len(data)} bytes is over the "
                          f"{MAX_MESSAGE_BYTES}-byte limit")
    try:
        doc = msgpack.unpackb(data, raw=False, use_list=False, strict_map_key=True)
    except Exception as exc:  # noqa: BLE001 -- msgpack raises many unrelated types
        raise SchemaError(source, "payload", f"not msgpack: {type(exc).__name__}") from None
    if not isinstance(doc, dict):
        raise _fail(source, "payload", doc, "is not a map")
    version = doc.get("v")
    if type(version) is not int or version != SCHEMA_VERSION:  # not True, not 1.0
        raise _fail(source, "v", version, f"is not schema version {SCHEMA_VERSION}")
    kind = doc.get("kind")
    cls = _KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise _fail(source, "kind", kind, f"is not one of {', '.join(_KINDS)}")
    unknown = sorted(str(k) for k in doc if k not in cls.CHECKS and k not in ("v", "kind"))
    if unknown:
        raise SchemaError(source, unknown[0], f"unknown field in a {kind} message")
    values: dict[str, Any] = {}
    for name, check in cls.CHECKS.items():
        if name not in doc and name in cls.ADDED:
            values[name] = None
            continue
        if name not in doc:
            raise SchemaError(source, name, f"missing from a {kind} message")
        values[name] = check(doc[name], source, name)
    message = cls(**values)
    message._validate(source)
    return cast(Message, message)


def decode_as(data: bytes, cls: type[M], source: str = "message") -> M:
    """:func:`decode`, and SchemaError unless the message is a ``cls``."""
    message = decode(data, source)
    if not isinstance(message, cls):
        raise SchemaError(source, "kind", f"{message.KIND!r} where a {cls.KIND!r} "
                          "message was expected")
    return message
