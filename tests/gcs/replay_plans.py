"""A hand-built 3-UAV plan a copter can fly on time (no optimiser): for the replay's tests.

UAV 1 flies east along y = 0 from (0, 0) to (360, 0) in 72 s: three moves of 120 m in 20 s, at
10 m/s with cosine speed ramps of 8 s (peak acceleration pi/2 x 10 / 8 = 2.0 m/s^2, inside
ArduCopter's 2.5), hovering 6 s over each of two sensors between them. The auxiliaries keep a fixed triangle with it, (0, +30) and (+25, -15)
(30 m and 29 m from UAV 1, 51 m apart), so every POP has a well-conditioned geometry. Sensor 1 is
served in slots 1-36, sensor 2 in slots 37-72; each sensor's POP is in the middle of its hover.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from mission.models import slot_speeds_mps, trajectory_energy_j, worst_case_crlb_m2, worst_case_rates_bps
from mission.plan import Plan, Pop, SensorPlan, UavPlan
from mission.scenario import default_scenario

OFFSETS_M = ((0.0, 0.0), (0.0, 30.0), (25.0, -15.0))
MOVE_M = 120.0
MOVE_S = 20.0
SENSORS_M = ((125.0, 8.0), (238.0, -6.0))
HOVER_S = 6
RAMP_S = 8.0
SLOTS = 72


def _move(t: np.ndarray, length: float, duration: float) -> np.ndarray:
    """Distance along a rest-to-rest move of `length` in `duration` with cosine ramps of RAMP_S."""
    v = length / (duration - RAMP_S)  # the ramps each cost half their time
    t = np.clip(t, 0.0, duration)
    r = RAMP_S
    up = v * (np.minimum(t, r) / 2 - r / (2 * math.pi) * np.sin(math.pi * np.minimum(t, r) / r))
    mid = v * np.clip(t - r, 0.0, duration - 2 * r)
    te = np.clip(t - (duration - r), 0.0, r)
    down = v * (te / 2 + r / (2 * math.pi) * np.sin(math.pi * te / r))
    return up + mid + down


def gentle_plan() -> Plan:
    scenario = default_scenario().with_values(
        time={"slots": SLOTS, "slot_s": 1.0},
        uavs={"end_m": [3 * MOVE_M, 0.0], "max_speed_mps": 15.0},
        sensors={"positions_m": [list(p) for p in SENSORS_M]},
    )
    t = np.arange(SLOTS + 1, dtype=float)
    # move, hover, move, hover, move
    x = np.zeros(SLOTS + 1)
    starts = [0.0, MOVE_S + HOVER_S, 2 * (MOVE_S + HOVER_S)]
    for t0 in starts:
        x += _move(t - t0, MOVE_M, MOVE_S)
    uav1 = np.column_stack([x, np.zeros_like(x)])
    paths = [uav1 + np.asarray(o) for o in OFFSETS_M]
    pos = np.stack(paths)
    sched = np.array([1] * (SLOTS // 2) + [2] * (SLOTS // 2))
    rates = worst_case_rates_bps(scenario, uav1[1:])
    sc = scenario
    sensors = []
    for m, (centre, t_hover) in enumerate(zip(SENSORS_M, (starts[1] - HOVER_S / 2, starts[2] - HOVER_S / 2))):
        slot = int(round(t_hover))
        bits = float(rates[m][sched == m + 1].sum())
        crlb = float(
            worst_case_crlb_m2(
                pos[:, slot],
                np.asarray(centre),
                radius_m=sc.sensors.uncertainty_radius_m,
                height_diff_m=sc.uavs.altitude_m - sc.sensors.height_m,
                range_noise_std_m=sc.positioning.range_noise_std_m,
            )
        )
        sensors.append(
            SensorPlan(
                id=m + 1,
                estimate_m=np.asarray(centre),
                uncertainty_radius_m=sc.sensors.uncertainty_radius_m,
                data_bits=bits,
                data_bits_relaxed=bits,
                pop=Pop(slot=slot, t_s=float(slot), positions_m=pos[:, slot].copy()),
                crlb_m2=crlb,
            )
        )
    uavs = tuple(
        UavPlan(
            id=i + 1,
            role="collector" if i == 0 else "auxiliary",
            positions_m=pos[i],
            altitude_m=sc.uavs.altitude_m,
            energy_j=float(trajectory_energy_j(pos[i], 1.0, sc.propulsion)),
            max_speed_mps=float(slot_speeds_mps(pos[i], 1.0).max()),
        )
        for i in range(3)
    )
    return Plan(scenario=scenario, uavs=uavs, sensor_per_slot=sched, sensors=tuple(sensors), summary={"hand_built": True})


def copy_plan_dir(src: Path, dst: Path) -> Path:
    """A fresh copy of an exported plan folder (plan.json, missions, scripts/), without the
    outputs of earlier flights, so each test flies its own."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("replay", "flight", "replay.json", "check.json"))
    return dst
