"""Which points of a path a copter should get as waypoints (pure).

ArduCopter flies no leg faster than the peak of its own rest-to-rest S-curve (leg_speed_factor
of mission.export.copter_legs.leg_peak_mps: a 15 m leg tops out near 3.7 m/s, a 40 m one near
7 m/s at the stock 2.5 m/s^2 and 1 m/s^3), so the greedy thinning's habit of ending a leg
wherever the tolerance runs out, and then taking the short rest of the way to the next forced
point as a leg of its own, is what makes a copter late: on the arducopter preset's plan the
late arrivals were all on legs of 7-30 m next to a hold. This chooses the kept points between
consecutive stops by dynamic programming instead: every leg keeps the planned points within
the position tolerance (the greedy's rule), and the cost of a leg is one waypoint plus a
penalty for each second the leg's own speed limit makes it slower than the plan over it.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping

import numpy as np

from mission.export.copter_legs import CopterLegs, leg_peak_mps

#: Cost of a second of lateness a leg's speed limit forces, in waypoints.
LATENESS_WEIGHT = 20.0
#: A tie-break among equally fast choices: (SHORT_LEG_M / length)^2 times this, per leg.
SHORT_LEG_WEIGHT = 0.01
SHORT_LEG_M = 50.0


def _leg_late_s(length_m: float, plan_s: float, model: CopterLegs, cap_mps: float) -> float:
    """Seconds a copter needs beyond the plan's time over a leg flown at its own speed limit.
    (Adding the ramps from and to rest at stops was tried: the replays came out no better.)"""
    if length_m <= 1e-6:
        return 0.0
    v = min(cap_mps, model.speed_cap_mps, model.leg_speed_factor * leg_peak_mps(length_m, model.accel_mps2, model.jerk_mps3))
    return max(0.0, length_m / v - plan_s)


def _within(points_m: np.ndarray, a: np.ndarray, b: np.ndarray, tol_m: float) -> bool:
    """All points within tol_m of the segment a-b."""
    if points_m.shape[0] == 0:
        return True
    d = b - a
    length2 = float(d @ d)
    rel = points_m - a
    if length2 <= 1e-12:
        off = rel
    else:
        s = np.clip(rel @ d / length2, 0.0, 1.0)
        off = rel - s[:, None] * d
    return bool(np.einsum("ij,ij->i", off, off).max() <= tol_m * tol_m)


def copter_kept_points(
    points_m: np.ndarray,
    times_s: np.ndarray,
    stops: Collection[int],
    runs: Mapping[int, tuple[int, int]],
    *,
    position_m: float,
    model: CopterLegs,
    cap_mps: float,
) -> set[int]:
    """The boundaries to keep between stops (forced points and hover starts, with `runs` from
    thinning.hover_runs: a stop that starts a hover is left at its end) so that every leg keeps
    the planned points within position_m of it and the legs' own speed limits cost the least
    time."""
    pts = np.asarray(points_m, float)
    t = np.asarray(times_s, float)
    order = sorted(set(int(s) for s in stops))
    keep: set[int] = set()
    for s0, s1 in zip(order[:-1], order[1:]):
        a = runs[s0][0] if s0 in runs else s0
        if a >= s1:
            continue
        idx = np.arange(a, s1 + 1)
        n = idx.size
        # Where the vehicle is sent for each boundary: a hover's anchor (as thin_path does).
        at = pts[idx].copy()
        if s0 in runs:
            at[0] = pts[runs[s0][1]]
        if s1 in runs:
            at[-1] = pts[runs[s1][1]]
        best = np.full(n, math.inf)
        back = np.full(n, -1, dtype=int)
        best[0] = 0.0
        for k in range(1, n):
            end = at[k]
            for i in range(k - 1, -1, -1):
                if not math.isfinite(best[i]):
                    continue
                start = at[i]
                if not _within(pts[idx[i] + 1 : idx[k]], start, end, position_m):
                    continue
                length = float(np.hypot(*(end - start)))
                late = _leg_late_s(length, float(t[idx[k]] - t[idx[i]]), model, cap_mps)
                # Of choices that cost no time, the one with no short leg: a margin for the corners.
                cost = best[i] + 1.0 + LATENESS_WEIGHT * late + SHORT_LEG_WEIGHT * (SHORT_LEG_M / max(length, 1e-3)) ** 2
                if cost < best[k]:
                    best[k], back[k] = cost, i
        k = n - 1
        while k > 0 and back[k] >= 0:
            k = int(back[k])
            if k > 0:
                keep.add(int(idx[k]))
    return keep


__all__ = ["LATENESS_WEIGHT", "copter_kept_points"]
