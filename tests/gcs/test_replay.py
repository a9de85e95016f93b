"""`gcs replay` end to end: real vehicle processes, real UDP on loopback (each vehicle on a free
port the OS gives it, so two copies of this suite can run side by side), plans that pass and
hand-edited missions that must fail the named check."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from gcs.cli import main
from mission.export import export_plan
from mission.export.waypoints import read_waypoints, write_waypoints
from mission.geo import LocalFrame
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_WAYPOINT, deg_to_e7
from mission.plan import Plan
from shared_plans import arducopter_preset

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mission"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from export_plans import synthetic_plan  # noqa: E402  (the exporter's hand-built 3-UAV plan, 25 m/s)
from replay_plans import gentle_plan  # noqa: E402  (3 UAVs within a copter's limits)

# The exporter times its legs at constant speed with instantaneous speed changes (its leg model,
# the as-written one), and the paper's plans change speed by up to 30 m/s within one slot.
# Replays that must pass therefore fly the missions as written: no acceleration limit (a finite
# bound, even 1000 m/s^2, costs dv^2 / (2 a v) per speed change). At ArduCopter's 2.5 m/s^2 they
# miss their times (tested below).
AS_WRITTEN_ACCEL = "inf"
SPEEDUP = "100"


def write_dir(tmp: Path, plan: Plan) -> Path:
    plan.save(tmp / "plan.json")
    export_plan(plan, tmp)
    return tmp


def replay(out: Path, *extra: str) -> tuple[int, dict]:
    code = main(["replay", str(out), "--speedup", SPEEDUP, "-q", *extra])
    return code, json.loads((out / "replay.json").read_text())


def failed(report: dict) -> set[tuple[str, str]]:
    return {(c["name"], c["subject"]) for c in report["checks"] if not c["pass"]}


@pytest.fixture(scope="module")
def gentle() -> Plan:
    return gentle_plan()


def test_three_uavs_fly_a_hand_built_plan_and_every_check_passes(tmp_path: Path, gentle: Plan, capsys) -> None:
    out = write_dir(tmp_path, gentle)
    code, report = replay(out, "--accel-mps2", AS_WRITTEN_ACCEL)
    printed = capsys.readouterr().out
    assert code == 0, failed(report)
    assert report["passed"] and report["failed"] == []
    names = {c["name"] for c in report["checks"]}
    assert names == {"timing", "speed", "energy", "range", "separation", "wake-up", "data", "positioning", "fence"}
    by = {(c["name"], c["subject"]): c for c in report["checks"]}
    # what was flown is what was planned, measured: POPs on time, CRLB close to plan, range below 50 m
    assert by["timing", "POP of sensor 2"]["value"] < 0.5
    assert by["positioning", "sensor 2"]["value"] <= gentle.sensors[1].crlb_m2 * 1.02
    assert by["range", "uav 2"]["value"] == pytest.approx(30.0, abs=1.0)
    assert by["separation", "all"]["value"] == pytest.approx(np.hypot(15, 25), abs=1.0)
    assert abs(by["energy", "uav 1"]["value"] - gentle.uavs[0].energy_j) < 0.03 * gentle.uavs[0].energy_j
    assert by["data", "sensor 1"]["value"] == pytest.approx(gentle.sensors[0].data_bits, rel=0.01)
    # The starts go out together: within a quarter of a wall second (starts sent after each
    # vehicle's own upload would be seconds apart). At x100 a process scheduled late shows up in
    # simulated time: 57 ms of wall time, 5.7 s simulated, beside three SITL copters on two cores.
    assert report["start_spread_s"] / report["speedup"] < 0.25
    assert "positioning" in printed and "FAIL" not in printed
    assert (out / "replay.png").stat().st_size > 10_000
    for i in (1, 2, 3):
        assert (out / "replay" / f"uav{i}.jsonl").stat().st_size > 0
        # the link's traffic both ways, as a .tlog any MAVLink tool reads
        tlog = mavutil.mavlink_connection(str(out / "replay" / f"uav{i}.tlog"))
        kinds: set[str] = set()
        while (msg := tlog.recv_match()) is not None:
            kinds.add(msg.get_type())
        tlog.close()
        assert {"GLOBAL_POSITION_INT", "MISSION_ITEM_REACHED", "BATTERY_STATUS", "STATUSTEXT", "COMMAND_ACK", "GPS_RAW_INT", "HOME_POSITION"} <= kinds
        assert {"MISSION_ITEM_INT", "COMMAND_LONG"} <= kinds  # what the GCS sent


def test_the_built_in_scenario_plan_replays_and_passes_every_check(tmp_path: Path) -> None:
    # The plan keeps its auxiliaries tracking_margin_m (2.5 m) inside range and separation; the
    # exported missions put every planned point within 1 m of the vehicle at its planned time
    # (thinning's sync tolerance); flown as written (no acceleration limit) the vehicles keep the
    # missions' times exactly. So every check passes, range and separation included.
    assert main(["plan", "-o", str(tmp_path), "-q"]) == 0  # plans and exports the missions
    plan = Plan.load(tmp_path / "plan.json")
    code, report = replay(tmp_path)  # the plan has no acceleration limit: flown as written
    assert report["accel_mps2"] is None  # none: the speeds step at the waypoints
    names = {c["name"] for c in report["checks"]}
    assert {"timing", "speed", "energy", "wake-up", "data"} <= names
    if len(plan.uavs) > 1:
        assert {"range", "separation", "positioning"} <= names
    assert code == 0 and report["passed"], failed(report)
    sc = plan.scenario.uavs
    for c in report["checks"]:
        if c["name"] == "timing":
            # the exporter's kept points are within 1 m of the plan: 1 m / 30 m/s; POPs exact
            assert c["value"] < (0.005 if c["subject"].startswith("POP") else 0.05), c
        elif c["name"] == "range":
            # within the margin's share for thinning (1 m per UAV), not only under R_max
            assert c["value"] <= sc.max_range_m - sc.tracking_margin_m + 2.0, c
        elif c["name"] == "separation":
            assert c["value"] >= sc.min_separation_m + sc.tracking_margin_m - 2.0, c


def test_at_arducopters_acceleration_the_paper_speeds_miss_their_times(tmp_path: Path, capsys) -> None:
    out = write_dir(tmp_path, synthetic_plan(uavs=1))  # 25 m/s legs with 3 s speed ramps
    code, report = replay(out, "--no-plot", "--accel-mps2", "2.5")  # a stock ArduCopter's WPNAV_ACCEL
    assert code == 1
    bad = failed(report)
    assert ("timing", "uav 1") in bad
    assert "timing (uav 1)" in capsys.readouterr().err


def test_a_45_mps_leg_and_a_lowered_energy_budget_fail_speed_and_energy(tmp_path: Path, gentle: Plan, capsys) -> None:
    out = write_dir(tmp_path, gentle)
    uav1 = read_waypoints(out / "uav1.waypoints")
    k = next(i for i, it in enumerate(uav1) if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param2 > 9)
    uav1[k] = replace(uav1[k], param2=45.0)
    write_waypoints(out / "uav1.waypoints", uav1)
    data = json.loads((out / "plan.json").read_text())
    data["scenario"]["uavs"]["energy_budget_j"] = 0.9 * min(u.energy_j for u in gentle.uavs)
    (out / "plan.json").write_text(json.dumps(data))

    code, report = replay(out, "--accel-mps2", AS_WRITTEN_ACCEL, "--no-plot")
    assert code == 1
    bad = failed(report)
    by = {(c["name"], c["subject"]): c for c in report["checks"]}
    assert ("speed", "uav 1") in bad and by["speed", "uav 1"]["value"] == pytest.approx(45.0, abs=0.01)
    assert ("speed", "uav 2") not in bad and ("speed", "uav 3") not in bad
    assert {("energy", "uav 1"), ("energy", "uav 2"), ("energy", "uav 3")} <= bad
    err = capsys.readouterr().err
    assert "speed (uav 1)" in err and "energy (uav 2)" in err


def test_an_auxiliary_pushed_80_m_away_fails_range(tmp_path: Path, gentle: Plan, capsys) -> None:
    out = write_dir(tmp_path, gentle)
    frame = LocalFrame.at(gentle.scenario.area.home)
    uav2 = read_waypoints(out / "uav2.waypoints")
    nav = [i for i, it in enumerate(uav2) if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) and i > 2]
    for i in nav[len(nav) // 3 : 2 * len(nav) // 3]:  # the middle third, 80 m further north
        x, y = frame.to_local([uav2[i].lat_deg, uav2[i].lon_deg])
        lat, lon = frame.to_wgs84([x, y + 80.0])
        uav2[i] = replace(uav2[i], x=deg_to_e7(lat), y=deg_to_e7(lon))
    write_waypoints(out / "uav2.waypoints", uav2)

    code, report = replay(out, "--accel-mps2", AS_WRITTEN_ACCEL, "--no-plot", "--wait-landing")
    assert code == 1
    for i in (1, 2, 3):  # flown to touchdown: every vehicle landed and disarmed itself
        kinds = [json.loads(line).get("kind") for line in (out / "replay" / f"uav{i}.jsonl").read_text().splitlines()]
        assert kinds.index("landed") < kinds.index("disarmed")
    bad = failed(report)
    by = {(c["name"], c["subject"]): c for c in report["checks"]}
    assert ("range", "uav 2") in bad and by["range", "uav 2"]["value"] > 80.0
    assert ("range", "uav 3") not in bad and ("speed", "uav 1") not in bad
    assert "range (uav 2)" in capsys.readouterr().err


def test_bad_input_is_exit_status_2(tmp_path: Path, capsys) -> None:
    assert main(["replay", str(tmp_path / "nothing")]) == 2
    assert "no such plan file" in capsys.readouterr().err
    plan = synthetic_plan(slots=10, uavs=3)
    plan.save(tmp_path / "plan.json")
    assert main(["replay", str(tmp_path)]) == 2
    assert "uav1.waypoints: no such mission file" in capsys.readouterr().err
    assert main(["replay", str(tmp_path), "--base-port", "65530"]) == 2  # UAV 3 would be on 65550
    assert "--base-port 65530" in capsys.readouterr().err
    assert main(["replay", str(tmp_path), "--speedup", "-3"]) == 2


def test_arducopter_leg_model_always_has_an_acceleration_bound() -> None:
    # A plan without a bound flies as written on the default model; on the arducopter one it
    # flies WPNAV_ACCEL's stock 2.5 m/s^2 (the vehicle refuses an unbounded one).
    from types import SimpleNamespace

    from gcs.replay import ReplayConfig, _accel_mps2

    from mission.profile import PROFILES

    plan = SimpleNamespace(scenario=SimpleNamespace(uavs=SimpleNamespace(max_accel_mps2=float("inf")), vehicle=PROFILES["paper"]))
    assert _accel_mps2(ReplayConfig(), plan) == float("inf")  # type: ignore[arg-type]
    assert _accel_mps2(ReplayConfig(leg_model="arducopter"), plan) == 2.5  # type: ignore[arg-type]
    assert _accel_mps2(ReplayConfig(leg_model="arducopter", accel_mps2=4.0), plan) == 4.0  # type: ignore[arg-type]


def test_the_arducopter_preset_keeps_the_plans_time_on_the_mock(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    # The copter pipeline on the mock: planned with holds at the POPs, exported for the onboard
    # time-keeper (NAV_SCRIPT_TIME, timing marks, wsn_timekeeper.lua in scripts/) and flown by the
    # mock running that script: every check passes. Each UAV is within the plan's tracking margin
    # of its planned position at every slot boundary and within 1 m of its POP at the POP time,
    # wakes on time (0.5 s), keeps range and separation; and the exporter's prediction (the
    # script's target law in Python) matches the flown range to about a metre.
    arducopter_preset(tmp_path_factory, tmp_path)
    plan = Plan.load(tmp_path / "plan.json")
    assert plan.summary["pop_hold_s"] == 2.0 and plan.scenario.vehicle.timekeeping
    assert (tmp_path / "scripts" / "wsn_timekeeper.lua").is_file()
    code, report = replay(tmp_path, "--no-plot")
    by = {(c["name"], c["subject"]): c for c in report["checks"]}
    pops = [c for c in report["checks"] if c["name"] == "timing" and c["subject"].startswith("POP")]
    assert len(pops) == len(plan.sensors)
    for c in pops:
        assert c["pass"] and c["value"] <= 0.5, c
    for n in range(1, len(plan.uavs) + 1):
        track = by["tracking", f"uav {n}"]
        assert track["pass"] and track["limit"] == plan.scenario.uavs.tracking_margin_m, track
    assert [c for c in report["checks"] if not c["pass"]] == []
    assert code == 0
    from mission.export.items import build_missions
    from mission.export.predicted import predicted_flight

    fl = predicted_flight(plan, build_missions(plan))
    assert fl is not None
    for n, r in enumerate(fl.range_m):
        assert abs(r - by["range", f"uav {n + 2}"]["value"]) <= 1.5


def _flown_as_planned(plan: Plan) -> list:
    """Every UAV flown exactly on its planned path: replay.png without flying."""
    from gcs.checks import FlownUav

    t = np.arange(plan.slots + 1) * plan.slot_s
    return [
        FlownUav(id=u.id, t_s=t, xy_m=u.positions_m, speed_mps=np.zeros_like(t), energy_j=np.zeros_like(t), mission=(), arrivals={}, wake_commands=(), end_s=float(t[-1]))
        for u in plan.uavs
    ]


def _drawn_replay_png(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, plan: Plan, checks):
    """The Figure plot_paths saves (kept from its savefig) and the PNG it wrote."""
    from matplotlib.figure import Figure

    from gcs.replay import plot_paths

    saved = []
    savefig = Figure.savefig

    def spy(self, *args, **kwargs):
        saved.append(self)
        return savefig(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    png = plot_paths(plan, _flown_as_planned(plan), tmp_path / "replay.png", checks=checks)
    (fig,) = saved
    return fig, png


def test_replay_png_hugs_the_paths_and_names_the_failed_checks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from types import SimpleNamespace

    import matplotlib.image

    plan = synthetic_plan()  # the paper's shape: 1000 m across, 400 m high
    checks = [
        SimpleNamespace(name="speed", subject="uav 1", passed=True),
        SimpleNamespace(name="timing", subject="POP of sensor 2", passed=False),
        SimpleNamespace(name="range", subject="uav 3", passed=False),
    ]
    fig, png = _drawn_replay_png(tmp_path, monkeypatch, plan, checks)
    ax = fig.axes[0]
    title = ax.get_title().replace("\u00a0", " ")
    assert "FAIL" in title and "2 of 3" in title
    assert "timing (POP of sensor 2)" in title and "range (uav 3)" in title and "speed" not in title
    pts = np.vstack([u.positions_m for u in plan.uavs] + [s.pop.positions_m for s in plan.sensors] + [[s.estimate_m for s in plan.sensors]])
    for lim, lo, hi in ((ax.get_xlim(), pts[:, 0].min(), pts[:, 0].max()), (ax.get_ylim(), pts[:, 1].min(), pts[:, 1].max())):
        assert lim[0] <= lo and hi <= lim[1]
        assert 1 - (hi - lo) / (lim[1] - lim[0]) < 0.15  # the 8 x 6 box left 40% of the height empty
    h, w = matplotlib.image.imread(png).shape[:2]
    assert h / w < 0.65, (h, w)
    by_label = {c.get_label(): c for c in ax.collections}
    assert np.allclose(by_label["planned start"].get_offsets(), [u.positions_m[0] for u in plan.uavs])
    assert np.allclose(by_label["planned end"].get_offsets(), [u.positions_m[-1] for u in plan.uavs])
    assert "POPs" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_replay_png_says_pass_when_every_check_passed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, gentle: Plan) -> None:
    from types import SimpleNamespace

    checks = [SimpleNamespace(name=n, subject="all", passed=True) for n in ("timing", "speed")]
    fig, _ = _drawn_replay_png(tmp_path, monkeypatch, gentle, checks)
    assert fig.axes[0].get_title().startswith("PASS: all 2 checks")
    fig, _ = _drawn_replay_png(tmp_path, monkeypatch, gentle, None)
    assert "PASS" not in fig.axes[0].get_title() and "FAIL" not in fig.axes[0].get_title()
