"""Timing a thinned path for ArduCopter (scenarios with a finite uavs.max_accel_mps2).

The thinning chooses kept points and constant-speed leg speeds; a copter flies them slower
(jerk-limited ramps, a speed limit per leg from its S-curve, stopping ability at the end of the
next leg). `retime_for_copter` replaces every leg's commanded speed with one that makes the
copter (mission.export.copter_legs, the law sitl_mock flies) arrive at each kept point on its
planned time, leg by leg in flight order (each leg's speed by bisection from the copter's state
at its start; the legs after it at their constant-speed values while it is chosen, so the
look-ahead is approximate and is re-flown once more at the end), and turns every POP that is
not already a hover into a hold: the copter is timed to arrive `pop_hold_s` early and holds
(a NAV_WAYPOINT's param1, whole seconds) so that it leaves on the POP time. A leg that cannot
be made on time even at the cap is flown at the cap and the lateness carried on; the holds at
POPs and hovers absorb it (a hold is at least LOITER_RESOLUTION_S), and when the waypoint before
it is a pass-through one (and no wake-up), that is aimed MAX_EARLY_S early so the copter enters
the leg sooner and faster (the usual case: a straight the hold warp hurries, after a slow leg).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Collection
from dataclasses import replace

import numpy as np

from mission.export.copter_legs import CopterLeg, CopterLegs, fly_leg
from mission.export.thinning import (
    LOITER_RESOLUTION_S,
    SPEED_RESOLUTION_MPS,
    ThinnedPath,
    Vertex,
)

#: Default early arrival (and hold) at a POP (s): whole seconds, as ArduCopter stores holds.
POP_HOLD_S = 2.0
#: Early arrival aimed at for a hover of the plan (s): its hold is then that much longer.
HOVER_EARLY_S = 2.0
#: How much earlier than the plan a copter leaves a hover (s), see retime_for_copter.
HOVER_LEAD_S = 1.0
#: Most trials of a leg's speed.
_ITERATIONS = 6
#: How early a pass-through waypoint is aimed (s) so that the copter enters a leg it cannot make
#: on time from a slow one sooner and faster (the replay allows 1 s at a waypoint).
MAX_EARLY_S = 0.4
#: Lateness (s) at a waypoint below which its predecessor is not aimed early (aiming early moves
#: the copter off its plan too, and costs separation where UAVs pass close).
_LATE_S = 0.5


def _turn(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    u, w = b - a, c - b
    if math.hypot(*u) <= 1e-9 or math.hypot(*w) <= 1e-9:
        return 0.0
    return abs(math.atan2(u[0] * w[1] - u[1] * w[0], u[0] * w[0] + u[1] * w[1]))


def retime_for_copter(
    path: ThinnedPath,
    times_s: np.ndarray,
    pops: Collection[int],
    *,
    model: CopterLegs,
    min_speed_mps: float,
    command_cap_mps: float = math.inf,
    pop_hold_s: float = POP_HOLD_S,
    pop_depart_s: dict[int, float] | None = None,
    passes: int = 3,
    max_early_s: float = MAX_EARLY_S,
    keep_on_time: Collection[int] = (),
) -> ThinnedPath:
    """The same kept points with copter-timed speeds (every leg gets one) and POP holds.

    pop_depart_s: POP boundary -> the common time to leave it (default: the planned POP time).
    The copter arrives there a whole number of seconds (pop_hold_s, fewer when it cannot be that
    early, at least LOITER_RESOLUTION_S) before it, and holds. The result carries the predicted
    flight (ThinnedPath.predicted_at). A pass-through waypoint before a leg that the copter would
    fly more than 0.5 s late is aimed max_early_s early, where that makes the worse of the two
    errors smaller; never one at a boundary in keep_on_time (UAV 1's wake-ups: 0.5 s allowed)."""
    verts = list(path.vertices)
    n = len(verts)
    last = n - 1
    pops = set(int(p) for p in pops)
    hold_at = [v.is_hover for v in verts]
    for k in range(1, n):
        if verts[k].index in pops and not verts[k].is_hover and k != last:
            hold_at[k] = True
    pos = [v.position_m for v in verts]
    cap = min(model.speed_cap_mps, command_cap_mps)

    def stops(k: int) -> bool:
        return hold_at[k] or k == last

    def target(k: int) -> float:
        # Early into every hold: it absorbs the earliness, so a slow leg later costs nothing.
        t = float(times_s[verts[k].index])
        if hold_at[k] and not verts[k].is_hover:
            return t - pop_hold_s
        if verts[k].is_hover and k != last:
            return min(t, float(times_s[verts[k].depart_index]) - LOITER_RESOLUTION_S) - HOVER_EARLY_S
        return t - early.get(k, 0.0)

    def leg(k: int, speed: float) -> CopterLeg:
        length = float(np.linalg.norm(pos[k] - pos[k - 1]))
        turn = 0.0 if stops(k) else _turn(pos[k - 1], pos[k], pos[k + 1])
        return CopterLeg(length_m=length, speed_mps=speed, stop_at_end=stops(k), turn_rad=turn)

    # Start guesses: the constant-speed speeds the thinning chose, carried forward.
    guess = [math.nan] * n
    cur = cap
    for k in range(1, n):
        if verts[k].speed_mps is not None:
            cur = float(verts[k].speed_mps)
        guess[k] = cur
    def one_pass(guess: list[float], track: list[tuple[float, np.ndarray]] | None = None) -> tuple[list[Vertex], list[float], float]:
        nonlocal model
        speeds = list(guess)
        model.reset()
        v = 0.0
        t = float(times_s[verts[0].index])
        depart = t + verts[0].hold_s
        out: list[Vertex] = [verts[0]]
        max_time = 0.0
        if track is not None:
            track.append((float(times_s[verts[0].depart_index]), pos[0]))
        for k in range(1, n):
            prev_stop = stops(k - 1) if k - 1 > 0 else True
            if prev_stop:
                model.reset()
                v = 0.0
                t = depart if k - 1 > 0 else float(times_s[verts[0].depart_index])
            ahead: list[CopterLeg] = []
            if not stops(k):
                for m in range(k + 1, n):
                    ahead.append(leg(m, speeds[m]))
                    if stops(m):
                        break
            pop_hold = hold_at[k] and not verts[k].is_hover
            leave = (pop_depart_s or {}).get(verts[k].index, float(times_s[verts[k].index]))
            want = target(k) - t
            length = float(np.linalg.norm(pos[k] - pos[k - 1]))

            def trial(s: float, trace: list[tuple[float, float]] | None = None) -> tuple[float, float, CopterLegs]:
                mdl = copy.copy(model)
                d, ve = fly_leg(mdl, v, leg(k, s), ahead, trace)
                return d, ve, mdl

            # The recording pass traces the trial it keeps, rather than flying the leg again.
            pieces: list[tuple[float, float]] | None = [] if track is not None else None
            if length <= 1e-6:
                s_best = speeds[k]
                d, ve, mdl = trial(s_best)
            else:
                lo, hi = min_speed_mps, cap
                d_hi, ve_hi, m_hi = trial(hi, pieces)
                if pop_hold:
                    # As early as the hold allows: whole seconds, no earlier than the cap arrives.
                    hold_k = max(LOITER_RESOLUTION_S, min(pop_hold_s, math.floor((leave - t - d_hi) / LOITER_RESOLUTION_S + 1e-9) * LOITER_RESOLUTION_S))
                    want = leave - hold_k - t
                if d_hi >= want:
                    s_best, d, ve, mdl = hi, d_hi, ve_hi, m_hi
                else:
                    # Fixed point on "time = length / speed + overhead" (the ramps' overhead
                    # changes slowly with the speed): a few trials, not a bisection.
                    s_try, d_try = hi, d_hi
                    for _ in range(_ITERATIONS):
                        overhead = d_try - length / s_try
                        s_new = length / (want - overhead) if want - overhead > length / hi else hi
                        s_try = min(max(s_new, lo), hi)
                        d_try = trial(s_try)[0]
                        if abs(d_try - want) < 0.01:
                            break
                    hi = s_try
                    s_best = round(round(hi / SPEED_RESOLUTION_MPS) * SPEED_RESOLUTION_MPS, 8)
                    s_best = min(max(s_best, min_speed_mps), cap)
                    if pieces is not None:
                        pieces.clear()
                    d, ve, mdl = trial(s_best, pieces)
            speeds[k] = s_best
            if track is not None and pieces:
                track.extend((t + tt, pos[k - 1] + (dd / length) * (pos[k] - pos[k - 1])) for tt, dd in pieces)
            model, v = mdl, ve
            arrival = t + d
            t = arrival
            vk = verts[k]
            if pop_hold:
                hold = hold_k if length > 1e-6 else max(LOITER_RESOLUTION_S, round((leave - arrival) / LOITER_RESOLUTION_S) * LOITER_RESOLUTION_S)
                depart = arrival + hold
                max_time = max(max_time, abs(depart - leave))
            elif hold_at[k]:
                end_t = float(times_s[vk.depart_index])
                # Leave a little before the plan does: a jerk-limited start moves j t^3 / 6 (0.17 m
                # in the first second at 1 m/s^3), so the copter is still at the point when the
                # plan leaves it, and the slow first leg out of a stop costs less.
                lead = HOVER_LEAD_S if k != last else 0.0
                hold = max(LOITER_RESOLUTION_S, round((end_t - lead - arrival) / LOITER_RESOLUTION_S) * LOITER_RESOLUTION_S)
                depart = arrival + hold
                max_time = max(max_time, abs(depart - end_t))
            else:
                hold = 0.0
                depart = arrival
                max_time = max(max_time, abs(arrival - float(times_s[vk.index])))
            out.append(replace(vk, speed_mps=s_best, arrival_s=arrival, depart_s=depart, hold_s=float(hold)))
            if track is not None:
                track.append((arrival, pos[k]))
                if depart > arrival:
                    track.append((depart, pos[k]))
        return out, speeds, max_time

    early: dict[int, float] = {}
    passes = max(1, passes)

    def passes_from(speeds: list[float], first: int) -> tuple[list[Vertex], list[float], float, list[tuple[float, np.ndarray]]]:
        # Again with the speeds found as the look-ahead's (the legs after each were guesses);
        # the last pass records the flight.
        track: list[tuple[float, np.ndarray]] = []
        for p in range(min(first, passes - 1), passes):
            out, speeds, max_time = one_pass(speeds, track if p == passes - 1 else None)
        return out, speeds, max_time, track

    def error_s(out: list[Vertex], k: int) -> float:
        return out[k].arrival_s - float(times_s[verts[k].index])

    out, speeds, max_time, track = passes_from(guess, 0)
    # A leg the copter cannot make on time even at the cap, after a slow one (it must first
    # speed up): aim the pass-through waypoint before it early, so the copter enters the leg
    # sooner and faster. Holds absorb lateness on their own; wake-up points stay on time.
    keep = set(int(i) for i in keep_on_time)
    for _round in range(2):
        aimed = {}
        for k in range(2, n):
            prev = k - 1
            if hold_at[k] or error_s(out, k) <= _LATE_S or stops(prev) or prev in early or verts[prev].index in keep:
                continue
            aimed[prev] = max(abs(error_s(out, prev)), abs(error_s(out, k)))
        if not aimed:
            break
        early.update({prev: max_early_s for prev in aimed})
        before = (out, speeds, max_time, track)
        out, speeds, max_time, track = passes_from(speeds, 1)
        # Keep an aim only where it made the worse of the two errors smaller.
        undo = [prev for prev, worst in aimed.items() if max(abs(error_s(out, prev)), abs(error_s(out, prev + 1))) >= worst - 0.05]
        if undo:
            for prev in undo:
                early[prev] = 0.0
            if len(undo) == len(aimed):
                out, speeds, max_time, track = before
                break
            out, speeds, max_time, track = passes_from(speeds, 1)
    t_tr = np.array([x[0] for x in track])
    xy_tr = np.array([x[1] for x in track], dtype=float).reshape(-1, 2)
    order = np.argsort(t_tr, kind="stable")
    # The thinning's own time and sync figures are for constant-speed legs, not for a copter:
    # the timing is the copter law's, the sync is not predicted (gcs replay --leg-model
    # arducopter measures it).
    return replace(path, vertices=tuple(out), max_time_error_s=max_time, max_sync_error_m=math.nan,
                   predicted_t_s=t_tr[order], predicted_xy_m=xy_tr[order])


def pop_arrivals_s(path: ThinnedPath, pops: Collection[int]) -> dict[int, float]:
    """Predicted arrival at every POP vertex (boundary -> s) of a retimed path."""
    return {v.index: v.arrival_s for v in path.vertices if v.index in set(pops)}


__all__ = ["MAX_EARLY_S", "POP_HOLD_S", "pop_arrivals_s", "retime_for_copter"]
