"""`wakeup.csv`: the sensors' wake-up schedule for payload software (the authoritative one;
the mission's wake-up commands carry the same windows).

Columns: sensor, start_s, end_s (s from mission start), first_slot, last_slot, slots, lat_deg,
lon_deg (the sensor's rough position), uncertainty_radius_m, command_seq (seq of the window's
wake-up item in UAV 1's mission), predicted_start_s (when that item fires by the mission's own
timing, `thinning.predict_times`). One row per window; a sensor may have several.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

from mission.errors import PlanFileError
from mission.export.items import UavMission
from mission.export.thinning import predict_times
from mission.geo import LocalFrame
from mission.plan import Plan, WakeWindow

COLUMNS = (
    "sensor",
    "start_s",
    "end_s",
    "first_slot",
    "last_slot",
    "slots",
    "lat_deg",
    "lon_deg",
    "uncertainty_radius_m",
    "command_seq",
    "predicted_start_s",
)


@dataclass(frozen=True, kw_only=True)
class WakeupRow:
    sensor: int
    start_s: float
    end_s: float
    first_slot: int
    last_slot: int
    slots: int
    lat_deg: float
    lon_deg: float
    uncertainty_radius_m: float
    command_seq: int
    predicted_start_s: float


def wakeup_rows(plan: Plan, uav1: UavMission) -> list[WakeupRow]:
    frame = LocalFrame.at(plan.scenario.area.home)
    # A vehicle that keeps time onboard opens every window at its planned start, on the mission
    # clock (wsn_wakeup.lua); any other fires the command where the mission reaches it.
    clock = plan.scenario.vehicle.timekeeping
    fired = None if clock else predict_times(uav1.items).depart_s
    sensors = {s.id: s for s in plan.sensors}
    rows = []
    for k, w in enumerate(plan.wake_windows()):
        s = sensors[w.sensor]
        lat, lon = (round(float(v), 8) for v in frame.to_wgs84(s.estimate_m))
        seq = uav1.wakeup_seq[k]
        rows.append(
            WakeupRow(
                sensor=w.sensor,
                start_s=round(w.start_s, 6),
                end_s=round(w.end_s, 6),
                first_slot=w.first_slot,
                last_slot=w.last_slot,
                slots=w.last_slot - w.first_slot + 1,
                lat_deg=lat,
                lon_deg=lon,
                uncertainty_radius_m=s.uncertainty_radius_m,
                command_seq=seq,
                predicted_start_s=round(w.start_s if fired is None else float(fired[seq]), 6),
            )
        )
    return rows


def format_wakeup_csv(rows: list[WakeupRow]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow(
            [
                r.sensor,
                f"{r.start_s:.6f}",
                f"{r.end_s:.6f}",
                r.first_slot,
                r.last_slot,
                r.slots,
                f"{r.lat_deg:.8f}",
                f"{r.lon_deg:.8f}",
                repr(float(r.uncertainty_radius_m)),
                r.command_seq,
                f"{r.predicted_start_s:.6f}",
            ]
        )
    return buf.getvalue()


def read_wakeup_csv(path: str | os.PathLike[str]) -> list[WakeupRow]:
    """Rows of a wakeup.csv; PlanFileError with the line number if malformed."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise PlanFileError(f"{p}: cannot read: {exc.strerror or exc}") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None or tuple(header) != COLUMNS:
        raise PlanFileError(f"{p}:1: header is not {','.join(COLUMNS)}")
    rows = []
    for values in reader:
        if not values:
            continue
        where = f"{p}:{reader.line_num}"
        if len(values) != len(COLUMNS):
            raise PlanFileError(f"{where}: {len(values)} fields, expected {len(COLUMNS)}")
        try:
            raw = dict(zip(COLUMNS, values))
            rows.append(
                WakeupRow(
                    **{
                        name: (int(v) if name in ("sensor", "first_slot", "last_slot", "slots", "command_seq") else float(v))
                        for name, v in raw.items()
                    }
                )
            )
        except ValueError as exc:
            raise PlanFileError(f"{where}: {exc}") from None
    return rows


def wake_windows_in(folder: str | os.PathLike[str], plan: Plan) -> list[WakeWindow]:
    """The wake-up schedule a flight of `plan` is checked against: folder/wakeup.csv when it is
    there (the authoritative schedule the payload was given), else the plan's own windows."""
    path = Path(folder) / "wakeup.csv"
    if not path.exists():
        return plan.wake_windows()
    return [WakeWindow(sensor=r.sensor, first_slot=r.first_slot, last_slot=r.last_slot, start_s=r.start_s, end_s=r.end_s) for r in read_wakeup_csv(path)]
