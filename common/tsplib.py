"""Reading TSP instances (TSPLIB ``EUC_2D`` files, JSON point lists) and writing ``.tour`` files.

A TSPLIB file's node 1 (index 0 here) is the base; a JSON file is a list of ``[x, y]``
points whose first is the base. TSPLIB distances are rounded to the nearest integer
(``nint``, TSPLIB's convention for EUC_2D); JSON distances are plain Euclidean metres.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .errors import InputError

__all__ = ["TspInstance", "read_instance", "write_tour"]

FloatArray = NDArray[np.float64]

_SUPPORTED_TYPES = ("EUC_2D",)


@dataclass(frozen=True)
class TspInstance:
    """points: (n, 2) coordinates; rounded: TSPLIB nint distances; name for outputs."""

    name: str
    points: FloatArray
    rounded: bool

    def distances(self) -> FloatArray:
        """(n, n) distance matrix in the instance's convention."""
        diff = self.points[:, None, :] - self.points[None, :, :]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        return np.floor(dist + 0.5) if self.rounded else dist


def read_instance(path: Path) -> TspInstance:
    """Read a ``.tsp`` (TSPLIB) or ``.json`` instance; raises InputError naming the problem."""
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(source, "file", f"cannot read: {exc}") from None
    if path.suffix.lower() == ".json":
        return _read_json(source, path.stem, text)
    return _read_tsplib(source, path.stem, text)


def _checked(source: str, field: str, points: FloatArray) -> FloatArray:
    if points.shape[0] < 2:
        raise InputError(source, field, f"{points.shape[0]} node(s): a tour needs at least 2")
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise InputError(source, f"{field}[{i}]",
                         f"coordinate ({points[i, 0]}, {points[i, 1]}) is not a finite number")
    return points


def _read_json(source: str, name: str, text: str) -> TspInstance:
    try:
        doc = json.loads(text)
    except ValueError as exc:  # JSONDecodeError, or an integer past 4300 digits
        raise InputError(source, "syntax", f"not valid JSON: {exc}") from None
    except RecursionError:
        raise InputError(source, "syntax", "not valid JSON: nested too deeply") from None
    if not isinstance(doc, list):
        raise InputError(source, "points", "expected a JSON list of [x, y] points")
    rows = []
    for i, p in enumerate(doc):
        ok = (isinstance(p, list) and len(p) == 2
              and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p))
        if not ok:
            raise InputError(source, f"points[{i}]", f"expected [x, y] numbers, got {p!r}")
        try:
            rows.append([float(p[0]), float(p[1])])
        except OverflowError:
            raise InputError(source, f"points[{i}]", "coordinate is not a finite number") \
                from None
    pts = np.asarray(rows, dtype=float).reshape(-1, 2)
    return TspInstance(name, _checked(source, "points", pts), rounded=False)


def _read_tsplib(source: str, name: str, text: str) -> TspInstance:
    header: dict[str, str] = {}
    coords: list[tuple[int, float, float]] = []
    in_coords = False
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line == "EOF":
            break
        if in_coords:
            parts = line.split()
            if len(parts) != 3:
                if ":" in line or parts[0].isalpha():
                    in_coords = False  # another section starts
                    continue
                raise InputError(source, f"NODE_COORD_SECTION line {line_no}",
                                 f"expected 'index x y', got {line!r}")
            try:
                coords.append((int(parts[0]), float(parts[1]), float(parts[2])))
            except ValueError:
                raise InputError(source, f"NODE_COORD_SECTION line {line_no}",
                                 f"malformed node {line!r}") from None
            continue
        if line.startswith("NODE_COORD_SECTION"):
            in_coords = True
            continue
        key, sep, value = line.partition(":")
        if sep:
            header[key.strip().upper()] = value.strip()
        elif line.endswith("_SECTION"):
            in_coords = False  # e.g. EDGE_WEIGHT_SECTION: the type check below reports it
    kind = header.get("EDGE_WEIGHT_TYPE")
    if kind is None:
        raise InputError(source, "EDGE_WEIGHT_TYPE", "missing")
    if kind not in _SUPPORTED_TYPES:
        raise InputError(source, "EDGE_WEIGHT_TYPE",
                         f"{kind!r} is not supported: only EUC_2D (planar coordinates)")
    problem = (header.get("TYPE", "TSP").split() or [""])[0]
    if problem != "TSP":
        raise InputError(source, "TYPE", f"{problem!r} is not supported: only TSP")
    if not coords:
        raise InputError(source, "NODE_COORD_SECTION", "missing or empty")
    dimension = header.get("DIMENSION")
    if dimension is not None and dimension.isascii() and dimension.isdigit() \
            and dimension.lstrip("0") != str(len(coords)):  # no int(): 4300-digit limit
        raise InputError(source, "DIMENSION",
                         f"says {dimension} but NODE_COORD_SECTION has {len(coords)} nodes")
    coords.sort(key=lambda c: c[0])
    pts = np.array([[x, y] for _, x, y in coords], dtype=float)
    return TspInstance(header.get("NAME", name), _checked(source, "NODE_COORD_SECTION", pts),
                       rounded=True)


def write_tour(path: Path, name: str, order: NDArray[np.integer], length: float) -> None:
    """Write a TSPLIB ``.tour`` file (1-based node numbers, terminated by -1 and EOF)."""
    if not math.isfinite(length):
        raise ValueError("tour length is not finite")
    lines = [f"NAME : {name}.tour", f"COMMENT : length {length:g}", "TYPE : TOUR",
             f"DIMENSION : {len(order)}", "TOUR_SECTION",
             *(str(int(i) + 1) for i in order), "-1", "EOF"]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
