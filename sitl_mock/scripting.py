"""The mock's Lua scripting: ArduPilot's AP_Scripting on lupa, running the vehicle's scripts/.

`ScriptHost` loads every `*.lua` of a scripts folder (names in order; hidden files and others
skipped, as ArduPilot's loader does), each in its own sandbox (the base functions, `math`,
`string`, `table`, `utf8`, and the bindings below), and runs each
script as ArduPilot's scheduler does, on the vehicle's simulated clock: the chunk first, at once,
then whatever function it returns after the delay (ms) it returns with it, and so on. Returning
nothing ends a script quietly. An error, a result that is not (function, delay), or more than
`VM_STEPS` x `VM_STEPS_SHARE` Lua instructions in one run stops the script with ArduPilot's STATUSTEXT (severity 2):
`Lua: ./scripts/NAME.lua:LINE: MESSAGE`, `Lua: Error: ...` for a script that does not compile,
`Lua: ./scripts/NAME.lua exceeded time limit`; the last error is said again at severity 7 every
10 s, 10 times, as ArduPilot repeats it.

Bindings (what `mission/ardupilot/wsn_wakeup.lua` uses, with the argument checks of ArduPilot's
generated bindings: integers where they take one, in the binding's range):

- `millis()`, `micros()`: uint32_t of the simulated clock (`toint`, `tofloat`, arithmetic and
  comparisons modulo 2^32, as ArduPilot's boxed uint32_t); `uint32_t(n)`.
- `mission_receive()`: (time_ms, param1, param2, param3, param4) of the next
  DO_SEND_SCRIPT_MESSAGE the mission ran (`mission_command`), or nothing. As AP_Scripting: a
  queue of 5 (a command that finds it full is lost), filled only while SCR_ENABLE is 1, param1
  kept as a uint16 and the others as floats, time_ms when the command ran.
- `gcs:send_text(severity, text)`, `gcs:send_named_float(name, value)`.
- `relay:on/off/toggle/get/enabled(instance)` (0-15) and `SRV_Channels:set_output_pwm(function,
  pwm)`, `set_output_pwm_chan_timeout(chan, pwm, timeout_ms)`, `find_channel(function)`,
  `get_output_pwm(function)`: the outputs are kept here (`relays`, `servo_pwm`, `overrides`).
  The mock has no relay or servo hardware to configure: `enabled_relays` (default all) and
  `servo_functions` (SERVOn_FUNCTION -> zero-based channel, default none) stand for it.
- `param:add_table(key, prefix, n)`, `param:add_param(key, index, name, default)`,
  `param:get(name)`, `param:set(name, value)`, `param:set_and_save`: the vehicle's parameter
  table (`ScriptParams`, sitl_mock.params.ParamStore), so what a script declares is a parameter a
  GCS reads and sets.
- `logger:write(name, labels, format, ...)`: checked against the format as ArduPilot's logger.

Vehicle bindings (what `mission/ardupilot/wsn_timekeeper.lua` uses), answered by the
`ScriptVehicleState` the host is given (sitl_mock.commands.Autopilot). A host without one (a
script tested on its own) answers as a vehicle with nothing to do, so scripts idle: mode 0
(STABILIZE), MISSION_STOPPED, no commands, no location, speed and jumps refused.

- `arming:is_armed()`; `vehicle:get_mode()`: the ArduCopter mode number (AUTO 3, GUIDED 4, ...);
  `vehicle:set_desired_speed(speed_mps)`: the commanded horizontal speed, true only in AUTO
  (Copter's flight mode decides; only AUTO's waypoint navigation takes it).
- `mission:state()` with `mission.MISSION_STOPPED` 0, `MISSION_RUNNING` 1, `MISSION_COMPLETE` 2;
  `mission:num_commands()` (home, item 0, included); `mission:get_item(index)`: a copy of the
  stored item with the getters (and setters, on the copy) of mavlink_mission_item_int_t:
  `command()`, `param1()`..`param4()`, `x()`, `y()` (lat/lon, int32 1e-7 degrees), `z()`,
  `frame()`, `seq()`, `current()`, `autocontinue()`; nil out of range;
  `mission:get_current_nav_index()` (0 when there is none); `mission:set_current_cmd(index)`: as
  AP_Mission, a running mission goes on from that item (its DO items up to the next NAV item
  run, then that item starts), a stopped one will resume there; false out of range.
- `vehicle:nav_script_time()`: (id, cmd, arg1, arg2, arg3, arg4) of the NAV_SCRIPT_TIME being
  flown in AUTO, else nothing; `vehicle:nav_script_time_done(id)`: that one is over;
  `vehicle:set_target_posvel_NED(pos, vel)` (Vector3f, m and m/s north-east-down from the EKF
  origin) and `vehicle:set_target_posvelaccel_NED(pos, vel, accel, use_yaw, yaw_deg,
  use_yaw_rate, yaw_rate_degs, yaw_relative)` (the yaw arguments checked, not flown): the target
  of guided control, true only while a NAV_SCRIPT_TIME is flown (the mock's only guided control
  a script reaches).
- `ahrs:get_location()`: a Location, or nil; `ahrs:groundspeed_vector()`: Vector2f (x north,
  y east, m/s); `ahrs:get_origin()`: the EKF origin (a Location), or nil;
  `ahrs:get_relative_position_NED_origin()`: Vector3f (m north, east, down from it), or nil.
- `Location()`: `lat()`/`lat(v)`, `lng()`/`lng(v)` (int32 1e-7 degrees), `alt()`/`alt(v)` (cm),
  `relative_alt()`, `get_distance(loc)` (m, horizontal), `get_distance_NE(loc)` (Vector2f, m
  north and east from self to loc), `offset(north_m, east_m)`, `copy()`; with ArduPilot's
  Location arithmetic (LOCATION_SCALING_FACTOR, longitude scale at the mean latitude, longitude
  wrapped at 180 degrees), in doubles. `Vector2f()`: `x()`/`x(v)`, `y()`/`y(v)`, `length()`,
  `copy()`, `+`, `-`. `Vector3f()`: `x()`, `y()`, `z()` (and setters), `length()`, `xy()`,
  `is_zero()`, `dot(v)`, `scale(k)`, `copy()`, `+`, `-`.

Whatever reaches outside the scripts is a `ScriptCall` (what, when on the simulated clock,
arguments) that the vehicle takes with `take_calls()` and turns into MAVLink and flight-log lines
(sitl_mock.commands). Output calls say whether they changed the output, so a loop refreshing one
20 times a second is one line in a log.

Differences from a vehicle: Lua 5.3 with 64-bit integers and doubles (ArduPilot builds 32-bit
ones); no `io` or `require` (no files or modules of scripts/modules), only the bindings above; no
memory limit; Location, Vector2f and mission items are tables (methods only, as userdata), so
`type()` says 'table'; texts over STATUSTEXT's 50 characters are cut, not sent in chunks; a script is run again no sooner than 1 ms after the start of its run (a
delay of 0 would otherwise hold the simulated clock still); scripts start when the vehicle boots,
without the real one's delay.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from mission.errors import PlannerError
from mission.items import MissionItem

#: ArduPilot's SCR_VM_I_COUNT default: Lua instructions one run of a script may take.
VM_STEPS = 10_000
#: The share of it the mock gives a run. The same script counts fewer instructions here than on
#: ArduCopter: SITL stopped the time-keeper for overtime on a run this host counted at about
#: 9,000 (its tangents over 110 timed points at once), so a script near the limit must fail here
#: first.
VM_STEPS_SHARE = 0.75
#: AP_Scripting's queue of mission commands for the scripts.
MISSION_QUEUE = 5
#: The folder ArduPilot SITL loads scripts from, as its messages name them.
CHUNK_PREFIX = "./scripts/"
#: ArduPilot repeats the last script error this often, this many times.
ERROR_REPEAT_MS = 10_000
ERROR_REPEATS = 10
#: Relay instances (AP_RELAY_NUM_RELAYS) and servo channels (NUM_SERVO_CHANNELS).
RELAYS = 16
SERVO_CHANNELS = 32

SEV_CRITICAL = 2
SEV_DEBUG = 7

#: AP_Mission's states, as `mission:state()` returns them.
MISSION_STOPPED = 0
MISSION_RUNNING = 1
MISSION_COMPLETE = 2
#: ArduCopter's STABILIZE: what a host without a vehicle reports, a mode no script acts in.
MODE_STABILIZE = 0

# ScriptCall.what
SEND_TEXT = "send_text"  # (severity, text)
SEND_NAMED_FLOAT = "send_named_float"  # (name, value)
RELAY = "relay"  # (instance, 0 | 1)
SERVO_FUNCTION = "servo_function"  # (function, pwm): SRV_Channels:set_output_pwm
SERVO_CHANNEL = "servo_channel"  # (channel, pwm, timeout_ms): set_output_pwm_chan_timeout
LOG_WRITE = "log_write"  # (name, labels, format, *values): logger:write
SCRIPT_LOADED = "script_loaded"  # (name,)
SCRIPT_STOPPED = "script_stopped"  # (name, message): an error stopped it; message as said ("Lua: ...")


class ScriptParams(Protocol):
    """The parameter table the `param` binding reaches (sitl_mock.params.ParamStore)."""

    def add_table(self, key: int, prefix: str, n: int) -> bool: ...

    def add_param(self, key: int, index: int, name: str, default: float) -> bool: ...

    def get(self, name: str) -> float | None: ...

    def set(self, name: str, value: float) -> str | None: ...


class ScriptVehicleState(Protocol):
    """The vehicle the `vehicle`, `mission` and `ahrs` bindings reach (sitl_mock.commands.Autopilot).
    Called from a script's run, at the simulated time of that run."""

    def mode_number(self) -> int:
        """The flight mode's number (ArduCopter: STABILIZE 0, AUTO 3, GUIDED 4, ...)."""
        ...

    def is_armed(self) -> bool:
        """The motors are armed (`arming:is_armed()`)."""
        ...

    def mission_state(self) -> int:
        """MISSION_STOPPED, MISSION_RUNNING or MISSION_COMPLETE."""
        ...

    def mission_items(self) -> Sequence[MissionItem]:
        """The stored mission, item 0 (home) first."""
        ...

    def current_nav_index(self) -> int:
        """The NAV item being flown, or to be resumed; 0 when there is none."""
        ...

    def set_current_cmd(self, index: int) -> bool:
        """AP_Mission::set_current_cmd (see the module docstring); False when refused."""
        ...

    def location_e7(self) -> tuple[int, int, int] | None:
        """(lat, lon in 1e-7 degrees, altitude AMSL in cm) of the position estimate, or None."""
        ...

    def ground_velocity_ne_mps(self) -> tuple[float, float]:
        """Horizontal velocity over the ground (north, east), m/s."""
        ...

    def set_desired_speed(self, speed_mps: float) -> bool:
        """The commanded horizontal speed from now on; False when the mode does not take one."""
        ...

    def nav_script_time(self) -> tuple[int, int, float, float, int, int] | None:
        """(id, command, arg1, arg2, arg3, arg4) of the NAV_SCRIPT_TIME being flown, or None."""
        ...

    def nav_script_time_done(self, script_id: int) -> None:
        """The script is done with the NAV_SCRIPT_TIME of that id."""
        ...

    def set_target_ned(
        self, pos_ned_m: tuple[float, float, float], vel_ned_mps: tuple[float, float, float], accel_ned_mps2: tuple[float, float, float]
    ) -> bool:
        """A guided position, velocity and acceleration target (north, east, down from the EKF
        origin); False when the vehicle takes none now."""
        ...

    def origin_e7(self) -> tuple[int, int, int] | None:
        """The EKF origin as (lat, lon 1e-7 degrees, altitude AMSL cm), or None before it is set."""
        ...

    def position_ned_m(self) -> tuple[float, float, float] | None:
        """The position (m north, east, down) from the EKF origin, or None."""
        ...


@dataclass(frozen=True, kw_only=True)
class ScriptCall:
    """A binding's effect outside the scripts, at t_ms on the vehicle's clock."""

    t_ms: int
    what: str
    args: tuple[Any, ...]
    changed: bool = True  # outputs: False for a refresh that left the output as it was


BINDINGS_LUA = r"""
return function(io, state, vm_steps)
  local function check_int(x, lo, hi, what)
    local i = math.tointeger(x)
    if i == nil then error(what .. ': integer expected, got ' .. tostring(x), 3) end
    if (lo ~= nil and i < lo) or (hi ~= nil and i > hi) then error(what .. ': out of range: ' .. tostring(x), 3) end
    return i
  end
  local function check_number(x, what)
    if type(x) ~= 'number' then error(what .. ': number expected, got ' .. type(x), 3) end
    return x
  end
  local function check_string(x, what)
    if type(x) ~= 'string' and type(x) ~= 'number' then error(what .. ': string expected, got ' .. type(x), 3) end
    return tostring(x)
  end
  local function check_fail(name)
    if state.fail[name] then error(name .. ' failed (injected)', 3) end
  end

  local U32 = {}
  local function u32(v) return setmetatable({v = v % 4294967296}, U32) end
  local function u32_of(x)
    if getmetatable(x) == U32 then return x.v end
    local i = math.tointeger(x)
    if i == nil then error('uint32_t: integer expected, got ' .. tostring(x), 3) end
    return i
  end
  U32.__index = {toint = function(self) return self.v end, tofloat = function(self) return self.v + 0.0 end}
  U32.__add = function(a, b) return u32(u32_of(a) + u32_of(b)) end
  U32.__sub = function(a, b) return u32(u32_of(a) - u32_of(b)) end
  U32.__mul = function(a, b) return u32(u32_of(a) * u32_of(b)) end
  U32.__idiv = function(a, b) local d = u32_of(b) % 4294967296 if d == 0 then error('uint32_t: division by zero', 2) end return u32((u32_of(a) % 4294967296) // d) end
  U32.__div = U32.__idiv
  U32.__mod = function(a, b) local d = u32_of(b) % 4294967296 if d == 0 then error('uint32_t: division by zero', 2) end return u32((u32_of(a) % 4294967296) % d) end
  U32.__band = function(a, b) return u32(u32_of(a) & u32_of(b)) end
  U32.__bor = function(a, b) return u32(u32_of(a) | u32_of(b)) end
  U32.__bxor = function(a, b) return u32(u32_of(a) ~ u32_of(b)) end
  U32.__shl = function(a, b) return u32(u32_of(a) << u32_of(b)) end
  U32.__shr = function(a, b) return u32((u32_of(a) % 4294967296) >> u32_of(b)) end
  U32.__eq = function(a, b) return u32_of(a) % 4294967296 == u32_of(b) % 4294967296 end
  U32.__lt = function(a, b) return u32_of(a) % 4294967296 < u32_of(b) % 4294967296 end
  U32.__le = function(a, b) return u32_of(a) % 4294967296 <= u32_of(b) % 4294967296 end
  U32.__tostring = function(a) return tostring(a.v) end

  local api = {}
  function api.uint32_t(v)
    if v == nil then return u32(0) end
    if type(v) == 'number' and math.type(v) == 'float' then v = math.floor(v) end
    return u32(u32_of(v))
  end
  function api.millis() check_fail('millis') return u32(state.now) end
  function api.micros() check_fail('micros') return u32(state.now * 1000) end
  function api.mission_receive()
    check_fail('mission_receive')
    local m = table.remove(state.queue, 1)
    if m == nil then return end
    return u32(m[1]), m[2], m[3], m[4], m[5]
  end

  -- Singletons as ArduPilot's userdata: methods only, nothing a script can replace.
  local function singleton(methods)
    return setmetatable({}, {__index = methods, __newindex = function() error('bindings are read-only', 2) end, __metatable = false})
  end

  local gcs = {}
  function gcs:send_text(severity, text)
    check_fail('send_text')
    io.send_text(check_int(severity, 0, 7, 'severity'), check_string(text, 'send_text'))
  end
  function gcs:send_named_float(name, value)
    check_fail('send_named_float')
    if type(name) ~= 'string' or #name > 10 then error('send_named_float: name of up to 10 characters expected', 2) end
    io.send_named_float(name, check_number(value, 'send_named_float') + 0.0)
  end
  api.gcs = singleton(gcs)

  local relay = {}
  function relay:on(i) check_fail('relay_on') io.relay(check_int(i, 0, 15, 'relay'), 1) end
  function relay:off(i) check_fail('relay_off') io.relay(check_int(i, 0, 15, 'relay'), 0) end
  function relay:toggle(i) local n = check_int(i, 0, 15, 'relay') io.relay(n, 1 - io.relay_get(n)) end
  function relay:get(i) return io.relay_get(check_int(i, 0, 15, 'relay')) end
  function relay:enabled(i) return io.relay_enabled(check_int(i, 0, 15, 'relay')) end
  api.relay = singleton(relay)

  local srv = {}
  function srv:set_output_pwm(fn, pwm)
    check_fail('set_output_pwm')
    io.servo_function(check_int(fn, 0, 255, 'function'), check_int(pwm, 0, 65535, 'pwm'))
  end
  function srv:set_output_pwm_chan_timeout(chan, pwm, timeout_ms)
    check_fail('set_output_pwm_chan_timeout')
    io.servo_channel(check_int(chan, 0, 31, 'chan'), check_int(pwm, 0, 65535, 'pwm'), check_int(timeout_ms, 0, 65535, 'timeout_ms'))
  end
  function srv:find_channel(fn) return io.find_channel(check_int(fn, 0, 255, 'function')) end
  function srv:get_output_pwm(fn) return io.servo_get(check_int(fn, 0, 255, 'function')) end
  api.SRV_Channels = singleton(srv)

  local param = {}
  function param:add_table(key, prefix, n)
    check_fail('param_add_table')
    return io.add_table(check_int(key, 0, 200, 'table key'), check_string(prefix, 'prefix'), check_int(n, 1, 63, 'num_params'))
  end
  function param:add_param(key, index, name, default)
    local ok, why = io.add_param(check_int(key, 0, 200, 'table key'), check_int(index, 1, 63, 'param_num'),
                                 check_string(name, 'name'), check_number(default, 'default') + 0.0)
    if why ~= nil then error(why, 2) end
    return ok
  end
  function param:get(name)
    check_fail('param_get')
    return io.param_get(check_string(name, 'name'))
  end
  function param:set(name, value)
    check_fail('param_set')
    return io.param_set(check_string(name, 'name'), check_number(value, 'value') + 0.0)
  end
  param.set_and_save = param.set
  api.param = singleton(param)

  -- Objects as ArduPilot's userdata: an empty proxy with methods only; the values live here,
  -- out of the script's reach, so a script cannot pass a table of its own off as a Location.
  local VALUES = setmetatable({}, {__mode = 'k'})
  local function object(kind, methods, values, meta)
    local mt = {__index = methods, __newindex = function() error(kind .. ' has no fields to set', 2) end, __metatable = false}
    for k, v in pairs(meta or {}) do mt[k] = v end
    local obj = setmetatable({}, mt)
    values.kind = kind
    VALUES[obj] = values
    return obj
  end
  local function values_of(obj, kind, what)
    local v = VALUES[obj]
    if v == nil or v.kind ~= kind then error((what or kind) .. ': ' .. kind .. ' expected, got ' .. type(obj), 3) end
    return v
  end
  local INT32 = {-2147483648, 2147483647}
  -- A field accessor as the generated bindings make them: no argument reads, one sets.
  local function accessor(kind, field, check)
    return function(self, ...)
      local v = values_of(self, kind)
      if select('#', ...) == 0 then return v[field] end
      v[field] = check((...), field)
    end
  end
  local function as_float(x, what) return check_number(x, what) + 0.0 end

  local Vector2f_methods = {}
  local Vector2f_meta = {}
  local function vector2f(x, y) return object('Vector2f', Vector2f_methods, {x = x + 0.0, y = y + 0.0}, Vector2f_meta) end
  Vector2f_methods.x = accessor('Vector2f', 'x', as_float)
  Vector2f_methods.y = accessor('Vector2f', 'y', as_float)
  function Vector2f_methods:length() local v = values_of(self, 'Vector2f') return math.sqrt(v.x * v.x + v.y * v.y) end
  function Vector2f_methods:copy() local v = values_of(self, 'Vector2f') return vector2f(v.x, v.y) end
  Vector2f_meta.__add = function(a, b) local p, q = values_of(a, 'Vector2f', '+'), values_of(b, 'Vector2f', '+') return vector2f(p.x + q.x, p.y + q.y) end
  Vector2f_meta.__sub = function(a, b) local p, q = values_of(a, 'Vector2f', '-'), values_of(b, 'Vector2f', '-') return vector2f(p.x - q.x, p.y - q.y) end
  Vector2f_meta.__tostring = function(a) local v = values_of(a, 'Vector2f') return string.format('Vector2f(%g, %g)', v.x, v.y) end
  function api.Vector2f() return vector2f(0.0, 0.0) end

  -- AP_Common/Location.cpp: metres per 1e-7 degree, on ArduPilot's sphere (6378100 m).
  local LOCATION_SCALING_FACTOR = 0.011131884502145034
  local function trunc_half(s) if s >= 0 then return s // 2 end return -((-s) // 2) end  -- C's int32 / 2
  local function longitude_scale(lat) return math.max(math.cos(lat * 1.0e-7 * math.pi / 180.0), 0.01) end
  local function diff_longitude(lon1, lon2)
    local d = lon1 - lon2
    if d > 1800000000 then d = d - 3600000000 elseif d < -1800000000 then d = d + 3600000000 end
    return d
  end
  local function wrap_longitude(lon)
    if lon > 1800000000 then return lon - 3600000000 elseif lon < -1800000000 then return lon + 3600000000 end
    return lon
  end
  local Location_methods = {}
  local function location(lat, lng, alt, relative)
    return object('Location', Location_methods, {lat = lat, lng = lng, alt = alt, relative = relative})
  end
  local function int32(x, what) return check_int(x, INT32[1], INT32[2], what) end
  Location_methods.lat = accessor('Location', 'lat', int32)
  Location_methods.lng = accessor('Location', 'lng', int32)
  Location_methods.alt = accessor('Location', 'alt', int32)
  Location_methods.relative_alt = accessor('Location', 'relative', function(x) return x and true or false end)
  function Location_methods:copy() local v = values_of(self, 'Location') return location(v.lat, v.lng, v.alt, v.relative) end
  local function distance_ne(a, b)
    local scale = longitude_scale(trunc_half(a.lat + b.lat))
    return (b.lat - a.lat) * LOCATION_SCALING_FACTOR, diff_longitude(b.lng, a.lng) * LOCATION_SCALING_FACTOR * scale
  end
  function Location_methods:get_distance(loc)
    local n, e = distance_ne(values_of(self, 'Location'), values_of(loc, 'Location', 'get_distance'))
    return math.sqrt(n * n + e * e)
  end
  function Location_methods:get_distance_NE(loc)
    return vector2f(distance_ne(values_of(self, 'Location'), values_of(loc, 'Location', 'get_distance_NE')))
  end
  function Location_methods:offset(ofs_north, ofs_east)
    local v = values_of(self, 'Location')
    local dlat = math.tointeger(math.modf(check_number(ofs_north, 'ofs_north') / LOCATION_SCALING_FACTOR))
    local dlng = math.modf(check_number(ofs_east, 'ofs_east') / LOCATION_SCALING_FACTOR / longitude_scale(v.lat + trunc_half(dlat)))
    v.lat = math.max(-900000000, math.min(900000000, v.lat + dlat))
    v.lng = wrap_longitude(v.lng + math.tointeger(dlng))
  end
  function api.Location() return location(0, 0, 0, false) end

  local Vector3f_methods = {}
  local Vector3f_meta = {}
  local function vector3f(x, y, z) return object('Vector3f', Vector3f_methods, {x = x + 0.0, y = y + 0.0, z = z + 0.0}, Vector3f_meta) end
  Vector3f_methods.x = accessor('Vector3f', 'x', as_float)
  Vector3f_methods.y = accessor('Vector3f', 'y', as_float)
  Vector3f_methods.z = accessor('Vector3f', 'z', as_float)
  function Vector3f_methods:length() local v = values_of(self, 'Vector3f') return math.sqrt(v.x * v.x + v.y * v.y + v.z * v.z) end
  function Vector3f_methods:copy() local v = values_of(self, 'Vector3f') return vector3f(v.x, v.y, v.z) end
  function Vector3f_methods:xy() local v = values_of(self, 'Vector3f') return vector2f(v.x, v.y) end
  function Vector3f_methods:is_zero() local v = values_of(self, 'Vector3f') return v.x == 0 and v.y == 0 and v.z == 0 end
  function Vector3f_methods:dot(o)
    local v, w = values_of(self, 'Vector3f'), values_of(o, 'Vector3f', 'dot')
    return v.x * w.x + v.y * w.y + v.z * w.z
  end
  function Vector3f_methods:scale(k)
    local v = values_of(self, 'Vector3f')
    k = check_number(k, 'scale_factor')
    return vector3f(v.x * k, v.y * k, v.z * k)
  end
  Vector3f_meta.__add = function(a, b) local p, q = values_of(a, 'Vector3f', '+'), values_of(b, 'Vector3f', '+') return vector3f(p.x + q.x, p.y + q.y, p.z + q.z) end
  Vector3f_meta.__sub = function(a, b) local p, q = values_of(a, 'Vector3f', '-'), values_of(b, 'Vector3f', '-') return vector3f(p.x - q.x, p.y - q.y, p.z - q.z) end
  Vector3f_meta.__tostring = function(a) local v = values_of(a, 'Vector3f') return string.format('Vector3f(%g, %g, %g)', v.x, v.y, v.z) end
  function api.Vector3f() return vector3f(0.0, 0.0, 0.0) end

  local vehicle = {}
  function vehicle:get_mode() check_fail('get_mode') return io.vehicle_mode() end
  function vehicle:set_desired_speed(speed)
    check_fail('set_desired_speed')
    return io.set_desired_speed(check_number(speed, 'speed') + 0.0)
  end
  function vehicle:nav_script_time()
    check_fail('nav_script_time')
    return io.nav_script_time()
  end
  function vehicle:nav_script_time_done(id)
    check_fail('nav_script_time_done')
    io.nav_script_time_done(check_int(id, 0, 65535, 'id'))
  end
  function vehicle:set_target_posvel_NED(pos, vel)
    check_fail('set_target_posvel_NED')
    local p, v = values_of(pos, 'Vector3f', 'target_pos'), values_of(vel, 'Vector3f', 'target_vel')
    return io.set_target(p.x, p.y, p.z, v.x, v.y, v.z, 0.0, 0.0, 0.0)
  end
  function vehicle:set_target_posvelaccel_NED(pos, vel, accel, use_yaw, yaw_deg, use_yaw_rate, yaw_rate_degs, yaw_relative)
    check_fail('set_target_posvelaccel_NED')
    local p, v = values_of(pos, 'Vector3f', 'target_pos'), values_of(vel, 'Vector3f', 'target_vel')
    local a = values_of(accel, 'Vector3f', 'target_accel')
    check_number(yaw_deg, 'yaw_deg')
    check_number(yaw_rate_degs, 'yaw_rate_degs')
    return io.set_target(p.x, p.y, p.z, v.x, v.y, v.z, a.x, a.y, a.z)
  end
  api.vehicle = singleton(vehicle)

  local arming = {}
  function arming:is_armed() check_fail('is_armed') return io.is_armed() end
  api.arming = singleton(arming)

  local ITEM_FIELDS = {
    {'command', 'int', 0, 65535}, {'param1', 'float'}, {'param2', 'float'}, {'param3', 'float'}, {'param4', 'float'},
    {'x', 'int', INT32[1], INT32[2]}, {'y', 'int', INT32[1], INT32[2]}, {'z', 'float'}, {'frame', 'int', 0, 255},
    {'seq', 'int', 0, 65535}, {'current', 'int', 0, 255}, {'autocontinue', 'int', 0, 255},
  }
  local Item_methods = {}
  for _, f in ipairs(ITEM_FIELDS) do
    local name, kind, lo, hi = f[1], f[2], f[3], f[4]
    local check = kind == 'int' and function(x, what) return check_int(x, lo, hi, what) end or as_float
    Item_methods[name] = accessor('mavlink_mission_item_int_t', name, check)
  end
  local mission = {MISSION_STOPPED = state.mission_stopped, MISSION_RUNNING = state.mission_running, MISSION_COMPLETE = state.mission_complete}
  function mission:state() check_fail('mission_state') return io.mission_state() end
  function mission:num_commands() check_fail('num_commands') return io.mission_count() end
  function mission:get_current_nav_index() check_fail('get_current_nav_index') return io.nav_index() end
  function mission:get_item(index)
    check_fail('get_item')
    local i = check_int(index, 0, 65535, 'index')
    local command, p1, p2, p3, p4, x, y, z, frame, seq, current, autocontinue = io.mission_item(i)
    if command == nil then return nil end
    return object('mavlink_mission_item_int_t', Item_methods, {command = command, param1 = p1, param2 = p2, param3 = p3, param4 = p4,
                  x = x, y = y, z = z, frame = frame, seq = seq, current = current, autocontinue = autocontinue})
  end
  function mission:set_current_cmd(index)
    check_fail('set_current_cmd')
    return io.set_current_cmd(check_int(index, 0, 65535, 'index'))
  end
  api.mission = singleton(mission)

  local ahrs = {}
  function ahrs:get_location()
    check_fail('get_location')
    local lat, lng, alt = io.location()
    if lat == nil then return nil end
    return location(lat, lng, alt, false)
  end
  function ahrs:groundspeed_vector()
    check_fail('groundspeed_vector')
    return vector2f(io.ground_velocity())
  end
  function ahrs:get_origin()
    check_fail('get_origin')
    local lat, lng, alt = io.origin()
    if lat == nil then return nil end
    return location(lat, lng, alt, false)
  end
  function ahrs:get_relative_position_NED_origin()
    check_fail('get_relative_position_NED_origin')
    local n, e, d = io.position_ned()
    if n == nil then return nil end
    return vector3f(n, e, d)
  end
  api.ahrs = singleton(ahrs)

  local FORMATS = {b = {-128, 127}, B = {0, 255}, h = {-32768, 32767}, H = {0, 65535}, i = {-2147483648, 2147483647},
                   I = {0, 4294967295}, M = {0, 255}, q = {}, Q = {0}, f = false, d = false, n = 4, N = 16, Z = 64}
  local logger = {}
  function logger:write(name, labels, fmt, ...)
    check_fail('logger')
    local n = select('#', ...)
    if type(name) ~= 'string' or #name > 4 then error('logger:write: name of up to 4 characters expected', 2) end
    if type(labels) ~= 'string' or type(fmt) ~= 'string' then error('logger:write: labels and format strings expected', 2) end
    local fields = 1
    for _ in string.gmatch(labels, ',') do fields = fields + 1 end
    if #fmt ~= n or fields ~= n or n > 14 then error('logger:write: ' .. n .. ' values for format ' .. fmt .. ' and labels ' .. labels, 2) end
    local values = table.pack(...)
    for k = 1, n do
      local c = string.sub(fmt, k, k)
      local f = FORMATS[c]
      if f == nil then error('logger:write: unsupported format character ' .. c, 2)
      elseif f == false then check_number(values[k], c)
      elseif type(f) == 'number' then if #check_string(values[k], c) > f then error(c .. ': string of up to ' .. f .. ' characters expected', 2) end
      else check_int(values[k], f[1], f[2], c) end
    end
    io.log_write(name, labels, fmt, ...)
  end
  api.logger = singleton(logger)

  local BASE = {'assert', 'error', 'getmetatable', 'ipairs', 'next', 'pairs', 'pcall', 'rawequal', 'rawget', 'rawlen', 'rawset',
                'select', 'setmetatable', 'tonumber', 'tostring', 'type', 'xpcall'}
  local LIBS = {'math', 'string', 'table', 'utf8'}
  local function sandbox()
    local env = {_VERSION = _VERSION}
    for _, k in ipairs(BASE) do env[k] = _G[k] end
    for _, k in ipairs(LIBS) do
      local copy = {}
      for f, v in pairs(_G[k]) do copy[f] = v end
      env[k] = copy
    end
    for k, v in pairs(api) do env[k] = v end
    env._G = env
    return env
  end

  local host = {}
  function host.load(source, chunkname)
    return load(source, chunkname, 't', sandbox())
  end

  local function overtime()
    state.overtime = true
    -- Every instruction from here on fails too, so no pcall in the script can hold on.
    debug.sethook(coroutine.running(), overtime, '', 1)
    error('Exceeded CPU time')
  end
  local TYPE_CODES = {['nil'] = 0, boolean = 1, userdata = 7, number = 3, string = 4, table = 5, ['function'] = 6, thread = 8}
  function host.run(fn)
    -- A coroutine of its own, so the instruction count covers the script and nothing of ours.
    local co = coroutine.create(fn)
    state.overtime = false
    debug.sethook(co, overtime, '', vm_steps)
    local r = table.pack(coroutine.resume(co))
    if not r[1] then
      if state.overtime then return 'overtime' end
      local t = type(r[2])
      if t == 'string' or t == 'number' or t == 'userdata' then return 'error', tostring(r[2]) end
      return 'error', '<error>'
    end
    local n = r.n - 1
    if n == 0 then return 'done' end
    if n ~= 2 then return 'count', n end
    if type(r[3]) ~= 'number' then return 'delay', TYPE_CODES[type(r[3])] end
    if type(r[2]) ~= 'function' then return 'function', TYPE_CODES[type(r[2])] end
    return 'again', r[2], r[3]
  end
  function host.push(time_ms, p1, p2, p3, p4)
    if #state.queue >= state.queue_size then return false end
    table.insert(state.queue, {time_ms, p1, p2 + 0.0, p3 + 0.0, p4 + 0.0})
    return true
  end
  return host
end
"""


def _no_attributes(obj: Any, name: str, setting: bool) -> str:
    # A Python exception a binding raised reaches the script as its error object: no way from
    # there into the mock's Python.
    raise AttributeError(f"{name}: not reachable from Lua")


def lua_runtime() -> Any:
    """A LuaRuntime of ArduPilot's Lua 5.3 when lupa has it (else 5.4, then lupa's default)."""
    try:
        import lupa
    except ImportError:
        raise PlannerError("Lua scripting needs lupa: pip install lupa") from None
    options = {"unpack_returned_tuples": True, "register_eval": False, "attribute_filter": _no_attributes}
    for flavour in ("lua53", "lua54"):
        try:
            module = __import__(f"lupa.{flavour}", fromlist=["LuaRuntime"])
        except ImportError:
            continue
        return module.LuaRuntime(**options)
    return lupa.LuaRuntime(**options)


def _float32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0]) if math.isfinite(x) else x


@dataclass(kw_only=True)
class _Script:
    name: str
    run: Any  # the Lua function to call next
    next_run_ms: int
    order: int


class ScriptHost:
    """The scripts of one vehicle. `now_ms` is the simulated clock when it boots; `run_due`
    moves it on. See the module docstring for what the bindings do."""

    def __init__(
        self,
        params: ScriptParams,
        *,
        now_ms: int = 0,
        enabled_relays: Iterable[int] | None = None,
        servo_functions: Mapping[int, int] | None = None,
        vm_steps: int = VM_STEPS,
        vehicle: ScriptVehicleState | None = None,
    ) -> None:
        self.lua = lua_runtime()
        self.params = params
        self.vehicle = vehicle
        self.now_ms = int(now_ms)
        self.enabled_relays = frozenset(range(RELAYS) if enabled_relays is None else enabled_relays)
        self.servo_functions = dict(servo_functions or {})
        self.relays: dict[int, int] = {}
        self.servo_pwm: dict[int, int] = {}  # by servo function
        self.overrides: dict[int, tuple[int, int]] = {}  # channel -> (pwm, until_ms)
        self.scripts: list[_Script] = []
        self.stopped: list[tuple[str, str]] = []  # (script, message said)
        self.error: str | None = None  # the last error, as ArduPilot keeps it
        self._error_prints = 0
        self._error_said_ms = 0
        self._calls: list[ScriptCall] = []
        self._order = 0
        self._state = self.lua.table_from(
            {
                "now": self.now_ms,
                "queue": self.lua.table(),
                "fail": self.lua.table(),
                "overtime": False,
                "queue_size": MISSION_QUEUE,
                "mission_stopped": MISSION_STOPPED,
                "mission_running": MISSION_RUNNING,
                "mission_complete": MISSION_COMPLETE,
            }
        )
        io = self.lua.table_from(
            {
                "send_text": self._send_text,
                "send_named_float": self._send_named_float,
                "relay": self._relay,
                "relay_get": lambda i: self.relays.get(i, 0),
                "relay_enabled": lambda i: i in self.enabled_relays,
                "servo_function": self._servo_function,
                "servo_channel": self._servo_channel,
                "find_channel": lambda fn: self.servo_functions.get(fn),
                "servo_get": lambda fn: self.servo_pwm.get(fn),
                "add_table": params.add_table,
                "add_param": self._add_param,
                "param_get": params.get,
                "param_set": lambda name, value: params.get(name) is not None and params.set(name, value) is None,
                "log_write": lambda *args: self._call(LOG_WRITE, args),
                "vehicle_mode": self._vehicle_mode,
                "is_armed": self._is_armed,
                "set_desired_speed": self._set_desired_speed,
                "mission_state": self._mission_state,
                "mission_count": self._mission_count,
                "mission_item": self._mission_item,
                "nav_index": self._nav_index,
                "set_current_cmd": self._set_current_cmd,
                "location": self._location,
                "ground_velocity": self._ground_velocity,
                "nav_script_time": self._nav_script_time,
                "nav_script_time_done": self._nav_script_time_done,
                "set_target": self._set_target,
                "origin": self._origin,
                "position_ned": self._position_ned,
            }
        )
        self._host = self.lua.execute(BINDINGS_LUA)(io, self._state, int(vm_steps * VM_STEPS_SHARE))

    # --- loading --------------------------------------------------------------------------

    def load_folder(self, folder: str | Path) -> list[str]:
        """Load every `*.lua` in folder (name order); the names loaded."""
        names = []
        for path in sorted(Path(folder).iterdir(), key=lambda p: p.name):
            if path.name.startswith(".") or not path.name.endswith(".lua") or len(path.name) < 5 or not path.is_file():
                continue
            try:
                source = path.read_bytes()
            except OSError as exc:
                self._say_error(f"Unable to load the file: {CHUNK_PREFIX}{path.name}: {exc.strerror or exc}")
                continue
            if self.load(path.name, source):
                names.append(path.name)
        return names

    def load(self, name: str, source: str | bytes) -> bool:
        """Compile a script and schedule its chunk for now; False (and said) when it does not compile."""
        result = self._host.load(source, f"@{CHUNK_PREFIX}{name}")
        fn, err = result if isinstance(result, tuple) else (result, None)
        if fn is None:
            self._say_error(f"Error: {err}")
            return False
        self._order += 1
        self.scripts.append(_Script(name=name, run=fn, next_run_ms=self.now_ms, order=self._order))
        self._call(SCRIPT_LOADED, (name,))
        return True

    # --- the vehicle's side -----------------------------------------------------------------

    def mission_command(self, *, time_ms: int, p1: float, p2: float, p3: float, p4: float) -> bool:
        """A DO_SEND_SCRIPT_MESSAGE the mission ran at time_ms (its params 1-4); False when it is
        lost: SCR_ENABLE is 0 now, or the queue is full."""
        enabled = self.params.get("SCR_ENABLE")
        if enabled is None or enabled < 0.5:
            return False
        id16 = int(p1) & 0xFFFF if math.isfinite(p1) else 0  # AP_Mission keeps param1 as a uint16
        return bool(self._host.push(int(time_ms) & 0xFFFFFFFF, id16, _float32(p2), _float32(p3), _float32(p4)))

    def inject_fault(self, binding: str, on: bool = True) -> None:
        """Make a binding raise (`millis`, `mission_receive`, `send_text`, `relay_on`, `logger`,
        `param_get`, ...), as one failing on a vehicle would."""
        self._state["fail"][binding] = on

    @property
    def next_due_ms(self) -> int | None:
        """When `run_due` has something to do next (a script, or the error said again)."""
        due = [s.next_run_ms for s in self.scripts]
        if self.error is not None and self._error_prints < ERROR_REPEATS:
            due.append(self._error_said_ms + ERROR_REPEAT_MS)
        return min(due) if due else None

    def run_due(self, until_ms: int) -> None:
        """Run every script due by until_ms, each at its own time, in time order (load order
        among equals), then leave the clock at until_ms."""
        until_ms = int(until_ms)
        while True:
            due = min(self.scripts, key=lambda s: (s.next_run_ms, s.order), default=None)
            repeat_ms = self._error_said_ms + ERROR_REPEAT_MS if self.error is not None and self._error_prints < ERROR_REPEATS else None
            if repeat_ms is not None and repeat_ms <= until_ms and (due is None or repeat_ms < due.next_run_ms):
                self._set_clock(repeat_ms)
                self._error_prints += 1
                self._error_said_ms = repeat_ms
                self._say(SEV_DEBUG, self.error)
                continue
            if due is None or due.next_run_ms > until_ms:
                break
            self._set_clock(due.next_run_ms)
            self._run(due)
        self._set_clock(until_ms)

    def take_calls(self) -> list[ScriptCall]:
        """The effects outside the scripts since the last call, in order."""
        out, self._calls = self._calls, []
        return out

    # --- running ----------------------------------------------------------------------------

    def _set_clock(self, t_ms: int) -> None:
        self.now_ms = max(self.now_ms, int(t_ms))
        self._state["now"] = self.now_ms

    def _run(self, script: _Script) -> None:
        start = self.now_ms
        result = self._host.run(script.run)
        status, *rest = result if isinstance(result, tuple) else (result,)
        label = f"{CHUNK_PREFIX}{script.name}"
        if status == "again":
            fn, delay = rest
            script.run = fn
            script.next_run_ms = start + max(int(delay), 1) if math.isfinite(delay) else start + 1
            return
        self.scripts.remove(script)
        if status == "done":
            return
        message = {
            "error": lambda: str(rest[0]),
            "overtime": lambda: f"{label} exceeded time limit",
            "count": lambda: f"{label} returned bad result count ({rest[0]})",
            "delay": lambda: f"{label} did not return a delay (0x{rest[0]})",
            "function": lambda: f"{label} did not return a function (0x{rest[0]})",
        }[status]()
        self._say_error(message)
        self.stopped.append((script.name, f"Lua: {message}"))
        self._call(SCRIPT_STOPPED, (script.name, f"Lua: {message}"))

    def _say_error(self, message: str) -> None:
        self.error = f"Lua: {message}"
        self._error_prints = 0
        self._error_said_ms = self.now_ms
        self._say(SEV_CRITICAL, self.error)

    def _say(self, severity: int, text: str) -> None:
        self._call(SEND_TEXT, (severity, text))

    def _call(self, what: str, args: tuple[Any, ...], changed: bool = True) -> None:
        self._calls.append(ScriptCall(t_ms=self.now_ms, what=what, args=tuple(args), changed=changed))

    # --- bindings (called from Lua) ---------------------------------------------------------

    def _send_text(self, severity: int, text: str) -> None:
        self._say(int(severity), str(text))

    def _send_named_float(self, name: str, value: float) -> None:
        self._call(SEND_NAMED_FLOAT, (str(name), float(value)))

    def _relay(self, instance: int, on: int) -> None:
        changed = self.relays.get(instance, 0) != on
        self.relays[instance] = on
        self._call(RELAY, (instance, on), changed)

    def _servo_function(self, fn: int, pwm: int) -> None:
        changed = self.servo_pwm.get(fn) != pwm
        self.servo_pwm[fn] = pwm
        self._call(SERVO_FUNCTION, (fn, pwm), changed)

    def _servo_channel(self, chan: int, pwm: int, timeout_ms: int) -> None:
        held = self.overrides.get(chan)
        changed = held is None or held[0] != pwm or held[1] < self.now_ms  # a lapsed override is a change
        self.overrides[chan] = (pwm, self.now_ms + timeout_ms)
        self._call(SERVO_CHANNEL, (chan, pwm, timeout_ms), changed)

    # The vehicle's side of the bindings; without a vehicle, one with nothing to do.

    def _is_armed(self) -> bool:
        return self.vehicle is not None and bool(self.vehicle.is_armed())

    def _vehicle_mode(self) -> int:
        return MODE_STABILIZE if self.vehicle is None else int(self.vehicle.mode_number())

    def _set_desired_speed(self, speed_mps: float) -> bool:
        return self.vehicle is not None and math.isfinite(speed_mps) and bool(self.vehicle.set_desired_speed(float(speed_mps)))

    def _mission_state(self) -> int:
        return MISSION_STOPPED if self.vehicle is None else int(self.vehicle.mission_state())

    def _mission_count(self) -> int:
        return 0 if self.vehicle is None else len(self.vehicle.mission_items())

    def _mission_item(self, index: int) -> tuple[int | float, ...] | None:
        items = () if self.vehicle is None else self.vehicle.mission_items()
        if not 0 <= index < len(items):
            return None
        it = items[index]
        # As AP_Mission hands it back: floats as stored (float32), the rest as the wire's integers.
        return (
            int(it.command), _float32(float(it.param1)), _float32(float(it.param2)), _float32(float(it.param3)), _float32(float(it.param4)),
            int(it.x), int(it.y), _float32(float(it.z)), int(it.frame), int(index), int(it.current), int(it.autocontinue),
        )

    def _nav_index(self) -> int:
        return 0 if self.vehicle is None else int(self.vehicle.current_nav_index())

    def _set_current_cmd(self, index: int) -> bool:
        return self.vehicle is not None and bool(self.vehicle.set_current_cmd(int(index)))

    def _location(self) -> tuple[int, int, int] | None:
        return None if self.vehicle is None else self.vehicle.location_e7()

    def _ground_velocity(self) -> tuple[float, float]:
        if self.vehicle is None:
            return (0.0, 0.0)
        north, east = self.vehicle.ground_velocity_ne_mps()
        return (float(north), float(east))

    def _nav_script_time(self) -> tuple[int, int, float, float, int, int] | None:
        got = None if self.vehicle is None else self.vehicle.nav_script_time()
        if got is None:
            return None
        sid, cmd, arg1, arg2, arg3, arg4 = got
        return int(sid), int(cmd), _float32(float(arg1)), _float32(float(arg2)), int(arg3), int(arg4)

    def _nav_script_time_done(self, script_id: int) -> None:
        if self.vehicle is not None:
            self.vehicle.nav_script_time_done(int(script_id))

    def _set_target(self, *values: float) -> bool:
        if self.vehicle is None or len(values) != 9 or not all(math.isfinite(v) for v in values):
            return False
        v = [float(x) for x in values]
        return bool(self.vehicle.set_target_ned((v[0], v[1], v[2]), (v[3], v[4], v[5]), (v[6], v[7], v[8])))

    def _origin(self) -> tuple[int, int, int] | None:
        return None if self.vehicle is None else self.vehicle.origin_e7()

    def _position_ned(self) -> tuple[float, float, float] | None:
        got = None if self.vehicle is None else self.vehicle.position_ned_m()
        return None if got is None else (float(got[0]), float(got[1]), float(got[2]))

    def _add_param(self, key: int, index: int, name: str, default: float) -> tuple[bool, str | None]:
        try:
            return self.params.add_param(key, index, name, default), None
        except ValueError as exc:
            return False, str(exc)


__all__ = [
    "BINDINGS_LUA",
    "LOG_WRITE",
    "MISSION_COMPLETE",
    "MISSION_QUEUE",
    "MISSION_RUNNING",
    "MISSION_STOPPED",
    "RELAY",
    "SCRIPT_LOADED",
    "SCRIPT_STOPPED",
    "SEND_NAMED_FLOAT",
    "SEND_TEXT",
    "SERVO_CHANNEL",
    "SERVO_FUNCTION",
    "VM_STEPS",
    "ScriptCall",
    "ScriptHost",
    "ScriptParams",
    "ScriptVehicleState",
    "lua_runtime",
]
