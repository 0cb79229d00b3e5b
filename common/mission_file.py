"""Mission inputs -> :class:`~uavcov.common.mission.Mission`: the TOML file and the flags form.

Two ways in, one validated result:

* :func:`load_mission` reads a version-1 TOML mission file (``docs/mission-file.md``);
* :func:`mission_from_geojson` builds a mission from command-line values plus a GeoJSON
  FeatureCollection whose features carry ``properties.role`` = ``area`` / ``no_fly`` /
  ``base`` (:func:`read_geojson` reads that file).

Every point becomes ENU metres in an :class:`~uavcov.common.geometry.EnuFrame` (pyproj).
Every problem raises :class:`~uavcov.common.errors.InputError` naming the file (or
``"command line"``), the dotted field (``region.outer[3]``, ``uav[2].speed_mps``,
``features[2].properties.role``, ``--uavs``; indices count from 0) and what to fix.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from .antimeridian import merge_cut_parts, touches_antimeridian, unwrap_lon, wrap_lon
from .camera import (
    DEFAULT_FRONT_OVERLAP_PCT,
    DEFAULT_HOLD_S,
    DEFAULT_SIDE_OVERLAP_PCT,
    MIN_FOOTPRINT_M,
    PRESETS,
    Camera,
    CameraPlan,
    altitude_for_gsd,
    camera_plan,
    image_footprint_m,
    overlap_footprint_m,
)
from .errors import InputError
from .footprint import Footprint, parse_footprint
from .geometry import EnuFrame
from .mission import (
    AllocationMode,
    AllocationSettings,
    EnergySettings,
    GaKind,
    MeshSettings,
    Mission,
    NoFlyZone,
    PriorityArea,
    RoutingSettings,
    UavSpec,
)
from .planning.energy import EnergyModel
from .planning.lloyd import MeshMethod

__all__ = ["GeoJsonGeometry", "load_mission", "mission_from_geojson", "read_geojson"]

FloatArray = NDArray[np.float64]
CoordinateKind = Literal["local", "wgs84"]

COMMAND_LINE = "command line"
#: Local coordinates must satisfy |x|, |y| <= this; WGS84 points must lie this close to
#: the origin (m).
MAX_LOCAL_M = 100_000.0
MAX_POIS = 20_000
_MIN_AREA_M2 = 1e-6
_METHODS: tuple[MeshMethod, ...] = ("lbfgs", "lloyd")
_MODES: tuple[AllocationMode, ...] = ("makespan", "kmeans", "balanced")
_GAS: tuple[GaKind, ...] = ("enhanced", "paper")
#: [routing] ranges: GA population, generation count, per-tour time budget (s) and no-fly
#: clearance (m).
_POPULATION = (4, 10_000)
_GENERATIONS = (1, 1_000_000)
_MAX_TIME_BUDGET_S = 3600.0
_MAX_CLEARANCE_M = 1000.0
_ROLES = ("area", "no_fly", "base")
#: Every UAV's cruise altitude (m above the base): 0 < altitude <= this, in [[uav]],
#: --altitude-m and for the camera's altitude (given, or derived from its GSD target).
MAX_ALTITUDE_M = 500.0
_DEFAULT_ALTITUDE_M = 50.0
#: A [[uav]].altitude_m this close to the camera's altitude is the same altitude (m).
_ALTITUDE_TOLERANCE_M = 1e-3
_CAMERA_NUMBERS = ("sensor_width_mm", "sensor_height_mm", "focal_length_mm",
                   "image_width_px", "image_height_px")
_CAMERA_KEYS = ("preset", *_CAMERA_NUMBERS, "name", "altitude_m", "gsd_cm",
                "front_overlap_pct", "side_overlap_pct", "hold_s")
#: [camera] ranges: sensor side (mm), focal length (mm), image side (px), GSD (cm/px),
#: hold at each PoI (s).
_MAX_SENSOR_MM = 100.0
_MAX_FOCAL_MM = 2000.0
_MAX_IMAGE_PX = 100_000
_MAX_GSD_CM = 1000.0
_MAX_HOLD_S = 600.0
#: [energy] ranges: battery (Wh), powers (W), climb cost (J/m), swap time (s).
_MAX_BATTERY_WH = 100_000.0
_MAX_POWER_W = 100_000.0
_MAX_CLIMB_J_PER_M = 100_000.0
_MAX_SWAP_S = 86_400.0
#: Every UAV's cruise speed (m/s): 0 < speed <= this, in [[uav]], --speed-mps and
#: energy.cruise_mps.
MAX_SPEED_MPS = 50.0
_MAX_ENDURANCE_S = 86_400.0
_ENERGY_KEYS = ("battery_wh", "reserve_fraction", "p_hover_w", "p_cruise_w", "cruise_mps",
                "climb_j_per_m", "descent_fraction", "wind_mps", "wind_from_deg", "swap_s")
_LOCATION = re.compile(r"\[\s*([-+0-9.eE]+)\s+([-+0-9.eE]+)")
_MISSING: Any = object()


@dataclass(frozen=True)
class GeoJsonGeometry:
    """What a GeoJSON mission area file holds, in the ENU frame ``frame`` (metres).

    ``area``: the union of the ``area`` features (Polygon or MultiPolygon, holes kept);
    ``no_fly``: one zone per ``no_fly`` feature (name from ``properties.name``, default
    ``features[i]``); ``base_m``: the ``base`` Point, or None; ``base_field``: where the
    base came from (``features[i].geometry``), for messages.
    """

    area: BaseGeometry
    no_fly: tuple[NoFlyZone, ...]
    base_m: tuple[float, float] | None
    frame: EnuFrame
    base_field: str | None = None


# --------------------------------------------------------------------------- values


def _kind_of(value: object) -> str:
    """The TOML/JSON type name of a parsed value, for messages."""
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    if isinstance(value, dict):
        return "table"
    if value is None:
        return "null"
    return type(value).__name__


def _show(value: object) -> str:
    """A short rendering of an offending value."""
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # an int past 4300 digits, a too deep nesting
        text = f"<{_kind_of(value)} too large to show>"
    return text if len(text) <= 60 else text[:57] + "..."


def _number(source: str, field: str, value: object) -> float:
    """A finite int or float (a bool is not a number; NaN and inf are rejected)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(source, field, f"expected a number, got {_kind_of(value)} {_show(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer past float range
        number = math.inf
    if not math.isfinite(number):
        raise InputError(source, field, f"expected a finite number, got {_show(value)}")
    return number


def _in_range(source: str, field: str, value: float, lo: float, hi: float, *,
              lo_open: bool = False, unit: str = "") -> float:
    """``value`` if ``lo <(=) value <= hi``, else an InputError stating the range."""
    low_ok = value > lo if lo_open else value >= lo
    if not (low_ok and value <= hi):
        sign = "<" if lo_open else "<="
        suffix = f" {unit}" if unit else ""
        raise InputError(source, field, f"{value:g} is out of range: must be "
                                        f"{lo:g} {sign} value <= {hi:g}{suffix}")
    return value


def _integer(source: str, field: str, value: object, lo: int, hi: int | None = None) -> int:
    """An int (not a bool) with ``lo <= value (<= hi)``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(source, field,
                         f"expected an integer, got {_kind_of(value)} {_show(value)}")
    if value < lo or (hi is not None and value > hi):
        upper = f" and <= {hi}" if hi is not None else ""
        raise InputError(source, field,
                         f"{_show(value)} is out of range: must be >= {lo}{upper}")
    return value


def _choice(source: str, field: str, value: object, choices: tuple[str, ...]) -> str:
    """A string among ``choices``."""
    allowed = ", ".join(repr(c) for c in choices)
    if not isinstance(value, str):
        raise InputError(source, field,
                         f"expected one of {allowed}, got {_kind_of(value)} {_show(value)}")
    if value not in choices:
        raise InputError(source, field, f"unknown value {value!r}: use one of {allowed}")
    return value


def _footprint(source: str, field: str, value: object) -> Footprint:
    """A footprint spec (``circle:R``, ``square:S``, ``rect:LxW``)."""
    if not isinstance(value, str):
        raise InputError(source, field, f"expected a string such as 'circle:150', got "
                                        f"{_kind_of(value)} {_show(value)}")
    try:
        return parse_footprint(value)
    except ValueError as exc:
        problem = str(exc) if repr(value) in str(exc) else f"footprint {value!r}: {exc}"
        raise InputError(source, field, problem) from None


def _pois(source: str, field: str, value: object) -> int | None:
    """A PoI count 1..MAX_POIS, or ``"auto"`` -> None."""
    if value == "auto":
        return None
    if isinstance(value, str):
        text = value.strip()
        if not re.fullmatch(r"[+-]?\d+", text):
            raise InputError(source, field,
                             f"expected a positive integer or 'auto', got {value!r}")
        try:
            value = int(text)
        except ValueError:  # past Python's 4300-digit limit
            raise InputError(source, field, f"{_show(value)} is out of range: must be >= 1 "
                                            f"and <= {MAX_POIS}") from None
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(source, field, "expected a positive integer or 'auto', got "
                                        f"{_kind_of(value)} {_show(value)}")
    return _integer(source, field, value, 1, MAX_POIS)


# --------------------------------------------------------------------------- camera


@dataclass(frozen=True)
class _CameraInput:
    """A camera's values as read from the file or the flags, each with its field name.

    ``altitude`` / ``gsd``: (field, value or None); ``front`` / ``side``: (field,
    percentage); ``hold_s``: seconds.
    """

    camera: Camera
    preset: str | None
    altitude: tuple[str, float | None]
    gsd: tuple[str, float | None]
    front: tuple[str, object]
    side: tuple[str, object]
    hold_s: float


def _preset(source: str, field: str, value: object) -> tuple[str, Camera]:
    """A preset name -> (name, Camera); an unknown name lists the known ones."""
    known = ", ".join(PRESETS)
    if not isinstance(value, str):
        raise InputError(source, field, f"expected a preset name ({known}), got "
                                        f"{_kind_of(value)} {_show(value)}")
    if value not in PRESETS:
        close = difflib.get_close_matches(value, list(PRESETS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise InputError(source, field, f"unknown camera preset {_show(value)}{hint}: use one of "
                                        f"{known}, or give the camera's numbers")
    return value, PRESETS[value]


def _overlap(source: str, field: str, value: object) -> float:
    """An overlap percentage, 0 <= pct < 100 -> a fraction."""
    pct = _number(source, field, value)
    if pct >= 100.0:
        raise InputError(source, field, f"{pct:g} % is impossible: an overlap must be below "
                                        "100 % (photos would never advance)")
    if pct < 0.0:
        raise InputError(source, field, f"{pct:g} % is out of range: must be 0 <= value < 100 %")
    return pct / 100.0


def _camera_mission_plan(source: str, given: _CameraInput) -> CameraPlan:
    """The camera's altitude (given, or from its GSD target), GSD and overlap footprint.

    Raises InputError naming the field: both or neither of altitude and GSD, an altitude
    outside the fleet's limits (0 < altitude <= MAX_ALTITUDE_M), an overlap of 100 % or
    more, or an overlap footprint under MIN_FOOTPRINT_M on either axis.
    """
    cam = given.camera
    (alt_field, alt), (gsd_field, gsd) = given.altitude, given.gsd
    if alt is not None and gsd is not None:
        raise InputError(source, gsd_field, f"give {alt_field} or {gsd_field}, not both: "
                                            "the GSD target decides the altitude")
    if gsd is not None:
        target = _in_range(source, gsd_field, gsd, 0.0, _MAX_GSD_CM, lo_open=True,
                           unit="cm/px")
        altitude = altitude_for_gsd(cam, target)
        if not 0.0 < altitude <= MAX_ALTITUDE_M:
            raise InputError(source, gsd_field,
                             f"{target:g} cm/px needs an altitude of {altitude:.1f} m with the "
                             f"{cam.name}, outside the fleet's limits (0 < altitude <= "
                             f"{MAX_ALTITUDE_M:g} m): ask for a GSD that fits")
    elif alt is not None:
        altitude = _in_range(source, alt_field, alt, 0.0, MAX_ALTITUDE_M, lo_open=True,
                             unit="m (the fleet's altitude limits)")
    else:
        raise InputError(source, alt_field, f"missing: give {alt_field} (m above the base) or "
                                            f"{gsd_field} (a GSD target, cm/px)")
    front = _overlap(source, given.front[0], given.front[1])
    side = _overlap(source, given.side[0], given.side[1])
    across, along = image_footprint_m(cam, altitude)
    east, north = overlap_footprint_m((across, along), front, side)
    for size, (field, pct) in ((east, given.side), (north, given.front)):
        if size < MIN_FOOTPRINT_M:
            raise InputError(source, field,
                             f"the {cam.name} sees {across:.2f} x {along:.2f} m at "
                             f"{altitude:.1f} m; {pct:g} % overlap leaves a {east:.2f} x "
                             f"{north:.2f} m footprint, under the {MIN_FOOTPRINT_M:g} m minimum: "
                             "lower the overlap or fly higher")
    if max(east, north) > MAX_LOCAL_M:
        raise InputError(source, alt_field if gsd is None else gsd_field,
                         f"the {cam.name} sees {across / 1000:.0f} x {along / 1000:.0f} km at "
                         f"{altitude:.1f} m: footprints are limited to {MAX_LOCAL_M / 1000:g} km")
    return camera_plan(cam, altitude, front_overlap=front, side_overlap=side,
                       hold_s=given.hold_s, preset=given.preset)


def _custom_camera(source: str, field: str, text: str) -> Camera:
    """``custom:W_MM,H_MM,F_MM,W_PX,H_PX`` (the ``--camera`` flag) -> a Camera."""
    parts = text.split(":", 1)[1].split(",")
    shape = "custom:W_MM,H_MM,F_MM,W_PX,H_PX, e.g. custom:13.2,8.8,8.8,5472,3648"
    if len(parts) != 5:
        raise InputError(source, field, f"{text!r} is not {shape}")
    values: list[object] = []
    for part in parts[:3]:
        try:
            values.append(float(part))
        except ValueError:
            raise InputError(source, field, f"{text!r}: {part!r} is not a number ({shape})"
                             ) from None
    pixels: list[object] = []
    for part in parts[3:]:
        if not re.fullmatch(r"\s*\+?\d{1,6}\s*", part):
            raise InputError(source, field, f"{text!r}: {part!r} is not a pixel count ({shape})")
        pixels.append(int(part))
    return _camera_numbers(source, (field,) * 5, [*values, *pixels])


def _camera_numbers(source: str, fields: tuple[str, ...], values: list[object],
                    name: str = "custom camera") -> Camera:
    """A Camera from sensor width, height and focal length (mm) and image width and
    height (px), range-checked; ``fields`` names each of the five values."""
    highs = (_MAX_SENSOR_MM, _MAX_SENSOR_MM, _MAX_FOCAL_MM)
    w, h, f = (_in_range(source, fld, _number(source, fld, v), 0.0, hi, lo_open=True,
                         unit="mm")
               for fld, v, hi in zip(fields[:3], values[:3], highs, strict=True))
    wpx, hpx = (_integer(source, fld, v, 1, _MAX_IMAGE_PX)
                for fld, v in zip(fields[3:], values[3:], strict=True))
    return Camera(w, h, f, wpx, hpx, name)


# --------------------------------------------------------------------------- TOML tables


class _Table:
    """A TOML table being read: checks types and keys, builds dotted field names."""

    def __init__(self, source: str, data: Mapping[str, Any], prefix: str) -> None:
        self.source = source
        self.data = data
        self.prefix = prefix

    def field(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def check_keys(self, allowed: tuple[str, ...]) -> None:
        """Reject any key not in ``allowed``, naming it, its table and a close match."""
        for key in self.data:
            if key in allowed:
                continue
            where = (f"[{self.prefix}]" if not self.prefix.endswith("]") else self.prefix) \
                if self.prefix else "the top level"
            close = difflib.get_close_matches(key, allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise InputError(self.source, self.field(key),
                             f"unknown key {key!r} in {where}{hint}; allowed keys: "
                             + ", ".join(allowed))

    def get(self, key: str, default: Any = _MISSING, *, hint: str = "") -> Any:
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise InputError(self.source, self.field(key),
                             f"missing required key {key!r}" + (f": {hint}" if hint else ""))
        return default

    def table(self, key: str, *, hint: str = "") -> _Table:
        """A required sub-table."""
        table = self.optional_table(key)
        if table is None:
            raise InputError(self.source, self.field(key),
                             f"missing required table [{self.field(key)}]"
                             + (f": {hint}" if hint else ""))
        return table

    def optional_table(self, key: str) -> _Table | None:
        """A sub-table, or None when absent."""
        if key not in self.data:
            return None
        value = self.data[key]
        if not isinstance(value, dict):
            raise InputError(self.source, self.field(key),
                             f"expected a table, got {_kind_of(value)} {_show(value)}")
        return _Table(self.source, value, self.field(key))

    def tables(self, key: str) -> list[_Table]:
        """An array of tables (``[[key]]``); absent -> empty list."""
        value = self.data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise InputError(self.source, self.field(key),
                             f"expected an array of tables [[{self.field(key)}]], got "
                             f"{_kind_of(value)} {_show(value)}")
        return [_Table(self.source, v, f"{self.field(key)}[{i}]") for i, v in enumerate(value)]

    def number(self, key: str, lo: float, hi: float, default: float | None = None, *,
               lo_open: bool = False, unit: str = "") -> float:
        """A finite number in range; ``default`` (None: required) when the key is absent."""
        if key not in self.data and default is not None:
            return default
        number = _number(self.source, self.field(key), self.get(key))
        return _in_range(self.source, self.field(key), number, lo, hi, lo_open=lo_open, unit=unit)

    def integer(self, key: str, lo: int, hi: int | None = None,
                default: int | None = None) -> int:
        """An integer in range; ``default`` (None: required) when the key is absent."""
        if key not in self.data and default is not None:
            return default
        return _integer(self.source, self.field(key), self.get(key), lo, hi)

    def optional_integer(self, key: str, lo: int, hi: int | None = None) -> int | None:
        """An integer in range, or None when the key is absent."""
        if key not in self.data:
            return None
        return _integer(self.source, self.field(key), self.data[key], lo, hi)

    def optional_number(self, key: str, lo: float, hi: float, *, lo_open: bool = False,
                        unit: str = "") -> float | None:
        """A finite number in range, or None when the key is absent."""
        if key not in self.data:
            return None
        number = _number(self.source, self.field(key), self.data[key])
        return _in_range(self.source, self.field(key), number, lo, hi, lo_open=lo_open, unit=unit)

    def choice(self, key: str, choices: tuple[str, ...], default: str | None = None) -> str:
        """One of ``choices``; ``default`` (None: required) when the key is absent."""
        if key not in self.data and default is not None:
            return default
        return _choice(self.source, self.field(key), self.get(key), choices)


# --------------------------------------------------------------------------- points


def _points(source: str, field: str, value: object, kind: CoordinateKind, *,
            max_dims: int = 2) -> FloatArray:
    """A list of [x, y] (local metres) or [lon, lat] (deg) points -> (n, 2), range-checked.

    ``max_dims = 3`` accepts (and drops) a third coordinate, as GeoJSON allows.
    """
    if not isinstance(value, list):
        raise InputError(source, field,
                         f"expected an array of points, got {_kind_of(value)} {_show(value)}")
    out = np.empty((len(value), 2))
    for i, point in enumerate(value):
        out[i] = _point(source, f"{field}[{i}]", point, kind, max_dims=max_dims)
    return out


def _point(source: str, field: str, value: object, kind: CoordinateKind, *,
           max_dims: int = 2) -> tuple[float, float]:
    """One point: [x_m, y_m] with |x|, |y| <= 100 km, or [lon_deg, lat_deg] in range."""
    shape = "[x_m, y_m]" if kind == "local" else "[lon_deg, lat_deg]"
    if not isinstance(value, list) or not 2 <= len(value) <= max_dims:
        raise InputError(source, field, f"expected a point {shape}, got {_show(value)}")
    a = _number(source, field, value[0])
    b = _number(source, field, value[1])
    for extra in value[2:]:
        _number(source, field, extra)
    if kind == "local":
        if abs(a) > MAX_LOCAL_M or abs(b) > MAX_LOCAL_M:
            raise InputError(source, field, f"point [{a:g}, {b:g}] is out of range: local "
                                            "coordinates must satisfy |x|, |y| <= "
                                            f"{MAX_LOCAL_M:g} m")
    else:
        if not -180.0 <= a <= 180.0:
            raise InputError(source, field, f"longitude {a:g} is out of range [-180, 180] "
                                            "(points are [lon_deg, lat_deg], GeoJSON order)")
        if not -90.0 <= b <= 90.0:
            raise InputError(source, field, f"latitude {b:g} is out of range [-90, 90] "
                                            "(points are [lon_deg, lat_deg], GeoJSON order)")
    return a, b


@dataclass(frozen=True)
class _Coords:
    """How one input's points map to ENU metres: already metres, or WGS84 via ``frame``."""

    source: str
    kind: CoordinateKind
    frame: EnuFrame

    def to_enu(self, points: FloatArray, field: str) -> FloatArray:
        """(n, 2) input points -> (n, 2) ENU metres; WGS84 points must be <= 100 km away.

        WGS84 points are taken at the origin's height; their ENU east/north are kept.
        ``field`` names the array; a far point is reported as ``field[i]``.
        """
        if self.kind == "local":
            return points
        enu = self.frame.to_enu(points[:, 1], points[:, 0], self.frame.origin_alt_m)[:, :2]
        dist = np.hypot(enu[:, 0], enu[:, 1])
        if dist.size and float(dist.max()) > MAX_LOCAL_M:
            i = int(np.argmax(dist))
            raise InputError(self.source, f"{field}[{i}]",
                             f"point [{points[i, 0]:g}, {points[i, 1]:g}] is "
                             f"{dist[i] / 1000:.0f} km from the origin "
                             f"({self.frame.origin_lat_deg:g}, {self.frame.origin_lon_deg:g}): "
                             f"every point must be within {MAX_LOCAL_M / 1000:g} km "
                             "(points are [lon_deg, lat_deg], GeoJSON order)")
        return np.asarray(enu, dtype=float)

    def point_enu(self, point: tuple[float, float], field: str) -> tuple[float, float]:
        """One input point -> ENU (x_m, y_m); ``field`` names the point itself."""
        if self.kind == "local":
            return point
        try:
            enu = self.to_enu(np.array([point]), field)
        except InputError as exc:
            raise InputError(self.source, field, exc.problem) from None
        return float(enu[0, 0]), float(enu[0, 1])

    def where(self, x_m: float, y_m: float) -> str:
        """An ENU location written in the input's own coordinates, for messages."""
        if self.kind == "local":
            return f"({x_m:.1f}, {y_m:.1f})"
        lat, lon, _ = self.frame.to_geodetic([[x_m, y_m]])[0]
        return f"[{lon:.7f}, {lat:.7f}] (lon, lat)"


# --------------------------------------------------------------------------- polygons


def _location(reason: str) -> tuple[float, float] | None:
    """The ``[x y]`` location that shapely's ``is_valid_reason`` appends, if any."""
    match = _LOCATION.search(reason)
    if match is None:
        return None
    return float(match.group(1)), float(match.group(2))


def _where_reason(coords: _Coords, reason: str) -> str:
    loc = _location(reason)
    return f"near {coords.where(*loc)}" if loc is not None else ""


def _ring(coords: _Coords, field: str, points_enu: FloatArray) -> Polygon:
    """One ring (closed or open) -> a valid hole-free Polygon, or an InputError on ``field``."""
    pts = points_enu
    if len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    distinct = np.unique(pts, axis=0) if len(pts) else pts
    if len(distinct) < 3:
        raise InputError(coords.source, field,
                         f"polygon is empty: it has {len(distinct)} distinct point(s), "
                         "needs at least 3")
    centred = distinct - distinct.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] <= 1e-9 * max(float(sv[0]), 1.0):
        raise InputError(coords.source, field,
                         "polygon has zero area: all its points lie on one line")
    poly = Polygon(pts)
    reason = shapely.is_valid_reason(poly)
    if reason != "Valid Geometry":
        raise InputError(coords.source, field,
                         f"polygon is self-intersecting {_where_reason(coords, reason)}: "
                         "reorder its points so that edges do not cross"
                         if "elf-intersection" in reason
                         else f"polygon is invalid ({reason}) {_where_reason(coords, reason)}")
    if poly.area < _MIN_AREA_M2:
        raise InputError(coords.source, field,
                         f"polygon has zero area ({poly.area:.3g} m^2)")
    return orient(poly, 1.0)


def _polygon(coords: _Coords, field: str, rings: list[tuple[FloatArray, str]]) -> Polygon:
    """Outer ring + holes (ENU points, each with its field) -> a valid Polygon."""
    shell = _ring(coords, rings[0][1], rings[0][0])
    holes = [_ring(coords, hole_field, pts) for pts, hole_field in rings[1:]]
    for hole, (_, hole_field) in zip(holes, rings[1:], strict=True):
        if not shell.covers(hole):
            outside = shapely.difference(hole, shell).representative_point()
            raise InputError(coords.source, hole_field,
                             f"hole is not inside the outer ring "
                             f"(near {coords.where(outside.x, outside.y)}): move or drop it")
    poly = Polygon(shell.exterior.coords, [h.exterior.coords for h in holes])
    reason = shapely.is_valid_reason(poly)
    if reason != "Valid Geometry":
        raise InputError(coords.source, field,
                         f"holes overlap each other or cut the polygon apart "
                         f"{_where_reason(coords, reason)} ({reason.split('[')[0]})")
    return orient(poly, 1.0)


# --------------------------------------------------------------------------- mission checks


def _region_checks(area: BaseGeometry, zones: list[tuple[NoFlyZone, str, str]], *,
                   base_m: tuple[float, float], base_source: str, base_field: str,
                   where: Callable[[float, float], str]) -> None:
    """The no-fly zones leave something to cover, and the base is in none of them.

    ``zones``: (zone, source, field) triples; ``where`` writes an ENU point for messages.
    """
    if zones:
        union = shapely.union_all([z.polygon for z, _, _ in zones])
        left = shapely.difference(area, union)
        if left.is_empty or left.area <= max(_MIN_AREA_M2, 1e-9 * area.area):
            for zone, zone_source, zone_field in zones:
                if zone.polygon.covers(area):
                    raise InputError(zone_source, zone_field,
                                     f"no-fly zone {zone.name!r} covers the whole region "
                                     f"({area.area:.0f} m^2): nothing is left to cover")
            raise InputError(zones[0][1], "no_fly",
                             f"the {len(zones)} no-fly zones together cover the whole region "
                             f"({area.area:.0f} m^2): nothing is left to cover")
    base = Point(base_m)
    for zone, _, zone_field in zones:
        if zone.polygon.covers(base):
            raise InputError(base_source, base_field,
                             f"base at {where(*base_m)} is inside no-fly zone {zone.name!r} "
                             f"({zone_field}): move the base out of it")


def _pois_vs_fleet(source: str, field: str, pois: int | None, n_uavs: int) -> None:
    if pois is not None and pois < n_uavs:
        raise InputError(source, field, f"{pois} PoIs for {n_uavs} UAVs: need at least one PoI "
                                        "per UAV (raise pois, use 'auto' or fly fewer UAVs)")


# --------------------------------------------------------------------------- files


def _read_text(source: str, path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, ValueError) as exc:  # ValueError: not UTF-8, a NUL in the path
        raise InputError(source, "file", f"cannot read the file: {exc}") from None


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed: every number must be finite")


# --------------------------------------------------------------------------- GeoJSON


_Rings = list[tuple[FloatArray, str]]


@dataclass(frozen=True)
class _RawGeoJson:
    """A GeoJSON file checked for structure, points still [lon, lat] degrees."""

    source: str
    #: per area feature: ([(rings, polygon field), ...], geometry field); a ring is
    #: (points (n, 2) lon/lat, ring field)
    areas: list[tuple[list[tuple[_Rings, str]], str]]
    no_fly: list[tuple[list[tuple[_Rings, str]], str, str]]  # (polygons, field, name)
    base: tuple[tuple[float, float], str] | None  # ((lon, lat), feature field)


def _geojson_rings(source: str, field: str, value: object) -> _Rings:
    """GeoJSON Polygon coordinates -> [(points (n, 2) lon/lat, ring field), ...]."""
    if not isinstance(value, list) or not value:
        raise InputError(source, field, "expected Polygon coordinates "
                                        f"[[[lon, lat], ...], ...], got {_show(value)}")
    return [(_points(source, f"{field}[{i}]", ring, "wgs84", max_dims=3), f"{field}[{i}]")
            for i, ring in enumerate(value)]


def _geojson_polygons(source: str, gfield: str, gtype: object,
                      coords: object) -> list[tuple[_Rings, str]]:
    """A Polygon's or MultiPolygon's coordinates (of the geometry at ``gfield``) ->
    [(rings, polygon field), ...]."""
    cfield = f"{gfield}.coordinates"
    if gtype == "Polygon":
        return [(_geojson_rings(source, cfield, coords), gfield)]
    if not isinstance(coords, list) or not coords:
        raise InputError(source, cfield, f"expected MultiPolygon coordinates, "
                                         f"got {_show(coords)}")
    return [(_geojson_rings(source, f"{cfield}[{k}]", part), f"{cfield}[{k}]")
            for k, part in enumerate(coords)]


def _read_geojson_raw(path: Path) -> _RawGeoJson:
    source = str(path)
    text = _read_text(source, path)
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(source, "syntax", f"not valid JSON: {exc}") from None
    except ValueError as exc:
        raise InputError(source, "syntax", str(exc)) from None
    except RecursionError:
        raise InputError(source, "syntax", "not valid JSON: nested too deeply") from None
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        got = doc.get("type") if isinstance(doc, dict) else _kind_of(doc)
        raise InputError(source, "type",
                         f"expected a GeoJSON FeatureCollection, got {_show(got)}")
    features = doc.get("features")
    if not isinstance(features, list):
        raise InputError(source, "features", f"expected an array of features, got "
                                             f"{_kind_of(features)} {_show(features)}")
    areas: list[tuple[list[tuple[_Rings, str]], str]] = []
    no_fly: list[tuple[list[tuple[_Rings, str]], str, str]] = []
    base: tuple[tuple[float, float], str] | None = None
    for i, feature in enumerate(features):
        fld = f"features[{i}]"
        if not isinstance(feature, dict) or feature.get("type") != "Feature":
            raise InputError(source, fld, f"expected a GeoJSON Feature, got {_show(feature)}")
        props = feature.get("properties")
        props = props if isinstance(props, dict) else {}
        role = props.get("role", _MISSING)
        roles = ", ".join(repr(r) for r in _ROLES)
        if role is _MISSING:
            raise InputError(source, f"{fld}.properties.role", f"missing: set it to {roles}")
        if role not in _ROLES:
            raise InputError(source, f"{fld}.properties.role",
                             f"unknown role {_show(role)}: use {roles}")
        geometry = feature.get("geometry")
        if not isinstance(geometry, dict):
            raise InputError(source, f"{fld}.geometry",
                             f"expected a geometry object, got {_show(geometry)}")
        gtype = geometry.get("type")
        gfield = f"{fld}.geometry"
        allowed = {"area": ("Polygon", "MultiPolygon"), "no_fly": ("Polygon", "MultiPolygon"),
                   "base": ("Point",)}[role]
        if gtype not in allowed:
            raise InputError(source, f"{gfield}.type",
                             f"a {role!r} feature must be a {' or '.join(allowed)}, "
                             f"got {_show(gtype)}")
        coords = geometry.get("coordinates")
        cfield = f"{gfield}.coordinates"
        if role == "base":
            if base is not None:
                raise InputError(source, f"{fld}.properties.role",
                                 f"a second 'base' feature (the first is {base[1]}): "
                                 "keep only one")
            base = (_point(source, cfield, coords, "wgs84", max_dims=3), fld)
        elif role == "no_fly":
            parts = _geojson_polygons(source, gfield, gtype, coords)
            for rings, pfield in parts:
                if len(rings) > 1:
                    raise InputError(source, f"{pfield}[1]",
                                     "a no-fly zone cannot have holes: split it into polygons")
            name = props.get("name")
            no_fly.append((parts, gfield, name if isinstance(name, str) and name else fld))
        else:
            areas.append((_geojson_polygons(source, gfield, gtype, coords), gfield))
    if not areas:
        raise InputError(source, "features",
                         "no feature with properties.role = 'area': add the area polygon")
    return _RawGeoJson(source=source, areas=areas, no_fly=no_fly, base=base)


def _default_origin(raw: _RawGeoJson) -> EnuFrame:
    """The base if there is one, else the centroid of the area (computed in lon/lat, the
    longitudes made continuous around the first vertex's: an area astride ±180° has its
    centroid there, not on the far side of the globe)."""
    if raw.base is not None:
        lon, lat = raw.base[0]
        return EnuFrame(origin_lat_deg=lat, origin_lon_deg=lon)
    first = next((float(pts[0, 0]) for polygons, _ in raw.areas for rings, _ in polygons
                  for pts, _ in rings if len(pts)), 0.0)
    polys = []
    for polygons, _ in raw.areas:
        for rings, _ in polygons:
            shell = rings[0][0]
            try:
                polys.append(Polygon(np.column_stack([unwrap_lon(shell[:, 0], first),
                                                      shell[:, 1]])))
            except ValueError:  # under 3 points: _convert_geojson reports the ring
                continue
    polys = [p for p in polys if not p.is_empty]
    if not polys:  # only degenerate rings: any origin, _convert_geojson reports them
        points = [pt for polygons, _ in raw.areas for rings, _ in polygons
                  for pts, _ in rings for pt in pts]
        lon, lat = points[0] if points else (0.0, 0.0)
        return EnuFrame(origin_lat_deg=float(lat), origin_lon_deg=float(lon))
    centre = shapely.union_all([shapely.make_valid(p) for p in polys]).centroid
    if centre.is_empty:
        centre = Point(polys[0].exterior.coords[0])
    return EnuFrame(origin_lat_deg=centre.y, origin_lon_deg=float(wrap_lon(centre.x)))


def _convert_geojson(raw: _RawGeoJson, frame: EnuFrame) -> GeoJsonGeometry:
    coords = _Coords(raw.source, "wgs84", frame)

    def enu_rings(rings: _Rings) -> _Rings:
        return [(coords.to_enu(pts, fld), fld) for pts, fld in rings]

    area_parts: list[BaseGeometry] = []
    for polygons, gfield in raw.areas:
        built = [_polygon(coords, pfield, enu_rings(rings)) for rings, pfield in polygons]
        geom: BaseGeometry = built[0] if len(built) == 1 else MultiPolygon(built)
        if len(built) > 1 and _cut_at_antimeridian(polygons):
            geom = merge_cut_parts(built)  # RFC 7946 3.1.9: one area, cut at ±180
        reason = shapely.is_valid_reason(geom)
        if reason != "Valid Geometry":
            raise InputError(raw.source, gfield,
                             f"parts of the MultiPolygon overlap {_where_reason(coords, reason)}: "
                             "merge them or make them disjoint")
        area_parts.append(geom)
    area = area_parts[0] if len(area_parts) == 1 else shapely.union_all(area_parts)
    zones = tuple(NoFlyZone(name=name, polygon=_no_fly_polygon(coords, gfield, parts,
                                                               enu_rings))
                  for parts, gfield, name in raw.no_fly)
    base_m = None
    base_field = None
    if raw.base is not None:
        base_field = f"{raw.base[1]}.geometry"
        base_m = coords.point_enu(raw.base[0], f"{base_field}.coordinates")
    return GeoJsonGeometry(area=area, no_fly=zones, base_m=base_m, frame=frame,
                           base_field=base_field)


def _cut_at_antimeridian(polygons: list[tuple[_Rings, str]]) -> bool:
    """Whether the parts of a MultiPolygon are one polygon cut along ±180° (every part
    has a vertex on it)."""
    return all(touches_antimeridian(np.concatenate([pts[:, 0] for pts, _ in rings]))
               for rings, _ in polygons)


def _no_fly_polygon(coords: _Coords, gfield: str, parts: list[tuple[_Rings, str]],
                    enu_rings: Callable[[_Rings], _Rings]) -> Polygon:
    """A no-fly zone's Polygon; a MultiPolygon only as one polygon cut at ±180°."""
    built = [_polygon(coords, pfield, enu_rings(rings)) for rings, pfield in parts]
    if len(built) == 1:
        return built[0]
    merged = merge_cut_parts(built) if _cut_at_antimeridian(parts) else None
    if not isinstance(merged, Polygon):
        raise InputError(coords.source, f"{gfield}.type",
                         "a 'no_fly' MultiPolygon must be one polygon cut at the antimeridian "
                         "(RFC 7946 3.1.9); give separate zones as separate Polygon features")
    return orient(merged, 1.0)


def read_geojson(path: Path, frame: EnuFrame | None) -> GeoJsonGeometry:
    """Read a GeoJSON FeatureCollection of ``area`` / ``no_fly`` / ``base`` features.

    Coordinates are [lon_deg, lat_deg] (RFC 7946); a third (height) is accepted and
    ignored. ``frame = None`` puts the origin at the base, or at the area centroid when
    there is no base; the frame used is returned. Raises InputError (source = ``path``).
    """
    raw = _read_geojson_raw(path)
    return _convert_geojson(raw, frame if frame is not None else _default_origin(raw))


# --------------------------------------------------------------------------- TOML mission

_TOP_KEYS = ("version", "name", "seed", "frame", "region", "no_fly", "base", "sensor",
             "camera", "meshing", "allocation", "routing", "energy", "uav")


def load_mission(path: Path) -> Mission:
    """Read a version-1 TOML mission file (see ``docs/mission-file.md``) into a Mission.

    Raises InputError (source = ``path`` as given; GeoJSON problems name that file).
    """
    source = str(path)
    text = _read_text(source, path)
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer past 4300 digits
        raise InputError(source, "syntax", f"not valid TOML: {exc}") from None
    except RecursionError:
        raise InputError(source, "syntax", "not valid TOML: nested too deeply") from None
    top = _Table(source, data, "")
    top.check_keys(_TOP_KEYS)
    version = top.get("version", hint="add 'version = 1' at the top of the file")
    if isinstance(version, bool) or not isinstance(version, int) or version != 1:
        raise InputError(source, "version",
                         f"unsupported version {_show(version)}: this uavcov reads version 1")
    name = top.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise InputError(source, "name", f"expected a non-empty string, got {_show(name)}")
    seed = top.integer("seed", 0, default=0)

    # [frame] and the base decide the ENU origin, so they come first.
    frame_t = top.table("frame", hint="add [frame] with coordinates = 'local' or 'wgs84'")
    frame_t.check_keys(("coordinates", "origin_lat_deg", "origin_lon_deg", "origin_alt_m"))
    kind = cast(CoordinateKind, frame_t.choice("coordinates", ("local", "wgs84")))
    has_lat, has_lon = "origin_lat_deg" in frame_t.data, "origin_lon_deg" in frame_t.data
    if has_lat != has_lon or (kind == "local" and not has_lat):
        missing = "origin_lon_deg" if has_lat else "origin_lat_deg"
        raise InputError(source, f"frame.{missing}",
                         "missing: local coordinates need the origin's latitude and longitude"
                         if kind == "local" else
                         "missing: give both origin_lat_deg and origin_lon_deg, or neither")
    origin_alt_m = frame_t.number("origin_alt_m", -1000.0, 10000.0, default=0.0, unit="m")

    region_t = top.table("region", hint="add [region] with outer = [[x, y], ...] or geojson")
    region_t.check_keys(("outer", "holes", "geojson"))
    raw_geo: _RawGeoJson | None = None
    if "geojson" in region_t.data:
        for key in ("outer", "holes"):
            if key in region_t.data:
                raise InputError(source, f"region.{key}",
                                 "give either region.geojson or region.outer/holes, not both")
        rel = region_t.get("geojson")
        if not isinstance(rel, str) or not rel:
            raise InputError(source, "region.geojson",
                             f"expected a file path string, got {_show(rel)}")
        raw_geo = _read_geojson_raw(path.parent / rel)
    else:
        if "outer" not in region_t.data:
            raise InputError(source, "region.outer",
                             "missing: give outer = [[x, y], ...] or geojson = 'file.geojson'")
        raw_outer = _points(source, "region.outer", region_t.get("outer"), kind)
        raw_holes_v = region_t.get("holes", [])
        if not isinstance(raw_holes_v, list):
            raise InputError(source, "region.holes", "expected an array of rings, got "
                             f"{_kind_of(raw_holes_v)} {_show(raw_holes_v)}")
        raw_holes = [_points(source, f"region.holes[{i}]", ring, kind)
                     for i, ring in enumerate(raw_holes_v)]

    base_t = top.optional_table("base")
    geo_base = raw_geo.base if raw_geo is not None else None
    raw_base: tuple[float, float] | None = None
    if base_t is not None:
        base_t.check_keys(("position",))
        raw_base = _point(source, "base.position", base_t.get("position"), kind)
        if geo_base is not None:
            raise InputError(source, "base.position",
                             f"the GeoJSON file already has a base ({geo_base[1]}): "
                             "give the base in one place only")
        base_ll = raw_base  # the default WGS84 origin (only used with wgs84 coordinates)
    elif geo_base is not None:
        base_ll = geo_base[0]
    else:
        raise InputError(source, "base",
                         "missing required table [base]: add position = [x, y]"
                         + (" or a 'base' Point feature to the GeoJSON" if raw_geo else ""))

    if has_lat:
        lat = _in_range(source, "frame.origin_lat_deg",
                        _number(source, "frame.origin_lat_deg", frame_t.get("origin_lat_deg")),
                        -90.0, 90.0, unit="deg")
        lon = _in_range(source, "frame.origin_lon_deg",
                        _number(source, "frame.origin_lon_deg", frame_t.get("origin_lon_deg")),
                        -180.0, 180.0, unit="deg")
    else:  # wgs84 without an origin: the base
        lon, lat = base_ll
    frame = EnuFrame(origin_lat_deg=lat, origin_lon_deg=lon, origin_alt_m=origin_alt_m)
    coords = _Coords(source, kind, frame)

    # Geometry, now in ENU metres.
    zones: list[tuple[NoFlyZone, str, str]] = []  # (zone, source, field)
    base_m: tuple[float, float] | None = None
    base_source, base_field = source, "base.position"
    if raw_geo is not None:
        geo = _convert_geojson(raw_geo, frame)
        area = geo.area
        zones += [(z, raw_geo.source, fld) for z, (_, fld, _) in
                  zip(geo.no_fly, raw_geo.no_fly, strict=True)]
        if geo.base_m is not None and geo.base_field is not None:
            base_m, base_source, base_field = geo.base_m, raw_geo.source, geo.base_field
    else:
        rings = [(coords.to_enu(raw_outer, "region.outer"), "region.outer")]
        rings += [(coords.to_enu(h, f"region.holes[{i}]"), f"region.holes[{i}]")
                  for i, h in enumerate(raw_holes)]
        area = _polygon(coords, "region", rings)
    for i, zone_t in enumerate(top.tables("no_fly")):
        zone_t.check_keys(("name", "polygon"))
        zname = zone_t.get("name", f"no_fly[{i}]")
        if not isinstance(zname, str) or not zname:
            raise InputError(source, zone_t.field("name"),
                             f"expected a non-empty string, got {_show(zname)}")
        fld = zone_t.field("polygon")
        pts = coords.to_enu(_points(source, fld, zone_t.get("polygon"), kind), fld)
        zones.append((NoFlyZone(name=zname, polygon=_ring(coords, fld, pts)), source, fld))
    if raw_base is not None:
        base_m = coords.point_enu(raw_base, "base.position")
    if base_m is None:  # pragma: no cover - ruled out above
        raise InputError(source, "base", "missing required table [base]")
    _region_checks(area, zones, base_m=base_m, base_source=base_source, base_field=base_field,
                   where=coords.where)

    camera_t = top.optional_table("camera")
    camera: CameraPlan | None = None
    if camera_t is not None:
        sensor_t = top.optional_table("sensor")
        if sensor_t is not None:
            sensor_t.check_keys(("footprint",))
            if "footprint" in sensor_t.data:
                raise InputError(source, "sensor.footprint",
                                 "give [camera] or sensor.footprint, not both: with a camera "
                                 "the footprint is derived from it")
        camera = _camera_table(camera_t)
        footprint = camera.footprint
    else:
        sensor_t = top.table("sensor", hint="add [sensor] with footprint = 'circle:150', or "
                                            "a [camera] table")
        sensor_t.check_keys(("footprint",))
        footprint = _footprint(source, "sensor.footprint", sensor_t.get("footprint"))

    mesh_t = top.table("meshing", hint="add [meshing] with pois = 80 (or 'auto')")
    mesh_t.check_keys(("pois", "method", "max_iterations", "tolerance_m", "priority"))
    pois = _pois(source, "meshing.pois", mesh_t.get("pois", hint="a count, or 'auto'"))
    method = cast(MeshMethod, mesh_t.choice("method", _METHODS, default="lbfgs"))
    mesh = MeshSettings(
        pois=pois, method=method,
        max_iterations=mesh_t.integer("max_iterations", 1, 100_000, default=1000),
        tolerance_m=mesh_t.number("tolerance_m", 0.0, 1000.0, default=0.1, lo_open=True,
                                  unit="m"))
    priority: list[PriorityArea] = []
    for prio_t in mesh_t.tables("priority"):
        prio_t.check_keys(("polygon", "weight"))
        fld = prio_t.field("polygon")
        pts = coords.to_enu(_points(source, fld, prio_t.get("polygon"), kind), fld)
        priority.append(PriorityArea(polygon=_ring(coords, fld, pts),
                                     weight=prio_t.number("weight", 0.0, 1000.0, lo_open=True)))

    alloc_t = top.optional_table("allocation") or _Table(source, {}, "allocation")
    alloc_t.check_keys(("mode", "reserve_fraction"))
    mode = cast(AllocationMode, alloc_t.choice("mode", _MODES, default="makespan"))
    allocation = AllocationSettings(
        mode=mode, reserve_fraction=alloc_t.number("reserve_fraction", 0.0, 0.9, default=0.2))

    route_t = top.optional_table("routing") or _Table(source, {}, "routing")
    route_t.check_keys(("ga", "population", "generations", "time_budget_s", "clearance_m"))
    routing = RoutingSettings(
        ga=cast(GaKind, route_t.choice("ga", _GAS, default="enhanced")),
        population=route_t.optional_integer("population", *_POPULATION),
        generations=route_t.optional_integer("generations", *_GENERATIONS),
        time_budget_s=route_t.optional_number("time_budget_s", 0.0, _MAX_TIME_BUDGET_S,
                                              lo_open=True, unit="s"),
        clearance_m=route_t.number("clearance_m", 0.0, _MAX_CLEARANCE_M, default=10.0,
                                   unit="m"))

    energy_t = top.optional_table("energy")
    energy = None if energy_t is None else _energy_table(energy_t, allocation.reserve_fraction)

    uav_tables = top.tables("uav")
    if not uav_tables:
        raise InputError(source, "uav", "no UAV: add at least one [[uav]] table")
    fleet: list[UavSpec] = []
    seen: dict[int, str] = {}
    for uav_t in uav_tables:
        uav_t.check_keys(("id", "speed_mps", "endurance_s", "altitude_m"))
        uid = uav_t.integer("id", 1)
        if uid in seen:
            raise InputError(source, uav_t.field("id"),
                             f"duplicate UAV id {uid} (already used by {seen[uid]}): ids must "
                             "be unique")
        seen[uid] = uav_t.prefix
        speed = uav_t.number("speed_mps", 0.0, MAX_SPEED_MPS, lo_open=True, unit="m/s")
        if energy is None:
            endurance = uav_t.number("endurance_s", 0.0, _MAX_ENDURANCE_S, lo_open=True,
                                     unit="s")
        else:
            endurance = _energy_uav(uav_t, speed, energy.model)
        if camera is None:
            altitude = uav_t.number("altitude_m", 0.0, MAX_ALTITUDE_M, lo_open=True, unit="m")
        else:
            altitude = camera.altitude_m
            given = uav_t.optional_number("altitude_m", 0.0, MAX_ALTITUDE_M, lo_open=True,
                                          unit="m")
            if given is not None and abs(given - altitude) > _ALTITUDE_TOLERANCE_M:
                raise InputError(source, uav_t.field("altitude_m"),
                                 f"{given:g} m differs from the camera's altitude "
                                 f"{altitude:.2f} m: with a [camera] every UAV flies at the "
                                 "camera altitude; drop this key")
        fleet.append(UavSpec(id=uid, speed_mps=speed, endurance_s=endurance,
                             altitude_m=altitude))
    _pois_vs_fleet(source, "meshing.pois", pois, len(fleet))

    return Mission(name=name, source=source, frame=frame, area=area,
                   no_fly=tuple(z for z, _, _ in zones), base_m=base_m, footprint=footprint,
                   mesh=mesh, allocation=allocation, fleet=tuple(fleet), seed=seed,
                   priority=tuple(priority), routing=routing, camera=camera, energy=energy)


def _energy_table(table: _Table, default_reserve: float) -> EnergySettings:
    """``[energy]``: the battery, the power draw, the climb cost, the wind and the swap time.

    ``default_reserve`` (``[allocation] reserve_fraction``) is the reserve when the table
    gives none. The wind must be slower than ``cruise_mps``.
    """
    source = table.source
    table.check_keys(_ENERGY_KEYS)
    hint = "see docs/energy.md for where to take it from"
    for key in ("battery_wh", "p_hover_w", "p_cruise_w", "cruise_mps"):
        table.get(key, hint=hint)
    battery = table.number("battery_wh", 0.0, _MAX_BATTERY_WH, lo_open=True, unit="Wh")
    reserve = table.number("reserve_fraction", 0.0, 0.9, default=default_reserve)
    p_hover = table.number("p_hover_w", 0.0, _MAX_POWER_W, lo_open=True, unit="W")
    p_cruise = table.number("p_cruise_w", 0.0, _MAX_POWER_W, lo_open=True, unit="W")
    cruise = table.number("cruise_mps", 0.0, MAX_SPEED_MPS, lo_open=True, unit="m/s")
    climb = table.number("climb_j_per_m", 0.0, _MAX_CLIMB_J_PER_M, default=0.0, unit="J/m")
    descent = table.number("descent_fraction", 0.0, 1.0, default=0.0)
    wind = table.number("wind_mps", 0.0, MAX_SPEED_MPS, default=0.0, unit="m/s")
    if wind >= cruise:
        raise InputError(source, table.field("wind_mps"),
                         f"{wind:g} must be below {table.field('cruise_mps')} {cruise:g}: a UAV "
                         "could not make headway into it")
    wind_from = table.number("wind_from_deg", -360.0, 360.0, default=0.0,
                             unit="deg (clockwise from north)")
    swap = table.number("swap_s", 0.0, _MAX_SWAP_S, default=120.0, unit="s")
    try:
        model = EnergyModel(battery_wh=battery, p_hover_w=p_hover, p_cruise_w=p_cruise,
                            cruise_mps=cruise, reserve_fraction=reserve, climb_j_per_m=climb,
                            descent_fraction=descent, wind_mps=wind, wind_from_deg=wind_from)
    except ValueError as exc:  # pragma: no cover - every field is checked above
        raise InputError(source, table.prefix, str(exc)) from None
    return EnergySettings(model=model, swap_s=swap)


def _energy_uav(uav_t: _Table, speed_mps: float, model: EnergyModel) -> float:
    """A ``[[uav]]``'s endurance (s) in a mission with ``[energy]``, its speed checked.

    The speed must be at most ``energy.cruise_mps`` (the model does not extrapolate) and
    above ``energy.wind_mps``. ``endurance_s`` is optional: absent, it is the time the
    usable battery lasts at cruise power, ``usable_wh * 3600 / p_cruise_w``.
    """
    source = uav_t.source
    if speed_mps > model.cruise_mps:
        raise InputError(source, uav_t.field("speed_mps"),
                         f"{speed_mps:g} m/s is above energy.cruise_mps {model.cruise_mps:g} "
                         "m/s, where energy.p_cruise_w was measured: the energy model does not "
                         "extrapolate; fly slower or give the power at this speed")
    if speed_mps <= model.wind_mps:
        raise InputError(source, uav_t.field("speed_mps"),
                         f"{speed_mps:g} m/s must be above energy.wind_mps {model.wind_mps:g} "
                         "m/s: the UAV could not make headway into the wind")
    derived = model.usable_wh * 3600.0 / model.p_cruise_w
    return uav_t.number("endurance_s", 0.0, _MAX_ENDURANCE_S, default=derived, lo_open=True,
                        unit="s")


def _camera_table(table: _Table) -> CameraPlan:
    """``[camera]``: a preset or the five numbers, altitude or GSD, overlaps, hold."""
    source = table.source
    table.check_keys(_CAMERA_KEYS)
    preset: str | None = None
    if "preset" in table.data:
        for key in (*_CAMERA_NUMBERS, "name"):
            if key in table.data:
                raise InputError(source, table.field(key),
                                 "give camera.preset or the camera's numbers, not both")
        preset, cam = _preset(source, table.field("preset"), table.get("preset"))
    else:
        hint = ("give preset = '" + "', '".join(PRESETS) + "', or all of "
                + ", ".join(_CAMERA_NUMBERS))
        values = [table.get(key, hint=hint) for key in _CAMERA_NUMBERS]
        name = table.get("name", "custom camera")
        if not isinstance(name, str) or not name.strip():
            raise InputError(source, table.field("name"),
                             f"expected a non-empty string, got {_show(name)}")
        cam = _camera_numbers(source, tuple(table.field(k) for k in _CAMERA_NUMBERS), values,
                              name)

    def optional(key: str) -> tuple[str, float | None]:
        value = table.data.get(key)
        return table.field(key), None if value is None else _number(source, table.field(key),
                                                                    value)

    return _camera_mission_plan(source, _CameraInput(
        camera=cam, preset=preset, altitude=optional("altitude_m"), gsd=optional("gsd_cm"),
        front=(table.field("front_overlap_pct"),
               table.get("front_overlap_pct", DEFAULT_FRONT_OVERLAP_PCT)),
        side=(table.field("side_overlap_pct"),
              table.get("side_overlap_pct", DEFAULT_SIDE_OVERLAP_PCT)),
        hold_s=table.number("hold_s", 0.0, _MAX_HOLD_S, default=DEFAULT_HOLD_S, unit="s")))


# --------------------------------------------------------------------------- flags form


def _flag_number(field: str, value: object, lo: float, hi: float, *, lo_open: bool = False,
                 unit: str = "") -> float:
    return _in_range(COMMAND_LINE, field, _number(COMMAND_LINE, field, value), lo, hi,
                     lo_open=lo_open, unit=unit)


def _flag_camera(spec: object, *, altitude_m: float | None, gsd_cm: float | None,
                 front_pct: float | None, side_pct: float | None,
                 hold_s: float | None) -> CameraPlan:
    """``--camera PRESET`` or ``--camera custom:...`` with its altitude or GSD flags."""
    preset: str | None = None
    if isinstance(spec, str) and spec.startswith("custom:"):
        cam = _custom_camera(COMMAND_LINE, "--camera", spec)
    else:
        preset, cam = _preset(COMMAND_LINE, "--camera", spec)
    return _camera_mission_plan(COMMAND_LINE, _CameraInput(
        camera=cam, preset=preset,
        altitude=("--camera-altitude-m", None if altitude_m is None else
                  _number(COMMAND_LINE, "--camera-altitude-m", altitude_m)),
        gsd=("--gsd-cm", None if gsd_cm is None else _number(COMMAND_LINE, "--gsd-cm", gsd_cm)),
        front=("--front-overlap", DEFAULT_FRONT_OVERLAP_PCT if front_pct is None else front_pct),
        side=("--side-overlap", DEFAULT_SIDE_OVERLAP_PCT if side_pct is None else side_pct),
        hold_s=DEFAULT_HOLD_S if hold_s is None else
        _flag_number("--hold-s", hold_s, 0.0, _MAX_HOLD_S, unit="s")))


def mission_from_geojson(area_path: Path, *, uavs: int, footprint: str | None = None,
                         pois: str, seed: int = 0, speed_mps: float = 10.0,
                         endurance_s: float = 1200.0, altitude_m: float | None = None,
                         allocation: str = "makespan",
                         method: str = "lbfgs", max_iterations: int = 1000,
                         tolerance_m: float = 0.1, reserve_fraction: float = 0.2,
                         base_lat_lon: tuple[float, float] | None = None,
                         ga: str = "enhanced", population: int | None = None,
                         generations: int | None = None, time_budget_s: float | None = None,
                         clearance_m: float = 10.0, camera: str | None = None,
                         gsd_cm: float | None = None, camera_altitude_m: float | None = None,
                         front_overlap_pct: float | None = None,
                         side_overlap_pct: float | None = None,
                         hold_s: float | None = None) -> Mission:
    """The flags form: a GeoJSON area file plus command-line values -> a Mission.

    Builds ``uavs`` identical UAVs with ids 1..N. The ENU origin is the base:
    ``base_lat_lon`` (``--base``) or the GeoJSON ``base`` feature (exactly one of them).
    Flag problems raise InputError(``"command line"``, ``"--flag"``, ...); file problems
    name ``area_path``. ``pois`` is a count or ``"auto"``. ``ga`` .. ``clearance_m`` are
    the ``[routing]`` settings (``--ga``, ``--population``, ``--generations``,
    ``--time-budget``, ``--clearance-m``); None leaves a setting to the solver.

    The footprint is ``footprint`` (``--footprint``) or derived from ``camera``
    (``--camera PRESET`` or ``custom:W_MM,H_MM,F_MM,W_PX,H_PX``, exactly one of them) at
    ``camera_altitude_m`` or for ``gsd_cm`` (exactly one), with ``front_overlap_pct`` /
    ``side_overlap_pct`` (None: the defaults) and ``hold_s``. With a camera every UAV flies
    at its altitude; ``altitude_m`` (None: 50 m without a camera) must then be None.
    """
    n_uavs = _integer(COMMAND_LINE, "--uavs", uavs, 1)
    camera_plan_: CameraPlan | None = None
    if camera is None:
        for flag, value in (("--gsd-cm", gsd_cm), ("--camera-altitude-m", camera_altitude_m),
                            ("--front-overlap", front_overlap_pct),
                            ("--side-overlap", side_overlap_pct), ("--hold-s", hold_s)):
            if value is not None:
                raise InputError(COMMAND_LINE, flag, "needs a camera: add --camera PRESET")
        if footprint is None:
            raise InputError(COMMAND_LINE, "--footprint",
                             "missing: the sensor footprint, e.g. --footprint circle:150, "
                             "or a camera, --camera PRESET")
        fp = _footprint(COMMAND_LINE, "--footprint", footprint)
        altitude = _flag_number("--altitude-m",
                                _DEFAULT_ALTITUDE_M if altitude_m is None else altitude_m,
                                0.0, MAX_ALTITUDE_M, lo_open=True, unit="m")
    else:
        if footprint is not None:
            raise InputError(COMMAND_LINE, "--camera",
                             "give --camera or --footprint, not both: with a camera the "
                             "footprint is derived from it")
        if altitude_m is not None:
            raise InputError(COMMAND_LINE, "--altitude-m",
                             "with --camera every UAV flies at the camera altitude: give "
                             "--camera-altitude-m or --gsd-cm instead")
        camera_plan_ = _flag_camera(camera, altitude_m=camera_altitude_m, gsd_cm=gsd_cm,
                                    front_pct=front_overlap_pct, side_pct=side_overlap_pct,
                                    hold_s=hold_s)
        fp = camera_plan_.footprint
        altitude = camera_plan_.altitude_m
    n_pois = _pois(COMMAND_LINE, "--pois", pois)
    seed = _integer(COMMAND_LINE, "--seed", seed, 0)
    speed = _flag_number("--speed-mps", speed_mps, 0.0, MAX_SPEED_MPS, lo_open=True, unit="m/s")
    endurance = _flag_number("--endurance-s", endurance_s, 0.0, _MAX_ENDURANCE_S, lo_open=True,
                             unit="s")
    mode = cast(AllocationMode, _choice(COMMAND_LINE, "--allocation", allocation, _MODES))
    mesh_method = cast(MeshMethod, _choice(COMMAND_LINE, "--method", method, _METHODS))
    iterations = _integer(COMMAND_LINE, "--max-iterations", max_iterations, 1, 100_000)
    tolerance = _flag_number("--tolerance-m", tolerance_m, 0.0, 1000.0, lo_open=True, unit="m")
    reserve = _flag_number("--reserve-fraction", reserve_fraction, 0.0, 0.9)
    routing = RoutingSettings(
        ga=cast(GaKind, _choice(COMMAND_LINE, "--ga", ga, _GAS)),
        population=None if population is None else
        _integer(COMMAND_LINE, "--population", population, *_POPULATION),
        generations=None if generations is None else
        _integer(COMMAND_LINE, "--generations", generations, *_GENERATIONS),
        time_budget_s=None if time_budget_s is None else
        _flag_number("--time-budget", time_budget_s, 0.0, _MAX_TIME_BUDGET_S, lo_open=True,
                     unit="s"),
        clearance_m=_flag_number("--clearance-m", clearance_m, 0.0, _MAX_CLEARANCE_M,
                                 unit="m"))
    _pois_vs_fleet(COMMAND_LINE, "--pois", n_pois, n_uavs)

    source = str(area_path)
    raw = _read_geojson_raw(area_path)
    if base_lat_lon is not None:
        if not isinstance(base_lat_lon, tuple | list) or len(base_lat_lon) != 2:
            raise InputError(COMMAND_LINE, "--base",
                             f"expected LAT,LON, got {_show(base_lat_lon)}")
        lat = _flag_number("--base", base_lat_lon[0], -90.0, 90.0, unit="deg (latitude)")
        lon = _flag_number("--base", base_lat_lon[1], -180.0, 180.0, unit="deg (longitude)")
        if raw.base is not None:
            raise InputError(COMMAND_LINE, "--base",
                             f"{source} already has a base ({raw.base[1]}): give the base "
                             "in one place only")
        frame = EnuFrame(origin_lat_deg=lat, origin_lon_deg=lon)
    elif raw.base is not None:
        frame = _default_origin(raw)
    else:
        raise InputError(COMMAND_LINE, "--base", f"no base: give --base LAT,LON or add a Point "
                                                 f"feature with role 'base' to {source}")
    geo = _convert_geojson(raw, frame)
    if geo.base_m is not None and geo.base_field is not None:
        base_m, base_source, base_field = geo.base_m, source, geo.base_field
    else:
        base_m, base_source, base_field = (0.0, 0.0), COMMAND_LINE, "--base"
    coords = _Coords(source, "wgs84", frame)
    zones = [(z, source, fld) for z, (_, fld, _) in zip(geo.no_fly, raw.no_fly, strict=True)]
    _region_checks(geo.area, zones, base_m=base_m, base_source=base_source,
                   base_field=base_field, where=coords.where)

    fleet = tuple(UavSpec(id=i, speed_mps=speed, endurance_s=endurance, altitude_m=altitude)
                  for i in range(1, n_uavs + 1))
    return Mission(
        name=area_path.stem, source=source, frame=frame, area=geo.area, no_fly=geo.no_fly,
        base_m=base_m, footprint=fp,
        mesh=MeshSettings(pois=n_pois, method=mesh_method, max_iterations=iterations,
                          tolerance_m=tolerance),
        allocation=AllocationSettings(mode=mode, reserve_fraction=reserve),
        fleet=fleet, seed=seed, routing=routing, camera=camera_plan_)
