"""mission.export.params: the ArduCopter parameters of a mission, against values derived by hand,
the drag model against the SITL traces, and the .parm file round trip."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
from export_plans import synthetic_plan

from mission.errors import PlanFileError
from mission.export import prepare_export
from mission.export.params import (
    DRAG_LINEAR_PER_S,
    DRAG_QUADRATIC_PER_M,
    PARAM_TYPES,
    format_parm,
    lean_for_speed_deg,
    params_for_items,
    parse_parm,
    top_speed_mps,
)
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_MISSION, MissionItem
from mission.scenario import default_scenario

SITL = Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl"
G = 9.80665


def items_at(speeds: dict[int, float], n: int = 10) -> list[MissionItem]:
    """A mission of n items: home, take-off, waypoints, land; DO_CHANGE_SPEED at the seqs given."""
    out = [MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT), MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=100.0)]
    for seq in range(2, n - 1):
        if seq in speeds:
            out.append(MissionItem(seq=seq, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=speeds[seq], param3=-1.0))
        else:
            out.append(MissionItem(seq=seq, command=MAV_CMD_NAV_WAYPOINT, x=seq, y=seq, z=100.0))
    out.append(MissionItem(seq=n - 1, command=MAV_CMD_NAV_LAND))
    return out


# --- the speed <-> lean model -------------------------------------------------------------


def test_drag_model_fitted_by_hand_and_through_both_sitl_points() -> None:
    # g tan(30) = a 10.34 + b 10.34^2 and g tan(45) = a 15.24 + b 15.24^2, by Cramer's rule
    r1, r2 = G * math.tan(math.radians(30)), G * math.tan(math.radians(45))  # 5.6619, 9.80665
    det = 10.34 * 15.24**2 - 15.24 * 10.34**2  # 10.34 * 15.24 * (15.24 - 10.34) = 772.17
    a = (r1 * 15.24**2 - r2 * 10.34**2) / det
    b = (10.34 * r2 - 15.24 * r1) / det
    assert a == pytest.approx(0.3452, abs=1e-4) and b == pytest.approx(0.01957, abs=1e-5)
    assert (DRAG_LINEAR_PER_S, DRAG_QUADRATIC_PER_M) == pytest.approx((a, b), rel=1e-12)
    assert a > 0 and b > 0  # both drags physical
    assert top_speed_mps(30.0) == pytest.approx(10.34, abs=1e-9) and top_speed_mps(45.0) == pytest.approx(15.24, abs=1e-9)
    assert lean_for_speed_deg(10.34) == pytest.approx(30.0, abs=1e-9)
    # The pure quadratic-drag model v ~ sqrt(tan lean) through the 30 degree point misses 45 by 11%:
    # why the model has a linear term.
    sqrt_model_45 = 10.34 / math.sqrt(math.tan(math.radians(30)))
    assert sqrt_model_45 == pytest.approx(13.61, abs=0.01) and abs(sqrt_model_45 / 15.24 - 1) > 0.10
    for lean in (12.0, 30.0, 57.0, 79.0):
        assert lean_for_speed_deg(top_speed_mps(lean)) == pytest.approx(lean, abs=1e-9)


@pytest.mark.parametrize(
    ("trace", "lean_deg"),
    [("straight.default-params", 30.0), ("thinned.default-params", 30.0), ("straight.angle45-accel5", 45.0), ("thinned.angle45-accel5", 45.0)],
)
def test_top_speed_matches_the_sitl_trace(trace: str, lean_deg: float) -> None:
    with (SITL / f"{trace}.csv").open() as fh:
        top = max(float(row["ground_speed_mps"]) for row in csv.DictReader(fh))
    assert top_speed_mps(lean_deg) == pytest.approx(top, rel=0.01)


# --- parameters by hand ----------------------------------------------------------------------


def test_paper_speed_30_mps_warns_naming_the_legs_and_caps_wpnav_speed() -> None:
    paper = default_scenario()
    assert paper.uavs.max_speed_mps == 30.0 and math.isinf(paper.uavs.max_accel_mps2)
    ps = params_for_items(2, items_at({3: 30.0, 5: 12.0, 8: 30.0}), max_accel_mps2=paper.uavs.max_accel_mps2)
    values = ps.values()
    # WPNAV_SPEED: 30 m/s is 3000 cm/s, above the 2000 maximum -> 2000. No WPNAV_ACCEL: no limit.
    # ANGLE_MAX: tan = (0.34518 * 30 + 0.019574 * 900) / 9.80665 = 2.8524 -> 70.68 degrees -> 71.
    assert values == {"WPNAV_SPEED": 2000.0, "ANGLE_MAX": 7100.0}
    assert [w.parameter for w in ps.warnings] == ["WPNAV_SPEED"]
    w = ps.warnings[0]
    assert [(leg.uav_id, leg.seq, leg.speed_mps) for leg in w.legs] == [(2, 3, 30.0), (2, 8, 30.0)]
    assert w.message == "uav2: 2 legs beyond WPNAV_SPEED's maximum of 20 m/s: item 3 at 30.00 m/s, item 8 at 30.00 m/s"
    assert ps.fastest_leg_mps == 30.0


def test_arducopter_preset_at_10_mps_needs_no_more_lean_and_warns_nothing() -> None:
    ac = default_scenario("arducopter")
    assert ac.uavs.max_speed_mps == 10.0 and ac.uavs.max_accel_mps2 == 2.5 and ac.uavs.max_jerk_mps3 == 1.0
    ps = params_for_items(1, items_at({2: 10.0, 4: 6.5}), max_accel_mps2=ac.uavs.max_accel_mps2, max_jerk_mps3=ac.uavs.max_jerk_mps3)
    # 10 m/s needs 28.9 degrees (tan = (3.452 + 1.957) / 9.807 = 0.5516), under the stock 30
    assert lean_for_speed_deg(10.0) == pytest.approx(28.88, abs=0.01)
    assert ps.values() == {"WPNAV_SPEED": 1000.0, "WPNAV_ACCEL": 250.0, "WPNAV_JERK": 1.0}
    assert ps.warnings == ()
    assert {p.name: p.param_type for p in ps.params} == {n: PARAM_TYPES[n] for n in ("WPNAV_SPEED", "WPNAV_ACCEL", "WPNAV_JERK")}


def test_jerk_outside_wpnav_jerk_range_warns_and_is_clamped() -> None:
    ps = params_for_items(1, items_at({2: 8.0}), max_accel_mps2=2.5, max_jerk_mps3=0.5)
    assert ps.values()["WPNAV_JERK"] == 1.0
    assert [w.parameter for w in ps.warnings] == ["WPNAV_JERK"]
    # No jerk limit in the scenario: the copter keeps its own, nothing written.
    assert "WPNAV_JERK" not in params_for_items(1, items_at({2: 8.0}), max_accel_mps2=2.5).values()


def test_lean_beyond_80_degrees_and_acceleration_out_of_range_warn() -> None:
    # 50 m/s needs atan((17.26 + 48.93) / 9.807) = 81.6 degrees: beyond 80, top speed there 45.2 m/s
    ps = params_for_items(1, items_at({2: 50.0, 4: 12.34}), max_accel_mps2=10.0)
    assert lean_for_speed_deg(50.0) == pytest.approx(81.6, abs=0.1)
    assert ps.values() == {"WPNAV_SPEED": 2000.0, "WPNAV_ACCEL": 500.0, "ANGLE_MAX": 8000.0}
    by = {w.parameter: w for w in ps.warnings}
    assert set(by) == {"WPNAV_SPEED", "WPNAV_ACCEL", "ANGLE_MAX"}
    assert [leg.seq for leg in by["ANGLE_MAX"].legs] == [2] and "80 degree maximum (45.2 m/s)" in by["ANGLE_MAX"].message
    assert "0.5-5 m/s^2 (plan: 10 m/s^2)" in by["WPNAV_ACCEL"].message


def test_speed_rounds_up_to_a_whole_cm_per_s_and_lean_to_a_whole_degree() -> None:
    ps = params_for_items(1, items_at({2: 12.341}), max_accel_mps2=math.inf)
    # 1234.1 cm/s -> 1235; 12.341 m/s: tan = (0.34518 * 12.341 + 0.019574 * 152.30) / 9.80665
    # = (4.2599 + 2.9811) / 9.80665 = 0.73838 -> 36.44 degrees -> 37
    assert lean_for_speed_deg(12.341) == pytest.approx(36.44, abs=0.01)
    assert ps.values() == {"WPNAV_SPEED": 1235.0, "ANGLE_MAX": 3700.0}
    assert top_speed_mps(37.0) >= 12.341 > top_speed_mps(36.0)  # rounding up keeps the leg reachable


def test_no_speed_item_gives_the_stock_speed() -> None:
    ps = params_for_items(1, items_at({}), max_accel_mps2=math.inf)
    assert ps.values() == {"WPNAV_SPEED": 1000.0} and ps.warnings == () and ps.fastest_leg_mps is None


# --- the file ----------------------------------------------------------------------------------


def test_export_of_a_fast_plan_writes_parm_files_that_parse_back_with_warnings() -> None:
    export = prepare_export(synthetic_plan())  # the paper scenario: speeds up to 27.7 m/s
    files = dict(export.files)
    assert [p.uav_id for p in export.params] == [1, 2, 3]
    for ps in export.params:
        text = files[f"uav{ps.uav_id}.parm"]
        assert parse_parm(text) == ps.values()
        assert ps.values()["WPNAV_SPEED"] == 2000.0 and 6000.0 <= ps.values()["ANGLE_MAX"] <= 7000.0
        for line in text.splitlines():  # Mission Planner: exactly two fields on a parameter line
            assert line.startswith("#") or len(line.split()) == 2
    assert {w.uav_id for w in export.warnings} == {1, 2, 3}
    # every leg above 20 m/s of every UAV is named
    over = {(m.uav_id, i.seq) for m in export.missions for i in m.items if i.command == MAV_CMD_DO_CHANGE_SPEED and i.param2 > 20.0}
    assert over and {(leg.uav_id, leg.seq) for w in export.warnings for leg in w.legs} == over
    # the warnings exist whatever the formats, but the files only when asked for
    only = prepare_export(synthetic_plan(), "waypoints")
    assert len(only.warnings) == 3 and not any(name.endswith(".parm") for name, _ in only.files)


def test_format_parm_layout() -> None:
    ps = params_for_items(1, items_at({2: 12.341}), max_accel_mps2=2.5)
    lines = format_parm(ps).splitlines()
    assert "WPNAV_SPEED      1235" in lines and "WPNAV_ACCEL      250" in lines and "ANGLE_MAX        3700" in lines
    assert lines[lines.index("ANGLE_MAX        3700") - 1].startswith("# ANGLE_MAX: fastest leg 12.34 m/s needs a 36.4 degree lean")


def test_parse_parm_accepts_mavproxy_syntax_and_names_bad_lines() -> None:
    text = "# header\nWPNAV_SPEED 1500\nangle_max,4500   # lower case, comma, trailing comment\n\nSERIAL1_BAUD 0x39\n"
    assert parse_parm(text) == {"WPNAV_SPEED": 1500.0, "ANGLE_MAX": 4500.0, "SERIAL1_BAUD": 57.0}
    bad = {
        "WPNAV_SPEED 1500 2\n": "f.parm:1: expected NAME VALUE",
        "OK 1\nWPNAV_SPEED fast\n": "f.parm:2: WPNAV_SPEED: 'fast' is not a number",
        "WPNAV_SPEED 1\nWPNAV_SPEED 2\n": "f.parm:2: WPNAV_SPEED is given twice",
        "A_NAME_LONGER_THAN_16 1\n": "f.parm:1: 'A_NAME_LONGER_THAN_16' is not a parameter name",
        "WPNAV_SPEED nan\n": "f.parm:1: WPNAV_SPEED: 'nan' is not a finite number",
    }
    for text, message in bad.items():
        with pytest.raises(PlanFileError, match="^" + message.replace("(", r"\(")):
            parse_parm(text, source="f.parm")
