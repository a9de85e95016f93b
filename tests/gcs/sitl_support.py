"""ArduCopter SITL for tests: the binary and its defaults come from the environment only
(ARDUCOPTER_SITL, ARDUCOPTER_DEFAULTS; CI sets them), and tests skip without them, saying how
to get one.

    from sitl_support import requires_sitl, start_sitl

`sitl_copter` (a fixture tests/gcs/conftest.py provides) is one instance per test module:
booting is the slow part; `start_sitl` starts more for a test of its own. Both run at SPEEDUP,
on ports the OS chose (gcs.sitl).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from gcs.sitl import ArduCopterSitl, Home, SitlInstance

ENV_BINARY = "ARDUCOPTER_SITL"
ENV_DEFAULTS = "ARDUCOPTER_DEFAULTS"

HOW_TO_GET = (
    f"ArduCopter SITL not configured: set {ENV_BINARY} to an arducopter SITL binary and {ENV_DEFAULTS} to its copter.parm "
    "(build one from ArduPilot: ./waf configure --board sitl && ./waf copter gives build/sitl/bin/arducopter; "
    "the defaults are Tools/autotest/default_params/copter.parm)"
)

#: Simulated seconds per wall second: boot out of MAV_STATE_BOOT in about 0.3 s, a third of a core.
SPEEDUP = 10.0
#: ArduPilot SITL's default location (docs/design.md, Conventions), heading north.
SITL_HOME: Home = (-35.363261, 149.165230, 584.0, 0.0)


def sitl_paths() -> tuple[Path, Path] | None:
    """(binary, defaults) from the environment, or None when either is unset."""
    binary, defaults = os.environ.get(ENV_BINARY), os.environ.get(ENV_DEFAULTS)
    if not binary or not defaults:
        return None
    return Path(binary), Path(defaults)


requires_sitl = pytest.mark.skipif(sitl_paths() is None, reason=HOW_TO_GET)


def start_sitl(homes: Sequence[Home] = (SITL_HOME,), **kwargs: Any) -> ArduCopterSitl:
    """Start instances with the environment's binary and defaults (skips the test without them).
    Use as a context manager, or close() it."""
    paths = sitl_paths()
    if paths is None:
        pytest.skip(HOW_TO_GET)
    binary, defaults = paths
    kwargs.setdefault("speedup", SPEEDUP)
    return ArduCopterSitl.start(binary, defaults, homes=list(homes), **kwargs)


@pytest.fixture(scope="module")
def sitl_copter() -> Iterator[SitlInstance]:
    """One ArduCopter SITL for the whole test module, homed at SITL_HOME, system id 1."""
    with start_sitl() as fleet:
        yield fleet.instances[0]
