"""The auxiliaries' path programme of sub-problem 2, assembled straight into Clarabel's conic form.

One convex programme per linearisation of the separation constraints, over the auxiliaries'
offsets o_n[w] from UAV 1 (A auxiliaries, slots w = 0..W):

    min  sum_n ||o_n[w+1] - 2 o_n[w] + o_n[w-1] + a1[w]||^2 + c (sum of the hard limits' slacks)
         + c_t (sum of the timing margin's slacks)
    s.t. o_n[k] = target at the key slots (launch, POPs, landing)
         ||o_n[w]|| <= r                                          range to UAV 1 (hard)
         ||o_n[w] + shift[w]|| <= r + t_n[w]                       range to UAV 1 displaced in time (soft)
         ||o_n[w] - o_n[w-1] + s1[w]|| <= v + s_n[w]               speed
         ||o_n[w+1] - 2 o_n[w] + o_n[w-1] + a1[w]|| <= dv + g_n[w]  acceleration (and from and to rest)
         e_n[w] . o_n[w] >= sep - p_n[w]                          separation from UAV 1 (linearised)
         e_ij[w] . (o_i - o_j)[w] >= sep - q_ij[w]                 between auxiliaries (linearised)

where s1 and a1 are UAV 1's own steps and second differences, so o + u1 is the auxiliary's path.

Why not cvxpy: the same programme through cvxpy's parametrised (DPP) compilation took 10-25 s
to build for 2 auxiliaries over 250 slots, against milliseconds here; the solves are Clarabel's
either way. Every row is a block of a few numpy index arrays, so the assembly is linear in W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from mission.optimise.conic import ConicRows, Variables

#: Penalty per metre of a hard limit's slack: exact (far above the objective's gradients).
SLACK_WEIGHT = 1e4


@dataclass(frozen=True, kw_only=True)
class AuxPathProblem:
    """The fixed data of the programme; `separation` directions vary per linearisation.

    u1_m: UAV 1's path (W + 1, 2); key_slots (K,) with key_offsets_m (A, K, 2); range_m, speed_m
    (per slot), sep_m: the limits in metres; accel_step_m: dv in metres per slot^2 (inf: no
    acceleration limit); shifts_m: UAV 1's displacements in time, each (W + 1, 2); timing_weight:
    penalty per metre of the timing margin not kept."""

    u1_m: np.ndarray
    key_slots: np.ndarray
    key_offsets_m: np.ndarray
    range_m: float
    speed_m: float
    sep_m: float
    accel_step_m: float
    shifts_m: tuple[np.ndarray, ...]
    timing_weight: float
    hull_n: np.ndarray | None = None  # (H, 2): the site's hull, n . x <= c (mission.optimise.keepout)
    hull_c: np.ndarray | None = None
    # Indices into key_slots whose offsets may move, at soft_key_weight per metre (the POPs when
    # no trajectory through them exactly is flyable; launch and landing stay fixed).
    soft_keys: np.ndarray | None = None
    soft_key_weight: float = 0.0

    @property
    def n_aux(self) -> int:
        return int(self.key_offsets_m.shape[0])

    @property
    def slots(self) -> int:
        return int(self.u1_m.shape[0]) - 1


@dataclass(frozen=True)
class AuxPathSolution:
    """Offsets (W + 1, A, 2) and the largest slack of each hard limit (m)."""

    offsets_m: np.ndarray
    worst_slack_m: dict[str, float]
    status: str
    worst_at: dict[str, tuple[int, int] | None] = field(default_factory=dict)  # (auxiliary, slot) of each family's largest


def solve_aux_paths(
    prob: AuxPathProblem,
    sep_dirs: np.ndarray,
    pair_dirs: np.ndarray,
    pairs: list[tuple[int, int]],
    zone_n: np.ndarray | None = None,
    zone_c: np.ndarray | None = None,
) -> AuxPathSolution:
    """One solve. sep_dirs (W + 1, A, 2): unit directions of the separation from UAV 1;
    pair_dirs (W + 1, P, 2) for the auxiliary pairs `pairs`; zone_n (A, K, W, 2), zone_c (A, K, W):
    each auxiliary's separating lines from the keep-out pieces, per segment: both ends of
    segment w keep n . x >= c (x the auxiliary's position, o + u1)."""
    import clarabel

    w, a = prob.slots, prob.n_aux
    nb = w + 1
    u1 = np.asarray(prob.u1_m, float)
    step1 = np.diff(u1, axis=0)  # (W, 2)
    acc1 = u1[2:] - 2 * u1[1:-1] + u1[:-2] if w >= 2 else np.zeros((0, 2))
    limit_accel = math.isfinite(prob.accel_step_m) and w >= 2
    # Variable layout: every auxiliary's offsets (x, y per slot), then the slacks.
    def ox(n: int, slots: np.ndarray) -> np.ndarray:
        return n * 2 * nb + 2 * np.asarray(slots)

    var = Variables(first=a * 2 * nb)
    block = var.block
    s_speed = [block(w) for _ in range(a)]
    s_sep = [block(nb) for _ in range(a)]
    s_pair = [block(nb) for _ in pairs]
    s_acc = [block(nb) for _ in range(a)] if limit_accel else []
    s_time = [block(nb) for _ in range(a)] if prob.shifts_m else []
    has_zones = zone_n is not None and zone_n.shape[1] > 0
    s_zone = [block(w) for _ in range(a)] if has_zones else []
    s_hull = [block(nb) for _ in range(a)] if prob.hull_n is not None else []
    hard = [*s_speed, *s_sep, *s_pair, *s_acc, *s_zone, *s_hull]

    rows = ConicRows()
    # Key slots: equalities, except the soft ones (below).
    ks_all = np.asarray(prob.key_slots, int)
    soft = np.zeros(ks_all.size, bool)
    if prob.soft_keys is not None:
        soft[np.asarray(prob.soft_keys, int)] = True
    ks = ks_all[~soft]
    s_move = [block(int(soft.sum())) for _ in range(a)] if soft.any() else []
    for n in range(a):
        cols = np.concatenate([ox(n, ks), ox(n, ks) + 1])
        tgt = np.concatenate([prob.key_offsets_m[n, ~soft, 0], prob.key_offsets_m[n, ~soft, 1]])
        rows.add(np.arange(cols.size), cols, np.ones(cols.size), tgt)
    rows.cones.append(clarabel.ZeroConeT(2 * ks.size * a))
    # Separation (linearised): e . o + slack - sep >= 0, and between pairs.
    all_w = np.arange(nb)
    lin_start = rows.n
    for n in range(a):
        e = sep_dirs[:, n]
        r = np.concatenate([all_w, all_w, all_w])
        c = np.concatenate([ox(n, all_w), ox(n, all_w) + 1, s_sep[n]])
        v = -np.concatenate([e[:, 0], e[:, 1], np.ones(nb)])
        rows.add(r, c, v, np.full(nb, -prob.sep_m))
    for q, (i, j) in enumerate(pairs):
        e = pair_dirs[:, q]
        r = np.concatenate([all_w] * 5)
        c = np.concatenate([ox(i, all_w), ox(i, all_w) + 1, ox(j, all_w), ox(j, all_w) + 1, s_pair[q]])
        v = -np.concatenate([e[:, 0], e[:, 1], -e[:, 0], -e[:, 1], np.ones(nb)])
        rows.add(r, c, v, np.full(nb, -prob.sep_m))
    # The site's hull: n . (o + u1) <= c at every slot (the launch and landing are inside it).
    if prob.hull_n is not None:
        for n in range(a):
            for h in range(len(prob.hull_n)):
                e = prob.hull_n[h]
                r = np.concatenate([all_w, all_w, all_w])
                c = np.concatenate([ox(n, all_w), ox(n, all_w) + 1, s_hull[n]])
                v = np.concatenate([np.full(nb, e[0]), np.full(nb, e[1]), -np.ones(nb)])
                rows.add(r, c, v, prob.hull_c[h] - u1 @ e)
    # No-fly zones (linearised): n . (o + u1) >= c at both ends of every segment.
    if has_zones:
        seg = np.arange(w)
        for n in range(a):
            for k in range(zone_n.shape[1]):
                e, cc = zone_n[n, k], zone_c[n, k]
                for end in (seg, seg + 1):
                    r = np.concatenate([seg, seg, seg])
                    c = np.concatenate([ox(n, end), ox(n, end) + 1, s_zone[n]])
                    v = -np.concatenate([e[:, 0], e[:, 1], np.ones(w)])
                    rows.add(r, c, v, (e * u1[end]).sum(axis=1) - cc)
    # Every slack is non-negative.
    slacks = np.concatenate([*hard, *s_time]) if hard or s_time else np.zeros(0, int)
    rows.add(np.arange(slacks.size), slacks, -np.ones(slacks.size), np.zeros(slacks.size))
    rows.cones.append(clarabel.NonnegativeConeT(rows.n - lin_start))
    for n in range(a):
        if s_move:
            # ||o_n[k] - target|| <= move: the distance a soft key moved.
            k = ks_all[soft]
            rows.soc(k.size, [(s_move[n], 1.0)], [(ox(n, k), ox(n, k) + 1, 1.0)], 0.0, -prob.key_offsets_m[n, soft])
        # Range (hard), and to UAV 1 displaced in time (soft).
        rows.soc(nb, [], [(ox(n, all_w), ox(n, all_w) + 1, 1.0)], prob.range_m, np.zeros((nb, 2)))
        for sh in prob.shifts_m:
            rows.soc(nb, [(s_time[n], 1.0)], [(ox(n, all_w), ox(n, all_w) + 1, 1.0)], prob.range_m, np.asarray(sh, float))
        # Speed: the auxiliary's step o[w] - o[w-1] + u1 step.
        k = np.arange(1, nb)
        rows.soc(w, [(s_speed[n], 1.0)], [(ox(n, k), ox(n, k) + 1, 1.0), (ox(n, k - 1), ox(n, k - 1) + 1, -1.0)], prob.speed_m, step1)
        if limit_accel:
            k = np.arange(1, w)
            rows.soc(
                w - 1,
                [(s_acc[n][1:-1], 1.0)],
                [(ox(n, k + 1), ox(n, k + 1) + 1, 1.0), (ox(n, k), ox(n, k) + 1, -2.0), (ox(n, k - 1), ox(n, k - 1) + 1, 1.0)],
                prob.accel_step_m,
                acc1,
            )
            # From and to rest: the first and last slots average at most dv / 2.
            for s_idx, lo, hi, st in ((s_acc[n][:1], 0, 1, step1[:1]), (s_acc[n][-1:], w - 1, w, step1[-1:])):
                rows.soc(1, [(s_idx, 1.0)], [(ox(n, [hi]), ox(n, [hi]) + 1, 1.0), (ox(n, [lo]), ox(n, [lo]) + 1, -1.0)], prob.accel_step_m / 2, st)

    n_var = var.n
    a_mat, b = rows.matrix(n_var)
    # Objective: sum_n ||D2 o_n + a1||^2 per coordinate = x' D2'D2 x + 2 a1' D2 x + const;
    # Clarabel minimises x' P x / 2 + q' x, P upper triangular.
    q = np.zeros(n_var)
    if w >= 2:
        d2 = sp.diags([np.ones(w - 1), -2 * np.ones(w - 1), np.ones(w - 1)], [0, 1, 2], shape=(w - 1, nb))
        h = (d2.T @ d2).tocoo()
        pr, pc, pv = [], [], []
        for n in range(a):
            for coord in (0, 1):
                pr.append(ox(n, h.row) + coord)
                pc.append(ox(n, h.col) + coord)
                pv.append(2.0 * h.data)
                q[ox(n, np.arange(nb)) + coord] += 2.0 * (d2.T @ acc1[:, coord])
        p_mat = sp.csc_matrix((np.concatenate(pv), (np.concatenate(pr), np.concatenate(pc))), shape=(n_var, n_var))
        p_mat = sp.triu(p_mat, format="csc")
    else:
        p_mat = sp.csc_matrix((n_var, n_var))
    for idx in hard:
        q[idx] += SLACK_WEIGHT
    for idx in s_time:
        q[idx] += prob.timing_weight
    for idx in s_move:
        q[idx] += prob.soft_key_weight

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(p_mat, q, a_mat, b, rows.cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    x = np.asarray(sol.x, float)
    offsets = np.stack([x[n * 2 * nb : (n + 1) * 2 * nb].reshape(nb, 2) for n in range(a)], axis=1)
    worst = lambda blocks: max((float(x[i].max()) for i in blocks), default=0.0)  # noqa: E731

    def where(blocks: list[np.ndarray]) -> tuple[int, int] | None:
        """(auxiliary, slot) of a family's largest slack."""
        if not blocks:
            return None
        n = int(np.argmax([x[i].max() for i in blocks]))
        return n, int(np.argmax(x[blocks[n]]))

    return AuxPathSolution(
        offsets_m=offsets,
        worst_slack_m={
            "speed": worst(s_speed),
            "separation from UAV 1": worst(s_sep),
            "separation between auxiliaries": worst(s_pair),
            "acceleration": worst(s_acc),
            "no-fly zones": worst(s_zone),
            "site boundary": worst(s_hull),
        },
        status=status,
        worst_at={
            "speed": where(s_speed),
            "separation from UAV 1": where(s_sep),
            "acceleration": where(s_acc),
            "no-fly zones": where(s_zone),
            "site boundary": where(s_hull),
        },
    )


__all__ = ["SLACK_WEIGHT", "AuxPathProblem", "AuxPathSolution", "solve_aux_paths"]
