"""Sensor positions and polygons (a site to fly over, no-fly zones) as a field team records them:
a CSV of sensors, or GeoJSON (RFC 7946) points and polygons, read into plain WGS84 degrees.

This module only parses and checks values one at a time (numbers, ranges, ids, ring sizes). The
conversion to local metres and the geometry checks (self-intersection, zones outside the site)
belong to the code that uses these records, which can cite `source` in its own messages.

Every problem with a file is one `ScenarioError` whose one-line message names the file, the line
(CSV, 1-based line in the file) or feature/vertex (GeoJSON, 1-based), the field, what is wrong and
the fix, so the CLI can print it as is and exit with status 2.

CSV sensors::

    id, lat_deg, lon_deg, height_m, uncertainty_radius_m, min_data_bits
    S1, -35.3632, 149.1652, 1.5, 10, 2e7

GeoJSON positions are [longitude, latitude] (RFC 7946 section 3.1.1), the opposite of the
(lat_deg, lon_deg) order of the records; the records are always (latitude, longitude).
"""

from __future__ import annotations

import csv
import difflib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath

from mission.errors import ScenarioError

__all__ = [
    "PolygonRecord",
    "SensorRecord",
    "parse_polygons_geojson",
    "parse_sensors_csv",
    "parse_sensors_geojson",
    "read_polygons",
    "read_sensors",
]


@dataclass(frozen=True, kw_only=True)
class SensorRecord:
    """One sensor as the field recorded it.

    `lat_deg`, `lon_deg`: WGS84 latitude and longitude in decimal degrees. `height_m`: height above
    home in metres. `uncertainty_radius_m`: radius in metres of the circle the sensor lies in.
    `min_data_bits`: data in bits the sensor must upload. None for any of the last three means the
    scenario's default. `source` says where the record came from ("sensors.csv line 4",
    "sensors.geojson feature 2") for messages about it elsewhere."""

    id: str
    lat_deg: float
    lon_deg: float
    height_m: float | None = None
    uncertainty_radius_m: float | None = None
    min_data_bits: float | None = None
    source: str = ""


@dataclass(frozen=True, kw_only=True)
class PolygonRecord:
    """One polygon (a site or a no-fly zone).

    `vertices_deg`: the outer ring as (latitude, longitude) pairs in WGS84 decimal degrees, open
    (a closing vertex equal to the first is dropped), at least 3 distinct vertices. `name`: the
    feature's "name" property, else "<file stem> <feature number>"; a MultiPolygon's parts are
    "<name> part <k>". `margin_m`: the "margin_m" property in metres, None when absent. `source`:
    "zones.geojson feature 2" (with " part k" for MultiPolygon parts)."""

    name: str
    vertices_deg: tuple[tuple[float, float], ...]
    margin_m: float | None = None
    source: str = ""


_REQUIRED = ("id", "lat_deg", "lon_deg")
_OPTIONAL = ("height_m", "uncertainty_radius_m", "min_data_bits")
_COLUMNS = _REQUIRED + _OPTIONAL
_COLUMNS_TEXT = f"{', '.join(_REQUIRED)}[, {', '.join(_OPTIONAL)}]"

#: The fix each numeric field's messages end with.
_FIX = {
    "lat_deg": "give the latitude in decimal degrees",
    "lon_deg": "give the longitude in decimal degrees",
    "height_m": "give the sensor's height above home in metres (0 or more), or leave it empty for the scenario's default",
    "uncertainty_radius_m": "give the radius in metres of the circle the sensor lies in (0 or more), or leave it empty for the scenario's default",
    "min_data_bits": "give the data the sensor must upload in bits (0 or more), or leave it empty for the scenario's default",
    "margin_m": "give the margin in metres (0 or more), or remove the property",
}

_SENSOR_SUFFIXES = (".csv", ".geojson", ".json")
_POLYGON_SUFFIXES = (".geojson", ".json")

#: How a GeoJSON position must look, for messages about one that does not.
_POSITION_TEXT = "[longitude, latitude] or [longitude, latitude, altitude] in decimal degrees (altitude in metres)"


# --- files -----------------------------------------------------------------------------------


def read_sensors(path: str | os.PathLike[str]) -> tuple[SensorRecord, ...]:
    """The sensors in a .csv file (`parse_sensors_csv`) or a .geojson/.json FeatureCollection of
    Points (`parse_sensors_geojson`); the suffix, in any case, decides which."""
    p = Path(path)
    suffix = _check_suffix(p, _SENSOR_SUFFIXES, "sensor")
    text = _read_text(p, "sensor")
    if suffix == ".csv":
        return parse_sensors_csv(text, source=str(p))
    return parse_sensors_geojson(_load_json(text, str(p)), source=str(p))


def read_polygons(path: str | os.PathLike[str]) -> tuple[PolygonRecord, ...]:
    """The polygons in a .geojson/.json file (`parse_polygons_geojson`); default names are made
    from the file's stem."""
    p = Path(path)
    _check_suffix(p, _POLYGON_SUFFIXES, "polygon")
    return parse_polygons_geojson(_load_json(_read_text(p, "polygon"), str(p)), source=str(p))


def _check_suffix(p: Path, accepted: tuple[str, ...], what: str) -> str:
    # Decided before reading, so a wrong kind of file is named for what it is rather than for
    # whatever parse error its contents would give.
    suffix = p.suffix.lower()
    if suffix not in accepted:
        given = f"suffix {p.suffix!r}" if p.suffix else "no suffix"
        raise ScenarioError(f"{p}: a {what} file must end in {', '.join(accepted)} (it has {given}); rename it or give the right file")
    return suffix


def _read_text(p: Path, what: str) -> str:
    """The file decoded as UTF-8, a leading byte-order mark dropped (spreadsheets write one)."""
    try:
        raw = p.read_bytes()
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ScenarioError(f"{p}: cannot read the {what} file: {reason}; check the path and that you may read it") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        # Excel's "Unicode text" is UTF-16: worth saying, as "not UTF-8" alone puzzles people.
        hint = " (it looks like UTF-16)" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        raise ScenarioError(f"{p} line {line}: not UTF-8{hint}: byte 0x{raw[exc.start]:02x} cannot be decoded; save the file as UTF-8") from None


def _load_json(text: str, source: str) -> object:
    try:
        return json.loads(text.removeprefix("\ufeff"))
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{source} line {exc.lineno} column {exc.colno}: not valid JSON: {exc.msg}; fix the JSON there") from None
    except RecursionError:
        raise ScenarioError(f"{source}: not usable JSON: nested too deeply; give a GeoJSON file") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise ScenarioError(f"{source}: not usable JSON: {_one_line(str(exc))}; fix the number") from None


# --- CSV -------------------------------------------------------------------------------------


def parse_sensors_csv(text: str, *, source: str) -> tuple[SensorRecord, ...]:
    """Sensors from CSV text; `source` (the file name) starts every message and record source.

    The first line that is neither blank nor a comment (starting with "#") is the header: the
    columns id, lat_deg, lon_deg and optionally height_m, uncertainty_radius_m, min_data_bits, in
    any order. Degrees are WGS84 decimal degrees, heights and radii metres, data bits. An empty
    optional cell means the scenario's default for that sensor. A row whose cells are all empty
    is skipped like a blank line: spreadsheets save trailing empty rows as ",,,"."""
    header: tuple[str, ...] | None = None
    records: list[SensorRecord] = []
    first_line: dict[str, int] = {}
    # Lines are split here rather than by the csv module so that each row knows its line in the
    # file for messages; a quoted cell therefore cannot span lines (sensor fields never need to).
    lines = text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n").split("\n")
    for lineno, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = _csv_cells(line, source, lineno)
        if header is None:
            header = _csv_header(cells, source, lineno)
            continue
        if not any(cells):
            continue
        where = f"{source} line {lineno}"
        if len(cells) != len(header):
            raise ScenarioError(
                f"{where}: {len(cells)} cells for the {len(header)} columns of the header ({', '.join(header)}); "
                "give one value per column, an empty one for a default"
            )
        record = _csv_record(dict(zip(header, cells, strict=True)), where)
        if record.id in first_line:
            raise ScenarioError(f"{where}: duplicate id {record.id!r} (first on line {first_line[record.id]}); give every sensor its own id")
        first_line[record.id] = lineno
        records.append(record)
    if header is None:
        raise ScenarioError(f"{source}: no header and no sensors (the file is empty); start it with the header {_COLUMNS_TEXT}")
    if not records:
        raise ScenarioError(f"{source}: no sensors (the file has a header but no rows); add one row per sensor: {', '.join(header)}")
    return tuple(records)


def _csv_cells(line: str, source: str, lineno: int) -> list[str]:
    # An odd number of quotes means a quoted cell that never closes, which the lenient csv
    # reader would silently accept; the strict one instead rejects spaces around quoted cells.
    if line.count('"') % 2:
        raise ScenarioError(f'{source} line {lineno}: a quote (") is not closed; close it, or remove it if it is not meant to quote a cell')
    try:
        cells = next(csv.reader([line], skipinitialspace=True))
    except csv.Error as exc:
        raise ScenarioError(f"{source} line {lineno}: not valid CSV: {exc}; fix the quoting") from None
    return [cell.strip() for cell in cells]


def _csv_header(cells: list[str], source: str, lineno: int) -> tuple[str, ...]:
    where = f"{source} line {lineno}"
    for k, name in enumerate(cells, start=1):
        if not name:
            raise ScenarioError(f"{where}: column {k} of the header has no name; the columns are {_COLUMNS_TEXT}, remove the extra comma")
    for k, name in enumerate(cells, start=1):
        if name in cells[: k - 1]:
            raise ScenarioError(f"{where}: column {name!r} appears twice in the header (columns {cells.index(name) + 1} and {k}); keep one")
    unknown = [name for name in cells if name not in _COLUMNS]
    if unknown:
        described = []
        for name in unknown:
            # Compared in lower case so that "ID" or "Lat" still find their column.
            close = difflib.get_close_matches(name.lower(), _COLUMNS, n=1, cutoff=0.5)
            described.append(f"{name!r} (did you mean {close[0]!r}?)" if close else repr(name))
        # A European spreadsheet separates with ";": the whole header is then one unknown name.
        hint = "; the file looks separated by ';', save it with ',' between cells" if len(cells) == 1 and ";" in cells[0] else ""
        plural = "s" if len(unknown) > 1 else ""
        raise ScenarioError(f"{where}: unknown column{plural} {', '.join(described)}{hint}; the columns are {_COLUMNS_TEXT}")
    missing = [name for name in _REQUIRED if name not in cells]
    if missing:
        plural = "s" if len(missing) > 1 else ""
        raise ScenarioError(
            f"{source}: missing column{plural} {', '.join(map(repr, missing))} (the header has {', '.join(cells)}); the columns are {_COLUMNS_TEXT}"
        )
    return tuple(cells)


def _csv_record(row: Mapping[str, str], where: str) -> SensorRecord:
    sensor_id = row["id"]
    if not sensor_id:
        raise ScenarioError(f"{where}: empty id; give every sensor an id")
    lat = _csv_required(row, "lat_deg", where)
    lon = _csv_required(row, "lon_deg", where)
    _check_lat_lon(lat, lon, row["lat_deg"], row["lon_deg"], where)
    optional = {name: _csv_number(row, name, where) for name in _OPTIONAL}
    return SensorRecord(id=sensor_id, lat_deg=lat, lon_deg=lon, source=where, **optional)


def _csv_required(row: Mapping[str, str], field: str, where: str) -> float:
    value = _csv_number(row, field, where)
    if value is None:
        raise ScenarioError(f"{where}: {field} is empty; {_FIX[field]}")
    return value


def _csv_number(row: Mapping[str, str], field: str, where: str) -> float | None:
    """The cell's number, None when the cell is empty or the column absent."""
    text = row.get(field, "")
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        # A decimal comma only reaches here quoted ("48,85"); unquoted it splits the cell.
        hint = "use a decimal point, not a comma; " if "," in text else ""
        raise ScenarioError(f"{where}: {field} {text!r} is not a number; {hint}{_FIX[field]}") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{where}: {field} {text} is not a finite number; {_FIX[field]}")
    if field in _OPTIONAL and value < 0:
        raise ScenarioError(f"{where}: {field} {text} is negative; {_FIX[field]}")
    return value


def _check_lat_lon(lat: float, lon: float, lat_text: str, lon_text: str, where: str) -> None:
    if not -90.0 <= lat <= 90.0:
        # The commonest slip is the two columns swapped; say so when the numbers allow it.
        hint = " (are lat_deg and lon_deg swapped?)" if -90.0 <= lon <= 90.0 else ""
        raise ScenarioError(f"{where}: lat_deg {lat_text} is out of range [-90, 90]{hint}; {_FIX['lat_deg']}")
    if not -180.0 <= lon <= 180.0:
        raise ScenarioError(f"{where}: lon_deg {lon_text} is out of range [-180, 180]; {_FIX['lon_deg']}")


# --- GeoJSON ---------------------------------------------------------------------------------


def parse_sensors_geojson(data: object, *, source: str) -> tuple[SensorRecord, ...]:
    """Sensors from decoded GeoJSON: a FeatureCollection of Point features.

    A Point's coordinates are [lon, lat] or [lon, lat, alt] in WGS84 degrees (RFC 7946); the
    altitude is checked to be a number and otherwise ignored, because it is above the ellipsoid
    and `height_m` is above home. The properties id, height_m, uncertainty_radius_m and
    min_data_bits are read as in the CSV (null = absent); other properties are ignored, as GeoJSON
    tools add their own (styling, names). A missing "id" property falls back to the Feature's
    "id", then to the feature's 1-based position."""
    features = _feature_collection(data, source, "a FeatureCollection of Point features, one per sensor")
    if not features:
        raise ScenarioError(f"{source}: no sensors (the FeatureCollection has no features); add one Point feature per sensor")
    records: list[SensorRecord] = []
    first_feature: dict[str, int] = {}
    for k, feature in enumerate(features, start=1):
        where = f"{source} feature {k}"
        geometry, props = _feature_parts(feature, where)
        if geometry.get("type") != "Point":
            raise ScenarioError(f"{where}: expected a Point geometry, got {_type_name(geometry)}; give each sensor as a Point")
        lat, lon = _position(geometry.get("coordinates"), f"{where} coordinates")
        sensor_id = _sensor_id(props, feature, k, where)
        if sensor_id in first_feature:
            raise ScenarioError(f"{where}: duplicate id {sensor_id!r} (first in feature {first_feature[sensor_id]}); give every sensor its own id")
        first_feature[sensor_id] = k
        optional = {name: _json_optional(props, name, where) for name in _OPTIONAL}
        records.append(SensorRecord(id=sensor_id, lat_deg=lat, lon_deg=lon, source=where, **optional))
    return tuple(records)


def parse_polygons_geojson(data: object, *, source: str) -> tuple[PolygonRecord, ...]:
    """Polygons from decoded GeoJSON: a Polygon (or MultiPolygon) geometry, a Feature with one, or
    a FeatureCollection of them. Coordinates are [lon, lat(, alt)] in WGS84 degrees; the records
    hold (lat, lon) and drop the altitude. Only the outer ring is allowed (no holes). Properties
    "name" and "margin_m" (metres) are read, others ignored; default names are
    "<stem of source> <feature number>"."""
    stem = PurePath(source).stem
    expected = "a Polygon, a Feature with a Polygon, or a FeatureCollection of Polygon features"
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{source}: expected {expected}, got {_type_name(data)}; give a GeoJSON file")
    kind = data.get("type")
    if kind in ("Polygon", "MultiPolygon"):
        return _polygon_records(data, f"{stem} 1", None, source)
    if kind == "Feature":
        features: Sequence[object] = [data]
    elif kind == "FeatureCollection":
        features = _feature_collection(data, source, expected)
        if not features:
            raise ScenarioError(f"{source}: no polygons (the FeatureCollection has no features); add one Polygon feature per area")
    else:
        raise ScenarioError(f"{source}: expected {expected}, got {_type_name(data)}")
    records: list[PolygonRecord] = []
    for k, feature in enumerate(features, start=1):
        where = f"{source} feature {k}"
        geometry, props = _feature_parts(feature, where)
        name = props.get("name")
        if name is None or (isinstance(name, str) and not name.strip()):
            name = f"{stem} {k}"
        elif isinstance(name, str):
            name = name.strip()
        else:
            raise ScenarioError(f"{where}: name {_show(name)} is not a string; give the name in quotes, or remove the property")
        margin = _json_optional(props, "margin_m", where)
        records.extend(_polygon_records(geometry, name, margin, where))
    return tuple(records)


def _polygon_records(geometry: Mapping[str, object], name: str, margin: float | None, where: str) -> list[PolygonRecord]:
    kind = geometry.get("type")
    coordinates = geometry.get("coordinates")
    if kind == "Polygon":
        return [PolygonRecord(name=name, vertices_deg=_outer_ring(coordinates, where), margin_m=margin, source=where)]
    if kind == "MultiPolygon":
        if not isinstance(coordinates, list) or not coordinates:
            raise ScenarioError(f"{where}: the MultiPolygon has no polygons (coordinates {_show(coordinates)}); give at least one polygon")
        return [
            PolygonRecord(name=f"{name} part {j}", vertices_deg=_outer_ring(part, f"{where} part {j}"), margin_m=margin, source=f"{where} part {j}")
            for j, part in enumerate(coordinates, start=1)
        ]
    raise ScenarioError(f"{where}: expected a Polygon or MultiPolygon geometry, got {_type_name(geometry)}; give each area as a Polygon")


def _outer_ring(rings: object, where: str) -> tuple[tuple[float, float], ...]:
    if not isinstance(rings, list) or not rings:
        raise ScenarioError(f"{where}: the polygon has no rings (coordinates {_show(rings)}); give [[[lon, lat], [lon, lat], ...]]")
    if len(rings) > 1:
        holes = len(rings) - 1
        raise ScenarioError(
            f"{where}: the polygon has {holes} hole{'s' if holes > 1 else ''} ({len(rings)} rings); holes are not supported: "
            "keep only the outer ring and give each hole as its own no-fly zone"
        )
    ring = rings[0]
    if not isinstance(ring, list):
        raise ScenarioError(f"{where}: the ring is {_show(ring)}, not a list of positions; give [[[lon, lat], [lon, lat], ...]]")
    vertices = [_position(position, f"{where} vertex {i}") for i, position in enumerate(ring, start=1)]
    # RFC 7946 closes rings by repeating the first position; field tools do not always do so.
    if len(vertices) > 1 and vertices[-1] == vertices[0]:
        vertices.pop()
    distinct = len(set(vertices))
    if distinct < 3:
        raise ScenarioError(f"{where}: the polygon has {distinct} distinct vertices; a polygon needs at least 3")
    return tuple(vertices)


def _feature_collection(data: object, source: str, expected: str) -> list[object]:
    if not isinstance(data, Mapping) or data.get("type") != "FeatureCollection":
        raise ScenarioError(f"{source}: expected {expected}, got {_type_name(data)}")
    features = data.get("features")
    if not isinstance(features, list):
        raise ScenarioError(f"{source}: the FeatureCollection's features are {_show(features)}, not a list; give \"features\": [...]")
    return features


def _feature_parts(feature: object, where: str) -> tuple[Mapping[str, object], Mapping[str, object]]:
    """A Feature's geometry and properties (null properties = none)."""
    if not isinstance(feature, Mapping) or feature.get("type") != "Feature":
        raise ScenarioError(f"{where}: expected a Feature, got {_type_name(feature)}; give {{\"type\": \"Feature\", \"geometry\": ..., \"properties\": ...}}")
    geometry = feature.get("geometry")
    if not isinstance(geometry, Mapping):
        raise ScenarioError(f"{where}: the geometry is {_show(geometry)}; give the feature a geometry")
    props = feature.get("properties")
    if props is None:
        props = {}
    if not isinstance(props, Mapping):
        raise ScenarioError(f"{where}: the properties are {_show(props)}, not an object; give \"properties\": {{...}} or null")
    return geometry, props


def _position(value: object, where: str) -> tuple[float, float]:
    """(lat_deg, lon_deg) from a GeoJSON [lon, lat] or [lon, lat, alt]."""
    if (
        not isinstance(value, list)
        or len(value) not in (2, 3)
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
    ):
        raise ScenarioError(f"{where}: expected {_POSITION_TEXT}, got {_show(value)}")
    numbers = [_as_float(x) for x in value]
    for label, given, x in zip(("longitude", "latitude", "altitude"), value, numbers, strict=False):
        if not math.isfinite(x):
            raise ScenarioError(f"{where}: {label} {_show(given)} is not a finite number; give {_POSITION_TEXT}")
    lon, lat = numbers[0], numbers[1]
    if not -90.0 <= lat <= 90.0:
        hint = " (is it [latitude, longitude]?)" if -90.0 <= lon <= 90.0 else ""
        raise ScenarioError(f"{where}: latitude {_fmt(lat)} is out of range [-90, 90]{hint}; GeoJSON positions are [longitude, latitude]")
    if not -180.0 <= lon <= 180.0:
        raise ScenarioError(f"{where}: longitude {_fmt(lon)} is out of range [-180, 180]; GeoJSON positions are [longitude, latitude] in decimal degrees")
    return lat, lon


def _sensor_id(props: Mapping[str, object], feature: object, k: int, where: str) -> str:
    value = props.get("id")
    if value is None and isinstance(feature, Mapping):
        value = feature.get("id")
    if value is None:
        return str(k)
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise ScenarioError(f"{where}: id {_show(value)} is not a string or number; give the sensor's id as a string")
    if isinstance(value, str):
        text = value.strip()
    elif isinstance(value, float) and math.isfinite(value) and value.is_integer():
        text = str(int(value))  # 3.0 and 3 are the same sensor to a person
    else:
        text = str(value)
    if not text:
        raise ScenarioError(f"{where}: empty id; give every sensor an id")
    return text


def _json_optional(props: Mapping[str, object], field: str, where: str) -> float | None:
    value = props.get(field)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        # Strings are refused rather than converted: a quoted number is usually an export that
        # lost its types, and guessing would hide it.
        raise ScenarioError(f"{where}: {field} {_show(value)} is not a number; write it without quotes; {_FIX[field]}")
    number = _as_float(value)
    if not math.isfinite(number):
        raise ScenarioError(f"{where}: {field} {_show(value)} is not a finite number; {_FIX[field]}")
    if number < 0:
        raise ScenarioError(f"{where}: {field} {_fmt(number)} is negative; {_FIX[field]}")
    return number


# --- message helpers -------------------------------------------------------------------------


def _as_float(x: int | float) -> float:
    try:
        return float(x)
    except OverflowError:  # an integer beyond float's range is as unusable as infinity
        return math.inf


def _fmt(x: float) -> str:
    return f"{x:.10g}"


def _show(value: object, limit: int = 60) -> str:
    """A JSON value on one short line, for messages."""
    try:
        text = json.dumps(value, ensure_ascii=False)
    except (TypeError, ValueError):
        text = repr(value)
    text = _one_line(text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _type_name(value: object) -> str:
    if isinstance(value, Mapping):
        kind = value.get("type")
        return f"a {kind}" if isinstance(kind, str) and kind else "an object without a \"type\""
    return _show(value)


def _one_line(text: str) -> str:
    return " ".join(text.split())
