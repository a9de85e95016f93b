"""QGroundControl `.plan` files (JSON): the mission as QGC, MAVSDK and others import it.

Layout (QGC developer guide, "Plan File Format"): fileType "Plan", version 1, groundStation,
mission {version 2, firmwareType (MAV_AUTOPILOT), vehicleType (MAV_TYPE), cruiseSpeed,
hoverSpeed, plannedHomePosition [lat, lon, alt AMSL], items}, geoFence, rallyPoints.

The home is `plannedHomePosition`, not an item: `items` are the mission's items 1..n-1 as
SimpleItems (autoContinue, command, doJumpId = seq, frame, params [p1..p4, lat, lon, alt]).
The optional per-item keys Altitude / AltitudeMode / AMSLAltAboveTerrain are left out: QGC then
takes the altitude mode from the frame, and it validates those keys strictly when present.

geoFence {version 2, circles [], polygons [{version 1, inclusion, polygon [[lat, lon], ...]}]}:
the site (inclusion) and the no-fly zones (exclusion) as QGC's QGCFencePolygon saves them, open
rings, in the order of the FENCE items (`mission.export.fence`). Latitudes and longitudes are the
items' 1e-7 degree integers / 1e7, so an importer that rounds them back (MAVSDK's
import_qgroundcontrol_mission: round(deg x 1e7)) gets the very items the vehicle is sent.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mission.errors import PlanFileError
from mission.export.fence import items_of_polygons
from mission.fileio import read_text, write_atomic
from mission.items import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MissionItem, deg_to_e7

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_QUADROTOR = 2
GEOFENCE_VERSION = 2  # GeoFenceController's; MAVSDK refuses any other
FENCE_POLYGON_VERSION = 1  # QGCFencePolygon's

#: A fence polygon as mission.export.fence.polygons_of_items gives it: (inclusion, lat/lon deg (K, 2)).
FencePolygonLatLon = tuple[bool, ArrayLike]


def qgc_plan_dict(
    items: Sequence[MissionItem], *, fence: Sequence[FencePolygonLatLon] = (), ground_station: str = "wsn-mission"
) -> dict[str, Any]:
    """The .plan document for a mission whose item 0 is the home (ArduPilot convention), with
    `fence` (polygons_of_items(fence_items(scenario))) as its geoFence."""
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
        "geoFence": geofence_dict(fence),
        "rallyPoints": {"points": [], "version": 2},
    }


def geofence_dict(fence: Sequence[FencePolygonLatLon]) -> dict[str, Any]:
    """The geoFence section: one QGCFencePolygon per (inclusion, lat/lon) polygon, in order."""
    polygons = []
    for k, (inclusion, latlon) in enumerate(fence):
        ll = np.asarray(latlon, dtype=float).reshape(-1, 2)
        if len(ll) < 3:
            raise ValueError(f"fence polygon {k} has {len(ll)} vertices; a polygon needs at least 3")
        # 7 decimals: the wire's 1e-7 degrees, and no float noise (x / 1e7 prints as it reads)
        polygon = [[round(float(lat), 7), round(float(lon), 7)] for lat, lon in ll]
        polygons.append({"inclusion": bool(inclusion), "polygon": polygon, "version": FENCE_POLYGON_VERSION})
    return {"circles": [], "polygons": polygons, "version": GEOFENCE_VERSION}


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


def format_qgc_plan(items: Sequence[MissionItem], *, fence: Sequence[FencePolygonLatLon] = ()) -> str:
    return json.dumps(qgc_plan_dict(items, fence=fence), indent=4, allow_nan=False) + "\n"


def write_qgc_plan(path: str | os.PathLike[str], items: Sequence[MissionItem], *, fence: Sequence[FencePolygonLatLon] = ()) -> Path:
    """Write `items` (item 0 = home) and `fence` as a QGC .plan file, atomically."""
    return write_atomic(path, format_qgc_plan(items, fence=fence))


def _plan_doc(text: str, source: str) -> dict[str, Any]:
    """The parsed JSON of a .plan file (fileType checked). PlanFileError if it is none."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(f"{source}:{exc.lineno}: not JSON ({exc.msg})") from None
    if not isinstance(doc, dict):
        raise PlanFileError(f"{source}: a JSON {type(doc).__name__}, expected a plan object with fileType 'Plan'")
    if doc.get("fileType") != "Plan":
        raise PlanFileError(f"{source}: fileType is {doc.get('fileType')!r}, expected 'Plan'")
    return doc


def parse_qgc_plan(text: str, *, source: str = "<plan>") -> list[MissionItem]:
    """Items (home first, as item 0) from a .plan file of SimpleItems. PlanFileError if malformed."""
    doc = _plan_doc(text, source)
    try:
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


def parse_qgc_fence(text: str, *, source: str = "<plan>") -> tuple[MissionItem, ...]:
    """The geoFence polygons of a .plan file as FENCE items (seq from 0; polygons_of_items turns
    them back into polygons). No geoFence, or one without polygons, is no fence. Circles are not
    read (the export writes none): PlanFileError names the first, as it does a malformed polygon."""
    doc = _plan_doc(text, source)
    fence = doc.get("geoFence")
    if fence is None:
        return ()
    try:
        if fence.get("version") != GEOFENCE_VERSION:
            raise PlanFileError(f"{source}: geoFence.version is {fence.get('version')!r}, expected {GEOFENCE_VERSION}")
        if fence.get("circles"):
            raise PlanFileError(f"{source}: geoFence.circles[0]: circular fences are not read; give the fence as polygons")
        polygons = []
        for k, raw in enumerate(fence.get("polygons", [])):
            where = f"{source}: geoFence.polygons[{k}]"
            if not isinstance(raw.get("inclusion"), bool):
                raise PlanFileError(f"{where}: inclusion must be true or false, not {raw.get('inclusion')!r}")
            latlon = np.array([[float(lat), float(lon)] for lat, lon in raw["polygon"]], dtype=float).reshape(-1, 2)
            if len(latlon) < 3 or not np.isfinite(latlon).all():
                raise PlanFileError(f"{where}: polygon needs at least 3 finite [lat, lon] vertices, has {len(latlon)}")
            if not (np.abs(latlon[:, 0]) <= 90.0).all() or not (np.abs(latlon[:, 1]) <= 180.0).all():
                raise PlanFileError(f"{where}: a vertex lies outside latitude -90..90 or longitude -180..180")
            polygons.append((raw["inclusion"], latlon))
        return items_of_polygons(polygons)
    except PlanFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise PlanFileError(f"{source}: malformed geoFence ({type(exc).__name__}: {exc})") from None


def read_qgc_fence(path: str | os.PathLike[str]) -> tuple[MissionItem, ...]:
    """The FENCE items of a .plan file's geoFence (parse_qgc_fence)."""
    p = Path(path)
    return parse_qgc_fence(read_text(p, "plan file"), source=str(p))
