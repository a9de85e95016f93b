"""Scenarios given in lat/lon, from files, with a site and no-fly zones."""

from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mission.errors import InfeasibleError, ScenarioError
from mission.geo import WGS84_GEOD, LocalFrame
from mission.optimise.collection import check_feasible
from mission.scenario import Home, default_scenario, load_scenario, parse_scenario, scenario_to_toml

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "field"
SITL_HOME = Home(lat_deg=-35.363261, lon_deg=149.165230, alt_m=584.0)


def test_the_field_example_is_in_metres_from_uav1s_launch_point() -> None:
    s = load_scenario(EXAMPLE / "field.toml")
    assert (s.area.home.lat_deg, s.area.home.lon_deg) == (-35.363261, 149.165230)
    assert s.uavs.start_m == (0.0, 0.0)
    # Each sensor's distance from the origin in the frame is its geodesic distance from the
    # launch point (the frame is azimuthal equidistant at it).
    rows = [line.split(",") for line in (EXAMPLE / "sensors.csv").read_text().splitlines()[1:]]
    lat = np.array([float(r[1]) for r in rows])
    lon = np.array([float(r[2]) for r in rows])
    _, _, dist = WGS84_GEOD.inv(np.full(lat.size, 149.165230), np.full(lat.size, -35.363261), lon, lat)
    assert np.linalg.norm(s.sensor_positions_m(), axis=1) == pytest.approx(dist, abs=1e-3)
    assert s.sensor_ids() == ("S1", "S2", "S3", "S4", "S5")
    # the file's empty cells take the [sensors] defaults
    assert s.sensor_radii_m().tolist() == [10.0, 15.0, 10.0, 10.0, 5.0]
    assert s.sensor_min_data_bits().tolist() == [20e6, 20e6, 30e6, 20e6, 20e6]
    assert len(s.nofly_zones()) == 1 and s.nofly_zones()[0].name == "farmhouse" and s.nofly_zones()[0].margin_m == 10.0
    assert len(s.site_polygon_m()) == 8


def test_a_resolved_scenario_needs_none_of_its_files(tmp_path: Path) -> None:
    for f in EXAMPLE.iterdir():
        shutil.copy(f, tmp_path / f.name)
    s = load_scenario(tmp_path / "field.toml")
    text = scenario_to_toml(s)
    for f in ("sensors.csv", "site.geojson", "nofly.geojson"):
        (tmp_path / f).unlink()
    again = parse_scenario(tomllib.loads(text), name=s.name)
    assert again == s


def test_weights_make_the_objective_the_least_share_of_each_requirement() -> None:
    s = default_scenario().with_values(sensors={"min_data_bits_each": [10e6, 20e6, 40e6, 20e6, 0.0]})
    assert s.sensor_weights().tolist() == [0.25, 0.5, 1.0, 0.5, 0.0]
    assert default_scenario().sensor_weights().tolist() == [1.0] * 5
    nothing = default_scenario().with_values(sensors={"min_data_bits": 0.0})
    assert nothing.sensor_weights().tolist() == [1.0] * 5


def test_home_is_the_origin_when_given(tmp_path: Path) -> None:
    data = {
        "area": {"home": {"lat_deg": -35.36, "lon_deg": 149.16, "alt_m": 500.0}},
        "uavs": {"start_deg": [-35.363261, 149.165230]},
        "sensors": {"positions_deg": [[-35.362, 149.167]]},
    }
    s = parse_scenario(data)
    frame = LocalFrame.at(Home(lat_deg=-35.36, lon_deg=149.16, alt_m=500.0))
    assert np.allclose(s.uavs.start_m, frame.to_local(np.array([-35.363261, 149.165230])), atol=1e-6)
    # 3.3 km from home: still inside the inferred site
    assert np.hypot(*s.uavs.start_m) > 300


def _field(tmp_path: Path, **edits: str) -> Path:
    for f in EXAMPLE.iterdir():
        shutil.copy(f, tmp_path / f.name)
    for name, text in edits.items():
        (tmp_path / name.replace("_", ".", 1)).write_text(text)
    return tmp_path / "field.toml"


def _ring(frame: LocalFrame, xy: list[list[float]]) -> list[list[float]]:
    ll = frame.to_wgs84(np.asarray(xy, float))
    pts = [[float(lo), float(la)] for la, lo in ll]
    return pts + [pts[0]]


def _zones(frame: LocalFrame, *rings: list[list[float]]) -> str:
    feats = [{"type": "Feature", "properties": {"name": f"z{k + 1}"}, "geometry": {"type": "Polygon", "coordinates": [_ring(frame, r)]}} for k, r in enumerate(rings)]
    return json.dumps({"type": "FeatureCollection", "features": feats})


FRAME = LocalFrame.at(SITL_HOME)


@pytest.mark.parametrize(
    ("edits", "needle"),
    [
        # a sensor inside a no-fly zone
        ({"nofly_geojson": _zones(FRAME, [[100, 100], [200, 100], [200, 150], [100, 150]])}, "sensor 'S1' at (150.0, 120.0) m is inside no-fly zone 'z1'"),
        # a launch point outside the site
        ({"site_geojson": json.dumps({"type": "Polygon", "coordinates": [_ring(FRAME, [[50, -300], [1120, -300], [1120, 320], [50, 320]])]})}, "the launch point of UAV 1 at (0.0, 0.0) m is outside the site"),
        # a self-intersecting site: vertices 2 and 3 swapped
        ({"site_geojson": json.dumps({"type": "Polygon", "coordinates": [_ring(FRAME, [[-120, -300], [1120, 320], [1120, -300], [-120, 320]])]})}, "edge 1-2 meets edge 3-4"),
        # a CSV without its longitude column
        ({"sensors_csv": "id,lat_deg\nS1,-35.36\n"}, "missing column 'lon_deg'"),
        # a latitude out of range
        ({"sensors_csv": "id,lat_deg,lon_deg\nS1,-95.36,149.16\n"}, "out of range [-90, 90]"),
    ],
)
def test_bad_field_inputs_name_the_file_row_or_vertex(tmp_path: Path, edits: dict[str, str], needle: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        load_scenario(_field(tmp_path, **edits))
    msg = str(exc.value)
    assert needle in msg
    assert "\n" not in msg
    assert str(tmp_path) in msg  # names the scenario (and, for a file's row, the file)


def test_a_zone_that_cuts_the_site_in_two_is_infeasible_and_named(tmp_path: Path) -> None:
    wall = _zones(FRAME, [[600, -400], [650, -400], [650, 400], [600, 400]])
    s = load_scenario(_field(tmp_path, nofly_geojson=wall))
    with pytest.raises(InfeasibleError) as exc:
        check_feasible(s)
    assert "'z1'" in str(exc.value) and "cuts the site in two" in str(exc.value)


def test_geographic_and_metre_keys_conflict_clearly() -> None:
    with pytest.raises(ScenarioError, match="give either start_deg or start_m"):
        parse_scenario({"uavs": {"start_deg": [-35.36, 149.16], "start_m": [0, 0]}})
    with pytest.raises(ScenarioError, match=r"uavs.end_deg: latitude 135 is out of range"):
        parse_scenario({"uavs": {"start_deg": [-35.36, 149.16], "end_deg": [135.0, 149.17]}})
    with pytest.raises(ScenarioError, match="give area.home"):
        parse_scenario({"sensors": {"positions_deg": [[-35.36, 149.16]]}, "uavs": {"start_m": [0, 0]}})


def test_the_inferred_site_boxes_everything_with_its_margin() -> None:
    s = default_scenario()
    box = s.site_polygon_m()
    # sensors span x 150..860 (r 10), y -160..200, the launch/landing points x 0..1000, y -15..15
    assert box.min(axis=0).tolist() == [-100.0, -270.0]
    assert box.max(axis=0).tolist() == [1100.0, 310.0]
