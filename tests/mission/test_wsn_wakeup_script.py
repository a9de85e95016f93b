"""mission/ardupilot/wsn_wakeup.lua under lupa, on the mock's ArduPilot scripting with no vehicle
around it (sitl_mock.scripting through tests/mission/ardupilot_fake.py): parameters declared,
outputs on at the message and off after the window to the loop period, reports, overlapping and
late windows, the time-keeper's timing marks (id 0) passed over in silence, errors that do not
stop it; and the script on the real export of a plan (with and without timing marks), so that
the exporter's param layout and the script's parsing of it are held to the same schedule
(wakeup.csv). Without vehicle bindings there is no mission clock, so WSN_CLOCK changes nothing
here: every window opens when the mission runs its command."""

from __future__ import annotations

import math
import struct
from pathlib import Path
from dataclasses import replace
from typing import Any

import pytest
from ardupilot_fake import ScriptVehicle
from export_plans import synthetic_plan

from mission.ardupilot import SCRIPT_NAME, SCRIPT_PARAMS, TIMEKEEPER_NAME, TIMEKEEPER_PARAMS, TIMING_MARK_ID, script_text
from mission.export import SCRIPT_PATH, TIMEKEEPER_PATH, export_plan
from mission.export.params import params_for_items, parse_parm
from mission.export.wakeup import read_wakeup_csv
from mission.export.waypoints import read_waypoints
from mission.items import MAV_CMD_DO_SEND_SCRIPT_MESSAGE, MAV_FRAME_MISSION, MissionItem

PERIOD_MS = 50  # the script's loop period


def vehicle(**params: float) -> ScriptVehicle:
    return ScriptVehicle(script_text(), stored={f"WSN_{k}": v for k, v in params.items()}, enabled_relays=[0, 2], servo_functions={94: 8})


def texts(v: ScriptVehicle, prefix: str = "WSN") -> list[tuple[int, int, str]]:
    return [(t["t"], t["severity"], t["text"]) for t in v.texts() if t["text"].startswith(prefix)]


def on_intervals(calls: list[dict[str, Any]], on_key: str = "on", on_value: Any = 1) -> list[tuple[int, int | None]]:
    """(on, off) times of an output from its calls (off None while still on)."""
    out: list[tuple[int, int | None]] = []
    for c in calls:
        on = c[on_key] == on_value
        if on and (not out or out[-1][1] is not None):
            out.append((c["t"], None))
        elif not on and out and out[-1][1] is None:
            out[-1] = (out[-1][0], c["t"])
    return out


def within_a_period(t: int | None, due_ms: float) -> bool:
    return t is not None and due_ms <= t <= due_ms + PERIOD_MS


def test_declares_its_parameters_as_the_exporter_writes_them() -> None:
    v = vehicle()
    assert v.lua.eval("_VERSION") in ("Lua 5.3", "Lua 5.4")  # ArduPilot's is 5.3
    assert v.declared() == [(73, "WSN_", [(p.name, p.default) for p in SCRIPT_PARAMS])]
    assert all(len(p.name) <= 16 for p in SCRIPT_PARAMS)
    # WSN_CLOCK is the newest: appended, so the table indices of the others stay as they were.
    assert (SCRIPT_PARAMS[-1].name, SCRIPT_PARAMS[-1].default) == ("WSN_CLOCK", 1.0)
    wake = MissionItem(seq=3, command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE, frame=MAV_FRAME_MISSION, param1=1.0, param2=5.0, param3=0.0)
    parm = params_for_items(1, [wake], max_accel_mps2=math.inf).values()
    assert parm == {"WPNAV_SPEED": 1000.0, "SCR_ENABLE": 1.0, **{p.name: p.default for p in SCRIPT_PARAMS}}
    assert "SCR_ENABLE" not in params_for_items(2, [], max_accel_mps2=math.inf).values()
    # A timing mark needs the time-keeper's parameters, not the wake-up script's; both with both.
    mark = MissionItem(seq=4, command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE, frame=MAV_FRAME_MISSION, param1=float(TIMING_MARK_ID), param2=1.0, param3=1.0)
    marked = params_for_items(2, [mark], max_accel_mps2=math.inf).values()
    assert {k: v for k, v in marked.items() if k.startswith(("WSN_", "WTK_", "SCR_"))} == {
        "SCR_ENABLE": 1.0, **{p.name: p.default for p in TIMEKEEPER_PARAMS}
    }
    both = params_for_items(1, [wake, mark], max_accel_mps2=math.inf).values()
    assert {k for k in both if k.startswith(("WSN_", "WTK_"))} == {p.name for p in SCRIPT_PARAMS + TIMEKEEPER_PARAMS}
    # a value stored on the vehicle wins over the default, as ArduPilot's add_param keeps it
    assert vehicle(OUT_TYPE=1).param("WSN_OUT_TYPE") == 1.0
    v.run_until(1000)
    assert v.runs == list(range(PERIOD_MS, 1001, PERIOD_MS))  # update returns (update, period) every time
    assert texts(v) == [(0, 6, "WSN wake-up script running, output type 0")]


def test_the_time_keeper_declares_its_parameters_beside_the_wake_up_scripts() -> None:
    # Its own table (key 74; the wake-up script has 73), as mission.ardupilot lists them.
    tk = ScriptVehicle(script_text(TIMEKEEPER_NAME), taken_keys=[73])
    tk.run_until(1000)
    assert tk.declared() == [(74, "WTK_", [(p.name, p.default) for p in TIMEKEEPER_PARAMS])]
    assert all(p.name.startswith("WTK_") and len(p.name) <= 16 for p in TIMEKEEPER_PARAMS)
    assert not [t for t in tk.texts() if "error" in t["text"]]


def test_relay_is_on_for_the_window_and_the_wake_up_is_reported() -> None:
    v = vehicle(OUT_TYPE=1, RELAY=2)
    v.run_until(1000)
    v.send(1010, 3, 51.0, 12.5)  # the mission runs the command between two loops
    v.run_until(70_000)
    calls = [c for c in v.relay_calls() if c["t"] > 0]  # at start: off, a known state
    assert v.relay_calls()[0] == {"t": 0, "instance": 2, "on": 0}
    [(on, off)] = on_intervals(calls)
    assert {c["instance"] for c in calls} == {2}
    assert within_a_period(on, 1010) and within_a_period(off, 1010 + 51_000)
    assert texts(v)[1:] == [(on, 6, "WSN wake sensor 3 for 51 s (plan 12.5 s)"), (off, 6, "WSN sensor 3 window end")]
    assert [(n["t"], n["name"], n["value"]) for n in v.named()] == [(on, "WSN_WAKE", 3), (off, "WSN_END", 3)]
    assert [(r["name"], r["labels"], r["fmt"], r["values"]) for r in v.log()] == [
        ("WSNW", "Sensor,Win,Plan,On", "IffB", [3, 51.0, 12.5, 1]),
        ("WSNW", "Sensor,Win,Plan,On", "IffB", [3, 51.0, 12.5, 0]),
    ]


def test_window_is_timed_from_when_the_mission_ran_the_command() -> None:
    # Picked up a loop later than the mission ran it: the window still ends length after time_ms.
    v = vehicle(OUT_TYPE=1, RELAY=0)
    v.send(2000, 1, 3.25, 0.0, time_ms=1960)
    v.run_until(10_000)
    [(on, off)] = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert on == 2000 and within_a_period(off, 1960 + 3250)
    assert texts(v)[1][2] == "WSN wake sensor 1 for 3.2 s (plan 0 s)"


def test_servo_by_function_and_by_channel() -> None:
    v = vehicle(OUT_TYPE=2, SERVO_FN=94, PWM_ON=1800, PWM_OFF=1200)
    v.send(1000, 2, 4.0, 8.0)
    v.run_until(8000)
    assert [(c["fn"], c["pwm"]) for c in v.pwm_calls()] == [(94, 1200), (94, 1800), (94, 1200)]
    [(on, off)] = on_intervals(v.pwm_calls()[1:], "pwm", 1800)
    assert within_a_period(on, 1000) and within_a_period(off, 5000)

    v = vehicle(OUT_TYPE=3, SERVO_CH=9)
    v.send(1000, 2, 2.5, 8.0)
    v.run_until(8000)
    calls = v.chan_calls()
    ons = [c for c in calls if c["pwm"] == 1900]
    assert {c["chan"] for c in calls} == {8}  # SERVO9 is channel 8 (zero-based)
    # refreshed every loop, never for more than 1 s, and never past the window's end
    assert [c["t"] for c in ons] == list(range(1000, 3500, PERIOD_MS))
    assert max(c["timeout"] for c in ons) <= 1000 and max(c["t"] + c["timeout"] for c in ons) == 3500
    offs = [c for c in calls if c["pwm"] == 1100]
    assert offs[0]["t"] == 0 and within_a_period(offs[-1]["t"], 3500)


def test_a_wake_up_before_the_window_ends_keeps_the_output_on_and_each_window_ends_on_time() -> None:
    v = vehicle(OUT_TYPE=1)
    v.send(1000, 3, 5.0, 10.0)
    v.send(4000, 4, 5.0, 13.0)  # a copter ahead of its plan: 3 s into sensor 3's 5 s window
    v.run_until(12_000)
    [(on, off)] = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert within_a_period(on, 1000) and within_a_period(off, 9000)
    got = [(t, text) for t, _, text in texts(v)[1:]]
    assert [text for _, text in got] == ["WSN wake sensor 3 for 5 s (plan 10 s)", "WSN wake sensor 4 for 5 s (plan 13 s)", "WSN sensor 3 window end", "WSN sensor 4 window end"]
    assert within_a_period(got[2][0], 6000) and within_a_period(got[3][0], 9000)


def test_a_late_wake_up_finds_the_output_off_at_the_end_of_the_window_before() -> None:
    v = vehicle(OUT_TYPE=1)
    v.send(1000, 3, 2.0, 10.0)
    v.send(5000, 4, 2.0, 12.0)
    v.run_until(10_000)
    intervals = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert len(intervals) == 2
    (on1, off1), (on2, off2) = intervals
    assert within_a_period(on1, 1000) and within_a_period(off1, 3000) and within_a_period(on2, 5000) and within_a_period(off2, 7000)


def test_windows_end_in_the_order_of_their_ends() -> None:
    v = vehicle(OUT_TYPE=1)
    v.send(1000, 3, 10.0, 0.0)
    v.send(2000, 4, 1.0, 0.0)  # inside sensor 3's window, and over long before it
    v.run_until(12_000)
    ends = [(t, text) for t, _, text in texts(v, "WSN sensor")]
    assert [text for _, text in ends] == ["WSN sensor 4 window end", "WSN sensor 3 window end"]
    assert within_a_period(ends[0][0], 3000) and within_a_period(ends[1][0], 11_000)
    [(on, off)] = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert within_a_period(off, 11_000)


def test_two_messages_in_one_loop_close_the_first_window_in_order() -> None:
    v = vehicle(OUT_TYPE=1)
    v.send(1000, 3, 0.01, 0.0, time_ms=960)  # a 10 ms window, over before the next wake-up
    v.send(1000, 4, 1.0, 0.0, time_ms=990)
    v.run_until(3000)
    assert [text for _, _, text in texts(v)[1:]] == [
        "WSN wake sensor 3 for 0 s (plan 0 s)", "WSN sensor 3 window end", "WSN wake sensor 4 for 1 s (plan 0 s)", "WSN sensor 4 window end",
    ]


def test_bad_messages_and_disabled_are_reported_and_change_nothing() -> None:
    v = vehicle(OUT_TYPE=1)
    v.send(1100, 3, 0.0, 0.0)
    v.send(1200, 3, -2.0, 0.0)
    v.send(1300, 3, math.nan, 0.0)
    v.send(1400, 3, math.inf, 0.0)
    v.run_until(3000)
    assert [(s, text) for _, s, text in texts(v)[1:]] == [(4, "WSN: sensor 3: bad window length")] * 4
    assert [c for c in v.relay_calls() if c["t"] > 0] == []

    v = vehicle(OUT_TYPE=1, ENABLE=0)
    v.send(1000, 3, 5.0, 0.0)
    v.run_until(8000)
    assert texts(v)[1:] == [(1000, 6, "WSN off: ignored wake sensor 3")] and [c for c in v.relay_calls() if c["t"] > 0] == []

    v = vehicle(OUT_TYPE=1)
    v.send(1000, 3, 50.0, 0.0)
    v.run_until(2000)
    v.set_param("WSN_ENABLE", 0)  # switched off mid-window: the window ends now, the relay goes off
    v.run_until(2100)
    [(on, off)] = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert on == 1000 and off == 2050 and texts(v)[-1] == (2050, 6, "WSN sensor 3 window end")


def test_timing_marks_are_passed_over_in_silence() -> None:
    # id 0 is wsn_timekeeper.lua's timing mark (planned arrival, departure, speed), not a sensor:
    # no report, no output, and a window open meanwhile neither ends nor grows.
    v = vehicle(OUT_TYPE=1)
    v.send(1000, TIMING_MARK_ID, 5.0, 7.0, 3.0)
    v.send(2000, 3, 4.0, 2.0)
    v.send(3000, TIMING_MARK_ID, 9.0, 9.0, 0.0)
    v.send(3050, TIMING_MARK_ID, math.nan, -1.0, 0.0)
    v.run_until(10_000)
    assert [(s, text) for _, s, text in texts(v)[1:]] == [(6, "WSN wake sensor 3 for 4 s (plan 2 s)"), (6, "WSN sensor 3 window end")]
    [(on, off)] = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert on == 2000 and within_a_period(off, 6000)
    assert [r["values"][0] for r in v.log()] == [3, 3] and [n["value"] for n in v.named()] == [3, 3]


def test_without_vehicle_bindings_the_clock_changes_nothing() -> None:
    # WSN_CLOCK 1 (the default) opens windows by the mission clock only in AUTO on a vehicle; with
    # no vehicle the script behaves as with the clock off: each window opens when its command runs.
    def run(clock: float) -> tuple[list[tuple[int, int, str]], list[tuple[int, int | None]]]:
        v = vehicle(OUT_TYPE=1, CLOCK=clock)
        v.send(1000, 3, 2.0, 30.0)  # planned for 30 s of mission time, run at 1 s
        v.send(4000, 4, 1.0, 0.5)
        v.run_until(40_000)
        return texts(v), on_intervals([c for c in v.relay_calls() if c["t"] > 0])

    with_clock, without = run(1.0), run(0.0)
    assert with_clock == without
    (on1, off1), (on2, off2) = with_clock[1]
    assert on1 == 1000 and within_a_period(off1, 3000) and on2 == 4000 and within_a_period(off2, 5000)


def test_errors_are_reported_and_the_script_keeps_running() -> None:
    v = vehicle(OUT_TYPE=1, RELAY=2)
    v.fail("relay_on")
    v.send(1000, 3, 20.0, 0.0)
    v.run_until(12_000)  # the relay is retried every loop; the error is said once per 5 s
    errors = [(t, text) for t, s, text in texts(v) if s == 3]
    assert errors == [(1000, "WSN error: relay_on failed (injected)"), (6000, "WSN error: relay_on failed (injected)"), (11000, "WSN error: relay_on failed (injected)")]
    v.fail("relay_on", False)
    v.run_until(12_100)
    [(on, off)] = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert on == 12_050 and off is None
    v.run_until(22_000)
    [(on, off)] = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert within_a_period(off, 21_000)  # still the window's own end

    v = vehicle(OUT_TYPE=1)
    v.fail("mission_receive")
    v.run_until(1000)
    v.fail("mission_receive", False)
    v.send(2000, 5, 1.0, 0.0)
    v.fail("logger")
    v.run_until(4000)
    assert (50, 3, "WSN error: mission_receive failed (injected)") in texts(v)
    assert (2000, 3, "WSN error: logger failed (injected)") in texts(v)
    assert "WSN wake sensor 5 for 1 s (plan 0 s)" in [text for _, _, text in texts(v)]
    [(on, off)] = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert on == 2000 and within_a_period(off, 3000)


def test_without_its_parameter_table_it_reports_wake_ups_with_no_output() -> None:
    v = ScriptVehicle(script_text(), taken_keys=[73], enabled_relays=[0])
    v.send(1000, 2, 3.0, 1.0)
    v.run_until(5000)
    said = [(s, text) for _, s, text in texts(v)]
    assert said[0] == (3, "WSN error: cannot add WSN_ params (key 73 taken?)")
    assert (6, "WSN wake sensor 2 for 3 s (plan 1 s)") in said and (6, "WSN sensor 2 window end") in said
    assert v.relay_calls() == [] and v.declared() == []


# --- the script on a real export ----------------------------------------------------------------


def float32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def script_message(item: MissionItem) -> tuple[int, float, float, float]:
    """What mission_receive() returns for a DO_SEND_SCRIPT_MESSAGE item: AP_Mission keeps param1 as
    a uint16 and params 2-4 as floats (the wire carries float32), the binding returns them in order."""
    assert item.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE
    return int(float32(item.param1)) & 0xFFFF, float32(item.param2), float32(item.param3), float32(item.param4)


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export")
    export_plan(synthetic_plan(), out)
    return out


def test_export_writes_the_script_and_the_parameters_it_needs(exported: Path, tmp_path: Path) -> None:
    assert (exported / SCRIPT_PATH).read_text(encoding="utf-8") == script_text() and SCRIPT_PATH == f"scripts/{SCRIPT_NAME}"
    uav1 = parse_parm((exported / "uav1.parm").read_text())
    assert uav1["SCR_ENABLE"] == 1.0 and {k: v for k, v in uav1.items() if k.startswith("WSN_")} == {p.name: p.default for p in SCRIPT_PARAMS}
    assert not any(k == "SCR_ENABLE" or k.startswith("WSN_") for k in parse_parm((exported / "uav2.parm").read_text()))
    relay = tmp_path / "relay"
    export_plan(synthetic_plan(), relay, wakeup_command="relay")  # no script messages, no script
    assert not (relay / "scripts").exists() and "SCR_ENABLE" not in parse_parm((relay / "uav1.parm").read_text())


def test_script_reads_the_exported_wake_ups_as_wakeup_csv_has_them(exported: Path) -> None:
    items = read_waypoints(exported / "uav1.waypoints")
    wakeups = [i for i in items if i.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE]
    rows = read_wakeup_csv(exported / "wakeup.csv")
    assert len(wakeups) == len(rows) >= 3 and [i.seq for i in wakeups] == [r.command_seq for r in rows]

    v = vehicle(OUT_TYPE=1, RELAY=0)
    t0_ms = 10_000  # the mission start on the vehicle's clock
    for item, row in zip(wakeups, rows):
        v.send(t0_ms + round(row.predicted_start_s * 1000), *script_message(item))
    v.run_until(t0_ms + round(rows[-1].end_s * 1000) + 1000)

    starts = [r for r in v.log() if r["values"][3] == 1]
    # the schedule wakeup.csv gives, read by the script from the items: sensor, length, planned start
    assert [tuple(r["values"][:3]) for r in starts] == [(r.sensor, float32(r.end_s - r.start_s), float32(r.start_s)) for r in rows]
    assert [text for _, _, text in texts(v, "WSN wake sensor")] == [
        f"WSN wake sensor {r.sensor} for {r.end_s - r.start_s:.0f} s (plan {r.start_s:.0f} s)" for r in rows
    ]
    intervals = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert len(intervals) == len(rows)  # the windows of this plan do not overlap
    for (on, off), r in zip(intervals, rows):
        fired = t0_ms + round(r.predicted_start_s * 1000)
        assert within_a_period(on, fired) and within_a_period(off, fired + (r.end_s - r.start_s) * 1000)


@pytest.fixture(scope="module")
def exported_tracked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same plan for the arducopter profile: missions with timing marks for the time-keeper."""
    plan = synthetic_plan()
    scenario = plan.scenario.with_values(uavs={"profile": "arducopter", "max_accel_mps2": 2.5, "max_jerk_mps3": 1.0})
    out = tmp_path_factory.mktemp("export-tracked")
    export_plan(replace(plan, scenario=scenario), out)
    return out


def test_a_tracked_export_writes_both_scripts_and_their_parameters(exported_tracked: Path) -> None:
    assert (exported_tracked / SCRIPT_PATH).read_text(encoding="utf-8") == script_text()
    assert (exported_tracked / TIMEKEEPER_PATH).read_text(encoding="utf-8") == script_text(TIMEKEEPER_NAME)
    wtk = {p.name: p.default for p in TIMEKEEPER_PARAMS}
    uav1 = parse_parm((exported_tracked / "uav1.parm").read_text())
    assert {k: v for k, v in uav1.items() if k.startswith(("WSN_", "WTK_"))} == {**{p.name: p.default for p in SCRIPT_PARAMS}, **wtk}
    for n in (2, 3):  # every UAV keeps time; only UAV 1 wakes sensors
        parm = parse_parm((exported_tracked / f"uav{n}.parm").read_text())
        assert parm["SCR_ENABLE"] == 1.0 and {k: v for k, v in parm.items() if k.startswith(("WSN_", "WTK_"))} == wtk


def test_script_reads_a_tracked_mission_run_item_by_item_as_wakeup_csv_has_it(exported_tracked: Path) -> None:
    # A vehicle that runs every item of the mission (the time-keeper off, WTK_ENABLE 0) sends the
    # wake-up script the timing marks too: only the wake-ups open windows, and nothing is warned.
    items = read_waypoints(exported_tracked / "uav1.waypoints")
    messages = [i for i in items if i.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE]
    wakeups = [i for i in messages if int(i.param1) != TIMING_MARK_ID]
    marks = [i for i in messages if int(i.param1) == TIMING_MARK_ID]
    rows = read_wakeup_csv(exported_tracked / "wakeup.csv")
    assert len(marks) > len(wakeups) == len(rows) >= 3 and [i.seq for i in wakeups] == [r.command_seq for r in rows]

    v = vehicle(OUT_TYPE=1, RELAY=0)
    t0_ms = 10_000
    by_seq = {r.command_seq: r for r in rows}
    for item in messages:  # each when the mission runs it: a mark at its planned arrival
        at_s = by_seq[item.seq].predicted_start_s if item.seq in by_seq else item.param2
        v.send(t0_ms + round(at_s * 1000), *script_message(item))
    v.run_until(t0_ms + round(rows[-1].end_s * 1000) + 1000)

    assert [text for _, _, text in texts(v) if text.startswith("WSN:") or "error" in text] == []
    starts = [r for r in v.log() if r["values"][3] == 1]
    assert [tuple(r["values"][:3]) for r in starts] == [(r.sensor, float32(r.end_s - r.start_s), float32(r.start_s)) for r in rows]
    intervals = on_intervals([c for c in v.relay_calls() if c["t"] > 0])
    assert len(intervals) == len(rows)
    for (on, off), r in zip(intervals, rows):
        fired = t0_ms + round(r.predicted_start_s * 1000)
        assert within_a_period(on, fired) and within_a_period(off, fired + (r.end_s - r.start_s) * 1000)
