"""The mock vehicle's parameters, answered like ArduPilot's GCS_Param (no sockets: `handle` takes a
decoded message and returns the replies), and the values its flight takes from them.

Protocol (mavlink.io parameter protocol, as ArduPilot implements it):

- PARAM_REQUEST_LIST: every parameter as PARAM_VALUE with param_count and param_index (index =
  position in name order; ArduPilot uses its own table order, a GCS must not care).
- PARAM_REQUEST_READ: by param_index, or by name when param_index is -1. An unknown name or index
  gets no answer (ArduPilot's behaviour), so a GCS times out on it.
- PARAM_SET: stored, then PARAM_VALUE with the stored value to every GCS (ArduPilot broadcasts
  it; the GCS that set it takes it as the confirmation). Values go on the wire as floats, cast
  (ArduPilot's MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), with the parameter's own type.
  An unknown name, NaN or infinity is ignored without an answer (as ArduPilot). Rejected, with a
  STATUSTEXT `Param denied: ...` and a PARAM_VALUE carrying the kept value (ArduPilot's
  answer to a read-only parameter), are: a read-only parameter; a param_type other than the
  parameter's own or REAL32 (MAVProxy's `param load` sends every value as REAL32, QGroundControl
  sends the parameter's type; anything else is a GCS bug); a non-whole value for an integer
  parameter or one outside its type; and, for the parameters this project sets, a value outside
  the documented range (stricter than ArduPilot, which clamps at use: a GCS should hear about it).
- Script parameters (the WSN_* of `mission/ardupilot/wsn_wakeup.lua`) exist once a running script
  declares them (`add_table`, `add_param`: the `param` binding of sitl_mock.scripting), so only
  after a boot with SCR_ENABLE 1 and the script in the vehicle's scripts folder, as on ArduPilot:
  until then they are unknown (no answer, not listed), and every boot forgets them until a script
  declares them again. They are floats with no range, at the value saved for them (every
  PARAM_SET, and `initial`) or else the script's default. SCR_ENABLE itself takes effect at the
  next boot (`ParamStore.reboot`, on MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN). Values survive a reboot
  (ArduPilot saves every PARAM_SET).

Flight (`ParamLegModel`, `configure_flight`): once the GCS has set them, WPNAV_ACCEL is the
flight's acceleration (the leg model's and the braking's), WPNAV_JERK the jerk of a leg model
that has one (sitl_mock.arducopter), ANGLE_MAX caps every commanded speed at
the lean-limited top speed of `mission.export.params.top_speed_mps` (10.3 m/s at the stock 30
degrees), and WPNAV_SPEED is FlightParams.default_speed_mps (which FlightModel reads only when it
is built: a WPNAV_SPEED set later reaches the flown speed once sitl_mock.flight re-reads it when a
mission starts, as ArduCopter resets to WPNAV_SPEED on entering AUTO; `--wpnav-speed-mps` at
start-up is flown). The cap is the lean, not WPNAV_SPEED: ArduCopter flies DO_CHANGE_SPEED above
WPNAV_SPEED (SITL at a 45 degree lean: 15.2 m/s with WPNAV_SPEED at its stock 10 m/s). Before any
PARAM_SET nothing changes, so a vehicle nobody configures flies as it did.

Fence (`fence_params`): FENCE_ENABLE, FENCE_TYPE, FENCE_ACTION, FENCE_MARGIN, FENCE_ALT_MAX and
FENCE_RADIUS at ArduCopter's defaults (0, 7, 1, 2 m, 100 m, 300 m) configure the vehicle's
geofence (sitl_mock.fence) from boot and at every PARAM_SET.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, is_dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.export.params import top_speed_mps
from sitl_mock.fence import FenceParams
from sitl_mock.flight import AlongTrack, FlightModel, FlightParams, LegAhead, LegModel

Message = Any

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32

#: Value range of each integer MAV_PARAM_TYPE.
_INT_RANGES = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-(2**31), 2**31 - 1)}

#: The PARAM_* messages a vehicle answers.
PARAM_MESSAGE_TYPES = frozenset({"PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST"})


@dataclass(frozen=True, kw_only=True)
class ParamSpec:
    """One parameter: ArduCopter's name, type, stock default and (where checked) range."""

    name: str
    param_type: int
    default: float
    minimum: float | None = None
    maximum: float | None = None
    read_only: bool = False


#: A small ArduCopter table: what the project sets (ranged), what a GCS commonly reads, and one
#: read-only parameter. Defaults and ranges from AC_WPNav.cpp, AC_AttitudeControl.cpp, Copter's
#: Parameters.cpp, AC_Fence.cpp (FENCE_*: the types are AC_Fence's AP_Int8 / AP_Float; the
#: ranges of FENCE_ACTION and FENCE_TYPE are Copter's documented values and bits).
ARDUCOPTER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(name="ANGLE_MAX", param_type=INT16, default=3000, minimum=1000, maximum=8000),
    ParamSpec(name="FENCE_ACTION", param_type=INT8, default=1, minimum=0, maximum=5),
    ParamSpec(name="FENCE_ALT_MAX", param_type=REAL32, default=100.0, minimum=10.0, maximum=1000.0),
    ParamSpec(name="FENCE_ENABLE", param_type=INT8, default=0, minimum=0, maximum=1),
    ParamSpec(name="FENCE_MARGIN", param_type=REAL32, default=2.0, minimum=1.0, maximum=10.0),
    ParamSpec(name="FENCE_RADIUS", param_type=REAL32, default=300.0, minimum=30.0, maximum=10000.0),
    ParamSpec(name="FENCE_TYPE", param_type=INT8, default=7, minimum=0, maximum=15),
    ParamSpec(name="FORMAT_VERSION", param_type=INT16, default=120, read_only=True),
    ParamSpec(name="LAND_SPEED", param_type=INT16, default=50, minimum=30, maximum=200),
    ParamSpec(name="SCR_ENABLE", param_type=INT8, default=0, minimum=0, maximum=1),
    ParamSpec(name="SYSID_MYGCS", param_type=INT16, default=255),
    ParamSpec(name="WPNAV_ACCEL", param_type=REAL32, default=250.0, minimum=50.0, maximum=500.0),
    ParamSpec(name="WPNAV_JERK", param_type=REAL32, default=1.0, minimum=1.0, maximum=20.0),
    ParamSpec(name="WPNAV_RADIUS", param_type=REAL32, default=200.0, minimum=5.0, maximum=1000.0),
    ParamSpec(name="WPNAV_SPEED", param_type=REAL32, default=1000.0, minimum=10.0, maximum=2000.0),
    ParamSpec(name="WPNAV_SPEED_DN", param_type=REAL32, default=150.0, minimum=10.0, maximum=500.0),
    ParamSpec(name="WPNAV_SPEED_UP", param_type=REAL32, default=250.0, minimum=10.0, maximum=1000.0),
)

#: AP_MAX_NAME_SIZE: the longest parameter name.
PARAM_NAME_LEN = 16


@dataclass(kw_only=True)
class ScriptTable:
    """A table of script parameters (`param:add_table`): what was declared, by 1-based index."""

    prefix: str
    size: int
    params: dict[int, ParamSpec]


def float32(value: float) -> float:
    """`value` as the float32 the wire carries."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def _name(raw: Any) -> str:
    """param_id as text: pymavlink gives str (NULs stripped) or bytes."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


class ParamStore:
    """Parameters of one vehicle. `sysid`/`compid` select the messages addressed to it; `initial`
    overrides defaults without counting as set by a GCS (the flight ignores those): a vehicle
    that booted with SCR_ENABLE 1, say. A name `specs` does not have is a value saved for a
    script parameter, taken when a script declares it. `scripting` is SCR_ENABLE at the last boot."""

    def __init__(
        self,
        *,
        sysid: int,
        compid: int,
        specs: Sequence[ParamSpec] = ARDUCOPTER_PARAMS,
        initial: dict[str, float] | None = None,
    ) -> None:
        self.sysid = sysid
        self.compid = compid
        self._firmware = {s.name: s for s in sorted(specs, key=lambda s: s.name)}
        self.values = {s.name: self._stored(s, s.default) for s in self._firmware.values()}
        self._saved: dict[str, float] = {}  # script parameters' values, kept across boots
        for name, value in (initial or {}).items():
            if name in self._firmware:
                self.values[name] = self._stored(self._firmware[name], value)
            else:
                self._saved[name] = float32(value)
        self.reboot()
        self.set_by_gcs: set[str] = set()
        self.on_change: Callable[[str, float], None] | None = None
        self.rejected = 0

    def reboot(self) -> None:
        """What a boot does to the table: scripts will run if SCR_ENABLE is 1, and no script
        has declared anything yet."""
        self.scripting = self.values.get("SCR_ENABLE", 0.0) >= 1.0
        for name in set(self.values) - set(self._firmware):
            del self.values[name]
        self.tables: dict[int, ScriptTable] = {}
        self._index()

    def _index(self) -> None:
        self.specs = {**self._firmware}
        for table in self.tables.values():
            self.specs.update((spec.name, spec) for spec in table.params.values())
        self.specs = dict(sorted(self.specs.items()))
        self.names = tuple(self.specs)

    # --- what scripts declare (sitl_mock.scripting's `param` binding) ---------------------

    def add_table(self, key: int, prefix: str, n: int) -> bool:
        """`param:add_table`: False when the key is held with another prefix, or the prefix by
        another key (the key is the table's identity in storage)."""
        held = self.tables.get(key)
        if held is not None:
            if held.prefix != prefix:
                return False
            held.size = max(held.size, n)
            return True
        if any(t.prefix == prefix for t in self.tables.values()):
            return False
        self.tables[key] = ScriptTable(prefix=prefix, size=n, params={})
        return True

    def add_param(self, key: int, index: int, name: str, default: float) -> bool:
        """`param:add_param`: the parameter prefix + name exists from now on, at its saved value
        or else `default`. False without the table, with index outside it or holding another
        name, or a name the firmware has; ValueError for a name longer than PARAM_NAME_LEN."""
        table = self.tables.get(key)
        if table is None or not 1 <= index <= table.size:
            return False
        full = table.prefix + name
        if len(full) > PARAM_NAME_LEN:
            raise ValueError(f"parameter name too long: {full}")
        held = table.params.get(index)
        elsewhere = any(p.name == full for k, t in self.tables.items() for i, p in t.params.items() if (k, i) != (key, index))
        if full in self._firmware or elsewhere or (held is not None and held.name != full):
            return False
        table.params[index] = ParamSpec(name=full, param_type=REAL32, default=float32(default))
        self.values[full] = self._saved.get(full, float32(default))
        self._index()
        return True

    def get(self, name: str) -> float | None:
        """`param:get`: the value of a parameter that exists now, else None."""
        return self.values.get(name) if name in self.specs else None

    # --- values ---------------------------------------------------------------------------

    @staticmethod
    def _stored(spec: ParamSpec, value: float) -> float:
        return float32(value) if spec.param_type == REAL32 else float(int(value))

    def check(self, name: str, value: float, param_type: int) -> str | None:
        """Why setting `name` to `value` (sent as `param_type`) is refused, or None."""
        spec = self.specs[name]
        if spec.read_only:
            return f"{name} is read-only"
        if param_type not in (spec.param_type, REAL32):
            return f"{name} is type {spec.param_type}, sent as type {param_type}"
        if spec.param_type in _INT_RANGES:
            lo, hi = _INT_RANGES[spec.param_type]
            if value != round(value) or not lo <= value <= hi:
                return f"{name} takes whole numbers in {lo}..{hi}, got {value:g}"
        if spec.minimum is not None and spec.maximum is not None and not spec.minimum <= value <= spec.maximum:
            return f"{name} {value:g} not in {spec.minimum:g}..{spec.maximum:g}"
        return None

    def set(self, name: str, value: float, param_type: int = REAL32) -> str | None:
        """Set a parameter as a GCS would; the refusal reason, or None when stored."""
        why = self.check(name, value, param_type)
        if why is not None:
            self.rejected += 1
            return why
        self.values[name] = self._stored(self.specs[name], value)
        if name not in self._firmware:
            self._saved[name] = self.values[name]
        self.set_by_gcs.add(name)
        if self.on_change is not None:
            self.on_change(name, self.values[name])
        return None

    def _set_value(self, name: str) -> float | None:
        return self.values[name] if name in self.set_by_gcs else None

    @property
    def default_speed_mps(self) -> float | None:
        """WPNAV_SPEED in m/s once a GCS set it."""
        v = self._set_value("WPNAV_SPEED")
        return None if v is None else v / 100.0

    @property
    def accel_mps2(self) -> float | None:
        """WPNAV_ACCEL in m/s^2 once a GCS set it."""
        v = self._set_value("WPNAV_ACCEL")
        return None if v is None else v / 100.0

    @property
    def jerk_mps3(self) -> float | None:
        """WPNAV_JERK in m/s^3 once a GCS set it."""
        return self._set_value("WPNAV_JERK")

    @property
    def speed_cap_mps(self) -> float | None:
        """The lean-limited top speed of ANGLE_MAX once a GCS set it."""
        v = self._set_value("ANGLE_MAX")
        return None if v is None else top_speed_mps(v / 100.0)

    # --- messages -------------------------------------------------------------------------

    def value_message(self, name: str, *, echo: bool = False) -> Message:
        """PARAM_VALUE of `name`; `echo`: the answer to a PARAM_SET, in the parameter's own type,
        except for those ArduCopter echoes as REAL32 (REAL32_ECHO, measured on 4.7 SITL)."""
        spec = self.specs[name]
        return mavlink.MAVLink_param_value_message(
            param_id=name.encode("ascii"),
            param_value=float(self.values[name]),
            param_type=mavlink.MAV_PARAM_TYPE_REAL32 if echo and name in REAL32_ECHO else spec.param_type,
            param_count=len(self.names),
            param_index=self.names.index(name),
        )

    def _for_us(self, msg: Message) -> bool:
        return getattr(msg, "target_system", 0) in (0, self.sysid) and getattr(msg, "target_component", 0) in (0, self.compid)

    def handle(self, msg: Message) -> list[Message]:
        """Replies to a PARAM_* message addressed to us (others: [])."""
        kind = msg.get_type()
        if kind not in PARAM_MESSAGE_TYPES or not self._for_us(msg):
            return []
        if kind == "PARAM_REQUEST_LIST":
            return [self.value_message(n) for n in self.names]
        if kind == "PARAM_REQUEST_READ":
            index = int(msg.param_index)
            if index >= 0:
                return [self.value_message(self.names[index])] if index < len(self.names) else []
            name = _name(msg.param_id)
            return [self.value_message(name)] if name in self.names else []
        name = _name(msg.param_id)
        value = float(msg.param_value)
        if name not in self.names or not math.isfinite(value):
            return []
        why = self.set(name, value, int(msg.param_type))
        if why is None:
            return [self.value_message(name, echo=True)]
        text = f"Param denied: {why}"[:50]  # STATUSTEXT carries 50 characters
        return [mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, text.encode("ascii", "replace")), self.value_message(name, echo=True)]


#: Parameters whose PARAM_SET ArduCopter 4.7 SITL answers with a REAL32 PARAM_VALUE although
#: they read back as another type (SCR_ENABLE: INT8 on read, REAL32 in the echo); ANGLE_MAX,
#: WPNAV_* and the others keep their own type. A GCS that refuses the echo fails on a real vehicle.
REAL32_ECHO = frozenset({"SCR_ENABLE"})


# --- the flight -----------------------------------------------------------------------------


class ParamLegModel:
    """Wraps the flight's own leg model (whatever sitl_mock.flight chose): commanded speeds are
    capped at `store.speed_cap_mps`, and an inner dataclass model is given what the GCS set in
    the fields it has: WPNAV_ACCEL as `accel_mps2`, WPNAV_JERK as `jerk_mps3`, the ANGLE_MAX top
    speed as `speed_cap_mps` (sitl_mock.arducopter's model has all three). Pass-through while the
    GCS has set none of them."""

    def __init__(self, inner: LegModel, store: ParamStore) -> None:
        self.inner = inner
        self.store = store

    @property
    def stop_settle_s(self) -> float:
        return self.inner.stop_settle_s

    def reset(self) -> None:
        self.inner.reset()

    def _sync_accel(self) -> None:
        inner = self.inner
        if not is_dataclass(inner):
            return
        wanted = {"accel_mps2": self.store.accel_mps2, "jerk_mps3": self.store.jerk_mps3, "speed_cap_mps": self.store.speed_cap_mps}
        changes = {k: v for k, v in wanted.items() if v is not None and hasattr(inner, k) and getattr(inner, k) != v}
        if changes:
            self.inner = replace(inner, **changes)  # type: ignore[type-var]

    def advance(self, state: AlongTrack, path: Sequence[LegAhead], dt_s: float) -> AlongTrack:
        self._sync_accel()
        cap = self.store.speed_cap_mps
        if cap is not None and any(leg.speed_mps > cap for leg in path):
            path = [replace(leg, speed_mps=min(leg.speed_mps, cap)) for leg in path]
        return self.inner.advance(state, path, dt_s)


def configure_flight(flight: FlightModel, store: ParamStore) -> None:
    """Install the parameters' effect on `flight` (call once, and again after every change):
    the leg model is wrapped (once), and FlightParams carries WPNAV_SPEED (flown from the next
    mission start, as ArduCopter takes it on entering AUTO) and WPNAV_ACCEL."""
    if not isinstance(flight.leg_model, ParamLegModel):
        flight.leg_model = ParamLegModel(flight.leg_model, store)
    changes: dict[str, float] = {}
    if store.default_speed_mps is not None:
        changes["default_speed_mps"] = store.default_speed_mps
    if store.accel_mps2 is not None:
        changes["accel_mps2"] = store.accel_mps2
    if changes:
        flight.params = replace(flight.params, **changes)


def fence_params(store: ParamStore) -> FenceParams:
    """The FENCE_* values as sitl_mock.fence takes them. Unlike the flight's, they count from
    boot, set or not: they are ArduCopter's own, and FENCE_ENABLE's stock 0 leaves the fence off."""
    v = store.values
    d = FenceParams()
    return FenceParams(
        enable=v.get("FENCE_ENABLE", 0.0) >= 1.0,
        types=int(v.get("FENCE_TYPE", d.types)),
        action=int(v.get("FENCE_ACTION", d.action)),
        margin_m=float(v.get("FENCE_MARGIN", d.margin_m)),
        alt_max_m=float(v.get("FENCE_ALT_MAX", d.alt_max_m)),
        radius_m=float(v.get("FENCE_RADIUS", d.radius_m)),
    )


def initial_values(params: FlightParams, names: Iterable[str] = ("WPNAV_SPEED", "WPNAV_ACCEL")) -> dict[str, float]:
    """What the vehicle reports before any PARAM_SET: its flight options in ArduCopter's units
    (an unbounded or out-of-range acceleration leaves WPNAV_ACCEL at its stock 250)."""
    out: dict[str, float] = {}
    if "WPNAV_SPEED" in names and 10.0 <= params.default_speed_mps * 100.0 <= 2000.0:
        out["WPNAV_SPEED"] = params.default_speed_mps * 100.0
    if "WPNAV_ACCEL" in names and math.isfinite(params.accel_mps2) and 50.0 <= params.accel_mps2 * 100.0 <= 500.0:
        out["WPNAV_ACCEL"] = params.accel_mps2 * 100.0
    return out
