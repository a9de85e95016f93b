"""Progress of a whole plan: every counter ends at its total or says why it stopped early, and
the slow steps say what they are doing before they start."""

from __future__ import annotations

import io

import pytest

from gcs.progress import StderrProgress
from mission.planner import make_plan
from mission.progress import Progress
from mission.scenario import default_scenario


def runs(reports: list[Progress]) -> list[list[Progress]]:
    """The reports split into counter runs: a new run where the stage changes or its step goes
    back (a second BCD start, a repair of the trajectories)."""
    out: list[list[Progress]] = []
    for p in reports:
        if out and out[-1][-1].stage == p.stage and p.step >= out[-1][-1].step:
            out[-1].append(p)
        else:
            out.append([p])
    return out


@pytest.fixture(scope="module")
def reports() -> list[Progress]:
    # Two sensors, 60 slots, small swarms: about 2 s, and still every stage (holds included).
    scenario = default_scenario().with_values(
        time={"slots": 60},
        sensors={"positions_m": [[300.0, 100.0], [600.0, -50.0]]},
        optimiser={"pso_particles": 20, "pso_iterations": 20, "pso_restarts": 1, "speed_share": 0.7},
        positioning={"pop_hold_s": 0.5},
    )
    seen: list[Progress] = []
    make_plan(scenario, progress=seen.append)
    return seen


def test_every_counter_ends_at_its_total_or_with_a_reason(reports: list[Progress]) -> None:
    stages = [r[0].stage for r in runs(reports)]
    assert stages[:3] == ["bcd", "bcd", "schedule"] and {"pso", "polish", "trajectory", "holds"} <= set(stages)
    for run in runs(reports):
        last = run[-1]
        assert last.final, f"{last.stage} stopped at {last.step}/{last.total} without saying why: {last.message}"
        assert last.step == last.total or last.stopped, last
        assert all(not p.stopped for p in run[:-1])  # a reason only on the report that ends the run
        assert all(0 <= p.step <= p.total for p in run)


def test_a_counter_that_stops_early_says_why(reports: list[Progress]) -> None:
    early = [r[-1] for r in runs(reports) if r[-1].step < r[-1].total]
    assert early, "this plan converges before the iteration limits; nothing tested"
    assert {p.stopped for p in early} <= {"converged", "no further gain", "within every limit", "trajectory step failed, keeping the last point", "stopped at the energy budget"}


def test_slow_steps_announce_themselves(reports: list[Progress]) -> None:
    for run in runs(reports):
        # each counter's first report comes before its work (step 0), so no step is silent
        if run[0].stage in ("bcd", "schedule", "trajectory", "polish", "holds"):
            assert run[0].step == 0, run[0]
    first_trajectory = next(p for p in reports if p.stage == "trajectory")
    assert "building the convex programme" in first_trajectory.message


def test_stderr_lines_carry_the_reason() -> None:
    out = io.StringIO()
    show = StderrProgress(out)
    show(Progress(stage="bcd", step=7, total=30, message="start visit: min data 186.729 Mbit", stopped="converged"))
    show(Progress(stage="pso", step=200, total=200, message="best cost 9.8 m^2"))
    assert out.getvalue().splitlines() == ["[bcd 7/30] converged; start visit: min data 186.729 Mbit", "[pso 200/200] best cost 9.8 m^2"]
    quiet = io.StringIO()
    StderrProgress(quiet, quiet=True)(Progress(stage="bcd", step=1, total=30, message="x"))
    assert quiet.getvalue() == ""
