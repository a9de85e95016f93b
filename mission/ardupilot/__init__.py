"""Onboard software for ArduPilot that the exported missions rely on, shipped as package data.

`wsn_wakeup.lua` is the Lua script (ArduPilot scripting, Lua 5.3, `SCR_ENABLE 1`) that acts on
UAV 1's wake-up commands: each MAV_CMD_DO_SEND_SCRIPT_MESSAGE (param1 = sensor id, param2 =
window length s, param3 = planned window start s from mission start; `mission.export.items`)
holds a relay or servo output on for the window and reports it (STATUSTEXT `WSN wake sensor 3
for 51 s (plan 12 s)`, NAMED_VALUE_FLOAT `WSN_WAKE`, DataFlash `WSNW`). `gcs export` writes it
to `DIR/scripts/`, which goes to the vehicle's `scripts/` folder.

`wsn_timekeeper.lua` keeps every UAV on the plan's clock in AUTO: it reads the planned arrival
and departure of each navigation item from the mission's timing marks (DO_SEND_SCRIPT_MESSAGE
id 0, written by the exporter before each timed item) and, in the mission's NAV_SCRIPT_TIME,
flies the timed path as moving position targets (`vehicle:set_target_posvelaccel_NED`), holds
included, then hands over to NAV_LAND (`mission:set_current_cmd`). Its parameters have the
prefix `WTK_`.

They live in the `mission` package, beside the exporter that writes the commands it parses, so
the two sides of the param layout ship (and are tested) together, and `pip install` puts it
where `importlib.resources` finds it with no path to configure.

`SCRIPT_PARAMS` are the parameters the script declares (`param:add_table` with the prefix
`WSN_`), with the script's defaults; the tests hold the two lists equal. They exist on a vehicle
only once the script has run, i.e. after a boot with SCR_ENABLE 1 and the script in `scripts/`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from importlib import resources

from mission.items import MAV_CMD_DO_SEND_SCRIPT_MESSAGE, MissionItem

#: The script's file name on the vehicle (in its `scripts/` folder).
SCRIPT_NAME = "wsn_wakeup.lua"

#: Prefix of every parameter the script declares.
SCRIPT_PARAM_PREFIX = "WSN_"


@dataclass(frozen=True, kw_only=True)
class ScriptParam:
    """One parameter the script declares: full name, the script's default, what it does."""

    name: str
    default: float
    reason: str


#: In the script's table order (its PARAMS list).
SCRIPT_PARAMS: tuple[ScriptParam, ...] = (
    ScriptParam(name="WSN_ENABLE", default=1.0, reason="1: act on the wake-up commands (0: ignore them)"),
    ScriptParam(
        name="WSN_OUT_TYPE",
        default=0.0,
        reason="wake-up output: 0 report only, 1 relay WSN_RELAY, 2 servo function WSN_SERVO_FN, 3 servo channel WSN_SERVO_CH",
    ),
    ScriptParam(name="WSN_RELAY", default=0.0, reason="relay instance for WSN_OUT_TYPE 1 (0 = RELAY1, as DO_SET_RELAY)"),
    ScriptParam(name="WSN_SERVO_FN", default=94.0, reason="servo function for WSN_OUT_TYPE 2 (94 = Script 1: set SERVOn_FUNCTION 94 on the output)"),
    ScriptParam(name="WSN_SERVO_CH", default=9.0, reason="output channel SERVOn for WSN_OUT_TYPE 3 (overridden during a window)"),
    ScriptParam(name="WSN_PWM_ON", default=1900.0, reason="servo PWM (us) during a window"),
    ScriptParam(name="WSN_PWM_OFF", default=1100.0, reason="servo PWM (us) outside windows"),
    ScriptParam(name="WSN_CLOCK", default=1.0, reason="1: open each window at its planned start on the mission clock (0: when the mission runs its command)"),
)


#: DO_SEND_SCRIPT_MESSAGE id of a time-keeper mark (a sensor wake-up's id is the sensor's, from 1).
TIMING_MARK_ID = 0


def is_timing_mark(item: MissionItem) -> bool:
    """True for a time-keeper's timing mark (DO_SEND_SCRIPT_MESSAGE id 0), as the scripts read
    the id: the nearest whole number."""
    return item.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE and round(item.param1) == TIMING_MARK_ID


def is_wakeup_message(item: MissionItem) -> bool:
    """True for a sensor wake-up for wsn_wakeup.lua (DO_SEND_SCRIPT_MESSAGE, id the sensor's)."""
    return item.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE and round(item.param1) != TIMING_MARK_ID


def has_timing_marks(items: Iterable[MissionItem]) -> bool:
    """True for a mission the time-keeper flies: it carries timing marks."""
    return any(is_timing_mark(it) for it in items)


#: NAV_SCRIPT_TIME command number (param1) the time-keeper takes the vehicle for.
TRACK_COMMAND = 1

#: The time-keeper's file name on the vehicle, and the prefix of its parameters.
TIMEKEEPER_NAME = "wsn_timekeeper.lua"
TIMEKEEPER_PARAM_PREFIX = "WTK_"

#: In the time-keeper's table order (its PARAMS list).
TIMEKEEPER_PARAMS: tuple[ScriptParam, ...] = (
    ScriptParam(name="WTK_ENABLE", default=1.0, reason="1: fly the timed path in the NAV_SCRIPT_TIME (0: leave it at once; the waypoints fly untimed)"),
    ScriptParam(name="WTK_ARRIVE_M", default=2.0, reason="distance (m) from the landing point at which the landing starts"),
    ScriptParam(name="WTK_WARN_M", default=5.0, reason="distance (m) behind the planned position reported as STATUSTEXT"),
)


def script_text(name: str = SCRIPT_NAME) -> str:
    """The Lua source of one of the package's scripts (default `wsn_wakeup.lua`), as installed."""
    return resources.files(__name__).joinpath(name).read_text(encoding="utf-8")


def is_script_param(name: str) -> bool:
    """True for a parameter one of the scripts declares (so it exists only while the script runs)."""
    upper = name.upper()
    return upper.startswith(SCRIPT_PARAM_PREFIX) or upper.startswith(TIMEKEEPER_PARAM_PREFIX)


__all__ = [
    "SCRIPT_NAME",
    "SCRIPT_PARAMS",
    "SCRIPT_PARAM_PREFIX",
    "TIMEKEEPER_NAME",
    "TIMEKEEPER_PARAMS",
    "TIMEKEEPER_PARAM_PREFIX",
    "TIMING_MARK_ID",
    "TRACK_COMMAND",
    "has_timing_marks",
    "is_timing_mark",
    "is_wakeup_message",
    "ScriptParam",
    "is_script_param",
    "script_text",
]
