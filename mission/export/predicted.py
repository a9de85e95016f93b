"""What the vehicles will fly, from the missions alone, before the flight (pure): the range and
separation the flight checks judge, so a plan whose missions would lose a limit is caught at
export rather than in the air.

A mission with timing marks (a vehicle that keeps time onboard) is flown along the time-keeper's
target (`mission.export.target`: `mission/ardupilot/wsn_timekeeper.lua`'s law in Python; the
timed points are the thinning's, within a metre of the plan at every slot, the target too). Any other
mission is flown leg by leg at the planned times (the thinning's own model), straight and at one
speed per leg.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mission.export.items import UavMission
from mission.export.target import TimedPoint, target_track, timed_points
from mission.geo import LocalFrame
from mission.plan import Plan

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
