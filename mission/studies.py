"""The paper's figures as numbers: pure computations over scenarios and plans.

Each study returns a frozen dataclass of arrays and figures; `gcs.report` draws them and
writes the report. The multi-run studies (two deployments, T, E_max) are sweep runs
(`reproduction_runs`), planned by the sweep machinery; this module turns their plans into
numbers and checks the paper's claims against them (`claims`).

Shapes: W slots, M sensors, N UAVs; positions (N, W + 1, 2) or (W + 1, 2) for UAV 1.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mission.localise import monte_carlo
from mission.models import (
    propulsion_parts_w,
    slot_speeds_mps,
    tdoa_crlb_m2,
    worst_case_rates_bps,
)
from mission.optimise.collection import min_energy_j
from mission.optimise.positioning import solve_positioning
from mission.plan import Plan
from mission.scenario import Scenario
from mission.sweep import SweepRun, make_run

# --- the reproduction's settings -----------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ReproductionSettings:
    """Grid sizes and trials; `quick` trades resolution for a run that fits in a test."""

    quick: bool
    distances_m: tuple[float, ...]  # Fig. 3
    distance_trials: int
    noise_std_m: tuple[float, ...]  # Fig. 14
    noise_trials: int
    horizons_s: tuple[float, ...]  # Figs. 8-9
    energy_factors: tuple[float, ...]  # Figs. 10-11: E_max = factor x least feasible energy
    energy_free_j: float  # plus this budget (the paper's 700 kJ, which does not bind)
    second_deployment_seed: int  # Fig. 7: random five-sensor layout
    angle_step_deg: float  # Fig. 3: auxiliary angle grid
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
            energy_free_j=700e3,
            second_deployment_seed=1,
            angle_step_deg=10.0,
        )
    return ReproductionSettings(
        quick=False,
        distances_m=tuple(float(d) for d in range(10, 101, 10)),
        distance_trials=4000,
        noise_std_m=(0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0),
        noise_trials=4000,
        horizons_s=(50.0, 100.0, 200.0),
        energy_factors=(1.02, 1.1, 1.2, 1.35, 1.5, 1.7, 2.0, 2.3),
        energy_free_j=700e3,
        second_deployment_seed=1,
        angle_step_deg=5.0,
        robustness_seeds=(11, 12, 13, 14, 15, 16),
    )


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
    add(f"E-{settings.energy_free_j / 1e3:g}kJ", [("uavs.count", 1), ("uavs.energy_budget_j", settings.energy_free_j)])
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


def fit_r2(x: np.ndarray, y: np.ndarray, degree: int) -> tuple[np.ndarray, float]:
    """Least-squares polynomial fit and its coefficient of determination R^2."""
    coef = np.polyfit(x, y, degree)
    resid = y - np.polyval(coef, x)
    ss_tot = float(((y - y.mean()) ** 2).sum())
    return coef, (1.0 - float((resid**2).sum()) / ss_tot) if ss_tot > 0 else 1.0


@dataclass(frozen=True, kw_only=True)
class DistanceStudy:
    """RMSE (Monte Carlo) and sqrt(CRLB) for a sensor at horizontal distance d from UAV 1."""

    distance_m: np.ndarray  # (K,)
    rmse_m: np.ndarray  # (K,)
    sqrt_crlb_m: np.ndarray  # (K,)
    aux_angles_deg: np.ndarray  # (K, N - 1) best angles of the auxiliaries (at R_max), from the sensor direction
    trials: int
    range_noise_std_m: float
    linear_r2: float
    quadratic_r2: float
    linear_coef: np.ndarray  # (2,) slope, intercept
    quadratic_coef: np.ndarray  # (3,)
    almost_linear: bool  # linear R^2 >= LINEAR_R2


LINEAR_R2 = 0.98  # what we call "almost linear": a straight line explains 98% of the variance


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


def distance_study(scenario: Scenario, distances_m: Sequence[float], *, trials: int, seed: int = 0, angle_step_deg: float = 5.0) -> DistanceStudy:
    """Fig. 3: UAV 1 at the origin, the sensor at (d, 0); the auxiliaries at R_max at the best
    angles for each d (as sub-problem 2 places them); Chan + ML estimator, `trials` draws."""
    d = np.asarray(distances_m, float)
    dh = scenario.uavs.altitude_m - scenario.sensors.height_m
    sigma = scenario.positioning.range_noise_std_m
    rng = np.random.default_rng(seed)
    u1 = np.zeros(2)
    rmse, bound, angles = [], [], []
    for dist in d:
        s = np.array([dist, 0.0])
        aux = best_aux_angles(scenario, u1, s, angle_step_deg)
        uavs = np.vstack([u1, aux])
        mc = monte_carlo(uavs, s, height_diff_m=dh, range_noise_std_m=sigma, trials=trials, rng=rng, prior_m=s)
        rmse.append(mc.rmse_m)
        bound.append(mc.sqrt_crlb_m)
        angles.append(np.rad2deg(np.arctan2(aux[:, 1], aux[:, 0])))
    rmse_a = np.asarray(rmse)
    lin, r2_lin = fit_r2(d, rmse_a, 1)
    quad, r2_quad = fit_r2(d, rmse_a, 2)
    return DistanceStudy(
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


AT_RANGE = 0.95  # "spread to R_max": at least 95% of the usable range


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


def noise_study(plan: Plan, noise_std_m: Sequence[float], *, trials: int, seed: int = 0) -> NoiseStudy:
    sc = plan.scenario
    dh = sc.uavs.altitude_m - sc.sensors.height_m
    sig = np.asarray(noise_std_m, float)
    rng = np.random.default_rng(seed)
    m = len(plan.sensors)
    rmse = np.empty((sig.size, m))
    bound = np.empty((sig.size, m))
    for k, s in enumerate(sig):
        for j, sp in enumerate(plan.sensors):
            assert sp.pop is not None
            mc = monte_carlo(sp.pop.positions_m, sp.estimate_m, height_diff_m=dh, range_noise_std_m=float(s), trials=trials, rng=rng, prior_m=sp.estimate_m)
            rmse[k, j], bound[k, j] = mc.rmse_m, mc.sqrt_crlb_m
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


# --- the claims ---------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Claim:
    """One claim of the paper beside what we measured. `holds`: True, False, or None for a
    claim that holds only under a condition stated in `verdict`."""

    key: str  # stable name of the claim ("approach", "horizon", ...)
    figure: str
    claim: str
    measured: str
    holds: bool | None
    verdict: str
    numbers: Mapping[str, float]


SERVICE_RATIO = 1.5  # "roughly equal" service time: the longest at most 1.5 x the shortest


@dataclass(frozen=True, kw_only=True)
class LayoutStudy:
    """A further random layout: its full plan's UAV 1 and POPs, and UAV 1 for each T."""

    label: str
    collection: CollectionStudy
    positioning: PositioningStudy
    horizons: tuple[CollectionStudy, ...]


def _approaches(c: CollectionStudy) -> bool:
    return bool((c.closest_m < c.straight_m).all())


def _service_ratio(c: CollectionStudy) -> float:
    return float(c.slots_per_sensor.max() / max(c.slots_per_sensor.min(), 1))


def _serving_distances(hs: Sequence[CollectionStudy]) -> list[float]:
    return [float(np.nanmean(h.service_m)) for h in hs]


def _strictly_down(x: Sequence[float]) -> bool:
    return all(b < a for a, b in zip(x, x[1:]))


def _strictly_up(x: Sequence[float]) -> bool:
    return all(b > a for a, b in zip(x, x[1:]))


# Per layout-dependent claim: does it hold on one layout?
_LAYOUT_CHECKS = {
    "approach": lambda L: _approaches(L.collection),
    "service": lambda L: _service_ratio(L.collection) <= SERVICE_RATIO,
    "horizon": lambda L: _strictly_down(_serving_distances(L.horizons)),
    "data_T": lambda L: _strictly_up([float(h.data_bits.min()) for h in L.horizons]),
    "spread": lambda L: L.positioning.at_range_fraction >= 0.9,
}


def _with_layouts(c: Claim, layouts: Sequence[LayoutStudy]) -> Claim:
    """A claim that holds on the figure's layout but not on every further one is conditional."""
    check = _LAYOUT_CHECKS.get(c.key)
    if check is None or not layouts:
        return c
    ok = [bool(check(L)) for L in layouts]
    failed = [L.label for L, o in zip(layouts, ok) if not o]
    measured = c.measured + f"; holds on {sum(ok)} of {len(ok)} further random layouts" + (f" (not {', '.join(failed)})" if failed else "")
    holds = c.holds
    verdict = c.verdict
    if c.holds is True and failed:
        holds = None
        verdict = f"on the figure's layout{'s' if c.key in ('approach', 'service') else ''} {c.verdict}, but not on every random layout"
    return replace(c, measured=measured, holds=holds, verdict=verdict, numbers={**c.numbers, "layouts_holding": float(sum(ok)), "layouts": float(len(ok))})


def claims(
    *,
    distance: DistanceStudy,
    deployments: Sequence[CollectionStudy],
    horizons: Sequence[CollectionStudy],
    energies: Sequence[CollectionStudy],
    positioning: PositioningStudy,
    simple: SimpleCase,
    conv: Convergence,
    noise: NoiseStudy,
    layouts: Sequence[LayoutStudy] = (),
) -> tuple[Claim, ...]:
    """Every claim checked, with the numbers behind each verdict (also in `numbers`); the
    layout-dependent ones also on `layouts`."""
    out: list[Claim] = []

    # Fig. 3
    out.append(
        Claim(
            figure="3",
            key="fig3_linear",
            claim='RMSE grows "almost linearly" with the UAV 1-sensor horizontal distance, 10-100 m',
            measured=(
                f"RMSE {distance.rmse_m[0]:.3f} m at {distance.distance_m[0]:g} m to {distance.rmse_m[-1]:.3f} m at "
                f"{distance.distance_m[-1]:g} m; linear R^2 = {distance.linear_r2:.4f}, quadratic R^2 = {distance.quadratic_r2:.4f}"
            ),
            holds=distance.almost_linear,
            verdict=f"(criterion: linear R^2 >= {LINEAR_R2})",
            numbers={"linear_r2": distance.linear_r2, "quadratic_r2": distance.quadratic_r2},
        )
    )
    # Figs. 6-7: approach
    closer = [bool((d.closest_m < d.straight_m).all()) for d in deployments]
    parts = "; ".join(
        f"{d.label}: closest approach mean {d.closest_m.mean():.1f} m vs {d.straight_m.mean():.1f} m from the straight line "
        f"({int((d.closest_m < d.straight_m).sum())}/{d.closest_m.size} sensors closer)"
        for d in deployments
    )
    out.append(
        Claim(
            figure="6-7",
            key="approach",
            claim="UAV 1's trajectory approaches the sensors",
            measured=parts,
            holds=all(closer),
            verdict="(criterion: every sensor closer than to the straight start-end line)",
            numbers={f"{d.label}.closest_mean_m": float(d.closest_m.mean()) for d in deployments},
        )
    )
    # Figs. 6-7: service time
    ratios = [float(d.slots_per_sensor.max() / max(d.slots_per_sensor.min(), 1)) for d in deployments]
    parts = "; ".join(
        f"{d.label}: slots per sensor {', '.join(str(int(x)) for x in d.slots_per_sensor)} (max/min {r:.2f})"
        for d, r in zip(deployments, ratios)
    )
    ok = all(r <= SERVICE_RATIO for r in ratios)
    out.append(
        Claim(
            figure="6-7",
            key="service",
            claim="the communication time with each sensor is roughly the same",
            measured=parts,
            holds=ok,
            verdict=f"(criterion: max/min <= {SERVICE_RATIO})",
            numbers={f"{d.label}.service_ratio": r for d, r in zip(deployments, ratios)},
        )
    )
    # Fig. 8: UAV 1 overflies every sensor already at T = 100 s (closest approach 0), so "closer"
    # is measured where it matters for the rate: the mean distance while serving each sensor.
    means = [float(np.nanmean(h.service_m)) for h in horizons]
    mono = all(b < a for a, b in zip(means, means[1:]))
    out.append(
        Claim(
            figure="8",
            key="horizon",
            claim="with a larger T, UAV 1 flies closer to the sensors",
            measured="mean UAV 1-sensor distance while serving it "
            + ", ".join(f"{m:.1f} m at T = {h.duration_s:g} s" for m, h in zip(means, horizons))
            + "; closest approach "
            + ", ".join(f"{h.closest_m.mean():.1f} m" for h in horizons),
            holds=mono,
            verdict="(criterion: the serving distance strictly decreases with T)",
            numbers={f"T{h.duration_s:g}.service_mean_m": m for m, h in zip(means, horizons)},
        )
    )
    # Fig. 9: data
    mins = [float(h.data_bits.min()) for h in horizons]
    mono_d = all(b > a for a, b in zip(mins, mins[1:]))
    out.append(
        Claim(
            figure="9",
            key="data_T",
            claim="(implied) more time, more data: the data per sensor and the mean grow with T",
            measured="min / mean data "
            + ", ".join(f"{h.data_bits.min() / 1e6:.1f} / {h.data_bits.mean() / 1e6:.1f} Mbit at T = {h.duration_s:g} s" for h in horizons),
            holds=mono_d,
            verdict="(criterion: min data strictly increasing in T)",
            numbers={f"T{h.duration_s:g}.min_data_bits": float(h.data_bits.min()) for h in horizons},
        )
    )
    # Fig. 9's other remark: sensors near the trajectory upload more. Max-min data (sP1) equalises
    # every sensor when time allows, so this depends on whether the schedule leaves slack.
    spreads = [float(h.data_bits.max() / h.data_bits.min()) for h in horizons]
    near = []
    for h in horizons:
        if h.data_bits.max() / h.data_bits.min() > 1.01:
            near.append(bool(np.corrcoef(h.straight_m, h.data_bits)[0, 1] < 0))
    holds_near = bool(near) and all(near)
    out.append(
        Claim(
            key="data_near",
            figure="9",
            claim="the sensors close to the flight trajectory upload more data",
            measured="max/min data over the sensors "
            + ", ".join(f"{r:.3f} at T = {h.duration_s:g} s" for r, h in zip(spreads, horizons)),
            holds=holds_near,
            verdict="(criterion: unequal data, more for the sensors nearer the start-end line)"
            + ("; the max-min schedule gives every sensor the same data" if not near else ""),
            numbers={f"T{h.duration_s:g}.data_spread": r for r, h in zip(spreads, horizons)},
        )
    )
    # Figs. 10-11. Where E_max binds tightly, more energy buys speed; beyond some budget UAV 1
    # spends the extra on hovering over the sensors (P_0 + P_i = 168 W costs more than cruising
    # near 10 m/s), so the mean speed peaks and falls again towards the unconstrained plan.
    binding = [e for e in energies if e.energy_active]
    speeds = [e.mean_speed_mps for e in energies]
    k = int(np.argmax(speeds))
    rising = all(b >= a * (1 - 1e-3) for a, b in zip(speeds[: k + 1], speeds[1 : k + 1]))
    overall = all(b >= a * (1 - 1e-3) for a, b in zip(speeds, speeds[1:]))
    peak = energies[k]
    holds_v: bool | None = True if overall else (None if rising and k >= 1 else False)
    if overall:
        verdict_v = "(criterion: mean speed non-decreasing in E_max)"
    elif holds_v is None:
        verdict_v = (
            f"only up to E_max = {peak.energy_budget_j / 1e3:.1f} kJ (fastest, {peak.mean_speed_mps:.2f} m/s); above it the mean speed "
            f"falls to {speeds[-1]:.2f} m/s: the extra energy buys hovering over the sensors, not speed"
        )
    else:
        verdict_v = "(criterion: mean speed non-decreasing in E_max)"
    out.append(
        Claim(
            figure="10-11",
            key="energy_speed",
            claim="with more energy E_max, UAV 1 flies faster and a longer path",
            measured="mean speed / path "
            + ", ".join(
                f"{e.mean_speed_mps:.2f} m/s / {e.path_length_m:.0f} m at {e.energy_budget_j / 1e3:.1f} kJ" + ("" if e.energy_active else " (not binding)")
                for e in energies
            )
            + f"; E_max binds in {len(binding)} of {len(energies)} runs",
            holds=holds_v,
            verdict=verdict_v,
            numbers={f"E{e.energy_budget_j:.0f}.mean_speed_mps": e.mean_speed_mps for e in energies},
        )
    )
    top = max(energies, key=lambda e: e.energy_budget_j)
    free = [e for e in energies if not e.energy_active]
    out.append(
        Claim(
            figure="10-11",
            key="energy_700",
            claim="E_max = 500-700 kJ shapes the trajectory (the paper compares them)",
            measured=(
                f"at E_max = {top.energy_budget_j / 1e3:.0f} kJ UAV 1 uses {top.energy_j / 1e3:.2f} kJ "
                f"(slack {(top.energy_budget_j - top.energy_j) / 1e3:.1f} kJ); in our runs E_max binds up to "
                f"{max((e.energy_budget_j for e in binding), default=float('nan')) / 1e3:.1f} kJ"
                + (f" and no longer from {min(e.energy_budget_j for e in free) / 1e3:.1f} kJ" if free else "")
            ),
            holds=top.energy_active,
            verdict="with Zeng et al.'s constants 700 kJ never binds in 100 s",
            numbers={"E_free.energy_j": top.energy_j},
        )
    )
    # Figs. 5, 12, 13
    out.append(
        Claim(
            figure="12",
            key="spread",
            claim="auxiliary UAVs spread as far as possible, to R_max",
            measured=(
                f"auxiliary-UAV 1 distance at the POPs: {positioning.aux_distance_m.min():.1f}-{positioning.aux_distance_m.max():.1f} m "
                f"(R_max {positioning.max_range_m:g} m, of which the planner may use {positioning.usable_range_m:g} m); "
                f"{100 * positioning.at_range_fraction:.0f}% within 5% of that; "
                f"simple case (Fig. 5): {', '.join(f'{x:.1f}' for x in simple.aux_distance_m)} m"
            ),
            holds=positioning.at_range_fraction >= 0.9,
            verdict=f"(criterion: 90% of them at >= {AT_RANGE:g} x the usable range)",
            numbers={"at_range_fraction": positioning.at_range_fraction},
        )
    )
    best = conv.history_cost[conv.best_restart]
    drop = float(1 - best[-1] / best[0])
    drop5 = float(1 - simple.history_cost[-1] / simple.history_cost[0])
    out.append(
        Claim(
            figure="5, 13",
            key="pso",
            claim="the CRLB (PSO best cost) decreases significantly over the iterations",
            measured=(
                f"paper scenario: best swarm {best[0]:.3g} -> {best[-1]:.3g} m^2 ({100 * drop:.0f}% lower; after polish "
                f"{conv.final_mean_crlb_m2:.2f}); simple case {simple.history_cost[0]:.3g} -> {simple.history_cost[-1]:.3g} m^2 "
                f"({100 * drop5:.0f}% lower)"
            ),
            holds=bool(drop > 0.1 and drop5 >= 0),
            verdict="(criterion: > 10% lower on the paper scenario)",
            numbers={"pso_drop": drop, "simple_pso_drop": drop5},
        )
    )
    # Fig. 14
    grows = bool(np.all(np.diff(noise.mean_rmse_m) > 0))
    out.append(
        Claim(
            figure="14",
            key="noise_grows",
            claim="the positioning error grows with the noise",
            measured="mean RMSE " + ", ".join(f"{r:.3f} m at sigma {s:g} m" for s, r in zip(noise.noise_std_m, noise.mean_rmse_m)),
            holds=grows,
            verdict="(criterion: mean RMSE strictly increasing in sigma)",
            numbers={f"sigma{s:g}.mean_rmse_m": float(r) for s, r in zip(noise.noise_std_m, noise.mean_rmse_m)},
        )
    )
    log_better = noise.log_variance_r2 > noise.linear_r2
    out.append(
        Claim(
            figure="14",
            key="noise_log",
            claim="the error shows a logarithmic growth with the noise variance",
            measured=(
                f"RMSE = {noise.rmse_per_sigma:.3f} sigma: fit against sigma R^2 = {noise.linear_r2:.4f}, "
                f"against log(sigma^2) R^2 = {noise.log_variance_r2:.4f}"
            ),
            holds=log_better,
            verdict="the error is proportional to sigma, the square root of the variance" if not log_better else "(criterion: log fit better than linear)",
            numbers={"rmse_per_sigma": noise.rmse_per_sigma, "linear_r2": noise.linear_r2, "log_variance_r2": noise.log_variance_r2},
        )
    )
    # RMSE is proportional to sigma (checked above), so the plan's own sigma reads off the fit.
    sig0 = positioning.range_noise_std_m
    at_default = noise.rmse_per_sigma * sig0
    out.append(
        Claim(
            figure="14, conclusion",
            key="meter_level",
            claim='"meter-level positioning accuracy with only three UAVs"',
            measured=(
                f"mean RMSE 1 m at sigma = {noise.sigma_for_1m:.2f} m; at sigma = {sig0:g} m (the plan's) {at_default:.2f} m; "
                f"mean worst-case sqrt(CRLB) over the uncertainty circles there: {np.sqrt(positioning.crlb_m2).mean():.2f} m"
            ),
            holds=None,
            verdict=f"only if the range-difference noise sigma <= {noise.sigma_for_1m:.2f} m (the paper gives no sigma)",
            numbers={"sigma_for_1m": noise.sigma_for_1m, "rmse_at_sigma1_m": at_default},
        )
    )
    return tuple(_with_layouts(c, layouts) for c in out)


__all__ = [
    "ReproductionSettings",
    "reproduction_settings",
    "reproduction_runs",
    "PowerCurve",
    "power_curve",
    "fit_r2",
    "DistanceStudy",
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
    "Claim",
    "LayoutStudy",
    "claims",
]
