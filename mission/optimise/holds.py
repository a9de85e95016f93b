"""Holds at the POPs: every UAV at rest at its POP for a while, by one time warp of all paths.

TDoA needs all UAVs at their POPs at one moment, and a measurement takes a while: every UAV
stops at its POP and holds there until the common POP time (the time-keeper, wsn_timekeeper.lua,
keeps every UAV on this clock in flight). A stop from 8 m/s and the start again take a copter
about 6 s, which is 50 m of the plan at cruise: the stop belongs in the plan, where range and
separation between the UAVs are kept, not only in the missions.

The holds are added by re-timing, not re-planning: the paths' geometry (hence the CRLB at every
POP, the range and separation between UAVs at corresponding moments) is kept, and the clock along
them is warped, the same warp for every UAV. New time t maps to plan time s(t) with a rate
r(t) = ds/dt: zero during each hold, a jerk-limited S-curve down to it and up from it (the
UAVs' speed is r times their planned one, so this is a copter's stop), and a constant rate above
1 between the holds that wins the time back; s(0) = 0 and s(T) = T, so the mission period is
unchanged. The rate above 1 is what optimiser.speed_share < 1 leaves room for: the speed becomes
r times the planned one, and the warp is refused (InfeasibleError) when that passes
the speed cap given (the vehicle profile's share of uavs.max_speed_mps: the rest is the
time-keeper's headroom). The POP moment is the end of its hold: the UAVs arrive `hold_s` before
it. The mission's ends are ramped the same way: the optimiser's paths leave the launch point and
reach the landing point faster than a copter starts and stops.

The schedule is warped with the paths (new slot -> the plan slot at its middle, so windows stay
contiguous), and the data each sensor uploads is recomputed on the new slots; accelerations grow
by up to r^2 between the holds (reported, not bounded: the copter's own limit then applies).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mission.errors import InfeasibleError

#: Fine time step of the warp's integration (s).
_DT_S = 0.01
#: The ramps use this share of the acceleration and jerk limits, so a copter (which stops at the
#: full limits) can follow them.
RAMP_SHARE = 0.9


@dataclass(frozen=True, kw_only=True)
class HoldWarp:
    """The result: new positions (N, W + 1, 2), new schedule (W,), new POP boundaries (K,) (the
    ends of the holds, in the order of `pop_slots`), each segment's speed level (m/s: no UAV
    faster between the holds), and the largest planned speed after the warp (m/s)."""

    positions_m: np.ndarray
    sensor_per_slot: np.ndarray
    pop_slots: np.ndarray
    speed_levels_mps: np.ndarray
    max_speed_mps: float
    hold_s: float
    #: plan time (s) at every new slot boundary (W + 1,)
    plan_clock_s: np.ndarray | None = None


def scurve_fraction(t_s: np.ndarray, duration_s: float, jerk_phase_s: float) -> np.ndarray:
    """Fraction of a jerk-limited speed change done at time t_s of it: jerk phases of
    jerk_phase_s at both ends (none when 0), constant acceleration between, symmetric."""
    t = np.clip(np.asarray(t_s, float), 0.0, duration_s)
    if duration_s <= 0.0:
        return np.ones_like(t)
    t1 = min(jerk_phase_s, duration_s / 2.0)
    # Speed of a profile with unit jerk phases: j t^2 / 2, then linear, then the mirror.
    acc = 1.0  # peak acceleration, per unit jerk time
    def up(x: np.ndarray) -> np.ndarray:
        x = np.minimum(x, duration_s / 2.0)
        if t1 <= 0.0:
            return acc * x
        return np.where(x < t1, acc * x * x / (2.0 * t1), acc * (t1 / 2.0 + (x - t1)))
    half = up(np.asarray(duration_s / 2.0))
    total = 2.0 * half
    out = np.where(t <= duration_s / 2.0, up(t), total - up(duration_s - t))
    return out / total


def ramp_duration_s(dv_mps: float, accel_mps2: float, jerk_mps3: float) -> tuple[float, float]:
    """(duration, jerk phase) of a jerk-limited speed change of dv_mps (from and to zero acceleration)."""
    if dv_mps <= 0.0:
        return 0.0, 0.0
    if math.isinf(jerk_mps3):
        return dv_mps / accel_mps2, 0.0
    if dv_mps >= accel_mps2 * accel_mps2 / jerk_mps3:
        return dv_mps / accel_mps2 + accel_mps2 / jerk_mps3, accel_mps2 / jerk_mps3
    t1 = math.sqrt(dv_mps / jerk_mps3)
    return 2.0 * t1, t1


def _pop_speeds_mps(speed: np.ndarray, pops: np.ndarray) -> np.ndarray:
    """The fastest UAV at each POP boundary (speed: (N, W) slot speeds): the larger of the slots
    on either side."""
    w = speed.shape[1]
    before = speed[:, np.clip(pops - 1, 0, w - 1)]
    after = speed[:, np.clip(pops, 0, w - 1)]
    return np.maximum(before, after).max(axis=0)


#: The warp speeds a slot up at most this much (a slow stretch of the plan, a hover over a
#: sensor, is where time is won back: squeezing it more would cost UAV 1 its data) and slows
#: one down at most this much (when a segment has time to spare).
RATE_MAX = 2.0
#: Rounds of the acceleration repair (each remakes the warp with lower rate caps where a slot
#: change is over the limit).
ACCEL_REPAIRS = 8
#: A heading change per slot above this (rad) is a turn, which the warp does not speed up.
TURN_RAD = math.radians(5.0)
RATE_MIN = 0.5
#: Whether a warp made again reuses the segments whose rate caps it did not change (the tests
#: turn it off to check that the reuse changes nothing).
_REUSE_SEGMENTS = True
#: A ramp at a mission end flies the plan's own last (first) slots, which the optimiser slows
#: into the landing (out of the launch) at its acceleration limit, as fast as the S-curve needs:
#: up to this many times their planned speed.
END_RATE_MAX = 10.0


class _Segment:
    """Plan time [s_a, s_b] flown between two holds (or a mission end): a ramp up out of the hold
    before it, a ramp down into the hold after it, and between them every plan slot w flown at
    the rate clip(level / v[w], RATE_MIN, RATE_MAX), so no UAV is faster than `level`. v_in, v_out:
    the fastest UAV's speed at the hold before and after; None at a mission end (`_end_ramp`)."""

    def __init__(self, s_a: float, s_b: float, v_slot: np.ndarray, slot_s: float, v_in: float | None, v_out: float | None,
                 accel: float, jerk: float, rate_cap: np.ndarray) -> None:
        self.s_a, self.s_b, self.v, self.slot_s, self.cap = s_a, s_b, v_slot, slot_s, rate_cap
        self.v_in, self.v_out, self.accel, self.jerk = v_in, v_out, accel, jerk
        self._profiles: dict[float, tuple[float, tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None] = {}

    def _slot(self, s: np.ndarray | float) -> np.ndarray:
        """The plan slot plan time s falls in."""
        return np.clip(np.floor(np.asarray(s) / self.slot_s - 1e-12).astype(int), 0, self.v.size - 1)

    def rate(self, level: float, s: np.ndarray | float) -> np.ndarray:
        w = self._slot(s)
        return np.clip(np.minimum(level / np.maximum(self.v[w], 1e-9), self.cap[w]), RATE_MIN, RATE_MAX)

    def _ramp(self, level: float, s0: float, v_pop: float, direction: int) -> tuple[np.ndarray, np.ndarray]:
        """A ramp from the hold at plan time s0 (direction +1: out of it, forward in time; -1: into
        it, backward): (times from the hold, plan times). ds/dt = rate(s) shape(t) separates:
        G(s) = integral of ds / rate(s) (piecewise linear, the rate being constant per slot)
        equals the integral of the shape, so s(t) = G^-1(that), exactly and without a loop."""
        if v_pop <= 0.0:
            return np.zeros(1), np.array([s0])
        dv = min(float(self.rate(level, s0 + direction * 1e-9)) * v_pop, level)
        dur, jp = ramp_duration_s(dv, self.accel, self.jerk)
        n = max(2, int(math.ceil(dur / _DT_S)) + 1)
        t = np.linspace(0.0, dur, n)
        shape = scurve_fraction(t, dur, jp)
        phi = np.concatenate([[0.0], np.cumsum(0.5 * (shape[1:] + shape[:-1]) * np.diff(t))])
        reach = RATE_MAX * phi[-1] + self.slot_s  # no ramp covers more plan time than this
        if direction > 0:
            edges = np.arange(math.floor(s0 / self.slot_s) + 1, math.ceil((s0 + reach) / self.slot_s) + 1) * self.slot_s
            pts = np.concatenate([[s0], edges[edges > s0]])
        else:
            edges = np.arange(math.ceil(s0 / self.slot_s) - 1, math.floor((s0 - reach) / self.slot_s) - 1, -1) * self.slot_s
            pts = np.concatenate([[s0], edges[edges < s0]])
        mids = 0.5 * (pts[1:] + pts[:-1])
        g = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(pts)) / self.rate(level, mids))])
        s = np.interp(phi, g, pts)
        return t, s

    def _end_ramp(self, level: float, s0: float, direction: int) -> tuple[np.ndarray, np.ndarray]:
        """The ramp at a mission end (s0: the launch, direction +1, or the landing, -1): a
        jerk-limited S-curve in the fastest UAV's own speed, from rest to the speed the middle
        flies where the ramp meets it. The optimiser's paths start and end with their own speed
        changes (at its acceleration limit, with no jerk limit); a ramp in rate (as at a hold)
        multiplies them into steps the copter cannot follow (the preset's last five slots fell
        from 8.2 to 0.3 m/s at 2.4 m/s^2 with no jerk phase), so here the ramp flies the plan's
        own slowing part at the S-curve's speed: ds/dt = shape(t) dv / v(s), v(s) the fastest
        UAV's planned speed (at most END_RATE_MAX times it).

        dv is where the ramp meets the middle: the middle's speed there, rate(s) v(s), is low
        near the end (the plan's own slowing) and the level further in, and a longer ramp (a
        larger dv) reaches further in. The largest dv the middle meets (rate(s) v(s) >= dv where
        the ramp ends) is taken: down from the level in steps, then bisection."""
        if direction > 0:
            edges = np.arange(math.floor(s0 / self.slot_s), math.ceil(self.s_b / self.slot_s) + 1) * self.slot_s
            pts = np.clip(edges, s0, self.s_b)
        else:
            edges = np.arange(math.ceil(s0 / self.slot_s), math.floor(self.s_a / self.slot_s) - 1, -1) * self.slot_s
            pts = np.clip(edges, self.s_a, s0)
        pts = pts[np.concatenate([[True], np.abs(np.diff(pts)) > 1e-12])]
        mids = 0.5 * (pts[1:] + pts[:-1])
        v_mid = self.v[self._slot(mids)]
        far = self.s_b if direction > 0 else self.s_a

        def ramp(dv: float) -> tuple[np.ndarray, np.ndarray, bool]:
            """(times, plan times, whether the middle meets dv where it ends)."""
            dur, jp = ramp_duration_s(dv, self.accel, self.jerk)
            t = np.linspace(0.0, dur, max(2, int(math.ceil(dur / _DT_S)) + 1))
            shape = scurve_fraction(t, dur, jp)
            phi = np.concatenate([[0.0], np.cumsum(0.5 * (shape[1:] + shape[:-1]) * np.diff(t))])
            g = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(pts)) * np.maximum(v_mid, dv / END_RATE_MAX) / dv)])
            s = np.interp(phi, g, pts)
            if phi[-1] > g[-1] + 1e-9:
                s[-1] = far  # longer than the segment: the profile overlaps
                return t, s, False
            s_in = float(s[-1]) + direction * 1e-9  # just inside the middle
            meet = float(self.rate(level, s_in)) * float(self.v[self._slot(s_in)])
            return t, s, meet >= dv * (1.0 - 1e-3)

        t, s, met = ramp(float(level))
        if met:
            return t, s
        bad = float(level)
        for f in np.linspace(1.0, 0.05, 20)[1:]:
            t, s, met = ramp(float(f * level))
            if met:
                good = float(f * level)
                for _ in range(12):
                    mid = 0.5 * (good + bad)
                    tm, sm, ok = ramp(mid)
                    if ok:
                        good, t, s = mid, tm, sm
                    else:
                        bad = mid
                return t, s
            bad = float(f * level)
        return t, s

    def _middle_s(self, level: float, s_lo: float, s_hi: float) -> float:
        """Time to fly plan time s_lo..s_hi at the level's rates (piecewise constant per slot)."""
        if s_hi <= s_lo:
            return 0.0
        edges = np.arange(math.floor(s_lo / self.slot_s), math.ceil(s_hi / self.slot_s) + 1) * self.slot_s
        edges = np.clip(edges, s_lo, s_hi)
        spans = np.diff(edges)
        mids = 0.5 * (edges[1:] + edges[:-1])
        return float((spans / self.rate(level, mids)).sum())

    def profile(self, level: float) -> tuple[float, tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None:
        """(duration, ramp up, ramp down) at `level`; None when the ramps overlap (too short)."""
        if level in self._profiles:
            return self._profiles[level]
        up = self._end_ramp(level, self.s_a, +1) if self.v_in is None else self._ramp(level, self.s_a, self.v_in, +1)
        down = self._end_ramp(level, self.s_b, -1) if self.v_out is None else self._ramp(level, self.s_b, self.v_out, -1)
        got = None
        if up[1][-1] <= down[1][-1] + 1e-9:
            got = float(up[0][-1] + down[0][-1] + self._middle_s(level, up[1][-1], down[1][-1])), up, down
        self._profiles[level] = got
        return got

    def fitting(self, level: float) -> float | None:
        """The level actually flown: `level`, or when its ramps overlap (a segment too short to
        reach it: the ramps grow with the speed they meet) the highest lower level whose ramps
        fit, as a copter between two close stops peaks below its cruise; None when none does."""
        if self.profile(level) is not None:
            return level
        lo = level * RATE_MIN * 0.05
        if self.profile(lo) is None:
            return None
        hi = level
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if self.profile(mid) is None:
                hi = mid
            else:
                lo = mid
        return lo

    def duration_s(self, level: float) -> float:
        fit = self.fitting(level)
        got = None if fit is None else self.profile(fit)
        return math.inf if got is None else got[0]

    def clock(self, level: float, t0: float, t_fine: np.ndarray) -> np.ndarray:
        """Plan time at the new times t_fine (from t0, the end of the hold before)."""
        fit = self.fitting(level)
        got = None if fit is None else self.profile(fit)
        assert fit is not None and got is not None
        _, (tu, su), (td, sd) = got
        # Middle: t(s) piecewise linear through the slot edges.
        s_lo, s_hi = su[-1], sd[-1]
        edges = np.unique(np.clip(np.arange(math.floor(s_lo / self.slot_s), math.ceil(s_hi / self.slot_s) + 1) * self.slot_s, s_lo, s_hi))
        tm = np.concatenate([[0.0], np.cumsum(np.diff(edges) / self.rate(fit, 0.5 * (edges[1:] + edges[:-1])))]) if edges.size > 1 else np.zeros(1)
        t_all = np.concatenate([t0 + tu, t0 + tu[-1] + tm[1:], t0 + tu[-1] + tm[-1] + (td[-1] - td[::-1])[1:]])
        s_all = np.concatenate([su, edges[1:] if edges.size > 1 else [], sd[::-1][1:]])
        return np.interp(t_fine, t_all, s_all)


class _Timed(Protocol):
    def duration_s(self, level: float) -> float: ...


def _level_for(seg: _Timed, duration_s: float, lo: float, hi: float) -> float:
    """The level at which seg lasts duration_s (durations fall as the level rises): bisection."""
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if seg.duration_s(mid) > duration_s:
            lo = mid
        else:
            hi = mid
    return hi


def warp_for_holds(
    positions_m: np.ndarray,
    sensor_per_slot: np.ndarray,
    pop_slots: np.ndarray,
    *,
    slot_s: float,
    hold_s: float,
    max_speed_mps: float,
    accel_mps2: float,
    jerk_mps3: float,
) -> HoldWarp:
    """Warp every path (N, W + 1, 2) so that all UAVs hold `hold_s` (rounded up to whole slots)
    at each POP boundary of `pop_slots` (any order), see the module note.

    Where any UAV turns, the plan keeps its time (the warp does not speed a turn up).
    Raises InfeasibleError when the time won back needs more than max_speed_mps or the holds do
    not fit in the mission period."""
    pos = np.asarray(positions_m, float)
    n_uav, nb, _ = pos.shape
    w = nb - 1
    t_total = w * slot_s
    pops = np.unique(np.asarray(pop_slots, int))
    pops = pops[(pops > 0) & (pops < w)]  # a POP at either end is a rest already
    hold_slots = max(1, math.ceil(hold_s / slot_s - 1e-9))
    hold = hold_slots * slot_s
    a_r, j_r = RAMP_SHARE * accel_mps2, RAMP_SHARE * jerk_mps3
    k = pops.size
    vel = np.diff(pos, axis=1) / slot_s  # (N, W, 2)
    speed = np.linalg.norm(vel, axis=-1)
    if k == 0 or hold_s <= 0.0:
        return HoldWarp(
            positions_m=pos, sensor_per_slot=np.asarray(sensor_per_slot), pop_slots=np.asarray(pop_slots, int),
            speed_levels_mps=np.array([float(speed.max())]), max_speed_mps=float(speed.max()), hold_s=0.0,
        )
    v_slot = speed.max(axis=0)  # the fastest UAV in every slot
    # A slot sped up r times has r^2 times its acceleration: the plan's own speed changes (the
    # start, the landing, turns) are sped up no more than the ramps' share of the limit allows.
    acc = np.zeros((n_uav, w))
    acc[:, 1:] = np.linalg.norm(np.diff(vel, axis=1), axis=-1) / slot_s
    acc[:, :-1] = np.maximum(acc[:, :-1], acc[:, 1:])
    acc[:, 0] = np.maximum(acc[:, 0], np.linalg.norm(vel[:, 0], axis=-1) * 2 / slot_s)  # from rest
    acc[:, -1] = np.maximum(acc[:, -1], np.linalg.norm(vel[:, -1], axis=-1) * 2 / slot_s)  # to rest
    a_slot = acc.max(axis=0)
    rate_cap = np.sqrt(a_r / np.maximum(a_slot, 1e-9)) if math.isfinite(a_r) else np.full(w, math.inf)
    # Nor a turn: where any UAV turns, the plan keeps its time.
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    turn = np.abs((np.diff(heading, axis=1) + np.pi) % (2 * np.pi) - np.pi)
    turn[np.linalg.norm(vel[:, 1:], axis=-1) < 0.5] = 0.0  # hovering: no heading to speak of
    turning = np.zeros(w, bool)
    turning[1:] |= (turn > TURN_RAD).any(axis=0)
    turning[:-1] |= (turn > TURN_RAD).any(axis=0)
    rate_cap = np.where(turning, np.minimum(rate_cap, 1.0), rate_cap)
    sigma = pops * slot_s
    v_pop = _pop_speeds_mps(speed, pops)
    bounds = np.concatenate([[0.0], sigma, [t_total]])
    # Plan time beyond its ends that a segment's ramps can read rate caps at: a ramp spans at
    # most RATE_MAX times its duration, and none is longer than the one to the speed cap (the
    # duration grows with the speed change; the levels tried lie between these two).
    top_mps = max(max_speed_mps, float(v_slot.max()) * RATE_MIN)
    reach_s = RATE_MAX * ramp_duration_s(top_mps, a_r, j_r)[0] + slot_s
    window = [
        (max(0, math.floor((bounds[i] - reach_s) / slot_s) - 1), min(w, math.ceil((bounds[i + 1] + reach_s) / slot_s) + 1))
        for i in range(k + 1)
    ]
    made: dict[tuple[int, bytes], _Segment] = {}

    def segment(i: int, rate_cap: np.ndarray) -> _Segment:
        """Segment i under these rate caps: the one made before (with its remembered profiles)
        when the caps it can read are unchanged. The acceleration repair below lowers the caps
        of a few slots and warps again; the other segments' bisections are then the same."""
        lo_w, hi_w = window[i] if _REUSE_SEGMENTS else (0, w)
        key = (i, rate_cap[lo_w:hi_w].tobytes())
        if key not in made:
            # The mission's ends are rests too: the optimiser's paths leave the launch point and reach the
            # landing point faster than a copter starts and stops, so the ends are ramped (None: `_end_ramp`).
            made[key] = _Segment(
                bounds[i], bounds[i + 1], v_slot, slot_s, v_pop[i - 1] if i > 0 else None, v_pop[i] if i < k else None, a_r, j_r, rate_cap
            )
        return made[key]

    def warp_with(rate_cap: np.ndarray) -> HoldWarp:
        segs = [segment(i, rate_cap) for i in range(k + 1)]
        lo, hi = float(v_slot.max()) * RATE_MIN, max_speed_mps
        whole = _Total(segs, k * hold)
        short = [sg for sg in segs if not math.isfinite(sg.duration_s(hi))]
        if short:
            raise InfeasibleError(
                f"POP holds: plan time {short[0].s_a:g}-{short[0].s_b:g} s between two holds is too short for a stop and a "
                "start at uavs.max_accel_mps2; lower positioning.pop_hold_s or add time slots"
            )
        if whole.duration_s(hi) > t_total:
            need = whole.duration_s(hi)
            raise InfeasibleError(
                f"POP holds: {k} holds of {hold:g} s and the stops into them need {need - t_total:.1f} s more than the "
                f"{t_total:g} s mission has at {max_speed_mps:g} m/s (the vehicle profile's share of uavs.max_speed_mps); lower positioning.pop_hold_s, "
                "raise optimiser.speed_share's headroom (a lower share) or add time slots"
            )
        level = _level_for(whole, t_total, lo, hi) if whole.duration_s(lo) > t_total else lo
        # The holds on whole slots, then every segment's own level to fill exactly its slots.
        ends = np.cumsum([sg.duration_s(level) for sg in segs[:-1]]) + hold * np.arange(1, k + 1)
        # Each hold ends on a whole slot. Rounding the ends to the nearest slot can take half a
        # slot from a segment that already flies at the cap (a short one between two close POPs),
        # so every segment keeps at least the slots it needs at the cap, counted from both ends.
        need = np.array([math.ceil(sg.duration_s(hi) / slot_s - 1e-9) for sg in segs])
        # latest end slot of hold i: every later segment at its need, every later hold
        latest = w + hold_slots - np.cumsum((need + hold_slots)[::-1][:-1])[::-1]
        theta = np.empty(k)
        prev = 0
        for i in range(k):
            earliest = prev + need[i] + hold_slots
            slot = min(max(round(ends[i] / slot_s), earliest), latest[i])
            if slot < earliest:
                raise InfeasibleError(
                    f"POP holds: {k} holds of {hold:g} s on whole slots of {slot_s:g} s and the stops into them do not fit "
                    f"the {t_total:g} s mission at {max_speed_mps:g} m/s (the vehicle profile's share of uavs.max_speed_mps); "
                    "lower positioning.pop_hold_s or add time slots"
                )
            theta[i] = slot * slot_s
            prev = slot
        starts = np.concatenate([[0.0], theta])
        stops = np.concatenate([theta - hold, [t_total]])
        levels = np.empty(k + 1)
        for i, sg in enumerate(segs):
            span = stops[i] - starts[i]
            if sg.duration_s(hi) > span + 1e-9:
                raise InfeasibleError(
                    f"POP holds: plan time {sg.s_a:g}-{sg.s_b:g} s needs more than its {span:g} s at {max_speed_mps:g} m/s (the vehicle profile's share of uavs.max_speed_mps); "
                    "lower positioning.pop_hold_s or add time slots"
                )
            levels[i] = _level_for(sg, span, lo, hi) if sg.duration_s(lo) > span else lo
        t_new = np.arange(nb) * slot_s
        s_new = np.empty(nb)
        for i, sg in enumerate(segs):
            sel = (t_new >= starts[i] - 1e-9) & (t_new <= stops[i] + 1e-9)
            s_new[sel] = sg.clock(levels[i], starts[i], t_new[sel])
            if i < k:
                held = (t_new >= stops[i] - 1e-9) & (t_new <= theta[i] + 1e-9)
                s_new[held] = sigma[i]
        s_new = np.clip(np.maximum.accumulate(s_new), 0.0, t_total)
        s_new[0], s_new[-1] = 0.0, t_total
        plan_t = np.arange(nb) * slot_s
        new_pos = np.stack([np.column_stack([np.interp(s_new, plan_t, pos[n, :, 0]), np.interp(s_new, plan_t, pos[n, :, 1])]) for n in range(n_uav)])
        # The schedule: the plan slot at the middle of each new slot (during a hold, the slot before the POP).
        mid = 0.5 * (s_new[1:] + s_new[:-1])
        old_slot = np.clip(np.ceil(mid / slot_s - 1e-9).astype(int) - 1, 0, w - 1)
        sched = np.asarray(sensor_per_slot)[old_slot]
        top = float(np.linalg.norm(np.diff(new_pos, axis=1), axis=-1).max() / slot_s)
        where = {int(p): int(round(th / slot_s)) for p, th in zip(pops, theta)}
        new_pops = np.array([where.get(int(p), int(p)) for p in np.asarray(pop_slots, int)])
        return HoldWarp(
            positions_m=new_pos, sensor_per_slot=sched, pop_slots=new_pops, speed_levels_mps=levels,
            max_speed_mps=top, hold_s=hold, plan_clock_s=s_new,
        )

    # A slot sped up r times has r^2 times its acceleration, and a ramp adds its own: where the
    # two meet (a ramp out of the launch into the paths' own start) the sum can pass the limit.
    # Such slots get a lower rate cap and the warp is made again, a few times at most.
    result = warp_with(rate_cap)
    if math.isfinite(accel_mps2):
        for _ in range(ACCEL_REPAIRS):
            vel_new = np.diff(result.positions_m, axis=1) / slot_s
            acc_new = np.zeros((n_uav, w))
            acc_new[:, 1:] = np.linalg.norm(np.diff(vel_new, axis=1), axis=-1) / slot_s
            over = acc_new.max(axis=0) > accel_mps2 * (1.0 + 1e-6)
            if not over.any():
                break
            # The plan slots the faster of the two new slots flies: slowing the slower one (or the
            # slot after a hold, which times the ramp out of it) makes the step larger, not smaller.
            v_top = np.linalg.norm(vel_new, axis=-1).max(axis=0)
            j = np.flatnonzero(over)
            faster = np.where(v_top[j] >= v_top[np.maximum(j - 1, 0)], j, np.maximum(j - 1, 0))
            clock = result.plan_clock_s
            bad = np.unique(np.concatenate([
                np.arange(int(np.floor(clock[f] / slot_s)), int(np.ceil(clock[f + 1] / slot_s - 1e-9)) + 1) for f in faster
            ]).clip(0, w - 1))
            bad = np.setdiff1d(bad, np.concatenate([pops - 1, pops]))
            if bad.size == 0:
                break
            factor = np.sqrt(accel_mps2 / acc_new.max(axis=0)[over].max()) * 0.95
            rate_cap = rate_cap.copy()
            current = np.minimum(rate_cap[bad], RATE_MAX)
            rate_cap[bad] = np.maximum(current * factor, RATE_MIN)
            try:
                result = warp_with(rate_cap)
            except InfeasibleError:
                break  # no room for a gentler start: keep the last warp
    return result


class _Total:
    """All segments as one, for the common level's bisection."""

    def __init__(self, segs: list[_Segment], holds_s: float) -> None:
        self.segs, self.holds_s = segs, holds_s

    def duration_s(self, level: float) -> float:
        return sum(sg.duration_s(level) for sg in self.segs) + self.holds_s


__all__ = ["RATE_MAX", "RATE_MIN", "RAMP_SHARE", "HoldWarp", "ramp_duration_s", "scurve_fraction", "warp_for_holds"]
