"""Does a mission read back from a vehicle mean what was sent? Per command, what its fields
mean, and what autopilots change in them without changing the flight.

A vehicle does not store MISSION_ITEM_INT as it arrives: it keeps what it flies and answers a
download from that, so a readback is never byte-identical on a real autopilot. `differences`
compares what a mission means instead:

- a position (commands with one): latitude and longitude to the wire's 1e-7 degree, altitude to
  the centimetre, the frame by the altitude reference it gives (above home, above sea level,
  above terrain; the `_INT` frames are the same references);
- the parameters the command defines (common.xml), each by its meaning; parameters it leaves
  "Empty" or "Reserved", the frame and x, y, z of a command without a position, and `current`
  are not compared;
- autocontinue, and the command itself;
- item 0 by its command alone unless `compare_home`: ArduPilot answers with its own home there.

What a vehicle may change without changing the flight, measured on ArduCopter SITL 4.7.0-dev
(`ardupilot_readback` does the same to a mission, for the mock vehicle) and read from PX4's
mission code:

| command | ArduPilot reads back | PX4 reads back |
| --- | --- | --- |
| without a position (DO_*, NAV_SCRIPT_TIME) | frame 0 (GLOBAL) for 2 (MISSION), x, y, z as 0 | frame 2, all kept |
| with a position | frame 3 for 6, 0 for 5 and 2; altitude truncated to whole cm | frame 6 for 3, 5 for 0 |
| NAV_WAYPOINT | hold time whole seconds; radii and yaw 0 (not stored) | pass radius 0; yaw in [0, 360) |
| NAV_TAKEOFF | pitch whole degrees; flags, yaw 0 | pitch 0; yaw in [0, 360) |
| NAV_LOITER_TIME | hold time whole seconds; param3 only its sign, +-1 (0 reads 1); param4 0 or 1 | kept |
| NAV_LAND | abort altitude whole metres; land mode 0; param4 only its sign, +-1 (0 and NaN read 1) | abort altitude 0; yaw in [0, 360) |
| DO_CHANGE_SPEED | speed type whole number; param4 0 | kept |
| DO_SET_RELAY | instance and setting whole numbers | (not supported) |
| DO_SEND_SCRIPT_MESSAGE | id whole number (uint16) | (not supported) |
| any | autocontinue 1; item 0 its own home (0, 0, 0 before GPS lock) | (no home item) |

Accepted as the same: those encodings of "nothing asked" (a yaw of NaN read back 0, a loiter
radius 0 read back 1, a landing yaw 0 or NaN read back 1), a yaw modulo 360, the frames and
the centimetre above. Everything else that differs is reported, with the item, the command
and the field: a moved position, another speed, a hold time cut to whole seconds, a sensor id
truncated, a yaw or an acceptance radius the vehicle dropped. A command not in the table is
compared field by field.

Pure: no I/O. Values are compared as the wire carries them (float32).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_SCRIPT_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MissionItem,
    deg_to_e7,
)

#: ArduPilot keeps altitudes as whole centimetres (int32, truncated).
ALT_RESOLUTION_M = 0.01
#: Angles compare to this (PX4 stores yaw in radians, wrapped).
ANGLE_TOLERANCE_DEG = 1e-3

#: The altitude reference of each positional frame: the _INT frames are the same references.
_FRAME_REFERENCE = {
    mavlink.MAV_FRAME_GLOBAL: "above sea level",
    mavlink.MAV_FRAME_GLOBAL_INT: "above sea level",
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: "above home",
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "above home",
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT: "above terrain",
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: "above terrain",
}
#: ArduPilot reads a positional frame back as the non-_INT frame of its reference; MISSION on a
#: position it takes as above sea level.
_ARDUPILOT_FRAME = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_MISSION: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}


def _f32(value: float) -> float:
    try:
        return float(struct.unpack("<f", struct.pack("<f", value))[0])
    except (OverflowError, struct.error):
        return math.copysign(math.inf, value)


# --- how ArduPilot stores a parameter ---------------------------------------------------------


def _kept(v: float) -> float:
    return _f32(v)


def _dropped(v: float) -> float:
    return 0.0


def _unsigned(bits: int) -> Callable[[float], float]:
    top = float(2**bits - 1)

    def store(v: float) -> float:  # C's float -> unsigned conversion truncates toward zero
        v = _f32(v)
        return 0.0 if math.isnan(v) else min(top, max(0.0, float(math.trunc(v)) if math.isfinite(v) else v))

    return store


def _sign(v: float) -> float:
    return -1.0 if v < 0 else 1.0  # NaN compares false: +1


def _flag(v: float) -> float:
    return 1.0 if v > 0 else 0.0


# --- when two values mean the same ------------------------------------------------------------


def _same(sent: float, back: float) -> bool:
    sent, back = _f32(sent), _f32(back)
    return sent == back or (math.isnan(sent) and math.isnan(back))


def _same_yaw(sent: float, back: float) -> bool:
    """NaN asks for no yaw: ArduPilot, which stores none, reads back 0; PX4 wraps to [0, 360)."""
    if math.isnan(sent):
        return math.isnan(back) or back == 0.0
    if not (math.isfinite(sent) and math.isfinite(back)):
        return _same(sent, back)
    return abs((_f32(sent) - back + 180.0) % 360.0 - 180.0) <= ANGLE_TOLERANCE_DEG


def _same_loiter_radius(sent: float, back: float) -> bool:
    """ArduPilot keeps only the turn direction: no radius (0) reads back as clockwise, 1."""
    return _same(sent, back) or (sent == 0.0 and back == 1.0)


def _same_land_yaw(sent: float, back: float) -> bool:
    """ArduPilot keeps only a direction sign: no yaw (0 or NaN) reads back as 1."""
    return _same_yaw(sent, back) or ((sent == 0.0 or math.isnan(sent)) and back == 1.0)


@dataclass(frozen=True, kw_only=True)
class Param:
    """One parameter a command defines: its name in messages, how ArduPilot stores it, and
    when a value read back means what was sent."""

    name: str
    ardupilot: Callable[[float], float] = _kept
    same: Callable[[float, float], bool] = _same


@dataclass(frozen=True, kw_only=True)
class Command:
    """What a command's fields mean: the parameters compared (1..4; the others are Empty or
    Reserved) and whether x, y, z are a position."""

    name: str
    positional: bool
    params: dict[int, Param]


_WHOLE_SECONDS = _unsigned(16)

COMMANDS: dict[int, Command] = {
    MAV_CMD_NAV_WAYPOINT: Command(
        name="NAV_WAYPOINT",
        positional=True,
        params={
            1: Param(name="hold time", ardupilot=_WHOLE_SECONDS),
            2: Param(name="acceptance radius", ardupilot=_dropped),
            3: Param(name="pass radius", ardupilot=_dropped),
            4: Param(name="yaw", ardupilot=_dropped, same=_same_yaw),
        },
    ),
    MAV_CMD_NAV_TAKEOFF: Command(
        name="NAV_TAKEOFF",
        positional=True,
        params={
            1: Param(name="pitch", ardupilot=_unsigned(16)),
            3: Param(name="flags", ardupilot=_dropped),
            4: Param(name="yaw", ardupilot=_dropped, same=_same_yaw),
        },
    ),
    MAV_CMD_NAV_LOITER_TIME: Command(
        name="NAV_LOITER_TIME",
        positional=True,
        params={
            1: Param(name="hold time", ardupilot=_WHOLE_SECONDS),
            3: Param(name="radius", ardupilot=_sign, same=_same_loiter_radius),
            4: Param(name="exit xtrack", ardupilot=_flag),
        },
    ),
    MAV_CMD_NAV_LAND: Command(
        name="NAV_LAND",
        positional=True,
        params={
            1: Param(name="abort altitude", ardupilot=_unsigned(16)),
            2: Param(name="precision land mode", ardupilot=_dropped),
            4: Param(name="yaw", ardupilot=_sign, same=_same_land_yaw),
        },
    ),
    MAV_CMD_DO_CHANGE_SPEED: Command(
        name="DO_CHANGE_SPEED",
        positional=False,
        params={1: Param(name="speed type", ardupilot=_unsigned(8)), 2: Param(name="speed"), 3: Param(name="throttle")},
    ),
    MAV_CMD_DO_SET_RELAY: Command(
        name="DO_SET_RELAY",
        positional=False,
        params={1: Param(name="relay instance", ardupilot=_unsigned(8)), 2: Param(name="setting", ardupilot=_unsigned(8))},
    ),
    MAV_CMD_NAV_SCRIPT_TIME: Command(
        name="NAV_SCRIPT_TIME",
        positional=False,
        params={
            # AP_Mission keeps the command and the timeout as uint8 (a timeout of 280 s reads back 24).
            1: Param(name="script command", ardupilot=_unsigned(8)),
            2: Param(name="timeout", ardupilot=_unsigned(8)),
            3: Param(name="arg1"),
            4: Param(name="arg2"),
        },
    ),
    MAV_CMD_DO_SEND_SCRIPT_MESSAGE: Command(
        name="DO_SEND_SCRIPT_MESSAGE",
        positional=False,
        params={
            # This project's wake-up (mission.export.items): sensor, window length, window start.
            1: Param(name="sensor id", ardupilot=_unsigned(16)),
            2: Param(name="window length"),
            3: Param(name="window start"),
            4: Param(name="script value"),
        },
    ),
}


def command_name(command: int) -> str:
    known = COMMANDS.get(command)
    if known is not None:
        return known.name
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


def _frame_name(frame: int) -> str:
    entry = mavlink.enums["MAV_FRAME"].get(frame)
    return f"{entry.name.removeprefix('MAV_FRAME_')} ({frame})" if entry is not None else f"frame {frame}"


def _num(v: float) -> str:
    return f"{v:.7g}"


def _position_differences(sent: MissionItem, back: MissionItem) -> list[tuple[str, str, str]]:
    out = []
    ref_sent, ref_back = _FRAME_REFERENCE.get(sent.frame), _FRAME_REFERENCE.get(back.frame)
    if sent.frame != back.frame and (ref_sent is None or ref_sent != ref_back):
        out.append(("frame", _frame_name(sent.frame), _frame_name(back.frame)))
    if sent.x != back.x:
        out.append(("latitude", f"{sent.x / 1e7:.7f}", f"{back.x / 1e7:.7f}"))
    if sent.y != back.y:
        out.append(("longitude", f"{sent.y / 1e7:.7f}", f"{back.y / 1e7:.7f}"))
    z_sent = _f32(sent.z)
    if not (abs(z_sent - back.z) <= ALT_RESOLUTION_M * (1 + 1e-4) + 1e-6 * abs(z_sent) or (math.isnan(z_sent) and math.isnan(back.z))):
        out.append(("altitude", f"{_num(sent.z)} m", f"{_num(back.z)} m"))
    return out


def _field_by_field(sent: MissionItem, back: MissionItem) -> list[tuple[str, str, str]]:
    out = []
    if sent.frame != back.frame:
        out.append(("frame", _frame_name(sent.frame), _frame_name(back.frame)))
    for i in range(1, 5):
        a, b = getattr(sent, f"param{i}"), getattr(back, f"param{i}")
        if not _same(a, b):
            out.append((f"param{i}", _num(a), _num(b)))
    for name in ("x", "y"):
        if getattr(sent, name) != getattr(back, name):
            out.append((name, str(getattr(sent, name)), str(getattr(back, name))))
    if not _same(sent.z, back.z):
        out.append(("z", _num(sent.z), _num(back.z)))
    return out


def item_differences(sent: MissionItem, back: MissionItem, *, compare_home: bool = False) -> list[str]:
    """What `back` (read from a vehicle) changes in the meaning of `sent`, one sentence per field:
    `item 5 (NAV_LOITER_TIME): hold time (param1) 4.5 sent, 4 read back`."""
    where = f"item {sent.seq} ({command_name(sent.command)})"
    if sent.command != back.command:
        return [f"item {sent.seq}: command {command_name(sent.command)} ({sent.command}) sent, {command_name(back.command)} ({back.command}) read back"]
    if sent.seq == 0:
        if not compare_home:
            return []
        found = _position_differences(sent, back)
    else:
        spec = COMMANDS.get(sent.command)
        if spec is None:
            found = _field_by_field(sent, back)
        else:
            found = _position_differences(sent, back) if spec.positional else []
            for index, param in spec.params.items():
                a, b = getattr(sent, f"param{index}"), getattr(back, f"param{index}")
                if not param.same(a, b):
                    found.append((f"{param.name} (param{index})", _num(a), _num(b)))
        if sent.autocontinue != back.autocontinue:
            found.append(("autocontinue", str(sent.autocontinue), str(back.autocontinue)))
    return [f"{where}: {field} {a} sent, {b} read back" for field, a, b in found]


def differences(sent: Sequence[MissionItem], read_back: Sequence[MissionItem], *, compare_home: bool = False) -> list[str]:
    """Every difference in meaning between a mission sent and the one a vehicle read back, in
    item order (empty: the vehicle holds the mission sent). See the module docstring for what
    counts; `compare_home` compares item 0's position too."""
    if len(sent) != len(read_back):
        return [f"item count differs: {len(sent)} sent, {len(read_back)} read back"]
    out: list[str] = []
    for a, b in zip(sent, read_back):
        out.extend(item_differences(a, b, compare_home=compare_home))
    return out


# --- what ArduPilot keeps ---------------------------------------------------------------------


def _ardupilot_alt(z: float) -> float:
    cm = _f32(_f32(z) * 100.0)
    if not math.isfinite(cm):
        return cm
    return _f32(float(math.trunc(cm)) * _f32(0.01))


def ardupilot_item(item: MissionItem) -> MissionItem:
    """The item as ArduCopter answers a download of it (the table in the module docstring).
    A command not in COMMANDS is returned as it is."""
    spec = COMMANDS.get(item.command)
    if spec is None:
        return item
    params = {f"param{i}": (spec.params[i].ardupilot(getattr(item, f"param{i}")) if i in spec.params else 0.0) for i in range(1, 5)}
    if spec.positional:
        where = {"frame": _ARDUPILOT_FRAME.get(item.frame, item.frame), "z": _ardupilot_alt(item.z)}
    else:
        where = {"frame": MAV_FRAME_GLOBAL, "x": 0, "y": 0, "z": 0.0}
    return replace(item, autocontinue=1, **params, **where)


def ardupilot_readback(items: Sequence[MissionItem], *, home: tuple[float, float, float]) -> tuple[MissionItem, ...]:
    """A mission as ArduCopter keeps it and reads it back: item 0 its own `home` (lat_deg,
    lon_deg, alt_m AMSL) whatever was sent, every other item through `ardupilot_item`."""
    out = [ardupilot_item(item) for item in items]
    if out:
        lat, lon, alt = home
        out[0] = MissionItem(
            seq=out[0].seq,
            command=MAV_CMD_NAV_WAYPOINT,
            frame=MAV_FRAME_GLOBAL,
            x=deg_to_e7(lat),
            y=deg_to_e7(lon),
            z=_ardupilot_alt(alt),
            mission_type=out[0].mission_type,
        )
    return tuple(out)
