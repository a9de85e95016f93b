"""The memory bound: a scenario too large for optimiser.max_memory_mb is refused before anything
is built, a run that grows past it stops at its next progress report, and the estimate holds
above what a real plan takes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from mission.errors import MemoryBoundError
from mission.memory import current_rss_mb, guarded, planning_estimate_mb
from mission.progress import Progress
from mission.scenario import default_scenario

_REPORT = Progress(stage="bcd", step=1, total=30, message="x")


def test_a_scenario_over_the_bound_is_one_line_exit_2_and_writes_nothing(tmp_path: Path, capsys) -> None:
    f = tmp_path / "big.toml"
    f.write_text("[time]\nslots = 20000\n[sensors]\ncount = 100\n")
    out = tmp_path / "out"
    assert main(["plan", str(f), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert "optimiser.max_memory_mb = 4096" in err[0] and "100 sensors x 20000 slots" in err[0]
    assert not out.exists()
    # Raising the bound lets the same scenario past the check (it is not planned here: too big).
    big = default_scenario().with_values(time={"slots": 20000}, sensors={"count": 100})
    assert planning_estimate_mb(big).peak_mb > 4096 > planning_estimate_mb(default_scenario()).peak_mb


def test_a_run_that_grows_past_the_bound_stops_at_its_next_report() -> None:
    seen = []
    now = current_rss_mb()
    report = guarded(seen.append, now + 150.0)
    report(_REPORT)  # under the bound: passed on
    assert seen == [_REPORT]
    block = np.ones(int(300e6 / 8))  # 300 MB, every page touched
    with pytest.raises(MemoryBoundError, match=r"after bcd > optimiser.max_memory_mb"):
        report(_REPORT)
    assert len(seen) == 1
    del block
    # Resident memory now, not the lifetime peak: once the block is freed, reports pass again.
    report(_REPORT)
    assert len(seen) == 2
    cb = seen.append
    assert guarded(cb, float("inf")) is cb  # no bound: nothing is checked


# The child reads its own high-water mark from /proc (VmHWM): Linux keeps ru_maxrss across exec,
# so a child of a large test process would report its parent's peak.
_CHILD = r"""
import json, sys
from mission.planner import make_plan
from mission.scenario import default_scenario
from mission.memory import planning_estimate_mb
sc = default_scenario(sys.argv[1])
make_plan(sc)
hwm_kib = next(int(ln.split()[1]) for ln in open("/proc/self/status") if ln.startswith("VmHWM:"))
print(json.dumps({"peak_mb": hwm_kib / 1024.0, "estimate_mb": planning_estimate_mb(sc).peak_mb}))
"""


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads the peak from /proc")
def test_the_estimate_is_above_a_real_plans_peak_and_not_far_above() -> None:
    res = subprocess.run([sys.executable, "-c", _CHILD, "paper"], capture_output=True, text=True, timeout=240, check=True)
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["peak_mb"] <= got["estimate_mb"] <= 3.0 * got["peak_mb"], got
