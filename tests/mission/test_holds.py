"""mission.optimise.holds: the time warp that puts holds at the POPs and ramps the mission's ends."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mission.errors import InfeasibleError
from mission.optimise.holds import RAMP_SHARE, ramp_duration_s, scurve_fraction, warp_for_holds
from mission.plan import schedule_runs

W = 120
SPEED = 5.0


def parallel_paths() -> np.ndarray:
    """Three UAVs flying east side by side at 5 m/s (auxiliaries 20 m north and south), from
    rest to rest at 1 m/s^2 as plans do."""
    mid = np.arange(W) + 0.5
    x = np.concatenate([[0.0], np.cumsum(np.minimum(SPEED, np.minimum(mid, W - mid)))])
    return np.stack([np.column_stack([x, np.full(W + 1, dy)]) for dy in (0.0, 20.0, -20.0)])


def test_ramp_and_scurve_by_hand() -> None:
    # dv = 8 at a = 2.5, j = 1: beyond the knee a^2 / j = 6.25, so dv / a + a / j = 5.7 s, jerk 2.5 s
    assert ramp_duration_s(8.0, 2.5, 1.0) == pytest.approx((5.7, 2.5))
    # dv = 4 below the knee: two jerk phases of sqrt(dv / j) = 2 s
    assert ramp_duration_s(4.0, 2.5, 1.0) == pytest.approx((4.0, 2.0))
    t = np.linspace(0.0, 5.7, 58)
    f = scurve_fraction(t, 5.7, 2.5)
    assert f[0] == 0.0 and f[-1] == pytest.approx(1.0) and np.all(np.diff(f) >= 0)
    assert scurve_fraction(np.array([2.85]), 5.7, 2.5)[0] == pytest.approx(0.5)  # symmetric
    # In the jerk phase the speed is j t^2 / 2: at 1 s, 0.5 of the 8 m/s change's 8 -> 1/16.
    assert scurve_fraction(np.array([1.0]), 5.7, 2.5)[0] == pytest.approx(0.5 / 8.0)


def test_holds_keep_the_geometry_and_stop_every_uav_at_its_pop() -> None:
    pos = parallel_paths()
    sched = np.array([1] * 60 + [2] * 60)
    warp = warp_for_holds(pos, sched, np.array([70, 30]), slot_s=1.0, hold_s=2.0, max_speed_mps=10.0, accel_mps2=2.5, jerk_mps3=1.0)
    new = warp.positions_m
    assert new.shape == pos.shape
    assert np.allclose(new[:, 0], pos[:, 0]) and np.allclose(new[:, -1], pos[:, -1])
    # In the caller's order; each hold ends on a whole slot and the POPs stay in order.
    p70, p30 = (int(x) for x in warp.pop_slots)
    assert p30 < p70
    for old, now in ((30, p30), (70, p70)):
        for w in range(now - 2, now + 1):  # at rest over the 2 s before the POP moment
            assert np.allclose(new[:, w], pos[:, old], atol=1e-9)
    # One warp for all: the formation (20 m apart) is the planned one at every boundary, and the
    # path is the same line (same length, never backwards).
    assert np.allclose(new[1] - new[0], [0.0, 20.0]) and np.allclose(new[2] - new[0], [0.0, -20.0])
    step = np.diff(new[0, :, 0])
    assert np.all(step >= -1e-9) and step.sum() == pytest.approx(pos[0, -1, 0])
    # Within the speed limit, and speed changes within the ramps' acceleration (0.9 of 2.5, plus
    # what the slot sampling of an S-curve adds).
    assert warp.max_speed_mps <= 10.0 + 1e-9 and warp.max_speed_mps > SPEED  # time was won back
    assert np.abs(np.diff(step)).max() <= 2.5 + 1e-9
    # The schedule is warped with the paths: one window per sensor, every slot served.
    assert [(m, b - a + 1) for m, a, b in schedule_runs(warp.sensor_per_slot)][0][0] == 1
    assert len(schedule_runs(warp.sensor_per_slot)) == 2 and (warp.sensor_per_slot > 0).all()


def test_holds_that_cannot_be_won_back_name_the_limit() -> None:
    pos = parallel_paths()
    with pytest.raises(InfeasibleError, match=r"POP holds: .*uavs.max_speed_mps"):
        warp_for_holds(pos, np.ones(W, int), np.array([20, 50, 80]), slot_s=1.0, hold_s=10.0, max_speed_mps=5.5, accel_mps2=2.5, jerk_mps3=1.0)


def test_no_pop_or_no_hold_changes_nothing() -> None:
    pos = parallel_paths()
    warp = warp_for_holds(pos, np.ones(W, int), np.array([0, W]), slot_s=1.0, hold_s=2.0, max_speed_mps=10.0, accel_mps2=2.5, jerk_mps3=1.0)
    assert np.array_equal(warp.positions_m, pos) and warp.hold_s == 0.0


def curve_paths() -> np.ndarray:
    """One UAV at 6 m/s: 180 m east, a half circle of radius 40 m, 180 m back west (from and to
    rest at 1 m/s^2); the middle of the first straight is its POP."""
    r, v = 40.0, 6.0
    length = 180.0 + math.pi * r + 180.0
    w = int(math.ceil(length / v)) + 12
    mid = np.arange(w) + 0.5
    s = np.concatenate([[0.0], np.cumsum(np.minimum(v, np.minimum(mid, w - mid)))])
    s *= length / s[-1]

    def at(d: float) -> tuple[float, float]:
        if d <= 180.0:
            return d, 0.0
        if d <= 180.0 + math.pi * r:
            a = (d - 180.0) / r
            return 180.0 + r * math.sin(a), r - r * math.cos(a)
        return 180.0 - (d - 180.0 - math.pi * r), 2 * r

    return np.array([[at(float(d)) for d in s]])



def on_arc_speeds(p: np.ndarray) -> np.ndarray:
    """Slot speeds of curve_paths' UAV (m per 1 s slot) where it is on the half circle (x beyond
    180 m, y strictly between the circle's ends)."""
    step = np.linalg.norm(np.diff(p[0], axis=0), axis=1)
    a, b = p[0, :-1], p[0, 1:]
    inside = (a[:, 0] > 185.0) & (b[:, 0] > 185.0) & (a[:, 1] > 5.0) & (b[:, 1] < 75.0)
    return step[inside]


def test_a_turn_keeps_the_plans_time_and_the_straights_win_it_back() -> None:
    pos = curve_paths()
    w = pos.shape[1] - 1
    warp = warp_for_holds(pos, np.ones(w, int), np.array([15]), slot_s=1.0, hold_s=2.0, max_speed_mps=20.0, accel_mps2=2.5, jerk_mps3=1.0)
    assert np.allclose(warp.positions_m[:, 0], pos[:, 0]) and np.allclose(warp.positions_m[:, -1], pos[:, -1])
    planned = on_arc_speeds(pos)
    arc = on_arc_speeds(warp.positions_m)
    # The half circle turns 6 m/s / 40 m = 8.6 degrees a slot, above TURN_RAD: flown at the
    # plan's own speed there (rate 1: neither sped up nor slowed; new slots fall between the
    # plan's points, so the chords are a hair shorter).
    assert arc.size > 10 and arc.max() <= planned.max() + 1e-6 and arc.min() >= planned.min() - 0.05
    # ...and the time the hold costs is won back on the straights, faster than the plan.
    assert warp.max_speed_mps > planned.max() + 0.5


def abrupt_paths(speed_mps: float = SPEED) -> np.ndarray:
    """parallel_paths' formation at speed_mps from the first slot to the last: paths that leave
    the launch point and reach the landing point far faster than a copter starts and stops."""
    x = speed_mps * np.arange(W + 1.0)
    return np.stack([np.column_stack([x, np.full(W + 1, dy)]) for dy in (0.0, 20.0, -20.0)])


def test_the_mission_ends_are_ramped_from_and_to_rest() -> None:
    pos = abrupt_paths()
    accel, jerk = 2.5, 1.0
    warp = warp_for_holds(pos, np.ones(W, int), np.array([40, 80]), slot_s=1.0, hold_s=2.0, max_speed_mps=10.0, accel_mps2=accel, jerk_mps3=jerk)
    new = warp.positions_m
    assert np.allclose(new[:, 0], pos[:, 0]) and np.allclose(new[:, -1], pos[:, -1])
    step = np.linalg.norm(np.diff(new, axis=1), axis=-1)  # (N, W), m per 1 s slot
    # By hand: from rest, a jerk-limited start at the ramps' share of the jerk limit covers at
    # most j t^3 / 6 in its first t seconds: 0.15 m in the first slot, 1.2 m in the first two
    # (the plan itself flies 5 m in each). The landing is the mirror image. (To 0.1 %: the warp
    # integrates its ramps on a 10 ms grid.)
    j = RAMP_SHARE * jerk
    for k in (1, 2):
        bound = j * k**3 / 6.0 * (1 + 1e-3)
        assert step[:, :k].sum(axis=1).max() <= bound
        assert step[:, -k:].sum(axis=1).max() <= bound
    # Every UAV starts and ends at rest within the ramps' acceleration, not at the plan's 5 m/s.
    assert step[:, 0].max() < 0.05 * SPEED and step[:, -1].max() < 0.05 * SPEED
    assert np.abs(np.diff(step, axis=1)).max() <= accel + 1e-9


def test_the_warp_never_flies_faster_than_the_cap_it_is_given() -> None:
    pos = parallel_paths()
    args = dict(slot_s=1.0, hold_s=5.0, accel_mps2=2.5, jerk_mps3=1.0)
    pops = np.array([40, 80])
    free = warp_for_holds(pos, np.ones(W, int), pops, max_speed_mps=20.0, **args)  # type: ignore[arg-type]
    need = free.max_speed_mps  # what winning back two 5 s holds and their stops takes
    assert need > SPEED + 1.0
    # A cap just above that binds (the warp flies up to it, no further); a cap below it is refused.
    cap = need + 0.01
    capped = warp_for_holds(pos, np.ones(W, int), pops, max_speed_mps=cap, **args)  # type: ignore[arg-type]
    slot_speeds = np.linalg.norm(np.diff(capped.positions_m, axis=1), axis=-1) / args["slot_s"]
    assert slot_speeds.max() <= cap + 1e-9 and capped.max_speed_mps <= cap + 1e-9
    assert slot_speeds.max() > cap - 0.1
    assert (capped.speed_levels_mps <= cap + 1e-9).all()
    with pytest.raises(InfeasibleError, match=r"POP holds: .*uavs.max_speed_mps"):
        warp_for_holds(pos, np.ones(W, int), pops, max_speed_mps=need - 0.05, **args)  # type: ignore[arg-type]


def test_two_close_pops_across_a_turn_keep_the_time_they_need() -> None:
    """Three UAVs east at 6.6 m/s that turn 8 degrees a slot over plan slots 200-231 (above
    TURN_RAD: that stretch keeps the plan's time), with two POPs 18 s apart inside the turn. The
    18 s between them cannot be sped up, and the stops into the holds and the starts out of them
    add to it; the straights before win the time back. Each hold's end lies on a whole slot, and
    the segment between the two POPs must get every slot it needs at the cap."""
    w = 250
    turn = np.where((np.arange(w) >= 200) & (np.arange(w) < 232), math.radians(8.0), 0.0)
    head = np.cumsum(turn)
    line = np.vstack([[0.0, 0.0], np.cumsum(6.6 * np.column_stack([np.cos(head), np.sin(head)]), axis=0)])
    pos = np.stack([line + [0.0, 30.0 * n] for n in range(3)])
    pops = np.array([43, 96, 138, 207, 225])
    warp = warp_for_holds(pos, np.ones(w, int), pops, slot_s=1.0, hold_s=2.0, max_speed_mps=9.2, accel_mps2=2.5, jerk_mps3=1.0)
    assert warp.max_speed_mps <= 9.2 + 1e-9
    new = warp.positions_m
    for old, now in zip(pops, warp.pop_slots):
        for k in range(int(now) - 2, int(now) + 1):
            assert np.allclose(new[:, k], pos[:, old], atol=1e-9)
    # The 18 plan seconds between the last two POPs, with a stop and a start, take longer than 18 s.
    gap = int(warp.pop_slots[4] - warp.pop_slots[3])
    assert gap - 2 > 18
    assert np.allclose(new[:, -1], pos[:, -1]) and np.all(np.diff(warp.plan_clock_s) >= -1e-12)


def slowing_paths(cruise_mps: float = 8.0, decel_mps2: float = 2.0) -> np.ndarray:
    """One UAV as the optimiser leaves it: from rest and to rest at decel_mps2 with no jerk
    limit (the speed changes at once at the ramps' ends), cruise_mps between, 200 slots."""
    w = 200
    t = np.arange(w) + 0.5
    ramp = cruise_mps / decel_mps2
    v = np.minimum(cruise_mps, decel_mps2 * np.minimum(t, w - t))
    v[(t > ramp) & (t < w - ramp)] = cruise_mps
    x = np.concatenate([[0.0], np.cumsum(v)])
    return np.stack([np.column_stack([x, np.zeros(w + 1)])])


def test_the_optimisers_own_stop_at_the_landing_becomes_a_jerk_limited_one() -> None:
    """The plan's last 4 s slow from 8 m/s at 2 m/s^2 starting at once (an infinite jerk). The
    warp's end ramp flies that part at its own S-curve: the acceleration moves between slots by
    no more than the ramps' jerk allows (0.9 m/s^3 over a 1 s slot, plus the slot averaging),
    where a ramp in rate kept the plan's jump (2 m/s^2 within one slot)."""
    pos = slowing_paths()
    w = pos.shape[1] - 1
    warp = warp_for_holds(pos, np.ones(w, int), np.array([100]), slot_s=1.0, hold_s=2.0, max_speed_mps=10.0, accel_mps2=2.5, jerk_mps3=1.0)
    speed = np.linalg.norm(np.diff(warp.positions_m[0], axis=0), axis=-1)
    accel = np.diff(speed)
    for part in (accel[:20], accel[-20:]):  # the launch and the landing
        assert np.abs(np.diff(part)).max() <= RAMP_SHARE * 1.0 * 1.25
        assert np.abs(part).max() <= RAMP_SHARE * 2.5 + 1e-6
    assert speed[-1] < 0.2 and speed[0] < 0.2



def test_a_slowed_slot_next_to_a_pop_does_not_shorten_the_ramp_out_of_its_hold() -> None:
    """The paths of a field plan (examples/field, before its holds): at its first POP the slot
    after it is held back (a turn), the straight beyond is sped up to win the hold back, and the
    ramp out of the hold is timed from that first slot. The acceleration repair used to lower
    that very slot's rate, which shortened the ramp and made the step onto the straight larger
    each round: 3.2 m/s in a 1 s slot against 2.5 m/s^2, flown at 10.3 m/s against 10 by the mock."""
    d = np.load(Path(__file__).parents[1] / "data" / "holds" / "field_prehold.npz")
    warp = warp_for_holds(
        d["positions_m"], d["sensor_per_slot"], d["pop_slots"], slot_s=1.0, hold_s=2.0, max_speed_mps=9.2, accel_mps2=2.5, jerk_mps3=1.0
    )
    speed = np.linalg.norm(np.diff(warp.positions_m, axis=1), axis=-1)
    assert warp.max_speed_mps > speed.max() - 1e-9 > 8.0  # the straights do win the holds back
    assert np.abs(np.diff(speed, axis=1)).max() <= 2.5 + 1e-6


def test_a_warp_made_again_reuses_only_segments_whose_rate_caps_it_did_not_change(monkeypatch: pytest.MonkeyPatch) -> None:
    """The field plan's acceleration repair lowers the rate caps of a few slots and warps again;
    the segments whose caps it did not change (within their ramps' reach) are reused with the
    profiles they remember. The warp is the one made with every segment new, bit for bit, and
    the reuse did happen (fewer segments made)."""
    import mission.optimise.holds as holds

    d = np.load(Path(__file__).parents[1] / "data" / "holds" / "field_prehold.npz")
    made = []
    real = holds._Segment.__init__

    def counted(self, *args, **kwargs) -> None:  # noqa: ANN001, ANN002, ANN003
        made.append(1)
        real(self, *args, **kwargs)

    monkeypatch.setattr(holds._Segment, "__init__", counted)
    warps, counts = [], []
    for reuse in (True, False):
        monkeypatch.setattr(holds, "_REUSE_SEGMENTS", reuse)
        made.clear()
        warps.append(warp_for_holds(
            d["positions_m"], d["sensor_per_slot"], d["pop_slots"], slot_s=1.0, hold_s=2.0, max_speed_mps=9.2, accel_mps2=2.5, jerk_mps3=1.0
        ))
        counts.append(len(made))
    segments = d["pop_slots"].size + 1
    assert counts[1] >= 2 * segments  # the repair warped again
    assert counts[0] < counts[1]
    for name in ("positions_m", "sensor_per_slot", "pop_slots", "speed_levels_mps", "plan_clock_s"):
        assert np.array_equal(getattr(warps[0], name), getattr(warps[1], name)), name
