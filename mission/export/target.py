"""The time-keeper's target in Python (pure): `mission/ardupilot/wsn_timekeeper.lua`'s law, a C1
cubic in time through every timed point of a tracked mission at its planned time, at rest at holds
and at both ends (a point repeated is a stop), elsewhere the slope of the chord through its two
neighbours. The exporter checks its kept points against it (`off_tangent_knots`), the prediction
(`mission.export.predicted`) flies it, and the mock's tests hold the Lua script to it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mission.ardupilot import is_timing_mark
from mission.geo import LocalFrame
from mission.items import MAV_CMD_NAV_SCRIPT_TIME, MissionItem

#: A point within this of its neighbour (m) is the same point: a stop. A repeated point comes back
#: within millimetres of 1e-7 degrees; the plan's slow creep over a sensor (0.1-0.5 m a slot) is
#: motion, and a stop there put 7 m/s^2 into the target where the plan leaves the creep.
_SAME_POINT_M = 0.05
#: Commands below this id are navigation commands (MAV_CMD_NAV_LAST).
_NAV_LAST = 95


@dataclass(frozen=True, kw_only=True)
class TimedPoint:
    """One timed point of a tracked mission: local position (m), planned arrival and departure (s)."""

    xy_m: np.ndarray
    arrive_s: float
    depart_s: float


def timed_points(items: Sequence[MissionItem], frame: LocalFrame) -> list[TimedPoint]:
    """The timed navigation items after the first NAV_SCRIPT_TIME, as the time-keeper reads them."""
    out: list[TimedPoint] = []
    mark: MissionItem | None = None
    after = False
    for it in items:
        if it.command == MAV_CMD_NAV_SCRIPT_TIME:
            after = True
        elif after and is_timing_mark(it):
            mark = it
        elif after and it.command < _NAV_LAST:
            if mark is not None:
                xy = np.asarray(frame.to_local(np.array([it.x, it.y], float) / 1e7), float).reshape(2)
                out.append(TimedPoint(xy_m=xy, arrive_s=float(mark.param2), depart_s=max(float(mark.param2), float(mark.param3))))
            mark = None
    return out


def tangents(points: Sequence[TimedPoint]) -> np.ndarray:
    """The target's velocity at every timed point (N, 2), m/s: zero at a hold, at a repeated
    point and at both ends, else the chord through the two neighbours."""
    v = np.zeros((len(points), 2))
    for k in range(1, len(points) - 1):
        a, p, b = points[k - 1], points[k], points[k + 1]
        held = p.depart_s > p.arrive_s + 0.05
        apart = np.linalg.norm(p.xy_m - a.xy_m) > _SAME_POINT_M and np.linalg.norm(b.xy_m - p.xy_m) > _SAME_POINT_M
        dt = b.arrive_s - a.depart_s
        if not held and apart and dt > 0.05:
            v[k] = (b.xy_m - a.xy_m) / dt
    return v


def target_track(points: Sequence[TimedPoint], t_s: np.ndarray) -> np.ndarray:
    """The time-keeper's target positions (..., 2) at mission times t_s (held at either end)."""
    t = np.asarray(t_s, float)
    out = np.empty(t.shape + (2,))
    if not points:
        out[...] = np.nan
        return out
    v = tangents(points)
    out[...] = points[0].xy_m
    flat_t, flat = t.reshape(-1), out.reshape(-1, 2)
    for k in range(1, len(points)):
        a, b = points[k - 1], points[k]
        T = max(0.05, b.arrive_s - a.depart_s)
        on = (flat_t >= a.depart_s) & (flat_t < b.arrive_s)
        u = np.clip((flat_t[on] - a.depart_s) / T, 0.0, 1.0)[:, None]
        u2, u3 = u * u, u * u * u
        flat[on] = (2 * u3 - 3 * u2 + 1) * a.xy_m + (u3 - 2 * u2 + u) * T * v[k - 1] + (-2 * u3 + 3 * u2) * b.xy_m + (u3 - u2) * T * v[k]
        flat[(flat_t >= b.arrive_s)] = b.xy_m
    return out


def plan_velocity_mps(points_m: np.ndarray, slot_s: float, boundary: int) -> np.ndarray:
    """The plan's own velocity at slot boundary `boundary` (2,): the central difference of its
    slot points (one-sided at the ends)."""
    lo, hi = max(boundary - 1, 0), min(boundary + 1, len(points_m) - 1)
    return (points_m[hi] - points_m[lo]) / ((hi - lo) * slot_s)


def off_tangent_knots(points: Sequence[TimedPoint], plan_m: np.ndarray, slot_s: float, tolerance_mps: float) -> set[int]:
    """Slot boundaries to keep so that the target's tangents come nearer the plan's velocity.

    A knot's chord tangent is the plan's velocity only when its neighbours are close: a kept
    point between a leg of 17 s and one of 1 s (a ramp out of a hold into a long straight) gets
    the long leg's mean speed, and the cubic on the short leg then brakes or speeds up in a
    fraction of it (6-7 m/s^2 for a copter set to 3.75). For every interior knot that is not a
    stop and whose tangent is more than tolerance_mps off the plan's velocity there, the longer
    of its two legs is split: at its middle slot, or at the slot next to the knot when the leg
    is two slots long. Empty when every tangent is within the tolerance (or no leg can split)."""
    v = tangents(points)
    out: set[int] = set()
    for k in range(1, len(points) - 1):
        p = points[k]
        if not np.any(v[k]):
            continue  # a stop: at rest there, as the plan is
        here = int(round(p.arrive_s / slot_s))
        if np.linalg.norm(v[k] - plan_velocity_mps(plan_m, slot_s, here)) <= tolerance_mps:
            continue
        before = int(round((p.arrive_s - points[k - 1].depart_s) / slot_s))
        after = int(round((points[k + 1].arrive_s - p.depart_s) / slot_s))
        if max(before, after) < 2:
            continue
        if after >= before:
            out.add(here + max(1, after // 2))
        else:
            out.add(here - max(1, before // 2))
    return out


__all__ = ["TimedPoint", "off_tangent_knots", "plan_velocity_mps", "tangents", "target_track", "timed_points"]
