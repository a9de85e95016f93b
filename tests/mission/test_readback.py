"""mission.readback: a readback compared by what the mission means. Every normalisation ArduPilot
(measured on ArduCopter SITL 4.7.0-dev) and PX4 apply is accepted; a change that alters the
flight is reported naming the item, the command and the field."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission import protocol as p
from mission.export.waypoints import read_waypoints
from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MissionItem,
    deg_to_e7,
    first_difference,
)
from mission.readback import ardupilot_item, ardupilot_readback, differences

HOME = (-35.363261, 149.165230, 584.0)
LAT, LON = deg_to_e7(HOME[0]), deg_to_e7(HOME[1])
FLEET = Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl" / "fleet-arducopter"


def nav(seq: int, command: int = MAV_CMD_NAV_WAYPOINT, **kw: float | int) -> MissionItem:
    fields: dict[str, float | int] = {"frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "x": LAT + 1000 * seq, "y": LON + 700 * seq, "z": 100.0}
    fields.update(kw)
    return MissionItem(seq=seq, command=command, **fields)  # type: ignore[arg-type]


def do(seq: int, command: int, **kw: float) -> MissionItem:
    return MissionItem(seq=seq, command=command, frame=MAV_FRAME_MISSION, **kw)


def exported() -> list[MissionItem]:
    """Every command the exporter writes, as it writes them (mission.export.items)."""
    return [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=LAT, y=LON, z=584.0),
        nav(1, MAV_CMD_NAV_TAKEOFF),
        nav(2),
        do(3, MAV_CMD_DO_SEND_SCRIPT_MESSAGE, param1=1.0, param2=48.0, param3=12.5),
        do(4, MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=9.63, param3=-1.0),
        nav(5, MAV_CMD_NAV_LOITER_TIME, param1=4.0),
        do(6, MAV_CMD_DO_SET_RELAY, param1=2.0, param2=1.0),
        nav(7, z=100.25),
        nav(8, MAV_CMD_NAV_LAND, z=0.0),
    ]


def test_an_exported_mission_as_arducopter_reads_it_back_means_the_same() -> None:
    sent = exported()
    back = list(ardupilot_readback([p.to_wire(i) for i in sent], home=(-35.0, 149.0, 600.0)))
    assert first_difference([p.to_wire(i) for i in sent], back, compare_home=False) is not None  # not an echo
    assert differences(sent, back) == []


def test_the_arducopter_fleet_missions_read_back_as_arducopter_does_are_accepted() -> None:
    for n in (1, 2, 3):
        sent = read_waypoints(FLEET / f"uav{n}.waypoints")
        assert differences(sent, ardupilot_readback(sent, home=HOME)) == []


@pytest.mark.parametrize(
    ("sent", "back"),
    [
        # commands without a position: ArduPilot's frame 0 and zero x, y, z; PX4 keeps frame 2
        (do(3, MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=5.0), {"frame": MAV_FRAME_GLOBAL}),
        (do(3, MAV_CMD_DO_SEND_SCRIPT_MESSAGE, param1=2.0, x=5, y=6, z=7.0), {"frame": 0, "x": 0, "y": 0, "z": 0.0}),
        (do(3, MAV_CMD_DO_SET_RELAY, param1=1.0, param2=1.0, param3=9.0), {"frame": 0, "param3": 0.0}),  # Empty param3
        (do(3, MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=5.0, param4=1.0), {"frame": 0, "param4": 0.0}),  # Reserved param4
        # a zero loiter radius reads back as ArduPilot's clockwise +1; the Empty param2 is not compared
        (nav(3, MAV_CMD_NAV_LOITER_TIME, param1=4.0), {"param3": 1.0}),
        (nav(3, MAV_CMD_NAV_LOITER_TIME, param1=4.0, param2=1.0), {"param2": 0.0}),
        # no landing yaw (0 or NaN) reads back as ArduPilot's +1
        (nav(3, MAV_CMD_NAV_LAND, z=0.0), {"param4": 1.0}),
        (nav(3, MAV_CMD_NAV_LAND, z=0.0, param4=math.nan), {"param4": 1.0}),
        # a NaN yaw ("no change") reads back 0 from ArduPilot, which stores none; PX4 wraps to [0, 360)
        (nav(3, param4=math.nan), {"param4": 0.0}),
        (nav(3, MAV_CMD_NAV_TAKEOFF, param4=math.nan), {"param4": 0.0}),
        (nav(3, param4=-90.0), {"param4": 270.0}),
        # the _INT frames are the same altitude references (ArduPilot drops _INT, PX4 adds it)
        (nav(3, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT), {"frame": MAV_FRAME_GLOBAL_RELATIVE_ALT}),
        (nav(3), {"frame": MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}),
        (nav(3, frame=MAV_FRAME_GLOBAL, z=700.0), {"frame": mavlink.MAV_FRAME_GLOBAL_INT}),
        # ArduPilot keeps whole centimetres: measured 33.337 -> 33.33, 99.999 -> 99.99
        (nav(3, z=33.337), {"z": 33.32999801635742}),
        (nav(3, z=99.999), {"z": 99.98999786376953}),
        # `current` is the vehicle's to set
        (nav(3), {"current": 1}),
    ],
)
def test_each_normalisation_is_accepted(sent: MissionItem, back: dict[str, float | int]) -> None:
    assert differences([exported()[0], sent.with_seq(1)], [exported()[0], replace(p.to_wire(sent), seq=1, **back)]) == []


def test_item_0_is_the_vehicles_own_home_unless_compare_home() -> None:
    sent = exported()
    back = list(ardupilot_readback(sent, home=(0.0, 0.0, 0.0)))  # ArduPilot before GPS lock
    assert back[0].x == back[0].y == 0 and back[0].z == 0.0
    assert differences(sent, back) == []
    assert differences(sent, back, compare_home=True) == [
        "item 0 (NAV_WAYPOINT): latitude -35.3632610 sent, 0.0000000 read back",
        "item 0 (NAV_WAYPOINT): longitude 149.1652300 sent, 0.0000000 read back",
        "item 0 (NAV_WAYPOINT): altitude 584 m sent, 0 m read back",
    ]
    assert differences(sent, ardupilot_readback(sent, home=HOME), compare_home=True) == []


@pytest.mark.parametrize(
    ("seq", "change", "message"),
    [
        (2, {"x": LAT + 2000 + 1}, "item 2 (NAV_WAYPOINT): latitude -35.3630610 sent, -35.3630609 read back"),
        (2, {"y": LON + 1400 - 5}, "item 2 (NAV_WAYPOINT): longitude 149.1653700 sent, 149.1653695 read back"),
        (7, {"z": 100.22}, "item 7 (NAV_WAYPOINT): altitude 100.25 m sent, 100.22 m read back"),
        (7, {"frame": MAV_FRAME_GLOBAL}, "item 7 (NAV_WAYPOINT): frame GLOBAL_RELATIVE_ALT (3) sent, GLOBAL (0) read back"),
        (4, {"param2": 9.5}, "item 4 (DO_CHANGE_SPEED): speed (param2) 9.63 sent, 9.5 read back"),
        (4, {"param1": 0.0}, "item 4 (DO_CHANGE_SPEED): speed type (param1) 1 sent, 0 read back"),
        (5, {"param1": 3.0}, "item 5 (NAV_LOITER_TIME): hold time (param1) 4 sent, 3 read back"),
        (3, {"param1": 2.0}, "item 3 (DO_SEND_SCRIPT_MESSAGE): sensor id (param1) 1 sent, 2 read back"),
        (3, {"param2": 47.0}, "item 3 (DO_SEND_SCRIPT_MESSAGE): window length (param2) 48 sent, 47 read back"),
        (6, {"param2": 0.0}, "item 6 (DO_SET_RELAY): setting (param2) 1 sent, 0 read back"),
        (8, {"x": LAT}, "item 8 (NAV_LAND): latitude -35.3624610 sent, -35.3632610 read back"),
        (2, {"autocontinue": 0}, "item 2 (NAV_WAYPOINT): autocontinue 1 sent, 0 read back"),
        (2, {"command": MAV_CMD_NAV_LOITER_TIME}, "item 2: command NAV_WAYPOINT (16) sent, NAV_LOITER_TIME (19) read back"),
    ],
)
def test_a_change_to_the_flight_is_reported_naming_item_command_and_field(seq: int, change: dict[str, float | int], message: str) -> None:
    sent = exported()
    back = list(ardupilot_readback(sent, home=HOME))
    back[seq] = replace(back[seq], **change)
    assert differences(sent, back) == [message]


def test_what_arducopter_cannot_store_is_reported_not_hidden() -> None:
    """A hold time of 4.5 s (kept in whole seconds), a sensor id 2.7 (uint16), a yaw or an
    acceptance radius a copter drops: the vehicle would not fly what was asked."""
    sent = [
        exported()[0],
        nav(1, MAV_CMD_NAV_LOITER_TIME, param1=4.5),
        do(2, MAV_CMD_DO_SEND_SCRIPT_MESSAGE, param1=2.7),
        nav(3, param2=3.0, param4=90.0),
        nav(4, MAV_CMD_NAV_LOITER_TIME, param1=4.0, param3=-5.0),
    ]
    assert differences(sent, ardupilot_readback(sent, home=HOME)) == [
        "item 1 (NAV_LOITER_TIME): hold time (param1) 4.5 sent, 4 read back",
        "item 2 (DO_SEND_SCRIPT_MESSAGE): sensor id (param1) 2.7 sent, 2 read back",
        "item 3 (NAV_WAYPOINT): acceptance radius (param2) 3 sent, 0 read back",
        "item 3 (NAV_WAYPOINT): yaw (param4) 90 sent, 0 read back",
        "item 4 (NAV_LOITER_TIME): radius (param3) -5 sent, -1 read back",
    ]


def test_count_and_unknown_commands_are_compared_strictly() -> None:
    sent = exported()
    assert differences(sent, sent[:-1]) == ["item count differs: 9 sent, 8 read back"]
    jump = do(1, mavlink.MAV_CMD_DO_JUMP, param1=2.0, param2=3.0)
    home = exported()[0]
    assert differences([home, jump], [home, p.to_wire(jump)]) == []
    assert differences([home, jump], [home, replace(jump, frame=MAV_FRAME_GLOBAL, param2=1.0)]) == [
        "item 1 (DO_JUMP): frame MISSION (2) sent, GLOBAL (0) read back",
        "item 1 (DO_JUMP): param2 3 sent, 1 read back",
    ]


def test_ardupilot_item_matches_what_arducopter_sitl_read_back() -> None:
    """Items uploaded to ArduCopter SITL 4.7.0-dev and their readback (the SITL test repeats
    this against the binary)."""
    cases = [
        (nav(1, MAV_CMD_NAV_TAKEOFF, param1=3.7, param3=1.0, param4=math.nan), {"param1": 3.0, "param3": 0.0, "param4": 0.0}),
        (nav(1, param1=2.5, param2=3.0, param3=4.0, param4=90.0), {"param1": 2.0, "param2": 0.0, "param3": 0.0, "param4": 0.0}),
        (do(1, MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=9.63, param3=-1.0, param4=5.0, x=7, y=8, z=9.0), {"frame": 0, "param4": 0.0, "x": 0, "y": 0, "z": 0.0}),
        (nav(1, MAV_CMD_NAV_LOITER_TIME, param1=4.5, param2=1.0, param3=-5.0, param4=0.5), {"param1": 4.0, "param2": 0.0, "param3": -1.0, "param4": 1.0}),
        (do(1, MAV_CMD_DO_SET_RELAY, param1=2.6, param2=0.4, param3=5.0), {"frame": 0, "param1": 2.0, "param2": 0.0, "param3": 0.0}),
        (nav(1, MAV_CMD_NAV_LAND, param1=7.0, param2=2.0, param4=-45.0, z=0.0), {"param2": 0.0, "param4": -1.0}),
        (nav(1, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, autocontinue=0), {"frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "autocontinue": 1}),
    ]
    for sent, changed in cases:
        assert ardupilot_item(p.to_wire(sent)) == replace(p.to_wire(sent), **changed)


def test_a_server_keeping_missions_as_ardupilot_does_passes_readback_but_not_an_echo() -> None:
    """MissionServer's `keep` (the mock copter's ArduPilot storage) through both state machines."""
    server = p.MissionServer(system=1, component=1, keep=lambda items: ardupilot_readback(items, home=HOME))
    client = p.MissionClient(target_system=1, target_component=1)
    gcs, vehicle = mavlink.MAVLink(None, srcSystem=255, srcComponent=190), mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def exchange(out: list, now: float) -> None:
        while out:
            nxt = []
            for msg in out:
                msg.pack(gcs)
                for reply in server.receive(msg, now):
                    reply.pack(vehicle)
                    nxt.extend(client.receive(reply, now))
            out = nxt

    sent = exported()
    exchange(client.upload(sent, 0.0), 0.0)
    assert client.error is None and server.mission()[3].frame == MAV_FRAME_GLOBAL
    client = p.MissionClient(target_system=1, target_component=1)
    exchange(client.download(1.0), 1.0)
    back = list(client.result().items)
    assert first_difference([p.to_wire(i) for i in sent], back, compare_home=False) == "item 3: frame 2 sent, 0 read back"
    assert differences(sent, back) == []
