"""`plan.geojson`: the plan on a map (RFC 7946: WGS84 longitude, latitude; no crs member).

Features, each with a `kind` property:
- "planned_path": every UAV's planned path, one point a slot boundary (LineString);
- "mission_path": the path its mission flies, the NAV items after take-off (LineString);
- "sensor": each sensor's rough position with `uncertainty_radius_m` (Point; a Point has no
  radius in GeoJSON, so maps draw the circle from the property);
- "pop": each positioning observation point, one Point per UAV, with sensor, uav, slot, t_s;
- "site": the site every UAV keeps inside (Polygon), with `name` and `margin_m` (the clearance
  planned paths keep from its edge, area.fence_margin_m);
- "nofly": each no-fly zone (Polygon), with `name` and `margin_m` (its resolved clearance).

The polygons are the fence the vehicles get (`mission.export.fence`), at its 1e-7 degrees: one
closed ring each, counter-clockwise in lon/lat (RFC 7946's right-hand rule for an exterior ring).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from mission.export.fence import fence_polygons, items_of_polygons
from mission.geometry import as_ccw
from mission.export.items import UavMission
from mission.geo import LocalFrame
from mission.items import MAV_CMD_NAV_TAKEOFF
from mission.plan import Plan

_DECIMALS = 8  # 1.1 mm, the precision of the .waypoints files


def _lonlat(latlon: np.ndarray) -> list[list[float]]:
    ll = np.round(np.asarray(latlon, dtype=float).reshape(-1, 2), _DECIMALS)
    return [[float(lon), float(lat)] for lat, lon in ll]


def _feature(geometry: dict[str, Any], **properties: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def exterior_ring(lonlat: Sequence[Sequence[float]]) -> list[list[float]]:
    """An open ring of [lon, lat] as an RFC 7946 exterior ring: counter-clockwise, closed."""
    ring = [list(map(float, p)) for p in lonlat]
    if ring[0] == ring[-1]:
        ring = ring[:-1]
    # The shoelace's sign does not care that degrees are not metres.
    ring = as_ccw(np.asarray(ring)).tolist()
    return ring + [ring[0]]


def fence_features(plan: Plan) -> list[dict[str, Any]]:
    """The site and the no-fly zones as Polygon features, at the fence items' coordinates."""
    scenario = plan.scenario
    polys = fence_polygons(scenario)
    items = items_of_polygons([(p.inclusion, p.latlon_deg) for p in polys])
    margins = [scenario.area.fence_margin_m] + [z.margin_m for z in scenario.nofly_zones()]  # zones' margins come resolved
    features = []
    for poly, margin_m in zip(polys, margins):
        vertices = items[poly.first_item : poly.first_item + len(poly.vertices_m)]
        ring = exterior_ring([[it.lon_deg, it.lat_deg] for it in vertices])
        features.append(
            _feature(
                {"type": "Polygon", "coordinates": [ring]},
                kind="site" if poly.inclusion else "nofly",
                name=poly.name,
                margin_m=margin_m,
            )
        )
    return features


def plan_geojson(plan: Plan, missions: Sequence[UavMission]) -> dict[str, Any]:
    frame = LocalFrame.at(plan.scenario.area.home)
    features = []
    for uav in plan.uavs:
        features.append(
            _feature(
                {"type": "LineString", "coordinates": _lonlat(frame.to_wgs84(uav.positions_m))},
                kind="planned_path",
                uav=uav.id,
                role=uav.role,
            )
        )
    for m in missions:
        start = next((i for i, it in enumerate(m.items) if it.command == MAV_CMD_NAV_TAKEOFF), 0) + 1
        nav = [it for it in m.items[start:] if it.is_nav]
        coords = [[round(it.lon_deg, _DECIMALS), round(it.lat_deg, _DECIMALS)] for it in nav]
        features.append(
            _feature({"type": "LineString", "coordinates": coords}, kind="mission_path", uav=m.uav_id, items=len(m.items))
        )
    for s in plan.sensors:
        props: dict[str, Any] = {
            "sensor": s.id,
            "uncertainty_radius_m": s.uncertainty_radius_m,
            "data_bits": s.data_bits,
        }
        if s.crlb_m2 is not None:
            props["crlb_m2"] = s.crlb_m2
        point = _lonlat(frame.to_wgs84(s.estimate_m))[0]
        features.append(_feature({"type": "Point", "coordinates": point}, kind="sensor", **props))
        if s.pop is not None:
            for uav, ll in zip(plan.uavs, frame.to_wgs84(s.pop.positions_m)):
                features.append(
                    _feature(
                        {"type": "Point", "coordinates": _lonlat(ll)[0]},
                        kind="pop",
                        sensor=s.id,
                        uav=uav.id,
                        slot=s.pop.slot,
                        t_s=s.pop.t_s,
                    )
                )
    features += fence_features(plan)
    return {"type": "FeatureCollection", "features": features}


def format_geojson(plan: Plan, missions: Sequence[UavMission]) -> str:
    return json.dumps(plan_geojson(plan, missions), indent=1, allow_nan=False) + "\n"
