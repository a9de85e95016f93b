"""A synthetic UAV 1 trajectory: a smooth detour through the sensors, for tests and benchmarks.

Sub-problem 2 only needs *some* feasible UAV 1 trajectory (W + 1, 2). This one is built without
any optimiser, so the positioning code can be tested on its own: a centripetal Catmull-Rom curve
from the launch point through every sensor centre (nearest-neighbour order) to the landing
point, flown at V_max on the open legs and slowing down near each sensor (where sub-problem 1
would linger to upload data). It reaches V_max and turns at speed, which is what makes the
auxiliary trajectories hard.
"""

from __future__ import annotations

import numpy as np

from mission.errors import InfeasibleError
from mission.scenario import Scenario


def _visit_order(start_m: np.ndarray, sensors_m: np.ndarray) -> np.ndarray:
    """Nearest-neighbour visiting order of the sensors from the start: short and deterministic."""
    left = list(range(sensors_m.shape[0]))
    order = []
    here = start_m
    while left:
        d = [float(np.linalg.norm(sensors_m[j] - here)) for j in left]
        j = left.pop(int(np.argmin(d)))
        order.append(j)
        here = sensors_m[j]
    return np.asarray(order, dtype=int)


def _catmull_rom_m(points_m: np.ndarray, per_segment: int) -> np.ndarray:
    """Dense samples of the centripetal Catmull-Rom curve through points (K, 2); (≈ K * per_segment, 2).

    Centripetal parametrisation (alpha = 1/2) never forms cusps or self-loops between points."""
    p = np.vstack([2 * points_m[0] - points_m[1], points_m, 2 * points_m[-1] - points_m[-2]])
    out = [points_m[:1]]
    for i in range(1, p.shape[0] - 2):
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        t0 = 0.0
        t1 = t0 + max(np.linalg.norm(p1 - p0), 1e-9) ** 0.5
        t2 = t1 + max(np.linalg.norm(p2 - p1), 1e-9) ** 0.5
        t3 = t2 + max(np.linalg.norm(p3 - p2), 1e-9) ** 0.5
        t = np.linspace(t1, t2, per_segment + 1)[1:, None]
        a1 = (t1 - t) / (t1 - t0) * p0 + (t - t0) / (t1 - t0) * p1
        a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
        a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
        b1 = (t2 - t) / (t2 - t0) * a1 + (t - t0) / (t2 - t0) * a2
        b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
        out.append((t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2)
    return np.vstack(out)


def synthetic_uav1_trajectory(
    scenario: Scenario,
    *,
    pass_offset_m: float = 0.0,
    slow_speed_mps: float = 1.0,
) -> np.ndarray:
    """UAV 1 positions at the slot boundaries, shape (W + 1, 2), speed <= V_max in every slot.

    The curve passes `pass_offset_m` to the side of each sensor centre (0: right over it). The
    speed profile is v(s) = min(V_max, slow_speed + a |s - s_j|) with s_j the arc length of the
    nearest sensor passage and `a` (1/s) found by bisection so that the flight takes exactly T.
    Raises InfeasibleError when the curve is longer than V_max T."""
    w = scenario.time.slots
    tau = scenario.time.slot_s
    v_max = scenario.uavs.max_speed_mps
    start = np.asarray(scenario.launch_points_m()[0], dtype=float)
    end = np.asarray(scenario.landing_points_m()[0], dtype=float)
    sensors = scenario.sensor_positions_m()
    order = _visit_order(start, sensors)
    via = sensors[order].copy()
    if pass_offset_m:
        # Shift each passage sideways, perpendicular to the chord through its neighbours.
        pts = np.vstack([start, via, end])
        chord = pts[2:] - pts[:-2]
        normal = np.column_stack([-chord[:, 1], chord[:, 0]]) / np.maximum(np.linalg.norm(chord, axis=1), 1e-9)[:, None]
        via = via + pass_offset_m * normal
    points = np.vstack([start, via, end])
    curve = _catmull_rom_m(points, per_segment=400)
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length_m = float(s[-1])
    duration_s = w * tau
    if length_m > v_max * duration_s * (1 - 1e-9):
        raise InfeasibleError(
            f"synthetic UAV 1 path is {length_m:.0f} m, longer than V_max T = {v_max * duration_s:.0f} m"
        )
    # Arc length of each sensor passage: the curve point nearest to it.
    s_via = np.array([s[np.argmin(np.linalg.norm(curve - p, axis=1))] for p in via])
    dist_to_via = np.min(np.abs(s[:, None] - s_via[None, :]), axis=1) if s_via.size else np.full(s.shape, np.inf)

    def flight_time_s(accel_per_s: float) -> float:
        v = np.minimum(v_max, slow_speed_mps + accel_per_s * dist_to_via)
        vm = 0.5 * (v[1:] + v[:-1])
        return float(np.sum(seg / vm))

    lo, hi = 1e-6, 1e6  # time falls as the "acceleration" grows: bisection in log space
    if flight_time_s(lo) < duration_s:
        lo_ok = True  # even the slowest profile is fast enough: hover the rest at the end
    else:
        lo_ok = False
        for _ in range(200):
            mid = np.sqrt(lo * hi)
            if flight_time_s(mid) > duration_s:
                lo = mid
            else:
                hi = mid
    accel = lo if lo_ok else hi
    v = np.minimum(v_max, slow_speed_mps + accel * dist_to_via)
    t = np.concatenate([[0.0], np.cumsum(seg / (0.5 * (v[1:] + v[:-1])))])
    times = np.arange(w + 1) * tau
    x = np.interp(times, t, curve[:, 0])
    y = np.interp(times, t, curve[:, 1])
    out = np.column_stack([x, y])
    out[0], out[-1] = start, end
    return out


__all__ = ["synthetic_uav1_trajectory"]
