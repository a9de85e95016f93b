"""QGC WPL 110 `.waypoints` files (the plain-text mission format of QGroundControl, Mission
Planner, MAVProxy and pymavlink), ArduPilot convention: seq 0 is home.

One header line `QGC WPL 110`, then one line per item, tab-separated:

    seq  current  frame  command  param1  param2  param3  param4  lat  lon  alt  autocontinue

params, lat and lon with 8 decimals, alt with 6, as ArduPilot's own tools write them.
Latitude and longitude are written from the items' 1e-7 degree integers, so they are exact, and
read back by rounding to 1e-7 degrees. Items built by the exporter have finite params with at most
8 decimals and altitudes with at most 6, so `read_waypoints(write_waypoints(items))` returns
equal items; other values are rounded to those decimals, which is the format's resolution.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from mission.errors import PlanFileError
from mission.fileio import read_text, write_atomic
from mission.items import MissionItem, deg_to_e7

HEADER = "QGC WPL 110"
_FIELDS = 12


def format_waypoints(items: Sequence[MissionItem]) -> str:
    """The file's text for `items` (seq taken from the items, which must be 0..n-1)."""
    lines = [HEADER]
    for i, it in enumerate(items):
        if it.seq != i:
            raise ValueError(f"item {i} has seq {it.seq}; a .waypoints file numbers items 0..n-1")
        params = (it.param1, it.param2, it.param3, it.param4)
        if any(math.isinf(v) for v in params) or not math.isfinite(it.z):
            raise ValueError(f"item {i}: a parameter or the altitude is infinite or not a number")
        lines.append(
            "\t".join(
                (
                    str(it.seq),
                    str(it.current),
                    str(it.frame),
                    str(it.command),
                    f"{it.param1:.8f}",
                    f"{it.param2:.8f}",
                    f"{it.param3:.8f}",
                    f"{it.param4:.8f}",
                    _e7_text(it.x),
                    _e7_text(it.y),
                    f"{it.z:.6f}",
                    str(it.autocontinue),
                )
            )
        )
    return "\n".join(lines) + "\n"


def _e7_text(value: int) -> str:
    """An exact decimal for value * 1e-7 with 8 decimals (no float rounding on the way)."""
    sign = "-" if value < 0 else ""
    whole, frac = divmod(abs(int(value)), 10**7)
    return f"{sign}{whole}.{frac:07d}0"


def write_waypoints(path: str | os.PathLike[str], items: Sequence[MissionItem]) -> Path:
    """Write `items` as a QGC WPL 110 file, atomically."""
    return write_atomic(path, format_waypoints(items))


def parse_waypoints(text: str, *, source: str = "<waypoints>") -> list[MissionItem]:
    """Items from a file's text. Raises PlanFileError naming the line and the reason.

    Fields may be separated by tabs or spaces (both exist in the wild); blank lines are skipped;
    seq must count 0, 1, 2, ... from the first item. param1-4 may be "nan" (MAVLink's "use the
    default"); latitude, longitude and altitude must be finite."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip()[:40] if lines else ""
        raise PlanFileError(f"{source}:1: not a QGC WPL 110 file (first line {first!r}, expected {HEADER!r})")
    items: list[MissionItem] = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split()
        if len(fields) != _FIELDS:
            raise PlanFileError(f"{source}:{lineno}: {len(fields)} fields, expected {_FIELDS}")
        where = f"{source}:{lineno}"
        seq, current, frame, command = (_int(where, name, v) for name, v in zip(("seq", "current", "frame", "command"), fields[:4]))
        p1, p2, p3, p4 = (
            _float(where, name, v, allow_nan=True) for name, v in zip(("param1", "param2", "param3", "param4"), fields[4:8])
        )
        lat, lon, alt = (_float(where, name, v) for name, v in zip(("latitude", "longitude", "altitude"), fields[8:11]))
        autocontinue = _int(where, "autocontinue", fields[11])
        if seq != len(items):
            raise PlanFileError(f"{where}: seq {seq} out of order, expected {len(items)}")
        if current not in (0, 1):
            raise PlanFileError(f"{where}: current must be 0 or 1, not {current}")
        if autocontinue not in (0, 1):
            raise PlanFileError(f"{where}: autocontinue must be 0 or 1, not {autocontinue}")
        if not (0 <= frame <= 255 and 0 <= command <= 65535):
            raise PlanFileError(f"{where}: frame {frame} or command {command} out of range")
        if not -90.0 <= lat <= 90.0:
            raise PlanFileError(f"{where}: latitude {lat} outside -90..90")
        if not -180.0 <= lon <= 180.0:
            raise PlanFileError(f"{where}: longitude {lon} outside -180..180")
        items.append(
            MissionItem(
                seq=seq,
                command=command,
                frame=frame,
                param1=p1,
                param2=p2,
                param3=p3,
                param4=p4,
                x=deg_to_e7(lat),
                y=deg_to_e7(lon),
                z=alt,
                current=current,
                autocontinue=autocontinue,
            )
        )
    return items


def read_waypoints(path: str | os.PathLike[str]) -> list[MissionItem]:
    """Items from a `.waypoints` file; PlanFileError (with the line number) if it is malformed."""
    p = Path(path)
    text = read_text(p, "mission file")
    return parse_waypoints(text, source=str(p))


def _int(where: str, name: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise PlanFileError(f"{where}: {name} {text[:20]!r} is not an integer") from None


def _float(where: str, name: str, text: str, *, allow_nan: bool = False) -> float:
    try:
        value = float(text)
    except ValueError:
        raise PlanFileError(f"{where}: {name} {text[:20]!r} is not a number") from None
    if math.isinf(value) or (math.isnan(value) and not allow_nan):
        raise PlanFileError(f"{where}: {name} is {text[:20]!r}, not a finite number")
    return value
