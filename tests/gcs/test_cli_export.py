"""`gcs export`: files from a plan.json; one-line errors with exit status 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from mission.export.waypoints import read_waypoints
from mission.plan import Plan, SensorPlan, UavPlan
from mission.scenario import default_scenario


@pytest.fixture()
def plan_file(tmp_path: Path) -> Path:
    # UAV 1 alone, 10 slots east at 10 m/s, sensor 1 served in slots 3-5.
    scenario = default_scenario().with_values(
        time={"slots": 10}, uavs={"count": 1, "end_m": [100.0, 0.0]}, sensors={"positions_m": [[30.0, 20.0]]}
    )
    x = np.arange(11) * 10.0
    plan = Plan(
        scenario=scenario,
        uavs=(UavPlan(id=1, role="collector", positions_m=np.column_stack([x, 0 * x]), altitude_m=100.0, energy_j=0.0, max_speed_mps=10.0),),
        sensor_per_slot=np.array([0, 0, 1, 1, 1, 0, 0, 0, 0, 0]),
        sensors=(SensorPlan(id=1, estimate_m=np.array([30.0, 20.0]), uncertainty_radius_m=10.0, data_bits=1.0, data_bits_relaxed=1.0),),
    )
    return plan.save(tmp_path / "p" / "plan.json")


def test_export_writes_every_format(plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["export", str(plan_file), "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["fence.waypoints", "plan.geojson", "scripts", "uav1.parm", "uav1.plan", "uav1.waypoints", "wakeup.csv"]
    stdout = capsys.readouterr().out
    assert f"wrote           {out / 'scripts' / 'wsn_wakeup.lua'}" in stdout  # the script the wake-up (217) needs
    assert "uav1" in stdout and "8 items" in stdout and f"wrote           {out / 'uav1.waypoints'}" in stdout
    items = read_waypoints(out / "uav1.waypoints")
    assert [it.command for it in items] == [16, 22, 16, 178, 16, 217, 16, 21]
    # The thinning's errors, the one at the planned times included (exact here: 10 m/s throughout).
    assert "path within 0.00 m, timing within 0.000 s, at the planned times within 0.00 m" in stdout


def test_export_formats_and_folder_argument(plan_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["export", str(plan_file.parent), "-o", str(out), "--formats", "csv,waypoints", "--wakeup", "relay"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["uav1.waypoints", "wakeup.csv"]
    assert [it.command for it in read_waypoints(out / "uav1.waypoints")].count(181) == 2  # relay on, off


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["export", "{missing}", "-o", "{out}"], "no such plan file"),
        (["export", "{plan}", "-o", "{out}", "--formats", "kml"], "unknown export format 'kml'"),
        (["export", "{plan}", "-o", "{plan}"], "cannot write to"),
        (["export", "{plan}", "-o", "{out}", "--time-tolerance", "-1"], "tolerances must be >= 0"),
        (["export", "{plan}", "-o", "{out}", "--sync-tolerance", "nan"], "tolerances must be >= 0"),
        (["export", "{bad}", "-o", "{out}"], "cannot read plan"),
    ],
)
def test_errors_are_one_line_with_status_2(
    plan_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    subst = {"missing": tmp_path / "nope.json", "out": tmp_path / "out", "plan": plan_file, "bad": bad}
    assert main([a.format(**subst) for a in args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gcs export: error: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()
