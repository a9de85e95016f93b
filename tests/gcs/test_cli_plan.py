"""`gcs plan` end to end on the built-in scenario: plan.json as the README documents it, the
mission files, the plot, results on stdout and progress on stderr."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main


def test_gcs_plan_writes_the_documented_plan(tmp_path: Path, capsys) -> None:
    out = tmp_path / "paper"
    assert main(["plan", "-o", str(out)]) == 0
    cap = capsys.readouterr()
    assert "min data" in cap.out and "mean CRLB" in cap.out
    assert "[bcd" in cap.err and "[pso" in cap.err  # progress goes to stderr, not stdout
    assert "[bcd" not in cap.out
    plan = json.loads((out / "plan.json").read_text())
    w = plan["scenario"]["time"]["slots"]
    assert [u["id"] for u in plan["uavs"]] == [1, 2, 3]
    for u in plan["uavs"]:
        assert np.asarray(u["positions_m"]).shape == (w + 1, 2)
        assert u["energy_j"] > 0 and 0 < u["max_speed_mps"] <= 30.0 + 1e-9
    sched = plan["schedule"]["sensor_per_slot"]
    assert len(sched) == w and set(sched) <= set(range(6))
    for j, s in enumerate(plan["sensors"], start=1):
        assert s["id"] == j and len(s["estimate_m"]) == 2
        assert s["data_bits"] >= plan["scenario"]["sensors"]["min_data_bits"]
        pop = s["pop"]
        assert 0 <= pop["slot"] <= w and np.asarray(pop["positions_m"]).shape == (3, 2)
        assert np.allclose(pop["positions_m"], [u["positions_m"][pop["slot"]] for u in plan["uavs"]])
        assert s["crlb_m2"] > 0
    summary = plan["summary"]
    assert summary["min_data_bits"] == min(s["data_bits"] for s in plan["sensors"])
    assert summary["mean_crlb_m2"] == pytest.approx(np.mean([s["crlb_m2"] for s in plan["sensors"]]), rel=1e-12)
    assert summary["solve_s"] > 0
    for n in (1, 2, 3):
        assert (out / f"uav{n}.waypoints").read_text().startswith("QGC WPL 110")
    assert (out / "wakeup.csv").exists() and (out / "plan.geojson").exists()
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
