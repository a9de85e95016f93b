"""Fixtures for the gcs tests: `sitl_copter`, one ArduCopter SITL per test module (skipped
without ARDUCOPTER_SITL and ARDUCOPTER_DEFAULTS; tests/gcs/sitl_support.py)."""

from sitl_support import sitl_copter  # noqa: F401 (a fixture: pytest finds it here)
