"""The geofence: the site as an inclusion polygon, each no-fly zone as an exclusion polygon.

Items are the mission protocol's FENCE mission type as ArduPilot and PX4 store fences:
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) / _EXCLUSION (5002), one item per vertex,
param1 = the polygon's vertex count, x/y = lat/lon x 1e7, frame GLOBAL. Consecutive vertices
with the same command and count form one polygon, so two polygons of equal size need nothing
else to be told apart (ArduPilot's AC_PolyFence_loader reads them exactly so).

The fence is every UAV's: the same items go to each vehicle. `fence_polygons` maps an item
index back to the zone it belongs to, so a breach the vehicle reports can be named.

FENCE_FILE holds the items as QGC WPL 110 (`mission.export.waypoints`), the file MAVProxy's
`fence load` reads (pymavlink's mavwp.MissionItemProtocol_Fence: a file whose first line is not
two numbers is read as a WPL mission of FENCE items). Unlike a mission it has no home item: seq 0
is the site's first vertex.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.geo import LocalFrame
from mission.items import MAV_FRAME_GLOBAL, MissionItem, deg_to_e7
from mission.scenario import Scenario

MISSION_TYPE_FENCE = mavlink.MAV_MISSION_TYPE_FENCE
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
FENCE_VERTEX_COMMANDS = frozenset({MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION})

#: The export's fence file (QGC WPL 110 with fence items: MAVProxy's `fence load` reads it).
FENCE_FILE = "fence.waypoints"
#: What a breach of the site polygon is called (zones go by their own names).
SITE_NAME = "site boundary"


@dataclass(frozen=True, kw_only=True)
class FencePolygon:
    """One polygon of the fence: its name, inclusion or exclusion, vertices in local metres
    (counter-clockwise, open ring) and in lat/lon degrees, and its first item's index."""

    name: str
    inclusion: bool
    vertices_m: np.ndarray
    latlon_deg: np.ndarray
    first_item: int


def fence_polygons(scenario: Scenario) -> tuple[FencePolygon, ...]:
    """The site (inclusion) first, then each no-fly zone (exclusion), in the scenario's order."""
    frame = LocalFrame.at(scenario.area.home)
    polys = [(SITE_NAME, True, scenario.site_polygon_m())]
    polys += [(z.name, False, np.asarray(z.vertices_m, float)) for z in scenario.nofly_zones()]
    out, first = [], 0
    for name, inclusion, verts in polys:
        out.append(FencePolygon(name=name, inclusion=inclusion, vertices_m=verts, latlon_deg=frame.to_wgs84(verts), first_item=first))
        first += len(verts)
    return tuple(out)


def fence_items(scenario: Scenario) -> tuple[MissionItem, ...]:
    """The fence as FENCE mission items, seq from 0."""
    return items_of_polygons([(poly.inclusion, poly.latlon_deg) for poly in fence_polygons(scenario)])


def items_of_polygons(polygons: Sequence[tuple[bool, ArrayLike]]) -> tuple[MissionItem, ...]:
    """(inclusion, lat/lon degrees (K, 2)) polygons -> FENCE items, seq from 0: the inverse of
    polygons_of_items (to MAVLink's 1e-7 degrees). ValueError names a polygon of under 3 vertices."""
    items: list[MissionItem] = []
    for k, (inclusion, latlon) in enumerate(polygons):
        ll = np.asarray(latlon, dtype=float).reshape(-1, 2)
        if len(ll) < 3:
            raise ValueError(f"fence polygon {k} has {len(ll)} vertices; a polygon needs at least 3")
        cmd = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion else MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        for lat, lon in ll:
            items.append(
                MissionItem(
                    seq=len(items),
                    command=cmd,
                    frame=MAV_FRAME_GLOBAL,
                    param1=float(len(ll)),
                    x=deg_to_e7(float(lat)),
                    y=deg_to_e7(float(lon)),
                    mission_type=MISSION_TYPE_FENCE,
                )
            )
    return tuple(items)


def polygons_of_items(items: tuple[MissionItem, ...] | list[MissionItem]) -> list[tuple[bool, np.ndarray]]:
    """Fence items back to polygons: (inclusion, lat/lon degrees (K, 2)) each, in item order.
    Raises ValueError naming the item when the vertex counts do not add up."""
    out: list[tuple[bool, np.ndarray]] = []
    k = 0
    items = list(items)
    while k < len(items):
        it = items[k]
        if it.command not in FENCE_VERTEX_COMMANDS:
            k += 1  # circles and return points are not ours to enforce here; skipped
            continue
        n = int(round(it.param1))
        group = items[k : k + n]
        if n < 3 or len(group) < n or any(g.command != it.command or int(round(g.param1)) != n for g in group):
            raise ValueError(f"fence item {k}: a polygon of {n} vertices does not have {n} matching vertex items")
        out.append((it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, np.array([[g.x / 1e7, g.y / 1e7] for g in group])))
        k += n
    return out


__all__ = [
    "FENCE_FILE",
    "FENCE_VERTEX_COMMANDS",
    "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
    "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION",
    "MISSION_TYPE_FENCE",
    "SITE_NAME",
    "FencePolygon",
    "fence_items",
    "fence_polygons",
    "items_of_polygons",
    "polygons_of_items",
]
