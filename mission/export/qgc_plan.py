"""QGroundControl `.plan` files (JSON): the mission as QGC, MAVSDK and others import it.

Layout (QGC developer guide, "Plan File Format"): fileType "Plan", version 1, groundStation,
mission {version 2, firmwareType (MAV_AUTOPILOT), vehicleType (MAV_TYPE), cruiseSpeed,
hoverSpeed, plannedHomePosition [lat, lon, alt AMSL], items}, geoFence, rallyPoints.

The home is `plannedHomePosition`, not an item: `items` are the mission's items 1..n-1 as
SimpleItems (autoContinue, command, doJumpId = seq, frame, params [p1..p4, lat, lon, alt]).
The optional per-item keys Altitude / AltitudeMode / AMSLAltAboveTerrain are left out: QGC then
takes the altitude mode from the frame, and it validates those keys strictly when present.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mission.errors import PlanFileError
from mission.fileio import read_text, write_atomic
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MissionItem, deg_to_e7

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_QUADROTOR = 2


def qgc_plan_dict(items: Sequence[MissionItem], *, ground_station: str = "wsn-mission") -> dict[str, Any]:
    """The .plan document for a mission whose item 0 is the home (ArduPilot convention)."""
    if not items:
        raise ValueError("a mission needs at least its home item")
    home = items[0]
    speeds = [it.param2 for it in items if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0]
    # QGC estimates times with hoverSpeed until the first speed change; use the first commanded
    # speed (cruiseSpeed is for fixed wings, set alike so either estimate agrees).
    first_speed = speeds[0] if speeds else 5.0
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": ground_station,
        "mission": {
            "version": 2,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "vehicleType": MAV_TYPE_QUADROTOR,
            "cruiseSpeed": first_speed,
            "hoverSpeed": first_speed,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.z],
            "items": [_simple_item(it) for it in items[1:]],
        },
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
    }


def _simple_item(it: MissionItem) -> dict[str, Any]:
    params = [it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z]
    return {
        "autoContinue": bool(it.autocontinue),
        "command": it.command,
        "doJumpId": it.seq,
        "frame": it.frame,
        # QGC writes NaN ("use the default") as null.
        "params": [None if math.isnan(p) else p for p in params],
        "type": "SimpleItem",
    }


def format_qgc_plan(items: Sequence[MissionItem]) -> str:
    return json.dumps(qgc_plan_dict(items), indent=4, allow_nan=False) + "\n"


def write_qgc_plan(path: str | os.PathLike[str], items: Sequence[MissionItem]) -> Path:
    """Write `items` (item 0 = home) as a QGC .plan file, atomically."""
    return write_atomic(path, format_qgc_plan(items))


def parse_qgc_plan(text: str, *, source: str = "<plan>") -> list[MissionItem]:
    """Items (home first, as item 0) from a .plan file of SimpleItems. PlanFileError if malformed."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(f"{source}:{exc.lineno}: not JSON ({exc.msg})") from None
    try:
        if doc.get("fileType") != "Plan":
            raise PlanFileError(f"{source}: fileType is {doc.get('fileType')!r}, expected 'Plan'")
        mission = doc["mission"]
        lat, lon, alt = (float(v) for v in mission["plannedHomePosition"])
        items = [MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt)]
        for k, raw in enumerate(mission["items"], start=1):
            if raw.get("type") != "SimpleItem":
                raise PlanFileError(f"{source}: mission.items[{k - 1}] is a {raw.get('type')!r}; only SimpleItems are read")
            p = [math.nan if v is None else float(v) for v in raw["params"]]
            if len(p) != 7:
                raise PlanFileError(f"{source}: mission.items[{k - 1}] has {len(p)} params, expected 7")
            items.append(
                MissionItem(
                    seq=k,
                    command=int(raw["command"]),
                    frame=int(raw["frame"]),
                    param1=p[0],
                    param2=p[1],
                    param3=p[2],
                    param4=p[3],
                    x=deg_to_e7(p[4]),
                    y=deg_to_e7(p[5]),
                    z=p[6],
                    autocontinue=1 if raw.get("autoContinue", True) else 0,
                )
            )
        return items
    except PlanFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise PlanFileError(f"{source}: malformed plan file ({type(exc).__name__}: {exc})") from None


def read_qgc_plan(path: str | os.PathLike[str]) -> list[MissionItem]:
    p = Path(path)
    text = read_text(p, "plan file")
    return parse_qgc_plan(text, source=str(p))
