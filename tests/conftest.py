"""Shared fixtures. Plans are expensive: the paper plan is computed once per session."""

from __future__ import annotations

import pytest

from mission.scenario import Scenario, default_scenario


@pytest.fixture(scope="session")
def paper_scenario() -> Scenario:
    return default_scenario()
