"""`gcs check`: the fleet flight of tests/data/ardupilot-sitl through its tlogs and its DataFlash
logs reports what happened in it (README figures there, measured independently from trace.csv),
logs that are not this plan's are refused, and the mock's logs of a replay give the replay's
verdict."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from gcs.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_records import FLEET, tlog_frames, with_upload_and_wakeups  # noqa: E402

#: The fleet README's figures (from trace.csv, POP and landing arrivals within 2 m).
README_POP_S = (0.0, 1.7, 6.0, 9.5, 11.3)
README_LATE_S = (19.8, 14.4, 16.7)
README_RANGE_M = 72.4
README_SEPARATION_M = 5.1
README_TOP_SPEED = (10.13, 9.94, 9.99)


@pytest.fixture()
def fleet(tmp_path: Path) -> Path:
    """The plan's folder (plan.json, waypoints, wakeup.csv) and the logs, in a copy we may write."""
    out = tmp_path / "fleet"
    shutil.copytree(FLEET, out, ignore=shutil.ignore_patterns("*.trace.csv"))
    return out


def check(out: Path, *args: str) -> tuple[int, dict]:
    code = main(["check", str(out), "-q", *args])
    report = json.loads((out / "check.json").read_text()) if (out / "check.json").exists() else {}
    return code, report


@pytest.mark.parametrize("kind", ["tlog", "bin"])
def test_the_fleet_flight_reports_what_happened_in_it(fleet: Path, kind: str, capsys) -> None:
    code, report = check(fleet, "--logs", str(fleet), "--kind", kind)
    printed = capsys.readouterr()
    assert code == 1
    by = {(c["name"], c["subject"]): c for c in report["checks"]}
    # POPs: the copters ran late and the lateness grew along the mission. Ours is the time off
    # being within 1 m (Options.match_radius_m), the README's within 2 m: the last metre of an
    # approach at 2-3 m/s adds up to 0.5 s (measured 0.40-0.46 s).
    pops = [by["timing", f"POP of sensor {n}"] for n in range(1, 6)]
    assert pops[0]["pass"] and pops[0]["value"] == 0.0
    assert "up to 0.50 m off their POPs" in by["positioning", "sensor 1"]["detail"]  # POP 1 was 0.5 m off
    for c, readme in zip(pops[1:], README_POP_S[1:]):
        assert not c["pass"] and 0.0 <= c["value"] - readme <= 0.6, c
    # Range and separation at the slot boundaries. The README's are rounded to 0.1 m; its t = 0 is
    # up to one 10 Hz sample after ours, which moves a maximum (or minimum) in time by centimetres.
    assert not by["range", "uav 2"]["pass"] and by["range", "uav 2"]["value"] == pytest.approx(README_RANGE_M, abs=0.1)
    assert not by["separation", "all"]["pass"] and by["separation", "all"]["value"] == pytest.approx(README_SEPARATION_M, abs=0.1)
    # Arrival at the landing point. Within 1 m: the README's within 2 m plus the 0.2-0.4 s the
    # final approach takes over that metre at 1-1.5 m/s. Arrived (ArduCopter's MISSION_ITEM_REACHED
    # of the waypoint over it): once the jerk-limited stop has crawled its last metre, 1.9-2.3 s
    # later at every stop of that flight.
    for u, readme in zip(report["uavs"], README_LATE_S):
        near_late = u["landing_within_radius_s"] - 250.0
        assert 0.0 <= near_late - readme <= 0.6, u
        assert 1.9 <= u["landing_late_s"] - near_late <= 2.4, u
        assert not by["timing", f"uav {u['id']}"]["pass"]
        assert f"{u['landing_late_s']:.2f} s late (within 1 m from t = {u['landing_within_radius_s']:.2f} s)" in by["timing", f"uav {u['id']}"]["detail"]
    # Top speeds as the README measured them (UAV 1 went 0.13 m/s over V_max).
    for n, top in enumerate(README_TOP_SPEED, 1):
        assert by["speed", f"uav {n}"]["value"] == pytest.approx(top, abs=0.01)
    assert not by["speed", "uav 1"]["pass"] and by["speed", "uav 2"]["pass"]
    # No propulsion energy in a real log: the plan's model at the flown speed, said so.
    for n in range(1, 4):
        assert by["energy", f"uav {n}"]["pass"] and "power model at the flown ground speed" in by["energy", f"uav {n}"]["detail"]
    # That flight ran no wake-up script: the mission's commands ran, nothing woke a sensor.
    for c in report["checks"]:
        if c["name"] == "wake-up":
            assert not c["pass"] and c["value"] is None and "wake-up item started at t =" in c["detail"]
    start = "MISSION_START ack" if kind == "tlog" else "switch to AUTO (MODE message)"
    assert {u["mission_start"] for u in report["uavs"]} == {start}
    assert {u["mission_from"] for u in report["uavs"]} == ({"uav1.waypoints", "uav2.waypoints", "uav3.waypoints"} if kind == "tlog" else {"the log"})
    assert "POP of sensor 5" in printed.out and "FAIL" in printed.out
    assert "range (uav 2)" in printed.err and printed.err.count("\n") == 1


def test_tlogs_and_dataflash_logs_give_the_same_verdict(fleet: Path) -> None:
    _, tl = check(fleet, "--logs", str(fleet), "--kind", "tlog")
    _, df = check(fleet, "--logs", str(fleet), "--kind", "bin")
    assert [(c["name"], c["subject"], c["pass"]) for c in tl["checks"]] == [(c["name"], c["subject"], c["pass"]) for c in df["checks"]]


def test_wakeups_reported_by_the_script_are_checked(fleet: Path) -> None:
    # UAV 1's tlog with the script's reports 20 ms after each wake-up command ran: the check
    # measures them (late: the copter was), and the mission comes from the recorded upload.
    with_upload_and_wakeups(fleet / "uav1.tlog")
    code, report = check(fleet, "--log", str(fleet / "uav1.tlog"), "--log", str(fleet / "uav2.tlog"), "--log", f"3={fleet / 'uav3.tlog'}")
    assert code == 1
    wake = [c for c in report["checks"] if c["name"] == "wake-up"]
    assert all(c["value"] is not None for c in wake)
    assert wake[0]["value"] == pytest.approx(2.2, abs=0.1)  # "Mission: 3 Scripting" at 2.18 s
    assert report["uavs"][0]["mission_from"] == "the log"


def test_a_cut_tlog_is_checked_up_to_where_it_ends(fleet: Path) -> None:
    data = (fleet / "uav3.tlog").read_bytes()
    frames = tlog_frames(data)
    start, end = frames[int(len(frames) * 0.8)]
    (fleet / "uav3.tlog").write_bytes(data[: start + 12])
    code, report = check(fleet, "--logs", str(fleet), "--kind", "tlog")
    assert code == 1
    u3 = report["uavs"][2]
    assert u3["ended_at_byte"] == start and 150.0 < u3["ended_at_s"] < 250.0
    timing = next(c for c in report["checks"] if (c["name"], c["subject"]) == ("timing", "uav 3"))
    assert f"the log ends at t = {u3['ended_at_s']:.1f} s" in timing["detail"] and "never reached" in timing["detail"]


def test_a_log_of_another_place_or_of_no_mission_is_refused(fleet: Path, capsys) -> None:
    plan = json.loads((fleet / "plan.json").read_text())
    plan["scenario"]["area"]["home"]["lat_deg"] += 0.01  # the plan 1.1 km further north (a degree of latitude is 110.9 km there)
    moved = fleet / "moved"
    moved.mkdir()
    (moved / "plan.json").write_text(json.dumps(plan))
    for f in fleet.glob("uav*.waypoints"):
        shutil.copy(f, moved)
    assert main(["check", str(moved), "--logs", str(fleet), "--kind", "tlog", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "uav1.tlog: its home is 1109 m from uav 1's launch point (at most 20 m)" in err
    assert not (moved / "check.json").exists()
    # A log cut before its mission started, and one cut just after.
    data = (fleet / "uav2.tlog").read_bytes()
    (fleet / "uav2.tlog").write_bytes(data[: len(data) // 10])
    assert main(["check", str(fleet), "--logs", str(fleet), "--kind", "tlog", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "uav2.tlog: no mission start" in err
    ack = next(k for k, (s, e) in enumerate(tlog_frames(data)) if data[s + 8] == 0xFD and int.from_bytes(data[s + 15 : s + 18], "little") == 77 and int.from_bytes(data[s + 18 : s + 20], "little") == 300)
    (fleet / "uav2.tlog").write_bytes(data[: tlog_frames(data)[ack + 6][1]])
    assert main(["check", str(fleet), "--logs", str(fleet), "--kind", "tlog", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "uav2.tlog: only" in err and "position samples" in err


def test_bad_arguments_are_one_line_and_exit_status_2(fleet: Path, tmp_path: Path, capsys) -> None:
    cases = [
        ([str(tmp_path / "nothing"), "--logs", str(fleet)], "no such plan file"),
        ([str(fleet)], "no logs: give --log"),
        ([str(fleet), "--logs", str(fleet)], "several logs for uav 1 (uav1.BIN, uav1.tlog): pick one kind with --kind"),
        ([str(fleet), "--kind", "tlog"], "--kind picks among the files of --logs"),
        ([str(fleet), "--log", str(fleet / "uav1.tlog")], "no log for uav 2, 3"),
        ([str(fleet), "--log", str(fleet / "plan.json")], "cannot tell which UAV it is"),
        ([str(fleet), "--logs", str(fleet), "--kind", "tlog", "--log", f"7={fleet / 'uav1.tlog'}"], "uav 7 is not in the plan"),
        ([str(fleet), "--logs", str(fleet), "--kind", "tlog", "--log", f"1={fleet / 'plan.json'}"], "plan.json: JSON, but not a flight log"),
        ([str(fleet), "--logs", str(tmp_path / "none")], "no such folder"),
    ]
    for argv, message in cases:
        assert main(["check", *argv, "-q"]) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err and "Traceback" not in err, (argv, err)


def test_the_mocks_logs_of_a_replay_give_the_replays_verdict(tmp_path: Path) -> None:
    # The replay checks its vehicles' logs in memory; gcs check reads the same files as records.
    from mission.export import export_plan
    from replay_plans import gentle_plan  # (tests/gcs, on the path above)

    plan = gentle_plan()
    plan.save(tmp_path / "plan.json")
    export_plan(plan, tmp_path)
    assert main(["replay", str(tmp_path), "--speedup", "100", "-q", "--accel-mps2", "inf", "--no-plot"]) == 0
    replayed = json.loads((tmp_path / "replay.json").read_text())
    code, checked = check(tmp_path, "--logs", str(tmp_path / "replay"), "--kind", "jsonl")  # the mock's logs, not the tlogs beside them
    assert code == 0 and checked["passed"]
    assert {u["source"] for u in checked["uavs"]} == {"sitl-mock"}
    assert [(c["name"], c["subject"], c["pass"]) for c in checked["checks"]] == [(c["name"], c["subject"], c["pass"]) for c in replayed["checks"]]
    for a, b in zip(replayed["checks"], checked["checks"]):
        assert b["value"] == pytest.approx(a["value"], rel=1e-12, abs=1e-12), (a, b)
