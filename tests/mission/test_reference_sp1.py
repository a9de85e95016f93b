"""Sub-problem 1 against benchmarks/reference_sp1.py, the paper's Algorithm 1 written from the
paper alone (no code of mission's): the planner's data are the reference's rate model applied to
the planner's own trajectory and schedule, and its max-min data is no lower than the reference's."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from mission.optimise.collection import solve_collection
from mission.scenario import default_scenario

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "reference_sp1.py"


@pytest.fixture(scope="module")
def reference():  # noqa: ANN201
    spec = importlib.util.spec_from_file_location("reference_sp1", _PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["reference_sp1"] = mod
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("reference_sp1", None)


def test_the_planners_data_are_the_reference_models_on_its_own_trajectory_and_schedule(reference) -> None:  # noqa: ANN001
    numbers = reference.paper_numbers("paper")
    col = solve_collection(default_scenario())
    d = np.linalg.norm(col.positions_m[1:][None] - numbers["sensors_m"][:, None], axis=2)
    rate = reference.rate_bps(d, bandwidth_hz=numbers["bandwidth_hz"], c0=numbers["c0"], height_m=numbers["height_m"], r_u_m=numbers["r_u_m"])
    x = np.zeros_like(rate)
    served = col.sensor_per_slot > 0
    x[col.sensor_per_slot[served] - 1, np.flatnonzero(served)] = 1.0
    np.testing.assert_allclose(numbers["tau_s"] * (rate * x).sum(axis=1), col.data_bits, rtol=1e-9)

    ref = reference.bcd(numbers, progress=lambda _: None)
    assert ref["iterations"] < 30  # it converged rather than ran out
    # The reference's is the relaxed schedule's (an upper bound on its own binary one).
    assert col.data_bits_relaxed.min() / 1e6 >= ref["min_data_mbit"] * (1 - 1e-6)
    assert col.min_data_bits / 1e6 >= ref["min_data_mbit"] * (1 - 1e-3)
