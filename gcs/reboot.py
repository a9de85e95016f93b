"""Rebooting vehicles and waiting for them to come back: `gcs upload --params --reboot`.

Some parameters are read only at boot (`REBOOT_PARAMS`: SCR_ENABLE, which starts Lua scripting
and so the wake-up script). `RebootClient` is the exchange for one vehicle without I/O (as
gcs.params.ParamClient: `start`, `receive(msg, now_s)`, `poll(now_s)` return the messages to
send):

1. COMMAND_LONG MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1 = 1 (reboot the autopilot), re-sent
   (confirmation + 1) on the transfer timeout until COMMAND_ACK; an ACK other than ACCEPTED
   (ArduPilot refuses while armed) is a RemoteProtocolError quoting the vehicle's STATUSTEXT.
2. Proof that it restarted: a HEARTBEAT in MAV_STATE_BOOT, or `silence_s` without a word from it
   (a link that comes up only after the boot). Heartbeats of the old boot, sent in the moments
   between the ACK and the restart, are not taken for the new one.
3. A HEARTBEAT out of MAV_STATE_BOOT: it is back, and answers uploads (ArduPilot answers
   MISSION_COUNT with NO_SPACE while booting). Not back within `come_back_s` of the ACK is a
   TransferTimeout.

`run_reboot_jobs` drives a RebootClient per vehicle over real links, all at once. A TCP link
(ArduPilot SITL's own ports) dies with the process a SITL reboot restarts, so it is closed after
the ACK and opened again until the vehicle listens; UDP links are kept.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import GCS_HEARTBEAT_PERIOD_S, Link
from gcs.transfer import TransferOptions
from mission.errors import LinkError, PlannerError, RemoteProtocolError, TransferTimeout
from mission.protocol import TransferConfig

Message = Any

#: Parameters this project sets that ArduPilot reads only at boot.
REBOOT_PARAMS = frozenset({"SCR_ENABLE"})

#: How long a vehicle may take from the ACK to being out of MAV_STATE_BOOT (a flight controller
#: boots in 5-15 s; SITL in well under one).
DEFAULT_COME_BACK_S = 60.0

#: No word from the vehicle for this long after the ACK means it is restarting (it heartbeats at 1 Hz).
DEFAULT_SILENCE_S = 2.5

#: How often a closed TCP link is tried again while the vehicle restarts.
REOPEN_PERIOD_S = 0.5

def _result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"result {result}"


def _text(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


class RebootClient:
    """Reboot one vehicle and see it come back; see the module docstring. `done` once it is back
    (`error` None) or has failed; `phase` is command -> restart -> boot -> done."""

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int,
        config: TransferConfig = TransferConfig(),
        come_back_s: float = DEFAULT_COME_BACK_S,
        silence_s: float = DEFAULT_SILENCE_S,
    ) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.config = config
        self.come_back_s = come_back_s
        self.silence_s = silence_s
        self.phase = "idle"
        self.error: PlannerError | None = None
        self.sends = 0
        self.retries = 0
        self.acked_s: float | None = None
        self.back_s: float | None = None
        self.saw_boot = False
        self._deadline_s = math.inf
        self._last_heard_s = 0.0
        self._texts: list[str] = []

    @property
    def done(self) -> bool:
        return self.phase == "done"

    @property
    def restarting(self) -> bool:
        """Acknowledged and not yet back."""
        return self.phase in ("restart", "boot")

    @property
    def next_deadline_s(self) -> float | None:
        if self.done:
            return None
        if self.phase == "restart":
            return min(self._deadline_s, self._last_heard_s + self.silence_s)
        return self._deadline_s

    def _command(self, now_s: float) -> list[Message]:
        if self.sends > 0:
            self.retries += 1
        self.sends += 1
        self._deadline_s = now_s + self.config.timeout_s
        return [
            mavlink.MAVLink_command_long_message(
                self.target_system, self.target_component, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, self.sends - 1, 1, 0, 0, 0, 0, 0, 0
            )
        ]

    def start(self, now_s: float) -> list[Message]:
        self.phase = "command"
        self._last_heard_s = now_s
        return self._command(now_s)

    def _finish(self, error: PlannerError | None, now_s: float) -> list[Message]:
        self.error = error
        self.phase = "done"
        if error is None:
            self.back_s = now_s
        return []

    def _restart(self, now_s: float) -> None:
        self.phase = "restart"
        self.acked_s = now_s
        self._deadline_s = now_s + self.come_back_s

    def _booting(self, now_s: float) -> None:
        if self.acked_s is None:  # the ACK was lost, the reboot was not
            self.acked_s = now_s
            self._deadline_s = now_s + self.come_back_s
        self.phase = "boot"

    def receive(self, msg: Message, now_s: float) -> list[Message]:
        if self.done or self.phase == "idle" or msg.get_srcSystem() != self.target_system:
            return []
        self._last_heard_s = now_s
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            self._texts = (self._texts + [_text(msg.text)])[-8:]
        elif kind == "COMMAND_ACK" and int(msg.command) == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and self.phase == "command":
            result = int(msg.result)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                self._restart(now_s)
            elif result != mavlink.MAV_RESULT_IN_PROGRESS:
                said = f" (vehicle: {self._texts[-1]!r})" if self._texts else ""
                return self._finish(RemoteProtocolError(f"vehicle refused the reboot: {_result_name(result)}{said}"), now_s)
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == self.target_component:
            booting = int(msg.system_status) == mavlink.MAV_STATE_BOOT
            if booting:
                self.saw_boot = True
                if self.phase in ("command", "restart"):
                    self._booting(now_s)
            elif self.phase == "boot":
                return self._finish(None, now_s)
        return []

    def poll(self, now_s: float) -> list[Message]:
        if self.done or self.phase == "idle":
            return []
        if self.phase == "command" and now_s >= self._deadline_s:
            if self.sends > self.config.retries:
                return self._finish(TransferTimeout(f"no COMMAND_ACK to MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN after {self.sends} sends"), now_s)
            return self._command(now_s)
        if self.phase == "restart" and now_s - self._last_heard_s >= self.silence_s:
            self._booting(now_s)
        if self.restarting and now_s >= self._deadline_s:
            state = "still in MAV_STATE_BOOT" if self.saw_boot else "no heartbeat of a new boot"
            return self._finish(TransferTimeout(f"not back from the reboot within {self.come_back_s:g} s ({state})"), now_s)
        return []


# --- over real links -------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class RebootJob:
    label: str
    url: str
    target_system: int | None = None


@dataclass(frozen=True, kw_only=True)
class RebootOutcome:
    job: RebootJob
    error: PlannerError | None
    down_s: float = 0.0  # from the ACK to the first heartbeat out of BOOT

    @property
    def ok(self) -> bool:
        return self.error is None


class _Task:
    """One vehicle: its link (replaced while a TCP peer restarts), our heartbeat, the wait for
    the vehicle's heartbeat that names its ids, then the RebootClient (mutable; private)."""

    def __init__(self, job: RebootJob, options: TransferOptions, come_back_s: float, now_s: float) -> None:
        self.job = job
        self.options = options
        self.come_back_s = come_back_s
        self.link: Link | None = self._open()
        self.stream = job.url.startswith(("tcp:", "tcpin:"))
        self.client: RebootClient | None = None
        self.outcome: RebootOutcome | None = None
        self.heartbeat_deadline_s = now_s + options.heartbeat_timeout_s
        self.next_beat_s = now_s
        self.reopen_s = math.inf

    def _open(self) -> Link:
        o = self.options
        return Link(self.job.url, source_system=o.source_system, source_component=o.source_component, signing_key=o.signing_key)

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def deadline_s(self) -> float:
        deadlines = [self.next_beat_s, self.reopen_s]
        if self.client is None:
            deadlines.append(self.heartbeat_deadline_s)
        elif self.client.next_deadline_s is not None:
            deadlines.append(self.client.next_deadline_s)
        return min(deadlines)

    def finish(self, error: PlannerError | None) -> None:
        c = self.client
        down = c.back_s - c.acked_s if c is not None and c.back_s is not None and c.acked_s is not None else 0.0
        self.outcome = RebootOutcome(job=self.job, error=error, down_s=down)
        if self.link is not None:
            self.link.close()
            self.link = None

    def _send(self, messages: list[Message]) -> None:
        if self.link is not None:
            for m in messages:
                self.link.send(m)

    def on_message(self, msg: Message, now_s: float) -> None:
        if self.client is None:
            if msg.get_type() != "HEARTBEAT" or msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return
            if self.job.target_system is not None and msg.get_srcSystem() != self.job.target_system:
                return
            self.client = RebootClient(
                target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent(), config=self.options.config, come_back_s=self.come_back_s
            )
            self._send(self.client.start(now_s))
            return
        was_command = self.client.phase == "command"
        self._send(self.client.receive(msg, now_s))
        if was_command and self.client.restarting and self.stream and self.link is not None:
            # The TCP peer goes down with the process that is restarting: reconnect later.
            self.link.close()
            self.link = None
            self.reopen_s = now_s + REOPEN_PERIOD_S
        self._check()

    def poll(self, now_s: float) -> None:
        if self.link is None and now_s >= self.reopen_s:
            try:
                self.link = self._open()
                self.reopen_s = math.inf
                self.next_beat_s = now_s
            except LinkError:
                self.reopen_s = now_s + REOPEN_PERIOD_S
        if self.link is not None and now_s >= self.next_beat_s:
            self.link.heartbeat()  # a vehicle listening with udpin learns our address from it
            self.next_beat_s = now_s + GCS_HEARTBEAT_PERIOD_S
        if self.client is None:
            if now_s >= self.heartbeat_deadline_s:
                self.finish(LinkError(f"no heartbeat from {self.job.url} within {self.options.heartbeat_timeout_s:g} s"))
            return
        self._send(self.client.poll(now_s))
        self._check()

    def _check(self) -> None:
        if self.client is not None and self.client.done and not self.done:
            self.finish(self.client.error)


def run_reboot_jobs(
    jobs: Sequence[RebootJob], options: TransferOptions = TransferOptions(), *, come_back_s: float = DEFAULT_COME_BACK_S
) -> list[RebootOutcome]:
    """Reboot every job's vehicle at once and wait until each is back; one outcome per job."""
    now = time.monotonic()
    tasks: list[_Task] = []
    try:
        for job in jobs:
            tasks.append(_Task(job, options, come_back_s, now))
        while True:
            active = [t for t in tasks if not t.done]
            if not active:
                break
            now = time.monotonic()
            wait_s = max(0.0, min(t.deadline_s() for t in active) - now)
            by_fd = {t.link.fileno(): t for t in active if t.link is not None}
            if by_fd:
                readable = select.select(list(by_fd), [], [], min(wait_s, 0.25))[0]
            else:  # every link closed while its TCP peer restarts
                time.sleep(min(wait_s, 0.25))
                readable = []
            now = time.monotonic()
            for fd in readable:
                task = by_fd[fd]
                if task.link is None:
                    continue
                try:
                    messages = task.link.receive()
                except LinkError as exc:
                    if task.client is not None and task.client.restarting and task.stream:
                        task.link.close()
                        task.link, task.reopen_s = None, now + REOPEN_PERIOD_S
                        continue
                    task.finish(exc)
                    continue
                for msg in messages:
                    if task.done:
                        break
                    task.on_message(msg, now)
            for task in active:
                if not task.done:
                    task.poll(now)
        return [t.outcome for t in tasks if t.outcome is not None]
    finally:
        for t in tasks:
            if t.link is not None:
                t.link.close()
