"""Mission items: wire conversion and the readback comparison."""

from __future__ import annotations

from dataclasses import replace

from mission.items import MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MissionItem, deg_to_e7, first_difference


def _mission() -> list[MissionItem]:
    return [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=deg_to_e7(-35.363261), y=deg_to_e7(149.16523), z=584.0),
        MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, z=100.0),
        MissionItem(seq=2, command=MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(-35.36), y=deg_to_e7(149.17), z=100.0),
    ]


def test_rounding_not_truncation() -> None:
    assert deg_to_e7(149.16523006) == 1491652301
    assert deg_to_e7(-35.36326106) == -353632611
    assert deg_to_e7(1.23456785) == 12345679  # a half rounds away from zero


def test_to_and_from_mission_item_int() -> None:
    for item in _mission():
        assert MissionItem.from_mavlink(item.to_mavlink(1, 1)) == item


def test_readback_names_the_first_difference() -> None:
    sent = _mission()
    got = [sent[0], sent[1], replace(sent[2], z=90.0)]
    assert first_difference(sent, got) == "item 2: z 100.0 sent, 90.0 read back"
    assert first_difference(sent, got[:2]) == "item count differs: 3 sent, 2 read back"


def test_home_position_is_the_vehicles_unless_asked() -> None:
    # ArduPilot answers a download with its own home at seq 0.
    sent = _mission()
    got = [replace(sent[0], x=sent[0].x + 50, z=590.0), *sent[1:]]
    assert first_difference(sent, got, compare_home=False) is None
    assert first_difference(sent, got) == f"item 0: x {sent[0].x} sent, {sent[0].x + 50} read back"
    other = [replace(sent[0], command=MAV_CMD_NAV_TAKEOFF), *sent[1:]]
    assert first_difference(sent, other, compare_home=False) is not None
