"""`gcs replay --vehicle ardupilot-sitl`: the plan flown by ArduPilot's own SITL (three instances,
on ports the OS chose), driven by the same code as `gcs fly`, checked from the recorded tlogs.

The missions are the ones a real fleet of three ArduCopter SITL vehicles flew for the test data
(tests/data/ardupilot-sitl/fleet-arducopter: open-loop waypoint missions, no time-keeping), as
they were exported then; that flight was recorded and checked independently
(tests/gcs/test_cli_check.py). The replay must see what that flight saw: the same lateness at the
POPs, the same range and separation failures."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from gcs.cli import main
from mission.ardupilot import SCRIPT_NAME, script_text
from sitl_support import requires_sitl

FLEET = Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl" / "fleet-arducopter"


@requires_sitl
def test_the_fleet_plan_on_three_arducopter_sitl_fails_as_the_recorded_fleet_did(tmp_path: Path, capsys) -> None:
    for name in ["plan.json", "wakeup.csv"] + [f"uav{n}.{ext}" for n in (1, 2, 3) for ext in ("waypoints", "parm")]:
        shutil.copy(FLEET / name, tmp_path / name)
    # The wake-up script on UAV 1, as an export of the time would have it (the recorded fleet ran none).
    (tmp_path / "scripts").mkdir()
    (tmp_path / "scripts" / SCRIPT_NAME).write_text(script_text())
    with (tmp_path / "uav1.parm").open("a") as f:
        f.write("SCR_ENABLE 1\n")
    code = main(["replay", str(tmp_path), "--vehicle", "ardupilot-sitl", "--speedup", "10", "--no-plot", "-q"])
    out = capsys.readouterr().out
    report = json.loads((tmp_path / "replay.json").read_text())
    by = {(c["name"], c["subject"]): c for c in report["checks"]}
    assert code == 1 and report["flown"] and not report["passed"]
    # The recorded fleet: POP 1 met (0.5 m off), POPs 3-5 missed by 6.5 / 9.9 / 11.7 s, UAV 2
    # 72.4 m from UAV 1, a pair 5.1 m apart. SITL is deterministic but the starts are not: each
    # vehicle takes its own MISSION_START, tens of ms apart, which at --speedup 10 on a loaded
    # machine is up to a second of simulated time between UAVs (a second suite beside this one
    # gave 79 m). So within a few seconds, and the range well over its limit, as recorded.
    assert by["timing", "POP of sensor 1"]["pass"]
    for sensor, recorded in ((3, 6.46), (4, 9.92), (5, 11.72)):
        assert abs(by["timing", f"POP of sensor {sensor}"]["value"] - recorded) < 3.0, by["timing", f"POP of sensor {sensor}"]
    assert 60.0 < by["range", "uav 2"]["value"] < 90.0
    assert by["separation", "all"]["value"] < 8.0
    # The wake-up script ran on UAV 1 (SCR_ENABLE 1 from uav1.parm, scripts/ installed): every
    # window's wake-up was seen in the tlog, late as UAV 1 is late.
    wakes = [c for c in report["checks"] if c["name"] == "wake-up"]
    assert len(wakes) == 5 and all(c["value"] is not None for c in wakes)
    assert [u["port"] for u in report["uavs"]] != [0, 0, 0]
    assert "vehicles on UDP ports" in out
    for n in (1, 2, 3):
        assert (tmp_path / "replay" / f"uav{n}.tlog").stat().st_size > 100_000
