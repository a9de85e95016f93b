"""A scenario's geographic inputs turned into the local metres every other module works in.

A scenario may give points in WGS84 (`*_deg` keys, [lat, lon] or [lat, lon, alt_m]) and read
sensors and polygons from files (`sensors.file`, `area.boundary_file`, `area.nofly_file`, relative
to the scenario's folder). These keys are inputs only: they are converted here, before the
fields are validated, into the metre keys, which is all a Scenario holds and all plan.json
writes, so a plan reproduces without the files it was made from.

The local frame's origin is area.home; when it is not given and UAV 1's launch point is in
lat/lon, that point is the origin (a field team's natural reference: where it stands).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mission.errors import ScenarioError

#: The keys this module consumes, per section.
GEO_KEYS: dict[str, tuple[str, ...]] = {
    "area": ("boundary_deg", "boundary_file", "nofly_file"),
    "uavs": ("start_deg", "end_deg", "launch_deg", "land_deg"),
    "sensors": ("positions_deg", "file"),
}

_POINT_DOC = "[lat_deg, lon_deg] (or [lat_deg, lon_deg, alt_m])"


def _latlon(path: str, value: Any, *, alt: bool = False) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) not in ((2, 3) if alt else (2,)):
        raise ScenarioError(f"{path}: expected a point {_POINT_DOC if alt else '[lat_deg, lon_deg]'}, got {value!r}")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise ScenarioError(f"{path}[{i}]: expected a finite number, got {v!r}")
        out.append(float(v))
    if not -90.0 <= out[0] <= 90.0:
        raise ScenarioError(f"{path}: latitude {out[0]:g} is out of range [-90, 90]; give [lat_deg, lon_deg] in decimal degrees")
    if not -180.0 <= out[1] <= 180.0:
        raise ScenarioError(f"{path}: longitude {out[1]:g} is out of range [-180, 180]; give [lat_deg, lon_deg] in decimal degrees")
    return out[0], out[1], out[2] if len(out) == 3 else 0.0


def _latlons(path: str, value: Any) -> list[tuple[float, float]]:
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise ScenarioError(f"{path}: expected a non-empty list of points [[lat_deg, lon_deg], ...], got {value!r}")
    return [_latlon(f"{path}[{i}]", p)[:2] for i, p in enumerate(value)]


def _file(base_dir: Path | None, path: str, value: Any) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise ScenarioError(f"{path}: expected a file name, got {value!r}")
    p = Path(value).expanduser()
    return p if p.is_absolute() or base_dir is None else base_dir / p


def has_geographic(data: Mapping[str, Any]) -> bool:
    """Whether any geographic key is present (nofly tables' vertices_deg included)."""
    for section, keys in GEO_KEYS.items():
        sec = data.get(section)
        if isinstance(sec, Mapping) and any(k in sec for k in keys):
            return True
    area = data.get("area")
    zones = area.get("nofly") if isinstance(area, Mapping) else None
    return isinstance(zones, (list, tuple)) and any(isinstance(z, Mapping) and "vertices_deg" in z for z in zones)


def resolve_geographic(data: Mapping[str, Any], base_dir: Path | None, default_home: Mapping[str, float]) -> dict[str, Any]:
    """`data` (TOML-shaped, presets merged) with every geographic key replaced by its metre key.
    Raises ScenarioError naming the key (and the file's row or vertex) and the fix."""
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in data.items()}
    if not has_geographic(out):
        return out
    # Imported here: mission.geo imports this module's caller, mission.scenario.
    from mission.fieldinput import read_polygons, read_sensors
    from mission.geo import LocalFrame
    from mission.scenario import Home
    for section in ("area", "uavs", "sensors"):
        if section in out and not isinstance(out[section], dict):
            raise ScenarioError(f"[{section}]: expected a table, got {out[section]!r}")
        out.setdefault(section, {})
    area, uavs, sensors = out["area"], out["uavs"], out["sensors"]

    for deg, metres in (("start_deg", "start_m"), ("end_deg", "end_m"), ("launch_deg", "launch_m"), ("land_deg", "land_m"),
                        ("positions_deg", "positions_m")):
        sec = sensors if deg == "positions_deg" else uavs
        name = "sensors" if sec is sensors else "uavs"
        if deg in sec and metres in sec:
            raise ScenarioError(f"{name}.{deg}: give either {deg} or {metres}, not both")
    if "file" in sensors and ("positions_m" in sensors or "positions_deg" in sensors):
        raise ScenarioError("sensors.file: give the sensors either in a file or as positions, not both")
    for deg in ("boundary_deg", "boundary_file"):
        if deg in area and "boundary_m" in area:
            raise ScenarioError(f"area.{deg}: give the site either as boundary_m or as {deg}, not both")
    if "boundary_deg" in area and "boundary_file" in area:
        raise ScenarioError("area.boundary_file: give the site either as boundary_deg or as boundary_file, not both")

    # The origin: area.home, else UAV 1's launch point in lat/lon.
    if "home" in area:
        home_data = area["home"]
    else:
        first = None
        if "launch_deg" in uavs:
            pts = uavs["launch_deg"]
            if not isinstance(pts, (list, tuple)) or not pts:
                raise ScenarioError(f"uavs.launch_deg: expected a non-empty list of points {_POINT_DOC}, got {pts!r}")
            first = _latlon("uavs.launch_deg[0]", pts[0], alt=True)
        elif "start_deg" in uavs:
            first = _latlon("uavs.start_deg", uavs["start_deg"], alt=True)
        if first is None:
            if any(k in uavs for k in ("start_m", "launch_m")):
                raise ScenarioError(
                    "area.home: the scenario has points in lat/lon but UAV 1's launch point in metres; give area.home "
                    "(the origin of the metres) or the launch point as uavs.start_deg"
                )
            home_data = dict(default_home)
        else:
            home_data = {"lat_deg": first[0], "lon_deg": first[1], "alt_m": first[2]}
        area["home"] = home_data
    from mission.scenario import SPEC, _check_field

    home: Home = _check_field("area.home", home_data, SPEC["area"]["home"])
    frame = LocalFrame.at(home)

    def to_m(latlons: list[tuple[float, float]]) -> list[list[float]]:
        return np.round(frame.to_local(np.asarray(latlons, float)), 6).tolist()

    for deg, metres in (("start_deg", "start_m"), ("end_deg", "end_m")):
        if deg in uavs:
            uavs[metres] = to_m([_latlon(f"uavs.{deg}", uavs.pop(deg), alt=True)[:2]])[0]
    for deg, metres in (("launch_deg", "launch_m"), ("land_deg", "land_m")):
        if deg in uavs:
            pts = uavs.pop(deg)
            if not isinstance(pts, (list, tuple)) or not pts:
                raise ScenarioError(f"uavs.{deg}: expected a non-empty list of points {_POINT_DOC}, got {pts!r}")
            uavs[metres] = to_m([_latlon(f"uavs.{deg}[{i}]", p, alt=True)[:2] for i, p in enumerate(pts)])
    if "positions_deg" in sensors:
        sensors["positions_m"] = to_m(_latlons("sensors.positions_deg", sensors.pop("positions_deg")))
    if "file" in sensors:
        records = read_sensors(_file(base_dir, "sensors.file", sensors.pop("file")))
        sensors["positions_m"] = to_m([(r.lat_deg, r.lon_deg) for r in records])
        sensors["ids"] = [r.id for r in records]
        sensors.pop("count", None)
        for attr, key in (("height_m", "heights_m"), ("uncertainty_radius_m", "uncertainty_radii_m"), ("min_data_bits", "min_data_bits_each")):
            values = [getattr(r, attr) for r in records]
            if any(v is not None for v in values):
                if key in sensors:
                    raise ScenarioError(f"sensors.{key}: the sensors file has a {attr} column; give it in one place")
                default = sensors.get(attr, SPEC["sensors"][attr].default)
                sensors[key] = [default if v is None else v for v in values]

    if "boundary_deg" in area:
        area["boundary_m"] = to_m(_latlons("area.boundary_deg", area.pop("boundary_deg")))
    if "boundary_file" in area:
        where = area.pop("boundary_file")
        polys = read_polygons(_file(base_dir, "area.boundary_file", where))
        if len(polys) != 1:
            raise ScenarioError(f"area.boundary_file: {where} holds {len(polys)} polygons; the site is one polygon")
        area["boundary_m"] = to_m(list(polys[0].vertices_deg))
    zones = area.get("nofly", [])
    if not isinstance(zones, (list, tuple)):
        raise ScenarioError(f"area.nofly: expected a list of tables {{name, vertices_m, margin_m}}, got {zones!r}")
    resolved = []
    for i, z in enumerate(zones):
        if isinstance(z, Mapping) and "vertices_deg" in z:
            z = dict(z)
            if "vertices_m" in z:
                raise ScenarioError(f"area.nofly[{i}]: give vertices_m or vertices_deg, not both")
            z["vertices_m"] = to_m(_latlons(f"area.nofly[{i}].vertices_deg", z.pop("vertices_deg")))
        resolved.append(z)
    if "nofly_file" in area:
        for rec in read_polygons(_file(base_dir, "area.nofly_file", area.pop("nofly_file"))):
            resolved.append({"name": rec.name, "vertices_m": to_m(list(rec.vertices_deg)), **({} if rec.margin_m is None else {"margin_m": rec.margin_m})})
    if resolved or "nofly" in area:
        area["nofly"] = resolved
    return out


__all__ = ["GEO_KEYS", "has_geographic", "resolve_geographic"]
