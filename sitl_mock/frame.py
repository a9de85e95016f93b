"""The vehicle's local tangent frame: x east, y north (m) around a home point <-> WGS84 degrees.

The planner's conversion lives in `mission.geo` (pyproj); `local_frame` uses it, so the mock and
the planner agree to the millimetre. `FlatFrame` is a spherical fallback for tests
that need no geodesy (an exact inverse of itself, but metres off pyproj at 1 km: never mix the two).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl_mock.flight import Frame

# WGS84 mean radius; the fallback only needs to be self-consistent.
_R_M = 6_371_008.8


@dataclass(frozen=True, kw_only=True)
class FlatFrame:
    """Equirectangular frame at (lat0_deg, lon0_deg): exact inverse pair, for tests."""

    lat0_deg: float
    lon0_deg: float

    def to_local_m(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        k = math.cos(math.radians(self.lat0_deg))
        return (
            math.radians(lon_deg - self.lon0_deg) * _R_M * k,
            math.radians(lat_deg - self.lat0_deg) * _R_M,
        )

    def to_global_deg(self, x_m: float, y_m: float) -> tuple[float, float]:
        k = math.cos(math.radians(self.lat0_deg))
        return (
            self.lat0_deg + math.degrees(y_m / _R_M),
            self.lon0_deg + math.degrees(x_m / (_R_M * k)),
        )


@dataclass(frozen=True, kw_only=True)
class GeoFrame:
    """`mission.geo.LocalFrame` (PROJ azimuthal equidistant at home) behind the scalar `Frame`."""

    lat0_deg: float
    lon0_deg: float

    def _frame(self):  # type: ignore[no-untyped-def]
        from mission.geo import LocalFrame

        return LocalFrame(lat0_deg=self.lat0_deg, lon0_deg=self.lon0_deg)

    def to_local_m(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        xy = self._frame().to_local([lat_deg, lon_deg])
        return float(xy[0]), float(xy[1])

    def to_global_deg(self, x_m: float, y_m: float) -> tuple[float, float]:
        ll = self._frame().to_wgs84([x_m, y_m])
        return float(ll[0]), float(ll[1])

    def to_local_m_array(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        """Vectorised to_local_m: (K,) latitudes and longitudes -> (K, 2) metres."""
        return self._frame().to_local(np.stack([np.asarray(lat_deg, float), np.asarray(lon_deg, float)], axis=-1)).reshape(-1, 2)


def local_frame(lat0_deg: float, lon0_deg: float) -> Frame:
    """The frame the vehicle flies in: the planner's own geodesy (`mission.geo`), so a waypoint
    the exporter placed at local (x, y) is flown at exactly (x, y)."""
    return GeoFrame(lat0_deg=lat0_deg, lon0_deg=lon0_deg)
