"""Plan -> one MAVLink mission (a list of MissionItem) per UAV, per docs/design.md (The mission on the wire).

Layout of every UAV's mission (seq: item):

    0        home: NAV_WAYPOINT, frame GLOBAL, the UAV's launch point, altitude AMSL (ArduPilot
             overwrites it with its own home on upload; other readers take it as the home)
    1        NAV_TAKEOFF to the scenario altitude at the launch point
    2        NAV_WAYPOINT at the launch point: the mission start, t = 0 (every UAV at altitude;
             a NAV_LOITER_TIME instead when the UAV starts by hovering)
    ...      per kept point: [DO_CHANGE_SPEED for the leg into it, when the speed changes]
             NAV_WAYPOINT (pass-through) or NAV_LOITER_TIME (hover, whole seconds), then
             UAV 1's wake-up command(s) for the windows opening there
    n - 2    NAV_WAYPOINT at the landing point, t = T (or the last loiter when it ends hovering)
    n - 1    NAV_LAND at the landing point

Navigation items use frame GLOBAL_RELATIVE_ALT; commands without a position use frame MISSION
(2), as ArduPilot's own missions do (it ignores their frame).

Timing: ArduPilot runs the DO commands that follow a NAV command once that NAV command is done:
after a waypoint when it is reached, after a loiter when its time is up. So a wake-up sits right
after the item the vehicle completes at the window's start; a window that opens as a hover
begins gets a waypoint, the wake-up, then the loiter.

Wake-up commands (UAV 1 only):
- "script": MAV_CMD_DO_SEND_SCRIPT_MESSAGE (217), param1 = sensor id, param2 = window length s,
  param3 = planned window start s (lets the payload script compare with its own clock).
- "relay": DO_SET_RELAY, param1 = relay instance sensor - 1, param2 = 1 at the window's start
  and 0 at its end (so window ends are kept points too). At most 16 sensors (RELAY1..16).
"""

from __future__ import annotations

import copy
import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from mission.errors import ExportError
from mission.export.copter_legs import copter_for
from mission.export.copter_thinning import copter_kept_points
from mission.export.copter_timing import POP_HOLD_S, pop_arrivals_s, retime_for_copter
from mission.export.thinning import (
    LOITER_RESOLUTION_S,
    MIN_COMMAND_SPEED_MPS,
    ThinnedPath,
    Tolerances,
    hover_runs,
    thin_path,
)
from mission.geo import LocalFrame, deg_to_e7_array
from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    MissionItem,
)
from mission.plan import Plan, WakeWindow

#: Thinning for a copter: a copter keeps speed only over legs of tens of metres, so curves are cut
#: by up to position_m; the kept points are chosen by mission.export.copter_thinning, and timing
#: is left to the copter timing (the greedy thinning's constant-speed time check would only add
#: waypoints, which slow a copter).
COPTER_TOLERANCES = Tolerances(position_m=5.0, time_s=math.inf, sync_m=math.inf)
#: (The kept points are not held within some metres of a copter flying each leg at one speed at
#: the planned times: 4 and 6 m were tried on the arducopter preset; each made more, shorter legs,
#: and the copters later and further off, range 87 and 51 m, separation 2.3 and 4.4 m.)

WAKEUP_COMMANDS = ("script", "relay")
MAX_RELAYS = 16  # ArduPilot RELAY1..RELAY16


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
    copter_tolerances: Tolerances = COPTER_TOLERANCES,
    pop_hold_s: float = POP_HOLD_S,
) -> tuple[UavMission, ...]:
    """Every UAV's mission, UAV 1 first. thin=False keeps one waypoint a slot (for comparison).

    With a finite uavs.max_accel_mps2 (a copter: the arducopter preset) the path is thinned with
    `copter_tolerances` (dense waypoints make a copter crawl) and every leg's speed is then set
    for ArduCopter's leg law (mission.export.copter_timing.retime_for_copter), with a hold of
    about pop_hold_s at every POP so the UAVs leave it together.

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
    copter_model = copter_for(plan.scenario.uavs.max_accel_mps2, plan.scenario.uavs.max_jerk_mps3)
    jobs = []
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
        if copter_model is not None and thin:
            # The kept points chosen for the copter's law (legs long enough to fly at speed),
            # then the greedy thinning only builds the legs between them.
            last = points.shape[0] - 1
            stops = forced | {0, last}
            runs = hover_runs(points, plan.slot_s, stops, radius_m=min(0.5, copter_tolerances.position_m / 2))
            forced = forced | copter_kept_points(
                points, times, stops | set(runs), runs, position_m=copter_tolerances.position_m - 0.05, model=copter_model, cap_mps=cap
            )
        path = thin_path(
            points,
            wire_positions_m(frame, points),
            times,
            forced,
            speed_cap_mps=cap,
            tolerances=copter_tolerances if copter_model is not None and thin else tolerances,
            thin=thin,
        )
        jobs.append((uav, path, due))
    paths = [p for _u, p, _d in jobs]
    if copter_model is not None:
        # Copter timing; POPs in time order get one common departure: the latest copter arrival
        # plus a whole second (never before the planned time), so the UAVs leave them together.
        depart: dict[int, float] = {}

        def retimed() -> list[ThinnedPath]:
            # A wake-up fires where its waypoint is reached: never aimed early (copter_timing).
            return [
                retime_for_copter(p, times, pops, model=copy.copy(copter_model), min_speed_mps=MIN_COMMAND_SPEED_MPS,
                                  command_cap_mps=cap, pop_hold_s=pop_hold_s, pop_depart_s=depart, keep_on_time=set(due))
                for p, (_u, _p, due) in zip(paths, jobs)
            ]

        timed = retimed()
        for slot in sorted(set(pops)):
            if all(v.is_hover for p in paths for v in p.vertices if v.index == slot):
                continue  # a hover of the plan for every UAV (POP holds): each leaves on its own time
            latest = max(pop_arrivals_s(p, [slot]).get(slot, -math.inf) for p in timed)
            if latest + LOITER_RESOLUTION_S > float(times[slot]) + 1e-9:
                depart[slot] = latest + LOITER_RESOLUTION_S
                timed = retimed()
        paths = timed
    out = []
    for (uav, _p, due), path in zip(jobs, paths):
        out.append(_assemble(plan, frame, uav.id, uav.role, uav.altitude_m, path, due, times))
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
            add(_nav(MAV_CMD_NAV_WAYPOINT, int(lat), int(lon), alt), t_arr)
            add_due(v.index)
            continue
        if due.get(v.index) and v.index not in done:
            # A window opening as the hover begins: reach the point, wake, then hold.
            add(_nav(MAV_CMD_NAV_WAYPOINT, int(lat), int(lon), alt), t_arr)
            add_due(v.index)
        add(_nav(MAV_CMD_NAV_LOITER_TIME, int(lat), int(lon), alt, param1=v.hold_s), t_arr, float(times[v.depart_index]))
        add_due(v.depart_index)
    last = verts[-1]
    if not last.is_hover and int(last.index) != int(plan.slots):  # pragma: no cover - thin_path ends at W
        raise AssertionError("the thinned path does not end at the last boundary")
    add(MissionItem(seq=0, command=MAV_CMD_NAV_LAND, x=int(land[0]), y=int(land[1]), z=0.0), float(times[-1]))
    return UavMission(
        uav_id=uav_id,
        role=role,
        items=tuple(items),
        planned_s=tuple(planned),
        planned_depart_s=tuple(planned_dep),
        path=path,
        wakeup_seq=wake_seq,
    )


def _nav(command: int, lat_e7: int, lon_e7: int, alt_m: float, *, param1: float = 0.0) -> MissionItem:
    return MissionItem(
        seq=0, command=command, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT, param1=param1, x=int(lat_e7), y=int(lon_e7), z=alt_m
    )


__all__ = ["WAKEUP_COMMANDS", "UavMission", "build_missions", "wire_positions_m"]
