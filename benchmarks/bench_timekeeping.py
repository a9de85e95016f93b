"""The onboard time-keeping judged where it counts: the arducopter preset and random layouts,
flown by three ArduCopter SITL copters (and by the mock) in calm air and in a steady wind.

Plans the preset's scenario with its own sensors and with random layouts (`sensors.seed`), then
flies each plan with `gcs replay` on ArduPilot's SITL (ARDUCOPTER_SITL / ARDUCOPTER_DEFAULTS;
skipped without them) and on the mock, calm and with --wind-mps, and prints per flight the
figures TDoA and the schedule need, from replay.json:

- POP: the largest time any UAV was off being within 1 m of its POP at the POP time (0: there);
- range / sep: the largest auxiliary-to-UAV-1 distance and the closest pair, at slot boundaries;
- wake: the largest wake-up error (s); CRLB: mean flown CRLB at the POPs over the planned one;
- land: the largest |landing start - planned end| (s); track: the largest distance from the plan
  at a slot boundary (m); speed: the top ground speed (m/s); data: the plan's min data over the
  min data before its POP holds (the flyability step).

Run: python benchmarks/bench_timekeeping.py [--seeds 0,2,3,6] [--wind 5] [--vehicles ardupilot-sitl,mock]
     [--speedup 10] [--keep DIR]     (about 1 min per SITL flight, 30 s per plan)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_layouts import scenario_text  # noqa: E402
from mission.plan import Plan  # noqa: E402


def plan_one(work: Path, seed: int) -> tuple[int, Path | None, str]:
    toml = work / f"seed{seed}.toml"
    toml.write_text(scenario_text(seed, 2.0))
    out = work / toml.stem
    res = subprocess.run([sys.executable, "-m", "gcs.cli", "plan", str(toml), "-o", str(out), "--no-plot", "-q"],
                         capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        return seed, None, res.stderr.strip().splitlines()[-1] if res.stderr.strip() else f"exit {res.returncode}"
    print(f"planned seed {seed}", file=sys.stderr)
    return seed, out, ""


def fly(plan_dir: Path, vehicle: str, wind_mps: float, speedup: float) -> dict | None:
    run_dir = plan_dir.parent / f"{plan_dir.name}-{vehicle}-wind{wind_mps:g}"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    shutil.copytree(plan_dir, run_dir)
    argv = [sys.executable, "-m", "gcs.cli", "replay", str(run_dir), "--no-plot", "-q", "--wind-mps", repr(wind_mps)]
    argv += ["--vehicle", "ardupilot-sitl", "--speedup", repr(speedup)] if vehicle == "ardupilot-sitl" else ["--speedup", "50"]
    subprocess.run(argv, capture_output=True, text=True, cwd=ROOT)
    report = run_dir / "replay.json"
    return json.loads(report.read_text()) if report.is_file() else None


def figures(plan: Plan, report: dict) -> dict[str, float]:
    checks = report["checks"]
    values = lambda name, prefix="": [c["value"] for c in checks if c["name"] == name and c["subject"].startswith(prefix)]  # noqa: E731
    pops = values("timing", "POP")
    crlb = values("positioning")
    planned = [s.crlb_m2 for s in plan.sensors if s.crlb_m2 is not None]
    lands = []
    for c in checks:
        if c["name"] == "tracking" and "landing began at t = " in c["detail"]:
            lands.append(abs(float(c["detail"].split("landing began at t = ")[1].split(" s")[0]) - plan.slots * plan.slot_s))
    nan = float("nan")
    worst = lambda xs, f=max: f(xs) if xs and None not in xs else nan  # noqa: E731
    return {
        "pop": worst(pops),
        "range": worst(values("range")),
        "sep": worst(values("separation"), min),
        "wake": worst(values("wake-up")),
        "crlb": (sum(crlb) / len(crlb)) / (sum(planned) / len(planned)) if crlb and None not in crlb and planned else nan,
        "land": worst(lands),
        "track": worst(values("tracking")),
        "speed": worst(values("speed")),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,2,3,6", help="layouts: 0 = the preset's sensors, k = sensors.seed k (default: the preset and the three layouts of the closing note)")
    ap.add_argument("--wind", type=float, default=5.0, help="the windy flights' wind, m/s (from the south)")
    ap.add_argument("--vehicles", default="ardupilot-sitl,mock")
    ap.add_argument("--speedup", type=float, default=10.0, help="SITL speed-up")
    ap.add_argument("--keep", type=Path, default=None, help="keep the plans and flights in this folder")
    args = ap.parse_args()
    vehicles = [v for v in args.vehicles.split(",") if v]
    if "ardupilot-sitl" in vehicles and not (os.environ.get("ARDUCOPTER_SITL") and os.environ.get("ARDUCOPTER_DEFAULTS")):
        print("ARDUCOPTER_SITL / ARDUCOPTER_DEFAULTS not set: the SITL flights are skipped", file=sys.stderr)
        vehicles = [v for v in vehicles if v != "ardupilot-sitl"]
    seeds = [int(s) for s in args.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        with ThreadPoolExecutor(2) as pool:
            plans = list(pool.map(lambda s: plan_one(work, s), seeds))
        print("| layout | vehicle | wind (m/s) | data kept | POP (s) | range (m) | sep (m) | wake (s) | CRLB / plan | land (s) | track (m) | speed (m/s) |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for seed, plan_dir, why in plans:
            name = "preset" if seed == 0 else f"seed {seed}"
            if plan_dir is None:
                print(f"| {name} | - | - | - | not planned: {why} |")
                continue
            plan = Plan.load(plan_dir / "plan.json")
            before = plan.summary.get("min_data_bits_before_holds") or plan.summary["min_data_bits"]
            kept = plan.summary["min_data_bits"] / before
            for vehicle in vehicles:
                for wind in (0.0, args.wind):
                    print(f"flying {name} on {vehicle}, wind {wind:g} m/s", file=sys.stderr)
                    report = fly(plan_dir, vehicle, wind, args.speedup)
                    if report is None or not report.get("flown"):
                        print(f"| {name} | {vehicle} | {wind:g} | {kept:.3f} | not flown: {report and report.get('reason')} |")
                        continue
                    f = figures(plan, report)
                    print(f"| {name} | {vehicle} | {wind:g} | {kept:.3f} | {f['pop']:.2f} | {f['range']:.1f} | {f['sep']:.1f} | "
                          f"{f['wake']:.2f} | {f['crlb']:.3f} | {f['land']:.2f} | {f['track']:.2f} | {f['speed']:.2f} |", flush=True)
        sc = Plan.load(next(p for _s, p, _w in plans if p is not None) / "plan.json").scenario.uavs
        print(f"limits: POP 0 (within 1 m at its time), range <= {sc.max_range_m:g} m, sep >= {sc.min_separation_m:g} m, "
              f"wake <= 0.5 s, CRLB <= 1.10 x plan, land <= 2 s, track <= {sc.tracking_margin_m:g} m, speed <= {sc.max_speed_mps:g} m/s, data >= 0.95")


if __name__ == "__main__":
    main()
