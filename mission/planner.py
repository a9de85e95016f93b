"""Scenario -> Plan: sub-problem 1, then sub-problem 2, assembled into the plan artefact."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mission.errors import InfeasibleError
from mission.memory import check_estimate, guarded
from mission.models import slot_speeds_mps, trajectory_energy_j, worst_case_rates_bps
from mission.optimise.collection import CollectionResult, schedule_for_path, scheduled_sum, solve_collection
from mission.optimise.holds import warp_for_holds
from mission.optimise.positioning import PREVIOUS_SEARCH, PositioningOptions, PositioningResult, solve_positioning
from mission.plan import Plan, Pop, SensorPlan, UavPlan
from mission.progress import Progress, ProgressCallback, no_progress
from mission.scenario import Scenario


def collection_summary(result: CollectionResult) -> dict[str, object]:
    """The figures of sub-problem 1 that plan.json reports."""
    return {
        "min_data_bits": result.min_data_bits,
        "min_data_bits_relaxed": float(result.data_bits_relaxed.min()),
        "min_data_bits_rounded": float(result.data_bits_rounded.min()),
        "rounding": result.rounding,
        "schedule_gap": result.schedule_gap if math.isfinite(result.schedule_gap) else None,  # None: no MILP answer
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
    """Optimise a scenario into a plan. Raises InfeasibleError naming the constraint, and
    MemoryBoundError when planning would take more memory than optimiser.max_memory_mb."""
    check_estimate(scenario)
    progress = guarded(progress, scenario.optimiser.max_memory_mb)
    col = solve_collection(scenario, progress=progress)
    uav1 = UavPlan(
        id=1,
        role="collector",
        positions_m=col.positions_m,
        altitude_m=scenario.uavs.altitude_m,
        energy_j=col.energy_j,
        max_speed_mps=col.max_speed_mps,
    )
    if scenario.uavs.count < 3:  # 2D TDoA needs three UAVs; with fewer only UAV 1 is planned
        return _assemble(scenario, col, uav1, None)
    try:
        return _positioned(scenario, col, uav1, PositioningOptions(), progress)
    except InfeasibleError as exc:
        # The search as it was before its single-leg repairs and shorter polish finds, in a few
        # scenarios, POPs the defaults miss or paths that leave the holds more time: the last
        # resort, and its failure the error.
        progress(Progress(stage="positioning-fallback", step=0, total=1, message=f"{exc}; searching again with the previous repairs"))
        plan = _positioned(scenario, col, uav1, PREVIOUS_SEARCH, progress)
        return _noted(plan, f"the default search failed ({exc}); the previous search's plan is used")


def _noted(plan: Plan, why: str) -> Plan:
    """The plan with one more positioning note: why it is not the search's first choice."""
    return replace(plan, summary={**plan.summary, "positioning_notes": [*plan.summary["positioning_notes"], why]})


def _positioned(scenario: Scenario, col: CollectionResult, uav1: UavPlan, options: PositioningOptions, progress: ProgressCallback) -> Plan:
    """Sub-problem 2 with `options` on sub-problem 1's result `col`, and the POP holds."""
    pos = solve_positioning(scenario, col.positions_m, progress=progress, options=options)
    plan = _assemble(scenario, col, uav1, pos)
    if scenario.positioning.pop_hold_s > 0:
        try:
            plan = add_pop_holds(plan, progress=progress)
        except InfeasibleError as exc:
            # The better repair's paths can leave the hold warp too little time where the other
            # strategy's do not: its plan is the fallback, and its own failure the error.
            if pos.alternative is None:
                raise
            plan = add_pop_holds(_assemble(scenario, col, uav1, pos.alternative), progress=progress)
            plan = _noted(plan, f"the plan of mean CRLB {pos.mean_crlb_m2:.4g} m^2 failed the holds ({exc}); the other repair's is used")
    return plan


def _assemble(scenario: Scenario, col: CollectionResult, uav1: UavPlan, pos: PositioningResult | None) -> Plan:
    """The plan of sub-problem 1's result and (with three UAVs or more) sub-problem 2's."""
    if pos is not None:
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
    radii = scenario.sensor_radii_m()
    sensors = tuple(
        SensorPlan(
            id=j + 1,
            estimate_m=np.asarray(est[j]),
            uncertainty_radius_m=float(radii[j]),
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
        summary={
            **collection_summary(col),
            "min_requirement_share": requirement_share(scenario, col.data_bits),
            **(positioning_summary(pos) if pos is not None else {}),
        },
    )


def requirement_share(scenario: Scenario, data_bits: np.ndarray) -> float | None:
    """The least share of its own requirement any sensor uploads (None when none requires
    anything): what the plan maximises, read as a margin (>= 1 meets every requirement)."""
    need = scenario.sensor_min_data_bits()
    pos = need > 0
    return float((np.asarray(data_bits)[pos] / need[pos]).min()) if pos.any() else None




def add_pop_holds(plan: Plan, *, progress: ProgressCallback = no_progress) -> Plan:
    """The plan re-timed so every UAV holds positioning.pop_hold_s at each POP
    (mission.optimise.holds): paths, schedule and POP times warped, data, energy and speeds
    recomputed. Raises InfeasibleError when the holds cannot be won back within the limits."""
    sc = plan.scenario
    pops = [s.pop for s in plan.sensors if s.pop is not None]
    if not pops:
        return plan
    progress(Progress(stage="holds", step=0, total=1, message=f"re-timing for {sc.positioning.pop_hold_s:g} s holds at {len(pops)} POPs"))
    profile = sc.vehicle
    # The copter ramps into and out of every hold at its own limits; the re-timed plan flies no
    # faster than the profile's share of the speed limit, so an onboard time-keeper has the rest
    # to win back what corners and ramps cost it in flight.
    warp_cap_mps = profile.plan_speed_share * sc.uavs.max_speed_mps
    warp = warp_for_holds(
        plan.positions_m(),
        plan.sensor_per_slot,
        np.array([p.slot for p in pops]),
        slot_s=plan.slot_s,
        hold_s=sc.positioning.pop_hold_s,
        max_speed_mps=warp_cap_mps,
        # without an acceleration limit the ramps are (all but) instant
        accel_mps2=sc.uavs.max_accel_mps2 if math.isfinite(sc.uavs.max_accel_mps2) else 1e9,
        jerk_mps3=sc.uavs.max_jerk_mps3,
    )
    new_slot = dict(zip([p.slot for p in pops], (int(x) for x in warp.pop_slots)))
    tau = plan.slot_s
    sched, rescheduled = schedule_for_path(sc, warp.positions_m[0], warp.sensor_per_slot)
    data = tau * scheduled_sum(worst_case_rates_bps(sc, warp.positions_m[0, 1:]), sched)
    need = sc.sensor_min_data_bits()
    if np.any(data < need):
        j = int(np.argmax(need - data))
        raise InfeasibleError(
            f"POP holds: after re-timing for the holds sensor '{sc.sensor_ids()[j]}' uploads {data[j] / 1e6:.3f} Mbit < "
            f"its required {need[j] / 1e6:g} Mbit; lower positioning.pop_hold_s"
        )
    energy = trajectory_energy_j(warp.positions_m, tau, sc.propulsion)
    speed = slot_speeds_mps(warp.positions_m, tau).max(axis=1)
    uavs = tuple(
        replace(u, positions_m=warp.positions_m[n], energy_j=float(energy[n]), max_speed_mps=float(speed[n]))
        for n, u in enumerate(plan.uavs)
    )
    if (energy > sc.uavs.energy_budget_j).any():
        n = int(np.argmax(energy - sc.uavs.energy_budget_j))
        raise InfeasibleError(
            f"POP holds: after re-timing UAV {n + 1} needs {energy[n] / 1e3:.2f} kJ > uavs.energy_budget_j "
            f"{sc.uavs.energy_budget_j / 1e3:.2f} kJ; lower positioning.pop_hold_s"
        )
    sensors = tuple(
        replace(
            s,
            data_bits=float(data[j]),
            pop=None if s.pop is None else Pop(slot=new_slot[s.pop.slot], t_s=new_slot[s.pop.slot] * tau, positions_m=s.pop.positions_m),
        )
        for j, s in enumerate(plan.sensors)
    )
    summary = dict(plan.summary)
    summary.update(
        {
            "min_data_bits_before_holds": summary.get("min_data_bits"),
            "min_data_bits": float(data.min()),
            "min_requirement_share": requirement_share(sc, data),
            "uav1_energy_j": float(energy[0]),
            "uav1_energy_slack_j": float(sc.uavs.energy_budget_j - energy[0]),
            "uav1_max_speed_mps": float(speed[0]),
            "pop_hold_s": warp.hold_s,
            "pop_hold_speed_levels_mps": [float(r) for r in warp.speed_levels_mps],
            "pop_hold_speed_cap_mps": warp_cap_mps,
            "pop_hold_rescheduled": rescheduled,
        }
    )
    progress(Progress(stage="holds", step=1, total=1, message=f"holds added; top speed {warp.max_speed_mps:.2f} m/s"))
    return replace(plan, uavs=uavs, sensor_per_slot=sched, sensors=sensors, summary=summary)
