"""The whole `gcs plan` on the paper scenario against an independent reference's sub-problem 1
alone (benchmarks/reference_sp1.py), in pairs run one after the other on the same machine, so
the ratio holds whatever the machine's speed: the median of each over the pairs, and their ratio.

Two references: the paper's Algorithm 1 as printed (all l_max = 30 BCD iterations), and the same
stopping once an iteration gains less than 1e-4 (what a careful implementation would do; it
stops after 3). Both are whole processes, imports included, as `gcs plan` is; the reference's
solve time alone is printed too. The max-min data says what each bought: `gcs plan`'s is the
binary schedule's, the reference's the relaxed one's (an upper bound on its binary one).

Run: python benchmarks/bench_paper_ratio.py [--pairs 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "benchmarks" / "reference_sp1.py"


def timed(cmd: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"bench_paper_ratio: {' '.join(cmd)} failed ({res.returncode}): {res.stderr.strip()[-400:]}")
    return wall, res.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=3)
    args = ap.parse_args()
    gcs = [sys.executable, "-m", "gcs"]
    refs = {"paper as printed (30 iterations)": ["--tol", "0"], "stopping at 1e-4 gain": ["--tol", "1e-4"]}
    plan_s: list[float] = []
    ref_s: dict[str, list[float]] = {k: [] for k in refs}
    ref_solve_s: dict[str, list[float]] = {k: [] for k in refs}
    ref_out: dict[str, dict] = {}
    ref_answers: dict[str, set[tuple[int, float]]] = {k: set() for k in refs}
    with tempfile.TemporaryDirectory(prefix="bench-ratio-") as tmp:
        for i in range(args.pairs):
            wall, _ = timed(gcs + ["plan", "-o", str(Path(tmp) / f"p{i}"), "-q"])
            plan_s.append(wall)
            for name, extra in refs.items():
                wall, out = timed([sys.executable, str(REFERENCE), *extra])
                ref_out[name] = json.loads(out.strip().splitlines()[-1])
                ref_answers[name].add((ref_out[name]["iterations"], round(ref_out[name]["min_data_mbit"], 6)))
                ref_s[name].append(wall)
                ref_solve_s[name].append(ref_out[name]["solve_s"])
            print(f"pair {i + 1}/{args.pairs}: gcs plan {plan_s[-1]:.2f} s; "
                  + "; ".join(f"{k} {v[-1]:.2f} s" for k, v in ref_s.items()), file=sys.stderr, flush=True)
        plan = json.loads((Path(tmp) / "p0" / "plan.json").read_text())
    med = statistics.median(plan_s)
    print(f"gcs plan (whole, paper scenario): median {med:.2f} s over {args.pairs} "
          f"(min {min(plan_s):.2f}, max {max(plan_s):.2f}); min data {plan['summary']['min_data_bits'] / 1e6:.3f} Mbit "
          f"(relaxed {plan['summary']['min_data_bits_relaxed'] / 1e6:.3f})")
    for name in refs:
        r = statistics.median(ref_s[name])
        print(f"reference sub-problem 1, {name}: median {r:.2f} s (solve alone {statistics.median(ref_solve_s[name]):.2f} s), "
              f"{ref_out[name]['iterations']} iterations, relaxed min data {ref_out[name]['min_data_mbit']:.3f} Mbit "
              f"({'every pair the same' if len(ref_answers[name]) == 1 else 'pairs differ: ' + str(sorted(ref_answers[name]))}); "
              f"ratio gcs plan / reference {med / r:.2f}x")


if __name__ == "__main__":
    main()
