"""The mission exporter: Plan -> per-UAV MAVLink missions -> files.

    export_plan(plan, out_dir)                      write every format, return the paths
    prepare_export(plan) -> Export                  render in memory (missions + file texts)
    build_missions(plan) -> tuple[UavMission, ...]  the items alone

Files (ALL_FORMATS): "waypoints" -> uav<N>.waypoints (QGC WPL 110), "plan" -> uav<N>.plan
(QGroundControl JSON, with the fence as its geoFence), "geojson" -> plan.geojson, "csv" ->
wakeup.csv, "parm" -> uav<N>.parm (ArduCopter parameters, mission.export.params, the fence's
included), "script" -> scripts/wsn_wakeup.lua (the onboard Lua script of mission.ardupilot, when
UAV 1's mission has DO_SEND_SCRIPT_MESSAGE wake-ups: the folder goes to the vehicle's scripts/),
"fence" -> fence.waypoints (the site and no-fly polygons as FENCE items, every UAV's; written
even without a zone, as the site alone is a fence; mission.export.fence). Everything is rendered
before the first file is written, and each file is written atomically, so a failure leaves no
half-written file.

The parameters and their warnings (legs beyond what ArduCopter can be set for) are computed
whatever the formats: `Export.warnings` is data, the CLI prints it (or refuses, with --strict).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from mission.ardupilot import SCRIPT_NAME, TIMEKEEPER_NAME, has_timing_marks, is_wakeup_message, script_text
from mission.errors import ExportError
from mission.export.fence import FENCE_FILE, fence_items, polygons_of_items
from mission.export.geojson import format_geojson
from mission.export.items import WAKEUP_COMMANDS, UavMission, build_missions
from mission.export.params import ParamSet, ParamWarning, format_parm, mission_params
from mission.export.qgc_plan import format_qgc_plan
from mission.export.thinning import Tolerances, predict_times
from mission.export.wakeup import format_wakeup_csv, wakeup_rows
from mission.export.waypoints import format_waypoints, read_waypoints, write_waypoints
from mission.fileio import write_atomic
from mission.plan import Plan

ALL_FORMATS = ("waypoints", "plan", "geojson", "csv", "parm", "script", "fence")

#: Where the "script" format puts the onboard script, relative to the output folder.
SCRIPT_PATH = f"scripts/{SCRIPT_NAME}"
TIMEKEEPER_PATH = f"scripts/{TIMEKEEPER_NAME}"


@dataclass(frozen=True, kw_only=True)
class Export:
    """A rendered export: the missions, every file's name and text, and each UAV's parameters."""

    missions: tuple[UavMission, ...]
    files: tuple[tuple[str, str], ...]
    params: tuple[ParamSet, ...] = ()

    @property
    def warnings(self) -> tuple[ParamWarning, ...]:
        return tuple(w for p in self.params for w in p.warnings)

    def write(self, out_dir: str | os.PathLike[str]) -> list[Path]:
        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
            written = []
            for name, text in self.files:
                (out / name).parent.mkdir(parents=True, exist_ok=True)  # scripts/: made only once its turn comes
                written.append(write_atomic(out / name, text))
            return written
        except OSError as exc:
            raise ExportError(f"cannot write to {out}: {exc.strerror or exc}") from None


def parse_formats(formats: Iterable[str] | str) -> tuple[str, ...]:
    """Validated, de-duplicated formats in the canonical order; "all" means ALL_FORMATS."""
    names = [f.strip() for f in (formats.split(",") if isinstance(formats, str) else formats) if f.strip()]
    if "all" in names:
        return ALL_FORMATS
    unknown = [f for f in names if f not in ALL_FORMATS]
    if unknown:
        raise ExportError(f"unknown export format {unknown[0]!r} (choose from {', '.join(ALL_FORMATS)})")
    if not names:
        raise ExportError(f"no export format given (choose from {', '.join(ALL_FORMATS)})")
    return tuple(f for f in ALL_FORMATS if f in names)


def prepare_export(
    plan: Plan,
    formats: Iterable[str] | str = ALL_FORMATS,
    *,
    wakeup_command: str = "script",
    tolerances: Tolerances = Tolerances(),
) -> Export:
    chosen = parse_formats(formats)
    missions = build_missions(plan, wakeup_command=wakeup_command, tolerances=tolerances)
    params = tuple(mission_params(m, plan.scenario) for m in missions)
    fence = fence_items(plan.scenario)
    files: list[tuple[str, str]] = []
    if "waypoints" in chosen:
        files += [(f"uav{m.uav_id}.waypoints", format_waypoints(m.items)) for m in missions]
    if "plan" in chosen:
        # the geoFence from the items, so the .plan carries the very 1e-7 degrees fence.waypoints does
        polygons = polygons_of_items(fence)
        files += [(f"uav{m.uav_id}.plan", format_qgc_plan(m.items, fence=polygons)) for m in missions]
    if "geojson" in chosen:
        files.append(("plan.geojson", format_geojson(plan, missions)))
    if "csv" in chosen:
        files.append(("wakeup.csv", format_wakeup_csv(wakeup_rows(plan, missions[0]))))
    if "parm" in chosen:
        files += [(f"uav{p.uav_id}.parm", format_parm(p)) for p in params]
    if "script" in chosen:
        items = [i for m in missions for i in m.items]
        if any(is_wakeup_message(i) for i in items):
            files.append((SCRIPT_PATH, script_text()))
        if has_timing_marks(items):
            files.append((TIMEKEEPER_PATH, script_text(TIMEKEEPER_NAME)))
    if "fence" in chosen:
        files.append((FENCE_FILE, format_waypoints(fence)))
    return Export(missions=missions, files=tuple(files), params=params)


def export_plan(
    plan: Plan,
    out_dir: str | os.PathLike[str],
    formats: Iterable[str] | str = ALL_FORMATS,
    *,
    wakeup_command: str = "script",
    tolerances: Tolerances = Tolerances(),
) -> list[Path]:
    """Export `plan` into `out_dir` in `formats`; returns the written paths.

    Raises ExportError (a PlannerError: exit status 2 in the CLI) for an unknown format or
    wake-up command, or an unwritable folder."""
    return prepare_export(plan, formats, wakeup_command=wakeup_command, tolerances=tolerances).write(out_dir)


__all__ = [
    "ALL_FORMATS",
    "FENCE_FILE",
    "SCRIPT_PATH",
    "TIMEKEEPER_PATH",
    "WAKEUP_COMMANDS",
    "Export",
    "ParamSet",
    "ParamWarning",
    "Tolerances",
    "UavMission",
    "build_missions",
    "export_plan",
    "parse_formats",
    "predict_times",
    "prepare_export",
    "read_waypoints",
    "write_waypoints",
]
