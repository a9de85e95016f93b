"""`mission/ardupilot/wsn_wakeup.lua` on the mock's ArduPilot scripting (sitl_mock.scripting) with
no vehicle around it: the test double the script's own tests drive.

The bindings are the mock's (Lua 5.3 where lupa has it, ArduPilot's argument checks), the
parameter table a real `ParamStore` with SCR_ENABLE 1. `ScriptVehicle` steps the scheduler in
simulated milliseconds and is strict where a vehicle would not be: a script that an error stops
(ArduPilot's "Lua: ..." and the end of it) or that returns nothing fails the test. What each
binding did is read back as rows: texts, named values, DataFlash records, relay and servo calls,
declared parameter tables.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from sitl_mock import scripting
from sitl_mock.params import ParamStore

_ROWS = {
    scripting.SEND_TEXT: ("texts", ("severity", "text")),
    scripting.SEND_NAMED_FLOAT: ("named", ("name", "value")),
    scripting.RELAY: ("relay_calls", ("instance", "on")),
    scripting.SERVO_FUNCTION: ("pwm_calls", ("fn", "pwm")),
    scripting.SERVO_CHANNEL: ("chan_calls", ("chan", "pwm", "timeout")),
}


class ScriptVehicle:
    """The script loaded on a vehicle of its own: `send` queues a DO_SEND_SCRIPT_MESSAGE as the
    mission would run it, `run_until` steps the script's own scheduler."""

    def __init__(self, source: str, *, stored: dict[str, float] | None = None, enabled_relays: Iterable[int] = (),
                 servo_functions: dict[int, int] | None = None, taken_keys: Iterable[int] = ()) -> None:
        self.params = ParamStore(sysid=1, compid=1, initial={"SCR_ENABLE": 1.0, **(stored or {})})
        self.taken_keys = frozenset(taken_keys)
        for key in self.taken_keys:
            assert self.params.add_table(key, f"TAKEN{key}_", 1)  # another script's table
        self.host = scripting.ScriptHost(self.params, enabled_relays=enabled_relays, servo_functions=servo_functions)
        self.lua = self.host.lua
        self.rows: dict[str, list[dict[str, Any]]] = {"texts": [], "named": [], "log": [], "relay_calls": [], "pwm_calls": [], "chan_calls": []}
        self.pending: list[tuple[int, int, float, float, float, int]] = []
        self.runs: list[int] = []
        assert self.host.load("wsn_wakeup.lua", source)
        self._run(0)

    def _run(self, t_ms: int) -> None:
        self.pending.sort(key=lambda m: m[0])
        while self.pending and self.pending[0][0] <= t_ms:
            _, p1, p2, p3, p4, time_ms = self.pending.pop(0)
            assert self.host.mission_command(time_ms=time_ms, p1=p1, p2=p2, p3=p3, p4=p4), "the script's queue is full"
        self.host.run_due(t_ms)
        for call in self.host.take_calls():
            if call.what in _ROWS:
                rows, names = _ROWS[call.what]
                self.rows[rows].append({"t": call.t_ms, **dict(zip(names, call.args))})
            elif call.what == scripting.LOG_WRITE:
                name, labels, fmt, *values = call.args
                self.rows["log"].append({"t": call.t_ms, "name": name, "labels": labels, "fmt": fmt, "values": values})
        assert not self.host.stopped, f"the script stopped: {self.host.stopped}"
        assert len(self.host.scripts) == 1, "the script must return (function, delay_ms)"

    @property
    def now_ms(self) -> int:
        return self.host.now_ms

    def send(self, at_ms: int, p1: int, p2: float, p3: float = 0.0, p4: float = 0.0, *, time_ms: int | None = None) -> None:
        """The mission runs a DO_SEND_SCRIPT_MESSAGE at `at_ms` (its time_ms, unless given)."""
        self.pending.append((at_ms, p1, p2, p3, p4, at_ms if time_ms is None else time_ms))

    def run_until(self, t_ms: int) -> None:
        while (due := self.host.next_due_ms) is not None and due <= t_ms:
            self.runs.append(due)
            self._run(due)
        self._run(t_ms)

    def param(self, name: str) -> float | None:
        return self.params.get(name)

    def set_param(self, name: str, value: float) -> None:
        assert self.params.get(name) is not None, f"{name} is not declared"
        assert self.params.set(name, value) is None

    def fail(self, name: str, on: bool = True) -> None:
        self.host.inject_fault(name, on)

    def declared(self) -> list[tuple[int, str, list[tuple[str, float]]]]:
        tables = sorted((k, t) for k, t in self.params.tables.items() if k not in self.taken_keys)
        return [(k, t.prefix, [(p.name, p.default) for _, p in sorted(t.params.items())]) for k, t in tables]

    def texts(self) -> list[dict[str, Any]]:
        return self.rows["texts"]

    def named(self) -> list[dict[str, Any]]:
        return self.rows["named"]

    def log(self) -> list[dict[str, Any]]:
        return self.rows["log"]

    def relay_calls(self) -> list[dict[str, Any]]:
        return self.rows["relay_calls"]

    def pwm_calls(self) -> list[dict[str, Any]]:
        return self.rows["pwm_calls"]

    def chan_calls(self) -> list[dict[str, Any]]:
        return self.rows["chan_calls"]
