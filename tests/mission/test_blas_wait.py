"""OpenBLAS's idle threads sleep at once in every process of ours: the variable that says so is
set (mission/__init__) before numpy loads OpenBLAS, which reads it only then."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

PROBE = "import os, sys; k = list(sys.modules); print('numpy' in k and k.index('mission') < k.index('numpy'), os.environ.get('OPENBLAS_THREAD_TIMEOUT'))"


def probe(setup: str, **env: str) -> list[str]:
    clean = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    done = subprocess.run([sys.executable, "-c", f"{setup}\n{PROBE}"], env={**clean, **env}, capture_output=True, text=True, timeout=120, check=True)
    return done.stdout.split()


@pytest.mark.parametrize(
    "setup",
    [
        "import gcs.cli; gcs.cli.build_parser()",  # every command module, as `gcs --help` loads them
        "import sitl_mock.__main__",
        "import mission.planner",
    ],
)
def test_every_entry_point_sets_the_wait_before_numpy_loads(setup: str) -> None:
    assert probe(setup) == ["True", "4"]


def test_a_value_the_user_set_is_kept() -> None:
    assert probe("import mission.planner", OPENBLAS_THREAD_TIMEOUT="12") == ["True", "12"]
