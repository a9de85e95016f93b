"""Sub-problem 2: positioning observation points (POPs) and auxiliary UAV trajectories.

Given UAV 1's trajectory u1 (W + 1, 2) from sub-problem 1, choose for every sensor m

* the POP slot k_m: a point of UAV 1's trajectory near the sensor (not only the nearest one:
  a point 20-30 m off often gives a lower CRLB, docs/design.md, Decisions), and
* where the N - 1 auxiliary UAVs are at that slot, as (distance <= R_max, angle) from UAV 1
  (Algorithm 2 of the paper),

minimising the mean over sensors of the worst-case CRLB over sample points of the uncertainty
circle (eq. 4 with Q of docs/design.md), then fly every auxiliary UAV from its launch point through
its POPs at the POP times to its landing point within every limit at every slot.

Pipeline (`solve_positioning`):

1. PSO of Algorithm 2 (inertia 0.9 -> 0.4, eq. 22; updates eqs. 23-24; positions and velocities
   clamped) with fitness eq. 21, the sign slip fixed: a violated constraint *adds* its penalty,
   which also grows with the amount of violation so the swarm is led back to feasibility.
   Several independent swarms ("restarts") are evaluated together in one numpy batch.
2. Local polish of the best particle: SLSQP on the smooth epigraph form of the min-max CRLB,
   POP slots fixed. A table of every (sensor, candidate slot)'s own optimum (small swarms, one
   batch) then feeds a dynamic programme along time that picks slots and offsets for all
   sensors at once with every transition feasible, and a per-sensor slot search; the best
   configuration is polished again. (A single PSO run was up to 12% off; this makes it dependable.)
3. Auxiliary labels re-assigned per POP (the CRLB does not depend on which auxiliary is where)
   to shorten the flights between POPs.
4. Trajectories: a convex programme (Clarabel, mission.optimise.aux_paths) over each auxiliary's *offset* from UAV 1,
   minimum acceleration (a discrete cubic spline when no limit is active) through the POPs,
   with range, speed and (linearised, conservative) separation at every slot. Verified by
   `check_trajectories`; a failure is repaired (a larger detour allowance on the leg between
   the two POPs where the slack was needed and those two POPs polished again, else on every leg
   with the POPs re-optimised; both strategies run when repairs were needed, the lower mean
   CRLB wins;
   a speed shortfall left after those by part of the vehicle profile's headroom above the
   planning speed) or raised as InfeasibleError naming the constraint. A violating plan is never returned.

Why offsets: with o_n[w] = u_n[w] - u1[w] in the world frame, range (||o|| <= R_max) and
separation (||o_n|| >= d_min, ||o_n - o_k|| >= d_min) do not depend on UAV 1's motion at all,
and speed is ||u1[w] - u1[w-1] + o_n[w] - o_n[w-1]|| <= V_max tau: a disc per slot. A fixed
offset flies exactly UAV 1's speeds (never faster, even in turns); only changing the offset
costs speed. The Minkowski sum of those discs is the disc of radius V_max tau (b - a) around
u1[b] - u1[a], so ||u_n[b] - u_n[a]|| <= V_max tau (b - a) is exactly the condition for going
from one POP to the next, apart from detours around the other UAVs: the PSO's time penalty is
that condition with a detour allowance beta ||o_b - o_a||.

Swarm shapes: particles X (P, D) with D = M (1 + 2 (N - 1)); per sensor [z, d_2, theta_2, ...,
d_N, theta_N], z the index into the sensor's candidate slots (floored).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize

from mission.errors import InfeasibleError
from mission.models import (
    circle_samples_m,
    propulsion_power_w,
    slot_speeds_mps,
    track_at_m,
    trajectory_energy_j,
    worst_case_crlb_m2,
)
from mission.geometry import distance_to_polygon_m
from mission.optimise.aux_paths import AuxPathProblem, AuxPathSolution, solve_aux_paths
from mission.optimise.beside import WINDOW_S, Beside, Probe
from mission.optimise.conic import CLARABEL_USABLE
from mission.optimise.keepout import Keepout, keepout
from mission.plan import Pop
from mission.progress import Progress, ProgressCallback, no_progress
from mission.scenario import Scenario

# Big enough that any violated constraint outweighs every feasible CRLB (eq. 21: c_e, c_v >> c_CRLB).
_CRLB_CAP_M2 = 1e9


@dataclass(frozen=True, kw_only=True)
class PositioningOptions:
    """Knobs of sub-problem 2 that are not scenario fields (particles, iterations, restarts and
    seed are: scenario.optimiser)."""

    pop_search_m: float = 30.0  # UAV 1 POP candidates: slots within (nearest distance + this) of the sensor
    max_candidates: int = 60  # at most this many candidate slots per sensor (the nearest ones)
    inertia_start: float = 0.9  # eq. 22, omega_max
    inertia_end: float = 0.4  # eq. 22, omega_min
    c1: float = 2.0  # self-cognition learning factor (Shi & Eberhart 1999, the paper's [785511])
    c2: float = 2.0  # group-cognition learning factor
    velocity_clamp: float = 0.2  # particle velocity limit, fraction of each dimension's range
    penalty: float = 1e3  # c_e = c_v = ... per violated constraint family, m^2 (>> c_CRLB = 1 per m^2)
    detour: float = 0.15  # beta: the POP-to-POP time penalty allows this fraction of ||o_b - o_a|| extra
    margin_m: float = 0.01  # POPs keep this far inside the range and separation limits
    polish: bool = True
    slot_search: bool = True  # after the polish, try every other candidate slot per sensor
    reference: bool = False  # also compute the large-budget reference optimum (slow; diagnostics)
    rings: int = 2  # uncertainty circle samples: centre + rings x per_ring points
    per_ring: int = 8
    trajectory_iterations: int = 6  # convex re-linearisations of the separation constraints
    max_repairs: int = 3
    max_leg_repairs: int = 8  # repairs of single legs (more room on that leg, its POPs polished), not counted in max_repairs
    local_polish_iterations: int = 45  # SLSQP iterations of a polish that moves only some sensors (see _polish_offsets)
    # Work that does not depend on the work beside it runs in a forked process (Linux, a core
    # idle: mission/optimise/beside.py): the candidate table beside the swarm, and the
    # whole-set repair strategy beside the leg strategy from its first failed trajectory on.
    # The plan is the same either way.
    beside: bool = True
    # When no trajectory flies through the POPs within speed and acceleration, the nearest that
    # does (the POPs moved as little as it takes) before any repair of allowances and POPs.
    movable_pops: bool = True


@dataclass(frozen=True, kw_only=True)
class PositioningDiagnostics:
    """How the result was found. Costs are eq. 21's denominator: mean CRLB (m^2) + penalties."""

    pso_history_cost: np.ndarray  # (restarts, iterations + 1): each swarm's global best cost per iteration
    pso_restart_cost: np.ndarray  # (restarts,): each swarm's final best cost
    best_restart: int
    pso_mean_crlb_m2: float  # best swarm's particle, before polish
    polished_mean_crlb_m2: float  # after polish and slot search (same sampling as the PSO)
    polish_gain: float  # relative: 1 - polished / pso
    candidate_slots: tuple[np.ndarray, ...]  # per sensor, the slots searched for UAV 1's POP
    detour: float  # beta finally used
    repair_actions: tuple[str, ...]
    trajectory_solves: int
    energy_active: bool  # some UAV within 1% of E_max
    energy_slack_j: float  # E_max - max_n energy_n
    reference_mean_crlb_m2: float | None = None
    reference_ratio: float | None = None  # mean_crlb / reference (<= 1.01 is the goal)
    reference_certified: bool | None = None  # the reference's branch and bound proved its optimum


@dataclass(frozen=True, kw_only=True)
class PositioningResult:
    """Every UAV's trajectory, the POPs and the CRLB per sensor.

    positions_m (N, W + 1, 2), UAV 1 first and unchanged; pops one per sensor, in sensor order;
    crlb_m2 (M,) worst case over the circle samples (trace of the 2x2 bound); worst_point_m
    (M, 2) the sample point where it occurs; energy_j (N,), max_speed_mps (N,)."""

    positions_m: np.ndarray
    pops: tuple[Pop, ...]
    crlb_m2: np.ndarray
    mean_crlb_m2: float
    worst_point_m: np.ndarray
    energy_j: np.ndarray
    max_speed_mps: np.ndarray
    diagnostics: PositioningDiagnostics
    # The other repair strategy's result, when both ran and both flew (its mean CRLB is higher):
    # what the planner falls back on when this one's paths leave the hold warp too little time.
    alternative: PositioningResult | None = None


# --- problem set-up --------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class _Setup:
    """Arrays of one sub-problem 2 instance. A = N - 1 auxiliaries, M sensors, S samples."""

    u1: np.ndarray  # (W + 1, 2)
    u1_len: np.ndarray  # (W + 1,): UAV 1's path length from the launch to each slot (m)
    n_aux: int
    n_sensor: int
    cand: tuple[np.ndarray, ...]  # per sensor, candidate slots (sorted by distance)
    cand_pad: np.ndarray  # (M, Kmax) int, padded with the last valid slot
    n_cand: np.ndarray  # (M,)
    sx: np.ndarray  # (M, S) sample points of the uncertainty circles
    sy: np.ndarray
    h2: np.ndarray  # (M, 1): (H - h_m)^2 of each sensor
    sigma: float
    d_lo: float  # auxiliary distance bounds at a POP
    d_hi: float
    sep: float  # separation required at a POP (d_min + margin)
    step: float  # V_max tau
    offset_accel_mps2: float  # acceleration UAV 1 leaves its auxiliaries for offset changes (inf: no limit)
    slots: int  # W
    slot_s: float
    launch_off: np.ndarray  # (A, 2) auxiliary launch points relative to UAV 1's
    land_off: np.ndarray  # (A, 2)
    detour: float
    # Extra detour allowance on single legs, (B, 2) rows of [slot, extra]: a leg between two keys
    # (launch, POPs, landing) that holds the slot gets the largest extra of its rows. A trajectory
    # that needs slack somewhere is repaired on that leg only, not by raising beta for every POP.
    detour_bumps: np.ndarray
    # Slots whose legs count UAV 1's turns (_bend_m) in a network too small for every leg to: a leg
    # a trajectory fell short of speed on, UAV 1 turning within it.
    bend_at: np.ndarray
    local_iterations: int  # PositioningOptions.local_polish_iterations
    penalty: float
    energy_check: bool  # E_max can bind at all
    scenario: Scenario
    keepout: Keepout
    # Whether an auxiliary within range of UAV 1 can reach the site's hull at all: when not, its
    # constraints are left out (they cannot bind, and inactive rows still move an SLSQP or
    # interior-point answer by round-off, which the hold warp's discrete choices can magnify).
    hull_reachable: bool
    # Polishes and trajectory solves already run on this set-up, by their inputs: the slot search
    # and the repairs ask for the same polish again (a second pass over unchanged neighbours),
    # the whole-set strategy's first attempt is the leg strategy's, and both are deterministic.
    # Not carried over by replace(): a changed set-up computes afresh.
    memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def dim(self) -> int:
        return self.n_sensor * (1 + 2 * self.n_aux)


def pop_candidates(uav1_positions_m: np.ndarray, sensors_m: np.ndarray, *, search_m: float, max_candidates: int) -> tuple[np.ndarray, ...]:
    """Candidate POP slots of UAV 1 per sensor: slots 1..W-1 whose position is within
    (nearest distance + search_m) of the sensor centre, nearest first, at most max_candidates.

    Slots 0 and W are excluded: the auxiliaries are pinned to their launch and landing points there."""
    u = np.asarray(uav1_positions_m, dtype=float)
    inner = np.arange(1, u.shape[0] - 1)
    if inner.size == 0:
        raise InfeasibleError("positioning: the mission has no slot between launch and landing for a POP")
    out = []
    for s in np.asarray(sensors_m, dtype=float):
        d = np.linalg.norm(u[inner] - s, axis=1)
        order = np.argsort(d, kind="stable")
        keep = order[d[order] <= d[order[0]] + search_m][:max_candidates]
        out.append(inner[keep])
    return tuple(out)


def _offset_accel_mps2(scenario: Scenario, u1: np.ndarray) -> float:
    """Acceleration an auxiliary has for changing its offset from UAV 1: the limit less the most
    UAV 1 itself uses (inf when there is no limit)."""
    a = scenario.uavs.max_accel_mps2
    if math.isinf(a):
        return math.inf
    tau = scenario.time.slot_s
    v = np.diff(u1, axis=0) / tau
    used = float(np.linalg.norm(np.diff(v, axis=0), axis=1).max(initial=0.0)) / tau
    return max(a - used, 0.0)


def _need_slots(
    st: _Setup, du1: np.ndarray, do: np.ndarray, detour: float, extra: np.ndarray | float = 0.0, bend: np.ndarray | float = 0.0
) -> np.ndarray:
    """Slots an auxiliary needs to change its offset from UAV 1 by `do` (..., 2) while UAV 1 moves
    by `du1`: at V_max with the detour allowance beta ||do||, and, under an acceleration limit, rest
    to rest in offset space with the acceleration UAV 1 leaves free (2 sqrt(||do|| / b)). A leg's
    `extra` (broadcast to do's leading shape) adds to beta and stretches the rest-to-rest time by
    (1 + extra): a repaired leg is given room in whichever limit it fell short of. `bend` (m, from
    _bend_m) is how much longer UAV 1's path over the leg is than its chord: an auxiliary held to
    given offsets at both ends follows UAV 1's turns, so its own path is longer by about as much
    (an offset kept unchanged then needs exactly UAV 1's own time)."""
    # Norms as np.linalg.norm computes them, without its per-call overhead: polishes call this
    # tens of thousands of times on a few legs.
    dn = np.sqrt(np.add.reduce(do * do, axis=-1))
    dv = du1 + do
    need = (np.sqrt(np.add.reduce(dv * dv, axis=-1)) + bend + (detour + extra) * dn) / st.step
    b = st.offset_accel_mps2
    if math.isfinite(b):
        t_acc = np.where(dn > 0, 2.0 * np.sqrt(dn / b) if b > 0 else np.inf, 0.0)
        need = np.maximum(need, (1.0 + extra) * t_acc / st.slot_s)
    return need


#: Sensors from which the POPs' time model counts UAV 1's turns between POPs (_bend_m). In a
#: dense network the legs are short, UAV 1 flies them at V_max and turns within them, and the
#: chord model let through POP sets no trajectory could fly: 50 sensors over 600 slots with four
#: auxiliaries needed speed slack after every repair of both strategies, and was infeasible after
#: 230 s; with the turns counted it plans with one leg repair. Smaller networks keep the chord
#: model: their POP search is chaotic in the model's details (the two-sensor copter case's mean
#: CRLB went from 128 to 407 m^2 with the turns, the arducopter preset's from 13.8 to 13.5, and a
#: damped form, a turn cut by the range, 13.8 to 59.8 and failed the 50 sensors again).
BEND_MIN_SENSORS = 40
#: A leg repair counts UAV 1's turn first when that adds more than this to the leg's path (m).
_BEND_COUNTED_M = 0.5


def _bend_m(st: _Setup, ka: np.ndarray, kb: np.ndarray) -> np.ndarray | float:
    """How much longer UAV 1's path from key slot ka to kb is than its chord (m, >= 0), from
    BEND_MIN_SENSORS sensors, and below on the legs that hold a slot of st.bend_at (else 0): an
    auxiliary that must be at given offsets from UAV 1 at both ends flies about as much further,
    since its path follows UAV 1's within range."""
    if st.n_sensor < BEND_MIN_SENSORS and st.bend_at.size == 0:
        return 0.0
    ka, kb = np.asarray(ka), np.asarray(kb)
    chord = st.u1[kb] - st.u1[ka]
    bend = np.maximum(st.u1_len[kb] - st.u1_len[ka] - np.sqrt(np.add.reduce(chord * chord, axis=-1)), 0.0)
    if st.n_sensor >= BEND_MIN_SENSORS:
        return bend
    return np.where(((ka[..., None] < st.bend_at) & (st.bend_at <= kb[..., None])).any(axis=-1), bend, 0.0)


def _leg_extra(st: _Setup, ka: np.ndarray, kb: np.ndarray) -> np.ndarray | float:
    """The extra allowance of the legs from key slot ka to kb (same shapes): the largest bump
    whose slot lies in (ka, kb], 0 without one."""
    if st.detour_bumps.shape[0] == 0:
        return 0.0
    ka, kb = np.asarray(ka)[..., None], np.asarray(kb)[..., None]
    at, extra = st.detour_bumps[:, 0], st.detour_bumps[:, 1]
    return np.where((ka < at) & (at <= kb), extra, 0.0).max(axis=-1)


def _leg_of(ks: np.ndarray, slot: int) -> int:
    """Index i of the leg ks[i] -> ks[i + 1] (key slots in time order) that holds `slot`."""
    return int(np.clip(np.searchsorted(ks, slot, side="left") - 1, 0, ks.size - 2))


def _bump_leg(st: _Setup, slot: int, ks: np.ndarray, detour: float) -> tuple[_Setup, float]:
    """The set-up with the leg holding `slot` allowed 2 beta_leg + 0.25 (the growth a global repair
    uses); returns it and the leg's new allowance."""
    i = _leg_of(ks, slot)
    new = 2 * (detour + float(_leg_extra(st, np.array(ks[i]), np.array(ks[i + 1])))) + 0.25
    return replace(st, detour_bumps=np.vstack([st.detour_bumps, [[float(slot), new - detour]]])), new


def _make_setup(scenario: Scenario, u1: np.ndarray, opts: PositioningOptions, detour: float) -> _Setup:
    n = scenario.uavs.count
    sensors = scenario.sensor_positions_m()
    cand = pop_candidates(u1, sensors, search_m=opts.pop_search_m, max_candidates=opts.max_candidates)
    kmax = max(c.size for c in cand)
    cand_pad = np.stack([np.concatenate([c, np.full(kmax - c.size, c[-1])]) for c in cand])
    samples = circle_samples_m(sensors, scenario.sensor_radii_m(), opts.rings, opts.per_ring)
    r_max = scenario.uavs.max_range_m
    d_min = scenario.uavs.min_separation_m
    track = scenario.uavs.tracking_margin_m
    d_lo = d_min + track + opts.margin_m
    d_hi = r_max - track - opts.margin_m
    if d_lo > d_hi:
        raise InfeasibleError(
            f"positioning: uavs.min_separation_m = {d_min:g} plus twice uavs.tracking_margin_m = {track:g} "
            f"leaves no room within uavs.max_range_m = {r_max:g}"
        )
    p = scenario.propulsion
    v_max = scenario.uavs.max_speed_mps
    worst_power = max(float(propulsion_power_w(0.0, p)), float(propulsion_power_w(v_max, p)))
    speeds = np.linspace(0.0, v_max, 301)
    worst_power = max(worst_power, float(propulsion_power_w(speeds, p).max()))
    launch = scenario.launch_points_m()
    land = scenario.landing_points_m()
    ko = keepout(scenario)
    return _Setup(
        u1=u1,
        u1_len=np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(u1, axis=0), axis=1))]),
        n_aux=n - 1,
        n_sensor=sensors.shape[0],
        cand=cand,
        cand_pad=cand_pad.astype(int),
        n_cand=np.array([c.size for c in cand]),
        sx=samples[..., 0],
        sy=samples[..., 1],
        h2=((scenario.uavs.altitude_m - scenario.sensor_heights_m()) ** 2)[:, None],
        sigma=scenario.positioning.range_noise_std_m,
        d_lo=d_lo,
        d_hi=d_hi,
        sep=d_lo,
        step=v_max * scenario.time.slot_s,
        offset_accel_mps2=_offset_accel_mps2(scenario, u1),
        slots=scenario.time.slots,
        slot_s=scenario.time.slot_s,
        launch_off=launch[1:] - u1[0],
        land_off=land[1:] - u1[-1],
        detour=detour,
        detour_bumps=np.zeros((0, 2)),
        bend_at=np.zeros(0),
        local_iterations=opts.local_polish_iterations,
        penalty=opts.penalty,
        # The energy penalty is only worth computing when flying flat out for T could exceed E_max.
        energy_check=worst_power * scenario.time.duration_s > scenario.uavs.energy_budget_j,
        scenario=scenario,
        keepout=ko,
        hull_reachable=ko.hull_within(u1, r_max),
    )


def _zone_gaps_m(ko: Keepout, points_m: np.ndarray) -> np.ndarray:
    """Distance of points (..., 2) beyond each keep-out piece's clearance (P, ...): negative
    where a point is too near the piece (or in it)."""
    if not ko.pieces:
        return np.zeros((0,) + np.shape(points_m)[:-1])
    return np.stack([distance_to_polygon_m(points_m, q) - c for q, c in zip(ko.pieces, ko.clearance_m)])


def _pop_zone_short(st: _Setup, slots: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Sum over the auxiliaries' POPs of how far inside a piece's clearance they are, in units
    of the clearance (P,); (slots (P, M), offsets (P, M, A, 2))."""
    pos = st.u1[slots][..., None, :] + off  # (P, M, A, 2)
    gaps = _zone_gaps_m(st.keepout, pos)  # (K, P, M, A)
    scale = np.maximum(st.keepout.clearance_m, 1.0)[:, None, None, None]
    short = np.maximum(0.0, -gaps) / scale
    out = short.sum(axis=(0, 2, 3))
    if not st.hull_reachable:
        return out
    # Outside the site's hull (its convex part) counts too.
    over = np.maximum(0.0, pos @ st.keepout.hull_n.T - st.keepout.hull_c).sum(axis=(1, 2, 3))
    return out + over / max(float(st.keepout.clearance_m.max(initial=1.0)), 1.0)


# --- evaluation of many configurations at once ----------------------------------------------------


#: Elements per UAV in one block of _crlb_samples: a block's dozen temporaries stay in cache.
#: The swarm's batches of 480 particles x 5 sensors x 17 samples ran 3.5x faster in blocks.
_CRLB_BLOCK = 8192


def _in_blocks(fn: Callable[..., np.ndarray], ux: np.ndarray, uy: np.ndarray, sx: np.ndarray, sy: np.ndarray, h2: float | np.ndarray, sigma: float) -> np.ndarray:
    """fn(ux, uy, sx, sy, h2, sigma) over blocks of the leading axes of ux, uy (N, ..., M), joined:
    each result element depends on its own row only, so the bits are those of one call."""
    lead = ux.shape[1:-1]
    rows = math.prod(lead)
    per = ux.shape[-1] * sx.shape[-1]
    if rows < 2 or rows * per <= _CRLB_BLOCK:
        return fn(ux, uy, sx, sy, h2, sigma)
    fx = ux.reshape(ux.shape[0], rows, ux.shape[-1])
    fy = uy.reshape(uy.shape[0], rows, uy.shape[-1])
    c = max(1, _CRLB_BLOCK // per)
    out = np.concatenate([fn(fx[:, i : i + c], fy[:, i : i + c], sx, sy, h2, sigma) for i in range(0, rows, c)])
    return out.reshape(lead + out.shape[1:])


def _crlb_samples(ux: np.ndarray, uy: np.ndarray, sx: np.ndarray, sy: np.ndarray, h2: float | np.ndarray, sigma: float) -> np.ndarray:
    """CRLB (m^2) at every sample for UAV positions ux, uy (N, ..., M) and samples sx, sy (M, S);
    returns (..., M, S), capped at a large finite value where the geometry is degenerate.

    Same quantity as models.tdoa_crlb_m2, arranged for the swarm: the Fisher matrix of TDoA with
    Q = sigma^2/2 (I + 1 1^T) equals (2 / sigma^2) sum_n (g_n - g_mean)(g_n - g_mean)^T with
    g_n = (u_n - s) / r_n (the ToA-with-unknown-offset form), the few UAVs on a leading axis so
    every step is one array op (4-8x faster than the general einsum; reductions over that axis
    add in UAV order). Centred in two passes: the polish's finite-difference gradients need the
    digits that a - (sum g)^2 / N would lose."""
    return _in_blocks(_crlb_block, ux, uy, sx, sy, h2, sigma)


def _crlb_block(ux: np.ndarray, uy: np.ndarray, sx: np.ndarray, sy: np.ndarray, h2: float | np.ndarray, sigma: float) -> np.ndarray:
    """_crlb_samples in one pass."""
    n = ux.shape[0]
    dx = ux[..., None] - sx
    dy = uy[..., None] - sy
    inv = 1.0 / np.sqrt(dx * dx + dy * dy + h2)
    gx = dx * inv
    gy = dy * inv
    ex = gx - np.add.reduce(gx, axis=0) / n
    ey = gy - np.add.reduce(gy, axis=0) / n
    a = np.add.reduce(ex * ex, axis=0)
    b = np.add.reduce(ey * ey, axis=0)
    c = np.add.reduce(ex * ey, axis=0)
    det = a * b - c * c
    tr = a + b
    ok = det > 1e-14 * tr * tr
    crlb = np.where(ok, 0.5 * sigma**2 * tr / np.where(ok, det, 1.0), _CRLB_CAP_M2)
    return np.minimum(crlb, _CRLB_CAP_M2)


def _worst_crlb(ux: np.ndarray, uy: np.ndarray, sx: np.ndarray, sy: np.ndarray, h2: float | np.ndarray, sigma: float) -> np.ndarray:
    """Worst case over the samples of `_crlb_samples`: (..., M)."""
    return _in_blocks(lambda *args: _crlb_block(*args).max(axis=-1), ux, uy, sx, sy, h2, sigma)


def _decode(st: _Setup, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Particles x (P, D) -> POP slots (P, M) int and auxiliary offsets (P, M, A, 2)."""
    p = x.shape[0]
    blk = x.reshape(p, st.n_sensor, 1 + 2 * st.n_aux)
    idx = np.clip(np.floor(blk[..., 0]).astype(int), 0, st.n_cand - 1)
    slots = np.take_along_axis(st.cand_pad[None].repeat(p, 0), idx[..., None], axis=2)[..., 0]
    d = blk[..., 1::2]
    th = blk[..., 2::2]
    off = np.stack([d * np.cos(th), d * np.sin(th)], axis=-1)
    return slots, off


def _pop_crlb(st: _Setup, slots: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Worst-case CRLB per sensor, (P, M), for slots (P, M) and offsets (P, M, A, 2)."""
    base = st.u1[slots]  # (P, M, 2)
    ux = np.concatenate([base[None, ..., 0], np.moveaxis(base[..., None, 0] + off[..., 0], -1, 0)])
    uy = np.concatenate([base[None, ..., 1], np.moveaxis(base[..., None, 1] + off[..., 1], -1, 0)])
    return _worst_crlb(ux, uy, st.sx, st.sy, st.h2, st.sigma)


def _keys(st: _Setup, slots: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every auxiliary's fixed points in time order: launch, the POPs sorted by slot, landing.

    Returns key slots (P, M + 2), key offsets (P, M + 2, A, 2) and the time order (P, M)."""
    p = slots.shape[0]
    order = np.argsort(slots, axis=1, kind="stable")
    ks = np.take_along_axis(slots, order, axis=1)
    ko = np.take_along_axis(off, order[..., None, None], axis=1)
    ks = np.concatenate([np.zeros((p, 1), int), ks, np.full((p, 1), st.slots)], axis=1)
    ko = np.concatenate(
        [np.broadcast_to(st.launch_off, (p, 1, st.n_aux, 2)), ko, np.broadcast_to(st.land_off, (p, 1, st.n_aux, 2))], axis=1
    )
    return ks, ko, order


def _time_slack(st: _Setup, ks: np.ndarray, ko: np.ndarray, detour: float) -> np.ndarray:
    """V_max tau (b - a) - ||u_n[b] - u_n[a]|| - beta ||o_b - o_a|| (- UAV 1's bend, _bend_m) for
    consecutive keys, in units of V_max tau: (P, M + 1, A); negative = the auxiliary cannot make it."""
    dk, du1, extra, bend = _leg_terms(st, ks)
    return dk - _need_slots(st, du1, np.diff(ko, axis=1), detour, extra, bend)


def _leg_terms(
    st: _Setup, ks: np.ndarray, legs: np.ndarray | slice = slice(None)
) -> tuple[np.ndarray, np.ndarray, np.ndarray | float, np.ndarray | float]:
    """What a leg between consecutive key slots ks (P, M + 2) holds apart from the offsets: its
    slots (P, L, 1), UAV 1's move (P, L, 1, 2), its extra allowance (P, L, 1, or a scalar) and
    UAV 1's bend (P, L, 1, or 0), shaped for _need_slots against offset changes (P, L, A, 2); `legs`
    picks some of them."""
    dk = np.diff(ks, axis=1)[:, legs, None]
    du1 = np.diff(st.u1[ks], axis=1)[:, legs, None, :]
    extra = _leg_extra(st, ks[:, :-1], ks[:, 1:])
    bend = _bend_m(st, ks[:, :-1], ks[:, 1:])
    return dk, du1, extra if np.isscalar(extra) else extra[:, legs, None], bend if np.isscalar(bend) else bend[:, legs, None]


def _blend_energy_j(st: _Setup, ks: np.ndarray, ko: np.ndarray) -> np.ndarray:
    """Energy of every auxiliary on the straight offset blend between keys (P, A): the estimate
    behind the energy penalty f_e (the final trajectory's energy is checked exactly)."""
    w = np.arange(1, st.slots + 1)
    seg = (ks[:, 1:-1, None] < w[None, None, :]).sum(axis=1)  # (P, W): slot w lies in (k_j, k_j+1]
    rate = np.diff(ko, axis=1) / np.maximum(np.diff(ks, axis=1), 1)[..., None, None]  # (P, M + 1, A, 2)
    r = np.take_along_axis(rate, seg[..., None, None], axis=1)  # (P, W, A, 2)
    v = (np.diff(st.u1, axis=0)[None, :, None, :] + r) / st.slot_s
    speed = np.linalg.norm(v, axis=-1)
    return st.slot_s * propulsion_power_w(speed, st.scenario.propulsion).sum(axis=1)


def _cost_parts(st: _Setup, slots: np.ndarray, off: np.ndarray, detour: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean worst-case CRLB (P,) and the penalty (P,) of eq. 21 with the sign slip fixed.

    Each violated family (time between POPs, separation at POPs, distinct POP slots, energy)
    adds c (its flag) plus c times its normalised amount, so infeasible particles are still
    ranked by how far off they are."""
    crlb = _pop_crlb(st, slots, off).mean(axis=1)
    pen = np.zeros(slots.shape[0])
    ks, ko, _ = _keys(st, slots, off)
    # (Slack is in slots: a float's last bits of it, such as 2e-13 of a slot, are not short.)
    t_short = np.maximum(0.0, -_time_slack(st, ks, ko, detour) - _SLACK_EPS_SLOTS).sum(axis=(1, 2))
    same = (np.diff(ks[:, 1:-1], axis=1) == 0).sum(axis=1).astype(float)
    sep_short = np.zeros(slots.shape[0])
    for i, j in itertools.combinations(range(st.n_aux), 2):
        dist = np.linalg.norm(off[:, :, i] - off[:, :, j], axis=-1)
        sep_short += np.maximum(0.0, st.sep - _SEP_EPS_M - dist).sum(axis=1) / st.sep
    fams = [t_short, same, sep_short]
    fams.append(_pop_zone_short(st, slots, off))
    if st.energy_check:
        e = _blend_energy_j(st, ks, ko).max(axis=1)
        e_max = st.scenario.uavs.energy_budget_j
        fams.append(np.maximum(0.0, e - e_max) / e_max)
    for f in fams:
        pen += st.penalty * ((f > 0) + f)
    return crlb, pen


#: Time slack between POPs (slots) this small counts as none: round-off, not a violation (a
#: polish that stops just short of a binding constraint is rescued with a margin: _rescued).
_SLACK_EPS_SLOTS = 1e-9
#: Separation at a POP this much short of st.sep (m) counts as none, for the same reason: SLSQP
#: stops within its tolerance of a binding separation (a few nm), and st.sep is the POP bound
#: d_lo, above the trajectory programme's own separation. Counted short, such a hair sent 20
#: sensors with four auxiliaries from their polished POPs (mean CRLB 2912 m^2) to the uniform
#: rescue, one offset shape for every POP, degenerate for three sensors (1.5e8 m^2).
_SEP_EPS_M = 1e-6


def _violations(st: _Setup, slots: np.ndarray, off: np.ndarray, detour: float) -> list[str]:
    """Names and amounts of the penalty families one configuration violates (for messages)."""
    out = []
    ks, ko, _ = _keys(st, slots[None], off[None])
    slack = _time_slack(st, ks, ko, detour)[0]
    if slack.min() < -_SLACK_EPS_SLOTS:
        out.append(f"speed between POPs (an auxiliary is {-slack.min():.3g} slots short at V_max)")
    if np.any(np.diff(ks[0, 1:-1]) == 0):
        out.append("distinct POP slots")
    for i, j in itertools.combinations(range(st.n_aux), 2):
        dist = np.linalg.norm(off[:, i] - off[:, j], axis=-1)
        if dist.min() < st.sep - _SEP_EPS_M:
            out.append(f"separation at a POP ({dist.min():.3g} m < {st.sep:g} m)")
            break
    if _pop_zone_short(st, slots[None], off[None])[0] > 0:
        pos = st.u1[slots][:, None, :] + off
        bad = [(st.keepout.owner[k], float(g.min())) for k, g in enumerate(_zone_gaps_m(st.keepout, pos)) if g.min() < 0]
        where = f"{bad[0][0]}, {-bad[0][1]:.3g} m inside its margin" if bad else "outside the site"
        out.append(f"no-fly zones (an auxiliary's POP is too near {where})")
    if st.energy_check:
        e = _blend_energy_j(st, ks, ko)[0].max()
        if e > st.scenario.uavs.energy_budget_j:
            out.append(f"energy (an auxiliary needs about {e:.4g} J > E_max {st.scenario.uavs.energy_budget_j:g} J)")
    return out


def _cost(st: _Setup, x: np.ndarray, detour: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    slots, off = _decode(st, x)
    return _cost_parts(st, slots, off, st.detour if detour is None else detour)


# --- particle swarm (Algorithm 2) ------------------------------------------------------------


def _bounds(st: _Setup) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower and upper bounds (D,) and which dimensions are angles (periodic)."""
    lo, hi, per = [], [], []
    for m in range(st.n_sensor):
        lo.append(0.0)
        hi.append(float(st.n_cand[m]) - 1e-9)
        per.append(False)
        for _ in range(st.n_aux):
            lo += [st.d_lo, -math.pi]
            hi += [st.d_hi, math.pi]
            per += [False, True]
    return np.array(lo), np.array(hi), np.array(per)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _pso_core(
    evaluate: Callable[[np.ndarray], np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    per: np.ndarray,
    n_batch: int,
    n_p: int,
    iters: int,
    opts: PositioningOptions,
    rngs: list[np.random.Generator],
    report: Callable[[int, np.ndarray], None] = lambda r, g: None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Algorithm 2 for n_batch independent swarms of n_p particles in D dimensions, all
    evaluated in one call: evaluate(x (n_batch, n_p, D)) -> cost (n_batch, n_p), lower is better
    (the reciprocal of eq. 21's fitness). Random numbers: one generator per swarm, or a single
    generator for the whole batch. Returns gbest (B, D), its cost (B,), history (B, iters + 1).

    Angles are periodic: they wrap around instead of being clamped at +-pi (a clamp would make
    the cut an artificial wall), and attraction uses the wrapped difference. Other dimensions
    are clamped to their range, as the paper's positions are."""
    d = lo.size
    vlim = opts.velocity_clamp * (hi - lo)

    def draw() -> np.ndarray:
        if len(rngs) == 1:
            return rngs[0].random((n_batch, n_p, d))
        return np.stack([g.random((n_p, d)) for g in rngs])

    x = lo + (hi - lo) * draw()
    v = vlim * (2 * draw() - 1)

    def diff(target: np.ndarray, pos: np.ndarray) -> np.ndarray:
        out = target - pos
        out[..., per] = _wrap(out[..., per])
        return out

    cost = evaluate(x)
    pbest, pbest_cost = x.copy(), cost.copy()
    ar = np.arange(n_batch)
    gi = np.argmin(pbest_cost, axis=1)
    gbest, gcost = pbest[ar, gi], pbest_cost[ar, gi]
    history = np.empty((n_batch, iters + 1))
    history[:, 0] = gcost
    for r in range(iters):
        w = opts.inertia_start - (opts.inertia_start - opts.inertia_end) * r / iters  # eq. 22
        r1, r2 = draw(), draw()
        v = w * v + opts.c1 * r1 * diff(pbest, x) + opts.c2 * r2 * diff(gbest[:, None, :], x)  # eq. 23
        v = np.clip(v, -vlim, vlim)
        x = x + v  # eq. 24
        x[..., per] = _wrap(x[..., per])
        x[..., ~per] = np.clip(x[..., ~per], lo[~per], hi[~per])
        cost = evaluate(x)
        better = cost < pbest_cost
        pbest[better] = x[better]
        pbest_cost[better] = cost[better]
        gi = np.argmin(pbest_cost, axis=1)
        gbest, gcost = pbest[ar, gi], pbest_cost[ar, gi]
        history[:, r + 1] = gcost
        report(r + 1, gcost)
    return gbest, gcost, history


def _run_pso(
    st: _Setup, opts: PositioningOptions, seed: int, progress: ProgressCallback, stage: str = "pso"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's PSO over all sensors at once, `pso_restarts` independent swarms evaluated
    together. Returns each swarm's best particle (R, D), its cost (R,), history (R, iters + 1)."""
    sc = st.scenario.optimiser
    n_r, n_p, iters = sc.pso_restarts, sc.pso_particles, sc.pso_iterations
    lo, hi, per = _bounds(st)
    # One generator per swarm: swarm r is the same whatever the number of restarts.
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n_r)]
    every = max(1, iters // 20)

    def evaluate(pos: np.ndarray) -> np.ndarray:
        crlb, pen = _cost(st, pos.reshape(n_r * n_p, lo.size))
        return (crlb + pen).reshape(n_r, n_p)

    def report(r: int, g: np.ndarray) -> None:
        if r % every == 0 or r == iters:
            msg = f"{n_r} swarms x {n_p} particles: best cost {g.min():.4g} m^2 (mean CRLB + penalties)"
            progress(Progress(stage=stage, step=r, total=iters, message=msg))

    return _pso_core(evaluate, lo, hi, per, n_r, n_p, iters, opts, rngs, report)


@dataclass(frozen=True, kw_only=True)
class _Table:
    """Best worst-case CRLB of each sensor at each of its candidate slots, alone (no coupling)."""

    crlb_m2: np.ndarray  # (M, Kmax), inf on padding
    off: np.ndarray  # (M, Kmax, A, 2)


def _candidate_table(st: _Setup, opts: PositioningOptions, seed: int, particles: int = 24, iters: int = 80) -> _Table:
    """One small swarm per (sensor, candidate slot), all in one batch: where to put the
    auxiliaries if that slot were the sensor's POP and nothing else mattered. This is what lets
    the slot search judge a slot by what it can give, not by the current offsets."""
    a = st.n_aux
    pairs = [(m, j) for m in range(st.n_sensor) for j in range(int(st.n_cand[m]))]
    mi = np.array([p[0] for p in pairs])
    base = st.u1[np.array([st.cand[m][j] for m, j in pairs])]  # (B, 2)
    sx, sy = st.sx[mi], st.sy[mi]  # (B, S)
    lo = np.tile([st.d_lo, -math.pi], a)
    hi = np.tile([st.d_hi, math.pi], a)
    per = np.tile([False, True], a)
    n_b = len(pairs)

    def offsets(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return x[..., 0::2] * np.cos(x[..., 1::2]), x[..., 0::2] * np.sin(x[..., 1::2])  # (B, P, A)

    def evaluate(x: np.ndarray) -> np.ndarray:
        ox, oy = offsets(x)
        bx = np.broadcast_to(base[:, None, 0], ox.shape[:2])
        by = np.broadcast_to(base[:, None, 1], ox.shape[:2])
        # Treat each (batch, particle) as its own "sensor" axis: positions (N, P, B), samples (B, S).
        ux = np.concatenate([bx.T[None], np.moveaxis(bx[..., None] + ox, -1, 0).swapaxes(1, 2)])
        uy = np.concatenate([by.T[None], np.moveaxis(by[..., None] + oy, -1, 0).swapaxes(1, 2)])
        c = _worst_crlb(ux, uy, sx, sy, st.h2[mi], st.sigma).T  # (B, P)
        for i, j in itertools.combinations(range(a), 2):
            c = c + st.penalty * np.maximum(0.0, st.sep - np.hypot(ox[..., i] - ox[..., j], oy[..., i] - oy[..., j]))
        if st.keepout.count:
            pos = np.stack([bx[..., None] + ox, by[..., None] + oy], axis=-1)  # (B, P, A, 2)
            c = c + st.penalty * np.maximum(0.0, -_zone_gaps_m(st.keepout, pos)).sum(axis=(0, 3))
        return c

    gbest, gcost, _ = _pso_core(evaluate, lo, hi, per, n_b, particles, iters, opts, [np.random.default_rng(seed)])
    ox, oy = offsets(gbest)
    crlb = np.full(st.cand_pad.shape, np.inf)
    off = np.zeros(st.cand_pad.shape + (a, 2))
    for b, (m, j) in enumerate(pairs):
        crlb[m, j] = gcost[b]
        off[m, j] = np.stack([ox[b], oy[b]], axis=-1)
    return _Table(crlb_m2=crlb, off=off)


# --- local polish ----------------------------------------------------------------------------


#: Options of the search as it was before single-leg repairs and the shorter local polish: the
#: planner's last resort when a plan found with the defaults cannot be flown or held.
PREVIOUS_SEARCH = PositioningOptions(max_leg_repairs=0, local_polish_iterations=200)


def _grouped_fd_jacobian(fun_batch: Callable[[np.ndarray], np.ndarray], y: np.ndarray, groups: list[np.ndarray], depends: np.ndarray) -> np.ndarray:
    """Forward-difference Jacobian (C, n) of fun_batch (B, n) -> (B, C) at y, with the variables
    of each group perturbed at once: row r's column v is read from v's group wherever
    depends[r, v] (no row may depend on two variables of one group). Each entry is the one a
    variable-by-variable difference gives, bit for bit, at a fraction of the evaluations."""
    h = 1e-7 * np.maximum(1.0, np.abs(y))
    pert = np.repeat(y[None], len(groups), axis=0)
    for b, g in enumerate(groups):
        pert[b, g] += h[g]
    f = fun_batch(np.concatenate([y[None], pert]))
    jac = np.zeros(depends.shape)
    for b, g in enumerate(groups):
        d = depends[:, g]
        jac[:, g] = np.where(d, ((f[b + 1] - f[0])[:, None]) / h[g][None, :], 0.0)
    return jac


#: Sensors from which a polish of some of them is local (_polish_offsets). Below, the constant
#: rows of the other legs are few and cost nothing, and they are kept: dropping them moves
#: SLSQP's path by round-off, and the search downstream turns that into another plan (the
#: arducopter preset's mean CRLB went from 13.8 to 15.7 m^2, and seed 1's from 227 to 13.6),
#: so small networks plan exactly as their validated plans were made. Above, those rows are
#: most of SLSQP's subproblem: 20 sensors over 200 slots spent 195 s in 453 polishes.
LOCAL_POLISH_MIN_SENSORS = 10


def _cost_one(st: _Setup, slots: np.ndarray, off: np.ndarray, detour: float) -> tuple[float, float]:
    """_cost_parts of one configuration, remembered (st.memo): a sweep of polishes asks for the
    cost of each window's answer, which is the next window's start (at 50 sensors half of a
    polish's time was these whole-set costs)."""
    key = ("cost", slots.tobytes(), off.tobytes(), float(detour))
    if key not in st.memo:
        c, p = _cost_parts(st, slots[None], off[None], detour)
        st.memo[key] = (float(c[0]), float(p[0]))
    return st.memo[key]


def _polish_offsets(
    st: _Setup,
    slots: np.ndarray,
    off: np.ndarray,
    detour: float,
    sensors: np.ndarray | None = None,
    coupled: bool = True,
    margin_slots: float = 0.0,
) -> np.ndarray:
    """SLSQP on the epigraph form  min mean t_m  s.t.  t_m >= CRLB(m, sample s) for every sample,
    separation and (if coupled) POP-to-POP time constraints, distances within bounds; slots fixed.

    Only the sensors in `sensors` move (default: all). Returns offsets (M, A, 2); the input when
    SLSQP fails or finds nothing better and feasible. The time constraints are asked to hold
    with margin_slots to spare (SLSQP may stop just outside a binding one).

    In a network of LOCAL_POLISH_MIN_SENSORS or more, a polish of some sensors is local: it
    carries the time constraints of the legs that end at a moving POP only (the others cannot
    change), is scaled by the moving sensors' CRLB, and so depends only on the moving POPs and
    their neighbours in time. Its answer is kept by those (st.memo), and the slot search's
    second pass finds it again wherever nothing nearby changed."""
    if sensors is None and st.n_sensor >= BLOCK_POLISH_MIN_SENSORS:
        return _polish_in_blocks(st, slots, off, detour, coupled, margin_slots)
    move = np.arange(st.n_sensor) if sensors is None else np.asarray(sensors)
    local = sensors is not None and st.n_sensor >= LOCAL_POLISH_MIN_SENSORS
    if not local:
        legs = np.arange(st.n_sensor + 1)
        scope = ("all", slots.tobytes(), off.tobytes(), move.tobytes())
    else:
        order = np.argsort(slots, kind="stable")
        at = np.flatnonzero(np.isin(order, move))  # time positions of the moving POPs
        legs = np.unique(np.concatenate([at, at + 1]))  # leg i runs from key i to key i + 1 (key 0: launch)
        near = np.unique(order[np.clip(np.concatenate([at - 1, at, at + 1]), 0, st.n_sensor - 1)])
        scope = ("near", move.tobytes(), near.tobytes(), slots[near].tobytes(), off[near].tobytes())
    key = ("polish", *scope, float(detour), coupled, margin_slots)
    if key not in st.memo:
        st.memo[key] = _polish_slsqp(st, slots, off, detour, move, legs, sensors is None, local, coupled, margin_slots)
    o_new = off.copy()
    o_new[move] = st.memo[key]
    if coupled:
        c_old, p_old = _cost_one(st, slots, off, detour)
        c_new, p_new = _cost_one(st, slots, o_new, detour)
        ok = p_new <= p_old and c_new + p_new < c_old + p_old
    else:
        sep_ok = all(
            np.all(np.linalg.norm(o_new[move, i] - o_new[move, j], axis=-1) >= st.sep * (1 - 1e-9))
            for i, j in itertools.combinations(range(st.n_aux), 2)
        )
        crlb0 = _pop_crlb(st, slots[None], off[None])[0]
        c_new = _pop_crlb(st, slots[None], o_new[None])[0, move].sum()
        ok = sep_ok and c_new < crlb0[move].sum()
    return o_new if ok else off


#: Sensors from which a polish of every POP is a sweep of local polishes over windows of POPs
#: consecutive in time, not one SLSQP over all of them: SLSQP's dense subproblem grows as the
#: cube of its variables, and at 50 sensors (250 variables, 1000 rows) one full polish took 40 s,
#: nine tenths of it inside SLSQP's own QP, and a plan needs several. 30 sensors plan as before.
BLOCK_POLISH_MIN_SENSORS = 40
#: POPs per window, and sweeps at most; each sweep runs the windows twice, the second time
#: shifted by half a window so that no pair of neighbours is only ever polished apart.
BLOCK_POLISH_WINDOW = 6
BLOCK_POLISH_SWEEPS = 4


def _polish_in_blocks(st: _Setup, slots: np.ndarray, off: np.ndarray, detour: float, coupled: bool, margin_slots: float) -> np.ndarray:
    """A polish of every POP as sweeps of local ones (BLOCK_POLISH_MIN_SENSORS), until a sweep
    gains less than 1e-6 of the cost. Each window's polish keeps its answer only when it lowers
    the whole set's cost without raising its penalty, so the sweep never goes backwards."""
    order = np.argsort(slots, kind="stable")
    n, k = st.n_sensor, BLOCK_POLISH_WINDOW
    starts = [*range(0, n, k), *range(k // 2, n, k)]

    def total(o: np.ndarray) -> float:
        c, p = _cost_one(st, slots, o, detour)
        return c + p

    cur, before = off, total(off)
    for _ in range(BLOCK_POLISH_SWEEPS):
        for a in starts:
            cur = _polish_offsets(st, slots, cur, detour, sensors=order[a : a + k], coupled=coupled, margin_slots=margin_slots)
        after = total(cur)
        if after >= before * (1 - 1e-6):
            break
        before = after
    return cur


def _polish_slsqp(
    st: _Setup,
    slots: np.ndarray,
    off: np.ndarray,
    detour: float,
    move: np.ndarray,
    legs: np.ndarray,
    full: bool,
    local: bool,
    coupled: bool,
    margin_slots: float,
) -> np.ndarray:
    """SLSQP's answer for the moving sensors' offsets, (M_move, A, 2), before any acceptance:
    with the time constraints of `legs`, scaled by the moving sensors' CRLB when `local`."""
    a = st.n_aux
    r_scale = st.d_hi
    d0 = np.linalg.norm(off, axis=-1)  # (M, A)
    th0 = np.arctan2(off[..., 1], off[..., 0])
    crlb0 = _pop_crlb(st, slots[None], off[None])[0]  # (M,)
    t_scale = float(np.mean(crlb0[move] if local else crlb0))

    n_off = move.size * a * 2

    base = st.u1[slots[move]]  # (M_move, 2)
    # The slots stay fixed, so does the POPs' time order: the key slots, UAV 1's moves between
    # them, the legs' allowances, the still POPs' keys and the moving sensors' samples are worked
    # out once, not at every evaluation (SLSQP's line search evaluates one point at a time, where
    # each array op's overhead is the cost).
    ks1, ko1, order = _keys(st, slots[None], off[None])
    order = order[0]
    dk, du1, extra, bend = _leg_terms(st, ks1, legs)
    leg_ends = legs + 1  # key index of each leg's end
    time_pos = np.empty(st.n_sensor, int)
    time_pos[order] = np.arange(st.n_sensor)
    key_of_move = time_pos[move] + 1  # key 0 is the launch
    sxm, sym, h2m = st.sx[move], st.sy[move], st.h2[move]
    pairs = list(itertools.combinations(range(a), 2))
    pair_i, pair_j = [i for i, _ in pairs], [j for _, j in pairs]

    def moved(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """y (B, n) -> the moving sensors' offsets (B, M_move, A, 2), epigraph values t (B, M_move)."""
        q = y[:, :n_off].reshape(-1, move.size, a, 2)
        d = q[..., 0] * r_scale
        return np.stack([d * np.cos(q[..., 1]), d * np.sin(q[..., 1])], axis=-1), y[:, n_off:] * t_scale

    def cons_batch(y: np.ndarray) -> np.ndarray:
        """All inequality constraints (>= 0) for a batch y (B, n): (B, C). Batched so the
        finite-difference Jacobian costs one call, not n + 1."""
        b = y.shape[0]
        om, t = moved(y)
        pos = base[:, None, :] + om  # (B, M_move, A, 2)
        u = np.empty((a + 1, b, move.size, 2))
        u[0] = base
        u[1:] = pos.transpose(2, 0, 1, 3)
        crlb = _crlb_samples(u[..., 0], u[..., 1], sxm, sym, h2m, st.sigma)  # (B, M_move, S)
        parts = [((t[..., None] - crlb) / t_scale).reshape(b, -1)]
        if pairs:
            sep = ((om[:, :, pair_i] - om[:, :, pair_j]) ** 2).sum(axis=-1)  # (B, M_move, pairs)
            parts.append(((sep - st.sep**2) / r_scale**2).swapaxes(1, 2).reshape(b, -1))
        if coupled:
            ko = np.repeat(ko1, b, axis=0)
            ko[:, key_of_move] = om
            slack = dk - _need_slots(st, du1, ko[:, leg_ends] - ko[:, legs], detour, extra, bend)
            parts.append((slack - margin_slots if margin_slots else slack).reshape(b, -1))
        if st.hull_reachable:
            parts.append((st.keepout.hull_c - pos @ st.keepout.hull_n.T).reshape(b, -1) / r_scale)
        if st.keepout.count:
            parts.append(np.moveaxis(_zone_gaps_m(st.keepout, pos), 0, -1).reshape(b, -1) / r_scale)
        return np.concatenate(parts, axis=1)

    def cons(y: np.ndarray) -> np.ndarray:
        return cons_batch(y[None])[0]

    # Which variables each constraint row can depend on, block by block in cons_batch's order: a
    # sensor's CRLB, separation, hull and zone rows on its own offsets (and its epigraph value),
    # a leg's time rows on the POPs at its two ends.
    per = 2 * a
    own = np.zeros((move.size, n_off + move.size), bool)
    for j in range(move.size):
        own[j, j * per : (j + 1) * per] = True
    rows = [np.repeat(own, st.sx.shape[1], axis=0)]
    rows[0][np.arange(rows[0].shape[0]), n_off + np.repeat(np.arange(move.size), st.sx.shape[1])] = True
    rows += [own] * (a * (a - 1) // 2)
    if coupled:
        slot_of = {int(m): j for j, m in enumerate(move)}
        for leg in legs:
            ends = [slot_of.get(int(order[k - 1]), -1) for k in (leg, leg + 1) if 1 <= k <= st.n_sensor]
            row = np.zeros(n_off + move.size, bool)
            for j in ends:
                if j >= 0:
                    row |= own[j]
            rows += [row[None]] * a
    if st.hull_reachable:
        rows.append(np.repeat(own, a * st.keepout.hull_n.shape[0], axis=0))
    if st.keepout.count:
        rows.append(np.repeat(own, a * st.keepout.count, axis=0))
    depends = np.concatenate(rows, axis=0)
    # Perturbed together: one offset coordinate of every moving POP of one parity in time (no
    # row sees two of them), then every epigraph value. 2 A + 1 evaluations instead of n.
    parity = time_pos[move] % 2
    groups = [
        np.array([j * per + k for j in range(move.size) if parity[j] == c], int) for c in (0, 1) for k in range(per)
    ] + [n_off + np.arange(move.size)]
    groups = [g for g in groups if g.size]
    assert all((depends[:, g].sum(axis=1) <= 1).all() for g in groups), "a constraint row sees two variables of one group"

    def cons_jac(y: np.ndarray) -> np.ndarray:
        return _grouped_fd_jacobian(cons_batch, y, groups, depends)

    y0 = np.concatenate(
        [np.stack([d0[move] / r_scale, th0[move]], axis=-1).ravel(), crlb0[move] / t_scale * (1 + 1e-9)]
    )
    bounds = [(st.d_lo / r_scale, st.d_hi / r_scale), (None, None)] * (move.size * a) + [(0.0, None)] * move.size
    grad = np.concatenate([np.zeros(n_off), np.full(move.size, 1.0 / move.size)])
    res = optimize.minimize(
        lambda y: float(np.add.reduce(y[n_off:]) / move.size),  # np.mean's arithmetic, without its overhead
        y0,
        method="SLSQP",
        jac=lambda y: grad.copy(),
        bounds=bounds,
        constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
        # A polish of some sensors starts from a clash, where the time constraints' kinks (the
        # norm at no offset change, the rest-to-rest time's square root) stall SLSQP's line search:
        # run to 200 iterations those took three quarters of the arducopter preset's planning time.
        options={"maxiter": 200 if full else st.local_iterations, "ftol": 1e-12},
    )
    y = np.clip(res.x, [b[0] if b[0] is not None else -np.inf for b in bounds], [b[1] if b[1] is not None else np.inf for b in bounds])
    return moved(y[None])[0][0]


def _slot_search(
    st: _Setup, slots: np.ndarray, off: np.ndarray, detour: float, table: _Table, passes: int = 2
) -> tuple[np.ndarray, np.ndarray, int]:
    """Per sensor, try the candidate slots that alone would give the lowest CRLB (the table),
    with the table's auxiliary positions, polished with the coupling in place; keep a change
    when the whole configuration gets cheaper and stays feasible. Returns slots, offsets and
    the number of changes."""
    changes = 0
    for _ in range(passes):
        changed = False
        for m in range(st.n_sensor):
            c_cur, p_cur = _cost_parts(st, slots[None], off[None], detour)
            best = c_cur[0] + p_cur[0]
            cur_crlb = _pop_crlb(st, slots[None], off[None])[0, m]
            pick = None
            tried = 0
            for j in np.argsort(table.crlb_m2[m]):
                k = int(st.cand_pad[m, j])
                if not np.isfinite(table.crlb_m2[m, j]) or table.crlb_m2[m, j] >= cur_crlb * (1 - 1e-6) or tried >= 3:
                    break
                if k == slots[m]:
                    continue
                tried += 1
                s_try = slots.copy()
                s_try[m] = k
                o_try = off.copy()
                o_try[m] = table.off[m, j]
                o_try = _align_labels(st, s_try, o_try, detour)
                c, p = _cost_parts(st, s_try[None], o_try[None], detour)
                if p[0] > 0:
                    # The new slot's best offsets clash with the POPs just before or after it in
                    # time: polish this sensor together with those neighbours.
                    t_order = np.argsort(s_try, kind="stable")
                    pos = int(np.flatnonzero(t_order == m)[0])
                    near = t_order[max(0, pos - 1) : pos + 2]
                    o_try = _polish_offsets(st, s_try, o_try, detour, sensors=near)
                    c, p = _cost_parts(st, s_try[None], o_try[None], detour)
                if p[0] <= p_cur[0] and c[0] + p[0] < best * (1 - 1e-9):
                    best = c[0] + p[0]
                    pick = (s_try, o_try)
            if pick is not None:
                slots, off = pick
                changes += 1
                changed = True
        if not changed:
            break
    return slots, off, changes


def _windows(cand: np.ndarray) -> list[np.ndarray]:
    """A sensor's candidate columns split into UAV 1's passes by it: runs of consecutive slots."""
    order = np.argsort(cand, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(cand[order]) > 1) + 1)


#: The time-chain search tries every combination of passes up to this many, else each sensor's
#: other passes one sensor at a time.
_CHAIN_COMBINATIONS = 64


def _chain_dp(st: _Setup, table: _Table, detour: float, top: int = 15) -> tuple[np.ndarray, np.ndarray] | None:
    """Best combination of table entries (slot, offsets, auxiliary labels) over all sensors with
    every POP-to-POP transition feasible, by dynamic programming along time.

    Single-slot moves get stuck where two neighbouring POPs must move together; this search
    moves them all at once. The dynamic programme needs the sensors' POPs in a known order: it
    runs once per choice of UAV 1's pass by each sensor (where the path passes a sensor twice),
    on the choices whose passes follow one another in time. A path that passes a sensor twice
    is common (a return leg), and the better POP is often on the pass farther from the
    sensor, between two other sensors' passes. Uses each sensor's `top` best table entries of
    the chosen pass; returns None when no choice has a feasible chain."""
    wins = [_windows(st.cand[m]) for m in range(st.n_sensor)]
    best_col = [int(np.argmin(table.crlb_m2[m, : st.n_cand[m]])) for m in range(st.n_sensor)]
    base = tuple(next(i for i, w in enumerate(ws) if best_col[m] in w) for m, ws in enumerate(wins))
    if math.prod(len(ws) for ws in wins) <= _CHAIN_COMBINATIONS:
        choices = list(itertools.product(*(range(len(ws)) for ws in wins)))
    else:
        choices = [base] + [base[:m] + (i,) + base[m + 1 :] for m, ws in enumerate(wins) for i in range(len(ws)) if i != base[m]]
    found = None
    # The entries' shapes first: where they made a chain, their variants changed the plan's mean
    # CRLB by less than 1e-4 on 28 networks of 5-20 sensors (and by +0.07 % on the arducopter
    # preset with 6 sensors, seed 3), at up to 50 times the work.
    for variants in (False, True):
        for choice in choices:
            cols = [wins[m][i] for m, i in enumerate(choice)]
            got = _chain_dp_in(st, table, detour, cols, top, variants)
            if got is not None and (found is None or got[0] < found[0]):
                found = got
        if found is not None:
            break
    return None if found is None else found[1:]


#: Turns of a table entry's auxiliary shape about UAV 1 that the time-chain search also tries.
_VARIANT_TURNS = 8
#: A variant joins the time-chain search when its CRLB is within this factor of its entry's.
_VARIANT_TOLERANCE = 1.05


def _shape_variants(
    st: _Setup, m: int, slots: np.ndarray, off: np.ndarray, crlb: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sensor m's table entries (slots (J,), offsets (J, A, 2), CRLBs (J,)) with the shapes that
    serve it about as well: each mirrored in the line from UAV 1 to the sensor (with UAV 1 over
    it, in the x axis), and both turned about UAV 1 (_VARIANT_TURNS), kept within
    _VARIANT_TOLERANCE of the entry's CRLB, each with its own CRLB. Over the circle the CRLB is symmetric in that line, and, with UAV 1 over the
    sensor, in every turn: the table holds one shape of each such family, and which one a POP can
    reach from its neighbours is what the time chain decides. With one shape per slot, 20 sensors
    over 400 slots found no feasible chain, and the swarm's POPs ended at a mean CRLB of 10.11
    m^2; with the variants, at 9.99."""
    ang = 2 * math.pi * np.arange(_VARIANT_TURNS) / _VARIANT_TURNS
    rot = np.stack([np.stack([np.cos(ang), -np.sin(ang)], -1), np.stack([np.sin(ang), np.cos(ang)], -1)], -2)  # (T, 2, 2)
    base = st.u1[slots]  # (J, 2)
    axis = np.stack([st.sx[m, 0], st.sy[m, 0]]) - base
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    # Over the sensor, any line through it serves: the x axis is one of the samples' own.
    axis = np.where(norm > 1e-9, axis / np.maximum(norm, 1e-12), [1.0, 0.0])
    mirror = 2 * np.einsum("jad,jd->ja", off, axis)[..., None] * axis[:, None, :] - off
    shapes = np.stack([off, mirror], axis=1)  # (J, 2, A, 2)
    var = np.einsum("tde,jvae->jtvad", rot, shapes).reshape(len(slots), -1, st.n_aux, 2)  # (J, V, A, 2), V[0] = off
    pos = base[:, None, None, :] + var
    ux = np.concatenate([np.broadcast_to(base[None, :, None, 0], (1,) + var.shape[:2]), np.moveaxis(pos[..., 0], -1, 0)])
    uy = np.concatenate([np.broadcast_to(base[None, :, None, 1], (1,) + var.shape[:2]), np.moveaxis(pos[..., 1], -1, 0)])
    c = _worst_crlb(ux, uy, st.sx[m : m + 1], st.sy[m : m + 1], st.h2[m : m + 1], st.sigma)  # (J, V)
    # A turn or a mirror keeps the shape's separations; only the no-fly zones can rule one out.
    keep = (c <= _VARIANT_TOLERANCE * crlb[:, None]) & (
        _pop_zone_short(st, np.repeat(slots, var.shape[1])[:, None], var.reshape(-1, 1, st.n_aux, 2)).reshape(c.shape) == 0
    )
    keep[:, 0] = True  # the entry itself, as the table has it
    c[:, 0] = crlb
    jj, vv = np.nonzero(keep)
    return slots[jj], var[jj, vv], c[jj, vv]


def _chain_dp_in(
    st: _Setup, table: _Table, detour: float, cols: list[np.ndarray], top: int, variants: bool = False
) -> tuple[float, np.ndarray, np.ndarray] | None:
    """The time-chain search over table columns `cols` per sensor: (sum of the table's CRLBs,
    slots, offsets), or None when the columns' slot ranges overlap in time or no chain of them
    is feasible. With `variants`, each entry's shape also turned and mirrored (_shape_variants)."""
    a = st.n_aux
    perms = np.array(list(itertools.permutations(range(a))))
    slots_of = [st.cand[m][c] for m, c in enumerate(cols)]
    t_order = np.argsort([np.median(s) for s in slots_of])
    for i, j in zip(t_order[:-1], t_order[1:]):
        if slots_of[i].max() >= slots_of[j].min():
            return None
    layers = []  # per sensor in time order: slots (S,), offsets (S, A, 2), cost (S,)
    for m in t_order:
        js = cols[m][np.argsort(table.crlb_m2[m, cols[m]], kind="stable")[:top]]
        js = js[np.isfinite(table.crlb_m2[m, js])]
        if js.size == 0:
            return None
        k, o, c = st.cand_pad[m, js], table.off[m, js], table.crlb_m2[m, js]
        if variants:
            k, o, c = _shape_variants(st, m, k, o, c)
        layers.append((np.repeat(k, perms.shape[0]), o[:, perms].reshape(-1, a, 2), np.repeat(c, perms.shape[0])))
    layers = [(np.array([0]), st.launch_off[None], np.zeros(1))] + layers
    layers.append((np.array([st.slots]), st.land_off[None], np.zeros(1)))

    def feasible(l0: tuple[np.ndarray, ...], l1: tuple[np.ndarray, ...]) -> np.ndarray:
        dk = l1[0][None, :] - l0[0][:, None]  # (S0, S1)
        du1 = st.u1[l1[0]][None, :] - st.u1[l0[0]][:, None]  # (S0, S1, 2)
        ok = dk >= 1
        extra = _leg_extra(st, l0[0][:, None], l1[0][None, :])
        bend = _bend_m(st, l0[0][:, None], l1[0][None, :])
        for n in range(a):
            do = l1[1][None, :, n] - l0[1][:, None, n]
            ok &= _need_slots(st, du1, do, detour, extra, bend) <= dk
        return ok

    cost = np.zeros(1)
    back = []
    for i in range(len(layers) - 1):
        tot = np.where(feasible(layers[i], layers[i + 1]), cost[:, None], np.inf) + layers[i + 1][2][None, :]
        back.append(np.argmin(tot, axis=0))
        cost = tot[back[-1], np.arange(tot.shape[1])]
    if not np.isfinite(cost[0]):
        return None
    pick = [0]
    for i in range(len(back) - 1, 0, -1):
        pick.append(int(back[i][pick[-1]]))
    pick = pick[::-1][:-1]  # state per sensor, time order
    slots = np.zeros(st.n_sensor, int)
    off = np.zeros((st.n_sensor, a, 2))
    for pos, m in enumerate(t_order):
        slots[m] = layers[pos + 1][0][pick[pos]]
        off[m] = layers[pos + 1][1][pick[pos]]
    return float(cost[0]), slots, off


# --- auxiliary labels ------------------------------------------------------------------------


def _align_labels(st: _Setup, slots: np.ndarray, off: np.ndarray, detour: float) -> np.ndarray:
    """Which auxiliary takes which of a POP's auxiliary positions does not change the CRLB (Q is
    symmetric in them); choose, by dynamic programming over the POPs in time order, the
    assignment with every transition feasible and the least sum of squared offset changes.
    Returns offsets (M, A, 2) permuted per sensor."""
    a = st.n_aux
    perms = np.array(list(itertools.permutations(range(a))))  # (Q, A)
    order = np.argsort(slots, kind="stable")
    ks = np.concatenate([[0], slots[order], [st.slots]])
    states = [st.launch_off[None]] + [off[m][perms] for m in order] + [st.land_off[None]]  # (Q_j, A, 2)
    big = 1e6

    def trans(j: int) -> np.ndarray:
        o_a, o_b = states[j][:, None], states[j + 1][None, :]  # (Qa, 1, A, 2), (1, Qb, A, 2)
        do = o_b - o_a
        du1 = st.u1[ks[j + 1]] - st.u1[ks[j]]
        slack = (ks[j + 1] - ks[j]) - _need_slots(st, du1, do, detour, _leg_extra(st, ks[j], ks[j + 1]), _bend_m(st, ks[j], ks[j + 1]))
        return (big * np.maximum(0.0, -slack) + (do**2).sum(axis=-1)).sum(axis=-1)

    cost = np.zeros(1)
    back = []
    for j in range(len(states) - 1):
        tot = cost[:, None] + trans(j)
        back.append(np.argmin(tot, axis=0))
        cost = tot[back[-1], np.arange(tot.shape[1])]
    # Walk back from the single landing state.
    choice = [0]
    for j in range(len(back) - 1, 0, -1):
        choice.append(int(back[j][choice[-1]]))
    choice = choice[::-1][:-1]  # state index per POP (time order)
    out = off.copy()
    for pos, m in enumerate(order):
        out[m] = off[m][perms[choice[pos]]]
    return out


# --- auxiliary trajectories -----------------------------------------------------------------


class _TrajectoryFailure(Exception):
    def __init__(
        self, constraint: str, detail: str, slot: int | None = None, aux: int | None = None, slack_m: float = math.inf, solves: int = 0
    ):
        super().__init__(f"{constraint}: {detail}")
        self.constraint = constraint
        self.detail = detail
        self.slot = slot  # where the largest slack was needed (None: not known)
        self.aux = aux  # which auxiliary (0-based) needed it (None: not known)
        self.slack_m = slack_m  # the largest slack the last solve needed
        self.solves = solves  # convex solves run before giving up


def _key_angles(ko: np.ndarray, a: int) -> np.ndarray:
    """Auxiliary a's angle round UAV 1 at each key (ko (K, A, 2)), unwrapped: each leg turns the
    shorter way."""
    return np.unwrap(np.arctan2(ko[:, a, 1], ko[:, a, 0]))


def _reference_offsets(st: _Setup, ks: np.ndarray, ko: np.ndarray, other_way: frozenset[tuple[int, int]] = frozenset()) -> np.ndarray:
    """Offsets (W + 1, A, 2) interpolated in polar form between the keys: distance linearly,
    angle along the shorter way, or the longer for each (auxiliary, leg) in `other_way` (leg i
    runs from key i to key i + 1). Keeps the distance to UAV 1 between the key distances (so
    within [d_min, R_max]); it is the starting point of the separation linearisation, whose lines
    keep each auxiliary on the side of UAV 1 it starts on."""
    w = np.arange(st.slots + 1)
    out = np.empty((w.size, st.n_aux, 2))
    for a in range(st.n_aux):
        d = np.linalg.norm(ko[:, a], axis=-1)
        th = _key_angles(ko, a)
        for i in sorted(i for n, i in other_way if n == a):
            th[i + 1 :] -= 2 * np.pi * (1.0 if th[i + 1] >= th[i] else -1.0)
        dd = np.interp(w, ks, d)
        tt = np.interp(w, ks, th)
        out[:, a] = np.column_stack([dd * np.cos(tt), dd * np.sin(tt)])
    return out


def _clear_reference(st: _Setup, ref: np.ndarray, key_slots: np.ndarray) -> np.ndarray:
    """The reference offsets turned about UAV 1, at their distance, the least angle that takes
    each auxiliary clear of the keep-out set. The separating lines are drawn from the reference:
    one deep inside a zone pushes out through the nearest edge, which can point across UAV 1
    and lock against the separation's own linearisation; UAV 1 itself keeps clear, so some
    angle is free at every distance the range allows."""
    ko = st.keepout
    if not ko.count:
        return ref
    out = ref.copy()
    turns = np.concatenate([[0.0], np.repeat(np.arange(1, 37) * (np.pi / 36), 2) * np.tile([1.0, -1.0], 36)])
    keys = set(int(k) for k in key_slots)
    for n in range(st.n_aux):
        pos = st.u1 + ref[:, n]
        bad = np.flatnonzero(_zone_gaps_m(ko, pos).min(axis=0) < 0)
        for w in bad:
            if int(w) in keys:
                continue
            d = float(np.linalg.norm(ref[w, n]))
            th = math.atan2(ref[w, n, 1], ref[w, n, 0])
            cand = st.u1[w] + d * np.stack([np.cos(th + turns), np.sin(th + turns)], axis=-1)
            ok = np.flatnonzero(_zone_gaps_m(ko, cand).min(axis=0) >= 0)
            if ok.size:
                out[w, n] = cand[ok[0]] - st.u1[w]
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    fallback = np.zeros_like(v)
    fallback[..., 0] = 1.0
    return np.where(n > 1e-9, v / np.maximum(n, 1e-12), fallback)


#: The timing margin grows from 0 at a POP, launch or landing to its full value this far away
#: (s): the exported missions hold at the POPs (and start and end at rest), so a copter is on
#: time there, and it drifts off over the ramps out of and into the holds. (scenario.py bounds
#: uavs.timing_margin_s by it, so no window reaches past a key slot.)
TIMING_TAPER_S = 5.0
#: Penalty per metre of the timing margin not kept (the hard limits' slack weighs 1e4).
TIMING_WEIGHT = 10.0


def timing_shifts_m(u1_m: np.ndarray, key_slots: np.ndarray, margin_s: float, slot_s: float) -> list[np.ndarray]:
    """u1[w] - u1(t_w + d) (each (W + 1, 2), m) for the displacements d that bound UAV 1's plan
    within d_w of each slot boundary, d_w = margin_s tapered to 0 at the key slots over
    TIMING_TAPER_S: an auxiliary at u1[w] + o[w] (on its own plan) is within R of UAV 1
    displaced by any time up to d_w iff ||o[w]|| <= R and ||o[w] + shift|| <= R for every shift
    returned. Exact for UAV 1's piecewise-linear slot model: the distance from a point to a
    segment's points is convex along it, so the worst is at t_w, at a slot boundary or at
    t_w +- d_w, and those are the times sampled. Times are the plan's, before the POP-hold warp
    (which runs the straights up to 1 / optimiser.speed_share faster). [] for 0."""
    if margin_s <= 0.0:
        return []
    u1 = np.asarray(u1_m, float)
    w = np.arange(u1.shape[0], dtype=float)
    keys = np.asarray(key_slots, float)
    away_s = np.min(np.abs(w[:, None] - keys[None, :]), axis=1) * slot_s if keys.size else np.full(w.shape, np.inf)
    d_slots = margin_s * np.minimum(1.0, away_s / TIMING_TAPER_S) / slot_s
    out = []
    for k in range(1, math.ceil(margin_s / slot_s - 1e-9) + 1):
        # Where d_w < k this repeats the window's end: harmless, and keeps one array per k.
        step = np.minimum(float(k), d_slots)
        for sign in (-1.0, 1.0):
            out.append(u1 - track_at_m(w + sign * step, w, u1))  # held at the path's ends
    return out


def _memo_trajectories(
    st: _Setup, slots: np.ndarray, off: np.ndarray, iterations: int, progress: ProgressCallback, label: str
) -> tuple[np.ndarray, int]:
    """_solve_trajectories, once per set-up and POP set: a repeat reports the first run's outcome."""
    key = ("trajectories", slots.tobytes(), off.tobytes(), iterations)
    if key not in st.memo:
        try:
            st.memo[key] = _solve_trajectories(st, slots, off, iterations, progress, label)
        except _TrajectoryFailure as exc:
            st.memo[key] = exc
    else:
        progress(Progress(stage="trajectory", step=0, total=iterations, message=f"{label}the same POPs as solved before"))
    found = st.memo[key]
    if isinstance(found, _TrajectoryFailure):
        raise found
    positions, k = found
    return positions.copy(), k


#: A speed slack of at most this many V_max tau is the aiming hair's (below): the programme is
#: solved once more at V_max itself.
_HAIR_RETRY = 1e-4


#: Penalty per metre a POP moves in the trajectory programme when the POPs may move (_movable_pops):
#: far below the hard limits' (aux_paths.SLACK_WEIGHT), so a limit is kept by moving a POP, and
#: far above the smoothness objective's pull, so a POP no limit presses on stays where it is.
POP_MOVE_WEIGHT = 3000.0


def _solve_trajectories(
    st: _Setup, slots: np.ndarray, off: np.ndarray, iterations: int, progress: ProgressCallback = no_progress, label: str = "",
    movable_pops: bool = False,
) -> tuple[np.ndarray, int]:
    """Auxiliary trajectories (N, W + 1, 2) through the POPs, by a convex programme over the
    offsets from UAV 1 (mission.optimise.aux_paths), re-linearising the separation constraints.
    Raises _TrajectoryFailure naming the constraint that still needs slack ("solver" when Clarabel
    gave no usable answer). Reports stage "trajectory", one step per convex solve (`label`
    prefixes the messages). With movable_pops the POPs may move (_movable_pops).

    The separation lines keep each auxiliary on the side of UAV 1 its reference path takes
    round it, the shorter way between its offsets at two keys. When speed, acceleration or the
    separation from UAV 1 still needs slack, the auxiliary that needed it is flown once more the
    other way round UAV 1 on that leg: where UAV 1 flies at the speed limit, an auxiliary that
    starts behind it cannot come round the back to its place ahead in time (the arducopter
    preset with two sensors and seed 3 needed 5.2 m of acceleration slack at landing through
    every repair, ending at a mean CRLB 31 % above its first POPs'; the other way round, those
    POPs fly), or cuts the corner past UAV 1 (20 sensors over 400 slots: 2.2 m of separation
    slack, repaired by raising every leg's allowance twice, 0.5 % above the POPs that fly the
    other way round)."""
    try:
        return _solve_wound(st, slots, off, iterations, progress, label, movable_pops)
    except _TrajectoryFailure as exc:
        if exc.constraint not in ("speed", "acceleration", "separation from UAV 1") or exc.slot is None or exc.aux is None:
            raise
        ks, ko, _ = _keys(st, slots[None], off[None])
        ks, ko = ks[0], ko[0]
        turn = np.abs(np.diff(_key_angles(ko, exc.aux)))  # per leg, the shorter way
        slot = int(np.clip(exc.slot, 1, st.slots))
        leg = _leg_of(ks, slot)
        if slot in ks[1:-1] and turn[leg + 1] > turn[leg]:
            leg += 1  # at a POP, the leg after it turns more: the one a wrong side shows on
        if turn[leg] < _OTHER_WAY_MIN_TURN_RAD:
            raise  # the other way round would be nearly a full circle
        other = f"{label}auxiliary {exc.aux + 2} the other way round UAV 1 from slot {int(ks[leg])} to {int(ks[leg + 1])}: "
        try:
            positions, k = _solve_wound(st, slots, off, iterations, progress, other, movable_pops, frozenset({(exc.aux, leg)}), exc.slack_m)
        except _TrajectoryFailure as again:
            exc.solves += again.solves
            raise exc from None
        return positions, k + exc.solves


#: The other way round UAV 1 is tried only where the shorter way turns by at least this much: it
#: is the full turn less that, and a small turn's other way is nearly a circle.
_OTHER_WAY_MIN_TURN_RAD = math.pi / 4


def _solve_wound(
    st: _Setup, slots: np.ndarray, off: np.ndarray, iterations: int, progress: ProgressCallback, label: str,
    movable_pops: bool, other_way: frozenset[tuple[int, int]] = frozenset(), beaten_m: float = math.inf,
) -> tuple[np.ndarray, int]:
    """_solve_trajectories with the reference paths of `other_way` (_reference_offsets) taken;
    given up, as a failure, when a solve after the first (which starts from the rough reference)
    needs more slack than `beaten_m` (what the other winding ended at)."""
    sc = st.scenario
    w_count = st.slots
    a = st.n_aux
    total = max(1, iterations)
    progress(Progress(stage="trajectory", step=0, total=total, message=f"{label}building the convex programme for {a} auxiliary UAV(s) over {w_count} slots"))
    # The tracking margin in full, and half the POP margin beyond it: POPs stay strictly feasible.
    track = sc.uavs.tracking_margin_m
    margin = track + 0.5 * (st.d_lo - sc.uavs.min_separation_m - track)
    ks, ko, _ = _keys(st, slots[None], off[None])
    ks, ko = ks[0], ko[0]
    # Copters run up to a second or two ahead of or behind their plan mid-leg, so UAV 1's plan
    # displaced in time is kept in range too (soft, and far below the hard limits' weight: it
    # shapes the paths between the POPs but does not make the programme infeasible).
    shifts = timing_shifts_m(st.u1, ks, sc.uavs.timing_margin_s, sc.time.slot_s)
    accel = sc.uavs.max_accel_mps2
    prob = AuxPathProblem(
        u1_m=st.u1,
        key_slots=ks,
        key_offsets_m=np.moveaxis(ko, 1, 0),
        range_m=sc.uavs.max_range_m - margin,
        # A copter may fly exactly V_max (UAV 1 often does); aim a hair below so solver
        # tolerance never tips a slot over.
        speed_m=st.step * (1 - 1e-6),
        sep_m=sc.uavs.min_separation_m + margin,
        # Same slot model as UAV 1's: slot speeds change by at most a tau, in metres per slot.
        accel_step_m=accel * sc.time.slot_s**2 * (1 - 1e-6) if math.isfinite(accel) else math.inf,
        shifts_m=tuple(shifts),
        timing_weight=TIMING_WEIGHT,
        hull_n=st.keepout.hull_n if st.hull_reachable else None,
        hull_c=st.keepout.hull_c if st.hull_reachable else None,
        soft_keys=np.arange(1, ks.size - 1) if movable_pops else None,
        soft_key_weight=POP_MOVE_WEIGHT,
    )
    pairs = list(itertools.combinations(range(a), 2))
    ref = _clear_reference(st, _reference_offsets(st, ks, ko, other_way), ks)
    solves = 0
    last = None
    last_at: dict[str, tuple[int, int] | None] = {}

    def linearised(p: AuxPathProblem, ref: np.ndarray) -> AuxPathSolution:
        """One solve of `p` with the separation and keep-out lines taken at the offsets `ref`."""
        pair_dirs = np.stack([_unit(ref[:, i] - ref[:, j]) for i, j in pairs], axis=1) if pairs else np.zeros((w_count + 1, 0, 2))
        zone_n = zone_c = None
        if st.keepout.count:
            lines = [st.keepout.linearise(st.u1 + ref[:, n]) for n in range(a)]
            zone_n = np.stack([ln[0] for ln in lines])
            zone_c = np.stack([ln[1] for ln in lines])
        return solve_aux_paths(p, _unit(ref), pair_dirs, pairs, zone_n, zone_c)

    for _ in range(total):
        got = linearised(prob, ref)
        solves += 1
        # An inaccurate answer is fine here: every limit of the result is checked exactly
        # afterwards (check_trajectories).
        if got.status not in CLARABEL_USABLE or not np.all(np.isfinite(got.offsets_m)):
            # A failure of these POPs, as a limit's would be: a repair moves them and poses a
            # new programme (the arducopter preset with 6 sensors stopped on InsufficientProgress
            # in its leg strategy's 12th repair, and the plan with it, the other strategy unasked).
            raise _TrajectoryFailure("solver", f"the convex solve ended with status {got.status}", solves=solves)
        ref = got.offsets_m
        worst = got.worst_slack_m
        prev = None if last is None else max(last.values())
        last, last_at = worst, got.worst_at
        largest = max(worst.values())
        feasible = largest <= 1e-7
        # Re-linearising moves only the separation lines: once the slack has stopped shrinking the
        # POPs themselves are at fault, and the repair, not more solves, has to change them.
        stalled = not feasible and solves >= 3 and prev is not None and largest >= 0.95 * prev
        beaten = not feasible and solves >= 2 and largest > beaten_m
        stalled = stalled or beaten
        progress(
            Progress(
                stage="trajectory",
                step=solves,
                total=total,
                message=f"{label}convex solve {solves}: largest slack {largest:.3g} m"
                + ("" if feasible or (solves < total and not stalled) else "; still beyond a limit"),
                stopped="within every limit" if feasible and solves < total else (
                    ("more slack than the shorter way" if beaten else "slack no longer shrinking") if stalled and solves < total else ""
                ),
            )
        )
        if feasible or stalled:
            break
    assert last is not None
    if 1e-7 < max(last.values()) <= _HAIR_RETRY * st.step and max(last, key=lambda k: last[k]) == "speed":
        # The POPs' time constraints allow exactly V_max, the programme a hair less: a leg the
        # polish left tight, often one slot between adjacent POPs, then needs a few hairs of
        # slack that no POP repair gives back (30 sensors over 2 km ran five leg repairs and a
        # whole-set strategy on 4e-5 m). Solved at V_max itself, the result is held to it by
        # check_trajectories. The acceleration keeps its hair: nothing checks it exactly after.
        exact = replace(prob, speed_m=st.step)
        got = linearised(exact, ref)
        solves += 1
        flown = got.status in CLARABEL_USABLE and np.all(np.isfinite(got.offsets_m)) and max(got.worst_slack_m.values()) <= 1e-7
        if flown:
            ref, last, last_at = got.offsets_m, got.worst_slack_m, got.worst_at
        # A run of its own (one step): the solves before it have ended theirs, with their reason.
        verdict = "within every limit" if flown else "still beyond a limit"
        progress(Progress(stage="trajectory", step=1, total=1, message=f"{label}convex solve {solves}, at V_max itself: {verdict}"))
    if max(last.values()) > 1e-7:
        name = max(last, key=lambda k: last[k])
        at = last_at.get(name)
        # Per-segment families index segment k, which ends at slot k + 1; the others index slots.
        slot = None if at is None else at[1] + (1 if name in ("speed", "no-fly zones") else 0)
        raise _TrajectoryFailure(
            name, f"needs {last[name]:.3g} m of slack after {solves} convex solves", slot, None if at is None else at[0], last[name], solves
        )
    pos = np.concatenate([st.u1[None], st.u1[None] + np.moveaxis(ref, 1, 0)])
    # The key slots are equalities; pin them exactly so POPs are exactly where planned (where
    # they may move, only launch and landing are).
    for j, k in enumerate(ks):
        if not movable_pops or j in (0, ks.size - 1):
            pos[1:, k] = st.u1[k] + ko[j]
    return pos, solves


def check_trajectories(scenario: Scenario, positions_m: np.ndarray, *, tol: float = 1e-6) -> list[str]:
    """Every limit at every slot, for trajectories (N, W + 1, 2), UAV 1 first. Returns one line per
    violated limit and UAV (the worst slot), empty when all hold.

    Limits: launch and landing points, speed <= V_max in every slot, range to UAV 1 <= R_max and
    separation >= min_separation_m at every slot boundary w = 0..W, energy <= E_max."""
    u = scenario.uavs
    pos = np.asarray(positions_m, dtype=float)
    out: list[str] = []
    w = scenario.time.slots
    if pos.shape != (u.count, w + 1, 2) or not np.all(np.isfinite(pos)):
        return [f"shape: positions are {pos.shape}, expected ({u.count}, {w + 1}, 2) and finite"]
    for name, want, at in (("launch", scenario.launch_points_m(), 0), ("landing", scenario.landing_points_m(), -1)):
        err = np.linalg.norm(pos[:, at] - want, axis=1)
        for n in np.flatnonzero(err > tol):
            out.append(f"{name}: UAV {n + 1} is {err[n]:.3g} m from its {name} point")
    speed = slot_speeds_mps(pos, scenario.time.slot_s)
    for n in range(u.count):
        k = int(np.argmax(speed[n]))
        if speed[n, k] > u.max_speed_mps + tol:
            out.append(f"speed: UAV {n + 1} flies {speed[n, k]:.6g} m/s in slot {k + 1} > V_max {u.max_speed_mps:g} m/s")
    rng = np.linalg.norm(pos[1:] - pos[0], axis=-1)
    for n in range(1, u.count):
        k = int(np.argmax(rng[n - 1]))
        if rng[n - 1, k] > u.max_range_m + tol:
            out.append(f"range: UAV {n + 1} is {rng[n - 1, k]:.6g} m from UAV 1 at w = {k} > R_max {u.max_range_m:g} m")
    for i, j in itertools.combinations(range(u.count), 2):
        d = np.linalg.norm(pos[i] - pos[j], axis=-1)
        k = int(np.argmin(d))
        if d[k] < u.min_separation_m - tol:
            out.append(f"separation: UAVs {i + 1} and {j + 1} are {d[k]:.6g} m apart at w = {k} < {u.min_separation_m:g} m")
    energy = trajectory_energy_j(pos, scenario.time.slot_s, scenario.propulsion)
    for n in np.flatnonzero(energy > u.energy_budget_j + tol):
        out.append(f"energy: UAV {n + 1} needs {energy[n]:.6g} J > E_max {u.energy_budget_j:g} J")
    ko = keepout(scenario)
    for n in range(u.count):
        for owner, clear, k in ko.violations(pos[n], tol_m=max(tol, 1e-4)):
            out.append(f"no-fly zones: UAV {n + 1}'s segment {k + 1} comes {clear:.3g} m from {owner if owner.startswith('the ') else repr(owner)}")
    return out


# --- the large-budget reference --------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ReferenceResult:
    """The large-budget optimum of the same problem (same candidates, penalties, detour allowance).

    lower_bound_m2: the best any configuration can reach, from exhaustive per-(sensor, slot)
    searches that ignore the coupling between sensors; mean_crlb_m2: the best coupled-feasible
    configuration found by branch and bound over slot combinations in order of that bound.
    certified: the search stopped because no untried combination's bound beats mean_crlb_m2."""

    mean_crlb_m2: float
    lower_bound_m2: float
    uncoupled_mean_crlb_m2: float
    certified: bool
    combinations: int
    crlb_m2: np.ndarray  # (M,)
    slots: np.ndarray  # (M,)
    offsets_m: np.ndarray  # (M, A, 2)


def reference_positioning(
    scenario: Scenario,
    uav1_positions_m: np.ndarray,
    *,
    options: PositioningOptions = PositioningOptions(),
    popsize: int = 30,
    maxiter: int = 300,
    max_combinations: int = 200,
) -> ReferenceResult:
    """Independent of the PSO: for every sensor and every distinct candidate position of UAV 1,
    scipy's differential_evolution over the auxiliary (distance, angle) pairs (separation as a
    penalty) and an SLSQP epigraph polish: a table of per-(sensor, slot) optima. Then branch
    and bound over slot combinations, cheapest bound first: the table's offsets with labels
    aligned, polished with the coupling (time between POPs, distinct slots) in place."""
    import heapq

    u1 = np.asarray(uav1_positions_m, dtype=float)
    st = _make_setup(scenario, u1, options, options.detour)
    a = st.n_aux
    lb = np.full(st.cand_pad.shape, np.inf)
    tab_off = np.zeros(st.cand_pad.shape + (a, 2))
    seeds = np.random.SeedSequence(scenario.optimiser.seed + 7919).spawn(st.n_sensor)
    for m in range(st.n_sensor):
        cands = st.cand[m]
        key = np.round(u1[cands], 6)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        rng = np.random.default_rng(seeds[m])
        solved: dict[int, tuple[float, np.ndarray]] = {}
        for u in range(first.size):
            base = u1[cands[first[u]]]
            sx, sy = st.sx[m : m + 1], st.sy[m : m + 1]

            def f(z: np.ndarray, base: np.ndarray = base, sx: np.ndarray = sx, sy: np.ndarray = sy) -> np.ndarray:
                zz = z.T.reshape(-1, a, 2)  # (P, A, [d, theta])
                ox = zz[..., 0] * np.cos(zz[..., 1])
                oy = zz[..., 0] * np.sin(zz[..., 1])
                ux = np.concatenate([np.full((1, zz.shape[0], 1), base[0]), (base[0] + ox).T[..., None]])
                uy = np.concatenate([np.full((1, zz.shape[0], 1), base[1]), (base[1] + oy).T[..., None]])
                c = _worst_crlb(ux, uy, sx, sy, st.h2[m : m + 1], st.sigma)[:, 0]
                for i, j in itertools.combinations(range(a), 2):
                    c = c + st.penalty * np.maximum(0.0, st.sep - np.hypot(ox[:, i] - ox[:, j], oy[:, i] - oy[:, j]))
                return c

            res = optimize.differential_evolution(
                f,
                [(st.d_lo, st.d_hi), (-math.pi, math.pi)] * a,
                popsize=popsize,
                maxiter=maxiter,
                tol=1e-10,
                polish=False,
                vectorized=True,
                updating="deferred",
                rng=rng,
            )
            z = res.x.reshape(a, 2)
            o = np.stack([z[:, 0] * np.cos(z[:, 1]), z[:, 0] * np.sin(z[:, 1])], axis=-1)
            s_full = np.full(st.n_sensor, cands[first[u]])
            o_pol = _polish_offsets(st, s_full, np.repeat(o[None], st.n_sensor, 0), 0.0, sensors=np.array([m]), coupled=False)[m]
            c = float(_pop_crlb(st, s_full[None], np.repeat(o_pol[None], st.n_sensor, 0)[None])[0, m])
            solved[u] = (c, o_pol)
        for j in range(cands.size):
            lb[m, j], tab_off[m, j] = solved[int(inverse[j])]

    # Branch and bound over slot combinations, in increasing order of the sum of bounds.
    order = np.argsort(lb, axis=1)
    srt = np.take_along_axis(lb, order, axis=1)
    start = (0,) * st.n_sensor
    heap = [(float(srt[:, 0].sum()), start)]
    seen = {start}
    best = (np.inf, None, None)
    combos = 0
    bound = float(srt[:, 0].mean())
    certified = False
    while heap:
        total, idx = heapq.heappop(heap)
        bound = total / st.n_sensor
        if bound >= best[0] * (1 - 1e-9):
            certified = True
            break
        if combos >= max_combinations:
            break
        combos += 1
        jj = order[np.arange(st.n_sensor), list(idx)]
        slots = st.cand_pad[np.arange(st.n_sensor), jj]
        off = tab_off[np.arange(st.n_sensor), jj]
        if np.unique(slots).size == st.n_sensor:
            off = _align_labels(st, slots, off, st.detour)
            c, p = _cost_parts(st, slots[None], off[None], st.detour)
            if p[0] > 0:
                off = _polish_offsets(st, slots, off, st.detour)
                c, p = _cost_parts(st, slots[None], off[None], st.detour)
            if p[0] == 0 and c[0] < best[0]:
                best = (float(c[0]), slots, off)
        for m in range(st.n_sensor):
            if idx[m] + 1 < st.n_cand[m]:
                nxt = idx[:m] + (idx[m] + 1,) + idx[m + 1 :]
                if nxt not in seen:
                    seen.add(nxt)
                    heapq.heappush(heap, (float(sum(srt[k, nxt[k]] for k in range(st.n_sensor))), nxt))
    if not heap and not certified and best[1] is not None:
        certified, bound = True, best[0]
    if best[1] is None:
        raise InfeasibleError("positioning reference: no coupled-feasible slot combination found within the budget")
    _, slots, off = best
    return ReferenceResult(
        mean_crlb_m2=best[0],
        lower_bound_m2=min(bound, best[0]),
        uncoupled_mean_crlb_m2=float(srt[:, 0].mean()),
        certified=certified,
        combinations=combos,
        crlb_m2=_pop_crlb(st, slots[None], off[None])[0],
        slots=slots,
        offsets_m=off,
    )


# --- entry point ----------------------------------------------------------------------------


def _configure(
    st: _Setup, slots: np.ndarray, off: np.ndarray, opts: PositioningOptions, detour: float, table: _Table | None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """From the PSO's best: polish; also start from every sensor's best slot of the table; keep
    the better; slot search; final polish. Returns slots, offsets and what was done."""
    notes: list[str] = []
    if not opts.polish:
        return slots, off, notes
    off = _polish_offsets(st, slots, off, detour)
    if table is None or not opts.slot_search:
        return slots, off, notes
    c0, p0 = _cost_parts(st, slots[None], off[None], detour)
    chain = _chain_dp(st, table, detour)
    if chain is not None:
        s_t, o_t = chain
        o_t = _polish_offsets(st, s_t, o_t, detour)
        c1, p1 = _cost_parts(st, s_t[None], o_t[None], detour)
        if c1[0] + p1[0] < c0[0] + p0[0]:
            gain = 1 - (c1[0] + p1[0]) / (c0[0] + p0[0])
            slots, off = s_t, o_t
            notes.append(f"the time-chain search over the candidate table beat the PSO's particle by {100 * gain:.2f}%")
    slots, off, changes = _slot_search(st, slots, off, detour, table)
    if changes:
        notes.append(f"slot search moved {changes} POP(s) of UAV 1 to another nearby slot")
        off = _polish_offsets(st, slots, off, detour)
    return slots, off, notes


#: The rescue polish asks the time constraints between POPs to hold with this much to spare.
_RESCUE_MARGIN_SLOTS = 1e-4


def _rescued(
    st: _Setup, slots: np.ndarray, off: np.ndarray, detour: float, notes: list[str], *, uniform: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Slots, offsets and their penalty: (slots, off) when feasible, else a polish of every POP
    with the time constraints held with _RESCUE_MARGIN_SLOTS to spare, when that makes it
    feasible. The polish stops within its tolerance of a binding constraint, on either side: a
    20-sensor POP set 1.5e-5 slots short of feasible was thrown away, and the search after it
    failed too. With `uniform`, last, the same offsets at every POP (`_uniform_start`), polished."""
    _, pen = _cost_parts(st, slots[None], off[None], detour)
    if pen[0] == 0:
        return slots, off, 0.0
    o2 = _polish_offsets(st, slots, off, detour, margin_slots=_RESCUE_MARGIN_SLOTS)
    if _cost_parts(st, slots[None], o2[None], detour)[1][0] == 0:
        notes.append(f"a POP set short of the time between POPs ({'; '.join(_violations(st, slots, off, detour))}) polished to feasible")
        return slots, o2, 0.0
    if uniform:
        s3, o3 = _uniform_start(st, slots, detour)
        o3 = _polish_offsets(st, s3, o3, detour, margin_slots=_RESCUE_MARGIN_SLOTS)
        if _cost_parts(st, s3[None], o3[None], detour)[1][0] == 0:
            notes.append("no searched POP set was feasible; the same offsets at every POP, polished, were")
            return s3, o3, 0.0
    return slots, off, float(pen[0])


def _uniform_start(st: _Setup, slots: np.ndarray, detour: float) -> tuple[np.ndarray, np.ndarray]:
    """Distinct POP slots (each sensor's own, else its nearest free candidate, else the nearest
    free slot) and one set of offsets for every POP: the auxiliaries then change nothing relative
    to UAV 1 between POPs, which UAV 1's own speed limit makes feasible, whatever the network's
    size. A swarm over 50 sensors' POPs found no feasible set where this one exists. The offsets
    are the cheapest of the auxiliaries evenly spread around UAV 1 at 24 turns and two
    distances, and their launch and landing offsets."""
    out = slots.copy()
    used: set[int] = set()
    inner = np.arange(1, st.slots)
    for m in np.argsort(slots, kind="stable"):
        k = int(out[m])
        if k in used:
            # Dense networks can run out of candidates (30 m of UAV 1's path at 30 m/s is one
            # slot): the free slot nearest in time to the sensor's nearest candidate then.
            k = next((int(c) for c in st.cand[m] if int(c) not in used), -1)
            if k < 0:
                free = inner[~np.isin(inner, list(used))]
                k = int(free[np.argmin(np.abs(free - int(st.cand[m][0])))])
        out[m] = k
        used.add(k)
    a = st.n_aux
    spread = []  # the auxiliaries evenly round UAV 1
    for d in (0.5 * (st.d_lo + st.d_hi), st.d_lo + 0.98 * (st.d_hi - st.d_lo)):
        for th in np.linspace(-math.pi, math.pi, 24, endpoint=False):
            ang = th + 2 * math.pi * np.arange(a) / a
            spread.append(np.stack([d * np.cos(ang), d * np.sin(ang)], axis=-1))
    shapes = [*spread, st.launch_off, st.land_off]
    offs = np.stack([np.broadcast_to(sh, (st.n_sensor, a, 2)) for sh in shapes])  # (P, M, A, 2)
    if st.n_sensor >= BEND_MIN_SENSORS:
        # Counting UAV 1's turns, the legs from the launch and to the landing can be short of time
        # for every spread shape (50 sensors over 400 slots: the landing leg 0.76 slots short),
        # which left only the launch shape, in line with UAV 1. The first and last few POPs in
        # time then keep the launch and landing offsets, and the change is made between POPs.
        rank = np.argsort(np.argsort(out, kind="stable"))
        ends = [(j1, j2) for j1 in range(3) for j2 in range(st.n_sensor - 4, st.n_sensor + 1) if (j1, j2) != (0, st.n_sensor)]
        mixed = [
            np.where((rank < j1)[:, None, None], st.launch_off, np.where((rank >= j2)[:, None, None], st.land_off, sh))
            for sh in spread
            for j1, j2 in ends
        ]
        offs = np.concatenate([offs, np.stack(mixed)])
    c, p = _cost_parts(st, np.repeat(out[None], len(offs), axis=0), offs, detour)
    # Feasible first: a shape in line with UAV 1 has a CRLB (up to 1e9 m^2) that outweighs any
    # penalty, and would win over a feasible one.
    return out, offs[int(np.lexsort((c + p, p > 0))[0])].copy()


@dataclass(frozen=True, kw_only=True)
class _Flown:
    """What one repair strategy ended with: trajectories within every limit through its POPs."""

    positions: np.ndarray  # (N, W + 1, 2)
    slots: np.ndarray
    off: np.ndarray
    detour: float
    repairs: tuple[str, ...]
    solves: int
    leg_repairs: int  # how many of the repairs were of single legs


class _Unflyable(InfeasibleError):
    """A strategy found no trajectories; says whether it tried any single-leg repair (if not,
    the whole-set strategy would only repeat it)."""

    def __init__(self, message: str, leg_repairs: int) -> None:
        super().__init__(message)
        self.leg_repairs = leg_repairs

    def __reduce__(self) -> tuple[type, tuple[str, int]]:  # it comes back from the strategy run beside
        return type(self), (str(self), self.leg_repairs)


def _fly_through(
    scenario: Scenario,
    st: _Setup,
    slots: np.ndarray,
    off: np.ndarray,
    options: PositioningOptions,
    table: _Table | None,
    aux_speed_mps: float,
    max_leg_repairs: int,
    progress: ProgressCallback,
    prefix: str = "",
    on_failure: Callable[[], None] | None = None,
    nearest: list[_Flown] | None = None,
) -> _Flown:
    """Trajectories through the POPs (slots, off), repaired until check_trajectories passes:
    first single legs (at most max_leg_repairs), then the detour allowance of every leg with the
    POPs re-optimised, last the auxiliaries' speed headroom. Raises InfeasibleError.

    With a `nearest` list, the first trajectory short of speed or acceleration is first flown
    with the POPs free to move (_movable_pops): returned at once when that costs at most
    MOVABLE_KEEP of the mean CRLB, else put in `nearest` for the caller to weigh against what
    the repairs end at (_nearer).

    on_failure is called once, at the first trajectory that fails and before any repair: up to
    there every strategy does the same, and from there on this run touches set-ups of its own
    only (each repair replaces st, and a replace does not carry the memo)."""
    detour = st.detour
    w = scenario.time.slots
    solves = 0
    positions = None
    checked = scenario
    last_attempt = options.max_repairs
    leg_repairs = 0
    repairs: list[str] = []

    def repair(why: str) -> None:
        """Record a repair, and say it: the next search or polish can take minutes."""
        repairs.append(why)
        progress(Progress(stage="trajectory", step=1, total=1, message=f"{prefix}repair: {why}"))

    for attempt in range(options.max_repairs + 2 + max_leg_repairs):
        if attempt > last_attempt:
            break
        # In a large network the uniform start comes before a new search: a swarm over 50 sensors'
        # POPs (250 dimensions) never reached a feasible set, and polishing its best took a minute.
        slots, off, pen = _rescued(st, slots, off, detour, repairs, uniform=st.n_sensor >= LOCAL_POLISH_MIN_SENSORS)
        if pen > 0:
            # No feasible POP set under this detour allowance yet: search again, penalties in charge.
            st = replace(st, detour=detour)
            gbest2, gcost2, _ = _run_pso(st, options, scenario.optimiser.seed + 1 + attempt, progress, stage="pso-repair")
            r2 = int(np.argmin(gcost2))
            s2, o2 = _decode(st, gbest2[r2 : r2 + 1])
            slots, off, _ = _configure(st, s2[0], o2[0], options, detour, table)
            repair(f"POPs re-optimised with detour allowance {detour:g}")
            slots, off, pen = _rescued(st, slots, off, detour, repairs, uniform=True)
            if pen > 0:
                raise _Unflyable("positioning: no POP set found within " + "; ".join(_violations(st, slots, off, detour)), leg_repairs)
        off = _align_labels(st, slots, off, detour)
        label = prefix + (f"repair {attempt}: " if attempt else "")
        try:
            positions, k = _memo_trajectories(st, slots, off, options.trajectory_iterations, progress, label)
            solves += k
        except _TrajectoryFailure as exc:
            solves += exc.solves
            if nearest is not None and attempt == 0 and exc.constraint in ("speed", "acceleration"):
                moved = _movable_pops(checked, st, slots, off, options, progress, label, exc)
                if moved is not None:
                    solves += moved.solves
                    repair(moved.why if moved.keep else f"{moved.why}, more than {MOVABLE_KEEP:.0%} above: the repairs run to compare")
                    near = _Flown(positions=moved.positions, slots=slots, off=moved.off, detour=detour,
                                  repairs=tuple(repairs), solves=solves, leg_repairs=0)
                    if moved.keep:
                        return near
                    nearest.append(near)
            if on_failure is not None:
                on_failure()
                on_failure = None
            # Last: an auxiliary faster than the planning speed leaves the hold warp less to win
            # the holds back with (it cost the arducopter preset its holds as a first resort).
            if attempt == last_attempt and exc.constraint == "speed" and aux_speed_mps * scenario.time.slot_s > st.step * (1 + 1e-9):
                last_attempt += 1
                repair(f"trajectory needed slack ({exc}); auxiliaries allowed {aux_speed_mps:.3g} m/s")
                st = replace(st, step=aux_speed_mps * scenario.time.slot_s)
                checked = scenario.with_values(uavs={"max_speed_mps": aux_speed_mps})
                continue
            if attempt == last_attempt:
                broke = "could not be solved" if exc.constraint == "solver" else f"break {exc.constraint}"
                raise _Unflyable(f"positioning: auxiliary trajectories {broke} ({exc.detail})", leg_repairs) from None
            if exc.slot is not None and exc.constraint in ("speed", "acceleration") and leg_repairs < max_leg_repairs:
                # The slack was needed on one leg: allow that leg more and move only the two POPs
                # at its ends; the other POPs keep what the search found for them. When that
                # moves nothing, every leg gets the larger allowance as before.
                ks = _keys(st, slots[None], off[None])[0][0]
                slot = int(np.clip(exc.slot, 1, w))  # the launch slot's acceleration is the first leg's
                i = _leg_of(ks, slot)
                st_leg = replace(st, bend_at=np.append(st.bend_at, float(slot)))
                turn = float(_bend_m(st_leg, ks[i], ks[i + 1]))
                if exc.constraint == "speed" and turn > float(_bend_m(st, ks[i], ks[i + 1])) + _BEND_COUNTED_M:
                    # First the turn the chord model left out: an auxiliary at given offsets at
                    # both ends follows UAV 1 round it (m10w400: 58 m of turn on a leg 10 m from
                    # V_max by the chord), which a larger beta stands for only by the offset change.
                    room = f"counts UAV 1's turn ({turn:.3g} m)"
                else:
                    st_leg, leg = _bump_leg(st, slot, ks, detour)
                    room = f"allowed detour {leg:g}"
                order = np.argsort(slots, kind="stable")
                ends = order[max(0, i - 1) : i + 1]  # the POPs at the leg's ends (none for launch and landing)
                off_local = _polish_offsets(st_leg, slots, off, detour, sensors=ends) if ends.size else off
                if not np.array_equal(off_local, off):
                    st = st_leg
                    leg_repairs += 1
                    last_attempt += 1  # a leg's repair is cheap and leaves the rest alone: it does not use up a repair
                    if _cost_parts(st, slots[None], off_local[None], detour)[1][0] == 0:
                        repair(f"trajectory needed slack ({exc}); the leg through slot {slot} {room}, its POPs polished")
                        off = off_local
                    else:
                        repair(f"trajectory needed slack ({exc}); the leg through slot {slot} {room}, POPs re-optimised")
                        slots, off, _ = _configure(st, slots, off, options, detour, table)
                    continue
            detour = 2 * detour + 0.25
            failed = f"trajectory solve failed ({exc.detail})" if exc.constraint == "solver" else f"trajectory needed slack ({exc})"
            repair(f"{failed}; detour allowance raised to {detour:g}")
            st = replace(st, detour=detour)
            slots, off, _ = _configure(st, slots, off, options, detour, table)
            continue
        bad = check_trajectories(checked, positions)
        if not bad:
            break
        if on_failure is not None:
            on_failure()
            on_failure = None
        if any(b.startswith("energy") for b in bad) or attempt == last_attempt:
            raise _Unflyable("positioning: " + "; ".join(bad[:4]), leg_repairs)
        detour = 2 * detour + 0.25
        repair(f"verification failed ({bad[0]}); detour allowance raised to {detour:g}")
        st = replace(st, detour=detour)
        slots, off, _ = _configure(st, slots, off, options, detour, table)
        positions = None
    assert positions is not None
    return _Flown(positions=positions, slots=slots, off=off, detour=detour, repairs=tuple(repairs), solves=solves, leg_repairs=leg_repairs)


def _mean_crlb_m2(st: _Setup, flown: _Flown) -> float:
    """The search's mean CRLB (m^2) of flown's POPs: what the strategies are weighed by."""
    return float(_pop_crlb(st, flown.slots[None], flown.off[None]).mean())


def _nearer(st: _Setup, flown: _Flown | None, failure: _Unflyable | None, near: _Flown, progress: ProgressCallback) -> _Flown:
    """The trajectories nearest the first POPs (`near`) in place of the repairs' (`flown`, None
    when they failed with `failure`) when those failed or end at a higher mean CRLB, with the
    reason among its repairs and said; else `flown`."""
    if flown is None:
        assert failure is not None
        kept = replace(near, leg_repairs=failure.leg_repairs)
        why = f"kept the trajectories nearest the first POPs: the repairs failed ({failure})"
    else:
        ours, theirs = _mean_crlb_m2(st, near), _mean_crlb_m2(st, flown)
        if ours >= theirs:
            return flown
        kept = replace(near, leg_repairs=flown.leg_repairs, solves=flown.solves)
        why = f"kept the trajectories nearest the first POPs: mean CRLB {ours:.4g} m^2 against the repairs' {theirs:.4g} m^2"
    progress(Progress(stage="trajectory", step=1, total=1, message=f"repair: {why}"))
    return replace(kept, repairs=kept.repairs + (why,))


#: The trajectories nearest POPs no trajectory flies exactly are kept at once, without the
#: repairs, when their mean CRLB is at most this much (relative) above the POPs': a repair
#: raises allowances and searches again, and on the arducopter preset ended 15 times above them.
MOVABLE_KEEP = 0.02


@dataclass(frozen=True)
class _Moved:
    positions: np.ndarray  # (N, W + 1, 2), within every limit
    off: np.ndarray  # (M, A, 2): the POPs where the trajectories pass them
    solves: int
    keep: bool  # within MOVABLE_KEEP of the POPs' mean CRLB
    why: str


def _movable_pops(
    checked: Scenario, st: _Setup, slots: np.ndarray, off: np.ndarray, options: PositioningOptions,
    progress: ProgressCallback, label: str, exc: _TrajectoryFailure,
) -> _Moved | None:
    """The flyable trajectories nearest the POPs (slots, off) that no trajectory flies exactly
    through: the same programme with every POP free to move at POP_MOVE_WEIGHT per metre, the
    POP slots unchanged. None when these too need slack or break a limit."""
    try:
        positions, k = _solve_trajectories(
            st, slots, off, options.trajectory_iterations, progress, label + "POPs movable: ", movable_pops=True
        )
    except _TrajectoryFailure:
        return None
    if check_trajectories(checked, positions):
        return None
    new_off = np.moveaxis(positions[1:, slots] - st.u1[slots][None], 0, 1)
    moved = float(np.linalg.norm(new_off - off, axis=-1).max())
    before = float(_pop_crlb(st, slots[None], off[None]).mean())
    after = float(_pop_crlb(st, slots[None], new_off[None]).mean())
    why = f"trajectory needed slack ({exc}); POPs moved at most {moved:.3g} m onto flyable trajectories, mean CRLB {before:.4g} -> {after:.4g} m^2"
    return _Moved(positions=positions, off=new_off, solves=k, keep=after <= before * (1 + MOVABLE_KEEP), why=why)


#: Sensors from which the whole-set repair strategy runs only when the leg strategy failed, not
#: beside it to pick the better: each of its repairs raises the detour allowance of every leg and
#: re-optimises every POP, 20-25 s at 50 sensors, and with short legs a raise for all makes the
#: POP set infeasible again. 50 sensors over 600 slots with four auxiliaries: the leg strategy
#: planned in 3 s of repairs; the whole-set one beside it failed after 70 s.
WHOLE_SET_FALLBACK_MIN_SENSORS = 40


def solve_positioning(
    scenario: Scenario,
    uav1_positions_m: np.ndarray,
    *,
    progress: ProgressCallback = no_progress,
    options: PositioningOptions = PositioningOptions(),
) -> PositioningResult:
    """Sub-problem 2: POPs and every auxiliary UAV's trajectory for UAV 1's trajectory
    uav1_positions_m (W + 1, 2). Raises InfeasibleError naming the constraint when no plan
    within every limit is found. The speed limit is the scenario's planning speed
    (Scenario.for_planning)."""
    # The auxiliaries' last resort when no POP set lets them keep to the planning speed: part of
    # the headroom above it (the hold warp's cap, the vehicle profile's share of uavs.max_speed_mps)
    # is theirs. UAV 1 never gets it: its plan is fixed by now.
    aux_speed_mps = 0.5 * (scenario.planning_speed_mps + scenario.vehicle.plan_speed_share * scenario.uavs.max_speed_mps)
    scenario = scenario.for_planning()
    u1 = np.asarray(uav1_positions_m, dtype=float)
    w = scenario.time.slots
    if u1.shape != (w + 1, 2) or not np.all(np.isfinite(u1)):
        raise InfeasibleError(f"positioning: UAV 1 trajectory has shape {u1.shape}, expected ({w + 1}, 2) and finite")
    n = scenario.uavs.count
    if n < 3:
        raise InfeasibleError(f"positioning: 2D TDoA needs at least 3 UAVs, uavs.count = {n}")
    # UAV 1's trajectory is given: if it breaks a limit itself, no auxiliary plan can fix that.
    speed1 = slot_speeds_mps(u1, scenario.time.slot_s)
    if speed1.max() > scenario.uavs.max_speed_mps + 1e-6:
        k = int(np.argmax(speed1))
        raise InfeasibleError(
            f"positioning: UAV 1 flies {speed1[k]:.6g} m/s in slot {k + 1} > V_max {scenario.uavs.max_speed_mps:g} m/s"
        )
    e1 = float(trajectory_energy_j(u1, scenario.time.slot_s, scenario.propulsion))
    if e1 > scenario.uavs.energy_budget_j:
        raise InfeasibleError(f"positioning: UAV 1's trajectory needs energy {e1:.6g} J > E_max {scenario.uavs.energy_budget_j:g} J")
    detour = options.detour
    st = _make_setup(scenario, u1, options, detour)
    repairs: list[str] = []

    # The candidate table does not depend on the swarm: it is made beside it, started once the
    # swarm's reports have watched the cores long enough to tell that one is free, tried again
    # until half the swarm's iterations are done (the table takes a third of the swarm's time on
    # the paper scenario, whose plot process may still be loading matplotlib at the swarm's
    # start; a wait before the swarm for the watching was a twentieth of the whole plan).
    want_table = options.polish and options.slot_search
    table_run = None
    probe = Probe() if want_table and options.beside else None

    def make_table(_: ProgressCallback = no_progress) -> _Table:
        return _candidate_table(st, options, scenario.optimiser.seed + 1)

    def swarm_progress(p: Progress) -> None:
        nonlocal table_run, probe
        progress(p)
        if probe is not None and p.step >= p.total // 2:
            probe = None  # too late to gain: the swarm would be waiting for it
        if probe is not None and probe.watched_s() >= WINDOW_S:
            table_run = Beside.start(make_table, probe)
            probe = Probe() if table_run is None else None

    try:
        gbest, gcost, history = _run_pso(st, options, scenario.optimiser.seed, swarm_progress)
        best_r = int(np.argmin(gcost))
        slots, off = _decode(st, gbest[best_r : best_r + 1])
        slots, off = slots[0], off[0]
        pso_crlb, pso_pen = _cost_parts(st, slots[None], off[None], detour)
        progress(Progress(stage="polish", step=0, total=1, message=f"PSO mean CRLB {pso_crlb[0]:.4g} m^2; polishing"))
        if table_run is not None:
            table = table_run.result(progress)
        else:
            table = make_table() if want_table else None
    finally:
        if table_run is not None:
            table_run.cancel()
    slots, off, notes = _configure(st, slots, off, options, detour, table)
    repairs += notes
    pol_crlb, pol_pen = _cost_parts(st, slots[None], off[None], detour)
    progress(Progress(stage="polish", step=1, total=1, message=f"polished mean CRLB {pol_crlb[0]:.4g} m^2"))

    # Which repair strategy ends better is not known beforehand (leg by leg keeps the other POPs
    # but can corner itself; the whole set moves everything): when the first needed repairs, the
    # other runs too and the lower mean CRLB wins.
    def whole_set(prog: ProgressCallback) -> _Flown:
        return _fly_through(scenario, st, slots, off, options, table, aux_speed_mps, 0, prog, prefix="whole-set repairs, ")

    running: list[Beside[_Flown] | None] = []

    def branch() -> None:
        """At the leg strategy's first failure the whole-set one starts beside it, to be kept or
        cancelled below: forked there, it sees st's memo as the leg strategy leaves it for good,
        so it ends as it would have run after the leg strategy."""
        running.append(Beside.start(whole_set) if options.beside and options.max_leg_repairs > 0 else None)

    failure: _Unflyable | None = None
    other: _Flown | None = None
    nearest: list[_Flown] | None = [] if options.movable_pops else None
    try:
        try:
            flown: _Flown | None = _fly_through(
                scenario, st, slots, off, options, table, aux_speed_mps, options.max_leg_repairs, progress, on_failure=branch,
                nearest=nearest,
            )
        except _Unflyable as exc:
            flown, failure = None, exc
        if nearest:
            flown = _nearer(st, flown, failure, nearest[0], progress)
        legs_used = flown.leg_repairs if flown is not None else failure.leg_repairs if failure is not None else 0
        # Without a single-leg repair the whole-set strategy would repeat the same run. In a dense
        # network it runs only when the leg strategy failed (WHOLE_SET_FALLBACK_MIN_SENSORS).
        if legs_used and (flown is None or st.n_sensor < WHOLE_SET_FALLBACK_MIN_SENSORS):
            run = running.pop() if running else None
            try:
                other = run.result(progress) if run is not None else whole_set(progress)
            except _Unflyable:
                other = None
            if other is not None and (flown is None or _mean_crlb_m2(st, other) < _mean_crlb_m2(st, flown)):
                flown, other = other, flown
    finally:
        for run in running:
            if run is not None:
                run.cancel()
    if flown is None:
        assert failure is not None
        raise InfeasibleError(str(failure))
    best = _positioning_result(scenario, st, u1, flown, options, repairs, gcost, history, best_r, float(pso_crlb[0]), float(pol_crlb[0]), progress)
    if other is None:
        return best
    return replace(best, alternative=_positioning_result(scenario, st, u1, other, replace(options, reference=False), repairs, gcost, history, best_r, float(pso_crlb[0]), float(pol_crlb[0]), progress))


def _positioning_result(
    scenario: Scenario,
    st: _Setup,
    u1: np.ndarray,
    flown: _Flown,
    options: PositioningOptions,
    notes: list[str],
    gcost: np.ndarray,
    history: np.ndarray,
    best_r: int,
    pso_crlb_m2: float,
    polished_crlb_m2: float,
    progress: ProgressCallback,
) -> PositioningResult:
    """The result of sub-problem 2 for the trajectories `flown`: POPs, exact CRLB, energy, speeds
    and how they were found (`notes` are the search's, before the repairs)."""
    positions, slots, detour, solves = flown.positions, flown.slots, flown.detour, flown.solves
    repairs = list(notes) + list(flown.repairs)

    pop_pos = positions[:, slots]  # (N, M, 2)
    sensors = scenario.sensor_positions_m()
    h_diff = scenario.uavs.altitude_m - scenario.sensor_heights_m()
    common = dict(range_noise_std_m=scenario.positioning.range_noise_std_m)
    samples = circle_samples_m(sensors, scenario.sensor_radii_m(), options.rings, options.per_ring)
    from mission.models import tdoa_crlb_m2

    per_sample = tdoa_crlb_m2(np.moveaxis(pop_pos, 0, 1)[:, None], samples, height_diff_m=h_diff[:, None, None], **common)  # (M, S)
    crlb = worst_case_crlb_m2(
        np.moveaxis(pop_pos, 0, 1), sensors, radius_m=scenario.sensor_radii_m(), rings=options.rings, per_ring=options.per_ring,
        height_diff_m=h_diff[:, None, None], **common
    )
    worst_pt = samples[np.arange(sensors.shape[0]), np.argmax(per_sample, axis=1)]
    energy = trajectory_energy_j(positions, scenario.time.slot_s, scenario.propulsion)
    speeds = slot_speeds_mps(positions, scenario.time.slot_s)
    pops = tuple(
        Pop(slot=int(slots[m]), t_s=float(slots[m] * scenario.time.slot_s), positions_m=pop_pos[:, m].copy())
        for m in range(sensors.shape[0])
    )
    mean_crlb = float(np.mean(crlb))
    ref_mean = ref_ratio = ref_feasible = None
    if options.reference:
        progress(Progress(stage="reference", step=0, total=1, message="large-budget reference (slow)"))
        ref = reference_positioning(scenario, u1, options=options)
        ref_mean, ref_ratio, ref_feasible = ref.mean_crlb_m2, mean_crlb / ref.mean_crlb_m2, ref.certified
        progress(Progress(stage="reference", step=1, total=1, message=f"reference mean CRLB {ref_mean:.4g} m^2"))
    e_max = scenario.uavs.energy_budget_j
    diag = PositioningDiagnostics(
        pso_history_cost=history,
        pso_restart_cost=gcost,
        best_restart=best_r,
        pso_mean_crlb_m2=pso_crlb_m2,
        polished_mean_crlb_m2=polished_crlb_m2,
        polish_gain=float(1.0 - polished_crlb_m2 / pso_crlb_m2),
        candidate_slots=st.cand,
        detour=detour,
        repair_actions=tuple(repairs),
        trajectory_solves=solves,
        energy_active=bool(energy.max() >= 0.99 * e_max),
        energy_slack_j=float(e_max - energy.max()),
        reference_mean_crlb_m2=ref_mean,
        reference_ratio=ref_ratio,
        reference_certified=ref_feasible,
    )
    return PositioningResult(
        positions_m=positions,
        pops=pops,
        crlb_m2=crlb,
        mean_crlb_m2=mean_crlb,
        worst_point_m=worst_pt,
        energy_j=energy,
        max_speed_mps=speeds.max(axis=1),
        diagnostics=diag,
    )


__all__ = [
    "PositioningOptions",
    "PositioningDiagnostics",
    "PositioningResult",
    "ReferenceResult",
    "solve_positioning",
    "PREVIOUS_SEARCH",
    "reference_positioning",
    "pop_candidates",
    "check_trajectories",
]
