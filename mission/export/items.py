"""Plan -> one MAVLink mission (a list of MissionItem) per UAV, per docs/design.md (The mission on the wire).

Layout of every UAV's mission (seq: item):

    0        home: NAV_WAYPOINT, frame GLOBAL, the UAV's launch point, altitude AMSL (ArduPilot
             overwrites it with its own home on upload; other readers take it as the home)
    1..      a vehicle that keeps time onboard (mission.profile): NAV_SCRIPT_TIME, command 1,
             timeout the mission period plus the profile's slack, in pieces of at most 255 s
             (AP_Mission keeps the timeout in a byte): wsn_timekeeper.lua flies the timed path
             below from here, and moves the mission on to NAV_LAND at the end
    .        NAV_TAKEOFF to the scenario altitude at the launch point
    .        NAV_WAYPOINT at the launch point: the mission start, t = 0 (every UAV at altitude;
             a NAV_LOITER_TIME instead when the UAV starts by hovering)
    ...      per kept point: [DO_CHANGE_SPEED for the leg into it, when the speed changes]
             [the time-keeper's timing mark] NAV_WAYPOINT (pass-through) or NAV_LOITER_TIME
             (hover, whole seconds), then UAV 1's wake-up command(s) for the windows opening there
    n - 2    NAV_WAYPOINT at the landing point, t = T (or the last loiter when it ends hovering)
    n - 1    NAV_LAND at the landing point

A timing mark is a DO_SEND_SCRIPT_MESSAGE with param1 = 0, param2 = the planned arrival at the
navigation item after it and param3 = the planned departure (s of mission time). The waypoints
are what a vehicle without the script flies (untimed, once the NAV_SCRIPT_TIME has timed out).

Navigation items use frame GLOBAL_RELATIVE_ALT; commands without a position use frame MISSION
(2), as ArduPilot's own missions do (it ignores their frame).

Timing: ArduPilot runs the DO commands that follow a NAV command once that NAV command is done:
after a waypoint when it is reached, after a loiter when its time is up. So a wake-up sits right
after the item the vehicle completes at the window's start; a window that opens as a hover
begins gets a waypoint, the wake-up, then the loiter. (wsn_wakeup.lua opens the windows by the
mission clock from param3 instead, so a tracked vehicle, which runs none of these items, wakes
the sensors on time.)

Wake-up commands (UAV 1 only):
- "script": MAV_CMD_DO_SEND_SCRIPT_MESSAGE (217), param1 = sensor id, param2 = window length s,
  param3 = planned window start s (the payload script opens the window then, on its own clock).
- "relay": DO_SET_RELAY, param1 = relay instance sensor - 1, param2 = 1 at the window's start
  and 0 at its end (so window ends are kept points too). At most 16 sensors (RELAY1..16).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from mission.ardupilot import TIMING_MARK_ID, TRACK_COMMAND
from mission.errors import ExportError
from mission.export.target import off_tangent_knots, timed_points
from mission.export.thinning import ThinnedPath, Tolerances, thin_path
from mission.geo import LocalFrame, deg_to_e7_array
from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_SCRIPT_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    MissionItem,
)
from mission.plan import Plan, WakeWindow

WAKEUP_COMMANDS = ("script", "relay")
MAX_RELAYS = 16  # ArduPilot RELAY1..RELAY16
#: Rounds of keeping more points for the time-keeper's tangents: each halves the legs beside the
#: knots still off, so a leg of 2^k slots is split down in k rounds.
_TANGENT_ROUNDS = 10


@dataclass(frozen=True, kw_only=True)
class UavMission:
    """One UAV's mission and what the exporter knows about it that the items do not carry.

    planned_s[i] is the plan's time for item i: arrival for NAV items (for a loiter, its
    arrival; `planned_depart_s` has its departure), the planned firing time for DO items, None
    for home and take-off. `path` is the thinning result (kept points and their errors)."""

    uav_id: int
    role: str
    items: tuple[MissionItem, ...]
    planned_s: tuple[float | None, ...]
    planned_depart_s: tuple[float | None, ...]
    path: ThinnedPath
    wakeup_seq: dict[int, int]  # index of the window in Plan.wake_windows() -> seq of its wake-up item


def _e7(frame: LocalFrame, xy_m: np.ndarray) -> np.ndarray:
    """Local metres (..., 2) -> int64 (..., 2) [lat_e7, lon_e7], rounded."""
    return deg_to_e7_array(frame.to_wgs84(xy_m))


def wire_positions_m(frame: LocalFrame, xy_m: np.ndarray) -> np.ndarray:
    """Where the vehicle will really be sent: local metres after the round trip through MAVLink's
    1e-7 degree integers (at most 6 mm away)."""
    return frame.to_local(_e7(frame, xy_m) / 1e7)


def build_missions(
    plan: Plan,
    *,
    wakeup_command: str = "script",
    tolerances: Tolerances = Tolerances(),
    thin: bool = True,
    timekeeping: bool | None = None,
) -> tuple[UavMission, ...]:
    """Every UAV's mission, UAV 1 first. thin=False keeps one waypoint a slot (for comparison).

    A vehicle profile that keeps time onboard (the arducopter profile, mission.profile) gets the
    time-keeper's missions: NAV_SCRIPT_TIME first, then every timed point after its timing mark
    (`timekeeping` overrides the profile, for comparisons). The path is thinned with `tolerances`
    either way: a tracked path is flown as timed however dense it is.

    Raises ExportError for an unknown wake-up command, relay mode with more than 16 sensors, or a
    POP outside the plan's slots."""
    if wakeup_command not in WAKEUP_COMMANDS:
        raise ExportError(f"unknown wake-up command {wakeup_command!r} (choose from {', '.join(WAKEUP_COMMANDS)})")
    if wakeup_command == "relay" and len(plan.sensors) > MAX_RELAYS:
        raise ExportError(
            f"the relay wake-up drives one relay per sensor and ArduPilot has {MAX_RELAYS}; "
            f"this plan has {len(plan.sensors)} sensors (use the script wake-up)"
        )
    frame = LocalFrame.at(plan.scenario.area.home)
    times = plan.times_s()
    windows = plan.wake_windows()
    pops = []
    for s in plan.sensors:
        if s.pop is None:
            continue
        if not 0 <= s.pop.slot <= plan.slots:
            raise ExportError(f"sensor {s.id}: POP at slot boundary {s.pop.slot}, outside 0..{plan.slots}")
        pops.append(s.pop.slot)
    # Never command faster than the scenario allows or than the plan itself flies.
    cap = max(plan.scenario.uavs.max_speed_mps, max(u.max_speed_mps for u in plan.uavs))
    profile = plan.scenario.vehicle
    marks = profile.timekeeping if timekeeping is None else timekeeping
    out = []
    for n, uav in enumerate(plan.uavs):
        collector = n == 0
        # Boundary -> DO items due there: (planned time, item without seq, window index or None).
        due: dict[int, list[tuple[MissionItem, int | None]]] = defaultdict(list)
        if collector:
            for k, w in enumerate(windows):
                due[w.first_slot - 1].append((_wakeup_item(w, wakeup_command, on=True), k))
                if wakeup_command == "relay":
                    due[w.last_slot].append((_wakeup_item(w, wakeup_command, on=False), None))
        forced = set(pops) | set(due)
        points = uav.positions_m
        wire = wire_positions_m(frame, points)
        for _ in range(_TANGENT_ROUNDS):
            path = thin_path(points, wire, times, forced, speed_cap_mps=cap, tolerances=tolerances, thin=thin)
            mission = _assemble(plan, frame, uav.id, uav.role, uav.altitude_m, path, due, times,
                                timing_marks=marks, track_slack_s=profile.track_slack_s)
            if not marks or not thin or math.isinf(tolerances.tangent_mps):
                break
            # The time-keeper flies a cubic through the kept points with chord tangents: where a
            # tangent is far off the plan's velocity, keep more of the plan's points there.
            more = off_tangent_knots(timed_points(mission.items, frame), wire, plan.slot_s, tolerances.tangent_mps) - forced
            if not more:
                break
            forced |= more
        out.append(mission)
    return tuple(out)


def _wakeup_item(w: WakeWindow, command: str, *, on: bool) -> MissionItem:
    if command == "script":
        return MissionItem(
            seq=0,
            command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
            frame=MAV_FRAME_MISSION,
            param1=float(w.sensor),
            param2=round(w.length_s, 6),
            param3=round(w.start_s, 6),
        )
    return MissionItem(
        seq=0,
        command=MAV_CMD_DO_SET_RELAY,
        frame=MAV_FRAME_MISSION,
        param1=float(w.sensor - 1),
        param2=1.0 if on else 0.0,
    )


def _assemble(
    plan: Plan,
    frame: LocalFrame,
    uav_id: int,
    role: str,
    altitude_m: float,
    path: ThinnedPath,
    due: dict[int, list[tuple[MissionItem, int | None]]],
    times: np.ndarray,
    *,
    timing_marks: bool = False,
    track_slack_s: float = 0.0,
) -> UavMission:
    alt = round(float(altitude_m), 6)
    verts = path.vertices
    e7 = _e7(frame, np.stack([v.position_m for v in verts]))
    launch, land = _e7(frame, plan.uavs[uav_id - 1].positions_m[[0, -1]])
    items: list[MissionItem] = []
    planned: list[float | None] = []
    planned_dep: list[float | None] = []
    wake_seq: dict[int, int] = {}

    def add(item: MissionItem, t: float | None, t_dep: float | None = None) -> None:
        items.append(item.with_seq(len(items)))
        planned.append(t)
        planned_dep.append(t if t_dep is None else t_dep)

    done: set[int] = set()

    def add_timed(item: MissionItem, t_arr: float, t_dep: float | None = None) -> None:
        # The time-keeper's mark goes first: it times the nav item after it.
        if timing_marks:
            add(_timing_mark(t_arr, t_arr if t_dep is None else t_dep), planned_dep[-1])
        add(item, t_arr, t_dep)

    def add_due(boundary: int) -> None:
        # A boundary can close one hover part and open the next: its commands go out once.
        if boundary in done:
            return
        done.add(boundary)
        for item, window in due.get(boundary, ()):
            if window is not None:
                wake_seq[window] = len(items)
            add(item, float(times[boundary]))

    home_alt = round(float(plan.scenario.area.home.alt_m), 6)
    add(MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=int(launch[0]), y=int(launch[1]), z=home_alt), None)
    if timing_marks:
        # The time-keeper flies the timed path below from the first item (wsn_timekeeper.lua):
        # the vehicle took off in GUIDED, and a take-off item first would hold it for most of a
        # second while the plan's clock runs. The timeout bounds the script's flight; without
        # the script the vehicle hovers that long and then flies the waypoints untimed. AP_Mission
        # keeps the timeout in a byte, so a longer mission takes several in a row: one times out,
        # the next begins, and the script flies on on the same clock.
        total = math.ceil(float(times[-1]) + track_slack_s)
        for timeout in _track_timeouts_s(total):
            add(MissionItem(seq=0, command=MAV_CMD_NAV_SCRIPT_TIME, frame=MAV_FRAME_MISSION, param1=float(TRACK_COMMAND), param2=float(timeout)), 0.0)
    add(MissionItem(seq=0, command=MAV_CMD_NAV_TAKEOFF, x=int(launch[0]), y=int(launch[1]), z=alt), None)
    for k, (v, (lat, lon)) in enumerate(zip(verts, e7)):
        if v.speed_mps is not None:
            # Set after the previous point is done, so it governs the leg into this one.
            t_set = float(times[verts[k - 1].depart_index]) if k else 0.0
            speed = MissionItem(
                seq=0, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=v.speed_mps, param3=-1.0
            )
            add(speed, t_set)
        t_arr = float(times[v.index])
        if not v.is_hover:
            add_timed(_nav(MAV_CMD_NAV_WAYPOINT, int(lat), int(lon), alt), t_arr)
            add_due(v.index)
            continue
        if due.get(v.index) and v.index not in done:
            # A window opening as the hover begins: reach the point, wake, then hold.
            add_timed(_nav(MAV_CMD_NAV_WAYPOINT, int(lat), int(lon), alt), t_arr)
            add_due(v.index)
        add_timed(_nav(MAV_CMD_NAV_LOITER_TIME, int(lat), int(lon), alt, param1=v.hold_s), t_arr, float(times[v.depart_index]))
        add_due(v.depart_index)
    last = verts[-1]
    if not last.is_hover and int(last.index) != int(plan.slots):  # pragma: no cover - thin_path ends at W
        raise AssertionError("the thinned path does not end at the last boundary")
    add_timed(MissionItem(seq=0, command=MAV_CMD_NAV_LAND, x=int(land[0]), y=int(land[1]), z=0.0), float(times[-1]))
    return UavMission(
        uav_id=uav_id,
        role=role,
        items=tuple(items),
        planned_s=tuple(planned),
        planned_depart_s=tuple(planned_dep),
        path=path,
        wakeup_seq=wake_seq,
    )


#: NAV_SCRIPT_TIME's longest timeout (s): AP_Mission stores it as a uint8.
MAX_SCRIPT_TIMEOUT_S = 255


def _track_timeouts_s(total_s: int) -> list[int]:
    """Timeouts (whole s, each at most MAX_SCRIPT_TIMEOUT_S) that add up to total_s, as even as can be."""
    n = max(1, math.ceil(total_s / MAX_SCRIPT_TIMEOUT_S))
    base, extra = divmod(int(total_s), n)
    return [base + (1 if i < extra else 0) for i in range(n)]


def _timing_mark(arrive_s: float, depart_s: float) -> MissionItem:
    """The time-keeper's schedule entry for the navigation item after it (wsn_timekeeper.lua):
    DO_SEND_SCRIPT_MESSAGE id 0 (sensor wake-ups use ids from 1), planned arrival and departure
    (s of mission time; a hold when they differ)."""
    return MissionItem(
        seq=0,
        command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
        frame=MAV_FRAME_MISSION,
        param1=float(TIMING_MARK_ID),
        param2=round(arrive_s, 3),
        param3=round(depart_s, 3),
    )


def _nav(command: int, lat_e7: int, lon_e7: int, alt_m: float, *, param1: float = 0.0) -> MissionItem:
    return MissionItem(
        seq=0, command=command, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT, param1=param1, x=int(lat_e7), y=int(lon_e7), z=alt_m
    )


__all__ = ["WAKEUP_COMMANDS", "UavMission", "build_missions", "wire_positions_m"]
