"""Hand-built plans for the exporter's tests and benchmark (no optimiser involved).

`synthetic_plan` has the shape of a real one: UAV 1 on a smooth curve from (0, 0) past the five
paper sensors to (1000, 0), speeds up to 25 m/s (27 for the auxiliaries) with smooth (cosine) speed
ramps, hovering 12 s at sensors 2 and 4; two auxiliary UAVs circling UAV 1 at 15 to 30 m (launch and land 15 m north
and south of it, as the scenario's defaults say) and hovering when it hovers; a nearest-sensor
schedule and one POP per sensor at the slot where UAV 1 is closest to it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline

from mission.models import slot_speeds_mps, trajectory_energy_j
from mission.plan import Plan, Pop, SensorPlan, UavPlan
from mission.scenario import default_scenario

# Curve control points: start, near each paper sensor, end. Hover at the 2nd and 4th sensor.
_CONTROL_M = np.array(
    [[0.0, 0.0], [150.0, 100.0], [320.0, -140.0], [500.0, 180.0], [700.0, -100.0], [860.0, 120.0], [1000.0, 0.0]]
)
_HOVER_AT = (2, 4)  # indices into _CONTROL_M
HOVER_S = 12.0
RAMP_S = 3.0


def _curve(samples: int = 20000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense points (samples, 2) of a C2 spline through the control points, their arc length
    (samples,), and the arc length of every control point."""
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(_CONTROL_M, axis=0), axis=1))]
    spline = CubicSpline(chord, _CONTROL_M, axis=0, bc_type="natural")
    u = np.linspace(0.0, chord[-1], samples)
    pts = spline(u)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    return pts, arc, np.interp(chord, u, arc)


def _ramp_distance(t: np.ndarray, duration: float, v_peak: float) -> np.ndarray:
    """Distance after t of a move of `duration` with cosine ramps of RAMP_S up and down."""
    r = RAMP_S
    t = np.clip(t, 0.0, duration)
    up = v_peak * (np.minimum(t, r) / 2 - r / (2 * math.pi) * np.sin(math.pi * np.minimum(t, r) / r))
    mid = v_peak * np.clip(t - r, 0.0, duration - 2 * r)
    te = np.clip(t - (duration - r), 0.0, r)
    down = v_peak * (te / 2 + r / (2 * math.pi) * np.sin(math.pi * te / r))
    return up + mid + down


def synthetic_plan(*, slots: int = 100, slot_s: float = 1.0, uavs: int = 3) -> Plan:
    """A plan of `slots` slots of `slot_s` (the default is the paper's 100 x 1 s)."""
    scenario = default_scenario().with_values(time={"slots": slots, "slot_s": slot_s}, uavs={"count": uavs})
    total_s = slots * slot_s
    pts, arc, arc_ctrl = _curve()
    stops = [0.0] + [arc_ctrl[i] for i in _HOVER_AT] + [arc[-1]]
    move_lengths = np.diff(stops)
    move_s = total_s - HOVER_S * len(_HOVER_AT)
    # Every move takes its length / V_peak plus one ramp time, all at the same peak speed.
    v_peak = move_lengths.sum() / (move_s - RAMP_S * len(move_lengths))
    durations = move_lengths / v_peak + RAMP_S
    t = np.arange(slots + 1) * slot_s
    s = np.zeros_like(t)
    moving = np.zeros_like(t)  # moving time elapsed, drives the auxiliaries' circling
    t0 = 0.0
    for k, (length, dur) in enumerate(zip(move_lengths, durations)):
        s = np.where(t >= t0, stops[k] + _ramp_distance(t - t0, dur, v_peak), s)
        moving = np.where(t >= t0, np.clip(t - t0, 0, dur) + durations[:k].sum(), moving)
        t0 += dur + (HOVER_S if k < len(_HOVER_AT) else 0.0)
    s[-1] = arc[-1]
    u1 = np.column_stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])])
    u1[0], u1[-1] = _CONTROL_M[0], _CONTROL_M[-1]

    phase = moving / durations.sum()  # 0 -> 1 over the moving time, frozen while hovering
    radius = 15.0 + 15.0 * np.sin(math.pi * phase)
    paths = [u1]
    for k in range(1, uavs):
        # Auxiliary k starts and ends north (odd k) or south (even k) of UAV 1, like the scenario's
        # launch and landing points, and turns once around it; pairs sit on opposite sides.
        side = 1.0 if k % 2 else -1.0
        step = (k + 1) // 2
        theta = side * math.pi / 2 + 2 * math.pi * phase
        r = radius * step
        paths.append(u1 + np.column_stack([r * np.cos(theta), r * np.sin(theta)]))
    positions = np.stack(paths)

    sensors_m = scenario.sensor_positions_m()
    d = np.linalg.norm(u1[1:, None, :] - sensors_m[None, :, :], axis=2)  # (W, M), slot w at u1[w]
    nearest = d.argmin(axis=1)
    schedule = np.where(d.min(axis=1) < 90.0, nearest + 1, 0)

    sensors = []
    for j in range(sensors_m.shape[0]):
        slot = int(np.linalg.norm(u1 - sensors_m[j], axis=1).argmin())
        sensors.append(
            SensorPlan(
                id=j + 1,
                estimate_m=sensors_m[j],
                uncertainty_radius_m=scenario.sensors.uncertainty_radius_m,
                data_bits=2.0e7 + 1.0e6 * j,
                data_bits_relaxed=2.1e7 + 1.0e6 * j,
                pop=Pop(slot=slot, t_s=slot * slot_s, positions_m=positions[:, slot, :].copy()),
                crlb_m2=9.0 + j,
            )
        )
    uav_plans = tuple(
        UavPlan(
            id=n + 1,
            role="collector" if n == 0 else "auxiliary",
            positions_m=positions[n],
            altitude_m=scenario.uavs.altitude_m,
            energy_j=float(trajectory_energy_j(positions[n], slot_s, scenario.propulsion)),
            max_speed_mps=float(slot_speeds_mps(positions[n], slot_s).max()),
        )
        for n in range(uavs)
    )
    return Plan(
        scenario=scenario,
        uavs=uav_plans,
        sensor_per_slot=schedule.astype(int),
        sensors=tuple(sensors),
        summary={"synthetic": True, "v_peak_mps": float(v_peak)},
    )


def straight_plan(*, slots: int = 10, slot_s: float = 1.0, speed_mps: float = 10.0) -> Plan:
    """UAV 1 alone flying east at a constant speed, sensor 1 served in slots 3-5: figures by hand."""
    scenario = default_scenario().with_values(
        time={"slots": slots, "slot_s": slot_s},
        uavs={"count": 1, "end_m": [speed_mps * slots * slot_s, 0.0]},
        sensors={"positions_m": [[30.0, 20.0]]},
    )
    x = np.arange(slots + 1) * slot_s * speed_mps
    pos = np.column_stack([x, np.zeros_like(x)])
    schedule = np.zeros(slots, dtype=int)
    schedule[2:5] = 1  # slots 3, 4, 5: the window opens at boundary 2 (t = 2 tau)
    return Plan(
        scenario=scenario,
        uavs=(
            UavPlan(id=1, role="collector", positions_m=pos, altitude_m=scenario.uavs.altitude_m, energy_j=0.0,
                    max_speed_mps=speed_mps),
        ),
        sensor_per_slot=schedule,
        sensors=(
            SensorPlan(id=1, estimate_m=np.array([30.0, 20.0]), uncertainty_radius_m=10.0, data_bits=1.0,
                       data_bits_relaxed=1.0),
        ),
    )
