"""Vehicle profiles: how a kind of vehicle flies a plan, in one place.

A plan is flown by an autopilot, and what the planner leaves for it, how the exporter writes its
missions, how the mock flies them and what the flight checks allow all depend on which one. The
scenario names it (`uavs.profile`); the presets choose it. Two are known:

- `paper`: flies as written. Waypoints at the plan's points and times, each leg at its planned
  speed, no onboard help: the paper's model, and any vehicle that follows a mission exactly.
- `arducopter`: ArduCopter in AUTO, keeping the plan's clock onboard. Waypoint legs alone cannot
  do that: ArduCopter plans each leg's jerk-limited S-curve as the leg starts and slows at short
  legs and corners, so open-loop missions drift seconds off the plan (mission.export.copter_legs
  is that law, which the mock flies for waypoint missions). Instead the exporter writes the
  planned times into the mission as timing marks after a NAV_SCRIPT_TIME, and
  `wsn_timekeeper.lua` flies the timed path as moving position targets (mission.ardupilot), so
  every UAV is where the plan has it when the plan has it, holds at each POP until its time, and
  leaves with the others. The plan leaves it speed to catch up with: the POP-hold re-timing flies
  no faster than `plan_speed_share` of `uavs.max_speed_mps`. It needs finite acceleration and jerk
  limits (the holds are ramped with them). It is started as a real fleet is: GUIDED, arm,
  take-off, then MISSION_START to all (t = 0 is the switch to AUTO).
"""

from __future__ import annotations

from dataclasses import dataclass

from mission.errors import ScenarioError

#: The mock's along-track laws (sitl_mock.flight): the mission's speeds as written, or ArduCopter's.
LEG_MODELS = ("as-written", "arducopter")


@dataclass(frozen=True, kw_only=True)
class VehicleProfile:
    """What the planner, exporter, mock and checks need to know about the flying vehicle.

    jerk_limited: the vehicle starts and stops along jerk-limited ramps, so the scenario must give
    finite uavs.max_accel_mps2 and uavs.max_jerk_mps3 (the POP holds are ramped with them).
    timekeeping: the missions carry timing marks and the vehicle runs the time-keeper script.
    plan_speed_share: share of uavs.max_speed_mps the plan may fly after its POP-hold re-timing;
    the rest is the time-keeper's headroom to win back lateness.
    track_slack_s: the time-keeper's NAV_SCRIPT_TIME times out this long (s) after the planned
    landing: the bound on a flight that falls behind, and how long a vehicle without the script
    hovers before it flies the waypoints untimed.
    leg_model: the mock's default along-track law for this vehicle's waypoint legs (LEG_MODELS).
    """

    name: str
    jerk_limited: bool
    timekeeping: bool
    plan_speed_share: float
    track_slack_s: float
    leg_model: str


PROFILES: dict[str, VehicleProfile] = {
    "paper": VehicleProfile(
        name="paper",
        jerk_limited=False,
        timekeeping=False,
        plan_speed_share=1.0,
        track_slack_s=0.0,
        leg_model="as-written",
    ),
    "arducopter": VehicleProfile(
        name="arducopter",
        jerk_limited=True,
        timekeeping=True,
        plan_speed_share=0.92,
        track_slack_s=30.0,
        leg_model="arducopter",
    ),
}


def vehicle_profile(name: str) -> VehicleProfile:
    """The profile called `name`; ScenarioError naming the known ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ScenarioError(f"uavs.profile: unknown vehicle profile {name!r}; choose from {', '.join(PROFILES)}") from None


__all__ = ["LEG_MODELS", "PROFILES", "VehicleProfile", "vehicle_profile"]
