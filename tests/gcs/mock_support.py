"""The in-process mock vehicle of the gcs tests: `serving` runs one in a thread on the port it
bound (a free one from the OS when it listens on port 0) and stops it afterwards."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from sitl_mock.vehicle import Vehicle


@contextmanager
def serving(vehicle: Vehicle) -> Iterator[str]:
    """Serve `vehicle` in a daemon thread; yields the GCS's URL for it. Stops and closes it on exit."""
    thread = threading.Thread(target=vehicle.run, daemon=True)
    thread.start()
    try:
        yield f"udpout:127.0.0.1:{vehicle.port}"
    finally:
        vehicle.stop()
        thread.join(5)
        vehicle.close()
