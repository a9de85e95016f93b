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

from collections.abc import Sequence
from dataclasses import dataclass

from mission.export.copter_legs import (  # noqa: F401 - re-exported: the law lives in mission
    CopterLegs,
    braking_speed_mps,
    leg_peak_mps,
    speed_for_stop_mps,
    stop_distance_m,
)
from sitl_mock.flight import AlongTrack, LegAhead


@dataclass(kw_only=True)
class ArduCopterLegModel(CopterLegs):
    """A LegModel flying like ArduCopter's AUTO (see the module note). The fields are what
    parameters set: accel_mps2 = WPNAV_ACCEL / 100, jerk_mps3 = WPNAV_JERK, speed_cap_mps =
    top_speed_mps(ANGLE_MAX / 100). The law is mission.export.copter_legs.CopterLegs (the
    exporter times missions with it); this adapts it to the flight model's LegModel."""

    def advance(self, state: AlongTrack, path: Sequence[LegAhead], dt_s: float) -> AlongTrack:
        v, a, h = self.step(state.speed_mps, path, dt_s)
        return AlongTrack(speed_mps=v, accel_mps2=a, duration_s=h)
