"""Onboard software for ArduPilot that the exported missions rely on, shipped as package data.

`wsn_wakeup.lua` is the Lua script (ArduPilot scripting, Lua 5.3, `SCR_ENABLE 1`) that acts on
UAV 1's wake-up commands: each MAV_CMD_DO_SEND_SCRIPT_MESSAGE (param1 = sensor id, param2 =
window length s, param3 = planned window start s from mission start; `mission.export.items`)
holds a relay or servo output on for the window and reports it (STATUSTEXT `WSN wake sensor 3
for 51 s (plan 12 s)`, NAMED_VALUE_FLOAT `WSN_WAKE`, DataFlash `WSNW`). `gcs export` writes it
to `DIR/scripts/`, which goes to the vehicle's `scripts/` folder.

It lives in the `mission` package, beside the exporter that writes the commands it parses, so
the two sides of the param layout ship (and are tested) together, and `pip install` puts it
where `importlib.resources` finds it with no path to configure.

`SCRIPT_PARAMS` are the parameters the script declares (`param:add_table` with the prefix
`WSN_`), with the script's defaults; the tests hold the two lists equal. They exist on a vehicle
only once the script has run, i.e. after a boot with SCR_ENABLE 1 and the script in `scripts/`.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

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
)


def script_text() -> str:
    """The Lua source of `wsn_wakeup.lua`, as installed with the package."""
    return resources.files(__name__).joinpath(SCRIPT_NAME).read_text(encoding="utf-8")


def is_script_param(name: str) -> bool:
    """True for a parameter the script declares (so it exists only while the script runs)."""
    return name.upper().startswith(SCRIPT_PARAM_PREFIX)


__all__ = ["SCRIPT_NAME", "SCRIPT_PARAMS", "SCRIPT_PARAM_PREFIX", "ScriptParam", "is_script_param", "script_text"]
