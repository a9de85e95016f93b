"""What no-fly zones cost: planning time with 0, 1 and 5 zones, and the max-min data and mean
CRLB with the zones against without (the price of the detours).

Each case plans the scenario (default: the paper's) with a zone set laid over it and reports the
wall time of sub-problem 1 and of the whole plan (holds included), the min data, the mean CRLB,
the auxiliaries' trajectory repairs, and the least
distance of any planned segment of any UAV to each zone against the zone's margin (the plan keeps
margin + uavs.tracking_margin_m). The zones are fixed rectangles (and one L) between the
sensors, the first across UAV 1's straight start-to-end line and on its path from S2 to S3.

Run: python benchmarks/bench_nofly.py [--preset paper|arducopter] [--zones 0,1,5]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from mission.errors import PlannerError
from mission.geometry import path_clearance_m
from mission.planner import make_plan
from mission.progress import Progress
from mission.scenario import default_scenario

ZONES = [
    {"name": "farm", "vertices_m": [[420, -80], [580, -80], [580, 80], [420, 80]], "margin_m": 10.0},
    {"name": "barn", "vertices_m": [[200, -60], [260, -60], [260, 0], [200, 0]], "margin_m": 5.0},
    {"name": "mast", "vertices_m": [[640, 20], [680, 20], [680, 60], [640, 60]], "margin_m": 15.0},
    {"name": "pond", "vertices_m": [[760, -40], [820, -40], [820, 20], [760, 20]], "margin_m": 5.0},
    {"name": "yard", "vertices_m": [[900, -230], [1000, -230], [1000, -180], [950, -180], [950, -130], [900, -130]], "margin_m": 5.0},
]


def run(preset: str, count: int) -> dict[str, float]:
    sc = default_scenario(preset)
    if count:
        sc = sc.with_values(area={"nofly": ZONES[:count]})
    stages: dict[str, float] = {}
    t0 = time.perf_counter()

    def progress(p: Progress) -> None:
        stages.setdefault(p.stage, time.perf_counter() - t0)

    plan = make_plan(sc, progress=progress)
    t_plan = time.perf_counter() - t0
    worst = np.inf
    for z in sc.nofly_zones():
        clear = min(path_clearance_m(u.positions_m, np.asarray(z.vertices_m))[0] for u in plan.uavs)
        worst = min(worst, clear - z.margin_m)
    s = plan.summary
    return {
        "collection_s": stages.get("pso", t_plan),  # sub-problem 1 ends where the swarm starts
        "plan_s": t_plan,
        "min_data_mbit": s["min_data_bits"] / 1e6,
        "mean_crlb_m2": s.get("mean_crlb_m2", float("nan")),
        "clear_beyond_margin_m": worst,
        "repairs": sum(1 for n in s.get("positioning_notes", []) if "trajectory" in n or "re-optimised" in n),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--zones", default="0,1,5", help="zone counts, comma-separated (at most 5)")
    args = ap.parse_args()
    counts = [int(c) for c in args.zones.split(",")]
    rows = {}
    failed: dict[int, str] = {}
    for c in counts:
        print(f"planning the {args.preset} scenario with {c} zone(s)", file=sys.stderr)
        try:
            rows[c] = run(args.preset, c)
        except PlannerError as exc:  # an infeasible case is a figure too
            failed[c] = str(exc)
    base = rows.get(0)  # the zone-free case, the price's reference
    print(f"| zones | sub-problem 1 (s) | plan (s) | min data (Mbit) | vs none | mean CRLB (m^2) | vs none | least clearance beyond margin (m) | repairs |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for c, r in rows.items():
        vs_d = f"{r['min_data_mbit'] / base['min_data_mbit']:.3f}" if base else "-"
        vs_c = f"{r['mean_crlb_m2'] / base['mean_crlb_m2']:.2f}" if base else "-"
        clear = "-" if not c else f"{r['clear_beyond_margin_m']:.2f}"
        print(
            f"| {c} | {r['collection_s']:.1f} | {r['plan_s']:.1f} | {r['min_data_mbit']:.2f} | {vs_d} | {r['mean_crlb_m2']:.2f} | {vs_c} | {clear} | {r['repairs']} |"
        )
    for c, msg in failed.items():
        print(f"| {c} | infeasible: {msg} | | | | | | | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
