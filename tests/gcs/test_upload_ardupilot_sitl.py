"""`gcs upload` with readback against ArduCopter SITL itself (skipped without ARDUCOPTER_SITL
and ARDUCOPTER_DEFAULTS): the missions the `arducopter` preset exports verify on the real
autopilot, and the mock vehicle reads a mission back exactly as ArduCopter does. One SITL for
the module (the `sitl_copter` fixture of tests/gcs/conftest.py)."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from gcs.cli import main
from gcs.sitl import SitlInstance
from gcs.transfer import download, upload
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
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MissionItem,
    deg_to_e7,
)
from mission.protocol import to_wire
from mission.readback import ardupilot_readback, differences

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sitl_support import SITL_HOME, requires_sitl  # noqa: E402

pytestmark = [requires_sitl, pytest.mark.timeout(60)]

#: The arducopter preset's missions as `gcs plan --preset arducopter` wrote them.
FLEET = Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl" / "fleet-arducopter"


def test_gcs_upload_of_the_arducopter_preset_missions_verifies_on_arducopter(sitl_copter: SitlInstance, capsys: pytest.CaptureFixture[str]) -> None:
    for n in (1, 2, 3):
        count = len(read_waypoints(FLEET / f"uav{n}.waypoints"))
        assert main(["upload", str(FLEET), "--only", f"uav{n}", "--connect", sitl_copter.url, "-q"]) == 0
        out, err = capsys.readouterr()
        assert f"uav{n} {sitl_copter.url}: uploaded and verified {count} items" in out, err


def _probe() -> list[MissionItem]:
    """Every command the exporter writes, with values ArduCopter stores its own way."""
    lat, lon = deg_to_e7(SITL_HOME[0]), deg_to_e7(SITL_HOME[1])

    def nav(command: int, **kw: float | int) -> MissionItem:
        fields: dict[str, float | int] = {"x": lat + 150, "y": lon + 230, "z": 100.0}
        fields.update(kw)
        return MissionItem(seq=0, command=command, **fields)  # type: ignore[arg-type]

    def do(command: int, **kw: float | int) -> MissionItem:
        return MissionItem(seq=0, command=command, frame=MAV_FRAME_MISSION, **kw)  # type: ignore[arg-type]

    items = [
        MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=lat, y=lon, z=584.0),
        nav(MAV_CMD_NAV_TAKEOFF, param1=3.7, param3=1.0, param4=math.nan),
        nav(MAV_CMD_NAV_WAYPOINT, param1=2.5, param2=3.0, param3=4.0, param4=90.0),
        nav(MAV_CMD_NAV_WAYPOINT, param4=math.nan, z=33.337, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT),
        do(MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=9.63, param3=-1.0, param4=5.0, x=7, y=8, z=9.0),
        nav(MAV_CMD_NAV_LOITER_TIME, param1=4.0, param2=1.0),
        nav(MAV_CMD_NAV_LOITER_TIME, param1=4.5, param3=-5.0, param4=0.5),
        do(MAV_CMD_DO_SEND_SCRIPT_MESSAGE, param1=2.7, param2=51.0, param3=48.25, param4=0.1),
        do(MAV_CMD_DO_SET_RELAY, param1=2.6, param2=1.0, param3=5.0),
        nav(MAV_CMD_NAV_WAYPOINT, z=99.999, autocontinue=0),
        nav(MAV_CMD_NAV_LAND, param1=7.0, param2=2.0, z=0.0),
        nav(MAV_CMD_NAV_LAND, param4=math.nan, z=0.0),
        nav(MAV_CMD_NAV_LAND, param4=-45.0, z=0.0),
    ]
    return [item.with_seq(i) for i, item in enumerate(items)]


def test_the_mock_reads_back_as_arducopter_does(sitl_copter: SitlInstance) -> None:
    sent = _probe()
    upload(sitl_copter.url, sent, verify=False)
    back = list(download(sitl_copter.url).items)
    # item 0 is the vehicle's own home (0, 0, 0 before GPS lock): not the mock's business here
    mock = [replace(item, current=b.current) for item, b in zip(ardupilot_readback([to_wire(i) for i in sent], home=(0.0, 0.0, 0.0)), back)]
    for mine, theirs in list(zip(mock, back))[1:]:
        assert mine == theirs
    # and the readback check reports exactly what ArduCopter could not keep
    assert differences(sent, back) == differences(sent, mock) != []
