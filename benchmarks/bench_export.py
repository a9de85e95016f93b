"""Exporter benchmark: time to export, items before and after thinning, thinning's largest errors.

Plans: the synthetic paper-sized plan (3 UAVs, 100 slots of 1 s) and a 1000-slot one (the same
flight in slots of 0.1 s), or the plan.json files given as arguments (e.g. `gcs plan -o out`).

Per UAV: items with one waypoint a slot ("raw") and thinned; the largest distance of a planned
point from the flown path and the largest |predicted - planned| time over all planned points
(thinning's own bookkeeping), and the largest |predicted - planned| time of the items as
`predict_times` computes it from the items alone (WGS84 geodesic legs), and the same with
ArduPilot's own distance formula (its spherical earth reads north-south legs 0.3% long).
The goal is under 0.2 s for the paper plan (full export: items and all four files written).

Run: python benchmarks/bench_export.py [plan.json ...] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "mission"))  # the synthetic plans live with the tests

from export_plans import synthetic_plan  # noqa: E402

from mission.export import build_missions, prepare_export  # noqa: E402
from mission.export.items import UavMission  # noqa: E402
from mission.export.thinning import DistanceModel, predict_times  # noqa: E402
from mission.geo import ardupilot_distance_m  # noqa: E402
from mission.plan import Plan  # noqa: E402


def _item_time_error(m: UavMission, distance: DistanceModel | None = None) -> float:
    t = predict_times(m.items) if distance is None else predict_times(m.items, distance_m=distance)
    errs = [
        max(abs(a - p), abs(d - pd))
        for a, d, p, pd in zip(t.arrival_s, t.depart_s, m.planned_s, m.planned_depart_s)
        if p is not None
    ]
    return max(errs)


def measure(name: str, plan: Plan, repeat: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            prepare_export(plan).write(tmp)
            times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    missions = build_missions(plan)
    t_items = time.perf_counter() - t0
    raw = build_missions(plan, thin=False)
    print(
        f"{name}: {len(plan.uavs)} UAV(s), {plan.slots} slots of {plan.slot_s:g} s; full export "
        f"median {statistics.median(times) * 1e3:.1f} ms (min {min(times) * 1e3:.1f}, {repeat} runs), "
        f"items alone {t_items * 1e3:.1f} ms"
    )
    print("  uav  items raw -> thinned   nav raw -> thinned   path err m   time err s   items time err s (geodesic / ArduPilot metric)")
    for m, r in zip(missions, raw):
        nav, nav_raw = sum(it.is_nav for it in m.items), sum(it.is_nav for it in r.items)
        print(
            f"  {m.uav_id:>3}  {len(r.items):9d} -> {len(m.items):<7d}  {nav_raw:7d} -> {nav:<7d}"
            f"   {m.path.max_position_error_m:10.3f}   {m.path.max_time_error_s:10.3f}"
            f"   {_item_time_error(m):.3f} / {_item_time_error(m, ardupilot_distance_m):.3f}"
            + (f"   ({m.path.over_tolerance} over tolerance)" if m.path.over_tolerance else "")
        )
    total = np.array([[len(r.items), len(m.items)] for m, r in zip(missions, raw)]).sum(axis=0)
    print(f"  all  {total[0]:9d} -> {total[1]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("plans", nargs="*", help="plan.json files (default: the synthetic paper-sized and 1000-slot plans)")
    ap.add_argument("--repeat", type=int, default=5, help="export runs to time (median reported)")
    args = ap.parse_args()
    if args.plans:
        for path in args.plans:
            measure(path, Plan.load(path), args.repeat)
        return
    measure("synthetic paper-sized", synthetic_plan(), args.repeat)
    measure("synthetic 1000-slot", synthetic_plan(slots=1000, slot_s=0.1), args.repeat)


if __name__ == "__main__":
    main()
