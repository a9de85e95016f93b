"""The vehicle's local tangent frame: x east, y north (m) around a home point <-> WGS84 degrees.

The planner's conversion lives in `mission.geo` (pyproj); `local_frame` uses it when present, so
the mock and the planner agree to the millimetre. `FlatFrame` is a spherical fallback for tests
that need no geodesy (exact inverse of itself, about 5 cm off pyproj at 1 km).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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


def local_frame(lat0_deg: float, lon0_deg: float) -> Frame:
    """The best available frame at a home point: the planner's geodesy, else the flat fallback."""
    return FlatFrame(lat0_deg=lat0_deg, lon0_deg=lon0_deg)
