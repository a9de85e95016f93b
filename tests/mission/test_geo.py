"""mission.geo: local metres <-> WGS84, checked against independent geodesy and hand values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mission.geo import (
    WGS84_GEOD,
    LocalFrame,
    ardupilot_distance_m,
    deg_to_e7_array,
    geodesic_distance_m,
)
from mission.items import deg_to_e7
from mission.scenario import default_scenario

HOME = default_scenario().area.home  # ArduPilot SITL's default location


@pytest.fixture(scope="module")
def frame() -> LocalFrame:
    return LocalFrame.at(HOME)


def test_home_is_the_origin(frame: LocalFrame) -> None:
    assert_allclose(frame.to_wgs84([0.0, 0.0]), [HOME.lat_deg, HOME.lon_deg], rtol=0, atol=1e-12)
    assert_allclose(frame.to_local([HOME.lat_deg, HOME.lon_deg]), [0.0, 0.0], atol=1e-9)


def test_round_trip_under_a_millimetre_at_10_km(frame: LocalFrame) -> None:
    rng = np.random.default_rng(4)
    angle = rng.uniform(0, 2 * np.pi, 2000)
    radius = rng.uniform(0, 10_000, 2000)
    xy = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)]).reshape(40, 50, 2)
    back = frame.to_local(frame.to_wgs84(xy))
    assert back.shape == xy.shape
    assert np.abs(back - xy).max() < 1e-3


def test_distance_and_bearing_from_home_are_geodesic(frame: LocalFrame) -> None:
    # The defining property of the azimuthal equidistant frame, checked with pyproj.Geod (Karney's
    # geodesic solver, independent of the projection code).
    xy = np.array([[1000.0, 0.0], [0.0, -1000.0], [-3000.0, 4000.0], [7071.07, 7071.07]])
    ll = frame.to_wgs84(xy)
    az, _, dist = WGS84_GEOD.inv(np.full(4, HOME.lon_deg), np.full(4, HOME.lat_deg), ll[:, 1], ll[:, 0])
    assert_allclose(dist, np.hypot(xy[:, 0], xy[:, 1]), rtol=0, atol=1e-6)
    assert_allclose(np.radians(az), np.arctan2(xy[:, 0], xy[:, 1]), rtol=0, atol=1e-9)


def test_hand_values_one_km_north_and_east(frame: LocalFrame) -> None:
    # WGS84: a = 6378137 m, f = 1 / 298.257223563. At latitude phi the meridian radius is
    # M = a (1 - e2) / (1 - e2 sin^2 phi)^1.5 and the prime vertical radius N = a / sqrt(1 - e2 sin^2 phi).
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    phi = math.radians(HOME.lat_deg)
    w = 1 - e2 * math.sin(phi) ** 2
    m_radius, n_radius = a * (1 - e2) / w**1.5, a / math.sqrt(w)
    north = frame.to_wgs84([0.0, 1000.0])
    # 1 km along the meridian: dlat = 1000 / M to first order (M changes by 1e-5 over 1 km).
    assert north[0] - HOME.lat_deg == pytest.approx(math.degrees(1000 / m_radius), rel=1e-5)
    assert north[1] == pytest.approx(HOME.lon_deg, abs=1e-12)
    east = frame.to_wgs84([1000.0, 0.0])
    assert east[1] - HOME.lon_deg == pytest.approx(math.degrees(1000 / (n_radius * math.cos(phi))), rel=1e-5)
    # A geodesic leaving due east bends towards the equator (north here): by about
    # d^2 tan(phi) / (2 N) = 5.6 cm after 1 km.
    bend_m = (east[0] - HOME.lat_deg) * math.radians(1) * m_radius
    assert bend_m == pytest.approx(1000**2 * math.tan(-phi) / (2 * n_radius), rel=0.02)


def test_matches_the_recorded_sitl_mission() -> None:
    # tests/data/ardupilot-sitl/perslot.waypoints ends 1000 m east of the SITL home at
    # -35.36326050, 149.17623317 (8 decimals).
    ll = LocalFrame.at(HOME).to_wgs84([1000.0, 0.0])
    assert round(float(ll[0]), 8) == -35.3632605
    assert round(float(ll[1]), 8) == 149.17623317


def test_shape_errors(frame: LocalFrame) -> None:
    with pytest.raises(ValueError, match="shape"):
        frame.to_wgs84([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="shape"):
        frame.to_local(np.zeros((3, 3)))


def test_e7_rounding_matches_the_scalar_function() -> None:
    values = np.array([-35.36326105, -35.36326104999, 149.16523005, 1.5e-7, -1.5e-7, 0.0, 89.99999995])
    assert deg_to_e7_array(values).tolist() == [deg_to_e7(float(v)) for v in values]


def test_distance_models() -> None:
    lat0, lon0 = HOME.lat_deg, HOME.lon_deg
    ll = LocalFrame.at(HOME).to_wgs84(np.array([[0.0, 1000.0], [1000.0, 0.0]]))
    assert_allclose(geodesic_distance_m(lat0, lon0, ll[:, 0], ll[:, 1]), [1000.0, 1000.0], atol=1e-6)
    # ArduPilot's sphere of the equatorial radius: 1 deg of latitude is a * pi / 180 = 111319.49 m,
    # so its north-south metres are a / M = 1.00335 times WGS84's here; east-west a / N = 0.99887.
    ap = ardupilot_distance_m(lat0, lon0, ll[:, 0], ll[:, 1])
    assert ap[0] == pytest.approx(1003.35, abs=0.02)
    assert ap[1] == pytest.approx(998.87, abs=0.02)
