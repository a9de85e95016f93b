"""`gcs plan [SCENARIO] -o DIR`: optimise a scenario and write DIR/plan.json."""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

from gcs.commands.export import add_strict_argument, check_warnings
from gcs.commands.export import summary_lines as export_summary_lines
from gcs.progress import StderrProgress
from mission.export import ALL_FORMATS, prepare_export
from mission.plan import Plan
from mission.scenario import PRESETS, default_scenario, load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="optimise a scenario (default: the paper's) and write DIR/plan.json")
    p.add_argument("scenario", nargs="?", help="scenario TOML file (default: the built-in paper scenario)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    p.add_argument("--preset", default="paper", choices=sorted(PRESETS), help="built-in scenario when no file is given (default: paper)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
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
        f"min data        {s['min_data_bits'] / 1e6:.3f} Mbit (relaxed {s['min_data_bits_relaxed'] / 1e6:.3f}, "
        f"required {plan.scenario.sensors.min_data_bits / 1e6:.3f})",
        f"UAV 1 energy    {s['uav1_energy_j'] / 1e3:.2f} kJ of {s['energy_budget_j'] / 1e3:.2f} kJ; "
        f"top speed {s['uav1_max_speed_mps']:.2f} m/s; active: {', '.join(s['active_constraints']) or 'none'}",
        f"BCD             {s['bcd_iterations']} iteration(s) from the '{s['initial_trajectory']}' start; "
        f"schedule by {s['rounding']}",
    ]
    if "mean_crlb_m2" in s:
        lines.append(f"mean CRLB       {s['mean_crlb_m2']:.3f} m^2 (RMSE bound {s['mean_crlb_m2'] ** 0.5:.3f} m)")
    if s.get("pop_hold_s"):
        levels = s.get("pop_hold_speed_levels_mps") or [math.nan]
        lines.append(
            f"POP holds       {s['pop_hold_s']:g} s at every POP, re-timed: speed between holds up to {max(levels):.2f} m/s "
            f"(optimised at {plan.scenario.planning_speed_mps:g}); min data before {s['min_data_bits_before_holds'] / 1e6:.3f} Mbit"
        )
    lines.append(f"solve time      {s['solve_s']:.2f} s")
    return lines


def plot_plan(plan: Plan, path: Path) -> Path:
    """plan.png: every UAV's path, the sensors and the POPs (or UAV 1's path, schedule and rate
    when there is no positioning)."""
    from gcs.report import fig_all_uavs, fig_deployment  # matplotlib, only when drawing
    from mission.studies import collection_study, positioning_study

    r_u = plan.scenario.sensors.uncertainty_radius_m
    if all(s.pop is not None for s in plan.sensors) and len(plan.uavs) >= 3:
        return fig_all_uavs(positioning_study(plan), r_u, path, title=f"plan '{plan.scenario.name}'")
    return fig_deployment(collection_study(plan, plan.scenario.name), r_u, 1, path)


def run(args: argparse.Namespace) -> int:
    from mission.planner import make_plan  # cvxpy: ~1.3 s to import, only worth it when planning

    scenario = load_scenario(args.scenario) if args.scenario else default_scenario(args.preset)
    t0 = time.perf_counter()
    plan = make_plan(scenario, progress=StderrProgress(quiet=args.quiet))
    plan = dataclasses.replace(plan, summary={**plan.summary, "solve_s": time.perf_counter() - t0})
    # Render the missions before writing anything, so a failure leaves no partial output.
    export = None if args.no_export else prepare_export(plan, args.formats)
    if export is not None:
        check_warnings(export, strict=args.strict, command="plan")  # --strict: before plan.json too
    out = Path(args.output)
    paths = [plan.save(out / "plan.json")]
    if export is not None:
        paths += export.write(out)
    if not args.no_plot:
        paths.append(plot_plan(plan, out / "plan.png"))
    for line in summary_lines(plan):
        print(line)
    if export is not None:
        for line in export_summary_lines(export, plan):
            print(line)
    for path in paths:
        print(f"wrote           {path}")
    return 0
