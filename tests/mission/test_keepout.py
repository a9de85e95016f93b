"""Paths kept out of no-fly zones: UAV 1's SCA, the routes it starts from, and the checks."""

from __future__ import annotations

import numpy as np
import pytest

from mission.geometry import path_clearance_m
from mission.optimise.collection import solve_collection, straight_trajectory
from mission.optimise.keepout import collector_keepout, keepout, passing_room_m
from mission.optimise.positioning import check_trajectories
from mission.scenario import default_scenario

FARM = {"name": "farm", "vertices_m": [[420, -80], [580, -80], [580, 80], [420, 80]], "margin_m": 10.0}


def test_uav1_keeps_the_zone_its_margin_and_room_for_an_auxiliary_on_every_segment() -> None:
    base = default_scenario()
    sc = base.with_values(area={"nofly": [FARM]})
    want = 10.0 + sc.uavs.tracking_margin_m + passing_room_m(sc)
    assert passing_room_m(sc) == sc.uavs.min_separation_m + 2 * sc.uavs.tracking_margin_m
    assert collector_keepout(sc).clearance_m.tolist() == [want]
    assert keepout(sc).clearance_m.tolist() == [10.0 + sc.uavs.tracking_margin_m]
    # The straight start crosses the farm; the route round it does not.
    assert path_clearance_m(straight_trajectory(base), np.array(FARM["vertices_m"]))[0] == 0.0
    assert path_clearance_m(straight_trajectory(sc), np.array(FARM["vertices_m"]))[0] >= want - 1e-6
    got = solve_collection(sc)
    clear, _ = path_clearance_m(got.positions_m, np.array(FARM["vertices_m"]))
    assert clear >= want - 1e-4
    # The detour costs UAV 1 little of its data: the zone lies between sensors, not on them.
    free = solve_collection(base)
    assert free.min_data_bits * 0.97 <= got.min_data_bits <= free.min_data_bits * (1 + 1e-6)


def test_the_trajectory_check_finds_a_segment_through_a_zone() -> None:
    sc = default_scenario().with_values(area={"nofly": [FARM]}, uavs={"count": 1})
    line = straight_trajectory(default_scenario().with_values(uavs={"count": 1}))
    bad = check_trajectories(sc, line[None])
    assert any(b.startswith("no-fly zones: UAV 1") and "'farm'" in b for b in bad)
    assert not any(b.startswith("no-fly") for b in check_trajectories(sc, straight_trajectory(sc)[None]))


@pytest.mark.parametrize("count", [1, 3])
def test_a_zone_beside_the_launch_point_cuts_the_clearance_to_what_the_launch_has(count: int) -> None:
    near = {"name": "hut", "vertices_m": [[-20, 40], [20, 40], [20, 60], [-20, 60]], "margin_m": 5.0}
    sc = default_scenario().with_values(area={"nofly": [near]}, uavs={"count": count})
    launch_gap = min(float(np.min(np.abs(40 - sc.launch_points_m()[:, 1]))), 1e9)
    ko = collector_keepout(sc)
    assert ko.clearance_m.max() <= launch_gap
    assert ko.clearance_m.min() >= 5.0  # validation keeps the launch points outside the margin
