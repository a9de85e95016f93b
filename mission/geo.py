"""Local east/north metres around the scenario's home <-> WGS84 latitude/longitude.

The local frame (docs/design.md, Conventions) is x east, y north in metres with its origin at home. It is
realised as PROJ's ellipsoidal azimuthal equidistant projection centred at home: the distance and
bearing of a point from home are exact geodesic ones (PROJ solves the geodesic with Karney's
algorithm), and the scale error for distances between two points of a 1 km area is about 1e-8,
far below anything a vehicle resolves. The inverse is PROJ's too, so a round trip is limited only
by floating point (nanometres at 10 km).

Shapes: `xy_m` is (..., 2) with [..., 0] east and [..., 1] north; `latlon_deg` is (..., 2) with
[..., 0] latitude and [..., 1] longitude. Every function is vectorised over the leading axes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pyproj
from numpy.typing import ArrayLike

from mission.scenario import Home

#: WGS84, the ellipsoid of GPS and of MAVLink's lat/lon.
WGS84_GEOD = pyproj.Geod(ellps="WGS84")


@lru_cache(maxsize=64)
def _transformer(lat0_deg: float, lon0_deg: float) -> pyproj.Transformer:
    # A pipeline rather than CRS-to-CRS: no datum look-up, no grid files, no ballpark
    # transformation chosen behind our back; exactly one projection, both ways.
    return pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        f"+step +proj=aeqd +lat_0={lat0_deg!r} +lon_0={lon0_deg!r} +ellps=WGS84 +x_0=0 +y_0=0"
    )


@dataclass(frozen=True, kw_only=True)
class LocalFrame:
    """The local tangent frame at a home point: x east, y north, metres."""

    lat0_deg: float
    lon0_deg: float

    @classmethod
    def at(cls, home: Home) -> LocalFrame:
        return cls(lat0_deg=float(home.lat_deg), lon0_deg=float(home.lon_deg))

    def to_wgs84(self, xy_m: ArrayLike) -> np.ndarray:
        """Local metres (..., 2) [east, north] -> (..., 2) [lat_deg, lon_deg]."""
        xy = np.asarray(xy_m, dtype=float)
        if xy.shape[-1:] != (2,):
            raise ValueError(f"xy_m must have shape (..., 2), got {xy.shape}")
        # The pipeline's input is (lon, lat) in degrees, its output (east, north) in metres.
        lon, lat = _transformer(self.lat0_deg, self.lon0_deg).transform(
            xy[..., 0], xy[..., 1], direction=pyproj.enums.TransformDirection.INVERSE
        )
        return np.stack([np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)], axis=-1)

    def to_local(self, latlon_deg: ArrayLike) -> np.ndarray:
        """(..., 2) [lat_deg, lon_deg] -> local metres (..., 2) [east, north]."""
        ll = np.asarray(latlon_deg, dtype=float)
        if ll.shape[-1:] != (2,):
            raise ValueError(f"latlon_deg must have shape (..., 2), got {ll.shape}")
        x, y = _transformer(self.lat0_deg, self.lon0_deg).transform(ll[..., 1], ll[..., 0])
        return np.stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)], axis=-1)


def deg_to_e7_array(deg: ArrayLike) -> np.ndarray:
    """Degrees to MAVLink's 1e-7 degree integers, rounded half away from zero like
    `mission.items.deg_to_e7` (never truncated). Shape preserved, dtype int64."""
    scaled = np.asarray(deg, dtype=float) * 1e7
    return (np.sign(scaled) * np.floor(np.abs(scaled) + 0.5)).astype(np.int64)


def geodesic_distance_m(lat1_deg: ArrayLike, lon1_deg: ArrayLike, lat2_deg: ArrayLike, lon2_deg: ArrayLike) -> np.ndarray:
    """WGS84 geodesic distance between point pairs (vectorised), metres."""
    lat1, lon1, lat2, lon2 = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (lat1_deg, lon1_deg, lat2_deg, lon2_deg))
    )
    _, _, dist = WGS84_GEOD.inv(lon1.ravel(), lat1.ravel(), lon2.ravel(), lat2.ravel())
    return np.asarray(dist, dtype=float).reshape(lat1.shape)


#: ArduPilot's metres per 1e-7 degree of latitude (AP_Math/location.h LOCATION_SCALING_FACTOR):
#: a sphere of radius 6378137 m, the WGS84 equatorial radius.
ARDUPILOT_SCALING_M_PER_E7 = 0.011131884502145034


def ardupilot_distance_m(lat1_deg: ArrayLike, lon1_deg: ArrayLike, lat2_deg: ArrayLike, lon2_deg: ArrayLike) -> np.ndarray:
    """Distance as ArduPilot's `Location::get_distance` computes it: flat-earth on a sphere of the
    equatorial radius, longitude scaled by the cosine of the mean latitude.

    It reads north-south distances about 0.3% longer than WGS84 at mid latitudes, so a vehicle
    that measures legs this way takes that much longer than a geodesic prediction says."""
    lat1, lon1 = np.asarray(lat1_deg, dtype=float), np.asarray(lon1_deg, dtype=float)
    lat2, lon2 = np.asarray(lat2_deg, dtype=float), np.asarray(lon2_deg, dtype=float)
    scale = np.cos(np.radians((lat1 + lat2) / 2.0))
    dlat = (lat2 - lat1) * 1e7 * ARDUPILOT_SCALING_M_PER_E7
    dlon = (lon2 - lon1) * 1e7 * ARDUPILOT_SCALING_M_PER_E7 * scale
    return np.hypot(dlat, dlon)
