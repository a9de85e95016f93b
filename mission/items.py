"""Typed MAVLink mission items, and the one place that converts them to and from the wire format.

Latitude and longitude are kept as MAVLink's integers (degrees x 1e7), the wire truth, so a
mission read back from a vehicle or a file compares exactly. Conversion from degrees rounds,
never truncates.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAV_FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL  # 0: home item, altitude AMSL
MAV_FRAME_MISSION = mavlink.MAV_FRAME_MISSION  # 2: commands without a position
MAV_FRAME_GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT  # 3
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6 (legacy wire frame)

MAV_CMD_NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT  # 16
MAV_CMD_NAV_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME  # 19
MAV_CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND  # 21
MAV_CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF  # 22
MAV_CMD_DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED  # 178
MAV_CMD_DO_SET_RELAY = mavlink.MAV_CMD_DO_SET_RELAY  # 181
MAV_CMD_DO_SEND_SCRIPT_MESSAGE = 217  # ArduPilot: payload/script message (not in every dialect version)
MAV_CMD_NAV_SCRIPT_TIME = 42702  # ArduPilot: hand the vehicle to a Lua script for a time (no position)

MISSION_TYPE_MISSION = mavlink.MAV_MISSION_TYPE_MISSION

#: Commands whose x, y, z are a position (everything else carries parameters only).
NAV_COMMANDS = frozenset(
    {MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF}
)


def deg_to_e7(deg: float) -> int:
    """Degrees to MAVLink's 1e-7 degree integer, rounded half away from zero (not truncated)."""
    scaled = deg * 1e7
    return int(scaled + 0.5) if scaled >= 0 else -int(-scaled + 0.5)


@dataclass(frozen=True, kw_only=True)
class MissionItem:
    """One mission item as MISSION_ITEM_INT carries it. `x`, `y` are lat/lon in degrees x 1e7 for
    positional frames; `z` is altitude in metres (relative to home in GLOBAL_RELATIVE_ALT)."""

    seq: int
    command: int
    frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS

    def with_seq(self, seq: int) -> MissionItem:
        return replace(self, seq=seq)

    def to_mavlink(self, target_system: int, target_component: int) -> mavlink.MAVLink_mission_item_int_message:
        """This item as pymavlink's MISSION_ITEM_INT, addressed to the given target."""
        return mavlink.MAVLink_mission_item_int_message(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            float(self.param1),
            float(self.param2),
            float(self.param3),
            float(self.param4),
            int(self.x),
            int(self.y),
            float(self.z),
            self.mission_type,
        )

    @classmethod
    def from_mavlink(cls, msg: Any) -> MissionItem:
        """From a MISSION_ITEM_INT, or a legacy MISSION_ITEM (float degrees, rounded to 1e-7)."""
        if msg.get_type() == "MISSION_ITEM":
            x, y = deg_to_e7(msg.x), deg_to_e7(msg.y)
        else:
            x, y = int(msg.x), int(msg.y)
        return cls(
            seq=int(msg.seq),
            command=int(msg.command),
            frame=int(msg.frame),
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x=x,
            y=y,
            z=float(msg.z),
            current=int(msg.current),
            autocontinue=int(msg.autocontinue),
            mission_type=int(getattr(msg, "mission_type", MISSION_TYPE_MISSION)),
        )


FIELDS_COMPARED = ("command", "frame", "param1", "param2", "param3", "param4", "x", "y", "z", "autocontinue")


def first_difference(
    a: list[MissionItem], b: list[MissionItem], *, float_tol: float = 0.0, compare_home: bool = True
) -> str | None:
    """None when the missions are equal, else a sentence naming the first differing item and field.

    float_tol allows float32 rounding of the wire format (params and z are float32 on the wire).
    compare_home=False leaves out seq 0's position: ArduPilot answers a download with its own
    home there (the vehicle's, set at arming), whatever the upload carried."""
    if len(a) != len(b):
        return f"item count differs: {len(a)} sent, {len(b)} read back"
    for ia, ib in zip(a, b):
        names = FIELDS_COMPARED if compare_home or ia.seq != 0 else ("command",)
        for name in names:
            va, vb = getattr(ia, name), getattr(ib, name)
            if isinstance(va, float) or isinstance(vb, float):
                both_nan = va != va and vb != vb  # NaN ("keep current value") survives the wire as NaN
                if va != vb and not both_nan and not abs(va - vb) <= float_tol * max(1.0, abs(va)):
                    return f"item {ia.seq}: {name} {va!r} sent, {vb!r} read back"
            elif va != vb:
                return f"item {ia.seq}: {name} {va!r} sent, {vb!r} read back"
    return None
