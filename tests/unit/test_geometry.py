"""Frames and footprints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import Geod

from uavcov.common.footprint import parse_footprint
from uavcov.common.geometry import EnuFrame


def test_enu_round_trip_is_sub_millimetre() -> None:
    frame = EnuFrame(48.2, 1.7, 120.0)
    lat = np.array([48.2, 48.21, 48.19])
    lon = np.array([1.7, 1.69, 1.72])
    enu = frame.to_enu(lat, lon, 120.0)
    back = frame.to_geodetic(enu)
    assert np.allclose(back[:, 0], lat, atol=1e-10)
    assert np.allclose(back[:, 1], lon, atol=1e-10)
    assert enu[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)


def test_the_single_point_conversions_agree_with_the_array_ones() -> None:
    frame = EnuFrame(48.2, 1.7, 120.0)
    enu = frame.to_enu([48.21], [1.69], 135.0)[0]
    assert frame.point_to_enu(48.21, 1.69, 135.0) == pytest.approx(tuple(enu), abs=1e-9)
    geo = frame.to_geodetic([[350.0, -120.0, 12.0]])[0]
    assert frame.point_to_geodetic(350.0, -120.0, 12.0) == pytest.approx(tuple(geo),
                                                                        abs=1e-12)


def test_enu_distances_match_the_geodesic() -> None:
    frame = EnuFrame(36.6, 3.0)
    geod = Geod(ellps="WGS84")
    lon2, lat2, _ = geod.fwd(3.0, 36.6, 60.0, 2500.0)  # 2.5 km at azimuth 60 deg
    e, n, _ = frame.to_enu(lat2, lon2)[0]
    assert math.hypot(e, n) == pytest.approx(2500.0, abs=0.01)
    assert math.degrees(math.atan2(e, n)) == pytest.approx(60.0, abs=1e-3)


@pytest.mark.parametrize(("spec", "shape", "dims"), [
    ("circle:150", "circle", (300.0, 300.0)),
    ("square:80", "square", (80.0, 80.0)),
    ("rect:120x60", "rect", (120.0, 60.0)),
    ("RECT:1.5X2", "rect", (1.5, 2.0)),
])
def test_footprints_parse(spec: str, shape: str, dims: tuple[float, float]) -> None:
    fp = parse_footprint(spec)
    assert fp.shape == shape
    assert (fp.length_m, fp.width_m) == dims


@pytest.mark.parametrize("spec", ["hexagon:3", "circle", "circle:-1", "circle:nan", "rect:3",
                                  "square:abc", "rect:0x5"])
def test_bad_footprints_are_rejected_with_the_value(spec: str) -> None:
    with pytest.raises(ValueError, match=r"footprint|shape"):
        parse_footprint(spec)


def test_hexagonal_bound_for_a_circle() -> None:
    fp = parse_footprint("circle:100")
    assert fp.tile_area_m2 == pytest.approx(1.5 * math.sqrt(3) * 100**2)
    assert fp.lower_bound_pois(1e6) == math.ceil(1e6 / fp.tile_area_m2)
