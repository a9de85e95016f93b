"""mission.optimise.aux_paths: the auxiliaries' path programme, on cases solved by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.optimise.aux_paths import AuxPathProblem, solve_aux_paths


def problem(w: int, start: tuple[float, float], end: tuple[float, float], **kw: object) -> AuxPathProblem:
    """One auxiliary around UAV 1 hovering at the origin, its offsets fixed at both ends."""
    base = dict(
        u1_m=np.zeros((w + 1, 2)),
        key_slots=np.array([0, w]),
        key_offsets_m=np.array([[start, end]], float),
        range_m=100.0,
        speed_m=50.0,
        sep_m=0.0,
        accel_step_m=math.inf,
        shifts_m=(),
        timing_weight=10.0,
    )
    base.update(kw)
    return AuxPathProblem(**base)  # type: ignore[arg-type]


def solve(p: AuxPathProblem, direction: tuple[float, float] = (1.0, 0.0)):
    dirs = np.broadcast_to(np.array(direction, float), (p.slots + 1, 1, 2)).copy()
    return solve_aux_paths(p, dirs, np.zeros((p.slots + 1, 0, 2)), [])


def test_free_flight_is_the_straight_line_at_constant_speed() -> None:
    # Minimum acceleration with nothing binding: every second difference zero.
    got = solve(problem(10, (20.0, 0.0), (0.0, 20.0)))
    want = np.linspace([20.0, 0.0], [0.0, 20.0], 11)
    assert got.status == "Solved"
    assert np.allclose(got.offsets_m[:, 0], want, atol=1e-5)
    assert max(got.worst_slack_m.values()) < 1e-6


def test_a_speed_shortfall_is_the_distance_beyond_what_the_limit_covers() -> None:
    # 28.28 m in 10 slots at 2 m a slot: whatever the path, the steps beyond 2 m add up to at
    # least 28.28 - 20 m, and the straight line's do exactly.
    p = problem(10, (20.0, 0.0), (0.0, 20.0), speed_m=2.0)
    got = solve(p)
    steps = np.linalg.norm(np.diff(got.offsets_m[:, 0], axis=0), axis=1)
    assert np.maximum(steps - 2.0, 0.0).sum() == pytest.approx(20.0 * math.sqrt(2) - 20.0, abs=1e-4)
    assert got.worst_slack_m["speed"] >= (20.0 * math.sqrt(2) - 20.0) / 10 - 1e-6


def test_separation_keeps_the_path_on_its_side_of_uav1() -> None:
    # From east to west of UAV 1, 5 m north of it at both ends; the linearised separation keeps
    # every offset at least 10 m north (the direction given), where the free line stays at 5 m.
    got = solve(problem(20, (20.0, 5.0), (-20.0, 5.0), sep_m=10.0), direction=(0.0, 1.0))
    assert got.offsets_m[1:-1, 0, 1].min() >= 10.0 - 1e-6
    assert got.worst_slack_m["separation from UAV 1"] == pytest.approx(5.0, abs=1e-4)  # the ends, fixed at 5 m
    free = solve(problem(20, (20.0, 5.0), (-20.0, 5.0), sep_m=-1e6))
    assert np.allclose(free.offsets_m[:, 0, 1], 5.0, atol=1e-5)


def test_range_and_acceleration_hold_at_every_slot() -> None:
    # A half turn around UAV 1 at 30 m within a 31 m range, from rest to rest at 1 m a slot^2.
    p = problem(40, (30.0, 0.0), (-30.0, 0.0), range_m=31.0, sep_m=25.0, accel_step_m=1.0)
    ref = np.column_stack([np.cos(np.linspace(0, math.pi, 41)), np.sin(np.linspace(0, math.pi, 41))])
    got = solve_aux_paths(p, ref[:, None, :], np.zeros((41, 0, 2)), [])
    o = got.offsets_m[:, 0]
    assert np.linalg.norm(o, axis=1).max() <= 31.0 + 1e-6
    assert np.linalg.norm(o, axis=1).min() >= 25.0 - 1e-6
    assert np.linalg.norm(o[2:] - 2 * o[1:-1] + o[:-2], axis=1).max() <= 1.0 + 1e-6
    assert np.linalg.norm(o[1] - o[0]) <= 0.5 + 1e-6 and np.linalg.norm(o[-1] - o[-2]) <= 0.5 + 1e-6


def test_a_soft_key_moves_exactly_as_far_as_the_speed_limit_needs() -> None:
    # Out 30 m and back in 5 + 5 slots at 5 m a slot: 25 m is as far as it gets, so the middle
    # key, free to move at a cost per metre, comes 5 m in, on the line, and the path flies at
    # the limit every slot with no slack; held fixed, the same key needs 10 m of speed slack.
    keys = dict(key_slots=np.array([0, 5, 10]), key_offsets_m=np.array([[[0.0, 0.0], [30.0, 0.0], [0.0, 0.0]]]), speed_m=5.0)
    got = solve(problem(10, (0.0, 0.0), (0.0, 0.0), **keys, soft_keys=np.array([1]), soft_key_weight=3000.0))
    o = got.offsets_m[:, 0]
    assert o[5] == pytest.approx([25.0, 0.0], abs=1e-5)
    assert np.linalg.norm(np.diff(o, axis=0), axis=1) == pytest.approx(np.full(10, 5.0), abs=1e-5)
    assert max(got.worst_slack_m.values()) < 1e-6
    assert o[0] == pytest.approx([0.0, 0.0], abs=1e-7) and o[-1] == pytest.approx([0.0, 0.0], abs=1e-7)
    fixed = solve(problem(10, (0.0, 0.0), (0.0, 0.0), **keys))
    steps = np.linalg.norm(np.diff(fixed.offsets_m[:, 0], axis=0), axis=1)
    assert fixed.offsets_m[5, 0] == pytest.approx([30.0, 0.0], abs=1e-6)
    assert np.maximum(steps - 5.0, 0.0).sum() == pytest.approx(10.0, abs=1e-4)


def test_a_soft_key_no_limit_presses_on_stays_where_it_is() -> None:
    # 20 m out in 5 slots at 5 m a slot has time to spare: the key is not moved, though the
    # smoothness objective would rather it came in.
    keys = dict(key_slots=np.array([0, 5, 10]), key_offsets_m=np.array([[[0.0, 0.0], [20.0, 0.0], [0.0, 0.0]]]), speed_m=5.0)
    got = solve(problem(10, (0.0, 0.0), (0.0, 0.0), **keys, soft_keys=np.array([1]), soft_key_weight=3000.0))
    assert got.offsets_m[5, 0] == pytest.approx([20.0, 0.0], abs=1e-6)
