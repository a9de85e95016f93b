"""Shared fixtures. Plans are expensive: the paper plan is computed once per session."""

from __future__ import annotations

import pytest

from mission.scenario import Scenario, default_scenario


@pytest.fixture(scope="session")
def paper_scenario() -> Scenario:
    return default_scenario()


#: Tests of a minute or more (the fleets flown on ArduCopter SITL and the mock's preset flight),
#: run first: under pytest-xdist a long test that starts last keeps one worker busy after the
#: other has finished everything else.
LONG_FIRST = (
    "tests/gcs/test_timekeeping_sitl.py::",
    "tests/gcs/test_replay.py::test_the_arducopter_preset_keeps_the_plans_time_on_the_mock",
    "tests/gcs/test_replay_sitl.py::",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        return next((k for k, prefix in enumerate(LONG_FIRST) if item.nodeid.startswith(prefix)), len(LONG_FIRST))

    items.sort(key=rank)  # stable: the rest keep their order
