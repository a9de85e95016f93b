"""The shared argparse number converters."""

from __future__ import annotations

import argparse
import math

import pytest

from mission.argtypes import number_arg


def test_bounds_and_messages() -> None:
    seconds = number_arg(what="seconds", gt=0.0)
    assert seconds("1.5") == 1.5
    with pytest.raises(argparse.ArgumentTypeError, match=r"^expected seconds > 0, got -1$"):
        seconds("-1")
    with pytest.raises(argparse.ArgumentTypeError, match=r"^expected seconds, got 'soon'$"):
        seconds("soon")
    prob = number_arg(what="a probability", ge=0.0, le=1.0)
    assert prob("0") == 0.0 and prob("1") == 1.0
    with pytest.raises(argparse.ArgumentTypeError, match=r"in \[0, 1\], got 1.5"):
        prob("1.5")
    sysid = number_arg(int, what="a system id", ge=1, le=254)
    assert sysid("7") == 7
    for bad in ("0", "255", "1.5"):
        with pytest.raises(argparse.ArgumentTypeError):
            sysid(bad)


def test_nan_never_inf_only_when_allowed() -> None:
    accel = number_arg(what="a positive number or inf", gt=0.0, allow_inf=True)
    assert accel("inf") == math.inf
    with pytest.raises(argparse.ArgumentTypeError):
        accel("nan")
    with pytest.raises(argparse.ArgumentTypeError):
        number_arg(gt=0.0)("inf")
