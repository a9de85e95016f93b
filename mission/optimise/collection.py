"""Sub-problem 1 (Algorithm 1): UAV 1 trajectory and sensor schedule by block coordinate descent.

BCD alternates the schedule LP (sP1-1, HiGHS) and one SCA step of the trajectory (sP1-4,
Clarabel), maximising the minimum worst-case data uploaded by any sensor. Up to DPP_MAX_CELLS
schedule cells the SCA problem is built once per scenario with cvxpy Parameters (DPP) and
re-solved; above, each step is assembled straight into Clarabel's conic form.

Worst case: the sensor sits at the far side of its uncertainty circle, horizontal distance
||u - s|| + r_u. As a function of q = ||u - s||^2 the worst-case rate f(q) is convex (f' < 0
and increasing), so its tangent at q^l is a global lower bound that is tight at the current
trajectory: each SCA step cannot lower the true objective, so BCD is monotone.

Scaling (docs/design.md, Numerical lessons): positions in units of 100 m, velocities divided by
V_max, data in units of B tau (bits per slot per bit/s/Hz), energy by the hover energy.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import sys
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, linprog, milp
from scipy.sparse import csc_array, csr_array, hstack, vstack

from mission.errors import InfeasibleError, SolverError
from mission.models import LOG2_E, propulsion_power_w, slot_speeds_mps, trajectory_energy_j, worst_case_rates_bps
from mission.optimise.collector_step import BARRIER_WEIGHT, CollectorStepProblem, solve_collector_step
from mission.optimise.keepout import Keepout, collector_keepout, routed
from mission.progress import Progress, ProgressCallback, no_progress
from mission.scenario import Propulsion, Scenario

if TYPE_CHECKING:
    import cvxpy as cp

LENGTH_UNIT_M = 100.0
# Tangents at q -> 0 have infinite slope (the sqrt in the worst-case distance); a floor keeps the
# bound finite. Any tangent of a convex function is still a lower bound, so only tightness suffers.
Q_FLOOR_M2 = 1e-2
ENERGY_MARGIN = 0.02  # of the gap between E_max and the least energy, kept free by initial paths


@dataclass(frozen=True, kw_only=True)
class CollectionResult:
    """Sub-problem 1's answer. Shapes: positions_m (W + 1, 2); schedule_relaxed (M, W);
    sensor_per_slot (W,) 1-based or 0; data arrays (M,) worst-case bits."""

    positions_m: np.ndarray
    schedule_relaxed: np.ndarray
    sensor_per_slot: np.ndarray
    data_bits: np.ndarray  # binary schedule, final trajectory
    data_bits_relaxed: np.ndarray  # relaxed schedule at the end of BCD
    data_bits_rounded: np.ndarray  # binary schedule on the BCD trajectory, before the fixed-schedule steps
    energy_j: float
    energy_budget_j: float
    max_speed_mps: float
    active_constraints: tuple[str, ...]
    history_bits: tuple[float, ...]  # relaxed min data after each BCD iteration
    iterations: int
    initial: str  # which initial trajectory won
    starts: dict[str, float] = field(default_factory=dict)  # min data (relaxed) reached from each start
    rounding: str = "milp"
    schedule_gap: float = 0.0  # the binary schedule MILP's relative gap when it stopped unproved (0: optimal)
    sca_steps: int = 0  # trajectory solves over all starts and the fixed-schedule steps
    sca_builds: int = 0  # times a cvxpy problem was built (1 with DPP, every step when rebuilding, 0 assembled directly)
    sca_failures: int = 0  # SCA steps the conic solver failed on; each ended its start's descent

    @property
    def min_data_bits(self) -> float:
        return float(self.data_bits.min())

    @property
    def energy_slack_j(self) -> float:
        return self.energy_budget_j - self.energy_j


def collector_accel_mps2(scenario: Scenario) -> float:
    """The acceleration UAV 1's plan may use. With auxiliaries it keeps only a share of the limit:
    an auxiliary's acceleration is UAV 1's plus that of its offset, so a UAV 1 at the limit would
    leave the auxiliaries none to move between POPs."""
    a = scenario.uavs.max_accel_mps2
    return a * scenario.optimiser.collector_accel_share if scenario.uavs.count > 1 else a


# --- the worst-case rate as a function of the squared horizontal distance --------------------


def _rate_and_slope(scenario: Scenario, q_m2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f(q) = log2(1 + c0 / D^(alpha/2)), D = (sqrt(q) + r)^2 + dH^2, in bit/s/Hz, and df/dq (per m^2)."""
    r = scenario.sensor_radii_m()[:, None]
    dh = (scenario.uavs.altitude_m - scenario.sensor_heights_m())[:, None]
    c0 = scenario.radio.snr_ref
    a = scenario.radio.path_loss_exponent
    q = np.maximum(q_m2, Q_FLOOR_M2)
    rq = np.sqrt(q)
    d = (rq + r) ** 2 + dh**2
    da = d ** (a / 2)
    f = np.log2(1.0 + c0 / da)
    df_dd = -LOG2_E * (a / 2) * c0 / (d * (da + c0))
    return f, df_dd * (1.0 + r / rq)


# --- schedule: LP (sP1-1) and exact binary MILP ------------------------------------------------


# Weight of total data beside the max-min objective. The max-min LP is degenerate: slots a sensor
# does not need go to any sensor at all, and a different one each iteration. A tiny reward for
# total data hands them to the sensor with the best rate, which keeps schedules near the sensors
# and stable from one iteration to the next (and the DPP pattern settled), and costs no min data.
TOTAL_DATA_WEIGHT = 1e-6


def _slot_matrices(m: int, w: int) -> tuple[csr_array, csr_array]:
    """Sparse maps from x (flattened sensor-major, M W entries) to per-sensor sums and per-slot sums."""
    cols = np.arange(m * w)
    per_sensor = csr_array((np.ones(m * w), (np.repeat(np.arange(m), w), cols)), shape=(m, m * w))
    per_slot = csr_array((np.ones(m * w), (np.tile(np.arange(w), m), cols)), shape=(w, m * w))
    return per_sensor, per_slot


#: Schedule cells above which BCD's LPs restart HiGHS's simplex from the last optimal basis
#: (WarmScheduleLP). Below, each is solved afresh, which is as fast there (0.016 s at 5 x 250) and
#: keeps the smaller plans as they were: a 1e-13 change of the schedule moves the POP search's
#: answer (docs/design.md, numerical lessons).
WARM_LP_MIN_CELLS = 3000


def _lp_form(rates: np.ndarray, wt: np.ndarray) -> tuple[np.ndarray, csc_array, np.ndarray]:
    """The schedule LP as min c x s.t. A x <= b, 0 <= x[:MW] <= 1, lambda = x[MW] >= 0."""
    m, w = rates.shape
    per_sensor, per_slot = _slot_matrices(m, w)
    scale = max(float(rates.max()), 1e-300)
    c = np.concatenate([-TOTAL_DATA_WEIGHT * rates.ravel() / scale / w, [-1.0 / scale]])
    # -sum_w R x + lambda <= 0 for every sensor; sum_m x <= 1 for every slot.
    a_data = hstack([-(per_sensor.multiply(rates.ravel()[None, :])), csr_array(wt[:, None])])
    a_slot = hstack([per_slot, csr_array((w, 1))])
    return c, vstack([a_data, a_slot]).tocsc(), np.concatenate([np.zeros(m), np.ones(w)])


def schedule_lp(rates: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """max lambda s.t. sum_w R[m,w] x[m,w] >= weights[m] lambda, sum_m x[m,w] <= 1, 0 <= x <= 1.

    rates (M, W) in any unit, weights (M,) >= 0 with a positive one (default all 1: max-min data);
    returns x (M, W) and lambda in the rates' unit (per slot)."""
    m, w = rates.shape
    wt = np.ones(m) if weights is None else np.asarray(weights, float)
    n = m * w
    c, a, b = _lp_form(rates, wt)
    res = linprog(
        c,
        A_ub=a,
        b_ub=b,
        bounds=[(0.0, 1.0)] * n + [(0.0, None)],
        method="highs",
    )
    if res.status != 0:
        raise SolverError(f"schedule LP: HiGHS status {res.status}: {res.message}")
    return _lp_answer(rates, res.x, wt)


def _lp_answer(rates: np.ndarray, col: np.ndarray, wt: np.ndarray) -> tuple[np.ndarray, float]:
    """The schedule x (M, W) from the LP's column values, and its max-min value."""
    x = np.clip(np.asarray(col)[: rates.size].reshape(rates.shape), 0.0, 1.0)
    return x, weighted_min((rates * x).sum(axis=1), wt)


class WarmScheduleLP:
    """schedule_lp for one BCD descent above WARM_LP_MIN_CELLS cells: each solve starts HiGHS's
    simplex from the last optimal basis (the first of a descent from none). BCD changes the rates
    a little per iteration, so few pivots follow: 0.09 s against 0.40 for HiGHS's interior point
    and 0.68 for its simplex from scratch at 50 sensors over 600 slots, 0.02 against 0.14 and
    0.24 at 30 over 400, to the same vertex within 1e-13. A solve that does not end optimal is
    done again by schedule_lp."""

    def __init__(self, weights: np.ndarray) -> None:
        self.weights = np.asarray(weights, float)
        self._basis = None

    def solve(self, rates: np.ndarray) -> tuple[np.ndarray, float]:
        import highspy

        m, w = rates.shape
        n = m * w
        c, a, b = _lp_form(rates, self.weights)
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = n + 1, m + w
        lp.col_cost_ = c
        lp.col_lower_ = np.zeros(n + 1)
        lp.col_upper_ = np.concatenate([np.ones(n), [highspy.kHighsInf]])
        lp.row_lower_ = np.full(m + w, -highspy.kHighsInf)
        lp.row_upper_ = b
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = a.indptr, a.indices, a.data
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.passModel(lp)
        if self._basis is not None:
            h.setBasis(self._basis)
        h.run()
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            self._basis = None
            return schedule_lp(rates, self.weights)
        self._basis = h.getBasis()
        return _lp_answer(rates, h.getSolution().col_value, self.weights)


def weighted_min(data: np.ndarray, weights: np.ndarray) -> float:
    """min over sensors with a positive weight of data / weight: the max-min objective's value."""
    pos = weights > 0
    return float((data[pos] / weights[pos]).min())


@contextlib.contextmanager
def _native_stdout_silenced() -> Iterator[None]:
    """HiGHS's MIP solver prints debug lines ("HighsMipSolverData::...") from C++ straight to file
    descriptor 1 whatever its output options say; they mean nothing to a user and stdout carries
    results, so point descriptor 1 at /dev/null while it runs."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
        null = os.open(os.devnull, os.O_WRONLY)
    except (OSError, ValueError):
        yield
        return
    try:
        os.dup2(null, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


#: Branch-and-bound nodes the binary schedule's MILP may explore. A node limit, not a time
#: limit, so that a plan does not depend on how busy the machine is: with the 3 s time limit
#: the same 30-sensor scenario planned differently in two runs. The presets prove optimality in
#: 0 and 54 nodes; 30 sensors over 400 slots stop at a stated gap (3.0 % at 500 nodes, 2.3 % at
#: 1000, 1.7 % at 3000, about 200 nodes a second). A node costs more as the MILP grows (100
#: sensors over 400 slots took 44 s for 500), so above MILP_NODE_BUDGET / 500 binaries the limit
#: falls in proportion, to no fewer than 50 nodes. The time limit stays as a safety net.
MILP_NODE_LIMIT = 500
MILP_NODE_BUDGET = 260_000  # nodes x binaries
MILP_TIME_LIMIT_S = 60.0


def milp_node_limit(binaries: int) -> int:
    """Nodes the binary schedule's MILP may explore with this many binaries."""
    return int(np.clip(MILP_NODE_BUDGET // max(binaries, 1), 50, MILP_NODE_LIMIT))


def schedule_binary(
    rates: np.ndarray,
    relaxed: np.ndarray,
    *,
    node_limit: int | None = None,
    time_limit_s: float = MILP_TIME_LIMIT_S,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, str, float]:
    """One sensor per slot maximising the minimum data: a MILP (HiGHS) on the given rates.

    The full MILP is slow to prove (the max-min objective has many symmetric optima), and the LP
    answer is nearly integral: a basic solution splits at most M slots. So slots far from any
    split or change of sensor keep the LP's sensor, and the MILP decides the rest, each slot
    among the sensors the LP serves nearby. Falls back to argmax rounding if the MILP finds
    nothing in time. Returns x (M, W) in {0, 1}, how it was made, and the MILP's relative gap
    (0 when proved optimal: the min data is within that share of the best binary schedule's)."""
    m, w = rates.shape
    owner = relaxed.argmax(axis=0)
    whole = relaxed.max(axis=0) > 1 - 1e-7
    unsettled = ~whole | np.concatenate([[False], owner[1:] != owner[:-1]]) | np.concatenate([owner[:-1] != owner[1:], [False]])
    reach = 2  # slots either side of an unsettled slot that may change hands
    free_mask = unsettled.copy()
    for k in range(1, reach + 1):
        free_mask[k:] |= unsettled[:-k]
        free_mask[:-k] |= unsettled[k:]
    free = np.flatnonzero(free_mask)
    x = np.zeros((m, w))
    fixed = np.flatnonzero(~free_mask)
    x[owner[fixed], fixed] = 1.0
    if free.size == 0:
        return x, "lp-integral", 0.0
    base_data = (rates * x).sum(axis=1)
    pairs = []  # (sensor, slot) candidates
    for slot in free:
        lo, hi = max(0, slot - reach), min(w, slot + reach + 1)
        cands = np.flatnonzero(relaxed[:, lo:hi].max(axis=1) > 1e-9)
        pairs.extend((int(j), int(slot)) for j in cands)
    pj = np.array([p[0] for p in pairs])
    ps = np.array([p[1] for p in pairs])
    n = len(pairs)
    slot_index = {int(s_): i for i, s_ in enumerate(free)}
    c = np.zeros(n + 1)
    c[-1] = -1.0
    a_data = np.zeros((m, n + 1))
    a_data[pj, np.arange(n)] = rates[pj, ps]
    a_data[:, -1] = -(np.ones(m) if weights is None else np.asarray(weights, float))
    a_slot = np.zeros((free.size, n + 1))
    a_slot[[slot_index[int(s_)] for s_ in ps], np.arange(n)] = 1.0
    with _native_stdout_silenced():
        res = milp(
            c,
            constraints=[LinearConstraint(a_data, -base_data, np.inf), LinearConstraint(a_slot, 0.0, 1.0)],
            integrality=np.concatenate([np.ones(n), [0]]),
            bounds=Bounds(np.zeros(n + 1), np.concatenate([np.ones(n), [np.inf]])),
            options={"time_limit": time_limit_s, "node_limit": milp_node_limit(n) if node_limit is None else node_limit, "mip_rel_gap": 1e-6},
        )
    if res.x is None:
        x[owner[free], free] = 1.0
        return x, "argmax", math.nan
    chosen = np.round(res.x[:n]) > 0.5
    x[pj[chosen], ps[chosen]] = 1.0
    if res.status == 0:
        return x, "milp", 0.0
    gap = float(getattr(res, "mip_gap", math.nan))
    return x, ("milp-time-limited" if "time limit" in str(res.message).lower() else "milp-node-limited"), gap


def schedule_for_path(scenario: Scenario, positions_m: np.ndarray, schedule: np.ndarray) -> tuple[np.ndarray, bool]:
    """The binary schedule (W,) 1-based or 0 for UAV 1's path positions_m (W + 1, 2) as it will be
    flown: the LP and MILP solved on its rates, kept when it serves the poorest sensor (by the
    requirement weights) better than `schedule`, which is returned otherwise. Returns the
    schedule and whether it is the new one.

    The POP holds re-time the path after sub-problem 1 (UAV 1 stops at each POP, and makes the
    time up between them), and carry the schedule along by time: near a POP UAV 1 now lingers,
    and elsewhere it passes faster, so the sensors' rates are not those the schedule was made
    for (the arducopter preset with 5 sensors: 414.3 Mbit planned, 392.4 on the re-timed path
    with the schedule carried along, 419.3 with it solved again)."""
    sched = np.asarray(schedule, dtype=int)
    units = _data_units(scenario, np.asarray(positions_m, dtype=float))
    wts = scenario.sensor_weights()
    x_rel, _ = schedule_lp(units, wts)
    x_bin, _, _ = schedule_binary(units, x_rel, weights=wts)
    new = sensor_per_slot(x_bin)
    if weighted_min(scheduled_sum(units, new), wts) > weighted_min(scheduled_sum(units, sched), wts) * (1 + 1e-9):
        return new, True
    return sched, False


def sensor_per_slot(x_bin: np.ndarray) -> np.ndarray:
    """A binary schedule (M, W) as the sensor each slot serves (W,): 1-based, 0 for none."""
    return np.where(x_bin.max(axis=0) > 0.5, x_bin.argmax(axis=0) + 1, 0).astype(int)


def scheduled_sum(per_slot: np.ndarray, schedule: np.ndarray) -> np.ndarray:
    """Every sensor's sum (M,) of per_slot (M, W) (rates, data per slot) over the slots the
    schedule (W,) 1-based or 0 gives it."""
    sched = np.asarray(schedule)
    return np.array([per_slot[j, sched == j + 1].sum() for j in range(per_slot.shape[0])])


# --- initial trajectories ------------------------------------------------------------------------


def _speed_profile_min_energy(scenario: Scenario, distance_m: float) -> np.ndarray:
    """Slot speeds covering `distance_m` in T with the least propulsion energy.

    P(V) is concave near hover, so mixing two speeds can beat one: take the lower convex hull
    of P on [0, V_max] at the mean speed d / T."""
    w = scenario.time.slots
    tau = scenario.time.slot_s
    vmax = scenario.uavs.max_speed_mps
    vbar = distance_m / (w * tau)
    grid = np.linspace(0.0, vmax, 2001)
    p = propulsion_power_w(grid, scenario.propulsion)
    hull = [0]
    for i in range(1, grid.size):
        while len(hull) >= 2:
            i0, i1 = hull[-2], hull[-1]
            if (p[i1] - p[i0]) * (grid[i] - grid[i0]) >= (p[i] - p[i0]) * (grid[i1] - grid[i0]):
                hull.pop()
            else:
                break
        hull.append(i)
    hv = grid[hull]
    k = int(np.searchsorted(hv, vbar))
    if k == 0 or hv[min(k, len(hv) - 1)] == vbar:
        return np.full(w, vbar)
    va, vb = hv[k - 1], hv[min(k, len(hv) - 1)]
    # n_b slots at vb and the rest at va, then a uniform correction to hit the distance exactly.
    n_b = int(round(w * (vbar - va) / (vb - va)))
    v = np.where(np.arange(w) < n_b, vb, va)
    v *= vbar / max(v.mean(), 1e-12)
    return np.minimum(v, vmax)


def _along(route_m: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """Points at fractions `frac` of a polyline's length."""
    seg = np.linalg.norm(np.diff(route_m, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.asarray(frac) * s[-1]
    return np.column_stack([np.interp(target, s, route_m[:, 0]), np.interp(target, s, route_m[:, 1])])


def _route_time_s(route_m: np.ndarray, speed_mps: float, accel_mps2: float) -> float:
    legs = np.linalg.norm(np.diff(route_m, axis=0), axis=1)
    return float(sum(_leg_time_s(float(L), speed_mps, accel_mps2) for L in legs if L > 0))


def straight_route(scenario: Scenario, extra_m: float = 0.0, ko: Keepout | None = None) -> np.ndarray:
    """UAV 1's shortest way from start to end around the keep-out set (K, 2; default UAV 1's):
    the straight line when nothing is in the way. Raises InfeasibleError when there is none."""
    start = np.asarray(scenario.uavs.start_m, float)
    end = np.asarray(scenario.uavs.end_m, float)
    ko = collector_keepout(scenario) if ko is None else ko
    return routed(ko, np.vstack([start, end]), what="UAV 1's launch-to-landing", extra_m=extra_m)


def _clear_of_keepout(ko: Keepout, build: Callable[[float], np.ndarray]) -> np.ndarray:
    """build(extra_m) with the routes' clearance raised until the sampled path's chords (which
    cut the routes' corners) keep the clearance too."""
    extra = 0.0
    for _ in range(8):
        traj = build(extra)
        short = ko.shortfall_m(traj)
        if short <= 1e-9:
            return traj
        extra = 2 * extra + 2 * short + 0.5
    return traj


def straight_trajectory(scenario: Scenario, speeds_mps: np.ndarray | None = None) -> np.ndarray:
    """Start to end on the straight line (around the no-fly zones: the shortest route) in exactly
    T, (W + 1, 2). With slot speeds given, at those; else at rest at both ends, a trapezoid at the
    acceleration limit (constant speed when there is none); a route's corners are flown rest to
    rest under an acceleration limit (a slot model corner is a speed change)."""
    ko = collector_keepout(scenario)
    if ko.count:
        return _clear_of_keepout(ko, lambda extra: _straight_on(scenario, straight_route(scenario, extra, ko), speeds_mps))
    start = np.asarray(scenario.uavs.start_m, float)
    end = np.asarray(scenario.uavs.end_m, float)
    return _straight_on(scenario, np.vstack([start, end]), speeds_mps)


def _straight_on(scenario: Scenario, route_m: np.ndarray, speeds_mps: np.ndarray | None) -> np.ndarray:
    start, end = route_m[0], route_m[-1]
    w, tau = scenario.time.slots, scenario.time.slot_s
    d = float(np.linalg.norm(np.diff(route_m, axis=0), axis=1).sum())
    if d == 0:
        return np.tile(start, (w + 1, 1))
    a = collector_accel_mps2(scenario)
    if len(route_m) > 2:
        if speeds_mps is not None or math.isinf(a):
            if speeds_mps is None:
                frac = np.linspace(0.0, 1.0, w + 1)
            else:
                s = np.concatenate([[0.0], np.cumsum(speeds_mps)])
                frac = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, w + 1)
            return _along(route_m, frac)
        t_total = w * tau
        vmax = scenario.uavs.max_speed_mps
        lo, hi = 1e-9, vmax
        if _route_time_s(route_m, hi, a) > t_total:
            v = hi  # check_feasible has said whether it fits at all; the last slots then hold the end
        else:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if _route_time_s(route_m, mid, a) <= t_total else (mid, hi)
            v = hi
        return _sample_timeline(route_m, np.zeros(len(route_m)), v, a, np.arange(w + 1) * tau)
    if speeds_mps is not None:
        s = np.concatenate([[0.0], np.cumsum(speeds_mps)])
        frac = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, w + 1)
        return start + frac[:, None] * (end - start)
    t_total = w * tau
    if math.isinf(a):
        v = d / t_total
    else:
        # T = d / v + v / a  ->  v^2 - a T v + a d = 0, the smaller root.
        disc = max((a * t_total) ** 2 - 4 * a * d, 0.0)
        v = (a * t_total - math.sqrt(disc)) / 2
    return _sample_timeline(np.vstack([start, end]), np.zeros(2), v, a, np.arange(w + 1) * tau)


def visit_order(start: np.ndarray, end: np.ndarray, points: np.ndarray) -> list[int]:
    """Order of visiting `points` on the shortest open path start -> points -> end.

    Exact (Held-Karp) up to 10 points, else nearest neighbour improved by 2-opt."""
    m = points.shape[0]
    if m == 0:
        return []
    nodes = np.vstack([start, points, end])
    dist = np.linalg.norm(nodes[:, None] - nodes[None, :], axis=-1)
    if m <= 10:
        best: dict[tuple[int, int], tuple[float, int]] = {}
        for j in range(m):
            best[(1 << j, j)] = (dist[0, j + 1], -1)
        for size in range(2, m + 1):
            for subset in itertools.combinations(range(m), size):
                mask = sum(1 << j for j in subset)
                for j in subset:
                    prev = mask & ~(1 << j)
                    best[(mask, j)] = min(
                        (best[(prev, k)][0] + dist[k + 1, j + 1], k) for k in subset if k != j
                    )
        full = (1 << m) - 1
        _, last = min((best[(full, j)][0] + dist[j + 1, m + 1], j) for j in range(m))
        order, mask = [], full
        while last != -1:
            order.append(last)
            last, mask = best[(mask, last)][1], mask & ~(1 << last)
        return order[::-1]
    order = []
    left = set(range(m))
    cur = 0
    while left:
        nxt = min(left, key=lambda j: dist[cur, j + 1])
        order.append(nxt)
        left.remove(nxt)
        cur = nxt + 1

    def length(o: list[int]) -> float:
        seq = [0] + [j + 1 for j in o] + [m + 1]
        return float(sum(dist[a, b] for a, b in zip(seq, seq[1:])))

    improved = True
    while improved:
        improved = False
        for i in range(m - 1):
            for k in range(i + 1, m):
                cand = order[:i] + order[i : k + 1][::-1] + order[k + 1 :]
                if length(cand) < length(order) - 1e-9:
                    order, improved = cand, True
    return order


def _leg_time_s(length_m: float, speed_mps: float, accel_mps2: float) -> float:
    """Rest-to-rest time over a leg: a trapezoid (or triangle) at the acceleration limit."""
    if math.isinf(accel_mps2):
        return length_m / speed_mps
    if length_m >= speed_mps**2 / accel_mps2:
        return length_m / speed_mps + speed_mps / accel_mps2
    return 2 * math.sqrt(length_m / accel_mps2)


def _leg_distance_m(t_s: np.ndarray, length_m: float, speed_mps: float, accel_mps2: float) -> np.ndarray:
    """Distance flown after t_s on a rest-to-rest leg (see _leg_time_s)."""
    total = _leg_time_s(length_m, speed_mps, accel_mps2)
    t = np.clip(t_s, 0.0, total)
    if math.isinf(accel_mps2):
        return speed_mps * t
    peak = min(speed_mps, math.sqrt(length_m * accel_mps2))
    t_acc = peak / accel_mps2
    up = 0.5 * accel_mps2 * np.minimum(t, t_acc) ** 2
    cruise = peak * np.clip(t - t_acc, 0.0, total - 2 * t_acc)
    down_t = np.clip(t - (total - t_acc), 0.0, t_acc)
    down = peak * down_t - 0.5 * accel_mps2 * down_t**2
    return np.minimum(up + cruise + down, length_m)


def _sample_timeline(
    knots_m: np.ndarray, hold_s: np.ndarray, speed_mps: float, accel_mps2: float, times_s: np.ndarray
) -> np.ndarray:
    """Positions at `times_s` of a vehicle flying the polyline `knots_m`, each leg rest to rest at
    `speed_mps` and `accel_mps2`, holding hold_s[k] at knot k. Slot-average speeds then stay
    within the speed limit and change by at most accel tau between slots."""
    out = np.tile(knots_m[-1], (times_s.size, 1)).astype(float)
    t0 = 0.0
    done = np.zeros(times_s.size, dtype=bool)
    for k in range(len(knots_m)):
        if hold_s[k] > 0:
            sel = ~done & (times_s < t0 + hold_s[k])
            out[sel] = knots_m[k]
            done |= sel
            t0 += hold_s[k]
        if k + 1 < len(knots_m):
            seg = knots_m[k + 1] - knots_m[k]
            length = float(np.linalg.norm(seg))
            dur = _leg_time_s(length, speed_mps, accel_mps2) if length > 0 else 0.0
            sel = ~done & (times_s < t0 + dur)
            if length > 0 and sel.any():
                frac = _leg_distance_m(times_s[sel] - t0, length, speed_mps, accel_mps2) / length
                out[sel] = knots_m[k] + frac[:, None] * seg
            done |= sel
            t0 += dur
    return out


def visit_trajectory(scenario: Scenario) -> np.ndarray:
    """A path through the sensors in the shortest order, each leg flown rest to rest at near
    V_max within the acceleration limit, the spare time spent hovering over each sensor equally;
    detours shrunk toward the start-end line when the path takes longer than T. (W + 1, 2)."""
    start = np.asarray(scenario.uavs.start_m, float)
    end = np.asarray(scenario.uavs.end_m, float)
    sensors = scenario.sensor_positions_m()
    order = visit_order(start, end, sensors)
    pts = sensors[order]
    w, tau = scenario.time.slots, scenario.time.slot_s
    t_total = w * tau
    speed = 0.95 * scenario.uavs.max_speed_mps
    axis = end - start
    span = float(np.dot(axis, axis))
    proj = start + (np.clip((pts - start) @ axis / span, 0, 1)[:, None] * axis if span > 0 else 0 * pts)

    ko = collector_keepout(scenario)

    def knots(alpha: float, extra: float) -> np.ndarray:
        kn = np.vstack([start, proj + alpha * (pts - proj), end])
        if ko.count:
            kn[1:-1] = [ko.push_out(p, extra) for p in kn[1:-1]]
        return kn

    def route(alpha: float, extra: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The knots joined around the keep-out set (extra m wider), and which route points are knots."""
        kn = knots(alpha, extra)
        if not ko.count:
            return kn, np.ones(len(kn), bool)
        pieces, is_knot = [kn[:1]], [True]
        for k in range(1, len(kn)):
            leg = routed(ko, kn[k - 1 : k + 1], what="UAV 1's visit", extra_m=extra)
            pieces.append(leg[1:])
            is_knot += [False] * (len(leg) - 2) + [True]
        return np.vstack(pieces), np.asarray(is_knot)

    accel = collector_accel_mps2(scenario)

    def flight_s(alpha: float, extra: float = 0.0) -> float:
        legs = np.linalg.norm(np.diff(route(alpha, extra)[0], axis=0), axis=1)
        return float(sum(_leg_time_s(float(L), speed, accel) for L in legs if L > 0))

    if flight_s(0.0) > t_total:
        # Even the straight line does not fit at the 5% margin: fly it at the full speed
        # (check_feasible has made sure that it fits then).
        speed = scenario.uavs.max_speed_mps
    alpha = 1.0
    if flight_s(1.0) > t_total:
        lo, hi = 0.0, 1.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if flight_s(mid) <= t_total else (lo, mid)
        alpha = lo

    def build(extra: float) -> np.ndarray:
        kn, is_knot = route(alpha, extra)
        spare = max(t_total - flight_s(alpha, extra), 0.0)
        hold = np.zeros(len(kn))
        hold[np.flatnonzero(is_knot)[1:-1]] = spare / max(len(pts), 1)
        if len(pts) == 0:
            hold[0] = spare
        return _sample_timeline(kn, hold, speed, accel, np.arange(w + 1) * tau)

    return _clear_of_keepout(ko, build) if ko.count else build(0.0)


def _fit_energy(scenario: Scenario, traj: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Blend `traj` toward the least-energy `fallback` until it meets E_max (speed stays within
    V_max: a convex combination of two feasible paths is feasible for the speed limit)."""
    tau, p = scenario.time.slot_s, scenario.propulsion
    # A little inside the budget: an SCA step started on the boundary has no strictly feasible
    # point in its first linearisation and the conic solver can fail on it.
    e_max = scenario.uavs.energy_budget_j - ENERGY_MARGIN * (scenario.uavs.energy_budget_j - min_energy_j(scenario))
    if trajectory_energy_j(traj, tau, p) <= e_max:
        return traj
    ko = collector_keepout(scenario)
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        cand = mid * traj + (1 - mid) * fallback
        lo, hi = (mid, hi) if trajectory_energy_j(cand, tau, p) <= e_max else (lo, mid)
    out = lo * traj + (1 - lo) * fallback
    # A blend of two paths around a zone can cut through it: then the fallback alone.
    return out if not ko.count or ko.shortfall_m(out) <= 1e-9 else fallback


# --- feasibility before solving ------------------------------------------------------------------


def min_energy_j(scenario: Scenario) -> float:
    """Least propulsion energy of any trajectory from start to end in T (slot model)."""
    route = straight_route(scenario)
    v = _speed_profile_min_energy(scenario, float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum()))
    return float(scenario.time.slot_s * propulsion_power_w(v, scenario.propulsion).sum())


def check_feasible(scenario: Scenario) -> None:
    """Raise InfeasibleError naming the constraint that no trajectory of UAV 1 can meet."""
    share_note = (
        f" (optimiser.speed_share {scenario.optimiser.speed_share:g} of uavs.max_speed_mps)"
        if scenario.optimiser.speed_share < 1.0
        else ""
    )
    scenario = scenario.for_planning()
    route = straight_route(scenario)  # raises when the zones leave no way through
    d = float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())
    around = " (around the no-fly zones)" if len(route) > 2 else ""
    reach = scenario.uavs.max_speed_mps * scenario.time.duration_s
    if d > reach * (1 + 1e-12):
        raise InfeasibleError(
            f"speed: start-to-end distance{around} {d:.1f} m exceeds V_max T = {scenario.uavs.max_speed_mps:g} m/s{share_note} x "
            f"{scenario.time.duration_s:g} s = {reach:.1f} m; raise uavs.max_speed_mps or the time slots"
        )
    a = collector_accel_mps2(scenario)
    if not math.isinf(a):
        t_total, vmax = scenario.time.duration_s, scenario.uavs.max_speed_mps
        reach_a = vmax * (t_total - vmax / a) if vmax / a <= t_total / 2 else a * t_total**2 / 4
        if d > reach_a * (1 + 1e-12):
            raise InfeasibleError(
                f"acceleration: from rest to rest within {t_total:g} s at {a:g} m/s^2 (UAV 1's share of "
                f"uavs.max_accel_mps2) and "
                f"V_max = {vmax:g} m/s{share_note} a UAV covers {reach_a:.1f} m, less than the start-to-end{around} {d:.1f} m; "
                f"raise the acceleration, the speed or the time slots"
            )
    e_min = min_energy_j(scenario)
    if scenario.uavs.energy_budget_j < e_min:
        raise InfeasibleError(
            f"energy: flying start to end in {scenario.time.duration_s:g} s needs at least {e_min / 1e3:.2f} kJ, "
            f"above uavs.energy_budget_j = {scenario.uavs.energy_budget_j / 1e3:.2f} kJ; raise the budget"
        )


# --- the SCA step (sP1-4), built once ------------------------------------------------------------


#: Schedule cells (sensors x slots) up to which the SCA step is one DPP problem (TrajectoryStep);
#: above, it is assembled straight into Clarabel (mission.optimise.collector_step). The presets are
#: 500 and 1250 cells, and keep their plans bit for bit: the direct assembly is as fast from the
#: first step (0.07 s against DPP's 0.09 at 5 x 250, after DPP's 0.9 s compile), but a different
#: programme, and a difference of solver round-off moves the POP search's answer (the preset's
#: mean CRLB went from 13.8 to 16.0 m^2 on it). At 12000 cells a DPP step was slower than a
#: cvxpy rebuild (0.41 s against 0.33), which is 0.25-0.3 s; the direct assembly is 0.15 s.
DPP_MAX_CELLS = 3000
#: ... and up to which cvxpy's parameter tensor stays this small (MB, dpp_tensor_mb): it grows
#: with the square of the slots even for one sensor. One sensor over 1000 slots took 2.4 GB
#: with DPP and 127 MB rebuilt, two over 1500 6.3 GB and 141 MB, and the rebuilds were faster
#: (3.9 s against 5.9, 7.9 against 33.7) with the same min data to 0.01 Mbit.
DPP_MAX_TENSOR_MB = 600.0
#: How TrajectoryStep solves: one DPP problem, cvxpy rebuilt with constants every step (the
#: benchmark's naive variant, and the reference the direct assembly is tested against), or
#: assembled straight into Clarabel.
STEP_KINDS = ("dpp", "rebuild", "conic")


def _parasitic_w_per_cube(pr: Propulsion) -> float:
    """Eq. 14's parasitic term per (m/s)^3: 0.5 d0 rho s A."""
    return 0.5 * pr.fuselage_drag_ratio * pr.air_density_kgpm3 * pr.rotor_solidity * pr.rotor_area_m2


def dpp_tensor_mb(sensors: int, slots: int) -> float:
    """cvxpy's parameter tensor of the DPP SCA step (MB), fitted to peak resident memory above
    the imports: W^2 (2 + 0.4 M) KiB, within 20 % from 5 x 100 to 3 x 1000 (paper profile)."""
    return slots * slots * (2.0 + 0.4 * sensors) / 1024.0


def uses_dpp(sensors: int, slots: int) -> bool:
    """Whether TrajectoryStep builds one DPP problem (else it assembles each step directly)."""
    return sensors * slots <= DPP_MAX_CELLS and dpp_tensor_mb(sensors, slots) <= DPP_MAX_TENSOR_MB


class TrajectoryStep:
    """sP1-4, one SCA step per call: as one DPP problem per scenario (Parameters carry the tangent
    points and the schedule) up to DPP_MAX_CELLS, assembled straight into Clarabel above.

    Variables (scaled): U (W + 1, 2) positions / 100 m, sig (W,) the induced-power slack, lam.
    The cubic and inverse-square terms use exact power cones: cvxpy's default SOC approximation
    of them made the DPP compile 4x slower. A sparse schedule Parameter was tried and dropped: its
    pattern moves as BCD reassigns slots, and each recompile cost more than the one dense compile.

    The dense (M, W) schedule Parameter multiplies the positions, and cvxpy's parameter tensor for
    that grows as (M W)^2: 30 sensors over 400 slots compiled for 4.5 s to 2.6 GB, and every solve
    then took longer to map the parameters than a fresh build with constants takes (0.41 s against
    0.33 s). Above DPP_MAX_CELLS schedule cells, or a tensor above DPP_MAX_TENSOR_MB, each step
    is therefore assembled directly (`conic`), with only the schedule's nonzero cells in its data
    rows: the whole plan of 30 sensors over 400 slots peaks at 129 MB, the imports' 110 included."""

    def __init__(self, scenario: Scenario, *, how: str | None = None, with_hull: bool = True) -> None:
        self.scenario = scenario
        self.with_hull = with_hull
        w, m = scenario.time.slots, scenario.sensor_count
        if how not in (None, *STEP_KINDS):
            raise ValueError(f"TrajectoryStep: how must be one of {STEP_KINDS}, not {how!r}")
        # None: by size (above).
        self.how = ("dpp" if uses_dpp(m, w) else "conic") if how is None else how
        self.w, self.m = w, m
        tau = scenario.time.slot_s
        vmax = scenario.uavs.max_speed_mps
        pr = scenario.propulsion
        self.kv = LENGTH_UNIT_M / (tau * vmax)  # scaled position step -> velocity / V_max
        self.a_ind = (vmax / pr.induced_velocity_mps) ** 2
        self.sensors_u = scenario.sensor_positions_m() / LENGTH_UNIT_M
        self.e_scale = tau * w * (pr.blade_profile_w + pr.induced_w)
        self.weights = scenario.sensor_weights()
        self.keepout = collector_keepout(scenario)
        if self.how != "conic":  # cvxpy's forms: the tangents and the schedule as Parameters
            import cvxpy as cp  # a quarter of a second to import: only where these forms are used
            self.C = cp.Parameter((m, w), nonneg=True, name="C")
            self.K = cp.Parameter(m, name="K")
            self.Sl = cp.Parameter(w, nonneg=True, name="sigma_l")
            self.Vl = cp.Parameter((w, 2), name="v_l")
            self.Kv = cp.Parameter(w, name="k_v")
            # One separating line per segment and convex piece of the keep-out set (mission.optimise.keepout).
            self.Zn = [cp.Parameter((w, 2), name=f"zone_n{k}") for k in range(self.keepout.count)]
            self.Zc = [cp.Parameter(w, name=f"zone_c{k}") for k in range(self.keepout.count)]
        self.solves = 0
        self.failures = 0
        self.builds = 0
        if self.how == "dpp":
            self._problem = self._build(self.C, self.K, self.Sl, self.Vl, self.Kv)
            if not self._problem.is_dcp(dpp=True):
                raise AssertionError("trajectory SCA problem is not DPP")
            self.builds = 1
        elif self.how == "conic":
            self._conic = self._conic_problem()

    def _conic_problem(self) -> CollectorStepProblem:
        s = self.scenario
        pr = s.propulsion
        vmax, tau = s.uavs.max_speed_mps, s.time.slot_s
        c_par = _parasitic_w_per_cube(pr)
        ko = self.keepout
        hull = self.w > 1 and self.with_hull
        return CollectorStepProblem(
            slots=self.w,
            start_u=np.asarray(s.uavs.start_m, float) / LENGTH_UNIT_M,
            end_u=np.asarray(s.uavs.end_m, float) / LENGTH_UNIT_M,
            kv=self.kv,
            a_ind=self.a_ind,
            sensors_u=self.sensors_u,
            weights=self.weights,
            energy_const=tau * pr.blade_profile_w * self.w / self.e_scale,
            energy_sq=tau * pr.blade_profile_w * 3 * vmax**2 / pr.tip_speed_mps**2 / self.e_scale,
            energy_cube=tau * c_par * vmax**3 / self.e_scale,
            energy_sig=tau * pr.induced_w / self.e_scale,
            energy_budget=s.uavs.energy_budget_j / self.e_scale,
            accel_dv=collector_accel_mps2(s) * tau / vmax,
            hull_n=ko.hull_n if hull else None,
            hull_c=ko.hull_c / LENGTH_UNIT_M if hull else None,
        )

    def _build(self, C, K, Sl, Vl, Kv) -> cp.Problem:  # noqa: N803 (math names)
        import cvxpy as cp

        s = self.scenario
        pr = s.propulsion
        vmax = s.uavs.max_speed_mps
        tau = s.time.slot_s
        self.U = U = cp.Variable((self.w + 1, 2), name="U")  # noqa: N806
        self.sig = sig = cp.Variable(self.w, nonneg=True, name="sigma")
        self.lam = lam = cp.Variable(name="lam")
        V = self.kv * (U[1:] - U[:-1])  # noqa: N806
        speed = cp.norm(V, axis=1)
        q = cp.sum(cp.square(U[1:]), axis=1)
        quad = C @ q - 2 * cp.sum(cp.multiply(self.sensors_u, C @ U[1:]), axis=1)
        blade = pr.blade_profile_w * (self.w + 3 * vmax**2 / pr.tip_speed_mps**2 * cp.sum(cp.square(V)))
        c_par = _parasitic_w_per_cube(pr)
        parasitic = c_par * vmax**3 * cp.sum(cp.power(speed, 3, approx=False))
        energy = tau * (blade + parasitic + pr.induced_w * cp.sum(sig)) / self.e_scale
        cons = [
            U[0] == np.asarray(s.uavs.start_m) / LENGTH_UNIT_M,
            U[self.w] == np.asarray(s.uavs.end_m) / LENGTH_UNIT_M,
            speed <= 1.0,
            energy <= s.uavs.energy_budget_j / self.e_scale,
            # (P6a) with the affine lower bound of ||v||^2 at v^l (docs/design.md: eq. 25 as printed is not convex).
            Kv + 2 * cp.multiply(Sl, sig) + 2 * self.a_ind * cp.sum(cp.multiply(Vl, V), axis=1) >= cp.power(sig, -2, approx=False),
            # Equal weights: the paper's row exactly (a vector of ones canonicalises differently).
            K - quad >= (lam if np.all(self.weights == 1.0) else self.weights * lam),
        ]
        ko = self.keepout
        if self.w > 1 and self.with_hull:
            cons.append(U[1 : self.w] @ ko.hull_n.T <= (ko.hull_c / LENGTH_UNIT_M)[None, :])
        for zn, zc in zip(self.Zn, self.Zc):
            cons += [cp.sum(cp.multiply(zn, U[:-1]), axis=1) >= zc, cp.sum(cp.multiply(zn, U[1:]), axis=1) >= zc]
        a = collector_accel_mps2(s)
        if not math.isinf(a):
            # Slot speeds change by at most a tau; the vehicle starts and ends at rest, so the first
            # and last slot average at most a tau / 2.
            dv = a * tau / vmax
            cons += [
                cp.norm(V[1:] - V[:-1], axis=1) <= dv,
                cp.norm(V[0]) <= dv / 2,
                cp.norm(V[self.w - 1]) <= dv / 2,
            ]
        return cp.Problem(cp.Maximize(lam), cons)

    def solve(self, positions_m: np.ndarray, schedule: np.ndarray, *, exact: bool = False) -> np.ndarray:
        """One SCA step from `positions_m` (W + 1, 2) with schedule (M, W); returns new positions.
        The direct assembly keeps its data rows off their bound (collector_step.BARRIER_WEIGHT)
        unless `exact`; cvxpy's forms maximise lam alone."""
        s = self.scenario
        u = positions_m / LENGTH_UNIT_M
        v = self.kv * np.diff(u, axis=0)  # (W, 2) velocity / V_max
        x2 = v[:, 0] ** 2 + v[:, 1] ** 2
        xr = self.a_ind * x2 / 2.0  # ||v||^2 / (2 v0^2)
        sig_l = np.sqrt(1.0 / (np.sqrt(1.0 + xr**2) + xr))
        diff = positions_m[None, 1:, :] - s.sensor_positions_m()[:, None, :]
        q_m2 = (diff**2).sum(axis=-1)  # (M, W)
        f, df = _rate_and_slope(s, q_m2)
        slope = -df * LENGTH_UNIT_M**2  # per scaled unit^2, positive
        c = schedule * slope
        k = (schedule * (f - df * np.maximum(q_m2, Q_FLOOR_M2))).sum(axis=1) - (self.sensors_u**2).sum(axis=1) * c.sum(axis=1)
        kv = -(sig_l**2) - self.a_ind * x2
        zones: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])
        if self.keepout.count:
            zn, zc = self.keepout.linearise(positions_m)
            zones = ([zn[k_] for k_ in range(self.keepout.count)], [zc[k_] / LENGTH_UNIT_M for k_ in range(self.keepout.count)])
        if self.how == "conic":
            return self._solve_conic(c, k + (self.sensors_u**2).sum(axis=1) * c.sum(axis=1), sig_l, v, kv, zones, exact)
        import cvxpy as cp

        for k_, (zn_k, zc_k) in enumerate(zip(*zones)):
            self.Zn[k_].value, self.Zc[k_].value = zn_k, zc_k
        if self.how == "rebuild":
            problem = self._build(*(cp.Constant(val) for val in (c, k, sig_l, v, kv)))
            self.builds += 1
        else:
            self.C.value, self.K.value, self.Sl.value, self.Vl.value, self.Kv.value = c, k, sig_l, v, kv
            problem = self._problem
        self.solves += 1
        try:
            with warnings.catch_warnings():
                # An inaccurate answer is handled below: it is used only if the exact objective,
                # recomputed in numpy by the caller, improves; cvxpy's warning would say it twice.
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError as exc:
            self.failures += 1
            raise SolverError(f"trajectory SCA: Clarabel failed: {exc}") from None
        if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            self.failures += 1
            raise SolverError(f"trajectory SCA: solver status {problem.status}")
        return self._ends_exact(self.U.value * LENGTH_UNIT_M)

    def _ends_exact(self, out: np.ndarray) -> np.ndarray:
        out[0] = self.scenario.uavs.start_m
        out[-1] = self.scenario.uavs.end_m
        return out

    def _solve_conic(self, c, g, sig_l, v, kv, zones, exact) -> np.ndarray:  # noqa: ANN001 (solve's arrays)
        self.solves += 1
        sol = solve_collector_step(self._conic, c, g, sig_l, v, kv, *zones, barrier_weight=0.0 if exact else BARRIER_WEIGHT)
        if not sol.usable:
            self.failures += 1
            raise SolverError(f"trajectory SCA: Clarabel status {sol.status}")
        return self._ends_exact(sol.positions_u * LENGTH_UNIT_M)


# --- BCD -----------------------------------------------------------------------------------------


def _data_units(scenario: Scenario, positions_m: np.ndarray) -> np.ndarray:
    """Worst-case data per slot, in units of B tau: (M, W)."""
    return worst_case_rates_bps(scenario, positions_m[1:]) / scenario.radio.bandwidth_hz


def _within_limits(scenario: Scenario, positions_m: np.ndarray) -> bool:
    """Speed and acceleration limits of the slot model, exactly (no tolerance)."""
    tau = scenario.time.slot_s
    v = np.diff(positions_m, axis=0) / tau
    if (np.linalg.norm(v, axis=1) > scenario.uavs.max_speed_mps).any():
        return False
    a = collector_accel_mps2(scenario)
    if math.isinf(a):
        return True
    return bool(
        (np.linalg.norm(np.diff(v, axis=0), axis=1) <= a * tau).all()
        and np.linalg.norm(v[0]) <= a * tau / 2
        and np.linalg.norm(v[-1]) <= a * tau / 2
    )


def _project_limits(scenario: Scenario, positions_m: np.ndarray) -> np.ndarray:
    """Remove solver round-off: Clarabel's answers meet the constraints to about 1e-8 relative,
    the output must meet them exactly. The straight trapezoid meets them (checked up front) and
    the limits are convex, so a blend of the two does; the largest feasible blend weight, found
    by bisection, is 1 - O(1e-8)."""
    if _within_limits(scenario, positions_m):
        return positions_m
    line = straight_trajectory(scenario)
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _within_limits(scenario, mid * positions_m + (1 - mid) * line) else (lo, mid)
    return lo * positions_m + (1 - lo) * line


#: Iterations whose largest gain bounds what a start behind the best can still gain per
#: iteration. BCD's gains mostly shrink but not always (one of 30 sensors' grew 2x for an
#: iteration), hence several. 30 sensors over 2 km: the straight start, 20 Mbit behind, stopped
#: after 12 of its 23 iterations.
BCD_BOUND_WINDOW = 3


def _run_bcd(
    scenario: Scenario,
    step: TrajectoryStep,
    init_m: np.ndarray,
    label: str,
    progress: ProgressCallback,
    beat: float | None = None,
) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Algorithm 1 from one initial trajectory: returns positions, relaxed schedule, history (B tau units).

    With `beat` (the best start's min data so far, B tau units), the descent stops once it cannot
    reach that at the largest gain of its last BCD_BOUND_WINDOW iterations for every iteration
    left: it is then behind, and losing ground."""
    opt = scenario.optimiser
    total = opt.bcd_iterations
    u = init_m
    wts = scenario.sensor_weights()
    warm = WarmScheduleLP(wts) if scenario.sensor_count * scenario.time.slots > WARM_LP_MIN_CELLS else None

    def schedule(units: np.ndarray) -> tuple[np.ndarray, float]:
        return warm.solve(units) if warm is not None else schedule_lp(units, wts)

    x, lam = schedule(_data_units(scenario, u))
    history = [lam]

    def report(it: int, stopped: str = "") -> None:
        bits = lam * scenario.radio.bandwidth_hz * scenario.time.slot_s
        progress(Progress(stage="bcd", step=it, total=total, message=f"start {label}: min data {bits / 1e6:.3f} Mbit", stopped=stopped))

    def step_from(u: np.ndarray, x: np.ndarray, exact: bool) -> tuple[np.ndarray, np.ndarray, float] | str:
        """One BCD iteration: the new path, its schedule and min data, or why there is none."""
        try:
            u_new = _project_limits(scenario, step.solve(u, x, exact=exact))
        except SolverError:
            return "trajectory step failed, keeping the last point"
        if trajectory_energy_j(u_new, scenario.time.slot_s, scenario.propulsion) > scenario.uavs.energy_budget_j:
            return "stopped at the energy budget"  # solver round-off beyond it: keep the last exact point
        x_new, lam_new = schedule(_data_units(scenario, u_new))
        if lam_new < lam:  # with lam alone the bound is tight, so only solver inaccuracy gets here
            return "no further gain"
        return u_new, x_new, lam_new

    report(0)  # the first trajectory step also builds the convex programme: seconds of silence otherwise
    for it in range(1, total + 1):
        # The current iterate is exact and feasible (the initial paths are built to be), so a
        # failed step ends this start's descent rather than the plan; solve_collection reports it.
        got = step_from(u, x, exact=False)
        if isinstance(got, str) and step.how == "conic":
            # The barrier trades some of a step's lam for the other rows' margins; where that
            # loses min data, the step maximising lam alone is taken from the same point.
            got = step_from(u, x, exact=True)
        if isinstance(got, str):
            report(it, got)
            break
        u_new, x_new, lam_new = got
        gain = (lam_new - lam) / max(abs(lam), 1e-12)
        u, x, lam = u_new, x_new, lam_new
        history.append(lam)
        converged = gain < opt.bcd_tolerance
        recent = max(np.diff(history[-BCD_BOUND_WINDOW - 1 :]), default=0.0)
        behind = beat is not None and it < total and lam + (total - it) * recent < beat
        if behind:
            best_bits = beat * scenario.radio.bandwidth_hz * scenario.time.slot_s
            report(it, f"cannot reach the best start's {best_bits / 1e6:.3f} Mbit at its recent gains")
            break
        report(it, "converged" if converged and it < total else "")
        if converged:
            break
    return u, x, history


def solve_collection(scenario: Scenario, *, progress: ProgressCallback = no_progress, how: str | None = None) -> CollectionResult:
    """Sub-problem 1: UAV 1 trajectory and binary schedule maximising the minimum worst-case data.

    Raises InfeasibleError when start-end distance, energy or I_min cannot be met. The speed limit
    is the scenario's planning speed (Scenario.for_planning)."""
    check_feasible(scenario)
    scenario = scenario.for_planning()
    tau, pr = scenario.time.slot_s, scenario.propulsion
    unit_bits = scenario.radio.bandwidth_hz * tau
    if math.isinf(collector_accel_mps2(scenario)):
        length_m = float(np.linalg.norm(np.diff(straight_route(scenario), axis=0), axis=1).sum())
        fallback = straight_trajectory(scenario, _speed_profile_min_energy(scenario, length_m))
    else:  # mixing two speeds jumps between them; the trapezoid is near the least energy anyway
        fallback = straight_trajectory(scenario)
    inits = {
        "visit": _fit_energy(scenario, visit_trajectory(scenario), fallback),
        "straight": _fit_energy(scenario, straight_trajectory(scenario), fallback),
    }
    # An inferred site is a box far wider than the paths: its half-planes go in only if a path
    # without them leaves it (they would not bind, and inactive rows still move an interior-point
    # answer by round-off). A given site's always go in.
    ko = collector_keepout(scenario)
    lazy_hull = scenario.area.boundary_m is None
    step = TrajectoryStep(scenario, how=how, with_hull=not lazy_hull)
    runs: dict[str, tuple[np.ndarray, np.ndarray, list[float]]] = {}

    def descend() -> None:
        for label, init in inits.items():
            beat = max((r[2][-1] for r in runs.values()), default=None)
            runs[label] = _run_bcd(scenario, step, init, label, progress, beat)

    descend()
    if lazy_hull and any(not np.all(ko.inside_hull(r[0][1:-1])) for r in runs.values()):
        step = TrajectoryStep(scenario, how=how, with_hull=True)
        runs.clear()
        descend()
    best = max(runs, key=lambda k: runs[k][2][-1])
    u, x_rel, history = runs[best]
    rates = _data_units(scenario, u)
    data_relaxed = (rates * x_rel).sum(axis=1) * unit_bits

    progress(Progress(stage="schedule", step=0, total=1, message=f"rounding the best start's ({best}) schedule to one sensor per slot"))
    wts = scenario.sensor_weights()
    x_bin, how, gap = schedule_binary(rates, x_rel, weights=wts)
    data_rounded = (rates * x_bin).sum(axis=1) * unit_bits
    # A few trajectory steps with the binary schedule fixed recover what rounding lost.
    for _ in range(5):
        try:
            u_new = _project_limits(scenario, step.solve(u, x_bin, exact=True))  # no schedule trades after these
        except SolverError:
            break
        if trajectory_energy_j(u_new, tau, pr) > scenario.uavs.energy_budget_j:
            break
        new = weighted_min((_data_units(scenario, u_new) * x_bin).sum(axis=1), wts)
        old = weighted_min((_data_units(scenario, u) * x_bin).sum(axis=1), wts)
        if new <= old * (1 + 1e-6):
            if new > old:
                u = u_new
            break
        u = u_new
    rates = _data_units(scenario, u)
    data_bits = (rates * x_bin).sum(axis=1) * unit_bits
    within = f", within {100 * gap:.2f}% of its bound" if gap > 0 else ""
    progress(Progress(stage="schedule", step=1, total=1, message=f"binary schedule ({how}{within}): min data {data_bits.min() / 1e6:.3f} Mbit"))

    need = scenario.sensor_min_data_bits()
    if np.any(data_bits < need):
        j = int(np.argmax(need - data_bits))
        field_ = "sensors.min_data_bits_each" if scenario.sensors.min_data_bits_each is not None else "sensors.min_data_bits"
        raise InfeasibleError(
            f"data: the best plan uploads {data_bits[j] / 1e6:.3f} Mbit from sensor '{scenario.sensor_ids()[j]}', below "
            f"its {field_} = {need[j] / 1e6:.3f} Mbit (short by {(need[j] - data_bits[j]) / 1e6:.3f} Mbit, "
            f"{100 * (1 - data_bits[j] / need[j]):.1f}%); lower it, or give more time or energy"
        )

    energy = float(trajectory_energy_j(u, tau, pr))
    speeds = slot_speeds_mps(u, tau)
    active = []
    if energy >= scenario.uavs.energy_budget_j * (1 - 1e-3):
        active.append("energy")
    if speeds.max() >= scenario.uavs.max_speed_mps * (1 - 1e-3):
        active.append("speed")
    return CollectionResult(
        positions_m=u,
        schedule_relaxed=x_rel,
        sensor_per_slot=sensor_per_slot(x_bin),
        data_bits=data_bits,
        data_bits_relaxed=data_relaxed,
        data_bits_rounded=data_rounded,
        energy_j=energy,
        energy_budget_j=scenario.uavs.energy_budget_j,
        max_speed_mps=float(speeds.max()),
        active_constraints=tuple(active),
        history_bits=tuple(h * unit_bits for h in history),
        iterations=len(history) - 1,
        initial=best,
        starts={k: v[2][-1] * unit_bits for k, v in runs.items()},
        rounding=how,
        schedule_gap=gap,
        sca_steps=step.solves,
        sca_builds=step.builds,
        sca_failures=step.failures,
    )


__all__ = [
    "CollectionResult",
    "TrajectoryStep",
    "check_feasible",
    "min_energy_j",
    "schedule_binary",
    "schedule_lp",
    "solve_collection",
    "straight_route",
    "straight_trajectory",
    "visit_order",
    "weighted_min",
    "visit_trajectory",
]
