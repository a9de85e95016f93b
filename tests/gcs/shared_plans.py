"""The arducopter preset planned once per test run, for the tests that fly it (the mock's and
ArduPilot SITL's): planning it takes most of a minute, and under pytest-xdist the workers share
one plan through a folder beside their own temporary folders (the first to ask plans; the others
wait for it). Each test flies its own copy."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest

from gcs.cli import main

#: How long a worker waits for another's planning before planning itself (s).
WAIT_S = 600.0


def arducopter_preset(tmp_path_factory: pytest.TempPathFactory, into: Path) -> Path:
    """A copy of `gcs plan --preset arducopter` in `into` (planned once per run)."""
    base = tmp_path_factory.getbasetemp()
    # Under xdist every worker's base is a folder of the run's; alone, the base is the run's own
    # (its parent holds earlier runs, whose plan may be of older code).
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    shared = root / "arducopter-preset"
    done = shared / "plan.json"
    lock = shared.parent / "arducopter-preset.lock"
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        deadline = time.monotonic() + WAIT_S
        while not done.is_file() and time.monotonic() < deadline:
            time.sleep(0.5)
    else:
        os.close(fd)
        work = shared.with_name("arducopter-preset.partial")
        assert main(["plan", "--preset", "arducopter", "-o", str(work), "-q", "--no-plot"]) == 0
        work.rename(shared)  # whole or not at all: plan.json appears with every other file
    if not done.is_file():
        raise AssertionError(f"the shared arducopter preset plan never appeared in {shared}")
    shutil.copytree(shared, into, dirs_exist_ok=True)
    return into
