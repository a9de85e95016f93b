"""Legs beyond ArduCopter's limits, as `gcs plan` and `gcs export` report them: one short line
per UAV on stderr, every leg with -v and in DIR/params-warnings.txt, nothing on stderr with -q;
and the predicted flight (mission.export.predicted): its summary line, and missions predicted to
lose the range or separation limit refused (exit 2) unless --force."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_cli_export import plan_file  # noqa: F401  (a 10 m/s plan: no warnings)

from gcs.cli import main
from gcs.commands.export import WARNINGS_FILE, warning_summary
from mission.export.params import Leg, ParamWarning
from mission.plan import Plan, SensorPlan, UavPlan
from mission.scenario import default_scenario

#: Slot speeds (m/s): three legs above WPNAV_SPEED's 20 m/s per UAV, the fastest 27.
SPEEDS = [21.0, 21.0, 10.0, 10.0, 24.0, 24.0, 10.0, 10.0, 27.0, 27.0]
#: UAV 2 flies this far north of UAV 1: inside the default 50 m range with room for the missions'
#: waypoints (their 1e-7 degree coordinates move them by millimetres), so the predicted flight
#: keeps the limits and only the speed warnings are at issue.
AUX_OFFSET_M = 40.0


def side_by_side(aux_offset_m: float = AUX_OFFSET_M) -> Plan:
    """Two UAVs flying SPEEDS side by side, aux_offset_m apart, no optimiser."""
    x = np.concatenate([[0.0], np.cumsum(SPEEDS)])
    scenario = default_scenario().with_values(
        time={"slots": 10}, uavs={"count": 2, "end_m": [float(x[-1]), 0.0]}, sensors={"positions_m": [[30.0, 20.0]]}
    )
    uavs = tuple(
        UavPlan(id=n, role="collector" if n == 1 else "auxiliary", positions_m=np.column_stack([x, 0 * x + aux_offset_m * (n - 1)]), altitude_m=100.0, energy_j=0.0, max_speed_mps=27.0)
        for n in (1, 2)
    )
    sensors = (SensorPlan(id=1, estimate_m=np.array([30.0, 20.0]), uncertainty_radius_m=10.0, data_bits=1.0, data_bits_relaxed=1.0),)
    # what `gcs plan` prints of a plan made by the optimiser
    summary = {
        "min_data_bits": 1.0, "min_data_bits_relaxed": 1.0, "uav1_energy_j": 0.0, "energy_budget_j": 7e5, "uav1_max_speed_mps": 27.0,
        "active_constraints": [], "bcd_iterations": 0, "initial_trajectory": "straight", "rounding": "none",
    }
    return Plan(scenario=scenario, uavs=uavs, sensor_per_slot=np.array([0, 0, 1, 1, 1, 0, 0, 0, 0, 0]), sensors=sensors, summary=summary)


@pytest.fixture()
def fast_plan() -> Plan:
    """side_by_side within the range: the warnings are under test."""
    return side_by_side()


@pytest.fixture()
def fast_file(fast_plan: Plan, tmp_path: Path) -> Path:
    return fast_plan.save(tmp_path / "fast" / "plan.json")


def warnings_of(err: str) -> list[str]:
    return [line for line in err.splitlines() if ": warning: " in line]


def test_export_prints_one_short_line_per_uav_and_lists_every_leg_in_a_file(fast_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["export", str(fast_file), "-o", str(out)]) == 0
    cap = capsys.readouterr()
    lines = warnings_of(cap.err)
    listing = out / WARNINGS_FILE
    assert [line.split(": ")[2] for line in lines] == ["uav1", "uav2"]
    for line in lines:
        assert line.startswith("gcs export: warning: uav") and "3 legs beyond WPNAV_SPEED's maximum of 20 m/s" in line
        assert "fastest item" in line and "at 27.01 m/s" in line and str(listing) in line
        # the slower legs are in the file, not here; short but for the folder the user chose
        assert "21.00" not in line and len(line.replace(str(listing), "FILE")) < 140
    text = listing.read_text()
    assert text.count("\n") == 3 and text.startswith("# gcs export: ")  # a header, one line per warning
    assert "uav1: 3 legs beyond WPNAV_SPEED's maximum of 20 m/s: item 3 at 21.00 m/s, item 8 at 24.00 m/s, item 12 at 27.01 m/s" in text
    assert f"wrote           {listing}" in cap.out


def test_verbose_lists_every_leg_and_quiet_prints_none(fast_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(fast_file), "-o", str(tmp_path / "v"), "-v"]) == 0
    lines = warnings_of(capsys.readouterr().err)
    assert len(lines) == 2 and all(line.endswith("at 27.01 m/s") and "item 3 at 21.00 m/s" in line for line in lines)
    assert main(["export", str(fast_file), "-o", str(tmp_path / "q"), "-q"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and "uav1" in cap.out  # results still on stdout
    assert (tmp_path / "q" / WARNINGS_FILE).read_text().count("\n") == 3  # and the list still in its file
    assert main(["export", str(fast_file), "-o", str(tmp_path / "x"), "-q", "-v"]) == 2  # one or the other
    assert "not allowed with argument" in capsys.readouterr().err


def test_plan_reports_the_same_and_quiet_silences_it(fast_plan: Plan, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr("mission.planner.make_plan", lambda scenario, progress: fast_plan)  # no optimiser, as in test_cli_params
    out = tmp_path / "planned"
    assert main(["plan", "-o", str(out), "--no-plot"]) == 0
    lines = warnings_of(capsys.readouterr().err)
    assert len(lines) == 2 and all(line.startswith("gcs plan: warning: uav") and "fastest item" in line for line in lines)
    assert (out / WARNINGS_FILE).is_file()
    assert main(["plan", "-o", str(out), "--no-plot", "-q"]) == 0
    assert capsys.readouterr().err == ""


def test_a_list_left_by_an_earlier_plan_is_removed(fast_file: Path, plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # noqa: F811
    out = tmp_path / "out"
    assert main(["export", str(fast_file), "-o", str(out), "-q"]) == 0
    assert (out / WARNINGS_FILE).exists()
    assert main(["export", str(plan_file), "-o", str(out)]) == 0  # within the limits
    assert capsys.readouterr().err == "" and not (out / WARNINGS_FILE).exists()


def test_summary_of_several_limits_on_one_uav_stays_one_line() -> None:
    legs = tuple(Leg(uav_id=1, seq=s, speed_mps=v) for s, v in ((3, 21.0), (9, 33.5), (15, 25.0)))
    ws = (
        ParamWarning(uav_id=1, parameter="WPNAV_SPEED", limit="WPNAV_SPEED's maximum of 20 m/s", legs=legs),
        ParamWarning(uav_id=1, parameter="ANGLE_MAX", limit="the top speed at ANGLE_MAX's 80 degree maximum (33.0 m/s)", legs=legs[1:2]),
        ParamWarning(uav_id=2, parameter="WPNAV_JERK", limit="WPNAV_JERK's range of 1-20 m/s^3 (plan: 30 m/s^3)", legs=()),
    )
    assert warning_summary(ws) == [
        "uav1: 3 legs beyond what ArduCopter can be set for (WPNAV_SPEED 3, ANGLE_MAX 1), fastest item 9 at 33.50 m/s",
        "uav2: 0 legs beyond WPNAV_JERK's range of 1-20 m/s^3 (plan: 30 m/s^3)",
    ]


# --- the predicted flight: a summary line, and missions that would lose a limit are refused ------


def predicted_line(out: str) -> str:
    [line] = [line for line in out.splitlines() if line.startswith("predicted flight (")]
    return line


def test_export_prints_the_predicted_flight(fast_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(fast_file), "-o", str(tmp_path / "out"), "-q"]) == 0
    line = predicted_line(capsys.readouterr().out)
    # A paper-profile plan has no time-keeper: its missions are flown leg by leg at the planned times.
    assert line.startswith("predicted flight (legs at the planned times): farthest from UAV 1 uav2 40.0 m at ")
    assert "(R_max 50 m); closest pair 40.0 m at " in line and line.endswith("(min 10 m)")
    assert "OVER" not in line


@pytest.mark.parametrize(
    ("aux_offset_m", "lost"),
    [
        (60.0, "uavs.max_range_m 50 m: UAV 2 is predicted 60.0 m from UAV 1 at "),
        (5.0, "uavs.min_separation_m 10 m: two UAVs are predicted 5.0 m apart at "),
    ],
)
def test_export_refuses_missions_predicted_to_lose_a_limit_unless_forced(
    aux_offset_m: float, lost: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan = side_by_side(aux_offset_m).save(tmp_path / "p" / "plan.json")
    out = tmp_path / "out"
    assert main(["export", str(plan), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gcs export: error: the missions are predicted to lose ") and lost in err and "--force" in err
    assert not out.exists()  # refused before anything is written
    assert main(["export", str(plan), "-o", str(out), "-q", "--force"]) == 0
    line = predicted_line(capsys.readouterr().out)
    assert line.endswith(" -- a limit is predicted to be lost in flight (--force)")
    assert ("uav2 60.0 m at 10 s (OVER)" in line) == (aux_offset_m > 50.0)
    assert (out / "uav1.waypoints").is_file() and (out / "uav2.waypoints").is_file()


def test_plan_refuses_them_before_writing_the_plan(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    far = side_by_side(60.0)
    monkeypatch.setattr("mission.planner.make_plan", lambda scenario, progress: far)
    out = tmp_path / "planned"
    assert main(["plan", "-o", str(out), "--no-plot", "-q"]) == 2
    assert capsys.readouterr().err.startswith("gcs plan: error: the missions are predicted to lose uavs.max_range_m 50 m")
    assert not (out / "plan.json").exists()
    assert main(["plan", "-o", str(out), "--no-plot", "-q", "--force"]) == 0
    assert (out / "plan.json").is_file() and (out / "uav2.waypoints").is_file()
