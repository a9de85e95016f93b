"""Scenario -> Plan: sub-problem 1, then sub-problem 2, assembled into the plan artefact."""

from __future__ import annotations

import numpy as np

from mission.optimise.collection import CollectionResult, solve_collection
from mission.optimise.positioning import PositioningResult, solve_positioning
from mission.plan import Plan, SensorPlan, UavPlan
from mission.progress import ProgressCallback, no_progress
from mission.scenario import Scenario


def collection_summary(result: CollectionResult) -> dict[str, object]:
    """The figures of sub-problem 1 that plan.json reports."""
    return {
        "min_data_bits": result.min_data_bits,
        "min_data_bits_relaxed": float(result.data_bits_relaxed.min()),
        "min_data_bits_rounded": float(result.data_bits_rounded.min()),
        "rounding": result.rounding,
        "uav1_energy_j": result.energy_j,
        "energy_budget_j": result.energy_budget_j,
        "uav1_energy_slack_j": result.energy_slack_j,
        "uav1_max_speed_mps": result.max_speed_mps,
        "active_constraints": list(result.active_constraints),
        "bcd_iterations": result.iterations,
        "bcd_history_bits": list(result.history_bits),
        "initial_trajectory": result.initial,
        "initial_trajectory_results_bits": dict(result.starts),
        "sca_steps": result.sca_steps,
        "sca_solver_failures": result.sca_failures,
    }


def positioning_summary(result: PositioningResult) -> dict[str, object]:
    """The figures of sub-problem 2 that plan.json reports."""
    d = result.diagnostics
    return {
        "mean_crlb_m2": result.mean_crlb_m2,
        "pso_mean_crlb_m2": d.pso_mean_crlb_m2,
        "polished_mean_crlb_m2": d.polished_mean_crlb_m2,
        "pso_restart_cost": d.pso_restart_cost,
        "positioning_notes": list(d.repair_actions),
        "energy_slack_j": d.energy_slack_j,
    }


def make_plan(scenario: Scenario, *, progress: ProgressCallback = no_progress) -> Plan:
    """Optimise a scenario into a plan. Raises InfeasibleError naming the constraint."""
    col = solve_collection(scenario, progress=progress)
    uav1 = UavPlan(
        id=1,
        role="collector",
        positions_m=col.positions_m,
        altitude_m=scenario.uavs.altitude_m,
        energy_j=col.energy_j,
        max_speed_mps=col.max_speed_mps,
    )
    pos = None
    if scenario.uavs.count >= 3:  # 2D TDoA needs three UAVs; with fewer only UAV 1 is planned
        pos = solve_positioning(scenario, col.positions_m, progress=progress)
        uavs = (uav1,) + tuple(
            UavPlan(
                id=n + 1,
                role="auxiliary",
                positions_m=pos.positions_m[n],
                altitude_m=scenario.uavs.altitude_m,
                energy_j=float(pos.energy_j[n]),
                max_speed_mps=float(pos.max_speed_mps[n]),
            )
            for n in range(1, scenario.uavs.count)
        )
    else:
        uavs = (uav1,)
    est = scenario.sensor_positions_m()
    sensors = tuple(
        SensorPlan(
            id=j + 1,
            estimate_m=np.asarray(est[j]),
            uncertainty_radius_m=scenario.sensors.uncertainty_radius_m,
            data_bits=float(col.data_bits[j]),
            data_bits_relaxed=float(col.data_bits_relaxed[j]),
            pop=pos.pops[j] if pos is not None else None,
            crlb_m2=float(pos.crlb_m2[j]) if pos is not None else None,
        )
        for j in range(est.shape[0])
    )
    return Plan(
        scenario=scenario,
        uavs=uavs,
        sensor_per_slot=col.sensor_per_slot,
        sensors=sensors,
        summary={**collection_summary(col), **(positioning_summary(pos) if pos is not None else {})},
    )
