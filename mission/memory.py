"""The planner's memory: what a scenario will need, what this process uses, and the bound
(`optimiser.max_memory_mb`) planning keeps to.

A convex programme that grows as M x W can take gigabytes and the machine with it, so the bound
is kept twice: before anything is built, against an estimate of the largest programme the
scenario makes (`planning_estimate_mb`), and at every progress report, against what the process
uses (`guarded`), which stops the run at the next report after an estimate that was too low."""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass

from mission.errors import MemoryBoundError
from mission.optimise.collection import dpp_tensor_mb, uses_dpp
from mission.progress import Progress, ProgressCallback
from mission.scenario import Scenario

# The estimate's parts, in MB, set above the measured peak resident memory of whole plans and of
# sub-problem 1 alone on Linux x86-64 (benchmarks/bench_scale.py; 146 MB for the paper preset,
# 532 for the arducopter preset, 125-154 MB for 10-100 sensors over 100-800 slots assembled directly,
# 235 MB for 50 sensors over 600 slots with 5 UAVs, 2.4-6.3 GB for DPP over 1000-1500 slots):
# the imports and the solvers' start-up; sub-problem 1's DPP tensor (collection.dpp_tensor_mb,
# with room for its other rows, and more under an acceleration limit, whose rows the preset
# measured at 1.8x); or the directly assembled programme; and the auxiliaries' trajectory programme.
BASE_MB = 110.0
DPP_ROOM = 1.25
DPP_ACCEL_ROOM = 1.5
CONIC_MB_PER_CELL = 0.002
AUX_MB_PER_UAV_SLOT = 0.04


@dataclass(frozen=True, kw_only=True)
class MemoryEstimate:
    """What planning a scenario is expected to take at its peak, and which part dominates."""

    peak_mb: float
    largest: str  # the part that dominates, for the message


def planning_estimate_mb(scenario: Scenario) -> MemoryEstimate:
    """An upper estimate of the peak resident memory (MB) of planning `scenario`."""
    m = len(scenario.sensor_positions_m())
    w = scenario.time.slots
    if uses_dpp(m, w):
        room = DPP_ROOM * (DPP_ACCEL_ROOM if math.isfinite(scenario.uavs.max_accel_mps2) else 1.0)
        sp1 = room * dpp_tensor_mb(m, w)
        what = f"sub-problem 1's parametrised programme over {m} sensors x {w} slots"
    else:
        sp1 = CONIC_MB_PER_CELL * m * w
        what = f"sub-problem 1's programme over {m} sensors x {w} slots"
    aux = AUX_MB_PER_UAV_SLOT * (scenario.uavs.count - 1) * w if scenario.uavs.count >= 3 else 0.0
    if aux > sp1:
        what = f"the {scenario.uavs.count - 1} auxiliaries' trajectory programme over {w} slots"
    return MemoryEstimate(peak_mb=BASE_MB + sp1 + aux, largest=what)


def peak_rss_mb() -> float:
    """The most resident memory this program has used so far (MB); nan where unknown. From
    /proc's VmHWM where there is one: Linux carries ru_maxrss across exec, so a child of a large
    process would otherwise start at its parent's peak."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource
    except ImportError:  # Windows
        return math.nan
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0  # bytes on macOS, KiB elsewhere


def current_rss_mb() -> float:
    """The resident memory of this process now (MB), from /proc where there is one, else the peak."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / (1024.0 * 1024.0)
    except (OSError, ValueError, IndexError):
        return peak_rss_mb()


def _fix(bound_mb: float) -> str:
    return f"optimiser.max_memory_mb = {bound_mb:g}: raise it, or plan fewer sensors or time.slots"


def check_estimate(scenario: Scenario) -> MemoryEstimate:
    """The estimate, or MemoryBoundError when it is above the scenario's bound."""
    est = planning_estimate_mb(scenario)
    bound = scenario.optimiser.max_memory_mb
    if est.peak_mb > bound:
        raise MemoryBoundError(f"planning would need about {est.peak_mb:.0f} MB ({est.largest}) > {_fix(bound)}")
    return est


def guarded(progress: ProgressCallback, bound_mb: float, *, rss_mb: Callable[[], float] = current_rss_mb) -> ProgressCallback:
    """`progress`, raising MemoryBoundError at the first report at which this process holds more
    than bound_mb. The process's resident memory now, not its lifetime peak: a process that
    planned a larger scenario before (a sweep's worker, a test run) is not blamed for it."""
    if math.isinf(bound_mb):
        return progress

    def report(p: Progress) -> None:
        used = rss_mb()
        if used > bound_mb:
            raise MemoryBoundError(f"planning holds {used:.0f} MB after {p.stage} > {_fix(bound_mb)}")
        progress(p)

    return report
