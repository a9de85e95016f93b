"""How far the arducopter preset's result carries to other sensor layouts.

Plans the preset's scenario with the built-in sensors and with random layouts (`sensors.seed`
1..7 by default), with the preset's timing margin and without it, and prints per layout what
the exporter predicts a copter flies (mission.export.predicted, within ~3 m of the mock's
`--leg-model arducopter`): the largest distance of an auxiliary to UAV 1, the closest pair, the
largest waypoint timing error (holds excluded), the mean CRLB, and which limits that loses.
Plans run two at a time (`gcs plan` in subprocesses); about 40 s each.

Run: python benchmarks/bench_layouts.py [--seeds 1,2,3] [--margins 2,0] [--jobs 2] [--keep DIR]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.export.items import build_missions  # noqa: E402
from mission.export.predicted import predicted_flight  # noqa: E402
from mission.plan import Plan  # noqa: E402

WAYPOINT_LIMIT_S = 1.0  # the replay's per-waypoint timing check


def scenario_text(seed: int, margin_s: float) -> str:
    """The preset with a random layout (seed > 0; 0 keeps the built-in sensors) and the margin."""
    text = subprocess.run([sys.executable, "-m", "gcs.cli", "scenario", "--preset", "arducopter"],
                          check=True, capture_output=True, text=True, cwd=ROOT).stdout
    text = re.sub(r"(?m)^timing_margin_s = [^#\n]*", f"timing_margin_s = {margin_s:g}  ", text)
    if seed > 0:
        text = re.sub(r"(?m)^positions_m = \[\[.*\n", "", text)
        text = re.sub(r"(?m)^seed = 0 (\s*# seed of the random sensor layout)", rf"seed = {seed} \1", text)
    return text


def plan_one(work: Path, seed: int, margin_s: float) -> tuple[int, float, Path | None]:
    toml = work / f"seed{seed}-margin{margin_s:g}.toml"
    toml.write_text(scenario_text(seed, margin_s))
    out = work / toml.stem
    res = subprocess.run([sys.executable, "-m", "gcs.cli", "plan", str(toml), "-o", str(out), "--no-export", "--no-plot", "-q"],
                         capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        print(f"seed {seed}, margin {margin_s:g} s: {res.stderr.strip()}", file=sys.stderr)
        return seed, margin_s, None
    print(f"planned seed {seed}, margin {margin_s:g} s", file=sys.stderr)
    return seed, margin_s, out / "plan.json"


def figures(plan_path: Path) -> tuple[float, float, float, float]:
    plan = Plan.load(plan_path)
    missions = build_missions(plan)
    flight = predicted_flight(plan, missions)
    assert flight is not None
    times = plan.times_s()
    late = max(abs(v.arrival_s - times[v.index]) for m in missions for v in m.path.vertices if v.hold_s == 0)
    return max(flight.range_m), flight.separation_m, late, float(plan.summary["mean_crlb_m2"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3,4,5,6,7", help="layouts: 0 = the preset's sensors, k = sensors.seed k")
    ap.add_argument("--margins", default="2,0", help="uavs.timing_margin_s values to compare")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", type=Path, default=None, help="keep the plans in this folder")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    margins = [float(m) for m in args.margins.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        with ThreadPoolExecutor(args.jobs) as pool:
            done = list(pool.map(lambda sm: plan_one(work, *sm), [(s, m) for m in margins for s in seeds]))
        sc = Plan.load(next(p for _s, _m, p in done if p is not None)).scenario.uavs
        print(f"| margin (s) | layout | range (m, limit {sc.max_range_m:g}) | closest pair (m, min {sc.min_separation_m:g}) "
              f"| worst waypoint (s, limit {WAYPOINT_LIMIT_S:g}) | mean CRLB (m^2) | lost |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        totals: dict[float, list[int]] = {m: [0, 0, 0, 0, 0] for m in margins}
        for seed, margin, path in done:
            name = "preset" if seed == 0 else f"seed {seed}"
            if path is None:
                print(f"| {margin:g} | {name} | - | - | - | - | infeasible |")
                continue
            rng, sep, late, crlb = figures(path)
            lost = [n for n, bad in (("range", rng > sc.max_range_m), ("separation", sep < sc.min_separation_m), ("timing", late > WAYPOINT_LIMIT_S)) if bad]
            t = totals[margin]
            t[0] += 1
            t[1] += rng <= sc.max_range_m
            t[2] += sep >= sc.min_separation_m
            t[3] += late <= WAYPOINT_LIMIT_S
            t[4] += not lost
            print(f"| {margin:g} | {name} | {rng:.1f} | {sep:.1f} | {late:.2f} | {crlb:.1f} | {', '.join(lost) or '-'} |")
        for margin, (n, r, s, w, a) in totals.items():
            print(f"margin {margin:g} s: range kept on {r}/{n}, separation {s}/{n}, timing {w}/{n}, all three {a}/{n}")


if __name__ == "__main__":
    main()
