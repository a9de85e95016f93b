"""Where planning time goes, by phase, and how it grows with the network (M sensors) and the
mission (W slots).

Each case plans in a fresh process (so imports count, as they do for a user) and reports the
wall time of every stage from the planner's own progress reports: imports, sub-problem 1
(bcd: every start's BCD iterations; schedule: the binary schedule), sub-problem 2 (pso, polish,
trajectory, and any repair), the POP holds, and the peak resident memory. The min data and
the mean CRLB say what the time bought.

A stage's time runs from its first report to the next stage's: work done between reports (a
repair's new POP search) counts to the stage that reported last.

Cases: `paper` (5 sensors, 100 slots), `arducopter` (the preset: 5 sensors, 250 slots),
`m30w400` (30 random sensors over 2 km, 400 slots), `m50w600u5` (50 sensors, 600 slots, 5 UAVs),
or any `mMwW[uN]` (M random sensors, W slots, N UAVs; the area grows as sqrt(M)).

Run: python benchmarks/bench_scale.py [--cases paper,arducopter,m30w400] [--timeout 600]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The child process: plan one scenario and print one JSON line of phase times on stdout.
_CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from mission.planner import make_plan
from mission.scenario import default_scenario
t_imp = time.perf_counter() - t0
spec = json.loads(sys.argv[1])
sc = default_scenario(spec.pop("preset"))
if spec:
    sc = sc.with_values(**spec)
phases, last = {}, [time.perf_counter(), None]
rss_mb = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
rss_at = {"imports": rss_mb()}
def progress(p):
    now = time.perf_counter()
    if last[1] is not None:
        phases[last[1]] = phases.get(last[1], 0.0) + now - last[0]
        rss_at[last[1]] = max(rss_at.get(last[1], 0.0), rss_mb())  # the peak so far, when the stage reports
    last[0], last[1] = now, p.stage
    print(f"[{p.stage} {p.step}/{p.total}] {p.message}", file=sys.stderr, flush=True)
try:
    plan = make_plan(sc, progress=progress)
    err = ""
except Exception as exc:  # report the case, go on with the next
    plan, err = None, f"{type(exc).__name__}: {exc}"
now = time.perf_counter()
if last[1] is not None:
    phases[last[1]] = phases.get(last[1], 0.0) + now - last[0]
if last[1] is not None:
    rss_at[last[1]] = rss_mb()
out = {"imports_s": t_imp, "phases_s": phases, "total_s": now - t0, "error": err, "peak_rss_by_stage_mb": rss_at,
       "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}
if plan is not None:
    out["min_data_mbit"] = plan.summary["min_data_bits"] / 1e6
    out["mean_crlb_m2"] = plan.summary.get("mean_crlb_m2")
    out["rounding"] = plan.summary.get("rounding")
print(json.dumps(out))
"""


def case_spec(name: str) -> dict:
    if name in ("paper", "arducopter"):
        return {"preset": name}
    m = re.fullmatch(r"m(\d+)w(\d+)(?:u(\d+))?", name)
    if m is None:
        raise SystemExit(f"bench_scale: unknown case {name!r} (paper, arducopter or mMwW[uN])")
    sensors, slots, uavs = int(m.group(1)), int(m.group(2)), int(m.group(3) or 3)
    side = round(1000.0 * math.sqrt(max(1.0, sensors / 5.0)) / 100.0) * 100.0
    spec = {"preset": "paper", "time": {"slots": slots}, "area": {"side_m": side},
            "uavs": {"end_m": [side, 0.0], "count": uavs}, "sensors": {"count": sensors, "seed": 1}}
    return spec


def run_case(name: str, timeout_s: float) -> dict:
    start = time.perf_counter()
    try:
        res = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(case_spec(name))], capture_output=True, text=True,
                             cwd=ROOT, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"error": f"over {timeout_s:g} s", "total_s": time.perf_counter() - start}
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        tail = res.stderr.strip().splitlines()[-1:] or [f"exit {res.returncode}"]
        return {"error": tail[0], "total_s": time.perf_counter() - start}
    return json.loads(lines[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="paper,arducopter,m30w400", help="comma-separated cases (see the module note)")
    ap.add_argument("--timeout", type=float, default=600.0, help="give up a case after this long (s)")
    args = ap.parse_args()
    cases = [c for c in args.cases.split(",") if c]
    stages = ["bcd", "schedule", "pso", "polish", "trajectory", "pso-repair", "positioning-fallback", "holds"]
    print("| case | total (s) | imports | " + " | ".join(stages) + " | peak RSS (MB) (stage reached) | min data (Mbit) | mean CRLB (m^2) |")
    print("| --- " * (len(stages) + 6) + "|")
    for name in cases:
        print(f"planning {name}", file=sys.stderr, flush=True)
        r = run_case(name, args.timeout)
        ph = r.get("phases_s", {})
        cells = [f"{ph[s]:.2f}" if s in ph else "-" for s in stages]
        extra = f" ({r['error']})" if r.get("error") else ""
        by = r.get("peak_rss_by_stage_mb", {})
        peak_in = next((k for k, v in by.items() if v >= r.get("peak_rss_mb", math.inf) - 1.0), "-")
        crlb = r.get("mean_crlb_m2")
        print(f"| {name}{extra} | {r.get('total_s', math.nan):.1f} | {r.get('imports_s', math.nan):.2f} | " + " | ".join(cells)
              + f" | {r.get('peak_rss_mb', math.nan):.0f} ({peak_in}) | {r.get('min_data_mbit', math.nan):.3f} | "
              + (f"{crlb:.3f}" if crlb is not None else "-") + " |", flush=True)


if __name__ == "__main__":
    main()
