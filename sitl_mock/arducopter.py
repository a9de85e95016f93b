"""`ArduCopterLegModel`: the along-track speed of ArduCopter's AUTO waypoint navigation (AC_WPNav
with SCurves), reduced to what sets the flown time and the top speed.

What ArduCopter does (AC_WPNav, AP_Math/SCurve.cpp) and what is kept:

- Each leg is an S-curve: jerk-limited (WPNAV_JERK, 1 m/s^3 stock) up to WPNAV_ACCEL (2.5 m/s^2),
  computed from the origin to the destination as if the copter stopped there. With a next
  destination known ("fast waypoint") the next leg's S-curve starts while this one decelerates,
  so the two overlap and the speed through the waypoint is about the peak each leg reaches on its
  own: short legs are slow however fast they are commanded (8 m legs: 2.7 m/s). Kept as a speed
  limit per leg, the peak of a rest-to-rest jerk-limited profile over the leg's length
  (`leg_peak_mps`), times `leg_speed_factor` (fitted: the snap-limited S-curve is a little slower).
- Only the next destination is known, so the copter always keeps the ability to stop at the end
  of the next leg (the look-ahead horizon is one leg): a braking point at rest there.
- The speed is capped by the airframe (the lean limit ANGLE_MAX: 10.34 m/s at 30 degrees, see
  mission.export.params.top_speed_mps) whatever DO_CHANGE_SPEED asks; below the cap a
  DO_CHANGE_SPEED is flown.
- Corners: the S-curves blend around a pass-through waypoint with a bounded lateral acceleration;
  kept as a corner speed sqrt(accel * corner_radius_m / tan(turn / 2)) at the waypoint, for the
  turn_rad the flight model reports.

The motion is a jerk-limited speed tracker: the acceleration moves at no more than jerk_mps3
toward the value that reaches the allowed speed with zero acceleration (sqrt(2 j dv)), the
allowed speed being the lowest of the leg's limit and the jerk-limited braking curves of the
points ahead. Answers are short pieces of constant acceleration (at most `piece_s`), so the
flight model's exact integration samples a piecewise-linear speed; the jerk is what is
approximated, not the distance flown.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from mission.export.params import top_speed_mps
from sitl_mock.flight import AlongTrack, LegAhead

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
    distance_m. The profile is symmetric, so it covers (v + end) / 2 times its duration; that grows
    with v, and a bisection finds the root (30 halvings: micrometres per second)."""
    if end_mps <= 0.0:
        return min(speed_for_stop_mps(distance_m, accel_mps2, jerk_mps3), top_mps)
    lo, hi = 0.0, max(top_mps - end_mps, 0.0)

    def covers(dv: float) -> float:
        return (end_mps + 0.5 * dv) * _change_time_s(dv, accel_mps2, jerk_mps3)

    if covers(hi) <= distance_m:
        return end_mps + hi
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if covers(mid) <= distance_m:
            lo = mid
        else:
            hi = mid
    return end_mps + lo


@dataclass(kw_only=True)
class ArduCopterLegModel:
    """A LegModel flying like ArduCopter's AUTO (see the module note). The fields are what
    parameters set: accel_mps2 = WPNAV_ACCEL / 100, jerk_mps3 = WPNAV_JERK, speed_cap_mps =
    top_speed_mps(ANGLE_MAX / 100)."""

    accel_mps2: float = 2.5
    jerk_mps3: float = 1.0
    speed_cap_mps: float = field(default_factory=lambda: top_speed_mps(30.0))
    # Fitted on dense (legs 10 m falling to 8 m: SITL 2.70 m/s falling to 2.33, a trapezoidal-jerk
    # leg peaks at 2.92 and 2.52): ArduPilot's S-curves ramp the jerk itself (snap-limited), so
    # a leg peaks a little lower than the jerk-limited profile's.
    leg_speed_factor: float = 0.95
    # Fitted to thinned's flown time (the only flights with real corners): SITL slows to 5-6 m/s
    # through its sharpest turns.
    corner_radius_m: float = 2.0
    piece_s: float = 0.05  # longest answer while the acceleration changes (s)
    _accel: float = field(default=0.0, init=False, repr=False)
    _leg_length_m: float = field(default=0.0, init=False, repr=False)
    _last_remaining_m: float = field(default=-math.inf, init=False, repr=False)

    def reset(self) -> None:
        self._accel = 0.0
        self._leg_length_m = 0.0
        self._last_remaining_m = -math.inf

    def _leg_limit(self, leg: LegAhead, length_m: float) -> float:
        """A leg's speed: the commanded one, the airframe cap and what its S-curve reaches."""
        peak = self.leg_speed_factor * leg_peak_mps(length_m, self.accel_mps2, self.jerk_mps3)
        return min(leg.speed_mps, self.speed_cap_mps, peak)

    def _corner_mps(self, turn_rad: float) -> float:
        t = abs(turn_rad)
        if t < 1e-6:
            return math.inf
        return math.sqrt(self.accel_mps2 * self.corner_radius_m / math.tan(min(t, math.pi - 1e-3) / 2.0))

    def _current_length_m(self, remaining_m: float) -> float:
        """The current leg's whole length: what remained when it was first seen (a leg is asked
        about from its start, so a remaining length that grows is a new leg)."""
        if remaining_m > self._last_remaining_m + 1e-6:
            self._leg_length_m = remaining_m
        self._last_remaining_m = remaining_m
        return max(self._leg_length_m, remaining_m)

    def allowed_mps(self, path: Sequence[LegAhead]) -> float:
        """The speed allowed now: the current leg's limit, and the braking curves of the next
        waypoint (at the next leg's limit and the corner speed) and of a stop at the end of the
        next leg (or at the end of this one when it stops)."""
        if not path:
            return 0.0
        a, j, cap = self.accel_mps2, self.jerk_mps3, self.speed_cap_mps
        here = path[0]
        allowed = self._leg_limit(here, self._current_length_m(here.length_m))
        if here.stop_at_end or len(path) == 1:
            return min(allowed, braking_speed_mps(here.length_m, 0.0, a, j, cap))
        nxt = path[1]
        v_wp = min(self._leg_limit(nxt, nxt.length_m), self._corner_mps(here.turn_rad))
        allowed = min(allowed, braking_speed_mps(here.length_m, v_wp, a, j, cap))
        # The horizon: only the next destination is known, so the copter could stop at its end.
        return min(allowed, braking_speed_mps(here.length_m + nxt.length_m, 0.0, a, j, cap))

    def advance(self, state: AlongTrack, path: Sequence[LegAhead], dt_s: float) -> AlongTrack:
        a_max, j = self.accel_mps2, self.jerk_mps3
        v = state.speed_mps
        target = self.allowed_mps(path)
        a = self._accel
        if v <= 0.0 and a < 0.0:
            a = 0.0  # stopped at a stop: nothing left to brake
        dv = target - v
        if abs(dv) <= _ON_SPEED_MPS and abs(a) <= j * self.piece_s:
            self._accel = 0.0
            return AlongTrack(speed_mps=target, accel_mps2=0.0, duration_s=min(dt_s, self.piece_s))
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
        return AlongTrack(speed_mps=max(v_new, 0.0), accel_mps2=a_mean, duration_s=h)
