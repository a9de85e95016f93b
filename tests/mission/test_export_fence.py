"""The geofence in every export file: fence.waypoints, the .plan's geoFence, plan.geojson's
polygons, the FENCE_* parameters; read back by our readers, pymavlink/MAVProxy's fence loader and
MAVSDK's .plan import.

The plans are synthetic_plan's (no optimiser) with a scenario that has two no-fly zones away from
its paths (planning does not avoid zones yet, and the export does not need it to)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from export_plans import synthetic_plan
from test_export_interop import mission_raw  # noqa: F401  (the MAVSDK fixture, imported to be shared)

from mission.errors import PlanFileError
from mission.export import ALL_FORMATS, FENCE_FILE, export_plan, parse_formats, prepare_export
from mission.export.fence import (
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION as EXCLUSION,
)
from mission.export.fence import (
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION as INCLUSION,
)
from mission.export.fence import (
    MISSION_TYPE_FENCE,
    SITE_NAME,
    fence_items,
    fence_polygons,
    items_of_polygons,
    polygons_of_items,
)
from mission.export.geojson import exterior_ring
from mission.export.params import PARAM_TYPES, fence_params, parse_parm
from mission.export.qgc_plan import parse_qgc_fence, parse_qgc_plan, qgc_plan_dict, read_qgc_fence, read_qgc_plan
from mission.export.waypoints import read_waypoints
from mission.geo import WGS84_GEOD, LocalFrame
from mission.items import MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL, MissionItem, deg_to_e7, first_difference
from mission.plan import Plan
from mission.scenario import Scenario

# Given clockwise (x east, y north): the fence must turn it counter-clockwise.
QUARRY_CW_M = [[420.0, -200.0], [480.0, -200.0], [480.0, -260.0], [420.0, -260.0]]
QUARRY_CCW_M = [[420.0, -260.0], [480.0, -260.0], [480.0, -200.0], [420.0, -200.0]]  # the same, from its SW corner
TOWER_M = [[580.0, 240.0], [640.0, 240.0], [640.0, 300.0], [580.0, 300.0]]
SITE_M = [[-150.0, -300.0], [1150.0, -300.0], [1150.0, 330.0], [-150.0, 330.0]]


def _zoned(scenario: Scenario, **area: object) -> Scenario:
    zones = [
        {"name": "quarry", "vertices_m": QUARRY_CW_M, "margin_m": 10.0},
        {"name": "tower", "vertices_m": TOWER_M},  # margin: area.fence_margin_m
    ]
    return scenario.with_values(area={"boundary_m": SITE_M, "nofly": zones, **area})


@pytest.fixture(scope="module")
def plan() -> Plan:
    base = synthetic_plan()
    return replace(base, scenario=_zoned(base.scenario))


@pytest.fixture(scope="module")
def out_dir(plan: Plan, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fence")
    export_plan(plan, out)
    return out


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _lat_lon_e7(scenario: Scenario, xy_m: list[list[float]]) -> list[tuple[int, int]]:
    ll = LocalFrame.at(scenario.area.home).to_wgs84(np.array(xy_m))
    return [(deg_to_e7(float(lat)), deg_to_e7(float(lon))) for lat, lon in ll]


# --- the items ------------------------------------------------------------------------------


def test_items_are_the_site_then_each_zone_at_its_corners(plan: Plan) -> None:
    items = fence_items(plan.scenario)
    assert [it.seq for it in items] == list(range(12))
    assert [it.command for it in items] == [INCLUSION] * 4 + [EXCLUSION] * 8
    assert all(it.param1 == 4.0 and it.frame == MAV_FRAME_GLOBAL and it.mission_type == MISSION_TYPE_FENCE for it in items)
    assert all(it.z == 0.0 for it in items)
    got = [(it.x, it.y) for it in items]
    assert got[:4] == _lat_lon_e7(plan.scenario, SITE_M)
    assert got[4:8] == _lat_lon_e7(plan.scenario, QUARRY_CCW_M)  # the clockwise input, turned
    assert got[8:] == _lat_lon_e7(plan.scenario, TOWER_M)


def test_the_quarry_vertices_are_where_the_metres_say(plan: Plan) -> None:
    # Independent of the projection: WGS84 geodesics between the items' vertices.
    home = plan.scenario.area.home
    q = [it for it in fence_items(plan.scenario) if it.command == EXCLUSION][:4]
    lat = np.array([it.lat_deg for it in q])
    lon = np.array([it.lon_deg for it in q])
    az, _, dist = WGS84_GEOD.inv(np.full(4, home.lon_deg), np.full(4, home.lat_deg), lon, lat)
    corners = np.array(QUARRY_CCW_M)
    np.testing.assert_allclose(dist, np.hypot(corners[:, 0], corners[:, 1]), atol=0.02)  # 1e-7 deg is 1.1 cm
    np.testing.assert_allclose(np.radians(az), np.arctan2(corners[:, 0], corners[:, 1]), atol=1e-4)
    _, _, sides = WGS84_GEOD.inv(lon, lat, np.roll(lon, -1), np.roll(lat, -1))
    np.testing.assert_allclose(sides, [60.0, 60.0, 60.0, 60.0], atol=0.02)


def test_polygons_name_their_first_item_and_come_back_from_the_items(plan: Plan) -> None:
    polys = fence_polygons(plan.scenario)
    assert [(p.name, p.inclusion, p.first_item) for p in polys] == [(SITE_NAME, True, 0), ("quarry", False, 4), ("tower", False, 8)]
    back = polygons_of_items(fence_items(plan.scenario))
    assert [inc for inc, _ in back] == [True, False, False]  # two zones of 4 told apart by the count alone
    for p, (_, ll) in zip(polys, back):
        np.testing.assert_allclose(ll, p.latlon_deg, atol=0.6e-7)
    assert items_of_polygons(back) == fence_items(plan.scenario)


def test_a_polygon_of_two_vertices_is_refused() -> None:
    with pytest.raises(ValueError, match="fence polygon 1 has 2 vertices"):
        items_of_polygons([(True, [[0, 0], [0, 1], [1, 1]]), (False, [[0, 0], [1, 0]])])


# --- fence.waypoints -------------------------------------------------------------------------


def test_fence_is_a_default_format_written_once(out_dir: Path) -> None:
    assert "fence" in ALL_FORMATS and parse_formats("all") == ALL_FORMATS
    assert sorted(p.name for p in out_dir.iterdir() if "fence" in p.name) == [FENCE_FILE]  # one for every UAV


def test_fence_waypoints_round_trip(plan: Plan, out_dir: Path) -> None:
    text = (out_dir / FENCE_FILE).read_text(encoding="utf-8")
    assert text.startswith("QGC WPL 110\n0\t0\t0\t5001\t4.00000000\t")  # seq 0 is the first vertex, not a home
    read = read_waypoints(out_dir / FENCE_FILE)
    # the file has no mission type column: compare every field it carries
    assert first_difference(list(fence_items(plan.scenario)), read) is None
    assert [inc for inc, _ in polygons_of_items(read)] == [True, False, False]


def test_only_the_fence_format(plan: Plan, tmp_path: Path) -> None:
    paths = export_plan(plan, tmp_path, "fence")
    assert [p.name for p in paths] == [FENCE_FILE]


# MAVProxy's `fence load` is MissionItemProtocol_Fence.load; its polygons are grouped by MAVProxy's
# own FenceModule.polygons_of_type (which prints when a polygon is short or miscounted). Run in a
# child process: the loader wants MAVLINK20 set before pymavlink's mavutil is imported.
_MAVPROXY_LOAD = """
import json, sys, types
from pymavlink import mavutil, mavwp
from MAVProxy.modules.mavproxy_fence import FenceModule
loader = mavwp.MissionItemProtocol_Fence(target_system=1, target_component=1)
count = loader.load(sys.argv[1])
module = types.SimpleNamespace(wploader=loader)
def polygons(cmd):
    return [[[w.x, w.y] for w in poly] for poly in FenceModule.polygons_of_type(module, cmd)]
print(json.dumps({
    "count": count,
    "types": sorted({w.mission_type for w in loader.wpoints}),
    "inclusion": polygons(mavutil.mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION),
    "exclusion": polygons(mavutil.mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION),
}))
"""


def test_mavproxy_fence_loader_reads_fence_waypoints(plan: Plan, out_dir: Path) -> None:
    pytest.importorskip("MAVProxy")
    run = subprocess.run(
        [sys.executable, "-c", _MAVPROXY_LOAD, str(out_dir / FENCE_FILE)],
        capture_output=True, text=True, timeout=120, env={**os.environ, "MAVLINK20": "1"}, check=False,
    )
    assert run.returncode == 0, run.stderr
    lines = run.stdout.strip().splitlines()
    assert len(lines) == 1, run.stdout  # nothing printed about short or bad polygons
    got = json.loads(lines[0])
    assert got["count"] == 12 and got["types"] == [MISSION_TYPE_FENCE]
    ours = polygons_of_items(fence_items(plan.scenario))
    want_inc = [ll for inc, ll in ours if inc]
    want_exc = [ll for inc, ll in ours if not inc]
    assert [len(p) for p in got["inclusion"]] == [4] and [len(p) for p in got["exclusion"]] == [4, 4]
    for theirs, mine in zip(got["inclusion"] + got["exclusion"], want_inc + want_exc):
        assert [[deg_to_e7(lat), deg_to_e7(lon)] for lat, lon in theirs] == [[deg_to_e7(lat), deg_to_e7(lon)] for lat, lon in mine]


# --- the .plan geoFence ----------------------------------------------------------------------


def test_plan_geofence_json_shape(plan: Plan, out_dir: Path) -> None:
    items = fence_items(plan.scenario)
    for n in (1, 2, 3):
        doc = json.loads((out_dir / f"uav{n}.plan").read_text(encoding="utf-8"))
        fence = doc["geoFence"]
        assert sorted(fence) == ["circles", "polygons", "version"] and fence["version"] == 2 and fence["circles"] == []
        assert [(p["inclusion"], p["version"], len(p["polygon"])) for p in fence["polygons"]] == [(True, 1, 4), (False, 1, 4), (False, 1, 4)]
        vertices = [v for p in fence["polygons"] for v in p["polygon"]]
        assert vertices == [[it.x / 1e7, it.y / 1e7] for it in items]  # [lat, lon], exactly the items' 1e-7 degrees
        assert doc["rallyPoints"] == {"points": [], "version": 2}


def test_plan_geofence_round_trip_and_the_mission_still_reads(plan: Plan, out_dir: Path) -> None:
    missions = prepare_export(plan, "plan").missions
    for m in missions:
        path = out_dir / f"uav{m.uav_id}.plan"
        fence = read_qgc_fence(path)
        assert fence == fence_items(plan.scenario)  # mission_type FENCE included
        assert read_qgc_plan(path) == list(m.items)


def test_a_plan_without_geofence_has_no_fence() -> None:
    doc = qgc_plan_dict([MissionItem(seq=0, command=16, frame=0, x=1, y=2, z=3.0)])
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert parse_qgc_fence(json.dumps(doc)) == ()
    del doc["geoFence"]
    assert parse_qgc_fence(json.dumps(doc)) == ()
    assert len(parse_qgc_plan(json.dumps(doc))) == 1


@pytest.mark.parametrize(
    ("fence", "reason"),
    [
        ({"version": 1, "polygons": []}, "geoFence.version is 1, expected 2"),
        ({"version": 2, "circles": [{"inclusion": True, "circle": {"center": [1, 2], "radius": 5}, "version": 1}]}, "geoFence.circles[0]: circular"),
        ({"version": 2, "polygons": [{"polygon": [[0, 0], [0, 1], [1, 1]], "version": 1}]}, "geoFence.polygons[0]: inclusion must be true or false"),
        ({"version": 2, "polygons": [{"inclusion": False, "polygon": [[0, 0], [0, 1]], "version": 1}]}, "polygons[0]: polygon needs at least 3"),
        ({"version": 2, "polygons": [{"inclusion": True, "polygon": [[0, 0], [0, 1], [91, 1]], "version": 1}]}, "outside latitude"),
        ({"version": 2, "polygons": [{"inclusion": True, "polygon": [[0, 0, 5], [0, 1], [1, 1]], "version": 1}]}, "malformed geoFence"),
    ],
)
def test_malformed_geofence_names_where(fence: dict, reason: str) -> None:
    text = json.dumps({"fileType": "Plan", "version": 1, "geoFence": fence})
    with pytest.raises(PlanFileError) as info:
        parse_qgc_fence(text, source="x.plan")
    assert str(info.value).startswith("x.plan: ") and reason in str(info.value) and "\n" not in str(info.value)


def test_mavsdk_imports_the_fence_and_the_mission(plan: Plan, out_dir: Path, mission_raw: object) -> None:  # noqa: F811
    items = fence_items(plan.scenario)
    m = prepare_export(plan, "plan").missions[0]
    data = mission_raw.import_qgroundcontrol_mission(str(out_dir / "uav1.plan"))  # type: ignore[attr-defined]
    fence = list(data.geofence_items)
    assert [(f.command, f.frame, f.mission_type, f.param1) for f in fence] == [(it.command, it.frame, MISSION_TYPE_FENCE, it.param1) for it in items]
    assert [(f.x, f.y) for f in fence] == [(it.x, it.y) for it in items]  # equal to the 1e-7 degree
    assert list(data.rally_items) == []
    mission = list(data.mission_items)  # item 0: MAVSDK's home from plannedHomePosition
    assert [(i.command, i.x, i.y) for i in mission] == [(it.command, it.x, it.y) for it in m.items]


# --- plan.geojson ----------------------------------------------------------------------------


def test_geojson_site_and_zones(plan: Plan, out_dir: Path) -> None:
    doc = json.loads((out_dir / "plan.geojson").read_text(encoding="utf-8"))
    fences = [f for f in doc["features"] if f["properties"]["kind"] in ("site", "nofly")]
    assert [(f["properties"]["kind"], f["properties"]["name"], f["properties"]["margin_m"]) for f in fences] == [
        ("site", SITE_NAME, 5.0), ("nofly", "quarry", 10.0), ("nofly", "tower", 5.0)
    ]
    by_poly = polygons_of_items(fence_items(plan.scenario))
    for f, (_, latlon) in zip(fences, by_poly):
        geometry = f["geometry"]
        assert geometry["type"] == "Polygon" and len(geometry["coordinates"]) == 1  # an exterior ring, no holes
        ring = np.array(geometry["coordinates"][0])
        assert len(ring) == 5 and (ring[0] == ring[-1]).all()  # closed
        assert _signed_area(ring) > 0  # counter-clockwise in lon/lat: RFC 7946's right-hand rule
        assert ((ring[:, 0] > 149.0) & (ring[:, 1] < -35.0)).all()  # [lon, lat]
        assert sorted(map(tuple, ring[:-1, ::-1].tolist())) == sorted(map(tuple, latlon.tolist()))  # the fence's vertices


def test_exterior_ring_closes_and_turns_a_clockwise_ring() -> None:
    cw = [[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]
    assert exterior_ring(cw) == [[1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0], [1.0, 0.0]]
    ccw_closed = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]]
    assert exterior_ring(ccw_closed) == ccw_closed


# --- uav<N>.parm -----------------------------------------------------------------------------


def test_every_parm_file_enforces_the_fence(plan: Plan, out_dir: Path) -> None:
    for n in (1, 2, 3):
        text = (out_dir / f"uav{n}.parm").read_text(encoding="utf-8")
        values = parse_parm(text)
        assert values["FENCE_ENABLE"] == 1 and values["FENCE_ACTION"] == 4  # Brake or Land, not RTL (1)
        fence_type = int(values["FENCE_TYPE"])
        assert fence_type & 4 and fence_type & 1 and not fence_type & 2  # polygons and ceiling, not the home circle
        assert values["FENCE_MARGIN"] == 5.0  # the tower's margin, the least (the quarry keeps 10)
        # above the flight altitude with room for FENCE_MARGIN's band below the ceiling, within 10-1000 m
        assert plan.scenario.uavs.altitude_m + values["FENCE_MARGIN"] < values["FENCE_ALT_MAX"] <= 1000.0
        assert values["FENCE_ALT_MAX"] == math.ceil(values["FENCE_ALT_MAX"])
        assert "FENCE_TOTAL" not in values  # the vehicle keeps it itself since the FENCE mission type
        for name in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX", "FENCE_MARGIN"):
            assert f"\n# {name}: " in text, name  # each with its reason


def _fence_values(scenario: Scenario, altitude_m: float = 100.0) -> dict[str, float]:
    items = [
        MissionItem(seq=0, command=16, frame=MAV_FRAME_GLOBAL, z=584.0),  # home, AMSL: not a flight altitude
        MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=altitude_m),
        MissionItem(seq=2, command=16, z=altitude_m - 20.0),
    ]
    params = fence_params(scenario, items)
    assert all(p.param_type == PARAM_TYPES[p.name] for p in params)
    return {p.name: p.value for p in params}


def test_fence_margin_follows_the_least_clearance(plan: Plan) -> None:
    base = plan.scenario
    assert _fence_values(base.with_values(area={"nofly": [{"name": "q", "vertices_m": QUARRY_CW_M, "margin_m": 2.5}]}))["FENCE_MARGIN"] == 2.5
    assert _fence_values(base.with_values(area={"fence_margin_m": 0.5, "nofly": []}))["FENCE_MARGIN"] == 1.0  # documented minimum
    assert _fence_values(base.with_values(area={"fence_margin_m": 30.0, "nofly": []}))["FENCE_MARGIN"] == 10.0  # documented maximum


def test_the_ceiling_follows_the_highest_altitude(plan: Plan) -> None:
    low = _fence_values(plan.scenario, altitude_m=40.0)
    high = _fence_values(plan.scenario, altitude_m=400.0)
    assert high["FENCE_ALT_MAX"] - low["FENCE_ALT_MAX"] == 360.0  # the take-off's altitude, not the home's AMSL 584 m
    assert 40.0 + low["FENCE_MARGIN"] < low["FENCE_ALT_MAX"]
    beyond = _fence_values(plan.scenario, altitude_m=995.0)
    assert beyond["FENCE_TYPE"] == 4 and "FENCE_ALT_MAX" not in beyond  # no ceiling past FENCE_ALT_MAX's 1000 m


# --- no zone: the site alone ----------------------------------------------------------------


def test_no_zone_still_exports_the_site_fence(tmp_path: Path) -> None:
    plan = synthetic_plan(slots=40, uavs=1)
    assert plan.scenario.area.nofly == ()
    export_plan(plan, tmp_path)
    read = read_waypoints(tmp_path / FENCE_FILE)
    assert [it.command for it in read] == [INCLUSION] * 4
    assert [(it.x, it.y) for it in read] == _lat_lon_e7(plan.scenario, plan.scenario.site_polygon_m().tolist())
    fence = json.loads((tmp_path / "uav1.plan").read_text(encoding="utf-8"))["geoFence"]
    assert [p["inclusion"] for p in fence["polygons"]] == [True]
    kinds = [f["properties"]["kind"] for f in json.loads((tmp_path / "plan.geojson").read_text(encoding="utf-8"))["features"]]
    assert kinds.count("site") == 1 and "nofly" not in kinds
    values = parse_parm((tmp_path / "uav1.parm").read_text(encoding="utf-8"))
    assert values["FENCE_ENABLE"] == 1 and values["FENCE_MARGIN"] == plan.scenario.area.fence_margin_m
