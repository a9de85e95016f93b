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
`m30w400s2000` (30 random sensors over 2 km, 400 slots), `m50w600u5` (50 sensors, 600 slots, 5
UAVs), or any `mMwW[uN][sSIDE]` (M random sensors, W slots, N UAVs, a square field SIDE metres
wide with UAV 1 flying to (SIDE, 0); without `s` the side grows as sqrt(M): 1 km at 5 sensors).

`--table` runs the scaling table instead: M = 5, 10, 20, 50, 100 sensors at W = 400 slots, and
W = 100, 200, 400, 800 slots at M = 10, each case given --timeout (default 300 s there), then the
growth exponent of every phase along each axis (the slope of log time against log M or log W,
least squares over the cases that finished). `--baseline DIR` runs every case on the checkout
in DIR too, for the quality of the same cases on other code.

Run: python benchmarks/bench_scale.py [--cases paper,arducopter,m30w400s2000] [--timeout 600]
     python benchmarks/bench_scale.py --table [--baseline ../other-checkout] [--plot scaling.png]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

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
# Not mission.memory.peak_rss_mb: a --baseline checkout may predate it.
rss_mb = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
rss_at = {"imports": rss_mb()}
def progress(p):
    now = time.perf_counter()
    if last[1] is not None:
        phases[last[1]] = phases.get(last[1], 0.0) + now - last[0]
        rss_at[last[1]] = max(rss_at.get(last[1], 0.0), rss_mb())  # the peak so far, when the stage reports
    last[0], last[1] = now, p.stage
    print(f"{now - t0:.3f} [{p.stage} {p.step}/{p.total}] {p.message}", file=sys.stderr, flush=True)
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
       "peak_rss_mb": rss_mb()}
if plan is not None:
    out["min_data_mbit"] = plan.summary["min_data_bits"] / 1e6
    out["mean_crlb_m2"] = plan.summary.get("mean_crlb_m2")
    out["rounding"] = plan.summary.get("rounding")
print(json.dumps(out))
"""


def case_spec(name: str) -> dict:
    if name in ("paper", "arducopter"):
        return {"preset": name}
    m = re.fullmatch(r"m(\d+)w(\d+)(?:u(\d+))?(?:s(\d+))?", name)
    if m is None:
        raise SystemExit(f"bench_scale: unknown case {name!r} (paper, arducopter or mMwW[uN][sSIDE])")
    sensors, slots, uavs = int(m.group(1)), int(m.group(2)), int(m.group(3) or 3)
    side = float(m.group(4)) if m.group(4) else round(1000.0 * math.sqrt(max(1.0, sensors / 5.0)) / 100.0) * 100.0
    spec = {"preset": "paper", "time": {"slots": slots}, "area": {"side_m": side},
            "uavs": {"end_m": [side, 0.0], "count": uavs},
            # 1 Mbit each: the objective (the smallest upload) is the same for any equal requirement,
            # and the default 20 Mbit cannot be met by 50 sensors in 200 s.
            "sensors": {"count": sensors, "seed": 1, "min_data_bits": 1e6}}
    return spec


def stages_so_far(stderr: str | bytes | None) -> dict:
    """The phase times of a case stopped on its timeout, from its timestamped progress lines (a
    stage's time runs to the next stage's first line; the last one's is unknown, so left out)."""
    text = stderr.decode(errors="replace") if isinstance(stderr, bytes) else (stderr or "")
    marks = [(float(m.group(1)), m.group(2)) for m in re.finditer(r"^(\d+\.\d+) \[(\S+) ", text, re.M)]
    phases: dict[str, float] = {}
    for (t, stage), (t_next, _) in zip(marks, marks[1:]):
        phases[stage] = phases.get(stage, 0.0) + t_next - t
    if marks:
        phases[marks[-1][1] + " (running)"] = math.nan
    return {"phases_s": phases} if phases else {}


def run_case(name: str, timeout_s: float, root: Path = ROOT) -> dict:
    start = time.perf_counter()
    env = dict(os.environ, PYTHONPATH=str(root))
    try:
        res = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(case_spec(name))], capture_output=True, text=True,
                             cwd=root, timeout=timeout_s, env=env)
    except subprocess.TimeoutExpired as exc:
        return {"error": f"over {timeout_s:g} s", "total_s": time.perf_counter() - start, **stages_so_far(exc.stderr)}
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        tail = res.stderr.strip().splitlines()[-1:] or [f"exit {res.returncode}"]
        return {"error": tail[0], "total_s": time.perf_counter() - start}
    return json.loads(lines[-1])


STAGES = ["bcd", "schedule", "pso", "polish", "trajectory", "pso-repair", "positioning-fallback", "holds"]
TABLE_M = (5, 10, 20, 50, 100)  # sensors, at TABLE_W_FIXED slots
TABLE_W = (100, 200, 400, 800)  # slots, at TABLE_M_FIXED sensors
TABLE_W_FIXED, TABLE_M_FIXED = 400, 10


def row(name: str, r: dict) -> str:
    ph = r.get("phases_s", {})
    running = next((k[: -len(" (running)")] for k in ph if k.endswith(" (running)")), None)
    cells = [f"{ph[s]:.2f}" + ("+" if s == running else "") if s in ph else ("running" if s == running else "-") for s in STAGES]
    extra = f" ({r['error']})" if r.get("error") else ""
    by = r.get("peak_rss_by_stage_mb", {})
    peak_in = next((k for k, v in by.items() if v >= r.get("peak_rss_mb", math.inf) - 1.0), "-")
    crlb = r.get("mean_crlb_m2")
    return (f"| {name}{extra} | {r.get('total_s', math.nan):.1f} | {r.get('imports_s', math.nan):.2f} | " + " | ".join(cells)
            + f" | {r.get('peak_rss_mb', math.nan):.0f} ({peak_in}) | {r.get('min_data_mbit', math.nan):.3f} | "
            + (f"{crlb:.3f}" if crlb is not None else "-") + " |")


def growth_exponent(sizes: list[float], times: list[float]) -> float:
    """Slope of log t on log size by least squares (nan with fewer than two usable points)."""
    pts = [(x, t) for x, t in zip(sizes, times) if t is not None and t > 0.0 and math.isfinite(t)]
    if len(pts) < 2:
        return math.nan
    x, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, t, 1)[0])


def header() -> str:
    return ("| case | total (s) | imports | " + " | ".join(STAGES) + " | peak RSS (MB) (stage reached) | min data (Mbit) | mean CRLB (m^2) |\n"
            + "| --- " * (len(STAGES) + 6) + "|")


def run_all(cases: list[str], timeout_s: float, root: Path, label: str = "") -> dict[str, dict]:
    out = {}
    print(header())
    for name in cases:
        print(f"planning {name}{label}", file=sys.stderr, flush=True)
        out[name] = run_case(name, timeout_s, root)
        print(row(name, out[name]), flush=True)
    return out


def phase_time(r: dict, phase: str) -> float | None:
    """A case's time in `phase` (s): the total only of a case that finished, a stage only when it
    completed (also in a case that later failed or ran out of time)."""
    if phase == "total":
        return None if r.get("error") else r.get("total_s")
    ph = r.get("phases_s", {})
    return None if f"{phase} (running)" in ph else ph.get(phase)


def plot_table(res: dict[str, dict], m_cases: list[str], w_cases: list[str], path: Path) -> None:
    """Time per phase against M and against W on log-log axes, each line labelled with its
    fitted growth exponent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    for ax, sizes, cases, name in ((axes[0], TABLE_M, m_cases, f"sensors M (W = {TABLE_W_FIXED})"),
                                   (axes[1], TABLE_W, w_cases, f"slots W (M = {TABLE_M_FIXED})")):
        for phase in ["total", *STAGES]:
            pts = [(x, phase_time(res[c], phase)) for x, c in zip(sizes, cases)]
            pts = [(x, t) for x, t in pts if t is not None and t > 0 and math.isfinite(t)]
            if len(pts) < 2:
                continue
            k = growth_exponent([p[0] for p in pts], [p[1] for p in pts])
            ax.plot(*zip(*pts), "o-" if phase == "total" else ".--", lw=2.5 if phase == "total" else 1.2, label=f"{phase} (k = {k:.2f})")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(name)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("wall time (s)")
    fig.suptitle("planning time by phase, time ~ size^k")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}", file=sys.stderr)


def table(timeout_s: float, baseline: Path | None, plot: Path | None = None) -> None:
    m_cases = [f"m{m}w{TABLE_W_FIXED}" for m in TABLE_M]
    w_cases = [f"m{TABLE_M_FIXED}w{w}" for w in TABLE_W]
    cases = list(dict.fromkeys(m_cases + w_cases))
    res = run_all(cases, timeout_s, ROOT)
    print()
    print(f"growth exponents (time ~ size^k; M at W = {TABLE_W_FIXED}, W at M = {TABLE_M_FIXED}; every phase a case completed,")
    print("also in a case that later failed or ran out of time; the total only of cases that finished):")
    print("| phase | k in M | k in W |")
    print("| --- | --- | --- |")
    for phase in ["total", *STAGES]:
        km = growth_exponent(list(TABLE_M), [phase_time(res[c], phase) for c in m_cases])
        kw = growth_exponent(list(TABLE_W), [phase_time(res[c], phase) for c in w_cases])
        if math.isfinite(km) or math.isfinite(kw):
            print(f"| {phase} | {km:.2f} | {kw:.2f} |")
    if plot is not None:
        plot_table(res, m_cases, w_cases, plot)
    if baseline is None:
        return
    print()
    print(f"the same cases on {baseline}:")
    base = run_all(cases, timeout_s, baseline.resolve(), label=f" on {baseline}")
    print()
    print("| case | min data vs baseline | mean CRLB vs baseline | time vs baseline |")
    print("| --- | --- | --- | --- |")
    for c in cases:
        a, b = res[c], base[c]
        def ratio(k: str) -> str:
            x, y = a.get(k), b.get(k)
            return f"{x / y:.4f}" if x is not None and y else "-"
        print(f"| {c} | {ratio('min_data_mbit')} | {ratio('mean_crlb_m2')} | {ratio('total_s')} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="paper,arducopter,m30w400s2000", help="comma-separated cases (see the module note)")
    ap.add_argument("--timeout", type=float, default=None, help="give up a case after this long (s; 600, or 300 with --table)")
    ap.add_argument("--table", action="store_true", help="the scaling table over M and W with growth exponents")
    ap.add_argument("--baseline", type=Path, default=None, help="with --table: also run every case on the checkout in this folder")
    ap.add_argument("--plot", type=Path, default=None, metavar="PNG", help="with --table: draw time per phase against M and W to PNG")
    args = ap.parse_args()
    if args.table:
        table(args.timeout or 300.0, args.baseline, args.plot)
        return
    run_all([c for c in args.cases.split(",") if c], args.timeout or 600.0, ROOT)


if __name__ == "__main__":
    main()
