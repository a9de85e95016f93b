"""The paper's figures as numbers: pure computations over scenarios and plans.

Each study returns a frozen dataclass of arrays and figures; `gcs.report` draws them and
writes the report. The multi-run studies (two deployments, T, E_max) are sweep runs
(`reproduction_runs`), planned by the sweep machinery; this module turns their plans into
numbers and gathers the paper's claims (`claims`), each judged by a criterion of
`mission.claims`.

Shapes: W slots, M sensors, N UAVs; positions (N, W + 1, 2) or (W + 1, 2) for UAV 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mission.claims import (
    AT_RANGE,
    fit_r2,
    make_claim,
    combined_verdict,
    BCD_DROP_REL,
    Claim,
    FAR_FACTOR,
    FASTER_REL,
    LINEAR_R2,
    METER_M,
    METRES_ORDER_M,
    NEAREST_SHARE,
    PROPORTIONAL_SLACK,
    PSO_GAP,
    SERVICE_RATIO,
    SIMILAR_M,
    SIMILAR_SPEED,
    STATUSES,
    Verdict,
    combine,
    judge_approach,
    judge_bcd,
    judge_binds,
    judge_coverage,
    judge_data_growth,
    judge_data_near,
    judge_data_requirement,
    judge_decreasing,
    judge_energy_speed,
    judge_far_sensor,
    judge_faster,
    judge_linear,
    judge_link,
    judge_meter_level,
    judge_nearest_best,
    judge_nearest_scheduled,
    judge_noise_bound,
    judge_noise_log,
    judge_pso,
    judge_service,
    judge_similar,
    judge_sleep,
    judge_spread,
    sigma_for_error_m,
)
from mission.errors import InfeasibleError, SolverError
from mission.localise import monte_carlo
from mission.models import (
    propulsion_parts_w,
    slot_speeds_mps,
    tdoa_crlb_m2,
    trajectory_energy_j,
    worst_case_rates_bps,
)
from mission.optimise.collection import TrajectoryStep, min_energy_j, schedule_lp, straight_trajectory, visit_trajectory
from mission.optimise.positioning import PositioningOptions, reference_positioning, solve_positioning
from mission.plan import Plan
from mission.scenario import Scenario
from mission.sweep import SweepRun, make_run

# --- the reproduction's settings -----------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ReproductionSettings:
    """Grid sizes and trials; `quick` trades resolution for a run that fits in a test, and leaves
    out the checks that need minutes (`left_out_checks` names them)."""

    quick: bool
    distances_m: tuple[float, ...]  # Fig. 3
    distance_trials: int
    noise_std_m: tuple[float, ...]  # Fig. 14
    noise_trials: int
    horizons_s: tuple[float, ...]  # Figs. 8-9
    energy_factors: tuple[float, ...]  # Figs. 10-11: E_max = factor x least feasible energy
    energy_paper_j: tuple[float, ...]  # plus the paper's own budgets (500 and 700 kJ), which it compares
    second_deployment_seed: int  # Fig. 7: random five-sensor layout
    angle_step_deg: float  # Fig. 3: auxiliary angle grid
    pso_seeds: tuple[int, ...]  # Figs. 5, 13: the paper's single swarm, once per seed
    pso_reference_paper: bool  # Fig. 13: the large-budget optimum on the paper scenario (about a minute)
    bcd_trace_iterations: int  # BCD steps traced without the planner's stop at a step that loses data
    far_sensor_m: float = 100.0  # Fig. 14: the moved sensor's distance from UAV 1's path (Fig. 3's far end)
    robustness_seeds: tuple[int, ...] = ()  # further random layouts the claims are checked on
    seed: int = 0


def reproduction_settings(quick: bool) -> ReproductionSettings:
    if quick:
        return ReproductionSettings(
            quick=True,
            distances_m=(10.0, 25.0, 40.0, 55.0, 70.0, 85.0, 100.0),
            distance_trials=400,
            noise_std_m=(0.1, 0.3, 1.0, 3.0),
            noise_trials=400,
            horizons_s=(50.0, 100.0, 200.0),
            energy_factors=(1.05, 1.3, 1.7),
            energy_paper_j=(500e3, 700e3),
            second_deployment_seed=1,
            angle_step_deg=10.0,
            pso_seeds=(1, 2, 3),
            pso_reference_paper=False,
            bcd_trace_iterations=4,
        )
    return ReproductionSettings(
        quick=False,
        distances_m=tuple(float(d) for d in range(10, 101, 10)),
        distance_trials=4000,
        noise_std_m=(0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0),
        noise_trials=4000,
        horizons_s=(50.0, 100.0, 200.0),
        energy_factors=(1.02, 1.1, 1.2, 1.35, 1.5, 1.7, 2.0, 2.3),
        energy_paper_j=(500e3, 700e3),
        second_deployment_seed=1,
        angle_step_deg=5.0,
        pso_seeds=(1, 2, 3, 4, 5, 6, 7, 8),
        pso_reference_paper=True,
        bcd_trace_iterations=12,
        robustness_seeds=(11, 12, 13, 14, 15, 16),
    )


def left_out_checks(settings: ReproductionSettings) -> tuple[str, ...]:
    """The checks these settings skip (a --quick run's), each named for the report."""
    out = []
    if not settings.robustness_seeds:
        out.append("the layout-dependent claims (Figs. 6-9, 12) on further random layouts: each verdict rests on the figures' layouts alone")
    if not settings.pso_reference_paper:
        out.append("Fig. 13: the PSO against the large-budget optimum on the paper scenario (about a minute of differential evolution)")
    return tuple(out)


def energy_label(budget_j: float) -> str:
    return f"E-{budget_j / 1e3:g}kJ"


def reproduction_runs(base: Scenario, settings: ReproductionSettings) -> tuple[SweepRun, ...]:
    """The sweep runs behind Figs. 6-13, labelled. Figs. 8-11 are about UAV 1 alone, so those
    runs set uavs.count = 1 and make_plan solves sub-problem 1 only (UAV 1's trajectory does not
    depend on the count)."""
    runs: list[SweepRun] = []

    def add(label: str, values: Sequence[tuple[str, Any]]) -> None:
        runs.append(make_run(len(runs), base, values, label=label))

    add("deployment-1", [])
    add("deployment-2", [("sensors.count", 5), ("sensors.seed", settings.second_deployment_seed)])
    slot_s = base.time.slot_s
    for t in settings.horizons_s:
        add(f"T-{t:g}", [("uavs.count", 1), ("time.slots", int(round(t / slot_s)))])
    e_min = min_energy_j(base)
    for f in settings.energy_factors:
        add(f"E-{f:g}x", [("uavs.count", 1), ("uavs.energy_budget_j", float(round(f * e_min, 1)))])
    for e in settings.energy_paper_j:
        add(energy_label(e), [("uavs.count", 1), ("uavs.energy_budget_j", float(e))])
    # One figure deployment could be luck: the layout-dependent claims are checked on more.
    for seed in settings.robustness_seeds:
        layout = [("sensors.count", 5), ("sensors.seed", seed)]
        add(f"layout-{seed}", layout)
        for t in settings.horizons_s:
            add(f"layout-{seed}-T-{t:g}", [("uavs.count", 1), *layout, ("time.slots", int(round(t / slot_s)))])
    return tuple(runs)


# --- Fig. 2: propulsion power ---------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class PowerCurve:
    speed_mps: np.ndarray  # (K,)
    blade_w: np.ndarray
    parasitic_w: np.ndarray
    induced_w: np.ndarray
    total_w: np.ndarray
    hover_w: float
    min_power_w: float
    min_power_speed_mps: float
    power_at_vmax_w: float


def power_curve(scenario: Scenario, speeds_mps: np.ndarray | None = None) -> PowerCurve:
    """Eq. 14 and its three parts from 0 to V_max."""
    v = np.linspace(0.0, scenario.uavs.max_speed_mps, 301) if speeds_mps is None else np.asarray(speeds_mps, float)
    blade, parasitic, induced = propulsion_parts_w(v, scenario.propulsion)
    total = blade + parasitic + induced
    k = int(np.argmin(total))
    vmax = scenario.uavs.max_speed_mps
    pv = sum(float(x) for x in propulsion_parts_w(vmax, scenario.propulsion))
    h = sum(float(x) for x in propulsion_parts_w(0.0, scenario.propulsion))
    return PowerCurve(
        speed_mps=v,
        blade_w=blade,
        parasitic_w=parasitic,
        induced_w=induced,
        total_w=total,
        hover_w=h,
        min_power_w=float(total[k]),
        min_power_speed_mps=float(v[k]),
        power_at_vmax_w=pv,
    )


# --- Fig. 3: RMSE against UAV 1's distance ------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class DistanceStudy:
    """RMSE (Monte Carlo) and sqrt(CRLB) for a sensor at horizontal distance d from UAV 1."""

    setup: str  # "re-placed": auxiliaries at their best angles for each d; "fixed": those for the nearest d, kept
    distance_m: np.ndarray  # (K,)
    rmse_m: np.ndarray  # (K,)
    sqrt_crlb_m: np.ndarray  # (K,)
    aux_angles_deg: np.ndarray  # (K, N - 1) angles of the auxiliaries (at R_max), from the sensor direction
    trials: int
    range_noise_std_m: float
    linear_r2: float
    quadratic_r2: float
    linear_coef: np.ndarray  # (2,) slope, intercept
    quadratic_coef: np.ndarray  # (3,)
    almost_linear: bool  # linear R^2 >= LINEAR_R2


DISTANCE_SETUPS = ("re-placed", "fixed")


def best_aux_angles(scenario: Scenario, uav1_m: np.ndarray, sensor_m: np.ndarray, step_deg: float) -> np.ndarray:
    """Auxiliary UAVs at R_max from UAV 1: the angles (rad, world frame) on a grid that minimise
    the CRLB at the sensor (N - 1 = 2 only: an exhaustive pair grid; more UAVs: spread evenly).
    Returns the auxiliaries' positions (N - 1, 2)."""
    n_aux = scenario.uavs.count - 1
    r = scenario.uavs.max_range_m
    dh = scenario.uavs.altitude_m - scenario.sensors.height_m
    if n_aux != 2:
        base = np.arctan2(*(sensor_m - uav1_m)[::-1])
        ang = base + np.pi + 2 * np.pi * (np.arange(n_aux) - (n_aux - 1) / 2) / (n_aux + 1)
        return uav1_m + r * np.column_stack([np.cos(ang), np.sin(ang)])
    grid = np.deg2rad(np.arange(0.0, 360.0, step_deg))
    a, b = np.meshgrid(grid, grid, indexing="ij")
    keep = a < b  # the CRLB does not depend on which auxiliary is where
    a, b = a[keep], b[keep]
    aux = uav1_m + r * np.stack([np.column_stack([np.cos(a), np.sin(a)]), np.column_stack([np.cos(b), np.sin(b)])], axis=1)
    uavs = np.concatenate([np.broadcast_to(uav1_m, (a.size, 1, 2)), aux], axis=1)  # (P, 3, 2)
    crlb = tdoa_crlb_m2(uavs, sensor_m, height_diff_m=dh, range_noise_std_m=scenario.positioning.range_noise_std_m)
    return aux[int(np.argmin(crlb))]


def distance_study(
    scenario: Scenario,
    distances_m: Sequence[float],
    *,
    trials: int,
    seed: int = 0,
    angle_step_deg: float = 5.0,
    setup: str = "re-placed",
) -> DistanceStudy:
    """Fig. 3: UAV 1 at the origin, the sensor at (d, 0); Chan + ML estimator, `trials` draws.

    The paper does not say where the auxiliaries are, and the two readings give different
    curves: "re-placed" puts them at R_max at the best angles for each d (as sub-problem 2 would);
    "fixed" places them so for the nearest d and keeps them there as the sensor moves out, so
    only the distance changes."""
    if setup not in DISTANCE_SETUPS:
        raise ValueError(f"distance_study: setup {setup!r}, expected one of {DISTANCE_SETUPS}")
    d = np.asarray(distances_m, float)
    dh = scenario.uavs.altitude_m - scenario.sensors.height_m
    sigma = scenario.positioning.range_noise_std_m
    rng = np.random.default_rng(seed)
    u1 = np.zeros(2)
    fixed = best_aux_angles(scenario, u1, np.array([d.min(), 0.0]), angle_step_deg)
    rmse, bound, angles = [], [], []
    for dist in d:
        s = np.array([dist, 0.0])
        aux = best_aux_angles(scenario, u1, s, angle_step_deg) if setup == "re-placed" else fixed
        uavs = np.vstack([u1, aux])
        mc = monte_carlo(uavs, s, height_diff_m=dh, range_noise_std_m=sigma, trials=trials, rng=rng, prior_m=s)
        rmse.append(mc.rmse_m)
        bound.append(mc.sqrt_crlb_m)
        angles.append(np.rad2deg(np.arctan2(aux[:, 1], aux[:, 0])))
    rmse_a = np.asarray(rmse)
    lin, r2_lin = fit_r2(d, rmse_a, 1)
    quad, r2_quad = fit_r2(d, rmse_a, 2)
    return DistanceStudy(
        setup=setup,
        distance_m=d,
        rmse_m=rmse_a,
        sqrt_crlb_m=np.asarray(bound),
        aux_angles_deg=np.asarray(angles),
        trials=trials,
        range_noise_std_m=sigma,
        linear_r2=r2_lin,
        quadratic_r2=r2_quad,
        linear_coef=lin,
        quadratic_coef=quad,
        almost_linear=bool(r2_lin >= LINEAR_R2),
    )


# --- Fig. 5: the simple case ---------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SimpleCase:
    """u1 = (0, 0), one sensor at s = (20, 100): the optimal POPs and the PSO's convergence."""

    uav1_m: np.ndarray  # (2,)
    sensor_m: np.ndarray  # (2,)
    pops_m: np.ndarray  # (N, 2), UAV 1 first
    crlb_m2: float  # worst case over the uncertainty circle
    aux_distance_m: np.ndarray  # (N - 1,)
    history_cost: np.ndarray  # (iterations + 1,) the best swarm's global best cost (mean CRLB + penalties)
    first_cost: float
    final_cost: float
    max_range_m: float
    usable_range_m: float


SIMPLE_UAV1_M = (0.0, 0.0)
SIMPLE_SENSOR_M = (20.0, 100.0)


def simple_case_scenario(base: Scenario, slots: int = 20) -> Scenario:
    """One sensor at (20, 100); UAV 1 starts and ends at (0, 0) (it hovers there: the paper's u1)."""
    return base.with_values(
        sensors={"positions_m": [list(SIMPLE_SENSOR_M)]},
        uavs={"start_m": list(SIMPLE_UAV1_M), "end_m": list(SIMPLE_UAV1_M)},
        time={"slots": slots},
    )


def simple_case(base: Scenario) -> SimpleCase:
    """Fig. 5 with the project's sub-problem 2 (Algorithm 2 and its polish) on a hovering UAV 1."""
    sc = simple_case_scenario(base)
    u1 = np.tile(np.asarray(SIMPLE_UAV1_M), (sc.time.slots + 1, 1))
    res = solve_positioning(sc, u1)
    hist = res.diagnostics.pso_history_cost[res.diagnostics.best_restart]
    pops = res.pops[0].positions_m
    return SimpleCase(
        uav1_m=np.asarray(SIMPLE_UAV1_M),
        sensor_m=np.asarray(SIMPLE_SENSOR_M),
        pops_m=pops,
        crlb_m2=float(res.crlb_m2[0]),
        aux_distance_m=np.linalg.norm(pops[1:] - pops[0], axis=1),
        history_cost=hist,
        first_cost=float(hist[0]),
        final_cost=float(res.mean_crlb_m2),
        max_range_m=sc.uavs.max_range_m,
        usable_range_m=usable_range_m(sc),
    )


# --- Figs. 6-11: UAV 1's trajectory, schedule and rate --------------------------------------------


def _point_segment_distance_m(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Horizontal distance of points (M, 2) to the segment a-b."""
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


@dataclass(frozen=True, kw_only=True)
class CollectionStudy:
    """UAV 1 in one plan: trajectory, schedule, the served sensor's worst-case rate per slot."""

    label: str
    slot_s: float
    positions_m: np.ndarray  # (W + 1, 2)
    sensors_m: np.ndarray  # (M, 2)
    uncertainty_radius_m: float  # r_u
    sensor_per_slot: np.ndarray  # (W,) 1-based, 0 = none
    rate_bps: np.ndarray  # (W,) worst-case rate of the sensor served in slot w (0 when none)
    rates_bps: np.ndarray  # (M, W) worst-case rate of every sensor
    data_bits: np.ndarray  # (M,)
    slots_per_sensor: np.ndarray  # (M,)
    closest_m: np.ndarray  # (M,) closest horizontal approach of UAV 1 to each sensor
    straight_m: np.ndarray  # (M,) distance of each sensor from the straight start-end line
    service_m: np.ndarray  # (M,) mean horizontal distance UAV 1 - sensor over the slots serving it
    duration_s: float  # T
    speeds_mps: np.ndarray  # (W,)
    mean_speed_mps: float
    path_length_m: float
    energy_j: float
    energy_budget_j: float
    energy_active: bool
    min_data_required_bits: float  # I_min
    bcd_history_bits: np.ndarray  # the planner's recorded max-min data after each BCD iteration (best start)
    bcd_tolerance: float  # the planner stops when an iteration gains less than this (relative)
    bcd_max_iterations: int  # l_max

    def distances_m(self) -> np.ndarray:
        """Horizontal distance UAV 1 - sensor at every slot boundary, (M, W + 1); slot w is served from u[w]."""
        return np.linalg.norm(self.positions_m[None, :, :] - self.sensors_m[:, None, :], axis=-1)


def collection_study(plan: Plan, label: str = "") -> CollectionStudy:
    sc = plan.scenario
    u = plan.uavs[0].positions_m
    sensors = sc.sensor_positions_m()
    rates = worst_case_rates_bps(sc, u[1:])  # (M, W)
    sched = np.asarray(plan.sensor_per_slot, int)
    served = np.where(sched > 0, rates[np.maximum(sched - 1, 0), np.arange(sched.size)], 0.0)
    speeds = slot_speeds_mps(u, sc.time.slot_s)
    closest = np.linalg.norm(u[None, :, :] - sensors[:, None, :], axis=-1).min(axis=1)
    straight = _point_segment_distance_m(sensors, np.asarray(sc.uavs.start_m), np.asarray(sc.uavs.end_m))
    # Slot w is served from u[w] (docs/design.md, time indexing), hence u[1:].
    dist = np.linalg.norm(u[None, 1:, :] - sensors[:, None, :], axis=-1)  # (M, W)
    service = np.array([dist[j, sched == j + 1].mean() if (sched == j + 1).any() else np.nan for j in range(sensors.shape[0])])
    return CollectionStudy(
        label=label,
        slot_s=sc.time.slot_s,
        positions_m=u,
        sensors_m=sensors,
        uncertainty_radius_m=sc.sensors.uncertainty_radius_m,
        sensor_per_slot=sched,
        rate_bps=served,
        rates_bps=rates,
        data_bits=np.array([s.data_bits for s in plan.sensors]),
        slots_per_sensor=np.array([(sched == j + 1).sum() for j in range(sensors.shape[0])]),
        closest_m=closest,
        straight_m=straight,
        service_m=service,
        duration_s=sc.time.duration_s,
        speeds_mps=speeds,
        mean_speed_mps=float(speeds.mean()),
        path_length_m=float(speeds.sum() * sc.time.slot_s),
        energy_j=float(plan.uavs[0].energy_j),
        energy_budget_j=sc.uavs.energy_budget_j,
        energy_active="energy" in plan.summary.get("active_constraints", []),
        min_data_required_bits=sc.sensors.min_data_bits,
        bcd_history_bits=np.asarray(plan.summary.get("bcd_history_bits", []), float),
        bcd_tolerance=sc.optimiser.bcd_tolerance,
        bcd_max_iterations=sc.optimiser.bcd_iterations,
    )


# --- Figs. 12-14: every UAV, POPs, convergence, error against noise -------------------------------------


@dataclass(frozen=True, kw_only=True)
class PositioningStudy:
    positions_m: np.ndarray  # (N, W + 1, 2)
    sensors_m: np.ndarray  # (M, 2)
    pop_slots: np.ndarray  # (M,)
    pops_m: np.ndarray  # (M, N, 2)
    crlb_m2: np.ndarray  # (M,) worst case over the uncertainty circle, at the scenario's sigma
    mean_crlb_m2: float
    aux_distance_m: np.ndarray  # (M, N - 1) auxiliary to UAV 1 at each POP
    max_range_m: float
    usable_range_m: float  # R_max less the planner's tracking margin: the farthest a POP may be
    at_range_fraction: float  # of the auxiliary POP distances within 5% of the usable range
    range_noise_std_m: float  # the sigma the plan was made for (its CRLBs are at this sigma)




def usable_range_m(scenario: Scenario) -> float:
    """R_max less the tracking margin the planner keeps inside it (docs/design.md: flown paths need
    room for thinning and tracking errors), i.e. the largest auxiliary distance it can choose."""
    return scenario.uavs.max_range_m - float(getattr(scenario.uavs, "tracking_margin_m", 0.0))


def positioning_study(plan: Plan) -> PositioningStudy:
    sc = plan.scenario
    pops = np.stack([s.pop.positions_m for s in plan.sensors if s.pop is not None])
    dist = np.linalg.norm(pops[:, 1:] - pops[:, :1], axis=-1)
    r = sc.uavs.max_range_m
    usable = usable_range_m(sc)
    return PositioningStudy(
        positions_m=plan.positions_m(),
        sensors_m=sc.sensor_positions_m(),
        pop_slots=np.array([s.pop.slot for s in plan.sensors if s.pop is not None]),
        pops_m=pops,
        crlb_m2=np.array([s.crlb_m2 for s in plan.sensors], float),
        mean_crlb_m2=float(plan.summary["mean_crlb_m2"]),
        aux_distance_m=dist,
        max_range_m=r,
        usable_range_m=usable,
        at_range_fraction=float((dist >= AT_RANGE * usable - 1e-6).mean()),
        range_noise_std_m=sc.positioning.range_noise_std_m,
    )


@dataclass(frozen=True, kw_only=True)
class Convergence:
    """The PSO of sub-problem 2 on a plan's UAV 1 trajectory (Fig. 13)."""

    history_cost: np.ndarray  # (restarts, iterations + 1)
    best_restart: int
    pso_mean_crlb_m2: float
    final_mean_crlb_m2: float  # after polish and trajectories: what the plan reports


def convergence(scenario: Scenario, uav1_positions_m: np.ndarray) -> Convergence:
    """Sub-problem 2 again on the plan's UAV 1 path: same scenario and seed, so the same
    swarms as inside make_plan (make_plan keeps only their final costs)."""
    res = solve_positioning(scenario, uav1_positions_m)
    d = res.diagnostics
    return Convergence(
        history_cost=d.pso_history_cost,
        best_restart=d.best_restart,
        pso_mean_crlb_m2=d.pso_mean_crlb_m2,
        final_mean_crlb_m2=res.mean_crlb_m2,
    )


@dataclass(frozen=True, kw_only=True)
class NoiseStudy:
    """Monte-Carlo error of every sensor at its POP against the range-difference noise sigma
    (the true sensor at its rough position, the circle's centre)."""

    noise_std_m: np.ndarray  # (K,)
    rmse_m: np.ndarray  # (K, M)
    sqrt_crlb_m: np.ndarray  # (K, M) at the centre
    mean_rmse_m: np.ndarray  # (K,)
    trials: int
    rmse_per_sigma: float  # mean over sensors and sigmas of RMSE / sigma (the error is linear in sigma)
    sigma_for_1m: float  # sigma at which the mean RMSE is 1 m (1 / rmse_per_sigma)
    linear_r2: float  # mean RMSE against sigma
    log_variance_r2: float  # mean RMSE against log(sigma^2): the paper's "logarithmic growth"


def _rmse_at_pops(
    pops_m: np.ndarray, sensors_m: np.ndarray, sigmas_m: np.ndarray, *, height_diff_m: float, trials: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Monte-Carlo RMSE and sqrt(CRLB), both (K, M), of every sensor (M, 2) at its POP (M, N, 2)
    for each sigma (K,), the true sensor at its rough position."""
    rmse = np.empty((sigmas_m.size, sensors_m.shape[0]))
    bound = np.empty_like(rmse)
    for k, s in enumerate(sigmas_m):
        for j in range(sensors_m.shape[0]):
            mc = monte_carlo(pops_m[j], sensors_m[j], height_diff_m=height_diff_m, range_noise_std_m=float(s), trials=trials, rng=rng, prior_m=sensors_m[j])
            rmse[k, j], bound[k, j] = mc.rmse_m, mc.sqrt_crlb_m
    return rmse, bound


def noise_study(plan: Plan, noise_std_m: Sequence[float], *, trials: int, seed: int = 0) -> NoiseStudy:
    sc = plan.scenario
    sig = np.asarray(noise_std_m, float)
    pops = []
    for sp in plan.sensors:
        if sp.pop is None:
            raise ValueError(f"noise_study: sensor {sp.id} has no POP (a plan with uavs.count >= 3 is needed)")
        pops.append(sp.pop.positions_m)
    est = np.array([sp.estimate_m for sp in plan.sensors])
    rmse, bound = _rmse_at_pops(
        np.asarray(pops), est, sig, height_diff_m=sc.uavs.altitude_m - sc.sensors.height_m, trials=trials, rng=np.random.default_rng(seed)
    )
    mean = rmse.mean(axis=1)
    per = float((mean / sig).mean())
    _, r2_lin = fit_r2(sig, mean, 1)
    _, r2_log = fit_r2(np.log(sig**2), mean, 1)
    return NoiseStudy(
        noise_std_m=sig,
        rmse_m=rmse,
        sqrt_crlb_m=bound,
        mean_rmse_m=mean,
        trials=trials,
        rmse_per_sigma=per,
        sigma_for_1m=1.0 / per,
        linear_r2=r2_lin,
        log_variance_r2=r2_log,
    )


# --- Fig. 14's far sensor --------------------------------------------------------------------------


def path_distance_m(points_m: np.ndarray, path_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal distance of points (P, 2) to the polyline path (K, 2), and the index of the
    nearest segment's start (P,)."""
    a, b = path_m[:-1], path_m[1:]
    ab = b - a  # (K - 1, 2)
    len2 = np.maximum((ab**2).sum(axis=1), 1e-12)
    t = np.clip(((points_m[:, None, :] - a[None]) * ab[None]).sum(axis=-1) / len2, 0.0, 1.0)  # (P, K - 1)
    d = np.linalg.norm(points_m[:, None, :] - (a[None] + t[..., None] * ab[None]), axis=-1)
    k = np.argmin(d, axis=1)
    return d[np.arange(points_m.shape[0]), k], k


def far_point_m(scenario: Scenario, path_m: np.ndarray, distance_m: float, step_m: float = 5.0) -> np.ndarray:
    """A sensor site `distance_m` from UAV 1's path (within step_m / 2) and at least that far from
    every sensor, inside the area: of those, the one whose nearest path point is nearest the
    middle of the mission, so its POP falls where every UAV has time to reach it."""
    side = scenario.area.side_m
    # Only the path's box widened by the distance can hold such a point.
    lo = np.maximum(path_m.min(axis=0) - distance_m - step_m, [0.0, -side / 2])
    hi = np.minimum(path_m.max(axis=0) + distance_m + step_m, [side, side / 2])
    x = np.arange(lo[0], hi[0] + 1e-9, step_m)
    y = np.arange(lo[1], hi[1] + 1e-9, step_m)
    pts = np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1).reshape(-1, 2)
    d_path, seg = path_distance_m(pts, path_m)
    d_sens = np.linalg.norm(pts[:, None, :] - scenario.sensor_positions_m()[None], axis=-1).min(axis=1)
    ok = (np.abs(d_path - distance_m) <= step_m / 2) & (d_sens >= distance_m)
    if not ok.any():
        raise InfeasibleError(f"far sensor: no point of the area is {distance_m:g} m from UAV 1's path and every sensor")
    mid = 0.5 * (path_m.shape[0] - 1)
    cand = np.flatnonzero(ok)
    return pts[cand[int(np.argmin(np.abs(seg[cand] - mid)))]]


@dataclass(frozen=True, kw_only=True)
class FarSensorStudy:
    """Sub-problem 2 on a plan's UAV 1 path for its layout with one sensor moved far from that
    path; then the Monte-Carlo error of every sensor at its POP against sigma."""

    sensors_m: np.ndarray  # (M, 2), the moved one at far_index
    far_index: int
    moved_from_m: np.ndarray  # (2,) where that sensor was in the plan's layout
    pop_distance_m: np.ndarray  # (M,) UAV 1's POP to each sensor (UAV 1 is the TDoA reference: the anchor)
    path_distance_m: np.ndarray  # (M,) UAV 1's path to each sensor
    noise_std_m: np.ndarray  # (K,)
    rmse_m: np.ndarray  # (K, M)
    sqrt_crlb_m: np.ndarray  # (K, M)
    trials: int


def far_sensor_study(plan: Plan, noise_std_m: Sequence[float], *, distance_m: float, trials: int, seed: int = 0) -> FarSensorStudy:
    """Fig. 14's far sensor. Our plans bring UAV 1 within metres of every sensor, so no sensor of
    theirs is far from the anchor; this moves the sensor nearest far_point_m (a site `distance_m`
    from UAV 1's path) there, keeping M, and places every POP for the new layout with the
    planner's sub-problem 2 on the same UAV 1 path."""
    sc0 = plan.scenario
    u1 = plan.uavs[0].positions_m
    site = far_point_m(sc0, u1, distance_m)
    sensors = sc0.sensor_positions_m().copy()
    k = int(np.argmin(np.linalg.norm(sensors - site, axis=1)))
    moved_from = sensors[k].copy()
    sensors[k] = site
    sc = sc0.with_values(sensors={"positions_m": sensors.tolist()})
    res = solve_positioning(sc, u1)
    pops = np.stack([p.positions_m for p in res.pops])  # (M, N, 2)
    sig = np.asarray(noise_std_m, float)
    rmse, bound = _rmse_at_pops(pops, sensors, sig, height_diff_m=sc.uavs.altitude_m - sc.sensors.height_m, trials=trials, rng=np.random.default_rng(seed))
    return FarSensorStudy(
        sensors_m=sensors,
        far_index=k,
        moved_from_m=moved_from,
        pop_distance_m=np.linalg.norm(pops[:, 0] - sensors, axis=1),
        path_distance_m=path_distance_m(sensors, u1)[0],
        noise_std_m=sig,
        rmse_m=rmse,
        sqrt_crlb_m=bound,
        trials=trials,
    )


# --- Figs. 5, 13: the PSO against the large-budget optimum -------------------------------------------


@dataclass(frozen=True, kw_only=True)
class PsoStudy:
    """The paper's Algorithm 2 (one swarm) from several seeds on one UAV 1 path, beside the
    large-budget optimum of the same problem (reference_positioning)."""

    label: str
    seeds: np.ndarray  # (S,)
    history_cost: np.ndarray  # (S, iterations + 1) the swarm's best cost (mean CRLB + penalties) per iteration
    planner_mean_crlb_m2: np.ndarray  # (S,) after the planner's polish and slot search, from the same swarm
    reference_mean_crlb_m2: float  # nan when not computed
    reference_certified: bool
    particles: int
    iterations: int


def pso_study(scenario: Scenario, uav1_positions_m: np.ndarray, seeds: Sequence[int], *, label: str, reference: bool = True) -> PsoStudy:
    u1 = np.asarray(uav1_positions_m, float)
    hist, final = [], []
    for seed in seeds:
        sc = scenario.with_values(optimiser={"seed": int(seed), "pso_restarts": 1})
        res = solve_positioning(sc, u1)
        hist.append(res.diagnostics.pso_history_cost[0])
        final.append(res.mean_crlb_m2)
    ref_m2, certified = math.nan, False
    if reference:
        # As solve_positioning calls it: on the planning scenario, with the same candidates.
        ref = reference_positioning(scenario.for_planning(), u1)
        ref_m2, certified = ref.mean_crlb_m2, ref.certified
    return PsoStudy(
        label=label,
        seeds=np.asarray(seeds, int),
        history_cost=np.asarray(hist),
        planner_mean_crlb_m2=np.asarray(final),
        reference_mean_crlb_m2=ref_m2,
        reference_certified=certified,
        particles=scenario.optimiser.pso_particles,
        iterations=scenario.optimiser.pso_iterations,
    )


def simple_pso_study(base: Scenario, seeds: Sequence[int]) -> PsoStudy:
    """Fig. 5's simple case: UAV 1 hovering at (0, 0), one sensor at (20, 100)."""
    sc = simple_case_scenario(base)
    return pso_study(sc, np.tile(np.asarray(SIMPLE_UAV1_M), (sc.time.slots + 1, 1)), seeds, label="simple case (Fig. 5)")


# --- BCD, traced ----------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class BcdTrace:
    """Algorithm 1 from the planner's two initial paths, every iteration kept: the planner itself
    stops at the first step that lowers the max-min data, so its own history cannot go down."""

    label: str
    history_bits: Mapping[str, np.ndarray]  # per start: max-min (relaxed) data after each iteration, the initial path first
    stopped: Mapping[str, str]  # per start: why the trace ended before its iterations ("" when it did not)


def bcd_trace(scenario: Scenario, *, iterations: int, label: str = "") -> BcdTrace:
    sc = scenario.for_planning()
    unit_bits = sc.radio.bandwidth_hz * sc.time.slot_s
    step = TrajectoryStep(sc)
    hist: dict[str, np.ndarray] = {}
    stopped: dict[str, str] = {}
    for name, u in (("visit", visit_trajectory(sc)), ("straight", straight_trajectory(sc))):
        lam, why = [], ""
        for k in range(iterations + 1):
            x, value = schedule_lp(worst_case_rates_bps(sc, u[1:]) / sc.radio.bandwidth_hz)  # (sP1-1)
            lam.append(value * unit_bits)
            if k == iterations:
                break
            try:
                u = step.solve(u, x)  # (sP1-4)
            except SolverError as exc:
                why = f"trajectory step {k + 1} failed ({exc})"
                break
            if trajectory_energy_j(u, sc.time.slot_s, sc.propulsion) > sc.uavs.energy_budget_j * (1 + 1e-6):
                why = f"trajectory step {k + 1} exceeds E_max"
                break
        hist[name], stopped[name] = np.asarray(lam), why
    return BcdTrace(label=label, history_bits=hist, stopped=stopped)


# --- the claims, gathered ------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class LayoutStudy:
    """A further random layout: its full plan's UAV 1 and POPs, and UAV 1 for each T."""

    label: str
    collection: CollectionStudy
    positioning: PositioningStudy
    horizons: tuple[CollectionStudy, ...]


def _serving_distances(hs: Sequence[CollectionStudy]) -> list[float]:
    return [float(np.nanmean(h.service_m)) for h in hs]


def _approach(c: CollectionStudy) -> Verdict:
    return judge_approach(c.closest_m, c.straight_m)


def _nearest(c: CollectionStudy) -> Verdict:
    return judge_nearest_scheduled(c.distances_m()[:, 1:], c.sensor_per_slot)


def _sleep(c: CollectionStudy) -> Verdict:
    return judge_sleep(c.distances_m(), c.sensor_per_slot)


def _horizon(hs: Sequence[CollectionStudy]) -> Verdict:
    return judge_decreasing([f"T = {h.duration_s:g} s" for h in hs], _serving_distances(hs), what="mean UAV 1-sensor distance while serving it")


def _growth(hs: Sequence[CollectionStudy]) -> Verdict:
    return judge_data_growth([h.duration_s for h in hs], [float(h.data_bits.min()) for h in hs])


# Per layout-dependent claim: its status on one layout.
_LAYOUT_CHECKS = {
    "approach": lambda L: _approach(L.collection).status,
    "service": lambda L: judge_service(L.collection.slots_per_sensor).status,
    "nearest_scheduled": lambda L: _nearest(L.collection).status,
    "sleep": lambda L: _sleep(L.collection).status,
    "link": lambda L: judge_link(L.collection.sensor_per_slot).status,
    "horizon": lambda L: _horizon(L.horizons).status,
    "data_T": lambda L: _growth(L.horizons).status,
    "spread": lambda L: judge_spread(L.positioning.aux_distance_m, L.positioning.usable_range_m).status,
}


def _with_layouts(c: Claim, layouts: Sequence[LayoutStudy]) -> Claim:
    """A claim that holds on the figure's layout but not on every further one is conditional."""
    check = _LAYOUT_CHECKS.get(c.key)
    if check is None:
        return c
    if not layouts:
        return replace(c, measured=c.measured + "; not checked on further random layouts")
    got = [str(check(L)) for L in layouts]
    ok = [g == "yes" for g in got]
    failed = [L.label for L, o in zip(layouts, ok) if not o]
    measured = c.measured + f"; holds on {sum(ok)} of {len(ok)} further random layouts" + (f" (not {', '.join(failed)})" if failed else "")
    status, criterion = c.status, c.criterion
    if c.status == "yes" and failed:
        status = "conditional"
        criterion = f"{c.criterion}; holds on the figures' layouts, but not on every random layout"
    return replace(c, measured=measured, status=status, criterion=criterion, numbers={**c.numbers, "layouts_holding": float(sum(ok)), "layouts": float(len(ok))})


def _per_run(studies: Sequence[CollectionStudy], judge: Callable[[CollectionStudy], Verdict]) -> Verdict:
    """One criterion on several runs (the two deployments): yes only where every one holds."""
    return combined_verdict({c.label: judge(c) for c in studies}, "on every deployment", readings=False)


def claims(
    *,
    distance: DistanceStudy,
    distance_fixed: DistanceStudy,
    deployments: Sequence[CollectionStudy],
    horizons: Sequence[CollectionStudy],
    energies: Sequence[CollectionStudy],
    positioning: PositioningStudy,
    simple: SimpleCase,
    conv: Convergence,
    noise: NoiseStudy,
    pso_simple: PsoStudy,
    pso_paper: PsoStudy | None,
    bcd: Sequence[BcdTrace],
    far: FarSensorStudy | None,
    paper_budgets_j: Sequence[float],
    refused_for_data: Sequence[str] = (),
    left_out: Sequence[str] = (),
    layouts: Sequence[LayoutStudy] = (),
) -> tuple[Claim, ...]:
    """Every claim checked, with the numbers behind each verdict (also in `numbers`); the
    layout-dependent ones also on `layouts`."""
    out: list[Claim] = []
    setups = {"auxiliaries re-placed at each distance": distance, "auxiliaries fixed (placed for the nearest distance)": distance_fixed}

    # Fig. 3
    out.append(
        make_claim(
            "fig3_linear", "3", 'RMSE grows "almost linearly" with the UAV 1-sensor horizontal distance, 10-100 m',
            combined_verdict({k: judge_linear(d.distance_m, d.rmse_m) for k, d in setups.items()}, "in both setups (two readings of the paper's)"),
            reading=(
                f"The paper gives no placement of the auxiliaries for Fig. 3, so both setups are run (sigma = {distance.range_noise_std_m:g} m, "
                f"{distance.trials} trials each). \"Almost linear\" is read as a straight line explaining at least {LINEAR_R2:g} of the variance; "
                "each verdict says at which cut-off it would flip."
            ),
        )
    )
    pops = np.linalg.norm(positioning.pops_m[:, 0] - positioning.sensors_m, axis=1)
    d1 = deployments[0]
    rule = combined_verdict({k: judge_nearest_best(d.distance_m, d.sqrt_crlb_m) for k, d in setups.items()}, "in both setups (two readings of the paper's)")
    off = int((pops > d1.closest_m + 1.0).sum())
    rule = replace(
        rule,
        measured=rule.measured
        + f"; Monte-Carlo RMSE (+-{100 / math.sqrt(2 * distance.trials):.0f}% at {distance.trials} trials) lowest at "
        f"{distance.distance_m[int(np.argmin(distance.rmse_m))]:g} m (re-placed). The planner does not follow the rule: UAV 1's POPs are "
        f"{pops.min():.1f}-{pops.max():.1f} m from their sensors, for {off} of {pops.size} sensors more than 1 m beyond UAV 1's closest approach "
        f"({d1.closest_m.min():.1f}-{d1.closest_m.max():.1f} m)",
        numbers={**rule.numbers, "pop_distance_min_m": float(pops.min()), "pop_distance_max_m": float(pops.max()), "pops_off_nearest": float(off)},
    )
    out.append(
        make_claim(
            "pop_rule", "3", "so UAV 1's trajectory point nearest the sensor is the best POP (the paper's rule for UAV 1's POP)", rule,
            reading=(
                "Judged on the exact sqrt(CRLB) of both Fig. 3 setups (the Monte-Carlo RMSE follows it within its noise). "
                "Our planner departs from the rule on purpose: it picks UAV 1's POP among the trajectory points within "
                f"{PositioningOptions().pop_search_m:g} m of the nearest one, where the CRLB can be lower."
            ),
        )
    )
    # Figs. 6-7
    out.append(make_claim("approach", "6-7", "UAV 1's trajectory approaches the sensors", _per_run(deployments, _approach),
                      reading="\"tends to be close to the sensor\" read as: UAV 1 passes every sensor closer than the straight start-end line does."))
    out.append(make_claim("nearest_scheduled", "6-7", "the sensor nearest UAV 1 is the one selected for data collection", _per_run(deployments, _nearest),
                      reading=f"\"the sensor with relatively close distance is selected\" read as: in at least {100 * NEAREST_SHARE:g}% of the slots that serve a sensor, "
                      "it is the sensor nearest UAV 1 (rough positions); the max-min schedule may serve a farther one to even out the data."))
    out.append(make_claim("sleep", "6-7", "a sensor sleeps until UAV 1 approaches it and wakes it up", _per_run(deployments, _sleep),
                      reading="Two readings of \"approaches\", applied at every wake-up (the first slot of each of the sensor's windows): UAV 1 is closing in on it, "
                      "or it is the sensor nearest UAV 1. \"ambiguous\" where they disagree."))
    out.append(make_claim("service", "6-7", "the communication time with each sensor is roughly the same",
                      _per_run(deployments, lambda c: judge_service(c.slots_per_sensor)),
                      reading=f"\"roughly the same\" read as: the most slots a sensor gets at most {SERVICE_RATIO:g} x the fewest."))
    out.append(make_claim("link", "6-7", "UAV 1 always keeps a communication link with a sensor", _per_run(deployments, lambda c: judge_link(c.sensor_per_slot)),
                      reading="\"always maintain a communication link\" read as: every slot serves a sensor."))
    # Figs. 8-9
    out.append(make_claim("horizon", "8", "with a larger T, UAV 1 flies closer to the sensors", _horizon(horizons),
                      reading="Once UAV 1 overflies every sensor the closest approach cannot show \"closer\", so it is measured by the mean distance while "
                      "serving each sensor (mean closest approach " + ", ".join(f"{h.closest_m.mean():.1f} m at T = {h.duration_s:g} s" for h in horizons) + ")."))
    out.append(make_claim("data_T", "9", "(implied) more time, more data: the data per sensor grows with T, at least in proportion", _growth(horizons), kind="implied",
                      reading="The paper implies more time gives more data; the model says how much: while E_max does not bind, the shorter period's path "
                      "flown at 1/k the speed is feasible for k times the period and uploads k times the data, so the optimum grows at least in proportion "
                      f"to T ({100 * PROPORTIONAL_SLACK:g}% allowed for a local optimum)."))
    r_u = horizons[0].uncertainty_radius_m
    out.append(make_claim("data_near", "9", "the sensors close to the flight trajectory upload more data",
                      judge_data_near([h.duration_s for h in horizons], [h.closest_m for h in horizons], [h.data_bits for h in horizons], contrast_m=r_u),
                      reading=f"\"close to the flight trajectory\" read as UAV 1's closest approach to the sensor on the flown path; a period tests the claim only "
                      f"where those distances differ by more than r_u = {r_u:g} m. Sub-problem 1 maximises the least sensor's data, which evens the data out."))
    # Figs. 10-11
    paper = [e for e in energies if any(abs(e.energy_budget_j - b) < 0.5 for b in paper_budgets_j)]
    budgets = " and ".join(f"{b / 1e3:g}" for b in paper_budgets_j) + " kJ"
    bound = [e.energy_budget_j for e in energies if e.energy_active]
    out.append(make_claim("energy_speed", "10-11", "with more energy E_max, UAV 1 flies faster and a longer path",
                      judge_energy_speed([e.energy_budget_j for e in energies], [e.mean_speed_mps for e in energies]) if len(energies) >= 2
                      else Verdict(status="not checked", measured=f"{len(energies)} E_max runs planned", criterion="needs two runs or more"),
                      reading="The paper gives no propulsion constants; with Zeng et al.'s, E_max binds in this run "
                      + (f"up to {max(bound) / 1e3:.1f} kJ" if bound else "at no budget")
                      + f" (T = {(energies[0] if energies else deployments[0]).duration_s:g} s), so the sweep runs E_max from just above the least feasible energy, where it binds, "
                      f"and adds the paper's {budgets}."))
    missing = Verdict(status="not checked", measured=f"the runs at {budgets} did not all plan", criterion="needs both runs")
    v_binds = judge_binds([e.energy_budget_j for e in paper], [e.energy_j for e in paper], [e.energy_active for e in paper]) if paper else missing
    out.append(make_claim("energy_binds", "10-11", f"E_max = {budgets} shape the trajectory (the paper compares the two)", v_binds,
                      reading="The paper compares trajectories at these budgets as if the budget shaped them, i.e. as if the energy constraint were active."))
    lo, hi = (paper[0], paper[-1]) if len(paper) >= 2 else (None, None)
    out.append(make_claim("energy_similar", "10-11", f"the trajectories (and speed trends) at E_max = {budgets} are very similar",
                      judge_similar(lo.positions_m, hi.positions_m, lo.speeds_mps, hi.speeds_mps) if lo is not None and hi is not None else missing,
                      reading=f"\"very similar\" read as: slot positions within r_u = {SIMILAR_M:g} m of each other on average, and speed profiles within "
                      f"{100 * SIMILAR_SPEED:g}% of the mean speed of each other on average."))
    binds_here = ", ".join(f"{e.energy_budget_j / 1e3:g} kJ {'binds' if e.energy_active else 'does not bind'}" for e in paper) or "neither planned"
    out.append(make_claim("energy_faster", "10-11", f"with the larger of E_max = {budgets} the mean speed and the energy used are higher",
                      judge_faster((lo.energy_budget_j, lo.mean_speed_mps, lo.energy_j), (hi.energy_budget_j, hi.mean_speed_mps, hi.energy_j)) if lo is not None and hi is not None else missing,
                      reading=f"\"higher\" read as by more than {100 * FASTER_REL:g}% (solver round-off). A larger budget can only make UAV 1 faster "
                      f"where the smaller one binds; in this run {binds_here}."))
    # Fig. 12
    out.append(make_claim("spread", "12", "auxiliary UAVs spread as far as possible, to R_max", judge_spread(positioning.aux_distance_m, positioning.usable_range_m),
                      reading=f"R_max = {positioning.max_range_m:g} m, of which the planner uses {positioning.usable_range_m:g} m (it keeps uavs.tracking_margin_m "
                      f"inside the range for flown paths): \"as far as possible\" is judged against that. Simple case (Fig. 5): "
                      + ", ".join(f"{x:.1f}" for x in simple.aux_distance_m) + " m."))
    # Figs. 5, 13
    pso_reading = (
        "The swarm's best cost cannot rise, so \"the CRLB decreases with the iterations\" holds for any swarm. Read instead as: the paper's Algorithm 2 "
        f"(one swarm, N_p = {pso_simple.particles}, r_max = {pso_simple.iterations}) ends within {100 * PSO_GAP:g}% of the optimum found with a large budget "
        "(differential evolution per sensor and slot, then branch and bound), from every seed. Our planner departs from the bare swarm: restarts, "
        "a local polish and a slot search follow it."
    )
    v5 = judge_pso(pso_simple.history_cost, pso_simple.reference_mean_crlb_m2)
    v5 = replace(v5, measured=v5.measured + f"; the planner after polish {np.max(pso_simple.planner_mean_crlb_m2) / pso_simple.reference_mean_crlb_m2:.4f} x it (worst seed)")
    out.append(make_claim("pso_fig5", "5", "the PSO finds the optimal POPs of the simple case; the CRLB falls significantly over the iterations", v5, reading=pso_reading))
    if pso_paper is not None:
        v13 = judge_pso(pso_paper.history_cost, pso_paper.reference_mean_crlb_m2)
        if math.isfinite(pso_paper.reference_mean_crlb_m2):
            v13 = replace(v13, measured=v13.measured + f"; the planner after polish {np.max(pso_paper.planner_mean_crlb_m2) / pso_paper.reference_mean_crlb_m2:.4f} x it (worst seed)"
                          + ("" if pso_paper.reference_certified else "; the optimum is not certified"))
    else:
        best = conv.history_cost[conv.best_restart]
        v13 = Verdict(
            status="not checked",
            measured=f"the planner's best swarm {best[0]:.3g} -> {best[-1]:.3g} m^2 (after polish {conv.final_mean_crlb_m2:.2f}); no large-budget optimum computed",
            criterion=f"within {100 * PSO_GAP:g}% of the large-budget optimum from every seed",
            numbers={"drop": float(1 - best[-1] / best[0])},
        )
    out.append(make_claim("pso_fig13", "13", "on the paper scenario the PSO lowers the mean CRLB significantly, to the optimum", v13, reading=pso_reading))
    # BCD
    traces = {f"{t.label} {name}": h for t in bcd for name, h in t.history_bits.items()}
    vb = judge_bcd(traces)
    stops = [f"{t.label} {name}: {why}" for t in bcd for name, why in t.stopped.items() if why]
    plans = [*deployments, *horizons, *energies]
    early = [c.label for c in plans if c.bcd_history_bits.size >= 2 and c.bcd_history_bits.size - 1 < c.bcd_max_iterations
             and (c.bcd_history_bits[-1] - c.bcd_history_bits[-2]) / c.bcd_history_bits[-2] >= c.bcd_tolerance]
    vb = replace(vb, measured=vb.measured + (f"; traces ended early: {'; '.join(stops)}" if stops else "")
                 + f"; in the planner's own runs the stop at a step that does not gain ended {len(early)} of {len(plans)} descents before convergence"
                 + (f" ({', '.join(early)})" if early else ""))
    out.append(make_claim("bcd_monotone", "Alg. 1", "(implied) BCD never lowers the max-min data from one iteration to the next", vb, kind="implied",
                      reading="Each BCD block maximises a lower bound that is tight at the current point, so the max-min data cannot fall. The planner stops "
                      "a descent at the first step that would lower it, so its recorded histories (plan.json bcd_history_bits) cannot go down; here both of its "
                      f"initial paths are traced without that stop; a drop beyond {BCD_DROP_REL:g} (relative) below the best so far fails, smaller ones are taken "
                      "for solver round-off."))
    # Fig. 14
    mean_bound = noise.sqrt_crlb_m.mean(axis=1)
    out.append(make_claim("noise_bound", "14", "(sanity check) the error grows with the noise as the CRLB predicts", judge_noise_bound(noise.noise_std_m, noise.mean_rmse_m, mean_bound), kind="sanity",
                      reading="Not a claim of the paper: a check of our estimator, whose RMSE should follow sqrt(CRLB), proportional to sigma, while the noise is small."))
    out.append(make_claim("noise_log", "14", "the error shows a logarithmic growth with the noise variance", judge_noise_log(noise.noise_std_m, noise.mean_rmse_m),
                      reading="Two readings of \"a logarithmic growth trend\" against the variance: (a) literally, RMSE = a + b ln(sigma^2); (b) loosely, growth that "
                      "slows as the variance grows. The error is proportional to sigma = sqrt(variance), which is concave in the variance but no logarithm."))
    paper_far = judge_far_sensor(pops, noise.rmse_m, noise.noise_std_m)
    parts = {"paper layout": paper_far}
    if far is not None:
        parts[f"paper layout with S{far.far_index + 1} moved {far.path_distance_m[far.far_index]:.0f} m from UAV 1's path"] = judge_far_sensor(far.pop_distance_m, far.rmse_m, far.noise_std_m)
    out.append(make_claim("far_sensor", "14", "a sensor far from the anchor node has a significantly higher positioning error than the others",
                      combined_verdict(parts, "on each layout that has a far sensor", readings=False),
                      reading="\"the anchor node\" read as UAV 1 (the TDoA reference, which the paper then proposes to bring closer), at the sensor's POP. "
                      f"\"Significantly higher\" read as at least {FAR_FACTOR:g} x every other sensor's RMSE at every sigma. Our plans bring UAV 1 near every "
                      "sensor, so the claim is tested on the paper layout with one sensor moved far from UAV 1's path (sub-problem 2 on the paper plan's UAV 1 path)."))
    out.append(make_claim("meter_level", "14, conclusion", '"meter-level positioning accuracy with only three UAVs"',
                      judge_meter_level(noise.noise_std_m, noise.mean_rmse_m, positioning.range_noise_std_m),
                      reading=f"Two readings of \"meter-level\": (a) a mean RMSE within {METER_M:g} m; (b) of the order of metres, below {METRES_ORDER_M:g} m. "
                      "The paper gives no sigma: each is judged at the plan's and the sigma up to which it holds is given."))
    # The abstract, and what this run left out
    out.append(make_claim("data_requirement", "abstract", "the scheme meets the data collection requirement (I_min per sensor)",
                      judge_data_requirement({c.label: float(c.data_bits.min()) for c in plans}, d1.min_data_required_bits, refused_for_data),
                      reading="Every sensor of every planned run uploads at least I_min; the planner refuses a plan below it, so a run refused for data counts against it."))
    out.append(make_claim("coverage", "this report", "(coverage) every check of this report ran", judge_coverage(left_out), kind="coverage",
                      reading="Not a claim of the paper: which checks this run left out (a --quick run leaves out those that need minutes)."))
    return tuple(_with_layouts(c, layouts) for c in out)


__all__ = [
    "ReproductionSettings",
    "reproduction_settings",
    "left_out_checks",
    "reproduction_runs",
    "energy_label",
    "PowerCurve",
    "power_curve",
    "fit_r2",
    "DistanceStudy",
    "DISTANCE_SETUPS",
    "distance_study",
    "best_aux_angles",
    "SimpleCase",
    "simple_case",
    "simple_case_scenario",
    "CollectionStudy",
    "collection_study",
    "PositioningStudy",
    "positioning_study",
    "usable_range_m",
    "Convergence",
    "convergence",
    "NoiseStudy",
    "noise_study",
    "FarSensorStudy",
    "far_sensor_study",
    "far_point_m",
    "path_distance_m",
    "PsoStudy",
    "pso_study",
    "simple_pso_study",
    "BcdTrace",
    "bcd_trace",
    "Verdict",
    "Claim",
    "STATUSES",
    "combine",
    "LayoutStudy",
    "claims",
    "judge_linear",
    "judge_nearest_best",
    "judge_approach",
    "judge_service",
    "judge_nearest_scheduled",
    "judge_sleep",
    "judge_link",
    "judge_decreasing",
    "judge_data_growth",
    "judge_data_near",
    "judge_energy_speed",
    "judge_binds",
    "judge_similar",
    "judge_faster",
    "judge_spread",
    "judge_pso",
    "judge_bcd",
    "judge_noise_bound",
    "judge_noise_log",
    "sigma_for_error_m",
    "judge_meter_level",
    "judge_far_sensor",
    "judge_data_requirement",
    "judge_coverage",
]
