"""The arducopter preset flown by three ArduPilot SITL copters running the exported time-keeper
(`gcs replay --vehicle ardupilot-sitl`): the judge of the onboard time-keeping. The criteria are
the ones TDoA and the schedule need, measured from the vehicles' own DataFlash logs: every UAV
within 2 m of its POP at the POP time, range and separation kept at every slot boundary, every
wake-up within 0.5 s, the mean CRLB at the flown POPs within 10% of the plan, the landing begun
within 2 s of the planned end. (Without time-keeping the same kind of plan met its POPs up to
11 s late and lost range by 22 m: tests/gcs/test_replay_sitl.py.)"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs.cli import main
from mission.plan import Plan
from shared_plans import arducopter_preset
from sitl_support import requires_sitl


@requires_sitl
def test_the_arducopter_preset_keeps_the_plans_time_on_three_arducopter_sitl(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    arducopter_preset(tmp_path_factory, tmp_path)
    plan = Plan.load(tmp_path / "plan.json")
    assert (tmp_path / "scripts" / "wsn_timekeeper.lua").is_file()
    main(["replay", str(tmp_path), "--vehicle", "ardupilot-sitl", "--speedup", "10", "--no-plot", "-q"])
    report = json.loads((tmp_path / "replay.json").read_text())
    assert report["flown"]
    by = {(c["name"], c["subject"]): c for c in report["checks"]}
    sc = plan.scenario
    for s in plan.sensors:
        pop = by["timing", f"POP of sensor {s.id}"]
        assert pop["value"] is not None and pop["value"] == 0.0, pop  # within 1 m of it at its time
    for n in range(2, len(plan.uavs) + 1):
        assert by["range", f"uav {n}"]["value"] <= sc.uavs.max_range_m, by["range", f"uav {n}"]
    assert by["separation", "all"]["value"] >= sc.uavs.min_separation_m, by["separation", "all"]
    wakes = [c for c in report["checks"] if c["name"] == "wake-up"]
    assert len(wakes) == len(plan.wake_windows()) and all(c["value"] is not None and c["value"] <= 0.5 for c in wakes), wakes
    crlb = [c for c in report["checks"] if c["name"] == "positioning"]
    flown = sum(c["value"] for c in crlb) / len(crlb)
    planned = sum(s.crlb_m2 for s in plan.sensors if s.crlb_m2 is not None) / len(crlb)
    assert flown <= 1.10 * planned, (flown, planned)
    for n in range(1, len(plan.uavs) + 1):
        track = by["tracking", f"uav {n}"]
        assert "landing began at t = " in track["detail"], track
        began = float(track["detail"].split("landing began at t = ")[1].split(" s")[0])
        assert abs(began - plan.slots * plan.slot_s) <= 2.0, track
        # and never far from the plan: within a few metres at every slot boundary
        assert track["value"] <= 2 * sc.uavs.tracking_margin_m, track
