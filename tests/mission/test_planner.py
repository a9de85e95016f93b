"""Presets and whole plans under a copter's acceleration limit, checked slot by slot."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mission.errors import ScenarioError
from mission.optimise.collection import schedule_for_path
from mission.optimise.holds import RAMP_SHARE
from mission.planner import add_pop_holds, make_plan
from mission.scenario import default_scenario, load_scenario


def test_arducopter_preset_and_file_overrides(tmp_path: Path) -> None:
    s = default_scenario("arducopter")
    assert (s.uavs.max_speed_mps, s.uavs.max_accel_mps2, s.uavs.max_jerk_mps3, s.time.slots) == (10.0, 2.5, 1.0, 250)
    assert (s.optimiser.speed_share, s.positioning.pop_hold_s, s.uavs.design_wind_mps) == (0.66, 2.0, 5.0)
    # The preset names its vehicle: ArduCopter keeping the plan's time onboard, the plan leaving it
    # a share of the speed limit to catch up with.
    assert s.uavs.profile == "arducopter" and s.vehicle.timekeeping and s.vehicle.jerk_limited
    assert 0.0 < s.vehicle.plan_speed_share < 1.0
    paper = default_scenario()
    assert paper.uavs.profile == "paper" and not paper.vehicle.timekeeping and paper.vehicle.plan_speed_share == 1.0
    assert math.isinf(paper.uavs.max_accel_mps2)  # the paper has no acceleration limit
    # A jerk-limited vehicle needs the limits its holds are ramped with.
    with pytest.raises(ScenarioError, match="uavs.max_accel_mps2: the arducopter profile"):
        paper.with_values(uavs={"profile": "arducopter"})
    with pytest.raises(ScenarioError, match="uavs.profile"):
        paper.with_values(uavs={"profile": "helicopter"})
    f = tmp_path / "s.toml"
    f.write_text('preset = "arducopter"\n[time]\nslots = 300\n')
    t = load_scenario(f)
    assert (t.uavs.max_speed_mps, t.time.slots) == (10.0, 300)
    f.write_text('preset = "ardu"\n')
    with pytest.raises(ScenarioError, match="did you mean 'arducopter'"):
        load_scenario(f)


def test_the_collectors_path_reaches_its_landing_point() -> None:
    # The plan below, made by the collection step alone: whatever the start it descends from,
    # UAV 1's path ends at uavs.end_m (positioning holds the auxiliaries' landing points to it).
    from mission.optimise.collection import solve_collection

    s = default_scenario("arducopter").with_values(sensors={"positions_m": [[300.0, 60.0], [650.0, -50.0]]}, time={"slots": 160})
    col = solve_collection(s)
    assert np.allclose(col.positions_m[0], s.uavs.start_m) and np.allclose(col.positions_m[-1], s.uavs.end_m, atol=1e-6)


@pytest.fixture(scope="module")
def copter_run():
    # Without the POP holds (they are tested on this plan below, added by add_pop_holds).
    s = default_scenario("arducopter").with_values(
        sensors={"positions_m": [[300.0, 60.0], [650.0, -50.0]]}, time={"slots": 160}, positioning={"pop_hold_s": 0.0}
    )
    seen: list = []
    return s, make_plan(s, progress=seen.append), seen


@pytest.fixture(scope="module")
def copter_plan(copter_run):
    return copter_run[:2]


def test_every_repair_of_the_trajectories_is_said_as_it_is_decided(copter_run) -> None:
    """The repairs that plan.json lists were each reported on progress (a repair's search can
    take minutes), in the order they were made, before the trajectory solves they led to."""
    _, plan, seen = copter_run
    listed = [n for n in plan.summary["positioning_notes"] if n.startswith(("trajectory needed", "verification failed", "POPs re-optimised"))]
    assert listed, "this plan needs no repair; nothing tested"
    said = [(i, p.message.split("repair: ", 1)[1]) for i, p in enumerate(seen) if p.stage == "trajectory" and p.message.startswith("repair: ")]
    assert [m for _, m in said[: len(listed)]] == listed
    for i, _ in said:
        assert any(p.stage == "trajectory" and "building the convex programme" in p.message for p in seen[i + 1 :])


@pytest.fixture(scope="module")
def held_plan(copter_plan):
    s, plan = copter_plan
    s2 = s.with_values(positioning={"pop_hold_s": 2.0})
    return s2, add_pop_holds(replace(plan, scenario=s2))


def test_held_plan_stops_every_uav_at_its_pops_within_the_limits(copter_plan, held_plan) -> None:
    s, plan = held_plan
    tau = s.time.slot_s
    pos = plan.positions_m()
    before = {p.pop.slot: p.pop for p in copter_plan[1].sensors if p.pop}
    for sensor in plan.sensors:
        pop = sensor.pop
        assert pop is not None
        # At rest at the POP for the 2 s before the POP moment, at the positions the CRLB was planned for.
        for w in range(pop.slot - 2, pop.slot + 1):
            assert np.allclose(pos[:, w], pop.positions_m, atol=1e-9)
        assert any(np.allclose(pop.positions_m, b.positions_m) for b in before.values())
    v = np.diff(pos, axis=1) / tau
    # Time won back above the planning speed (0.66 x 10 m/s), never above the profile's share of
    # the limit (0.92 x 10 m/s: the rest is the time-keeper's headroom).
    cap = plan.summary["pop_hold_speed_cap_mps"]
    assert cap == pytest.approx(s.vehicle.plan_speed_share * s.uavs.max_speed_mps) and cap < s.uavs.max_speed_mps
    assert s.planning_speed_mps < np.linalg.norm(v, axis=-1).max() <= cap + 1e-9
    # The mission's ends are ramped as the holds are: every UAV leaves and lands from rest along a
    # jerk-limited ramp, which covers at most j t^3 / 6 in its first second (j: the ramps' share of
    # the jerk limit; to the warp's 10 ms integration grid).
    first_second = RAMP_SHARE * s.uavs.max_jerk_mps3 * tau**3 / 6.0 * (1 + 1e-3)
    step = np.linalg.norm(np.diff(pos, axis=1), axis=-1)
    assert step[:, 0].max() <= first_second and step[:, -1].max() <= first_second
    assert np.linalg.norm(np.diff(v, axis=1), axis=-1).max() / tau <= s.uavs.max_accel_mps2 + 1e-6
    for w in range(pos.shape[1]):
        for n in (1, 2):
            assert math.dist(pos[n, w], pos[0, w]) <= s.uavs.max_range_m + 1e-6
        for i, k in itertools.combinations(range(3), 2):
            assert math.dist(pos[i, w], pos[k, w]) >= s.uavs.min_separation_m - 1e-6
    assert plan.summary["min_data_bits"] >= s.sensors.min_data_bits
    assert "pop_hold_curve_speeds" not in plan.summary


def test_the_held_plans_schedule_serves_its_poorest_sensor_no_worse_than_the_one_carried_along(copter_plan, held_plan, monkeypatch) -> None:
    """The holds re-time UAV 1's path; the schedule carried along by time (the plan slot at each
    new slot's middle) was made for the old timing. Each sensor's data is what its slots of the
    plan's schedule give on the flown path (the rate written out again here), and the poorest
    sensor gets at least what the carried schedule would give it there."""
    import mission.planner as planner

    s, plan = held_plan
    seen: list[np.ndarray] = []

    def recorded(sc, positions_m, schedule):  # type: ignore[no-untyped-def]
        seen.append(np.array(schedule))
        return schedule_for_path(sc, positions_m, schedule)

    monkeypatch.setattr(planner, "schedule_for_path", recorded)
    again = add_pop_holds(replace(copter_plan[1], scenario=s))
    assert len(seen) == 1 and np.array_equal(again.sensor_per_slot, plan.sensor_per_slot)
    u1 = plan.uavs[0].positions_m
    radio, centres = s.radio, s.sensor_positions_m()
    h = s.uavs.altitude_m - s.sensors.height_m

    def data_bits(sched: np.ndarray) -> np.ndarray:
        out = np.zeros(len(centres))
        for w, m in enumerate(sched, start=1):
            if m:
                d = math.dist(u1[w], centres[m - 1]) + s.sensors.uncertainty_radius_m
                out[m - 1] += s.time.slot_s * radio.bandwidth_hz * math.log2(1 + radio.snr_ref / (d * d + h * h) ** (radio.path_loss_exponent / 2))
        return out

    got = data_bits(np.asarray(plan.sensor_per_slot))
    assert_allclose([x.data_bits for x in plan.sensors], got, rtol=1e-9)
    assert plan.summary["min_data_bits"] == pytest.approx(got.min(), rel=1e-9)
    carried = data_bits(seen[0])
    assert got.min() >= carried.min() * (1 - 1e-12)
    assert plan.summary["pop_hold_rescheduled"] == (not np.array_equal(seen[0], plan.sensor_per_slot))
    # Made for another path: all but the last 10 slots to sensor 1. Carried along, sensor 2 gets
    # about those 10; solved again on the flown path, the poorer sensor gets more than twice that.
    poor = np.where(np.arange(1, s.time.slots + 1) <= s.time.slots - 10, 1, 2)
    seen.clear()
    mended = add_pop_holds(replace(copter_plan[1], scenario=s, sensor_per_slot=poor))
    carried = data_bits(seen[0])
    assert mended.summary["pop_hold_rescheduled"]
    assert mended.summary["min_data_bits"] > 2 * carried.min()
    assert_allclose([x.data_bits for x in mended.sensors], data_bits(np.asarray(mended.sensor_per_slot)), rtol=1e-9)

def test_the_hold_speed_cap_is_the_profiles_share_of_the_limit(copter_plan) -> None:
    # The same plan re-timed for a vehicle that flies as written: no headroom kept back, the cap
    # is the whole speed limit.
    s, plan = copter_plan
    s2 = s.with_values(uavs={"profile": "paper"}, positioning={"pop_hold_s": 2.0})
    held = add_pop_holds(replace(plan, scenario=s2))
    assert held.summary["pop_hold_speed_cap_mps"] == pytest.approx(s2.uavs.max_speed_mps)
    assert np.linalg.norm(np.diff(held.positions_m(), axis=1), axis=-1).max() / s2.time.slot_s <= s2.uavs.max_speed_mps + 1e-9


def test_every_uav_keeps_speed_acceleration_range_and_separation(copter_plan) -> None:
    s, plan = copter_plan
    tau, amax = s.time.slot_s, s.uavs.max_accel_mps2
    pos = plan.positions_m()
    assert pos.shape == (3, 161, 2)
    for n in range(3):
        v = [(pos[n, w] - pos[n, w - 1]) / tau for w in range(1, 161)]
        assert max(math.hypot(*x) for x in v) <= s.planning_speed_mps + 1e-6
        assert max(math.hypot(*(v[k] - v[k - 1])) for k in range(1, 160)) / tau <= amax + 1e-6
        # The mission starts and ends with every UAV at rest (hovering at its launch or landing point).
        assert math.hypot(*v[0]) <= amax * tau / 2 + 1e-6 and math.hypot(*v[-1]) <= amax * tau / 2 + 1e-6
    for w in range(161):
        for n in (1, 2):
            assert math.dist(pos[n, w], pos[0, w]) <= s.uavs.max_range_m + 1e-6
        for i, k in itertools.combinations(range(3), 2):
            assert math.dist(pos[i, w], pos[k, w]) >= s.uavs.min_separation_m - 1e-6
    # UAV 1 leaves the auxiliaries a share of the acceleration for their moves between POPs.
    v1 = np.diff(pos[0], axis=0) / tau
    assert np.linalg.norm(np.diff(v1, axis=0), axis=1).max() / tau <= amax * s.optimiser.collector_accel_share + 1e-6


def test_pops_are_on_the_trajectories(copter_plan) -> None:
    _, plan = copter_plan
    pos = plan.positions_m()
    for sensor in plan.sensors:
        assert sensor.pop is not None and sensor.crlb_m2 is not None and np.isfinite(sensor.crlb_m2)
        assert np.allclose(sensor.pop.positions_m, pos[:, sensor.pop.slot])

