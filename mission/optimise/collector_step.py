"""UAV 1's SCA step (sP1-4) assembled straight into Clarabel's conic form.

The same programme as `collection.TrajectoryStep`'s cvxpy one, in the same scaled units
(positions / 100 m, velocities / V_max, data in B tau, energy by the hover energy):

    max  lam
    s.t. U[0] = start, U[W] = end
         V[w] = kv (U[w+1] - U[w]),  ||V[w]|| <= t[w] <= 1                   speed
         t[w]^3 <= p[w],  ||t||^2 <= s2                                      the energy's speed terms
         e0 + e_sq s2 + e_cube sum p + e_sig sum sig <= E                    energy
         Kv[w] + 2 sig_l[w] sig[w] + 2 a_ind v_l[w] . V[w] >= r[w] >= sig[w]^-2   (P6a), linearised
         g[m] - sum_w C[m, w] d[m, w] >= weight[m] lam                         data, linearised
         ||U[w+1] - s_m||^2 <= d[m, w]  where C[m, w] > 0
         ||V[w+1] - V[w]|| <= dv, ||V[0]||, ||V[W-1]|| <= dv / 2              acceleration
         hull and keep-out half-planes

and, beside lam, mu sum_m log(g[m] - sum_w C[m, w] d[m, w] - weight[m] lam): a barrier on every
sensor's data row (BARRIER_WEIGHT), through exponential cones.

t, p, s2, r and d are epigraph variables: each appears only where a larger value is worse, so
the feasible set in U is cvxpy's. The data rows are where the two differ in cost: cvxpy writes
C @ ||U||^2 - 2 s . (C @ U) with the dense (M, W) schedule, which puts M x W entries into the
rows and dense columns into Clarabel's factorisation; here each sensor's row holds only the
slots its schedule gives it (about M + W in all, for the LP's basic schedules), with the rate's
slope outside the cone, and ||U - s||^2 needs no cancellation of two large squares.

Why not cvxpy above the DPP sizes: at 30 sensors over 400 slots the canonicalisation of a
rebuilt step took 0.09 s and Clarabel 0.22 s on the dense rows, every SCA step."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mission.optimise.conic import CLARABEL_USABLE, ConicRows, Variables


#: Clarabel's largest step along its search direction, a fraction of the way to the cone's edge:
#: its default first, then a more cautious one. 100 sensors over 400 slots stopped on
#: InsufficientProgress at an iterate 12 % off the optimum with the default 0.99 (so did cvxpy's
#: formulation of the same step); at 0.95 it solved in 51 iterations.
RETRY_STEP_FRACTIONS = (0.99, 0.95)

#: Weight of the barrier on the data rows' surplus, relative to the rows' size (mean |g|) over the
#: sensors. The max-min step has a face of optima: lam is set by the sensors at the bottom, and
#: an exact solve leaves every other row at no surplus, or any; BCD then stopped where neither
#: block moved the other (20 sensors over 400 slots, seed 4: 4 iterations, 165.8 Mbit relaxed,
#: where cvxpy's less exact steps kept climbing to 168.3). Kept off the bound, every sensor keeps
#: a margin the next schedule can trade, and the descent climbs: 173.8 Mbit there, and over 19
#: random networks of 5-20 sensors over 400-800 slots the binary min data rose 0.1-4.3 %. BCD
#: stays monotone: a step is kept only when the exact LP's min data does not fall, else it is
#: taken again with lam alone (collection._run_bcd). 3e-2 climbed faster in relaxed data and
#: rounded lower on most of ten of those networks.
BARRIER_WEIGHT = 1e-2


@dataclass(frozen=True, kw_only=True)
class CollectorStepProblem:
    """The step's fixed data, per scenario (scaled units). energy_*: the energy as e0 + e_sq s2 +
    e_cube sum p + e_sig sum sig against the budget; accel_dv: the acceleration limit as a
    change of V per slot (inf: none); hull_n (H, 2), hull_c (H,) in scaled units, or None."""

    slots: int
    start_u: np.ndarray
    end_u: np.ndarray
    kv: float
    a_ind: float
    sensors_u: np.ndarray
    weights: np.ndarray
    energy_const: float
    energy_sq: float
    energy_cube: float
    energy_sig: float
    energy_budget: float
    accel_dv: float
    hull_n: np.ndarray | None = None
    hull_c: np.ndarray | None = None


@dataclass(frozen=True)
class CollectorStepSolution:
    positions_u: np.ndarray  # (W + 1, 2), scaled
    status: str  # Clarabel's
    usable: bool  # solved, or almost (cvxpy's optimal_inaccurate)


def solve_collector_step(
    prob: CollectorStepProblem,
    c: np.ndarray,
    g: np.ndarray,
    sig_l: np.ndarray,
    v_l: np.ndarray,
    kv_w: np.ndarray,
    zone_n: list[np.ndarray] | tuple[np.ndarray, ...] = (),
    zone_c: list[np.ndarray] | tuple[np.ndarray, ...] = (),
    barrier_weight: float = BARRIER_WEIGHT,
) -> CollectorStepSolution:
    """One step at a linearisation: c (M, W) the schedule times the rates' slopes (>= 0); g (M,)
    the linearised data's constant; sig_l, v_l (W, 2), kv_w: the (P6a) tangent; zone_n[k] (W, 2),
    zone_c[k] (W,): separating lines both ends of every segment keep (scaled); barrier_weight: the
    data rows' barrier (BARRIER_WEIGHT; 0: lam alone)."""
    import clarabel

    w, m = prob.slots, len(prob.sensors_u)
    nb = w + 1
    # Variable layout: U (x, y per slot), sig, lam, t, p, s2, r, then d (one per scheduled cell).
    block = (var := Variables()).block
    ux = block(2 * nb)[0::2]
    uy = ux + 1
    sig, (lam,), t, p, (s2,), r = block(w), block(1), block(w), block(w), block(1), block(w)
    seg = np.arange(w)
    kv = prob.kv
    # V[w] = kv (U[w+1] - U[w]) as terms of an affine component, per coordinate.
    def vel(coord: np.ndarray, slots: np.ndarray, scale: float = 1.0) -> list[tuple[np.ndarray, float]]:
        return [(coord[slots + 1], scale * kv), (coord[slots], -scale * kv)]

    rows = ConicRows()
    # The ends.
    ends = np.array([ux[0], uy[0], ux[w], uy[w]])
    rows.add(np.arange(4), ends, np.ones(4), np.concatenate([prob.start_u, prob.end_u]))
    rows.cones.append(clarabel.ZeroConeT(4))
    lin_start = rows.n
    # t <= 1.
    rows.add(seg, t, np.ones(w), np.ones(w))
    # Energy.
    ecols = np.concatenate([[s2], p, sig])
    evals = np.concatenate([[prob.energy_sq], np.full(w, prob.energy_cube), np.full(w, prob.energy_sig)])
    rows.add(np.zeros(ecols.size, int), ecols, evals, [prob.energy_budget - prob.energy_const])
    # (P6a): kv_w + 2 sig_l sig + 2 a_ind v_l . V - r >= 0, as b - A x >= 0.
    ka = 2.0 * prob.a_ind * kv
    rc = np.concatenate([sig, ux[seg + 1], ux[seg], uy[seg + 1], uy[seg], r])
    rv = -np.concatenate([2.0 * sig_l, ka * v_l[:, 0], -ka * v_l[:, 0], ka * v_l[:, 1], -ka * v_l[:, 1], -np.ones(w)])
    rows.add(np.concatenate([seg] * 6), rc, rv, kv_w)
    # Data: g - sum_w c d - weight lam >= 0 (d: the squared distances, below).
    mk, wk = np.nonzero(c > 0.0)
    dq = block(mk.size)
    rows.add(np.concatenate([np.arange(m), mk]), np.concatenate([np.full(m, lam), dq]),
             np.concatenate([np.asarray(prob.weights, float), c[mk, wk]]), g)
    # The barrier's rows: surplus <= g - sum_w c d - weight lam, for the sensors with a weight and
    # a scheduled slot (a row without either has no margin to keep: its log would be unbounded).
    kept = np.flatnonzero((np.asarray(prob.weights, float) > 0) & (np.bincount(mk, minlength=m) > 0)) if barrier_weight > 0 else np.zeros(0, int)
    surplus, log_s = block(kept.size), block(kept.size)
    if kept.size:
        row_of = -np.ones(m, int)
        row_of[kept] = np.arange(kept.size)
        in_kept = row_of[mk] >= 0
        rows.add(np.concatenate([np.arange(kept.size)] * 2 + [row_of[mk[in_kept]]]),
                 np.concatenate([surplus, np.full(kept.size, lam), dq[in_kept]]),
                 np.concatenate([np.ones(kept.size), np.asarray(prob.weights, float)[kept], c[mk[in_kept], wk[in_kept]]]), g[kept])
    # Hull: n . U[w] <= c at the interior slots; keep-out: n . U >= c at both ends of every segment.
    if prob.hull_n is not None and w > 1:
        inner = np.arange(1, w)
        for n_, c_ in zip(prob.hull_n, prob.hull_c):
            rows.add(np.concatenate([inner - 1] * 2), np.concatenate([ux[inner], uy[inner]]),
                     np.concatenate([np.full(w - 1, n_[0]), np.full(w - 1, n_[1])]), np.full(w - 1, c_))
    for zn, zc in zip(zone_n, zone_c):
        for end in (seg, seg + 1):
            rows.add(np.concatenate([seg] * 2), np.concatenate([ux[end], uy[end]]), -np.concatenate([zn[:, 0], zn[:, 1]]), -zc)
    rows.cones.append(clarabel.NonnegativeConeT(rows.n - lin_start))

    soc3 = clarabel.SecondOrderConeT(3)
    zeros3 = np.zeros((w, 3))
    # Speed: (t, V) in SOC.
    rows.triples(w, [[(t, 1.0)], vel(ux, seg), vel(uy, seg)], zeros3, soc3)
    # s2 >= ||t||^2: (s2 + 1, s2 - 1, 2 t) in SOC.
    rows.add(np.concatenate([[0, 1], 2 + seg]), np.concatenate([[s2, s2], t]), -np.concatenate([[1.0, 1.0], np.full(w, 2.0)]),
             np.concatenate([[1.0, -1.0], np.zeros(w)]))
    rows.cones.append(clarabel.SecondOrderConeT(w + 2))
    # Data: d[m, w] >= ||U[w+1] - s_m||^2 at the slots the schedule gives sensor m, as
    # (d + 1, d - 1, 2 (U - s)) in SOC (sum_w c[m, w] d[m, w] is among the linear rows).
    nd = mk.size
    const = np.zeros((nd, 4))
    const[:, 0], const[:, 1] = 1.0, -1.0
    const[:, 2:] = -2.0 * prob.sensors_u[mk]
    base = 4 * np.arange(nd)
    rows.add(np.concatenate([base, base + 1, base + 2, base + 3]), np.concatenate([dq, dq, ux[wk + 1], uy[wk + 1]]),
             -np.concatenate([np.ones(nd), np.ones(nd), np.full(nd, 2.0), np.full(nd, 2.0)]), const.ravel())
    rows.cones += [clarabel.SecondOrderConeT(4)] * nd
    if math.isfinite(prob.accel_dv) and w >= 2:
        dv = prob.accel_dv
        k2 = np.arange(w - 1)
        acc = lambda coord: [*vel(coord, k2 + 1), *vel(coord, k2, -1.0)]  # noqa: E731 (V[w+1] - V[w])
        rows.triples(w - 1, [[], acc(ux), acc(uy)], np.column_stack([np.full(w - 1, dv), np.zeros((w - 1, 2))]), soc3)
        for s_ in (np.array([0]), np.array([w - 1])):
            rows.triples(1, [[], vel(ux, s_), vel(uy, s_)], np.array([[dv / 2, 0.0, 0.0]]), soc3)
    # t^3 <= p: (p, 1, t) in the power cone x^(1/3) y^(2/3) >= |z|. (Towers of rotated second-order
    # cones say the same in fewer iterations, 36 against 47 at 30 sensors over 400 slots, but
    # each iteration is slower with their extra variables: 0.22 s against 0.16.)
    ones = np.column_stack([np.zeros(w), np.ones(w), np.zeros(w)])
    rows.triples(w, [[(p, 1.0)], [], [(t, 1.0)]], ones, clarabel.PowerConeT(1.0 / 3.0))
    # sig^-2 <= r: (sig, r, 1) in x^(2/3) y^(1/3) >= |z|.
    rows.triples(w, [[(sig, 1.0)], [(r, 1.0)], []], np.column_stack([np.zeros((w, 2)), np.ones(w)]), clarabel.PowerConeT(2.0 / 3.0))

    if kept.size:
        # log_s <= log(surplus): (log_s, 1, surplus) in the exponential cone y exp(x / y) <= z.
        rows.triples(kept.size, [[(log_s, 1.0)], [], [(surplus, 1.0)]],
                     np.column_stack([np.zeros(kept.size), np.ones(kept.size), np.zeros(kept.size)]), clarabel.ExponentialConeT())
    n_var = var.n
    a_mat, b = rows.matrix(n_var)
    q = np.zeros(n_var)
    q[lam] = -1.0
    q[log_s] = -barrier_weight * float(np.mean(np.abs(g))) / m
    for step_fraction in RETRY_STEP_FRACTIONS:
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.max_step_fraction = step_fraction
        sol = clarabel.DefaultSolver(sp.csc_matrix((n_var, n_var)), q, a_mat, b, rows.cones, settings).solve()
        status = str(sol.status)
        if status in CLARABEL_USABLE:
            break
    x = np.asarray(sol.x, float)
    return CollectorStepSolution(positions_u=np.column_stack([x[ux], x[uy]]), status=status, usable=status in CLARABEL_USABLE)


__all__ = ["BARRIER_WEIGHT", "CollectorStepProblem", "CollectorStepSolution", "solve_collector_step"]
