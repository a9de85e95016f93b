"""The paper's claims judged: each criterion a pure function of measured figures.

Every `judge_*` returns a Verdict, so a test can feed it one input that passes and one that
fails; `mission.studies.claims` gathers the figures from the studies, calls the criteria and
words the rows of the report. The constants are our readings of the paper's words (what
"almost linear", "roughly the same" or "meter-level" mean here), each said where it is set.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

LINEAR_R2 = 0.98  # what we call "almost linear": a straight line explains 98% of the variance

AT_RANGE = 0.95  # "spread to R_max": at least 95% of the usable range


def fit_r2(x: np.ndarray, y: np.ndarray, degree: int) -> tuple[np.ndarray, float]:
    """Least-squares polynomial fit and its coefficient of determination R^2."""
    coef = np.polyfit(x, y, degree)
    resid = y - np.polyval(coef, x)
    ss_tot = float(((y - y.mean()) ** 2).sum())
    return coef, (1.0 - float((resid**2).sum()) / ss_tot) if ss_tot > 0 else 1.0


# --- the claims ---------------------------------------------------------------------------------------
#
# Every criterion is a pure function of measured figures that returns a Verdict, so a test can
# feed it one input that passes and one that fails. `claims` only gathers the figures, calls the
# criteria and words the rows.

STATUSES = ("yes", "no", "conditional", "ambiguous", "not checked")
KINDS = ("claim", "implied", "sanity", "coverage")


@dataclass(frozen=True, kw_only=True)
class Verdict:
    """What a criterion found: status (one of STATUSES), the measured figures in words and as
    numbers, and the criterion itself in words."""

    status: str
    measured: str
    criterion: str
    numbers: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"Verdict: status {self.status!r}, expected one of {STATUSES}")


@dataclass(frozen=True, kw_only=True)
class Claim:
    """One claim of the paper beside what we measured. kind: "claim" (the paper says it),
    "implied" (follows from what it says), "sanity" (a check of our own numbers, not of the
    paper), "coverage" (what this run left out). `reading`: how we read the paper's words, and
    where that departs from them."""

    key: str  # stable name of the claim ("approach", "horizon", ...)
    figure: str
    claim: str
    kind: str
    reading: str
    status: str
    measured: str
    criterion: str
    numbers: Mapping[str, float]

    @property
    def where(self) -> str:
        """"Fig. 3" for a figure, else the place itself ("abstract", "Alg. 1")."""
        return f"Fig. {self.figure}" if self.figure[:1].isdigit() else self.figure

    @property
    def holds(self) -> bool | None:
        """True for yes, False for no, None for the rest (conditional, ambiguous, not checked)."""
        return {"yes": True, "no": False}.get(self.status)


def make_claim(key: str, figure: str, claim: str, v: Verdict, *, reading: str, kind: str = "claim") -> Claim:
    assert kind in KINDS, kind
    return Claim(key=key, figure=figure, claim=claim, kind=kind, reading=reading, status=v.status, measured=v.measured, criterion=v.criterion, numbers=dict(v.numbers))


def combine(statuses: Sequence[str], *, readings: bool = True) -> str:
    """One status from several parts. Parts that are readings of the paper's words (or of its
    unstated setup): the same everywhere, that one; "yes" in one and "no" in another, "ambiguous".
    Parts that are cases (deployments, layouts): "yes" only if every case holds, "no" if none
    does, otherwise "conditional". Unchecked parts do not count."""
    checked = [s for s in statuses if s != "not checked"]
    if not checked:
        return "not checked"
    kinds = set(checked)
    if len(kinds) == 1:
        return checked[0]
    if "ambiguous" in kinds or (readings and {"yes", "no"} <= kinds):
        return "ambiguous"
    return "conditional"


def combined_verdict(parts: Mapping[str, Verdict], criterion: str, *, readings: bool = True) -> Verdict:
    """Several readings (or cases) of one claim in one verdict; each part's figures kept, prefixed."""
    status = combine([v.status for v in parts.values()], readings=readings)
    measured = "; ".join(f"{name}: {v.measured} [{v.status}]" for name, v in parts.items())
    numbers = {f"{name}.{k}": x for name, v in parts.items() for k, x in v.numbers.items()}
    crits = [v.criterion for v in parts.values()]
    if len(set(crits)) == 1:
        detail = crits[0]
    else:
        detail = "; ".join(f"{name}: {c}" for name, c in zip(parts, crits))
    return Verdict(status=status, measured=measured, criterion=f"{detail}; {criterion}", numbers=numbers)


def _yes(ok: bool) -> str:
    return "yes" if ok else "no"


# Thresholds, each the reading of one word of the paper (the report states them with the verdict).
SERVICE_RATIO = 1.5  # "roughly the same" communication time: the longest at most 1.5 x the shortest
NEAREST_SHARE = 0.9  # "the sensor with relatively close distance is selected": in 90% of the served slots
SPREAD_SHARE = 0.9  # ... for 90% of the auxiliary POPs
PROPORTIONAL_SLACK = 0.01  # data at least in proportion to T, less 1% for a local optimum
SIMILAR_M = 10.0  # "very similar" trajectories: slot positions within r_u of each other on average
SIMILAR_SPEED = 0.1  # ... and speed profiles within 10% of the mean speed on average
FASTER_REL = 1e-3  # "higher": by more than solver round-off
PSO_GAP = 0.05  # the swarm "finds" the optimum: within 5% of the large-budget one
BCD_DROP_REL = 1e-5  # a drop beyond round-off (Clarabel's answers meet constraints to about 1e-8)
EFFICIENT_BAND = (0.9, 1.15)  # RMSE / sqrt(CRLB) of an efficient estimator, with Monte-Carlo noise
METER_M = 1.0  # "meter-level", strict reading: within a metre
METRES_ORDER_M = 10.0  # "meter-level", loose reading: of the order of metres, below ten
FAR_GAP_M = 30.0  # a layout tests "far from the anchor" only if one sensor is this much farther than the rest
FAR_FACTOR = 1.2  # "significantly higher": at least 20% above every other sensor
NEAR_TOL_REL = 1e-3  # the nearest distance is "the best" if within 0.1% of the lowest error


def judge_linear(distance_m: np.ndarray, error_m: np.ndarray, *, cutoff: float = LINEAR_R2) -> Verdict:
    """Fig. 3, "almost linearly": the straight line explains at least `cutoff` of the variance."""
    _, lin = fit_r2(np.asarray(distance_m, float), np.asarray(error_m, float), 1)
    _, quad = fit_r2(np.asarray(distance_m, float), np.asarray(error_m, float), 2)
    return Verdict(
        status=_yes(lin >= cutoff),
        measured=f"RMSE {error_m[0]:.3f} m at {distance_m[0]:g} m to {error_m[-1]:.3f} m at {distance_m[-1]:g} m; linear R^2 = {lin:.4f}, quadratic R^2 = {quad:.4f}",
        criterion=f"linear R^2 >= {cutoff:g}; the verdict flips at a cut-off of {lin:.4f}",
        numbers={"linear_r2": lin, "quadratic_r2": quad},
    )


def judge_nearest_best(distance_m: np.ndarray, error_m: np.ndarray, *, rel_tol: float = NEAR_TOL_REL) -> Verdict:
    """Fig. 3's consequence: the nearest distance gives the lowest error."""
    d, e = np.asarray(distance_m, float), np.asarray(error_m, float)
    k0, kb = int(np.argmin(d)), int(np.argmin(e))
    return Verdict(
        status=_yes(bool(e[k0] <= e[kb] * (1 + rel_tol))),
        measured=f"sqrt(CRLB) {e[k0]:.3f} m at the nearest {d[k0]:g} m, lowest {e[kb]:.3f} m at {d[kb]:g} m",
        criterion=f"the nearest distance within {100 * rel_tol:g}% of the lowest",
        numbers={"nearest_m": float(d[k0]), "nearest_error_m": float(e[k0]), "best_m": float(d[kb]), "best_error_m": float(e[kb])},
    )


def judge_approach(closest_m: np.ndarray, straight_m: np.ndarray) -> Verdict:
    closer = np.asarray(closest_m) < np.asarray(straight_m)
    return Verdict(
        status=_yes(bool(closer.all())),
        measured=f"closest approach mean {np.mean(closest_m):.1f} m vs {np.mean(straight_m):.1f} m from the straight line ({int(closer.sum())}/{closer.size} sensors closer)",
        criterion="every sensor closer than to the straight start-end line",
        numbers={"closest_mean_m": float(np.mean(closest_m)), "straight_mean_m": float(np.mean(straight_m)), "sensors_closer": float(closer.sum())},
    )


def judge_service(slots_per_sensor: np.ndarray, *, ratio: float = SERVICE_RATIO) -> Verdict:
    n = np.asarray(slots_per_sensor, float)
    r = float(n.max() / max(n.min(), 1.0))
    return Verdict(
        status=_yes(r <= ratio),
        measured=f"slots per sensor {', '.join(str(int(x)) for x in n)} (max/min {r:.2f})",
        criterion=f"max/min <= {ratio:g}",
        numbers={"service_ratio": r},
    )


def judge_nearest_scheduled(distances_m: np.ndarray, sensor_per_slot: np.ndarray, *, share: float = NEAREST_SHARE) -> Verdict:
    """Figs. 6-7: the served sensor is the nearest one. distances_m (M, W): UAV 1 - sensor in
    each slot; sensor_per_slot (W,) 1-based, 0 = none."""
    sched = np.asarray(sensor_per_slot, int)
    served = sched > 0
    if not served.any():
        return Verdict(status="no", measured="no slot serves a sensor", criterion=f"the nearest sensor served in >= {100 * share:g}% of the served slots", numbers={"nearest_share": 0.0})
    nearest = np.argmin(np.asarray(distances_m), axis=0) + 1
    frac = float((nearest[served] == sched[served]).mean())
    return Verdict(
        status=_yes(frac >= share),
        measured=f"the served sensor is the nearest in {100 * frac:.0f}% of {int(served.sum())} served slots",
        criterion=f"the nearest sensor served in >= {100 * share:g}% of the served slots",
        numbers={"nearest_share": frac},
    )


def window_starts(sensor_per_slot: np.ndarray) -> list[tuple[int, int]]:
    """(sensor index, 1-based slot) of every wake-up: the first slot of each run of slots serving one sensor."""
    sched = np.asarray(sensor_per_slot, int)
    prev = np.r_[0, sched[:-1]]
    return [(int(sched[w]) - 1, w + 1) for w in np.flatnonzero((sched > 0) & (sched != prev))]


def judge_sleep(distances_m: np.ndarray, sensor_per_slot: np.ndarray) -> Verdict:
    """Figs. 6-7(c): each sensor sleeps until UAV 1 approaches it. distances_m (M, W + 1) at the
    slot boundaries (slot w is served from u[w]). Two readings of "approaches", at every wake-up:
    UAV 1 is closing in (nearer at u[w] than at u[w - 1]), or that sensor is the nearest one."""
    d = np.asarray(distances_m, float)
    starts = window_starts(sensor_per_slot)
    if not starts:
        return Verdict(status="no", measured="no sensor is ever woken", criterion="every wake-up while UAV 1 approaches", numbers={})
    closing = [bool(d[j, w] < d[j, w - 1]) for j, w in starts]
    nearest = [bool(np.argmin(d[:, w]) == j) for j, w in starts]
    at = np.array([d[j, w] for j, w in starts])
    n = len(starts)
    return Verdict(
        status=combine([_yes(all(closing)), _yes(all(nearest))]),
        measured=(
            f"{n} wake-ups, UAV 1 {at.min():.0f}-{at.max():.0f} m from the sensor it wakes; closing in at {sum(closing)}/{n} "
            f"({_yes(all(closing))}), the sensor nearest UAV 1 at {sum(nearest)}/{n} ({_yes(all(nearest))})"
        ),
        criterion="at every wake-up UAV 1 nearer the sensor than one slot before (closing in), and the woken sensor the nearest one; both readings must agree",
        numbers={"closing_share": sum(closing) / n, "nearest_share": sum(nearest) / n, "wake_distance_min_m": float(at.min()), "wake_distance_max_m": float(at.max())},
    )


def judge_link(sensor_per_slot: np.ndarray) -> Verdict:
    sched = np.asarray(sensor_per_slot, int)
    frac = float((sched > 0).mean()) if sched.size else 0.0
    return Verdict(status=_yes(frac == 1.0), measured=f"{int((sched > 0).sum())}/{sched.size} slots serve a sensor", criterion="every slot", numbers={"linked_share": frac})


def judge_decreasing(labels: Sequence[str], values: Sequence[float], *, what: str, unit: str = "m") -> Verdict:
    """Fig. 8: strictly decreasing over the runs, in their order."""
    ok = all(b < a for a, b in zip(values, values[1:]))
    return Verdict(
        status=_yes(ok),
        measured=f"{what} " + ", ".join(f"{v:.1f} {unit} at {lab}" for lab, v in zip(labels, values)),
        criterion=f"{what} strictly decreasing",
        numbers={f"{lab}.value": float(v) for lab, v in zip(labels, values)},
    )


def judge_data_growth(horizon_s: Sequence[float], min_data_bits: Sequence[float], *, slack: float = PROPORTIONAL_SLACK) -> Verdict:
    """Fig. 9 (implied): more time, more data, and at least in proportion to T: the shorter
    mission's path flown slower is feasible for the longer one (E_max not binding) and uploads
    that much more, so only a local optimum can come out below it."""
    t, d = np.asarray(horizon_s, float), np.asarray(min_data_bits, float)
    gain, need = d[1:] / d[:-1], t[1:] / t[:-1]
    ok = bool(np.all(gain >= (1 - slack) * need))
    return Verdict(
        status=_yes(ok),
        measured="min data " + ", ".join(f"{x / 1e6:.1f} Mbit at T = {tt:g} s" for tt, x in zip(t, d))
        + "; x" + ", x".join(f"{g:.3f} for T x{n:g}" for g, n in zip(gain, need)),
        criterion=f"each step of T multiplies the min data by at least the ratio of the T's, less {100 * slack:g}%",
        numbers={**{f"T{tt:g}.min_data_bits": float(x) for tt, x in zip(t, d)}, "worst_gain_over_ratio": float((gain / need).min()) if gain.size else math.nan},
    )


def judge_data_near(horizon_s: Sequence[float], path_distance_m: Sequence[np.ndarray], data_bits: Sequence[np.ndarray], *, contrast_m: float) -> Verdict:
    """Fig. 9: sensors near the flown path upload more. A period tests it only where the sensors'
    distances from the path differ by more than contrast_m; there, it holds if the data differ
    (by more than 1%) and fall with the distance (negative correlation)."""
    tested, held, parts = 0, 0, []
    for t, dist, data in zip(horizon_s, path_distance_m, data_bits):
        dist, data = np.asarray(dist, float), np.asarray(data, float)
        spread = float(data.max() / data.min())
        if np.ptp(dist) <= contrast_m:
            parts.append(f"T = {t:g} s: path {dist.min():.0f}-{dist.max():.0f} m from the sensors, no contrast")
            continue
        tested += 1
        ok = spread > 1.01 and float(np.corrcoef(dist, data)[0, 1]) < 0
        held += ok
        parts.append(f"T = {t:g} s: path {dist.min():.0f}-{dist.max():.0f} m from the sensors, max/min data {spread:.3f}" + ("" if ok else " (not more for the nearer)"))
    status = "not checked" if tested == 0 else _yes(held == tested)
    return Verdict(
        status=status,
        measured="; ".join(parts),
        criterion=f"where the distances from the flown path differ by > {contrast_m:g} m, data differ by > 1% and fall with the distance",
        numbers={"periods_tested": float(tested), "periods_holding": float(held)},
    )


def judge_energy_speed(budget_j: Sequence[float], mean_speed_mps: Sequence[float]) -> Verdict:
    """Figs. 10-11: more E_max, faster. Where E_max binds tightly, more energy buys speed; beyond
    some budget UAV 1 spends it hovering over the sensors (P_0 + P_i = 168 W costs more than
    cruising near 10 m/s), so the mean speed can peak and fall again."""
    e, v = list(budget_j), list(mean_speed_mps)
    k = int(np.argmax(v))
    rising = all(b >= a * (1 - FASTER_REL) for a, b in zip(v[: k + 1], v[1 : k + 1]))
    overall = all(b >= a * (1 - FASTER_REL) for a, b in zip(v, v[1:]))
    measured = "mean speed " + ", ".join(f"{s:.2f} m/s at {b / 1e3:.1f} kJ" for b, s in zip(e, v))
    if overall:
        status, note = "yes", ""
    elif rising and k >= 1:
        status, note = "conditional", f"; only up to E_max = {e[k] / 1e3:.1f} kJ (fastest, {v[k]:.2f} m/s), above it {v[-1]:.2f} m/s: the extra energy buys hovering, not speed"
    else:
        status, note = "no", ""
    return Verdict(status=status, measured=measured, criterion="mean speed non-decreasing in E_max" + note, numbers={f"E{b:.0f}.mean_speed_mps": s for b, s in zip(e, v)})


def judge_binds(budget_j: Sequence[float], used_j: Sequence[float], active: Sequence[bool]) -> Verdict:
    """Figs. 10-11: the paper's budgets shape the path, i.e. the energy constraint is active."""
    n = sum(bool(a) for a in active)
    status = "yes" if n == len(active) else ("no" if n == 0 else "conditional")
    return Verdict(
        status=status,
        measured=", ".join(f"at {b / 1e3:g} kJ UAV 1 uses {u / 1e3:.2f} kJ ({'binds' if a else f'slack {(b - u) / 1e3:.1f} kJ'})" for b, u, a in zip(budget_j, used_j, active)),
        criterion="the energy constraint active at every one of these budgets",
        numbers={f"E{b:.0f}.used_j": float(u) for b, u in zip(budget_j, used_j)},
    )


def judge_similar(a_m: np.ndarray, b_m: np.ndarray, speed_a_mps: np.ndarray, speed_b_mps: np.ndarray) -> Verdict:
    """Fig. 10: two trajectories "very similar", and Fig. 11 their speed "trends roughly the same"."""
    gap = np.linalg.norm(np.asarray(a_m) - np.asarray(b_m), axis=-1)
    dv = float(np.abs(np.asarray(speed_a_mps) - np.asarray(speed_b_mps)).mean())
    scale = max(float(np.mean(speed_a_mps)), 1e-9)
    ok = gap.mean() <= SIMILAR_M and dv <= SIMILAR_SPEED * scale
    return Verdict(
        status=_yes(bool(ok)),
        measured=f"slot positions {gap.mean():.2f} m apart on average (at most {gap.max():.2f} m); speeds {dv:.3f} m/s apart on average",
        criterion=f"positions <= {SIMILAR_M:g} m apart and speeds <= {100 * SIMILAR_SPEED:g}% of the mean speed apart, on average",
        numbers={"mean_gap_m": float(gap.mean()), "max_gap_m": float(gap.max()), "mean_speed_gap_mps": dv},
    )


def judge_faster(low: tuple[float, float, float], high: tuple[float, float, float]) -> Verdict:
    """Fig. 11: with the larger budget a higher mean speed and more energy. Each is (E_max, mean speed, energy used)."""
    ok = high[1] > low[1] * (1 + FASTER_REL) and high[2] > low[2] * (1 + FASTER_REL)
    return Verdict(
        status=_yes(bool(ok)),
        measured=f"{low[1]:.3f} m/s, {low[2] / 1e3:.2f} kJ at {low[0] / 1e3:g} kJ; {high[1]:.3f} m/s, {high[2] / 1e3:.2f} kJ at {high[0] / 1e3:g} kJ",
        criterion=f"mean speed and energy used both higher by > {100 * FASTER_REL:g}%",
        numbers={"speed_ratio": high[1] / max(low[1], 1e-12), "energy_ratio": high[2] / max(low[2], 1e-12)},
    )


def judge_spread(aux_distance_m: np.ndarray, usable_range_m: float) -> Verdict:
    d = np.asarray(aux_distance_m, float)
    frac = float((d >= AT_RANGE * usable_range_m - 1e-6).mean())
    return Verdict(
        status=_yes(frac >= SPREAD_SHARE),
        measured=f"auxiliary-UAV 1 distance at the POPs {d.min():.1f}-{d.max():.1f} m of a usable {usable_range_m:g} m; {100 * frac:.0f}% within 5% of it",
        criterion=f"{100 * SPREAD_SHARE:g}% of them at >= {AT_RANGE:g} x the usable range",
        numbers={"at_range_fraction": frac},
    )


def judge_pso(history_cost: np.ndarray, reference_m2: float, *, gap: float = PSO_GAP) -> Verdict:
    """Figs. 5, 13: the swarm ends within `gap` of the large-budget optimum, from every seed.
    history_cost (S, iterations + 1), one row per seed."""
    h = np.atleast_2d(np.asarray(history_cost, float))
    drop = 1 - h[:, -1] / h[:, 0]
    if not math.isfinite(reference_m2):
        return Verdict(
            status="not checked",
            measured=f"best cost {np.median(h[:, 0]):.3g} -> {np.median(h[:, -1]):.3g} m^2 (median of {h.shape[0]} seeds); no large-budget optimum computed",
            criterion=f"the swarm within {100 * gap:g}% of the large-budget optimum from every seed",
            numbers={"median_drop": float(np.median(drop))},
        )
    ratio = h[:, -1] / reference_m2
    within = h <= (1 + gap) * reference_m2
    first = [int(np.argmax(r)) if r.any() else -1 for r in within]
    reached = [f for f in first if f >= 0]
    status = "yes" if bool((ratio <= 1 + gap).all()) else ("no" if float(np.median(ratio)) > 1 + gap else "conditional")
    return Verdict(
        status=status,
        measured=(
            f"optimum {reference_m2:.4g} m^2; the swarm ends at {ratio.min():.3f}-{ratio.max():.3f} x it over {h.shape[0]} seeds "
            f"(best cost {np.median(h[:, 0]):.3g} -> {np.median(h[:, -1]):.3g} m^2, median); within {100 * gap:g}% "
            + (f"from {len(reached)} of {h.shape[0]} seeds, after {int(np.median(reached))} iterations (median)" if reached else "from no seed")
        ),
        criterion=f"within {100 * gap:g}% of the large-budget optimum from every seed",
        numbers={"reference_m2": reference_m2, "worst_ratio": float(ratio.max()), "median_ratio": float(np.median(ratio)), "seeds_within": float(len(reached)), "median_drop": float(np.median(drop))},
    )


def judge_bcd(traces: Mapping[str, Sequence[float]], *, tol_rel: float = BCD_DROP_REL) -> Verdict:
    """BCD: no iteration's max-min data lower than the last, beyond round-off. Measured against
    the best so far, so that a creeping decline of small steps counts as one drop."""
    worst, where, steps = 0.0, "", 0
    for name, h in traces.items():
        h = np.asarray(h, float)
        steps += max(h.size - 1, 0)
        if h.size > 1:
            best = np.maximum.accumulate(h)
            rel = (best - h) / np.maximum(np.abs(best), 1e-300)
            k = int(np.argmax(rel))
            if rel[k] > worst:
                worst, where = float(rel[k]), f"{name}, iteration {k}"
    return Verdict(
        status=_yes(worst <= tol_rel),
        measured=f"{steps} iterations over {len(traces)} descents; largest drop below the best so far {worst:.2e} (relative)" + (f" at {where}" if where else ""),
        criterion=f"no drop beyond {tol_rel:g} relative",
        numbers={"worst_drop_rel": worst, "iterations": float(steps)},
    )


def judge_noise_bound(sigma_m: np.ndarray, mean_rmse_m: np.ndarray, mean_sqrt_crlb_m: np.ndarray, *, band: tuple[float, float] = EFFICIENT_BAND) -> Verdict:
    """Sanity: the error grows with sigma as the bound predicts (RMSE / sqrt(CRLB) near 1)."""
    r = np.asarray(mean_rmse_m, float) / np.asarray(mean_sqrt_crlb_m, float)
    up = bool(np.all(np.diff(mean_rmse_m) > 0))
    ok = up and bool(np.all((r >= band[0]) & (r <= band[1])))
    return Verdict(
        status=_yes(ok),
        measured="mean RMSE " + ", ".join(f"{e:.3f} m ({x:.2f} x sqrt(CRLB)) at sigma {s:g} m" for s, e, x in zip(sigma_m, mean_rmse_m, r)),
        criterion=f"increasing in sigma, and RMSE / sqrt(CRLB) in [{band[0]:g}, {band[1]:g}] at every sigma",
        numbers={f"sigma{s:g}.mean_rmse_m": float(e) for s, e in zip(sigma_m, mean_rmse_m)} | {"worst_ratio": float(r[np.argmax(np.abs(r - 1))])},
    )


def judge_noise_log(sigma_m: np.ndarray, mean_rmse_m: np.ndarray) -> Verdict:
    """Fig. 14, "a logarithmic growth trend" with the variance, two readings: (a) literal,
    RMSE = a + b ln(sigma^2) fits at least as well as RMSE = a + b sqrt(sigma^2); (b) loose, the
    growth slows as the variance grows (RMSE concave in sigma^2)."""
    var = np.asarray(sigma_m, float) ** 2
    e = np.asarray(mean_rmse_m, float)
    _, r2_log = fit_r2(np.log(var), e, 1)
    _, r2_sqrt = fit_r2(np.sqrt(var), e, 1)
    slopes = np.diff(e) / np.diff(var)
    concave = bool(np.all(np.diff(slopes) < 0)) and bool(np.all(slopes > 0))
    parts = {
        "(a) log of the variance": Verdict(
            status=_yes(r2_log >= r2_sqrt),
            measured=f"R^2 {r2_log:.4f} against ln(sigma^2), {r2_sqrt:.4f} against sqrt(sigma^2)",
            criterion="the log model fits at least as well as the square root",
            numbers={"log_r2": r2_log, "sqrt_r2": r2_sqrt},
        ),
        "(b) growth slowing with the variance": Verdict(
            status=_yes(concave),
            measured="slope d RMSE / d sigma^2 " + ", ".join(f"{x:.3g}" for x in slopes) + " m^-1",
            criterion="positive and falling slopes",
            numbers={"first_slope": float(slopes[0]), "last_slope": float(slopes[-1])},
        ),
    }
    return combined_verdict(parts, "both readings must agree")


def sigma_for_error_m(sigma_m: np.ndarray, mean_rmse_m: np.ndarray, target_m: float) -> tuple[float, bool]:
    """The sigma at which the mean RMSE reaches target_m: log-log interpolation on the measured
    grid; beyond it, the end point scaled (RMSE is proportional to sigma there). Also whether
    that was an extrapolation."""
    ls, le = np.log(np.asarray(sigma_m, float)), np.log(np.asarray(mean_rmse_m, float))
    t = math.log(target_m)
    if le[0] <= t <= le[-1]:
        return float(np.exp(np.interp(t, le, ls))), False
    k = 0 if t < le[0] else -1
    return float(np.exp(ls[k] + t - le[k])), True


def judge_meter_level(sigma_m: np.ndarray, mean_rmse_m: np.ndarray, sigma_plan_m: float) -> Verdict:
    """The conclusion's "meter-level positioning accuracy", two readings, at the plan's sigma."""
    e_plan = float(np.exp(np.interp(math.log(sigma_plan_m), np.log(sigma_m), np.log(mean_rmse_m))))
    parts = {}
    for name, bound in (("(a) within a metre", METER_M), ("(b) of the order of metres", METRES_ORDER_M)):
        s, extrapolated = sigma_for_error_m(sigma_m, mean_rmse_m, bound)
        parts[name] = Verdict(
            status=_yes(e_plan <= bound),
            measured=f"holds for sigma <= {s:.2f} m" + (" (extrapolated)" if extrapolated else ""),
            criterion=f"mean RMSE <= {bound:g} m",
            numbers={"sigma_limit_m": s},
        )
    v = combined_verdict(parts, f"both readings must agree, at the plan's sigma = {sigma_plan_m:g} m")
    return replace(v, measured=f"mean RMSE {e_plan:.2f} m at sigma = {sigma_plan_m:g} m (the plan's); " + v.measured, numbers={**v.numbers, "rmse_at_plan_sigma_m": e_plan})


def judge_far_sensor(pop_distance_m: np.ndarray, rmse_m: np.ndarray, sigma_m: np.ndarray, *, min_gap_m: float = FAR_GAP_M, factor: float = FAR_FACTOR) -> Verdict:
    """Fig. 14: a sensor far from the anchor (UAV 1 at its POP) has a clearly higher error. The
    layout tests it only if one sensor is min_gap_m farther than every other; then its RMSE must
    be at least `factor` x every other's at every sigma. rmse_m (K, M)."""
    d = np.asarray(pop_distance_m, float)
    e = np.asarray(rmse_m, float)
    far = int(np.argmax(d))
    others = np.delete(np.arange(d.size), far)
    gap = float(d[far] - d[others].max())
    crit = f"the sensor farthest from UAV 1's POP (by > {min_gap_m:g} m) at >= {factor:g} x every other's RMSE, at every sigma"
    if gap <= min_gap_m:
        return Verdict(
            status="not checked",
            measured=f"UAV 1's POPs {d.min():.1f}-{d.max():.1f} m from the sensors: none far from the anchor",
            criterion=crit,
            numbers={"far_gap_m": gap},
        )
    ratio = e[:, far] / e[:, others].max(axis=1)
    return Verdict(
        status=_yes(bool(np.all(ratio >= factor))),
        measured=(
            f"S{far + 1} {d[far]:.0f} m from UAV 1's POP (others {d[others].min():.0f}-{d[others].max():.0f} m): its RMSE "
            + ", ".join(f"{x:.2f} x the next at sigma {s:g} m" for s, x in zip(sigma_m, ratio))
        ),
        criterion=crit,
        numbers={"far_gap_m": gap, "min_ratio": float(ratio.min())},
    )


def judge_data_requirement(min_data_bits: Mapping[str, float], required_bits: float, refused_for_data: Sequence[str] = ()) -> Verdict:
    """Abstract: the scheme meets the data requirement: every planned sensor at least I_min, and
    no run refused for data (the planner refuses a plan below I_min rather than return it)."""
    low = min(min_data_bits.values()) if min_data_bits else math.nan
    ok = bool(min_data_bits) and low >= required_bits and not refused_for_data
    return Verdict(
        status=_yes(ok),
        measured=f"lowest sensor data {low / 1e6:.1f} Mbit over {len(min_data_bits)} plans (I_min {required_bits / 1e6:g} Mbit)"
        + (f"; refused for data: {', '.join(refused_for_data)}" if refused_for_data else "; no run refused for data"),
        criterion="every sensor of every plan >= I_min, and no run refused for data",
        numbers={"lowest_data_bits": low, "refused_for_data": float(len(refused_for_data))},
    )


def judge_coverage(left_out: Sequence[str]) -> Verdict:
    return Verdict(
        status=_yes(not left_out),
        measured="left out: " + "; ".join(left_out) if left_out else "every check ran",
        criterion="no check left out",
        numbers={"left_out": float(len(left_out))},
    )
