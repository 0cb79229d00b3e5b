"""Coordinate frames: WGS84 <-> local ENU metres, through pyproj (never a flat-earth guess).

Planning happens in a local East-North-Up frame whose origin is a WGS84 point: ``x_m``
east, ``y_m`` north, ``z_m`` up, as defined by PROJ's ``topocentric`` conversion of the
WGS84 ellipsoid. Lat/lon appear only at the edges (input files and exported plans).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import Transformer

__all__ = ["EnuFrame"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EnuFrame:
    """A local ENU frame tangent to the WGS84 ellipsoid at (origin_lat_deg, origin_lon_deg).

    ``origin_alt_m`` is the origin's ellipsoidal height; ENU ``z`` is measured from it.
    """

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float = 0.0
    _transformer: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pipeline = (
            "+proj=pipeline"
            " +step +proj=axisswap +order=2,1"
            " +step +proj=unitconvert +xy_in=deg +xy_out=rad"
            " +step +proj=cart +ellps=WGS84"
            f" +step +proj=topocentric +ellps=WGS84 +lat_0={self.origin_lat_deg!r}"
            f" +lon_0={self.origin_lon_deg!r} +h_0={self.origin_alt_m!r}"
        )
        object.__setattr__(self, "_transformer", Transformer.from_pipeline(pipeline))

    def to_enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike = 0.0
    ) -> FloatArray:
        """WGS84 (deg, deg, ellipsoidal m) -> ENU metres, shape (n, 3)."""
        lat = np.atleast_1d(np.asarray(lat_deg, dtype=float))
        lon = np.atleast_1d(np.asarray(lon_deg, dtype=float))
        alt = np.broadcast_to(np.asarray(alt_m, dtype=float), lat.shape).copy()
        e, n, u = self._transformer.transform(lat, lon, alt)
        return np.column_stack([e, n, u])

    def point_to_enu(self, lat_deg: float, lon_deg: float,
                     alt_m: float = 0.0) -> tuple[float, float, float]:
        """One WGS84 point -> (east, north, up) metres; :meth:`to_enu` without the arrays
        (14x faster: the ground station converts 500 telemetry fixes a second)."""
        e, n, u = self._transformer.transform(float(lat_deg), float(lon_deg), float(alt_m))
        return float(e), float(n), float(u)

    def point_to_geodetic(self, east_m: float, north_m: float,
                          up_m: float = 0.0) -> tuple[float, float, float]:
        """One ENU point (m) -> (lat_deg, lon_deg, alt_m); :meth:`to_geodetic` without
        the arrays (for the 10 Hz telemetry paths)."""
        lat, lon, alt = self._transformer.transform(float(east_m), float(north_m),
                                                    float(up_m), direction="INVERSE")
        return float(lat), float(lon), float(alt)

    def to_geodetic(self, enu_m: ArrayLike) -> FloatArray:
        """ENU metres (n, 2) or (n, 3) -> (n, 3) columns lat_deg, lon_deg, alt_m.

        A 2-column input is taken at ``z = 0`` (on the tangent plane through the origin).
        """
        pts = np.atleast_2d(np.asarray(enu_m, dtype=float))
        up = pts[:, 2] if pts.shape[1] > 2 else np.zeros(pts.shape[0])
        lat, lon, alt = self._transformer.transform(
            pts[:, 0], pts[:, 1], up, direction="INVERSE"
        )
        return np.column_stack([lat, lon, alt])
