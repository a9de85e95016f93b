"""`gcs scenario`: print the built-in scenario as TOML to edit, or check a scenario file."""

from __future__ import annotations

import argparse

from mission.scenario import PRESETS, default_scenario, load_scenario, scenario_to_toml


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenario", help="print the default scenario as TOML (or check and resolve a file)")
    p.add_argument("file", nargs="?", metavar="FILE", help="scenario file to validate and print resolved")
    p.add_argument("--preset", default="paper", choices=sorted(PRESETS), metavar="NAME", help=f"built-in scenario to print: {', '.join(sorted(PRESETS))} (default: paper)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.file) if args.file else default_scenario(args.preset)
    print(scenario_to_toml(scenario), end="")
    return 0
