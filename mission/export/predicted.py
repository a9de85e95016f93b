"""What the vehicles will fly, from the missions alone, before the flight (pure): the range and
separation the flight checks judge, so a plan whose missions would lose a limit is caught at
export rather than in the air.

A mission with timing marks (a vehicle that keeps time onboard) is flown along the time-keeper's
target: `target_track` is `mission/ardupilot/wsn_timekeeper.lua`'s law in Python, a C1 cubic in
time through every timed point at its planned time, at rest at holds and at both ends (a point
repeated is a stop), elsewhere the slope of the chord through its two neighbours (the timed
points are the thinning's: within a metre of the plan at every slot, the target too). Any other
mission is flown leg by leg at the planned times (the thinning's own model), straight and at one
speed per leg.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mission.ardupilot import is_timing_mark
from mission.export.items import UavMission
from mission.geo import LocalFrame
from mission.items import MAV_CMD_NAV_SCRIPT_TIME, MissionItem
from mission.plan import Plan

#: A point within this of its neighbour (m) is the same point: a stop.
_SAME_POINT_M = 0.5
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


def _tangents(points: Sequence[TimedPoint]) -> np.ndarray:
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
    v = _tangents(points)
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


def flown_track(mission: UavMission, frame: LocalFrame, t_s: np.ndarray, *, slot_s: float) -> np.ndarray:
    """Where the mission flies its UAV at mission times t_s (..., 2): the time-keeper's target
    for a tracked mission, else the kept points at their planned times, straight between."""
    points = timed_points(mission.items, frame)
    if points:
        return target_track(points, t_s)
    knots_t: list[float] = []
    knots_xy: list[np.ndarray] = []
    for v in mission.path.vertices:
        knots_t.append(v.index * slot_s)
        knots_xy.append(np.asarray(v.position_m, float))
        if v.depart_index != v.index:
            knots_t.append(v.depart_index * slot_s)
            knots_xy.append(np.asarray(v.position_m, float))
    kt = np.asarray(knots_t)
    kxy = np.stack(knots_xy)
    return np.stack([np.interp(t_s, kt, kxy[:, 0]), np.interp(t_s, kt, kxy[:, 1])], axis=-1)


@dataclass(frozen=True, kw_only=True)
class PredictedFlight:
    """Largest predicted distance of each auxiliary to UAV 1 at the slot boundaries (m, in UAV
    order from UAV 2) and when (s); smallest distance between any two UAVs (m) and when (s)."""

    range_m: tuple[float, ...]
    range_t_s: tuple[float, ...]
    separation_m: float
    separation_t_s: float

    def lost(self, max_range_m: float, min_separation_m: float) -> list[str]:
        """The limits the prediction loses, one phrase each (empty: none)."""
        out = [
            f"uavs.max_range_m {max_range_m:g} m: UAV {n + 2} is predicted {r:.1f} m from UAV 1 at {t:g} s"
            for n, (r, t) in enumerate(zip(self.range_m, self.range_t_s))
            if r > max_range_m
        ]
        if self.separation_m < min_separation_m:
            out.append(f"uavs.min_separation_m {min_separation_m:g} m: two UAVs are predicted {self.separation_m:.1f} m apart at {self.separation_t_s:g} s")
        return out


def predicted_flight(plan: Plan, missions: Sequence[UavMission]) -> PredictedFlight | None:
    """The prediction's figures at the plan's slot boundaries; None for a single UAV."""
    if len(missions) < 2:
        return None
    frame = LocalFrame.at(plan.scenario.area.home)
    times = plan.times_s()
    at = np.stack([flown_track(m, frame, times, slot_s=plan.slot_s) for m in missions])
    rng = np.linalg.norm(at[1:] - at[:1], axis=-1)
    sep, sep_t = np.inf, 0.0
    for i in range(at.shape[0]):
        for j in range(i + 1, at.shape[0]):
            d = np.linalg.norm(at[i] - at[j], axis=-1)
            w = int(np.argmin(d))
            if d[w] < sep:
                sep, sep_t = float(d[w]), float(times[w])
    return PredictedFlight(
        range_m=tuple(float(r.max()) for r in rng),
        range_t_s=tuple(float(times[int(np.argmax(r))]) for r in rng),
        separation_m=sep,
        separation_t_s=sep_t,
    )


__all__ = ["PredictedFlight", "TimedPoint", "flown_track", "predicted_flight", "target_track", "timed_points"]
