"""The mock's Lua scripting: ArduPilot's AP_Scripting on lupa, running the vehicle's scripts/.

`ScriptHost` loads every `*.lua` of a scripts folder (names in order; hidden files and others
skipped, as ArduPilot's loader does), each in its own sandbox (the base functions, `math`,
`string`, `table`, `utf8`, and the bindings below), and runs each
script as ArduPilot's scheduler does, on the vehicle's simulated clock: the chunk first, at once,
then whatever function it returns after the delay (ms) it returns with it, and so on. Returning
nothing ends a script quietly. An error, a result that is not (function, delay), or more than
`VM_STEPS` Lua instructions in one run stops the script with ArduPilot's STATUSTEXT (severity 2):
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

Whatever reaches outside the scripts is a `ScriptCall` (what, when on the simulated clock,
arguments) that the vehicle takes with `take_calls()` and turns into MAVLink and flight-log lines
(sitl_mock.commands). Output calls say whether they changed the output, so a loop refreshing one
20 times a second is one line in a log.

Differences from a vehicle: Lua 5.3 with 64-bit integers and doubles (ArduPilot builds 32-bit
ones); no `io` or `require` (no files or modules of scripts/modules), only the bindings above; no
memory limit; texts over STATUSTEXT's 50 characters are cut, not sent in chunks; a script is run again no sooner than 1 ms after the start of its run (a
delay of 0 would otherwise hold the simulated clock still); scripts start when the vehicle boots,
without the real one's delay.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from mission.errors import PlannerError

#: ArduPilot's SCR_VM_I_COUNT default: Lua instructions one run of a script may take.
VM_STEPS = 10_000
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
    ) -> None:
        self.lua = lua_runtime()
        self.params = params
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
        self._state = self.lua.table_from({"now": self.now_ms, "queue": self.lua.table(), "fail": self.lua.table(), "overtime": False, "queue_size": MISSION_QUEUE})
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
            }
        )
        self._host = self.lua.execute(BINDINGS_LUA)(io, self._state, int(vm_steps))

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

    def _add_param(self, key: int, index: int, name: str, default: float) -> tuple[bool, str | None]:
        try:
            return self.params.add_param(key, index, name, default), None
        except ValueError as exc:
            return False, str(exc)


__all__ = [
    "BINDINGS_LUA",
    "LOG_WRITE",
    "MISSION_QUEUE",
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
    "lua_runtime",
]
