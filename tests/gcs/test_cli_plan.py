"""`gcs plan` end to end on the built-in scenario: plan.json as docs/formats.md documents it, the
mission files, the plot, results on stdout and progress on stderr."""

from __future__ import annotations

import json
import math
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


def _hand_built(plan):
    """A hand-built plan with the summary the planner would give it (the figure's title reads it)."""
    import dataclasses

    summary = {**plan.summary, "min_data_bits": min(s.data_bits for s in plan.sensors)}
    if all(s.crlb_m2 is not None for s in plan.sensors):
        summary["mean_crlb_m2"] = float(np.mean([s.crlb_m2 for s in plan.sensors]))
    return dataclasses.replace(plan, summary=summary)


def _mission_plans():
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mission"))
    import export_plans  # the exporter's hand-built plans: no optimiser

    return export_plans


def test_plan_png_marks_starts_ends_and_directions_and_titles_the_results() -> None:
    from matplotlib.patches import FancyArrowPatch

    from gcs.commands.plan import plan_figure

    plan = _hand_built(_mission_plans().synthetic_plan())
    fig = plan_figure(plan)
    ax = fig.axes[0]
    s = plan.summary
    assert f"min data {s['min_data_bits'] / 1e6:.1f} Mbit" in ax.get_title()
    assert f"mean CRLB {s['mean_crlb_m2']:.2f}" in ax.get_title()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    r = plan.scenario.sensors.uncertainty_radius_m
    for want in ("start", "end", "POPs (one triangle per sensor)", f"uncertainty circles (r = {r:g} m)", "UAV 1", "UAV 3"):
        assert want in labels, labels
    by_label = {c.get_label(): c for c in ax.collections}
    assert np.allclose(by_label["start"].get_offsets(), [u.positions_m[0] for u in plan.uavs])
    assert np.allclose(by_label["end"].get_offsets(), [u.positions_m[-1] for u in plan.uavs])
    circles = [ln for ln in ax.get_lines() if ln.get_label().startswith("uncertainty")]
    assert np.ptp(circles[0].get_xdata()) == pytest.approx(2 * r, rel=1e-3)
    arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
    assert len(arrows) == 3 * len(plan.uavs)
    # every arrow points the way its UAV flies: along the path from the nearest slot onward
    for a in arrows:
        tail, head = (np.asarray(p) for p in a._posA_posB)
        path = min((u.positions_m for u in plan.uavs), key=lambda xy: np.linalg.norm(xy - head, axis=1).min())
        i = int(np.linalg.norm(path[:-1] - head, axis=1).argmin())
        step = next(path[k + 1] - path[k] for k in range(i, len(path) - 1) if np.linalg.norm(path[k + 1] - path[k]) > 0)
        assert np.dot(head - tail, step) > 0
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_plan_png_without_positioning_still_titles_min_data_and_marks_the_ends() -> None:
    from gcs.commands.plan import plan_figure

    plan = _hand_built(_mission_plans().straight_plan())
    fig = plan_figure(plan)
    assert f"min data {plan.summary['min_data_bits'] / 1e6:.1f} Mbit" in fig.get_suptitle()
    assert "no positioning" in fig.get_suptitle()
    by_label = {c.get_label(): c for c in fig.axes[0].collections}
    assert np.allclose(by_label["start"].get_offsets(), [plan.uavs[0].positions_m[0]])
    assert np.allclose(by_label["end"].get_offsets(), [plan.uavs[0].positions_m[-1]])
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_sensors_from_a_file_replace_the_scenarios_and_a_bad_file_writes_nothing(tmp_path: Path, capsys) -> None:
    import argparse

    from gcs.commands.plan import _scenario
    from mission.geo import LocalFrame
    from mission.scenario import default_scenario

    home = default_scenario().area.home
    pts = LocalFrame.at(home).to_wgs84(np.array([[200.0, 50.0], [600.0, -80.0]]))
    good = tmp_path / "s.csv"
    good.write_text("id,lat_deg,lon_deg,min_data_bits\n" + "\n".join(f"n{k},{la:.9f},{lo:.9f},{(k + 1) * 10e6:g}" for k, (la, lo) in enumerate(pts)) + "\n")
    sc = _scenario(argparse.Namespace(sensors=str(good), scenario=None, preset="paper"))
    assert sc.sensor_ids() == ("n0", "n1")
    assert np.allclose(sc.sensor_positions_m(), [[200.0, 50.0], [600.0, -80.0]], atol=1e-3)
    assert sc.sensor_min_data_bits().tolist() == [10e6, 20e6]

    bad = tmp_path / "bad.csv"
    bad.write_text("id,lat_deg\nS1,-35.36\n")
    out = tmp_path / "out"
    assert main(["plan", "--sensors", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "missing column 'lon_deg'" in err[0]
    assert not out.exists()


def test_a_plan_that_fails_leaves_no_plot_and_no_drawing_process(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    """plan.png is drawn by a process started before the plan is made (it imports matplotlib
    meanwhile): an infeasible scenario ends with the one-line error, nothing written, and that
    process gone."""
    import multiprocessing

    from mission.optimise import beside

    monkeypatch.setattr(beside, "_core_free", lambda probe=None: True)  # the suite's other worker keeps the load up
    started = []
    real = beside.Beside.start
    monkeypatch.setattr(beside.Beside, "start", classmethod(lambda cls, fn, probe=None: started.append(1) or real(fn, probe)))

    scenario = tmp_path / "greedy.toml"
    scenario.write_text('preset = "paper"\n[sensors]\nmin_data_bits = 5e9\n')
    out = tmp_path / "out"
    assert main(["plan", str(scenario), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "min_data_bits" in err[-1]
    assert not (out / "plan.png").exists() and not (out / "plan.json").exists()
    assert started and multiprocessing.active_children() == []


def test_an_export_that_fails_after_the_plan_leaves_no_plot(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    """The plot is drawn beside the export from the moment the plan exists, into memory: when
    the export then fails (--strict on the paper scenario's legs beyond WPNAV_SPEED), nothing is
    written, plan.png included, and the drawing process is gone."""
    import multiprocessing

    from mission.optimise import beside

    monkeypatch.setattr(beside, "_core_free", lambda probe=None: True)  # the suite's other worker keeps the load up
    from gcs.commands import plan as plan_cmd

    started, sent = [], []
    real_start, real_draw = beside.Beside.start, plan_cmd._Plotter.draw
    monkeypatch.setattr(beside.Beside, "start", classmethod(lambda cls, fn, probe=None: started.append(1) or real_start(fn, probe)))
    monkeypatch.setattr(plan_cmd._Plotter, "draw", lambda self, plan: sent.append(self._run is not None) or real_draw(self, plan))
    out = tmp_path / "out"
    status = main(["plan", "-o", str(out), "--strict", "-q"])
    err = capsys.readouterr().err
    assert status != 0 and "WPNAV_SPEED" in err
    assert started and sent == [True]  # the plan reached the drawing process before the export failed
    assert not out.exists() or not any(out.iterdir())
    assert multiprocessing.active_children() == []


def test_sensors_located_no_better_than_their_circle_are_named_with_how_far_uav1_passes() -> None:
    import dataclasses

    from gcs.commands.plan import crlb_lines, positioning_warnings

    plan = _mission_plans().synthetic_plan()
    assert len(plan.sensors) >= 3
    r = [s.uncertainty_radius_m for s in plan.sensors]
    # At exactly r_u the bound equals the circle: not poorer. Twice r_u and a degenerate POP are.
    crlb = [r[0] ** 2, (2 * r[1]) ** 2, math.inf] + [1.0] * (len(plan.sensors) - 3)
    sensors = tuple(dataclasses.replace(s, crlb_m2=c) for s, c in zip(plan.sensors, crlb))
    poor = dataclasses.replace(plan, sensors=sensors)
    (line,) = positioning_warnings(poor)
    ids = [s.id for s in sensors]
    assert line.startswith(f"2 of {len(sensors)} sensor(s) located no better than their uncertainty circle")
    assert f": {ids[1]}, {ids[2]};" in line
    u1 = plan.uavs[0].positions_m
    far = max(float(np.hypot(*(u1 - s.estimate_m).T).min()) for s in sensors[1:3])
    assert f"UAV 1 passes up to {far:.0f} m from them" in line
    assert crlb_lines(_hand_built(poor))[1] == f"worst sensor    {ids[2]}: CRLB inf m^2 (RMSE bound inf m)"
    assert positioning_warnings(dataclasses.replace(plan, sensors=tuple(dataclasses.replace(s, crlb_m2=1.0) for s in plan.sensors))) == []


def test_the_summary_says_when_the_relaxed_figure_is_of_the_path_before_the_holds() -> None:
    """After the POP holds the schedule may be solved again on the re-timed path, and the binary
    min data can then exceed sub-problem 1's relaxed one: the summary says which path that is."""
    import dataclasses

    from gcs.commands.plan import summary_lines

    plan = _hand_built(_mission_plans().synthetic_plan())
    base = {
        **plan.summary, "min_data_bits": 444.6e6, "min_data_bits_relaxed": 439.6e6, "uav1_energy_j": 1e4, "energy_budget_j": 7e5,
        "uav1_max_speed_mps": 8.7, "active_constraints": ["speed"], "bcd_iterations": 2, "initial_trajectory": "visit",
        "rounding": "milp", "solve_s": 1.0,
    }
    held = {**base, "pop_hold_s": 2.0, "pop_hold_speed_levels_mps": [8.7], "min_data_bits_before_holds": 439.2e6, "pop_hold_rescheduled": True}
    lines = summary_lines(dataclasses.replace(plan, summary=held))
    assert lines[1].startswith("min data        444.600 Mbit (relaxed 439.600 before the holds, ")
    (hold,) = [ln for ln in lines if ln.startswith("POP holds")]
    assert hold.endswith("min data before 439.200 Mbit; schedule solved again on the re-timed path")
    carried = summary_lines(dataclasses.replace(plan, summary={**held, "pop_hold_rescheduled": False}))
    assert [ln for ln in carried if ln.startswith("POP holds")][0].endswith("min data before 439.200 Mbit")
    assert summary_lines(dataclasses.replace(plan, summary=base))[1].startswith("min data        444.600 Mbit (relaxed 439.600, ")
