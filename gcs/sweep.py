"""Running sweeps on Dask distributed: the cluster, one task per run, results.csv, resume.

`execute_run` is the task: plan one run (mission.planner.make_plan), optionally replay it on
mock vehicles, and return its results row (and the plan, when asked). It never raises for a
run that fails: the error goes into the row, so one bad run cannot stop a sweep.

results.csv is appended one complete line per finished run (one write, flushed and fsync'd),
so a sweep killed at any moment leaves at worst a truncated last line; `ResultsFile` drops
that line on resume and skips every run id already recorded.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import logging
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from mission.errors import ScenarioError
from mission.fileio import write_atomic
from mission.plan import Plan
from mission.sweep import STATUS_OK, SweepRun, error_row, plan_row

# Dask's own logging goes to stderr at WARNING by default: a sweep's progress bar would drown.
DASK_LOG_LEVEL = logging.ERROR


@dataclass(frozen=True, kw_only=True)
class RunOutcome:
    """What a worker returns for one run: the CSV row and, when asked, the plan."""

    run_id: str
    index: int
    row: dict[str, str]
    plan: Plan | None = None

    @property
    def ok(self) -> bool:
        return self.row["status"] == STATUS_OK


def _replay(plan: Plan, plan_dir: Path) -> str:
    """Export the plan and fly it on mock vehicles; 'passed' or 'failed (n): names'."""
    from gcs.replay import ReplayConfig, replay  # the vehicles are heavy: only for replayed sweeps
    from mission.export import prepare_export
    from gcs.checks import failed

    plan.save(plan_dir / "plan.json")
    prepare_export(plan, "waypoints,csv").write(plan_dir)
    result = replay(plan_dir, ReplayConfig(plot=False))  # each vehicle binds a free port itself
    bad = failed(result.checks)
    if not bad:
        return "passed"
    return f"failed ({len(bad)}): " + "; ".join(f"{c.name} {c.subject}" for c in bad[:3])


def execute_run(run: SweepRun, *, keep_plan: bool = False, replay: bool = False, plans_dir: str | None = None) -> RunOutcome:
    """Plan one run (and replay it when asked). Runs on a Dask worker; never raises for the
    run's own failure (recorded in the row), so the sweep goes on."""
    from mission.planner import make_plan  # import on the worker, not when the module loads

    t0 = time.perf_counter()
    try:
        plan = make_plan(run.scenario)
    except Exception as exc:  # noqa: BLE001 - any failure of one run is that run's result
        return RunOutcome(run_id=run.run_id, index=run.index, row=error_row(run, exc, solve_s=time.perf_counter() - t0))
    solve_s = time.perf_counter() - t0
    plan = dataclasses.replace(plan, summary={**plan.summary, "solve_s": solve_s})
    replay_status = ""
    if replay or plans_dir is not None:
        try:
            if plans_dir is not None:
                target = Path(plans_dir) / run.run_id
                if replay:
                    replay_status = _replay(plan, target)
                else:
                    plan.save(target / "plan.json")
            else:
                with tempfile.TemporaryDirectory(prefix=f"sweep-{run.run_id}-") as tmp:
                    replay_status = _replay(plan, Path(tmp))
        except Exception as exc:  # noqa: BLE001 - a replay that cannot fly is recorded, not fatal
            replay_status = "error: " + " ".join(f"{type(exc).__name__}: {exc}".split())
    row = plan_row(run, plan, solve_s=solve_s, replay=replay_status)
    return RunOutcome(run_id=run.run_id, index=run.index, row=row, plan=plan if keep_plan else None)


# --- the cluster ----------------------------------------------------------------------------------


@contextlib.contextmanager
def dask_client(*, workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A distributed Client: to `scheduler` if given, else to a LocalCluster of `workers`
    single-threaded worker processes (default: this machine's cores).

    Processes, one thread each: cvxpy, HiGHS and numpy hold the GIL or their own threads, so
    threads in one process would not run plans in parallel. Ports are chosen by the OS, the
    scheduler's HTTP server's too: with dashboard_address=None it still binds the fixed :8787 and
    warns (an error under pytest) when another cluster on the machine holds it."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = Client(scheduler, timeout="10s")
        try:
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=":0",
        silence_logs=DASK_LOG_LEVEL,
    )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def submit_runs(
    client: Any,
    runs: Sequence[SweepRun],
    *,
    keep_plan: bool = False,
    replay: bool = False,
    plans_dir: str | None = None,
    on_done: Callable[[RunOutcome], None] = lambda _o: None,
) -> list[RunOutcome]:
    """Run every run on the cluster; `on_done` sees each outcome as it arrives (results file,
    progress bar). Returns the outcomes in run order. A task lost with its worker is recorded
    as that run's error."""
    from distributed import as_completed

    futures = {}
    for run in runs:
        fut = client.submit(execute_run, run, keep_plan=keep_plan, replay=replay, plans_dir=plans_dir, key=f"run-{run.index}-{run.run_id}", pure=False)
        futures[fut.key] = (fut, run)
    out: dict[int, RunOutcome] = {}
    for fut in as_completed([f for f, _ in futures.values()]):
        _, run = futures[fut.key]
        try:
            outcome = fut.result()
        except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the run failed, the sweep goes on
            outcome = RunOutcome(run_id=run.run_id, index=run.index, row=error_row(run, exc, solve_s=float("nan")))
        fut.release()
        out[run.index] = outcome
        on_done(outcome)
    return [out[r.index] for r in runs]


# --- results.csv -------------------------------------------------------------------------------


def csv_line(columns_: Sequence[str], row: dict[str, str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([row.get(c, "") for c in columns_])
    return buf.getvalue()


class ResultsFile:
    """DIR/results.csv: header once (atomically), then one appended line per finished run.

    Opening an existing file checks its header against this sweep's columns, drops a
    truncated last line (a sweep killed mid-write) and collects the recorded run ids."""

    def __init__(self, path: Path, columns_: Sequence[str]) -> None:
        self.path = path
        self.columns = tuple(columns_)
        self.rows: list[dict[str, str]] = []
        if path.exists():
            self._load()
        else:
            write_atomic(path, csv_line(self.columns, {c: c for c in self.columns}))

    def _load(self) -> None:
        text = self.path.read_text(encoding="utf-8")
        complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
        # A last line cut off mid-write has no newline; a quoted field with a newline cannot occur
        # (errors are flattened to one line), so the last newline ends the last whole row.
        reader = csv.reader(io.StringIO(complete))
        header = next(reader, None)
        if header is None:
            write_atomic(self.path, csv_line(self.columns, {c: c for c in self.columns}))
            return
        if tuple(header) != self.columns:
            raise ScenarioError(
                f"{self.path}: its columns ({', '.join(header)}) differ from this sweep's "
                f"({', '.join(self.columns)}); resume only the same sweep, or write to another folder"
            )
        for fields in reader:
            if len(fields) != len(self.columns):
                continue  # not a whole row: the run is simply done again
            self.rows.append(dict(zip(self.columns, fields)))
        if complete != text:
            write_atomic(self.path, complete)

    @property
    def done(self) -> set[str]:
        return {r["run_id"] for r in self.rows}

    def append(self, row: dict[str, str]) -> None:
        line = csv_line(self.columns, row)
        with open(self.path, "a", encoding="utf-8", newline="") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
        self.rows.append({c: row.get(c, "") for c in self.columns})


# --- progress bar ----------------------------------------------------------------------------------


class ProgressBar:
    """One stderr line per finished run: bar, count, the run's status and time, ETA."""

    def __init__(self, total: int, *, stream: TextIO | None = None, quiet: bool = False, width: int = 24) -> None:
        self.total = total
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.width = width
        self.t0 = time.perf_counter()

    def __call__(self, outcome: RunOutcome) -> None:
        self.done += 1
        if self.quiet:
            return
        frac = self.done / max(self.total, 1)
        fill = int(round(frac * self.width))
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        status = outcome.row["status"]
        solve = outcome.row.get("solve_s") or "nan"
        print(
            f"[sweep {self.done}/{self.total}] [{'#' * fill}{'.' * (self.width - fill)}] {100 * frac:3.0f}% "
            f"run {outcome.run_id} {status} ({float(solve):.1f} s); eta {eta:.0f} s",
            file=self.stream,
            flush=True,
        )


__all__ = ["RunOutcome", "execute_run", "dask_client", "submit_runs", "ResultsFile", "ProgressBar", "csv_line"]
