"""The mock copter's reboot, as ArduPilot's: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN is acknowledged,
then the vehicle is silent, heartbeats in MAV_STATE_BOOT, and is back; SCR_ENABLE takes effect
at that boot, which is when the wake-up script (in the vehicle's scripts folder) runs and its
WSN_* parameters come to exist. Over real UDP on 127.0.0.1 (OS-chosen port)."""

from __future__ import annotations

import select
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import Link
import mission.ardupilot
from mission.ardupilot import SCRIPT_PARAMS
from sitl_mock.copter import Copter
from sitl_mock.vehicle import VehicleConfig

pytestmark = pytest.mark.timeout(30)

SILENCE_S, BOOT_S = 0.4, 0.6
REBOOT = mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
#: Where the package installs wsn_wakeup.lua: the vehicle's scripts folder here.
SCRIPTS = Path(mission.ardupilot.__file__).parent


@pytest.fixture
def copter() -> Iterator[tuple[Copter, Link]]:
    config = VehicleConfig(listen="udpin:127.0.0.1:0", sysid=1, heartbeat_period_s=0.1, reboot_silence_s=SILENCE_S, reboot_boot_s=BOOT_S)
    vehicle = Copter(config, scripts_dir=SCRIPTS)
    thread = threading.Thread(target=vehicle.run, daemon=True)
    thread.start()
    link = Link(f"udpout:127.0.0.1:{vehicle.port}")
    try:
        yield vehicle, link
    finally:
        link.close()
        vehicle.stop()
        thread.join(5)
        vehicle.close()


def collect(link: Link, msg: Any | None, until: Callable[[list[tuple[float, Any]]], bool], timeout_s: float = 3.0) -> list[tuple[float, Any]]:
    """Send msg (after our heartbeat, so the vehicle knows us); (time, message) until until(seen)."""
    link.heartbeat()
    if msg is not None:
        link.send(msg)
    seen: list[tuple[float, Any]] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not until(seen):
        select.select([link.fileno()], [], [], 0.02)
        now = time.monotonic()
        seen += [(now, m) for m in link.receive()]
    return seen


def command(cmd: int, *params: float) -> Any:
    p = list(params) + [0.0] * (7 - len(params))
    return mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p)


def ack_of(cmd: int) -> Callable[[list[tuple[float, Any]]], bool]:
    return lambda seen: any(m.get_type() == "COMMAND_ACK" and m.command == cmd for _, m in seen)


def value(link: Link, name: str, timeout_s: float = 0.5) -> tuple[float, int] | None:
    seen = collect(link, mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), -1),
                   lambda s: any(m.get_type() == "PARAM_VALUE" and m.param_id == name for _, m in s), timeout_s)
    got = [(float(m.param_value), int(m.param_type)) for _, m in seen if m.get_type() == "PARAM_VALUE" and m.param_id == name]
    return got[0] if got else None


def test_reboot_is_acked_then_silent_then_boot_then_back_with_the_scripts_parameters(copter: tuple[Copter, Link]) -> None:
    vehicle, link = copter
    assert value(link, "SCR_ENABLE") == (0.0, mavlink.MAV_PARAM_TYPE_INT8)
    assert value(link, "WSN_OUT_TYPE") is None  # no script before a boot with scripting on
    echo = collect(link, mavlink.MAVLink_param_set_message(1, 1, b"SCR_ENABLE", 1.0, mavlink.MAV_PARAM_TYPE_INT8),
                   lambda s: any(m.get_type() == "PARAM_VALUE" and m.param_id == "SCR_ENABLE" for _, m in s), 0.5)
    assert [int(m.param_type) for _, m in echo if m.get_type() == "PARAM_VALUE"] == [mavlink.MAV_PARAM_TYPE_REAL32]  # as ArduCopter echoes it
    assert value(link, "SCR_ENABLE") == (1.0, mavlink.MAV_PARAM_TYPE_INT8)
    assert value(link, "WSN_OUT_TYPE") is None  # set, but read only at boot

    seen = collect(link, command(REBOOT, 1), lambda s: any(m.get_type() == "HEARTBEAT" and m.system_status == mavlink.MAV_STATE_STANDBY for t, m in s[1:] if t > s[0][0] + SILENCE_S), 5.0)
    acks = [(t, m) for t, m in seen if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0][1].command == REBOOT and acks[0][1].result == mavlink.MAV_RESULT_ACCEPTED
    t_ack = acks[0][0]
    after = [(t - t_ack, m.system_status) for t, m in seen if m.get_type() == "HEARTBEAT" and t > t_ack]
    first_boot = next(dt for dt, s in after if s == mavlink.MAV_STATE_BOOT)
    assert SILENCE_S - 0.05 <= first_boot <= SILENCE_S + 0.15  # silent until then: nothing at all
    assert not [m for t, m in seen if t_ack < t < t_ack + first_boot - 0.02]
    back = next(dt for dt, s in after if s == mavlink.MAV_STATE_STANDBY)
    assert SILENCE_S + BOOT_S - 0.05 <= back <= SILENCE_S + BOOT_S + 0.25
    assert vehicle.reboots == 1 and vehicle.parameters.scripting

    for p in SCRIPT_PARAMS:
        assert value(link, p.name) == (p.default, mavlink.MAV_PARAM_TYPE_REAL32)
    listed = collect(link, mavlink.MAVLink_param_request_list_message(1, 1), lambda s: sum(m.get_type() == "PARAM_VALUE" for _, m in s) >= len(vehicle.parameters.names))
    names = [m.param_id for _, m in listed if m.get_type() == "PARAM_VALUE"]
    assert {p.name for p in SCRIPT_PARAMS} <= set(names) and {m.param_count for _, m in listed if m.get_type() == "PARAM_VALUE"} == {len(names)}
    link.send(mavlink.MAVLink_param_set_message(1, 1, b"WSN_OUT_TYPE", 2.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert value(link, "WSN_OUT_TYPE") == (2.0, mavlink.MAV_PARAM_TYPE_REAL32)


def test_reboot_refused_while_armed_and_other_actions_unsupported(copter: tuple[Copter, Link]) -> None:
    vehicle, link = copter
    seen = collect(link, command(REBOOT, 2), ack_of(REBOOT))  # shut down: not a mock's business
    assert [m.result for _, m in seen if m.get_type() == "COMMAND_ACK"] == [mavlink.MAV_RESULT_UNSUPPORTED]
    collect(link, command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196), ack_of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM))
    seen = collect(link, command(REBOOT, 1), ack_of(REBOOT))
    assert [m.result for _, m in seen if m.get_type() == "COMMAND_ACK"] == [mavlink.MAV_RESULT_FAILED]
    assert "Reboot refused: vehicle is armed" in [m.text for _, m in seen if m.get_type() == "STATUSTEXT"]
    assert vehicle.reboots == 0


def test_a_reboot_without_scripting_declares_nothing(copter: tuple[Copter, Link]) -> None:
    vehicle, link = copter
    collect(link, command(REBOOT, 1), lambda s: vehicle.reboots == 1 and not vehicle.booting)
    assert value(link, "WSN_ENABLE") is None and value(link, "SCR_ENABLE") == (0.0, mavlink.MAV_PARAM_TYPE_INT8)
