"""Sweep throughput on Dask: a 40-run sweep with 1 and 2 local workers, and the reproduction's wall time.

The 40 runs: 10 random five-sensor deployments x 2 periods (T = 80, 100 s) x 2 energy budgets
(20 kJ, which binds, and 700 kJ), every run a full make_plan (both sub-problems) with the
default optimiser settings. Throughput counts from the first submit to the last result,
cluster start-up excluded (reported apart). The machine may be shared: the load average before
and after each measurement is printed, read the speed-up with it.

Run: python benchmarks/bench_sweep.py [--runs-only] [--no-full] [--workers 1,2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gcs.sweep import dask_client, submit_runs
from mission.sweep import expand, parse_sweep

SWEEP = {
    "sweep": {"name": "bench", "seed": 1, "draws": 10},
    "base": {"sensors": {"count": 5}},
    "random": {"sensors.seed": {"integers": [0, 1_000_000]}},
    "grid": {"time.slots": [80, 100], "uavs.energy_budget_j": [20e3, 700e3]},
}


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def sweep_throughput(workers: int) -> tuple[float, float, dict[str, int], list[str]]:
    runs = expand(parse_sweep(SWEEP))
    assert len(runs) == 40
    t0 = time.perf_counter()
    with dask_client(workers=workers) as client:
        t1 = time.perf_counter()
        outcomes = submit_runs(client, runs)
        t2 = time.perf_counter()
    counts: dict[str, int] = {}
    errors: dict[str, int] = {}
    for o in outcomes:
        counts[o.row["status"]] = counts.get(o.row["status"], 0) + 1
        if o.row["error"]:
            # the numbers differ per run; the cause is the text before the first digit
            cause = o.row["error"].split(" needs ")[0][:90]
            errors[cause] = errors.get(cause, 0) + 1
    return t1 - t0, t2 - t1, counts, [f"{n} x {e}" for e, n in errors.items()]


def reproduce_wall(quick: bool) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "gcs.cli", "reproduce", "-o", str(Path(tmp) / "out"), "-q"] + (["--quick"] if quick else [])
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    ap.add_argument("--runs-only", action="store_true", help="skip the reproduction timings")
    ap.add_argument("--no-full", action="store_true", help="time only the quick reproduction")
    args = ap.parse_args()
    rates: dict[int, float] = {}
    for n in (int(x) for x in args.workers.split(",")):
        before = load()
        start, wall, counts, errors = sweep_throughput(n)
        rates[n] = 40 / wall * 60
        print(
            f"sweep 40 runs, {n} worker(s): {wall:6.1f} s ({rates[n]:5.1f} runs/min; cluster start {start:.1f} s); "
            f"{counts}; {before} -> {load()}",
            flush=True,
        )
        for e in errors:
            print(f"    not ok: {e}", flush=True)
    if 1 in rates and len(rates) > 1:
        for n, r in rates.items():
            if n != 1:
                print(f"speed-up {n} vs 1 worker(s): {r / rates[1]:.2f}x", flush=True)
    if not args.runs_only:
        for quick in (True,) if args.no_full else (True, False):
            before = load()
            wall = reproduce_wall(quick)
            print(f"gcs reproduce{' --quick' if quick else ''}: {wall:6.1f} s wall; {before} -> {load()}", flush=True)


if __name__ == "__main__":
    main()
