"""The time-keeper's target in Python (mission.export.target) and the exporter's check of its
tangents: a kept point between a long leg and a short one gets the long leg's mean speed as its
tangent, so the exporter keeps more of the plan's points until every tangent is near the plan's
own velocity."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from export_plans import synthetic_plan
from mission.export.items import build_missions
from mission.export.target import TimedPoint, off_tangent_knots, plan_velocity_mps, tangents, target_track, timed_points
from mission.export.thinning import Tolerances
from mission.geo import LocalFrame
from mission.plan import Plan

FLEET = Path(__file__).resolve().parents[1] / "data" / "ardupilot-sitl" / "fleet-arducopter"


def line(xs: list[float], ts: list[float]) -> list[TimedPoint]:
    return [TimedPoint(xy_m=np.array([x, 0.0]), arrive_s=t, depart_s=t) for x, t in zip(xs, ts)]


def test_tangents_are_chords_and_zero_at_stops_and_ends() -> None:
    pts = line([0.0, 10.0, 30.0, 30.0, 50.0], [0.0, 1.0, 3.0, 4.0, 6.0])
    v = tangents(pts)
    assert np.allclose(v[0], 0) and np.allclose(v[-1], 0)
    assert np.allclose(v[1], [30.0 / 3.0, 0.0])  # chord through its neighbours
    assert np.allclose(v[2], 0) and np.allclose(v[3], 0)  # a point repeated is a stop
    # 0.2 m apart is a slow creep, not a stop: it keeps its chord
    creep = line([0.0, 0.2, 0.4, 5.0], [0.0, 1.0, 2.0, 3.0])
    assert tangents(creep)[1][0] == 0.4 / 2.0


def test_a_knot_between_a_long_and_a_short_leg_is_split_on_the_long_side() -> None:
    # By hand: the plan speeds up at 10 m/s^2 for 1 s (x = 5 t^2), then cruises at 10 m/s.
    t = np.arange(19.0)
    x = np.where(t <= 1.0, 5.0 * t * t, 5.0 + 10.0 * (t - 1.0))
    plan = np.column_stack([x, np.zeros_like(x)])
    pts = line([x[0], x[1], x[18]], [0.0, 1.0, 18.0])
    # The knot at 1 s: chord (175 - 0) / 18 = 9.72 m/s; the plan there (15 - 0) / 2 = 7.5 m/s.
    assert np.isclose(tangents(pts)[1][0], 175.0 / 18.0)
    assert np.isclose(plan_velocity_mps(plan, 1.0, 1)[0], 7.5)
    assert off_tangent_knots(pts, plan, 1.0, 0.5) == {1 + 17 // 2}
    assert off_tangent_knots(pts, plan, 1.0, 2.5) == set()  # within a looser tolerance


def accel_mps2(points: list[TimedPoint], total_s: float) -> np.ndarray:
    t = np.arange(0.0, total_s, 0.05)
    v = np.gradient(target_track(points, t), 0.05, axis=0)
    return np.linalg.norm(np.gradient(v, 0.05, axis=0), axis=1)


def test_the_exported_tracked_mission_has_its_tangents_near_the_plan() -> None:
    plan = synthetic_plan()
    frame = LocalFrame.at(plan.scenario.area.home)
    tol = Tolerances()
    loose = build_missions(plan, timekeeping=True, tolerances=Tolerances(tangent_mps=math.inf))
    for n, mission in enumerate(build_missions(plan, timekeeping=True)):
        pts = timed_points(mission.items, frame)
        v = tangents(pts)
        pos = plan.uavs[n].positions_m
        for k in range(1, len(pts) - 1):
            if not np.any(v[k]):
                continue
            here = int(round(pts[k].arrive_s / plan.slot_s))
            short = pts[k].arrive_s - pts[k - 1].depart_s <= 1.5 * plan.slot_s and pts[k + 1].arrive_s - pts[k].depart_s <= 1.5 * plan.slot_s
            assert short or np.linalg.norm(v[k] - plan_velocity_mps(pos, plan.slot_s, here)) <= tol.tangent_mps + 0.02
        # still every slot point within the thinning's metre of the target at its time
        assert np.linalg.norm(target_track(pts, plan.times_s()) - pos, axis=1).max() <= 1.0
        assert len(pts) >= len(timed_points(loose[n].items, frame))


def test_the_targets_acceleration_comes_down_to_what_a_copter_is_set_for() -> None:
    """The arducopter preset's plan of the fleet flight (tests/data): with chord tangents at the
    thinned points alone the target asks up to 8.1 m/s^2 (UAV 1, at a ramp out of a hold into a
    long straight); with the tangent check every UAV's stays under 4 (WPNAV_ACCEL is set to 3.75)."""
    plan = Plan.load(FLEET / "plan.json")
    frame = LocalFrame.at(plan.scenario.area.home)
    total = plan.slots * plan.slot_s
    checked = [accel_mps2(timed_points(m.items, frame), total).max() for m in build_missions(plan, timekeeping=True)]
    loose = [accel_mps2(timed_points(m.items, frame), total).max()
             for m in build_missions(plan, timekeeping=True, tolerances=Tolerances(tangent_mps=math.inf))]
    assert max(loose) > 6.0  # the case this is about
    assert max(checked) <= 4.0 and max(checked) < 0.6 * max(loose)
