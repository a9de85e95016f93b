"""A pure ArduCopter leg-timing model: how long ArduCopter's AUTO (AC_WPNav with S-curves) takes
to fly a sequence of pass-through legs, for the exporter's timing (mission must not import the
mock; sitl_mock.arducopter builds its flight-model leg model on `CopterLegs`, so both fly the
same law).

The law (see sitl_mock/arducopter.py for what ArduCopter does and what was fitted):
- a speed limit per leg: min(commanded speed, airframe cap, leg_speed_factor times the peak of a
  rest-to-rest jerk-limited profile over the leg's length);
- the jerk-limited braking curve to the next waypoint at the next leg's limit and corner speed;
- the look-ahead horizon of one leg: always able to stop at the end of the next leg;
- a jerk-limited speed tracker (WPNAV_JERK) up to WPNAV_ACCEL toward the lowest of these.

`fly_legs_s` integrates that tracker along a sequence of legs from rest, the way
sitl_mock.flight.FlightModel does (pieces of linear speed, each leg ended exactly where its
distance runs out), and returns the arrival time at the end of every leg.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol



def _stock_top_speed_mps() -> float:
    # Imported here: mission.export.params imports the exporter, which imports this module.
    from mission.export.params import top_speed_mps

    return top_speed_mps(30.0)


class LegLike(Protocol):
    """What the tracker reads of a leg ahead (sitl_mock.flight.LegAhead is one)."""

    @property
    def length_m(self) -> float: ...
    @property
    def speed_mps(self) -> float: ...
    @property
    def stop_at_end(self) -> bool: ...
    @property
    def turn_rad(self) -> float: ...


@dataclass(frozen=True, kw_only=True)
class CopterLeg:
    """One leg for `fly_legs_s`: length, commanded speed, whether the copter stops at its end
    (a hold, a loiter, the landing), heading change onto the next leg."""

    length_m: float
    speed_mps: float
    stop_at_end: bool = False
    turn_rad: float = 0.0


#: Speeds this close are equal (m/s): float round-off of the tracker.
_ON_SPEED_MPS = 1e-6


def stop_distance_m(v_mps: float, accel_mps2: float, jerk_mps3: float) -> float:
    """Distance of a jerk-limited stop from v at zero acceleration (symmetric S profile, so the
    mean speed is v / 2): v^2 / 2a + v a / 2j when full deceleration is reached, else v sqrt(v / j)."""
    v = max(v_mps, 0.0)
    if v >= accel_mps2 * accel_mps2 / jerk_mps3:
        return v * v / (2.0 * accel_mps2) + v * accel_mps2 / (2.0 * jerk_mps3)
    return v * math.sqrt(v / jerk_mps3)


def speed_for_stop_mps(distance_m: float, accel_mps2: float, jerk_mps3: float) -> float:
    """The highest speed from which a jerk-limited stop fits in distance_m (inverse of stop_distance_m)."""
    d = max(distance_m, 0.0)
    a, j = accel_mps2, jerk_mps3
    v_knee = a * a / j
    if d <= stop_distance_m(v_knee, a, j):
        return (d * d * j) ** (1.0 / 3.0)  # d = v^1.5 / sqrt(j)
    # v^2 / 2a + v a / 2j = d: the positive root.
    b = a / (2.0 * j)
    return (-b + math.sqrt(b * b + 2.0 * d / a)) * a


def leg_peak_mps(length_m: float, accel_mps2: float, jerk_mps3: float) -> float:
    """Peak speed of a rest-to-rest jerk-limited profile over length_m (half to speed up, half to stop)."""
    return speed_for_stop_mps(0.5 * length_m, accel_mps2, jerk_mps3)


def _change_time_s(dv_mps: float, accel_mps2: float, jerk_mps3: float) -> float:
    """Duration of a jerk-limited speed change of dv from and to zero acceleration."""
    if dv_mps >= accel_mps2 * accel_mps2 / jerk_mps3:
        return dv_mps / accel_mps2 + accel_mps2 / jerk_mps3
    return 2.0 * math.sqrt(max(dv_mps, 0.0) / jerk_mps3)


def braking_speed_mps(distance_m: float, end_mps: float, accel_mps2: float, jerk_mps3: float, top_mps: float) -> float:
    """The highest speed (at most top_mps) from which a jerk-limited slow-down reaches end_mps within
    distance_m. The profile is symmetric, so it covers (end + dv / 2) times its duration, which
    grows with dv = v - end; the root is closed-form: with full deceleration reached
    (dv >= a^2 / j) a quadratic in dv, below it a depressed cubic in sqrt(dv) with one real root
    (Cardano)."""
    if end_mps <= 0.0:
        return min(speed_for_stop_mps(distance_m, accel_mps2, jerk_mps3), top_mps)
    a, j, e = accel_mps2, jerk_mps3, end_mps
    d = max(distance_m, 0.0)
    dv_max = max(top_mps - e, 0.0)
    if (e + 0.5 * dv_max) * _change_time_s(dv_max, a, j) <= d:
        return e + dv_max
    knee = a * a / j
    if (e + 0.5 * knee) * _change_time_s(knee, a, j) <= d:
        # dv^2 / 2a + dv (a / 2j + e / a) + (e a / j - d) = 0
        b = a / (2.0 * j) + e / a
        c = e * a / j - d
        dv = (-b + math.sqrt(b * b - 2.0 * c / a)) * a
    else:
        # (e + x^2 / 2) 2 x / sqrt(j) = d with x = sqrt(dv): x^3 + 2 e x - d sqrt(j) = 0
        p, q = 2.0 * e, d * math.sqrt(j)
        r = math.sqrt(q * q / 4.0 + p**3 / 27.0)
        x = math.cbrt(q / 2.0 + r) + math.cbrt(q / 2.0 - r)
        dv = x * x
    return e + min(max(dv, 0.0), dv_max)


@dataclass(kw_only=True)
class CopterLegs:
    """A LegModel flying like ArduCopter's AUTO (see the module note). The fields are what
    parameters set: accel_mps2 = WPNAV_ACCEL / 100, jerk_mps3 = WPNAV_JERK, speed_cap_mps =
    top_speed_mps(ANGLE_MAX / 100)."""

    accel_mps2: float = 2.5
    jerk_mps3: float = 1.0
    speed_cap_mps: float = field(default_factory=lambda: _stock_top_speed_mps())
    # Fitted on dense (legs 10 m falling to 8 m: SITL 2.70 m/s falling to 2.33, a trapezoidal-jerk
    # leg peaks at 2.92 and 2.52): ArduPilot's S-curves ramp the jerk itself (snap-limited), so
    # a leg peaks a little lower than the jerk-limited profile's.
    leg_speed_factor: float = 0.95
    # Fitted corner by corner on thinned (the only flights with real corners: turns of 3-60
    # degrees), the speed at the closest approach to each waypoint: SITL keeps 9 m/s through
    # 15-20 degree turns and 4.6-5 m/s through 40-60 degrees; 5 m fits the stock parameters to
    # 0.58 m/s RMS over its 18 corners (2 m, fitted on the total time alone: 1.64, up to 3.8 m/s
    # slow), the one miss a 93 degree turn SITL takes at 1.6 m/s and this law at 3.7.
    corner_radius_m: float = 5.0
    # Fitted on the fleet flights (three copters on the arducopter preset's waypoint missions, 14
    # speed raises at pass-through waypoints): SITL reaches the middle of a raise 4.4-5.3 s after
    # the waypoint, this law without a lag 1.1-2.9 s after. ArduCopter plans the next leg's
    # S-curve while it flies this one, at the speed then in force; the DO_CHANGE_SPEED that runs
    # at the waypoint reaches the leg only once that S-curve is re-planned. Kept as the speed
    # through the waypoint held for raise_lag_s into the leg; a slower leg is not delayed (its
    # braking curve starts before the waypoint). 0 is no lag.
    raise_lag_s: float = 2.5
    # Fitted on the same flights' 15 POP holds: SITL stands 1.5-2 s longer than NAV_LOITER_TIME
    # says (a hold is a NAV_LOITER_TIME and a zero-length one after it), and begins AUTO about
    # 2 s after MISSION_START at the take-off altitude (a take-off and a waypoint where it already
    # is). ArduCopter completes a leg that ends at rest only when its S-curve has run out and the
    # copter has settled, so every NAV item ending at rest starts its hold (or completes) this
    # long after the copter arrives. The flight model applies it (FlightModel reads it).
    stop_settle_s: float = 0.85
    piece_s: float = 0.05  # longest answer while the acceleration changes (s)
    _accel: float = field(default=0.0, init=False, repr=False)
    _leg_length_m: float = field(default=0.0, init=False, repr=False)
    _last_remaining_m: float = field(default=-math.inf, init=False, repr=False)
    # The raise lag's state: time flown on the current leg, the speed it was entered at (inf from rest).
    _leg_t_s: float = field(default=0.0, init=False, repr=False)
    _entry_mps: float = field(default=math.inf, init=False, repr=False)
    _last_v_mps: float = field(default=0.0, init=False, repr=False)
    # (length, commanded speed) -> leg limit and turn -> corner speed: asked every piece, fixed per leg.
    _limits: dict[tuple[float, float], float] = field(default_factory=dict, init=False, repr=False, compare=False)
    _corners: dict[float, float] = field(default_factory=dict, init=False, repr=False, compare=False)

    def reset(self) -> None:
        self._accel = 0.0
        self._leg_length_m = 0.0
        self._last_remaining_m = -math.inf
        self._leg_t_s = 0.0
        self._entry_mps = math.inf
        self._last_v_mps = 0.0

    def _leg_limit(self, leg: LegLike, length_m: float) -> float:
        """A leg's speed: the commanded one, the airframe cap and what its S-curve reaches."""
        key = (length_m, leg.speed_mps)
        got = self._limits.get(key)
        if got is None:
            peak = self.leg_speed_factor * leg_peak_mps(length_m, self.accel_mps2, self.jerk_mps3)
            got = self._limits[key] = min(leg.speed_mps, self.speed_cap_mps, peak)
        return got

    def _corner_mps(self, turn_rad: float) -> float:
        got = self._corners.get(turn_rad)
        if got is None:
            t = abs(turn_rad)
            got = math.inf if t < 1e-6 else math.sqrt(self.accel_mps2 * self.corner_radius_m / math.tan(min(t, math.pi - 1e-3) / 2.0))
            self._corners[turn_rad] = got
        return got

    def _current_length_m(self, remaining_m: float) -> float:
        """The current leg's whole length: what remained when it was first seen (a leg is asked
        about from its start, so a remaining length that grows is a new leg)."""
        if remaining_m > self._last_remaining_m + 1e-6:
            self._leg_length_m = remaining_m
            self._leg_t_s = 0.0
            # From rest (the first leg after a reset, or after a stop) nothing is held.
            self._entry_mps = self._last_v_mps if self._last_v_mps > 0.0 else math.inf
        self._last_remaining_m = remaining_m
        return max(self._leg_length_m, remaining_m)

    def allowed_mps(self, path: Sequence[LegLike]) -> float:
        """The speed allowed now: the current leg's limit, and the braking curves of the next
        waypoint (at the next leg's limit and the corner speed) and of a stop at the end of the
        next leg (or at the end of this one when it stops)."""
        if not path:
            return 0.0
        a, j, cap = self.accel_mps2, self.jerk_mps3, self.speed_cap_mps
        here = path[0]
        allowed = self._leg_limit(here, self._current_length_m(here.length_m))
        if self._lagging():
            allowed = min(allowed, self._entry_mps)
        if here.stop_at_end or len(path) == 1:
            return min(allowed, braking_speed_mps(here.length_m, 0.0, a, j, cap))
        nxt = path[1]
        v_wp = min(self._leg_limit(nxt, nxt.length_m), self._corner_mps(here.turn_rad))
        allowed = min(allowed, braking_speed_mps(here.length_m, v_wp, a, j, cap))
        # The horizon: only the next destination is known, so the copter could stop at its end.
        return min(allowed, braking_speed_mps(here.length_m + nxt.length_m, 0.0, a, j, cap))

    def _lagging(self) -> bool:
        return self._leg_t_s < self.raise_lag_s and math.isfinite(self._entry_mps)

    def lag_left_s(self) -> float:
        """How long the speed through the last waypoint is still held (0: none)."""
        return self.raise_lag_s - self._leg_t_s if self._lagging() else 0.0

    def step(self, v_mps: float, path: Sequence[LegLike], dt_s: float) -> tuple[float, float, float]:
        """One answer of the tracker (see `_step`), never across the end of a raise lag (the
        speed allowed changes there)."""
        lag = self.lag_left_s() if path else 0.0
        v, a, h = self._step(v_mps, path, min(dt_s, lag) if lag > 0.0 else dt_s)
        self._leg_t_s += h
        self._last_v_mps = v
        return v, a, h

    def _step(self, v_mps: float, path: Sequence[LegLike], dt_s: float) -> tuple[float, float, float]:
        """One answer of the tracker from speed v_mps: (speed at its end, mean acceleration,
        duration <= dt_s); the speed is linear in time over it."""
        a_max, j = self.accel_mps2, self.jerk_mps3
        v = v_mps
        target = self.allowed_mps(path)
        a = self._accel
        if v <= 0.0 and a < 0.0:
            a = 0.0  # stopped at a stop: nothing left to brake
        dv = target - v
        if abs(dv) <= _ON_SPEED_MPS and abs(a) <= j * self.piece_s:
            self._accel = 0.0
            return target, 0.0, min(dt_s, self.piece_s)
        # The acceleration that, ramped to zero at the jerk limit, lands exactly on the target.
        a_want = math.copysign(min(a_max, math.sqrt(2.0 * j * abs(dv))), dv)
        h = min(dt_s, self.piece_s)
        a_new = a + max(-j * h, min(j * h, a_want - a))
        a_mean = 0.5 * (a + a_new)
        v_new = v + a_mean * h
        # Do not cross the target inside the piece (it would chatter around it).
        if (dv > 0.0 and v_new > target) or (dv < 0.0 and v_new < target):
            h = abs(dv / a_mean) if a_mean != 0.0 else h
            v_new, a_new = target, 0.0
        self._accel = a_new
        return max(v_new, 0.0), a_mean, h


class _Rest:
    """What remains of a leg (a LegLike): cheaper than dataclasses.replace in the inner loop."""

    __slots__ = ("length_m", "speed_mps", "stop_at_end", "turn_rad")

    def __init__(self, length_m: float, leg: LegLike) -> None:
        self.length_m = length_m
        self.speed_mps = leg.speed_mps
        self.stop_at_end = leg.stop_at_end
        self.turn_rad = leg.turn_rad


#: Pieces per leg before the integration gives up on a leg (a crawl that never arrives).
_MAX_PIECES_PER_LEG = 200_000


#: ArduCopter's stock WPNAV_JERK (m/s^3): the copter's jerk when the scenario sets none.
STOCK_JERK_MPS3 = 1.0


def copter_for(max_accel_mps2: float, max_jerk_mps3: float = math.inf) -> CopterLegs | None:
    """The leg law a scenario's UAVs fly: None without an acceleration limit (the paper's UAV,
    flown as written), else ArduCopter's at that WPNAV_ACCEL and the scenario's jerk (the stock
    WPNAV_JERK when it sets none, as the copter keeps it)."""
    if not math.isfinite(max_accel_mps2):
        return None
    jerk = max_jerk_mps3 if math.isfinite(max_jerk_mps3) else STOCK_JERK_MPS3
    return CopterLegs(accel_mps2=max_accel_mps2, jerk_mps3=jerk)


def fly_leg(
    model: CopterLegs, v_mps: float, leg: CopterLeg, ahead: Sequence[CopterLeg], trace: list[tuple[float, float]] | None = None
) -> tuple[float, float]:
    """Fly one leg from speed v_mps with `model` (its state moves on), the legs after it up to
    the first stop being `ahead`: (duration, speed at its end). Cruising (on speed, no
    acceleration) is skipped over in one piece as far as no braking curve is below the speed,
    which is what the tracker's 0.05 s pieces would fly there too. `trace`, given, gets
    (time, distance flown) at the end of every piece (from 0 on the leg)."""
    t = 0.0
    v = v_mps
    remaining = float(leg.length_m)
    pieces = 0
    while remaining > 1e-12:
        pieces += 1
        if pieces > _MAX_PIECES_PER_LEG:
            raise RuntimeError("copter leg model: a leg never ends")
        path = (_Rest(remaining, leg), *ahead)
        v1, a, h = model.step(v, path, model.piece_s)
        ds = 0.5 * (v + v1) * h
        if a == 0.0 and model._accel == 0.0 and abs(v1 - v) <= _ON_SPEED_MPS and v1 > 0.0 and ds < remaining:
            # Cruise: jump ahead while the speed allowed further on is still this one.
            jump = remaining - ds
            lag = model.lag_left_s()
            if lag > 0.0:
                jump = min(jump, lag * v1)  # the held speed lifts there
            while jump > 4.0 * ds:
                probe = copy.copy(model)
                if probe.allowed_mps((_Rest(remaining - ds - jump, leg), *ahead)) >= v1 - _ON_SPEED_MPS:
                    break
                jump *= 0.5
            else:
                jump = 0.0
            if jump > 0.0:
                model._last_remaining_m = remaining - ds - jump
                model._leg_t_s += jump / v1
                ds += jump
                h += jump / v1
        if ds < remaining:
            remaining -= ds
            v, t = v1, t + h
            if trace is not None:
                trace.append((t, leg.length_m - remaining))
            continue
        ta = _time_to_cover_s(remaining, v, v1, h)
        v = v + (v1 - v) * (ta / h) if h > 0.0 else v1
        if trace is not None:
            trace.append((t + ta, float(leg.length_m)))
        return t + ta, v
    return t, v


def fly_legs_s(legs: Sequence[CopterLeg], model: CopterLegs | None = None) -> list[float]:
    """Arrival time (s after the start, from rest) at the end of every leg of `legs`, flown in
    sequence by `model` (a default CopterLegs when None). The path the tracker sees is the rest
    of the current leg and the legs after it up to the first stop, as in the flight model; after
    a stop the copter starts again from rest (the model is reset)."""
    m = model if model is not None else CopterLegs()
    m.reset()
    out: list[float] = []
    t = 0.0
    v = 0.0
    for k, leg in enumerate(legs):
        ahead: list[CopterLeg] = []
        if not leg.stop_at_end:
            for nxt in legs[k + 1 :]:
                ahead.append(nxt)
                if nxt.stop_at_end:
                    break
        d, v = fly_leg(m, v, leg, ahead)
        t += d
        out.append(t)
        if leg.stop_at_end:
            v = 0.0
            m.reset()
    return out


def _time_to_cover_s(distance_m: float, v0: float, v1: float, h: float) -> float:
    """Root of v0 t + (v1 - v0) t^2 / (2 h) = distance_m in [0, h] (as the flight model's)."""
    if h <= 0.0 or distance_m <= 0.0:
        return 0.0
    k = (v1 - v0) / h
    disc = max(v0 * v0 + 2.0 * k * distance_m, 0.0)
    denom = v0 + math.sqrt(disc)
    return min(2.0 * distance_m / denom, h) if denom > 0.0 else h


__all__ = [
    "CopterLeg",
    "CopterLegs",
    "STOCK_JERK_MPS3",
    "braking_speed_mps",
    "copter_for",
    "fly_leg",
    "fly_legs_s",
    "leg_peak_mps",
    "speed_for_stop_mps",
    "stop_distance_m",
]
