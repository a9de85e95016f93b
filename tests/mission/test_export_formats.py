"""Export files: layout, round trips, malformed-file errors, export_plan's writing."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from export_plans import synthetic_plan

from mission.errors import ExportError, PlanFileError
from mission.export import ALL_FORMATS, export_plan, parse_formats, prepare_export
from mission.export.qgc_plan import parse_qgc_plan, read_qgc_plan
from mission.export.wakeup import read_wakeup_csv
from mission.export.waypoints import format_waypoints, parse_waypoints, read_waypoints, write_waypoints
from mission.items import MAV_CMD_NAV_WAYPOINT, MissionItem, deg_to_e7
from mission.plan import Plan

SITL_DIR = Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl"


@pytest.fixture(scope="module")
def plan() -> Plan:
    return synthetic_plan()


@pytest.fixture(scope="module")
def out_dir(plan: Plan, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export")
    export_plan(plan, out)
    return out


def test_files_written(out_dir: Path) -> None:
    names = sorted(p.name for p in out_dir.iterdir())
    assert names == sorted([f"uav{n}.{ext}" for n in (1, 2, 3) for ext in ("waypoints", "plan", "parm")] + ["plan.geojson", "wakeup.csv", "scripts", "fence.waypoints"])
    assert sorted(p.name for p in (out_dir / "scripts").iterdir()) == ["wsn_wakeup.lua"]  # for the vehicle's scripts/ folder


def test_waypoints_layout(out_dir: Path) -> None:
    lines = (out_dir / "uav1.waypoints").read_text(encoding="utf-8").split("\n")
    assert lines[0] == "QGC WPL 110" and lines[-1] == ""
    number = r"-?\d+"
    row = re.compile(
        rf"^{number}\t[01]\t{number}\t{number}(\t-?\d+\.\d{{8}}){{6}}\t-?\d+\.\d{{6}}\t[01]$"
    )
    for line in lines[1:-1]:
        assert row.match(line), line
    assert lines[1].split("\t")[:4] == ["0", "0", "0", "16"]  # home: seq 0, frame GLOBAL


@pytest.mark.parametrize("name", ["straight", "dense", "perslot", "thinned"])
def test_recorded_sitl_missions_round_trip_byte_for_byte(name: str) -> None:
    # Missions as uploaded to a real ArduCopter: reading and writing them back gives the same
    # text, so our writer's layout is theirs, except lat/lon digits below 1e-7 degree (1 cm),
    # which MAVLink's integer lat/lon (and so our items) cannot carry.
    text = (SITL_DIR / f"{name}.waypoints").read_text(encoding="utf-8")
    lines = text.split("\n")
    for i in range(1, len(lines) - 1):
        f = lines[i].split("\t")
        # (rounded as the reader rounds: deg_to_e7, half away from zero)
        f[8], f[9] = (f"{deg_to_e7(float(v)) / 1e7:.8f}" for v in f[8:10])
        lines[i] = "\t".join(f)
    assert format_waypoints(parse_waypoints(text)) == "\n".join(lines)


def test_waypoints_round_trip_exactly(plan: Plan, tmp_path: Path) -> None:
    for m in prepare_export(plan, "waypoints").missions:
        path = write_waypoints(tmp_path / "m.waypoints", m.items)
        assert read_waypoints(path) == list(m.items)


def test_waypoints_round_trip_of_arbitrary_items(tmp_path: Path) -> None:
    items = [
        MissionItem(seq=0, command=16, frame=0, x=-900000000, y=1800000000, z=-12.5),
        MissionItem(seq=1, command=16, param1=0.12345678, param2=-7.0, param4=float("nan"), x=-1, y=1, z=100.123456),
        MissionItem(seq=2, command=178, frame=2, param2=29.99999993, current=1, autocontinue=0),
    ]
    back = read_waypoints(write_waypoints(tmp_path / "a.waypoints", items))
    assert back[0] == items[0] and back[2] == items[2]
    assert back[1].param1 == 0.12345678 and back[1].x == -1 and back[1].y == 1 and back[1].z == 100.123456
    assert back[1].param4 != back[1].param4  # NaN survives as NaN


@pytest.mark.parametrize(
    ("text", "where", "reason"),
    [
        ("", ":1:", "not a QGC WPL 110 file"),
        ("QGC WPL 100\n", ":1:", "not a QGC WPL 110 file"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\n", ":2:", "11 fields, expected 12"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n\n2\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", ":4:", "seq 2 out of order, expected 1"),
        ("QGC WPL 110\nx\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", ":2:", "seq 'x' is not an integer"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\tfoo\t0\t0\t1\t2\t3\t1\n", ":2:", "param2 'foo' is not a number"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t91\t2\t3\t1\n", ":2:", "latitude 91.0 outside -90..90"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t-181\t3\t1\n", ":2:", "longitude -181.0 outside"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\tnan\t2\t3\t1\n", ":2:", "latitude is 'nan', not a finite number"),
        ("QGC WPL 110\n0\t0\t0\t16\tinf\t0\t0\t0\t1\t2\t3\t1\n", ":2:", "param1 is 'inf'"),
        ("QGC WPL 110\n0\t2\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", ":2:", "current must be 0 or 1"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t7\n", ":2:", "autocontinue must be 0 or 1"),
        ("QGC WPL 110\n0\t0\t999\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", ":2:", "out of range"),
    ],
)
def test_malformed_waypoints_name_line_and_reason(tmp_path: Path, text: str, where: str, reason: str) -> None:
    path = tmp_path / "bad.waypoints"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(PlanFileError) as info:
        read_waypoints(path)
    message = str(info.value)
    assert message.startswith(f"{path}{where} ") and reason in message
    assert "\n" not in message


def test_missing_and_binary_waypoints_files(tmp_path: Path) -> None:
    with pytest.raises(PlanFileError, match="no such mission file"):
        read_waypoints(tmp_path / "none.waypoints")
    (tmp_path / "bin.waypoints").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(PlanFileError, match="cannot read"):
        read_waypoints(tmp_path / "bin.waypoints")


def test_spaces_as_separators_are_accepted() -> None:
    # mavlink.io's own example of the format uses spaces.
    items = parse_waypoints("QGC WPL 110\n0 1 0 16 0.15 0 0 0 8.548 47.376 550 1\n")
    assert (items[0].x, items[0].y, items[0].z, items[0].current) == (85480000, 473760000, 550.0, 1)


def test_qgc_plan_layout_and_round_trip(plan: Plan, out_dir: Path) -> None:
    missions = prepare_export(plan, "plan").missions
    for m in missions:
        doc = json.loads((out_dir / f"uav{m.uav_id}.plan").read_text(encoding="utf-8"))
        assert doc["fileType"] == "Plan" and doc["version"] == 1
        mission = doc["mission"]
        assert mission["version"] == 2 and mission["firmwareType"] == 3 and mission["vehicleType"] == 2
        assert mission["plannedHomePosition"] == [m.items[0].lat_deg, m.items[0].lon_deg, 584.0]
        first_speed = next(it.param2 for it in m.items if it.command == 178)
        assert mission["cruiseSpeed"] == mission["hoverSpeed"] == first_speed
        assert len(mission["items"]) == len(m.items) - 1  # home is plannedHomePosition
        assert [it["doJumpId"] for it in mission["items"]] == list(range(1, len(m.items)))
        assert all(it["type"] == "SimpleItem" and len(it["params"]) == 7 for it in mission["items"])
        assert read_qgc_plan(out_dir / f"uav{m.uav_id}.plan") == list(m.items)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("{", "not JSON"),
        ('{"fileType": "Mission"}', "fileType is 'Mission'"),
        ('{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], "items": [{"type": "ComplexItem"}]}}', "only SimpleItems"),
        ('{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], "items": [{"type": "SimpleItem", "params": [1]}]}}', "1 params"),
        ('{"fileType": "Plan", "mission": {}}', "malformed plan file"),
    ],
)
def test_malformed_qgc_plan(text: str, reason: str) -> None:
    with pytest.raises(PlanFileError, match=re.escape(reason)):
        parse_qgc_plan(text)


def test_geojson(plan: Plan, out_dir: Path) -> None:
    doc = json.loads((out_dir / "plan.geojson").read_text(encoding="utf-8"))
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    kinds: dict[str, list[dict]] = {}
    for f in doc["features"]:
        assert f["type"] == "Feature"
        kinds.setdefault(f["properties"]["kind"], []).append(f)
    n_uav, n_sensor = len(plan.uavs), len(plan.sensors)
    assert len(kinds["planned_path"]) == len(kinds["mission_path"]) == n_uav
    assert len(kinds["sensor"]) == n_sensor and len(kinds["pop"]) == n_sensor * n_uav
    path1 = kinds["planned_path"][0]
    assert path1["geometry"]["type"] == "LineString" and len(path1["geometry"]["coordinates"]) == plan.slots + 1
    # RFC 7946 order is [longitude, latitude]: UAV 1 starts at the SITL home.
    assert path1["geometry"]["coordinates"][0] == [149.16523, -35.363261]
    assert all(f["properties"]["uncertainty_radius_m"] == 10.0 for f in kinds["sensor"])
    pops = {(f["properties"]["sensor"], f["properties"]["uav"]): f["properties"] for f in kinds["pop"]}
    assert pops[(1, 1)]["slot"] == plan.sensors[0].pop.slot  # type: ignore[union-attr]


def test_wakeup_csv(plan: Plan, out_dir: Path) -> None:
    rows = read_wakeup_csv(out_dir / "wakeup.csv")
    windows = plan.wake_windows()
    assert [(r.sensor, r.start_s, r.end_s, r.first_slot, r.last_slot, r.slots) for r in rows] == [
        (w.sensor, w.start_s, w.end_s, w.first_slot, w.last_slot, w.last_slot - w.first_slot + 1) for w in windows
    ]
    uav1 = read_waypoints(out_dir / "uav1.waypoints")
    for r in rows:
        assert uav1[r.command_seq].command == 217 and uav1[r.command_seq].param1 == r.sensor
        assert abs(r.predicted_start_s - r.start_s) <= 0.25
    assert rows[0].lat_deg == pytest.approx(-35.3621794, abs=1e-6)  # sensor 1 at (150, 120) m


def test_malformed_wakeup_csv(tmp_path: Path, out_dir: Path) -> None:
    good = (out_dir / "wakeup.csv").read_text(encoding="utf-8").splitlines()
    bad = tmp_path / "wakeup.csv"
    bad.write_text("\n".join(good[:2] + [good[2].replace(",", ",x", 1)]) + "\n", encoding="utf-8")
    with pytest.raises(PlanFileError, match=r"wakeup\.csv:3: "):
        read_wakeup_csv(bad)
    bad.write_text("sensor,start\n", encoding="utf-8")
    with pytest.raises(PlanFileError, match=r":1: header"):
        read_wakeup_csv(bad)


def test_formats_subset_and_errors(plan: Plan, tmp_path: Path) -> None:
    paths = export_plan(plan, tmp_path / "a", ["csv", "waypoints"])
    assert sorted(p.name for p in paths) == ["uav1.waypoints", "uav2.waypoints", "uav3.waypoints", "wakeup.csv"]
    assert parse_formats("plan, geojson,plan") == ("plan", "geojson")
    assert parse_formats("all") == ALL_FORMATS
    with pytest.raises(ExportError, match="unknown export format 'kml'"):
        export_plan(plan, tmp_path / "b", ["kml"])
    with pytest.raises(ExportError, match="no export format"):
        parse_formats("")
    assert not (tmp_path / "b").exists()


def test_failures_leave_no_files(plan: Plan, tmp_path: Path) -> None:
    # Rendering fails before anything is written.
    with pytest.raises(ExportError):
        export_plan(plan, tmp_path / "c", wakeup_command="buzzer")
    assert not (tmp_path / "c").exists()
    # An unwritable target: one line, no temporary files left behind.
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    with pytest.raises(ExportError, match="cannot write to"):
        export_plan(plan, blocker)
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "uav2.waypoints").mkdir()  # a folder where a file must go
    with pytest.raises(ExportError, match="cannot write to"):
        export_plan(plan, tmp_path / "d")
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["uav1.waypoints", "uav2.waypoints"]
    assert read_waypoints(tmp_path / "d" / "uav1.waypoints")[0].command == MAV_CMD_NAV_WAYPOINT
