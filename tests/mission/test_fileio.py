"""mission.fileio: atomic writes get the mode any tool gives a new file (0666 less the umask),
leave nothing behind when they fail, and the umask is read without being changed."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from mission import fileio
from mission.fileio import atomic_output, current_umask, write_atomic
from mission.plan import Plan, SensorPlan, UavPlan
from mission.scenario import default_scenario


@pytest.fixture()
def umask() -> Iterator[None]:
    """Restores the test process's umask whatever a test sets it to."""
    old = os.umask(0o022)
    os.umask(old)
    try:
        yield
    finally:
        os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize(("mask", "expected"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_get_the_umask_mode(tmp_path: Path, umask: None, mask: int, expected: int) -> None:
    os.umask(mask)
    assert mode(write_atomic(tmp_path / "a.txt", "text\n")) == expected
    assert mode(write_atomic(tmp_path / "b.bin", b"\x00\x01")) == expected
    with atomic_output(tmp_path / "c.png") as fh:
        fh.write(b"\x89PNG")
    assert mode(tmp_path / "c.png") == expected
    assert (tmp_path / "a.txt").read_text() == "text\n" and (tmp_path / "c.png").read_bytes() == b"\x89PNG"


def test_plan_files_are_not_private(tmp_path: Path, umask: None) -> None:
    """What `gcs plan` writes goes through the same function: a plan.json readable by the group."""
    os.umask(0o022)
    scenario = default_scenario().with_values(time={"slots": 2}, uavs={"count": 1, "end_m": [20.0, 0.0]}, sensors={"positions_m": [[10.0, 5.0]]})
    x = np.arange(3) * 10.0
    plan = Plan(
        scenario=scenario,
        uavs=(UavPlan(id=1, role="collector", positions_m=np.column_stack([x, 0 * x]), altitude_m=100.0, energy_j=0.0, max_speed_mps=10.0),),
        sensor_per_slot=np.array([1, 1]),
        sensors=(SensorPlan(id=1, estimate_m=np.array([10.0, 5.0]), uncertainty_radius_m=10.0, data_bits=1.0, data_bits_relaxed=1.0),),
    )
    assert mode(plan.save(tmp_path / "out" / "plan.json")) == 0o644


def test_a_failed_write_leaves_neither_file_nor_temporary(tmp_path: Path) -> None:
    write_atomic(tmp_path / "keep.txt", "old")
    with pytest.raises(RuntimeError), atomic_output(tmp_path / "keep.txt", binary=False) as fh:
        fh.write("half")
        raise RuntimeError("drawing failed")
    assert (tmp_path / "keep.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_umask_is_read_without_proc_too(tmp_path: Path, umask: None, monkeypatch: pytest.MonkeyPatch) -> None:
    os.umask(0o027)
    assert current_umask() == 0o027
    monkeypatch.setattr(fileio, "_PROC_STATUS", str(tmp_path / "no-proc"))
    assert current_umask() == 0o027
    assert mode(write_atomic(tmp_path / "f", "x")) == 0o640
    assert current_umask() == 0o027  # the fallback restored what it set
