"""`gcs plan [SCENARIO] -o DIR`: optimise a scenario and write DIR/plan.json."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gcs.commands.export import add_strict_argument, add_verbosity_arguments, check_warnings, checked_formats, report_warnings
from gcs.commands.export import summary_lines as export_summary_lines
from gcs.progress import StderrProgress
from mission.export import ALL_FORMATS, prepare_export
from mission.plan import Plan
from mission.errors import ScenarioError
from mission.optimise.beside import Beside, Failed, Probe
from mission.fileio import check_output_dir, read_toml, write_atomic
from mission.scenario import PRESETS, Scenario, default_scenario, load_scenario, parse_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="optimise a scenario (default: the paper's) and write DIR/plan.json")
    p.add_argument("scenario", nargs="?", metavar="SCENARIO", help="scenario TOML file (default: the built-in paper scenario)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--sensors",
        metavar="FILE",
        help="the sensors from a CSV (id, lat_deg, lon_deg[, height_m, uncertainty_radius_m, min_data_bits]) or a "
        "GeoJSON FeatureCollection of Points, in place of the scenario's (sensors.file)",
    )
    p.add_argument(
        "--preset", default="paper", choices=sorted(PRESETS), metavar="NAME", help=f"built-in scenario when no file is given: {', '.join(sorted(PRESETS))} (default: paper)"
    )
    add_verbosity_arguments(p, progress=True)
    p.add_argument("--no-export", action="store_true", help="write plan.json only, no mission files")
    p.add_argument("--no-plot", action="store_true", help="do not draw plan.png")
    p.add_argument(
        "--formats",
        default=",".join(ALL_FORMATS),
        metavar="LIST",
        help=f"export formats, comma-separated subset of {','.join(ALL_FORMATS)} (default: all)",
    )
    add_strict_argument(p)
    p.set_defaults(func=run)


def summary_lines(plan: Plan) -> list[str]:
    s = plan.summary
    lines = [
        f"scenario        {plan.scenario.name}: {len(plan.uavs)} UAV(s), {len(plan.sensors)} sensors, "
        f"{plan.slots} slots of {plan.slot_s:g} s",
        f"min data        {s['min_data_bits'] / 1e6:.3f} Mbit (relaxed {s['min_data_bits_relaxed'] / 1e6:.3f}"
        + (" before the holds" if s.get("pop_hold_s") else "")
        + ", "
        + (
            f"required {plan.scenario.sensors.min_data_bits / 1e6:.3f})"
            if plan.scenario.sensors.min_data_bits_each is None
            else f"requirements met {s['min_requirement_share']:.2f} x at the least)"
            if s.get("min_requirement_share") is not None
            else "nothing required)"
        ),
        f"UAV 1 energy    {s['uav1_energy_j'] / 1e3:.2f} kJ of {s['energy_budget_j'] / 1e3:.2f} kJ; "
        f"top speed {s['uav1_max_speed_mps']:.2f} m/s; active: {', '.join(s['active_constraints']) or 'none'}",
        f"BCD             {s['bcd_iterations']} iteration(s) from the '{s['initial_trajectory']}' start; "
        f"schedule by {s['rounding']}" + (f" (within {100 * s['schedule_gap']:.2f}% of its bound)" if s.get("schedule_gap") else ""),
    ]
    lines += crlb_lines(plan)
    if s.get("pop_hold_s"):
        levels = s.get("pop_hold_speed_levels_mps") or [math.nan]
        lines.append(
            f"POP holds       {s['pop_hold_s']:g} s at every POP, re-timed: speed between holds up to {max(levels):.2f} m/s "
            f"(optimised at {plan.scenario.planning_speed_mps:g}); min data before {s['min_data_bits_before_holds'] / 1e6:.3f} Mbit"
            + ("; schedule solved again on the re-timed path" if s.get("pop_hold_rescheduled") else "")
        )
    lines.append(f"solve time      {s['solve_s']:.2f} s")
    return lines


def crlb_lines(plan: Plan) -> list[str]:
    """The mean CRLB and the worst sensor's (none without positioning)."""
    s = plan.summary
    located = [sp for sp in plan.sensors if sp.crlb_m2 is not None]
    if "mean_crlb_m2" not in s or not located:
        return []
    worst = max(located, key=lambda sp: sp.crlb_m2)
    return [
        f"mean CRLB       {s['mean_crlb_m2']:.3f} m^2 (RMSE bound {s['mean_crlb_m2'] ** 0.5:.3f} m)",
        f"worst sensor    {worst.id}: CRLB {worst.crlb_m2:.4g} m^2 (RMSE bound {worst.crlb_m2 ** 0.5:.4g} m)",
    ]


def positioning_warnings(plan: Plan) -> list[str]:
    """One line when some sensors' RMSE bound at their POP exceeds their uncertainty radius: the
    plan locates them no better than the rough position it started from. The auxiliaries fly
    within R_max of UAV 1, so that happens to sensors UAV 1 collects from afar, or where the
    auxiliaries cannot leave a line with UAV 1 that points at the sensor."""
    poor = [sp for sp in plan.sensors if sp.crlb_m2 is not None and not sp.crlb_m2 ** 0.5 <= sp.uncertainty_radius_m]
    if not poor:
        return []
    u1 = plan.uavs[0].positions_m
    far = max(float(np.min(np.linalg.norm(u1 - sp.estimate_m, axis=1))) for sp in poor)
    ids = ", ".join(str(sp.id) for sp in poor[:12]) + (f" and {len(poor) - 12} more" if len(poor) > 12 else "")
    return [
        f"{len(poor)} of {len(plan.sensors)} sensor(s) located no better than their uncertainty circle "
        f"(RMSE bound above r_u at the POP): {ids}; UAV 1 passes up to {far:.0f} m from them "
        f"(auxiliaries within R_max {plan.scenario.uavs.max_range_m:g} m of it)"
    ]


def plan_figure(plan: Plan) -> Any:
    """plan.png's figure: every UAV's path, the sensors and the POPs (or UAV 1's path, schedule
    and rate when there is no positioning), the plan's two results in the title."""
    from gcs.report import all_uavs_figure, deployment_figure  # matplotlib, only when drawing
    from mission.studies import collection_study, positioning_study

    sc = plan.scenario
    r_u = sc.sensor_radii_m()
    s = plan.summary
    crlb = f"mean CRLB {s['mean_crlb_m2']:.2f} m$^2$" if "mean_crlb_m2" in s else "no positioning"
    title = f"plan '{sc.name}': min data {s['min_data_bits'] / 1e6:.1f} Mbit, {crlb}"
    site = None
    if sc.area.boundary_m is not None or sc.area.nofly:
        site = (sc.site_polygon_m(), [(z.name, np.asarray(z.vertices_m), float(z.margin_m or 0.0)) for z in sc.nofly_zones()])
    if all(sp.pop is not None for sp in plan.sensors) and len(plan.uavs) >= 3:
        return all_uavs_figure(positioning_study(plan), r_u, title=title, names=sc.sensor_ids(), site=site)
    fig = deployment_figure(collection_study(plan, sc.name), r_u, 1)
    fig.suptitle(title, y=1.03)  # clear of the panels' own titles
    return fig


def plot_png(plan: Plan) -> bytes:
    """plan.png's bytes."""
    from gcs.report import png_bytes

    return png_bytes(plan_figure(plan))


def _warm_up() -> None:
    """Draw a small figure with the plan figure's parts (a mathtext title, lines, a legend) to
    memory: the first drawing in a process builds matplotlib's mathtext parser and loads its
    fonts, 0.05 s of the paper scenario's plot."""
    from gcs.report import png_bytes, plt

    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 1], [0, 1], label="x")
    ax.legend()
    ax.set_title("m$^2$")
    png_bytes(fig, dpi=20)


class _Plotter:
    """plan.png drawn in a forked process (mission.optimise.beside) started before the plan is
    made: it imports matplotlib and the figures' modules on the other core meanwhile and draws
    one small figure (most of the drawing's time: 0.9 s of the paper scenario's 3.8), then
    waits for the plan. Sent the plan as soon as it is made, it draws while the missions are
    exported, into memory: the parent writes the bytes with the other files, so a plan or an
    export that fails leaves no plan.png."""

    def __init__(self, watched: Probe | None = None) -> None:
        import multiprocessing

        theirs, self._send = multiprocessing.Pipe(duplex=False)  # a pipe is the same in every context
        self._plan: Plan | None = None

        def draw(_: object) -> bytes | None:
            # Each side keeps only its own end: the parent closing its end (a plan that failed)
            # is then an end of file here, and this process ending is a broken pipe there.
            self._send.close()
            for name in ("gcs.report", "mission.studies"):  # what is done ahead
                importlib.import_module(name)
            _warm_up()
            try:
                plan = theirs.recv()
            except EOFError:
                return None
            return plot_png(plan)

        self._run = Beside.start(draw, watched)
        theirs.close()

    def draw(self, plan: Plan) -> None:
        """Start drawing `plan` (beside, when there is a process for it; else write() draws)."""
        self._plan = plan
        if self._run is not None:
            try:
                self._send.send(plan)
            except OSError:  # the process beside is gone
                self._run.cancel()
                self._run = None

    def write(self, path: Path) -> Path:
        """plan.png of the plan given to draw(), written atomically to `path`."""
        assert self._plan is not None
        got = None
        if self._run is not None:
            try:
                got = self._run.result(lambda _: None)
            except Failed:  # the process beside died (killed, out of memory): draw here
                got = None
        return write_atomic(path, got if got is not None else plot_png(self._plan))

    def close(self) -> None:
        if self._run is not None:
            self._run.cancel()
        self._send.close()


def _scenario(args: argparse.Namespace) -> Scenario:
    if args.sensors is None:
        return load_scenario(args.scenario) if args.scenario else default_scenario(args.preset)
    # The file replaces whatever sensors the scenario has; the sensors' own defaults stay.
    if args.scenario:
        path = Path(args.scenario)
        data, name, base = dict(read_toml(path, "scenario")), path.stem, path.parent
    else:
        data, name, base = {"preset": args.preset}, args.preset, None
    sensors = {k: v for k, v in dict(data.get("sensors", {})).items() if k not in ("positions_m", "positions_deg", "count", "file", "ids")}
    data["sensors"] = {**sensors, "file": str(Path(args.sensors).resolve())}
    try:
        return parse_scenario(data, name=name, base_dir=base)
    except ScenarioError as exc:
        raise ScenarioError(f"{args.scenario}: {exc}" if args.scenario else str(exc)) from None


def run(args: argparse.Namespace) -> int:
    # Every option is checked before the optimiser runs (tens of seconds): a typo must fail at once.
    if not args.no_export:
        checked_formats(args.formats)
    check_output_dir(args.output, option="-o")
    scenario = _scenario(args)

    plotter = None if args.no_plot else _Plotter(getattr(args, "cores_watched", None))
    try:
        return _plan_and_write(args, scenario, plotter)
    finally:
        if plotter is not None:
            plotter.close()


def _plan_and_write(args: argparse.Namespace, scenario: Scenario, plotter: _Plotter | None) -> int:
    from mission.planner import make_plan  # scipy (and cvxpy where used): 0.3 s and more to import, only worth it when planning

    t0 = time.perf_counter()
    plan = make_plan(scenario, progress=StderrProgress(quiet=args.quiet))
    plan = dataclasses.replace(plan, summary={**plan.summary, "solve_s": time.perf_counter() - t0})
    if plotter is not None:
        plotter.draw(plan)  # beside the export
    # Render the missions before writing anything, so a failure leaves no partial output.
    export = None if args.no_export else prepare_export(plan, args.formats)
    if export is not None:
        check_warnings(export, strict=args.strict, plan=plan, force=args.force)  # before plan.json too
    out = Path(args.output)
    paths = [plan.save(out / "plan.json")]
    if export is not None:
        paths += export.write(out)
        paths += report_warnings(export, out, command="plan", quiet=args.quiet, verbose=args.verbose)
    if plotter is not None:
        paths.append(plotter.write(out / "plan.png"))
    if not args.quiet:
        for line in positioning_warnings(plan):
            print(f"gcs plan: warning: {line}", file=sys.stderr)
    for line in summary_lines(plan):
        print(line)
    if export is not None:
        for line in export_summary_lines(export, plan):
            print(line)
    for path in paths:
        print(f"wrote           {path}")
    return 0
