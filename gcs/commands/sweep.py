"""`gcs sweep SWEEP.toml -o DIR`: plan every run of a sweep on Dask, one row per run in DIR/results.csv.

The sweep file is validated whole (every run's scenario built) before DIR is touched, so a bad
file is one line on stderr, exit status 2, and no results file. Runs already in results.csv
are skipped (resume); a failing run is recorded with its error and the sweep goes on.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from gcs.sweep import ProgressBar, ResultsFile, RunOutcome, dask_client, submit_runs
from mission.argtypes import number_arg
from mission.errors import ScenarioError
from mission.sweep import STATUS_ERROR, STATUS_INFEASIBLE, STATUS_OK, columns, expand, load_sweep


_workers = number_arg(int, what="a number of workers", ge=1)


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    """--workers / --scheduler, shared with `gcs reproduce`."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=_workers, metavar="N", help="local Dask worker processes (default: this machine's cores)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="use an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="plan every run of a SWEEP.toml on Dask; one row per run in DIR/results.csv")
    p.add_argument("sweep", metavar="SWEEP", help="sweep file, TOML (format: README, 'Sweeps')")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder (resumed if it holds results.csv)")
    add_cluster_options(p)
    p.add_argument("--replay", action="store_true", help="also fly every plan on mock vehicles (as [sweep] replay = true)")
    p.add_argument("--save-plans", action="store_true", help="keep every plan as DIR/plans/<run_id>/plan.json")
    p.add_argument("--no-plots", action="store_true", help="do not draw DIR/summary.png")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    spec = load_sweep(args.sweep)
    try:
        runs = expand(spec)  # every scenario validated before anything is written
    except ScenarioError as exc:
        raise ScenarioError(f"{args.sweep}: {exc}") from None
    replay = spec.replay or args.replay
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"-o {out}: exists and is not a folder")
    results = ResultsFile(out / "results.csv", columns(spec.fields))
    done = results.done
    todo = [r for r in runs if r.run_id not in done]
    skipped = len(runs) - len(todo)
    plans_dir = str(out / "plans") if args.save_plans else None
    t0 = time.perf_counter()
    if todo:
        bar = ProgressBar(len(todo), quiet=args.quiet)

        def on_done(outcome: RunOutcome) -> None:
            results.append(outcome.row)
            bar(outcome)

        with dask_client(workers=args.workers, scheduler=args.scheduler) as client:
            outcomes = submit_runs(client, todo, replay=replay, plans_dir=plans_dir, on_done=on_done)
    else:
        outcomes = []
    wall = time.perf_counter() - t0
    ids = {r.run_id for r in runs}
    rows = [r for r in results.rows if r["run_id"] in ids]
    counts = {s: sum(r["status"] == s for r in rows) for s in (STATUS_OK, STATUS_INFEASIBLE, STATUS_ERROR)}
    paths = [results.path]
    if not args.no_plots and rows:
        from gcs.report import plot_sweep_summary

        paths.append(plot_sweep_summary(rows, spec.fields, out / "summary.png", title=spec.name))
    print(f"sweep           {spec.name}: {len(runs)} run(s) over {', '.join(spec.fields) or 'no fields'}")
    print(f"this time       {len(outcomes)} run(s) in {wall:.1f} s" + (f" ({60 * len(outcomes) / wall:.1f} runs/min)" if outcomes and wall > 0 else "") + f"; {skipped} already done (skipped)")
    print(f"status          {counts[STATUS_OK]} ok, {counts[STATUS_INFEASIBLE]} infeasible, {counts[STATUS_ERROR]} error")
    if replay:
        flown = [r["replay"] for r in rows if r["replay"]]
        passed = sum(x == "passed" for x in flown)
        print(f"replay          {passed} passed, {len(flown) - passed} failed or not flown, of {len(flown)} replayed plans")
    for r in rows:
        if r["status"] == STATUS_ERROR:
            print(f"error           run {r['run_id']}: {r['error']}")
    for path in paths:
        print(f"wrote           {path}")
    return 0
