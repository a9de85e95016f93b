"""mission.fieldinput: sensors (CSV, GeoJSON) and polygons (GeoJSON) read from real files into
(lat, lon) degrees, and every malformed file refused with one line naming the file, the line or
feature, the field and the fix."""

from __future__ import annotations

import json
import os
import random
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest

from mission.errors import ScenarioError
from mission.fieldinput import (
    PolygonRecord,
    SensorRecord,
    parse_polygons_geojson,
    parse_sensors_csv,
    parse_sensors_geojson,
    read_polygons,
    read_sensors,
)


def write(tmp_path: Path, name: str, content: str | bytes | object) -> Path:
    """`content` as the file `name`: bytes as they are, text as UTF-8, anything else as JSON."""
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content, encoding="utf-8", newline="")
    else:
        path.write_text(json.dumps(content), encoding="utf-8")
    return path


def error(call: Callable[[], object]) -> str:
    """The message of the ScenarioError `call` raises, checked to be one line."""
    with pytest.raises(ScenarioError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message and message.strip() == message
    return message


def point(lon: object, lat: object, *, props: dict[str, object] | None = None, **extra: object) -> dict[str, object]:
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat]}, "properties": props, **extra}


def collection(*features: object) -> dict[str, object]:
    return {"type": "FeatureCollection", "features": list(features)}


def polygon(ring: list[list[float]], **props: object) -> dict[str, object]:
    return {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]}, "properties": props or None}


#: An open square of lon 149.16..149.17, lat -35.37..-35.36 as GeoJSON [lon, lat].
SQUARE = [[149.16, -35.37], [149.17, -35.37], [149.17, -35.36], [149.16, -35.36]]


# --- sensors CSV -----------------------------------------------------------------------------


def test_a_full_csv_is_read_with_columns_in_any_order(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "sensors.csv",
        "\ufeff# surveyed 2024-05-02\n"
        " min_data_bits , lon_deg,id ,lat_deg, height_m,uncertainty_radius_m\n"
        "\n"
        "2e7, 149.1652, S1, -35.3632, 1.5, 10\n"
        "  # S2 was not found\n"
        ', 149.1660 ,"S 3",-35.3640,,\n'
        ",,,,,\n",
    )
    sensors = read_sensors(path)
    assert sensors == (
        SensorRecord(id="S1", lat_deg=-35.3632, lon_deg=149.1652, height_m=1.5, uncertainty_radius_m=10.0, min_data_bits=2e7, source=f"{path} line 4"),
        SensorRecord(id="S 3", lat_deg=-35.3640, lon_deg=149.1660, source=f"{path} line 6"),
    )


def test_optional_columns_may_be_absent(tmp_path: Path) -> None:
    path = write(tmp_path, "s.CSV", "id,lat_deg,lon_deg\r\nA,10,20\r\nB,-10.5,-20.25\r\n")
    sensors = read_sensors(path)
    assert [(s.id, s.lat_deg, s.lon_deg) for s in sensors] == [("A", 10.0, 20.0), ("B", -10.5, -20.25)]
    assert all(s.height_m is None and s.uncertainty_radius_m is None and s.min_data_bits is None for s in sensors)
    assert sensors[1].source == f"{path} line 3"  # CRLF counts as one line end


def test_parse_sensors_csv_takes_text_and_its_source() -> None:
    (sensor,) = parse_sensors_csv("id,lat_deg,lon_deg\nX,1,2\n", source="upload.csv")
    assert (sensor.id, sensor.source) == ("X", "upload.csv line 2")


def test_missing_column(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id, lat_deg\nS1, 1\n")
    message = error(lambda: read_sensors(path))
    assert message.startswith(f"{path}: missing column 'lon_deg' (the header has id, lat_deg)")
    assert "id, lat_deg, lon_deg[, height_m, uncertainty_radius_m, min_data_bits]" in message


def test_unknown_column_suggests_the_close_one(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "# header next\nid,lat,lon_deg,colour\nS1,1,2,red\n")
    message = error(lambda: read_sensors(path))
    assert message.startswith(f"{path} line 2: unknown columns 'lat' (did you mean 'lat_deg'?), 'colour'")
    assert message.endswith("the columns are id, lat_deg, lon_deg[, height_m, uncertainty_radius_m, min_data_bits]")


def test_a_capitalised_column_is_pointed_at_its_name(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "ID,lat_deg,lon_deg\nS1,1,2\n")
    assert "unknown column 'ID' (did you mean 'id'?)" in error(lambda: read_sensors(path))


def test_a_semicolon_separated_file_is_recognised(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id;lat_deg;lon_deg\nS1;1;2\n")
    message = error(lambda: read_sensors(path))
    assert message.startswith(f"{path} line 1: unknown column 'id;lat_deg;lon_deg'") and "separated by ';'" in message


@pytest.mark.parametrize(
    ("header", "expected"),
    [("id,lat_deg,lon_deg,", "column 4 of the header has no name"), ("id,lat_deg,lon_deg,id", "column 'id' appears twice in the header (columns 1 and 4)")],
)
def test_a_bad_header_is_named(tmp_path: Path, header: str, expected: str) -> None:
    path = write(tmp_path, "sensors.csv", f"{header}\nS1,1,2,x\n")
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 1: {expected}")


@pytest.mark.parametrize(
    ("field", "cell", "expected"),
    [
        ("lat_deg", "abc", "lat_deg 'abc' is not a number; give the latitude in decimal degrees"),
        ("lon_deg", "149°10'E", "lon_deg \"149°10'E\" is not a number; give the longitude in decimal degrees"),
        ("height_m", "tall", "height_m 'tall' is not a number"),
        ("uncertainty_radius_m", "10m", "uncertainty_radius_m '10m' is not a number"),
        ("min_data_bits", "20 Mbit", "min_data_bits '20 Mbit' is not a number"),
        ("lat_deg", '"-35,36"', "lat_deg '-35,36' is not a number; use a decimal point, not a comma"),
    ],
)
def test_a_non_numeric_cell_names_line_and_field(tmp_path: Path, field: str, cell: str, expected: str) -> None:
    values = {"id": "S9", "lat_deg": "-35.36", "lon_deg": "149.16", "height_m": "1", "uncertainty_radius_m": "5", "min_data_bits": "1e6"}
    values[field] = cell
    path = write(tmp_path, "sensors.csv", ",".join(values) + "\nS1,-35,149,1,5,1e6\n" + ",".join(values.values()) + "\n")
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 3: {expected}")


@pytest.mark.parametrize("field", ["lat_deg", "lon_deg", "height_m", "uncertainty_radius_m", "min_data_bits"])
@pytest.mark.parametrize("cell", ["nan", "inf", "-Infinity"])
def test_nan_and_infinity_are_refused(tmp_path: Path, field: str, cell: str) -> None:
    values = {"id": "S1", "lat_deg": "1", "lon_deg": "2", "height_m": "1", "uncertainty_radius_m": "5", "min_data_bits": "1"}
    values[field] = cell
    path = write(tmp_path, "sensors.csv", ",".join(values) + "\n" + ",".join(values.values()) + "\n")
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 2: {field} {cell} is not a finite number")


def test_latitude_out_of_range(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id,lat_deg,lon_deg\nS1,1,2\nS2,3,4\nS3,5,6\nS4,91.5,149\n")
    assert error(lambda: read_sensors(path)) == f"{path} line 5: lat_deg 91.5 is out of range [-90, 90]; give the latitude in decimal degrees"


def test_swapped_latitude_and_longitude_are_suspected(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id,lat_deg,lon_deg\nS1,149.16,-35.36\n")
    message = error(lambda: read_sensors(path))
    assert message.startswith(f"{path} line 2: lat_deg 149.16 is out of range [-90, 90]") and "swapped" in message


@pytest.mark.parametrize("lat", ["90.000001", "-90.000001"])
def test_latitude_just_out_of_range(tmp_path: Path, lat: str) -> None:
    path = write(tmp_path, "sensors.csv", f"id,lat_deg,lon_deg\nS1,{lat},149\n")
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 2: lat_deg {lat} is out of range [-90, 90]")


@pytest.mark.parametrize("lon", ["200", "-180.5", "180.000001"])
def test_longitude_out_of_range(tmp_path: Path, lon: str) -> None:
    path = write(tmp_path, "sensors.csv", f"id,lat_deg,lon_deg\nS1,-35,{lon}\n")
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 2: lon_deg {lon} is out of range [-180, 180]")


def test_the_range_edges_are_allowed(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id,lat_deg,lon_deg,height_m\nN,90,180,0\nS,-90,-180,0\n")
    assert [(s.lat_deg, s.lon_deg, s.height_m) for s in read_sensors(path)] == [(90.0, 180.0, 0.0), (-90.0, -180.0, 0.0)]


@pytest.mark.parametrize("field", ["height_m", "uncertainty_radius_m", "min_data_bits"])
def test_negative_optional_values_are_refused(tmp_path: Path, field: str) -> None:
    path = write(tmp_path, "sensors.csv", f"id,lat_deg,lon_deg,{field}\nS1,1,2,3\nS2,1,2,-0.5\n")
    message = error(lambda: read_sensors(path))
    assert message.startswith(f"{path} line 3: {field} -0.5 is negative") and "0 or more" in message


def test_duplicate_id_names_both_lines(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id,lat_deg,lon_deg\nS1,1,2\nS2,1,2\nS3,1,2\n# moved\n\nS3 ,3,4\n")
    assert error(lambda: read_sensors(path)) == f"{path} line 7: duplicate id 'S3' (first on line 4); give every sensor its own id"


def test_empty_id(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id,lat_deg,lon_deg\nS1,1,2\n  ,3,4\n")
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 3: empty id")


@pytest.mark.parametrize("field", ["lat_deg", "lon_deg"])
def test_an_empty_required_cell(tmp_path: Path, field: str) -> None:
    cells = {"lat_deg": "1", "lon_deg": "2"}
    cells[field] = ""
    path = write(tmp_path, "sensors.csv", f"id,lat_deg,lon_deg\nS1,{cells['lat_deg']},{cells['lon_deg']}\n")
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 2: {field} is empty")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("id,lat_deg,lon_deg\n\n# none yet\n", "no sensors (the file has a header but no rows)"),
        ("", "no header and no sensors (the file is empty)"),
        ("# only a comment\n\n", "no header and no sensors"),
    ],
)
def test_no_sensors_at_all(tmp_path: Path, text: str, expected: str) -> None:
    path = write(tmp_path, "sensors.csv", text)
    assert error(lambda: read_sensors(path)).startswith(f"{path}: {expected}")


@pytest.mark.parametrize(("row", "count"), [("S2,1,2,3", 4), ("S2,1", 2), ("S2,1,2,", 4)])
def test_a_row_with_the_wrong_number_of_cells(tmp_path: Path, row: str, count: int) -> None:
    path = write(tmp_path, "sensors.csv", f"id,lat_deg,lon_deg\nS1,1,2\n{row}\n")
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 3: {count} cells for the 3 columns of the header (id, lat_deg, lon_deg)")


def test_an_unclosed_quote(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", 'id,lat_deg,lon_deg\n"S1,1,2\n')
    assert error(lambda: read_sensors(path)).startswith(f'{path} line 2: a quote (") is not closed')


# --- sensors GeoJSON -------------------------------------------------------------------------


def test_geojson_positions_become_lat_lon(tmp_path: Path) -> None:
    data = collection(
        point(149.1652, -35.3632, props={"id": "S1", "height_m": 1.5, "uncertainty_radius_m": 10, "min_data_bits": 2e7, "marker-color": "#f00"}),
        {"type": "Feature", "id": 7, "geometry": {"type": "Point", "coordinates": [149.17, -35.37, 584.0]}, "properties": {"height_m": None}},
        point(149.18, -35.38),
    )
    path = write(tmp_path, "sensors.geojson", data)
    first, second, third = read_sensors(path)
    assert first == SensorRecord(
        id="S1", lat_deg=-35.3632, lon_deg=149.1652, height_m=1.5, uncertainty_radius_m=10.0, min_data_bits=2e7, source=f"{path} feature 1"
    )
    # The altitude of a 3D position is above the ellipsoid, not the height above home.
    assert (second.id, second.lat_deg, second.lon_deg, second.height_m, second.source) == ("7", -35.37, 149.17, None, f"{path} feature 2")
    assert (third.id, third.lat_deg, third.lon_deg) == ("3", -35.38, 149.18)  # no id anywhere: its position


def test_the_id_property_wins_over_the_features_id_and_json_suffix_works(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.json", collection(point(1, 2, props={"id": "A"}, id="f-1"), point(3, 4, props={"id": 2.0})))
    assert [s.id for s in read_sensors(path)] == ["A", "2"]


def test_parse_sensors_geojson_takes_decoded_data() -> None:
    (sensor,) = parse_sensors_geojson(collection(point(10.0, 50.0)), source="mem.geojson")
    assert (sensor.lat_deg, sensor.lon_deg, sensor.source) == (50.0, 10.0, "mem.geojson feature 1")


def test_a_linestring_where_a_point_is_expected(tmp_path: Path) -> None:
    line = {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[1, 2], [3, 4]]}, "properties": {}}
    path = write(tmp_path, "sensors.geojson", collection(point(1, 2), line))
    assert error(lambda: read_sensors(path)).startswith(f"{path} feature 2: expected a Point geometry, got a LineString")


@pytest.mark.parametrize(
    ("data", "got"),
    [({"type": "Point", "coordinates": [1, 2]}, "a Point"), ([1, 2], "[1, 2]"), ({"features": []}, 'an object without a "type"')],
)
def test_sensors_need_a_feature_collection(tmp_path: Path, data: object, got: str) -> None:
    path = write(tmp_path, "sensors.geojson", data)
    assert error(lambda: read_sensors(path)) == f"{path}: expected a FeatureCollection of Point features, one per sensor, got {got}"


@pytest.mark.parametrize(
    ("coordinates", "expected"),
    [
        ([200, 10], "coordinates: longitude 200 is out of range [-180, 180]"),
        ([149.16, -95], "coordinates: latitude -95 is out of range [-90, 90]"),
        ([149.16, 90.000001], "coordinates: latitude 90.000001 is out of range [-90, 90]"),
        ([-180.000001, 1], "coordinates: longitude -180.000001 is out of range [-180, 180]"),
        (["149.16", -35], "coordinates: expected [longitude, latitude]"),
        ([149.16], "coordinates: expected [longitude, latitude]"),
        ([1, 2, 3, 4], "coordinates: expected [longitude, latitude]"),
        ([True, 2], "coordinates: expected [longitude, latitude]"),
    ],
)
def test_bad_point_coordinates_name_the_feature(tmp_path: Path, coordinates: list[object], expected: str) -> None:
    bad = {"type": "Feature", "geometry": {"type": "Point", "coordinates": coordinates}, "properties": None}
    path = write(tmp_path, "sensors.geojson", collection(point(1, 2), bad))
    assert error(lambda: read_sensors(path)).startswith(f"{path} feature 2 {expected}")


def test_lat_lon_order_in_geojson_is_suspected(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.geojson", collection(point(-35.36, 149.16)))
    assert "(is it [latitude, longitude]?)" in error(lambda: read_sensors(path))


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('[NaN, 1]', "coordinates: longitude NaN is not a finite number"),
        ('[1, Infinity]', "coordinates: latitude Infinity is not a finite number"),
        ('[1, 1e400]', "coordinates: latitude Infinity is not a finite number"),
        ('[1, 2, NaN]', "coordinates: altitude NaN is not a finite number"),
        ("[1, " + "9" * 400 + "]", "coordinates: latitude 999"),
    ],
)
def test_non_finite_coordinates(tmp_path: Path, text: str, expected: str) -> None:
    body = '{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": {"type": "Point", "coordinates": %s}, "properties": {}}]}'
    path = write(tmp_path, "sensors.geojson", body % text)
    message = error(lambda: read_sensors(path))
    assert message.startswith(f"{path} feature 1 {expected}") and "not a finite number" in message


@pytest.mark.parametrize(
    ("props", "expected"),
    [
        ({"height_m": -1}, "height_m -1 is negative"),
        ({"uncertainty_radius_m": -2.5}, "uncertainty_radius_m -2.5 is negative"),
        ({"min_data_bits": -1e6}, "min_data_bits -1000000 is negative"),
        ({"height_m": "1.5"}, 'height_m "1.5" is not a number; write it without quotes'),
        ({"min_data_bits": True}, "min_data_bits true is not a number"),
        ({"id": ""}, "empty id"),
        ({"id": ["S1"]}, 'id ["S1"] is not a string or number'),
    ],
)
def test_bad_sensor_properties_name_feature_and_field(tmp_path: Path, props: dict[str, object], expected: str) -> None:
    path = write(tmp_path, "sensors.geojson", collection(point(1, 2), point(3, 4), point(5, 6, props=props)))
    assert error(lambda: read_sensors(path)).startswith(f"{path} feature 3: {expected}")


def test_nan_property(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.geojson", '{"type": "FeatureCollection", "features": [{"type": "Feature", '
                 '"geometry": {"type": "Point", "coordinates": [1, 2]}, "properties": {"uncertainty_radius_m": NaN}}]}')
    assert error(lambda: read_sensors(path)).startswith(f"{path} feature 1: uncertainty_radius_m NaN is not a finite number")


def test_duplicate_geojson_id_names_both_features(tmp_path: Path) -> None:
    # The positional id "2" of feature 2 collides with feature 3's explicit one.
    path = write(tmp_path, "sensors.geojson", collection(point(1, 2, props={"id": "A"}), point(3, 4), point(5, 6, props={"id": "2"})))
    assert error(lambda: read_sensors(path)) == f"{path} feature 3: duplicate id '2' (first in feature 2); give every sensor its own id"


@pytest.mark.parametrize(
    ("feature", "expected"),
    [
        ({"type": "Feature", "geometry": None, "properties": {}}, "feature 1: the geometry is null"),
        ({"type": "Feature", "geometry": {"type": "Point", "coordinates": [1, 2]}, "properties": [1]}, "feature 1: the properties are [1]"),
        ({"type": "Point", "coordinates": [1, 2]}, "feature 1: expected a Feature, got a Point"),
    ],
)
def test_malformed_features(tmp_path: Path, feature: object, expected: str) -> None:
    path = write(tmp_path, "sensors.geojson", collection(feature))
    assert error(lambda: read_sensors(path)).startswith(f"{path} {expected}")


def test_no_sensor_features(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.geojson", collection())
    assert error(lambda: read_sensors(path)).startswith(f"{path}: no sensors")


def test_features_that_are_not_a_list(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.geojson", {"type": "FeatureCollection", "features": {"a": 1}})
    assert error(lambda: read_sensors(path)).startswith(f'{path}: the FeatureCollection\'s features are {{"a": 1}}, not a list')


# --- polygons --------------------------------------------------------------------------------


def test_a_bare_closed_polygon(tmp_path: Path) -> None:
    path = write(tmp_path, "site.geojson", {"type": "Polygon", "coordinates": [[*SQUARE, SQUARE[0]]]})
    (site,) = read_polygons(path)
    # (lat, lon) from GeoJSON's [lon, lat], and the closing vertex dropped.
    assert site == PolygonRecord(name="site 1", vertices_deg=tuple((lat, lon) for lon, lat in SQUARE), source=str(path))
    assert site.vertices_deg[0] == (-35.37, 149.16)


def test_a_feature_with_name_and_margin(tmp_path: Path) -> None:
    path = write(tmp_path, "zones.geojson", polygon(SQUARE[:3], name=" tower ", margin_m=25))
    (zone,) = read_polygons(path)
    assert (zone.name, zone.margin_m, zone.source) == ("tower", 25.0, f"{path} feature 1")
    assert zone.vertices_deg == ((-35.37, 149.16), (-35.37, 149.17), (-35.36, 149.17))  # an open ring is kept whole


def test_a_collection_with_default_names_and_multipolygon_parts(tmp_path: Path) -> None:
    shifted = [[lon + 1, lat] for lon, lat in SQUARE]
    multi = {"type": "Feature", "geometry": {"type": "MultiPolygon", "coordinates": [[SQUARE], [shifted + [shifted[0]]]]}, "properties": {"margin_m": 5}}
    path = write(tmp_path, "zones.json", collection(polygon(SQUARE), polygon(SQUARE, name="lake"), multi))
    zones = read_polygons(path)
    assert [(z.name, z.margin_m, z.source) for z in zones] == [
        ("zones 1", None, f"{path} feature 1"),
        ("lake", None, f"{path} feature 2"),
        ("zones 3 part 1", 5.0, f"{path} feature 3 part 1"),
        ("zones 3 part 2", 5.0, f"{path} feature 3 part 2"),
    ]
    assert zones[3].vertices_deg == tuple((lat, lon) for lon, lat in shifted)


def test_parse_polygons_names_by_the_sources_stem() -> None:
    (zone,) = parse_polygons_geojson({"type": "MultiPolygon", "coordinates": [[SQUARE]]}, source="dir/nofly.geojson")
    assert (zone.name, zone.source) == ("nofly 1 part 1", "dir/nofly.geojson part 1")


def test_holes_are_refused(tmp_path: Path) -> None:
    hole = [[149.162, -35.368], [149.168, -35.368], [149.168, -35.362]]
    feature = {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [SQUARE, hole]}, "properties": {}}
    path = write(tmp_path, "site.geojson", collection(polygon(SQUARE), feature))
    message = error(lambda: read_polygons(path))
    assert message.startswith(f"{path} feature 2: the polygon has 1 hole (2 rings); holes are not supported")
    assert "give each hole as its own no-fly zone" in message


@pytest.mark.parametrize(
    "ring",
    [
        [[1, 2], [3, 4]],
        [[1, 2], [3, 4], [1, 2]],  # closed: two distinct vertices
        [[1, 2], [3, 4], [3, 4], [1, 2]],
        [],
    ],
)
def test_fewer_than_three_distinct_vertices(tmp_path: Path, ring: list[list[float]]) -> None:
    path = write(tmp_path, "zones.geojson", collection(polygon(SQUARE), polygon(ring, name="bad")))
    message = error(lambda: read_polygons(path))
    assert message.startswith(f"{path} feature 2: the polygon has") and "distinct vertices; a polygon needs at least 3" in message


def test_a_vertex_out_of_range_is_named(tmp_path: Path) -> None:
    ring = [[149.16, -35.37], [149.17, -35.37], [149.17, -35.36], [200, -35.36]]
    path = write(tmp_path, "zones.geojson", collection(polygon(SQUARE), polygon(ring)))
    assert error(lambda: read_polygons(path)).startswith(f"{path} feature 2 vertex 4: longitude 200 is out of range [-180, 180]")


def test_a_bad_vertex_in_a_multipolygon_part(tmp_path: Path) -> None:
    multi = {"type": "MultiPolygon", "coordinates": [[SQUARE], [[[1, 2], [3, 4], "x"]]]}
    path = write(tmp_path, "zones.geojson", multi)
    assert error(lambda: read_polygons(path)).startswith(f"{path} part 2 vertex 3: expected [longitude, latitude]")


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (collection(point(1, 2)), " feature 1: expected a Polygon or MultiPolygon geometry, got a Point"),
        ({"type": "Feature", "geometry": {"type": "LineString", "coordinates": SQUARE}, "properties": {}}, " feature 1: expected a Polygon or MultiPolygon geometry, got a LineString"),
        ({"type": "GeometryCollection", "geometries": []}, ": expected a Polygon, a Feature with a Polygon, or a FeatureCollection of Polygon features, got a GeometryCollection"),
        ({"type": "Polygon", "coordinates": []}, ": the polygon has no rings"),
        ({"type": "Polygon", "coordinates": [[1, 2]]}, " vertex 1: expected [longitude, latitude]"),
        ({"type": "MultiPolygon", "coordinates": []}, ": the MultiPolygon has no polygons"),
        (collection(), ": no polygons"),
        ('"Polygon"', ': expected a Polygon, a Feature with a Polygon, or a FeatureCollection of Polygon features, got "Polygon"'),
    ],
)
def test_wrong_polygon_structures(tmp_path: Path, data: object, expected: str) -> None:
    path = write(tmp_path, "zones.geojson", data)  # a str is written as it is: '"Polygon"' is JSON
    assert error(lambda: read_polygons(path)).startswith(f"{path}{expected}")


@pytest.mark.parametrize(
    ("props", "expected"),
    [
        ({"margin_m": -1}, "margin_m -1 is negative"),
        ({"margin_m": "10"}, 'margin_m "10" is not a number'),
        ({"name": 3}, "name 3 is not a string"),
    ],
)
def test_bad_polygon_properties(tmp_path: Path, props: dict[str, object], expected: str) -> None:
    path = write(tmp_path, "zones.geojson", collection(polygon(SQUARE), polygon(SQUARE, **props)))
    assert error(lambda: read_polygons(path)).startswith(f"{path} feature 2: {expected}")


# --- files -----------------------------------------------------------------------------------


@pytest.mark.parametrize(("reader", "accepted"), [(read_sensors, ".csv, .geojson, .json"), (read_polygons, ".geojson, .json")])
@pytest.mark.parametrize("name", ["sensors.txt", "sensors"])
def test_an_unknown_suffix_names_the_accepted_ones(tmp_path: Path, reader: Callable[[Path], object], accepted: str, name: str) -> None:
    path = write(tmp_path, name, "id,lat_deg,lon_deg\nS1,1,2\n")
    message = error(lambda: reader(path))
    assert message.startswith(f"{path}: a ") and f"must end in {accepted}" in message


@pytest.mark.parametrize("reader", [read_sensors, read_polygons])
def test_a_missing_file(tmp_path: Path, reader: Callable[[Path], object]) -> None:
    path = tmp_path / "absent.geojson"
    message = error(lambda: reader(path))
    assert message.startswith(f"{path}: cannot read the ") and "No such file or directory" in message


def test_a_folder_instead_of_a_file(tmp_path: Path) -> None:
    path = tmp_path / "dir.csv"
    path.mkdir()
    assert "Is a directory" in error(lambda: read_sensors(path))


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root reads files whatever their mode")
def test_an_unreadable_file(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id,lat_deg,lon_deg\nS1,1,2\n")
    path.chmod(0)
    try:
        assert error(lambda: read_sensors(path)).startswith(f"{path}: cannot read the sensor file: Permission denied")
    finally:
        path.chmod(0o644)


def test_the_os_reason_is_given(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """What a permission error says, where the test runs as root and chmod cannot cause one."""
    path = write(tmp_path, "zones.geojson", json.dumps(polygon(SQUARE)))

    def refuse(self: Path) -> bytes:
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", refuse)
    assert error(lambda: read_polygons(path)).startswith(f"{path}: cannot read the polygon file: Permission denied; ")


def test_not_utf8_names_the_line(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id,lat_deg,lon_deg\nS1,1,2\nCaf\xe9,3,4\n".encode("latin-1"))
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 3: not UTF-8: byte 0xe9")


def test_utf16_is_recognised(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.csv", "id,lat_deg,lon_deg\nS1,1,2\n".encode("utf-16"))
    assert error(lambda: read_sensors(path)).startswith(f"{path} line 1: not UTF-8 (it looks like UTF-16)")


def test_invalid_json_gives_line_and_column(tmp_path: Path) -> None:
    # The stray "}" is the 24th character of line 3.
    path = write(tmp_path, "zones.geojson", '{"type": "FeatureCollection",\n  "features": [\n    {"type": "Feature",}\n]}')
    message = error(lambda: read_polygons(path))
    assert message.startswith(f"{path} line 3 column 24: not valid JSON: Expecting property name")


def test_a_json_bom_is_tolerated(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors.geojson", "\ufeff" + json.dumps(collection(point(1, 2))))
    assert read_sensors(path)[0].lat_deg == 2.0


@pytest.mark.parametrize("text", ["[" * 100_000, "[" + "1" * 5000 + "]"])
def test_pathological_json_is_a_scenario_error(tmp_path: Path, text: str) -> None:
    path = write(tmp_path, "zones.geojson", text)
    assert error(lambda: read_polygons(path)).startswith(f"{path}: not usable JSON")


@pytest.mark.parametrize("seed", range(3))
def test_no_mangled_file_escapes_as_a_traceback(tmp_path: Path, seed: int) -> None:
    """Bytes flipped, cut or dropped anywhere in valid files: each read returns records or
    raises a one-line ScenarioError naming the file, never anything else."""
    rng = random.Random(seed)
    originals = {
        "sensors.csv": b"id,lat_deg,lon_deg,height_m\nS1,-35.36,149.16,1\n\"S2\",-35.37,149.17,\n",
        "sensors.geojson": json.dumps(collection(point(149.16, -35.36, props={"id": "S1", "height_m": 2}), point(149.17, -35.37))).encode(),
        "zones.geojson": json.dumps(collection(polygon([*SQUARE, SQUARE[0]], name="z", margin_m=3))).encode(),
    }
    outcomes: Counter[tuple[str, str]] = Counter()
    for name, original in originals.items():
        reader = read_polygons if name.startswith("zones") else read_sensors
        for _ in range(150):
            data = bytearray(original)
            at = rng.randrange(len(data))
            action = rng.randrange(3)
            if action == 0:
                data[at] = rng.randrange(256)
            elif action == 1:
                del data[at:]
            else:
                del data[at : at + rng.randrange(1, 8)]
            path = write(tmp_path, name, bytes(data))
            try:
                reader(path)
            except ScenarioError as exc:
                assert str(exc).startswith(str(path)) and "\n" not in str(exc)
                outcomes[name, "refused"] += 1
            else:
                outcomes[name, "read"] += 1
    # Both ways out were taken for every kind of file, so the loop tested something.
    assert all(outcomes[name, how] for name in originals for how in ("read", "refused")), outcomes
