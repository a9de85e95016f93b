"""The MAVLink mission protocol (mavlink.io, "Mission Protocol") as state machines without I/O.

Two roles share one vocabulary of events:

- `MissionClient`, the GCS: upload, download (readback) and clear, one operation at a time, against
  one vehicle.
- `MissionServer`, the vehicle: accepts an upload, serves downloads, clears; keeps its old mission
  until a new one has been received whole; answers DENIED to a second GCS uploading at once.

Neither opens a socket or reads a clock (h11 style). The caller feeds decoded pymavlink messages
with `receive(msg, now_s)`, calls `poll(now_s)` when `next_deadline_s` has passed, and sends
whatever both return, in order. Each role has one transition table, `(state, event type) ->
(handler, states it may lead to)`: a remote event that is not in the table is a stale or
duplicated message on a lossy link and is ignored; a local call that is not in it raises
`LocalProtocolError`. A failed operation ends in state FAILED with the exception in `error`
(`RemoteProtocolError` for an error ACK or a peer breaking the protocol, `TransferTimeout` when
a step got no answer); `result()` raises it.

Timing. The spec asks for a 1500 ms timeout per step and at most 5 retries. A fixed 1500 ms makes a
lossy link crawl (every lost message costs 1.5 s), so timeouts adapt to the measured round-trip
time (RFC 6298 smoothing, Karn's rule: no samples from re-sent messages) and never exceed
`TransferConfig.timeout_s`. The give-up rule is the spec's in time: a step fails when it has
gone (1 + retries) x timeout_s without progress (9 s by default), which is exactly when the fixed
schedule would have given up; the adaptive timer only re-sends earlier within that budget. With
`adaptive=False` and `window=1` the machines follow the spec's fixed schedule literally.

Downloads are pipelined (`window` requests in flight; items may arrive in any order and each is
re-requested on its own timer). Serving vehicles answer every request independently (ArduPilot
and PX4 do), so this works against them; `window=1` gives the spec's one-at-a-time exchange.
Uploads stay one item per request: the vehicle drives them.

Wire values: params and z are float32 on the wire; `to_wire` rounds a `MissionItem` the way the
wire will, so a readback compares exactly.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.errors import LocalProtocolError, RemoteProtocolError, TransferTimeout
from mission.items import MISSION_TYPE_MISSION, MissionItem, first_difference
from mission.progress import Progress, ProgressCallback, no_progress

log = logging.getLogger(__name__)

#: A decoded pymavlink message (the dialect's message classes share no useful static type).
Message = Any

#: mavlink.io Mission Protocol, "Timeouts and Retries": default timeout 1500 ms, retries (max) 5.
SPEC_TIMEOUT_S = 1.5
SPEC_RETRIES = 5

#: MAVLink component ids (common.xml MAV_COMPONENT): the GCS speaks as a mission planner.
GCS_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1

MISSION_TYPE_FENCE = mavlink.MAV_MISSION_TYPE_FENCE
MISSION_TYPE_RALLY = mavlink.MAV_MISSION_TYPE_RALLY
MISSION_TYPE_ALL = mavlink.MAV_MISSION_TYPE_ALL  # only meaningful for MISSION_CLEAR_ALL

ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
ERROR = mavlink.MAV_MISSION_ERROR
UNSUPPORTED_FRAME = mavlink.MAV_MISSION_UNSUPPORTED_FRAME
UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED
NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
INVALID = mavlink.MAV_MISSION_INVALID
INVALID_PARAM1 = mavlink.MAV_MISSION_INVALID_PARAM1  # ... PARAM4 = 9, PARAM5_X = 10, PARAM6_Y = 11
INVALID_PARAM5_X = mavlink.MAV_MISSION_INVALID_PARAM5_X
INVALID_PARAM6_Y = mavlink.MAV_MISSION_INVALID_PARAM6_Y
INVALID_PARAM7 = mavlink.MAV_MISSION_INVALID_PARAM7
INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
DENIED = mavlink.MAV_MISSION_DENIED
OPERATION_CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED

#: Every MAV_MISSION_RESULT error code (all but ACCEPTED), from the dialect itself.
ERROR_RESULTS = tuple(
    code for code in sorted(mavlink.enums["MAV_MISSION_RESULT"]) if code not in (ACCEPTED, mavlink.MAV_MISSION_RESULT_ENUM_END)
)

#: Frames a vehicle accepts by default: the global ones mission items use, and MAV_FRAME_MISSION
#: for commands without a position. Local frames are not flown by ArduPilot or PX4 missions.
GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
SUPPORTED_FRAMES = GLOBAL_FRAMES | {mavlink.MAV_FRAME_MISSION}

_MAX_COUNT = 0xFFFF  # MISSION_COUNT.count is a uint16
_FLOAT32_MAX = 3.4028234663852886e38


def result_name(code: int) -> str:
    """`MAV_MISSION_NO_SPACE (4)` for a MAV_MISSION_RESULT code, as error messages name it."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    if entry is None or code == mavlink.MAV_MISSION_RESULT_ENUM_END:
        return f"unknown MAV_MISSION_RESULT ({code})"
    return f"{entry.name} ({code})"


def _float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def to_wire(item: MissionItem) -> MissionItem:
    """The item as it will come back from the wire: params and z rounded to float32.

    Raises LocalProtocolError for a value float32 cannot carry (beyond +-3.4e38)."""
    try:
        return replace(
            item,
            param1=_float32(item.param1),
            param2=_float32(item.param2),
            param3=_float32(item.param3),
            param4=_float32(item.param4),
            z=_float32(item.z),
        )
    except (OverflowError, struct.error) as exc:
        raise LocalProtocolError(f"item {item.seq}: a parameter does not fit MAVLink's float32 ({exc})") from exc


def default_item_check(item: MissionItem) -> int:
    """What a vehicle answers to one uploaded item: ACCEPTED or the MAV_MISSION_RESULT naming the
    problem (unsupported frame, infinite parameter, latitude/longitude out of range). NaN
    parameters are accepted: MAVLink uses NaN for "keep the current value"."""
    if item.frame not in SUPPORTED_FRAMES:
        return UNSUPPORTED_FRAME
    for index, value in enumerate((item.param1, item.param2, item.param3, item.param4)):
        if math.isinf(value):
            return INVALID_PARAM1 + index
    if item.frame in GLOBAL_FRAMES and item.is_nav:
        if not -900_000_000 <= item.x <= 900_000_000:
            return INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return INVALID_PARAM6_Y
        if not math.isfinite(item.z):
            return INVALID_PARAM7
    return ACCEPTED


# --------------------------------------------------------------------------------------------
# Configuration and round-trip time


@dataclass(frozen=True, kw_only=True)
class TransferConfig:
    """Timing of both roles. `timeout_s` is the spec's per-step timeout and the ceiling of every
    adaptive one; a step fails after `give_up_s` = (1 + retries) x timeout_s without progress.
    `min_timeout_s` is the floor of the adaptive timeout (scheduling jitter on a loaded machine
    is a few ms); `backoff_limit` caps how much consecutive timeouts of one step stretch it;
    `window` is the number of download requests in flight."""

    timeout_s: float = SPEC_TIMEOUT_S
    retries: int = SPEC_RETRIES
    adaptive: bool = True
    min_timeout_s: float = 0.01
    backoff_limit: float = 4.0
    window: int = 16

    def __post_init__(self) -> None:
        if not self.timeout_s > 0:
            raise LocalProtocolError(f"timeout must be positive, got {self.timeout_s} s")
        if self.retries < 0:
            raise LocalProtocolError(f"retries must be >= 0, got {self.retries}")
        if not 0 < self.min_timeout_s:
            raise LocalProtocolError(f"minimum timeout must be positive, got {self.min_timeout_s} s")
        if self.window < 1:
            raise LocalProtocolError(f"window must be >= 1, got {self.window}")
        if self.backoff_limit < 1:
            raise LocalProtocolError(f"backoff limit must be >= 1, got {self.backoff_limit}")

    @property
    def give_up_s(self) -> float:
        return (1 + self.retries) * self.timeout_s


#: The spec literally: fixed 1500 ms timeouts, one request at a time.
SPEC_CONFIG = TransferConfig(adaptive=False, window=1)


class RttEstimator:
    """Smoothed round-trip time after RFC 6298 (alpha 1/8, beta 1/4, RTO = SRTT + 4 RTTVAR).

    Until the first sample, or with adaptive timing off, the timeout is the spec's fixed one."""

    def __init__(self, config: TransferConfig) -> None:
        self.config = config
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0
        self.samples = 0

    def sample(self, rtt_s: float) -> None:
        rtt_s = max(rtt_s, 0.0)
        if self.srtt_s is None:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2
        else:
            self.rttvar_s = 0.75 * self.rttvar_s + 0.25 * abs(self.srtt_s - rtt_s)
            self.srtt_s = 0.875 * self.srtt_s + 0.125 * rtt_s
        self.samples += 1

    def timeout_s(self, attempt: int = 0) -> float:
        """Timeout for the `attempt`-th consecutive re-send of one step (0: the first send)."""
        cfg = self.config
        if not cfg.adaptive or self.srtt_s is None:
            return cfg.timeout_s
        base = min(max(self.srtt_s + 4 * self.rttvar_s, cfg.min_timeout_s), cfg.timeout_s)
        return min(cfg.timeout_s, base * min(2.0**attempt, cfg.backoff_limit))


# --------------------------------------------------------------------------------------------
# Events


@dataclass(frozen=True, kw_only=True)
class Peer:
    """A MAVLink endpoint: system and component id."""

    system: int
    component: int

    def __str__(self) -> str:
        return f"{self.system}/{self.component}"


@dataclass(frozen=True, kw_only=True)
class Event:
    """A mission-protocol message as the state machines see it: who sent it, for which type."""

    peer: Peer
    mission_type: int = MISSION_TYPE_MISSION


@dataclass(frozen=True, kw_only=True)
class Count(Event):
    count: int


@dataclass(frozen=True, kw_only=True)
class Request(Event):
    seq: int
    legacy: bool = False  # deprecated MISSION_REQUEST (ArduPilot still sends it)


@dataclass(frozen=True, kw_only=True)
class Item(Event):
    item: MissionItem


@dataclass(frozen=True, kw_only=True)
class Ack(Event):
    result: int


@dataclass(frozen=True, kw_only=True)
class RequestList(Event):
    pass


@dataclass(frozen=True, kw_only=True)
class ClearAll(Event):
    pass


@dataclass(frozen=True, kw_only=True)
class Timer:
    """Local: the current step's deadline has passed."""


@dataclass(frozen=True, kw_only=True)
class Upload:
    """Local: start an upload of `items` (seq 0..n-1)."""

    items: tuple[MissionItem, ...]
    mission_type: int = MISSION_TYPE_MISSION


@dataclass(frozen=True, kw_only=True)
class Download:
    """Local: start a download."""

    mission_type: int = MISSION_TYPE_MISSION


@dataclass(frozen=True, kw_only=True)
class Clear:
    """Local: clear the vehicle's mission."""

    mission_type: int = MISSION_TYPE_MISSION


@dataclass(frozen=True, kw_only=True)
class Cancel:
    """Local: abandon the current operation and tell the peer (OPERATION_CANCELLED)."""


_LOCAL_EVENTS = (Upload, Download, Clear, Cancel)

MISSION_MESSAGE_TYPES = frozenset(
    {
        "MISSION_COUNT",
        "MISSION_REQUEST",
        "MISSION_REQUEST_INT",
        "MISSION_ITEM",
        "MISSION_ITEM_INT",
        "MISSION_ACK",
        "MISSION_REQUEST_LIST",
        "MISSION_CLEAR_ALL",
    }
)


def decode(msg: Message, *, own_system: int, own_component: int) -> Event | None:
    """The event a pymavlink message carries, or None when it is no mission-protocol message or is
    addressed to someone else (target 0 counts as a broadcast)."""
    kind = msg.get_type()
    if kind not in MISSION_MESSAGE_TYPES:
        return None
    if msg.target_system not in (0, own_system) or msg.target_component not in (0, own_component):
        return None
    peer = Peer(system=msg.get_srcSystem(), component=msg.get_srcComponent())
    mission_type = int(getattr(msg, "mission_type", MISSION_TYPE_MISSION))
    if kind == "MISSION_COUNT":
        return Count(peer=peer, mission_type=mission_type, count=int(msg.count))
    if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
        return Request(peer=peer, mission_type=mission_type, seq=int(msg.seq), legacy=kind == "MISSION_REQUEST")
    if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
        return Item(peer=peer, mission_type=mission_type, item=MissionItem.from_mavlink(msg))
    if kind == "MISSION_ACK":
        return Ack(peer=peer, mission_type=mission_type, result=int(msg.type))
    if kind == "MISSION_REQUEST_LIST":
        return RequestList(peer=peer, mission_type=mission_type)
    return ClearAll(peer=peer, mission_type=mission_type)


def _ack(peer: Peer, result: int, mission_type: int) -> Message:
    return mavlink.MAVLink_mission_ack_message(peer.system, peer.component, result, mission_type)


def _request(peer: Peer, seq: int, mission_type: int, *, legacy: bool = False) -> Message:
    cls = mavlink.MAVLink_mission_request_message if legacy else mavlink.MAVLink_mission_request_int_message
    return cls(peer.system, peer.component, seq, mission_type)


@dataclass(frozen=True, kw_only=True)
class TransferResult:
    """A finished GCS operation: the items (sent or received), re-sends, time, smoothed RTT."""

    operation: str  # "upload", "download" or "clear"
    mission_type: int
    items: tuple[MissionItem, ...]
    retries: int
    duration_s: float
    rtt_s: float | None


Handler = tuple[str, frozenset[Any]]


# --------------------------------------------------------------------------------------------
# GCS role


class ClientState(Enum):
    IDLE = "idle"
    SENT_COUNT = "sent MISSION_COUNT"
    UPLOADING = "uploading"
    SENT_LIST = "sent MISSION_REQUEST_LIST"
    DOWNLOADING = "downloading"
    CLEARING = "clearing"
    DONE = "done"
    FAILED = "failed"


_C = ClientState
_CLIENT_ACTIVE = frozenset({_C.SENT_COUNT, _C.UPLOADING, _C.SENT_LIST, _C.DOWNLOADING, _C.CLEARING})


def _client_table() -> dict[tuple[ClientState, type], Handler]:
    table: dict[tuple[ClientState, type], Handler] = {}
    for start in (_C.IDLE, _C.DONE, _C.FAILED):
        table[(start, Upload)] = ("_start_upload", frozenset({_C.SENT_COUNT}))
        table[(start, Download)] = ("_start_download", frozenset({_C.SENT_LIST}))
        table[(start, Clear)] = ("_start_clear", frozenset({_C.CLEARING}))
    upload_states = frozenset({_C.SENT_COUNT, _C.UPLOADING, _C.DONE, _C.FAILED})
    table[(_C.SENT_COUNT, Request)] = ("_upload_request", upload_states)
    table[(_C.UPLOADING, Request)] = ("_upload_request", upload_states)
    table[(_C.SENT_COUNT, Ack)] = ("_upload_ack", upload_states)
    table[(_C.UPLOADING, Ack)] = ("_upload_ack", upload_states)
    table[(_C.SENT_LIST, Count)] = ("_download_count", frozenset({_C.DOWNLOADING, _C.DONE}))
    table[(_C.DOWNLOADING, Item)] = ("_download_item", frozenset({_C.DOWNLOADING, _C.DONE}))
    table[(_C.SENT_LIST, Ack)] = ("_download_ack", frozenset({_C.SENT_LIST, _C.FAILED}))
    table[(_C.DOWNLOADING, Ack)] = ("_download_ack", frozenset({_C.DOWNLOADING, _C.FAILED}))
    table[(_C.CLEARING, Ack)] = ("_clear_ack", frozenset({_C.CLEARING, _C.DONE, _C.FAILED}))
    for state in _CLIENT_ACTIVE:
        table[(state, Timer)] = ("_on_timer", frozenset({state, _C.FAILED}))
        table[(state, Cancel)] = ("_cancel", frozenset({_C.FAILED}))
    return table


class _TableMachine:
    """What both roles share: a transition taken from a table entry, with the state the handler
    returns checked against the entry's allowed set, and the messages it queued handed back."""

    state: Any
    _out: list[Message]

    def _take(self, entry: tuple[str, frozenset[Any]], event: Any, now_s: float) -> list[Message]:
        name, allowed = entry
        new_state = getattr(self, name)(event, now_s)
        if new_state not in allowed:  # the table is the specification; leaving it is a bug here
            raise AssertionError(f"{name} went from {self.state} to {new_state}, table allows {set(allowed)}")
        self.state = new_state
        out, self._out = self._out, []
        return out

    def _send(self, msg: Message) -> None:
        self._out.append(msg)


class MissionClient(_TableMachine):
    """The GCS side of the mission protocol against one vehicle (`target_system/component`).

    Start an operation with `upload`, `download` or `clear` (each returns the messages to send),
    then feed `receive` and `poll` until `done`; `result()` returns a `TransferResult` or raises
    the operation's error. The round-trip estimate carries over between operations, so a
    readback right after an upload starts with tight timeouts."""

    TRANSITIONS = _client_table()

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int = AUTOPILOT_COMPONENT,
        own_system: int = 255,
        own_component: int = GCS_COMPONENT,
        config: TransferConfig = TransferConfig(),
        progress: ProgressCallback = no_progress,
    ) -> None:
        self.target = Peer(system=target_system, component=target_component)
        self.own_system, self.own_component = own_system, own_component
        self.config = config
        self.progress = progress
        self.rtt = RttEstimator(config)
        self.state = ClientState.IDLE
        self.error: Exception | None = None
        self.retries = 0
        self._operation = ""
        self._mission_type = MISSION_TYPE_MISSION
        self._out: list[Message] = []
        self._result: TransferResult | None = None
        self._started_s = 0.0
        self._progress_s = 0.0
        self._deadline_s: float | None = None
        self._attempt = 0
        # upload
        self._items: tuple[MissionItem, ...] = ()
        self._highest = -1  # highest seq the vehicle has requested
        self._last_sent_seq = -1  # the item we sent last (-1: MISSION_COUNT)
        self._last_send_s = 0.0
        self._last_send_once = True  # Karn: only an answer to a message sent once is an RTT sample
        self._duplicates = 0  # items sent again that the vehicle may already have had
        # download
        self._count = 0
        self._received: dict[int, MissionItem] = {}
        self._outstanding: dict[int, list[float]] = {}  # seq -> [first send s, last send s, sends]
        self._next_seq = 0

    # -- public API --------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self.state in (ClientState.DONE, ClientState.FAILED)

    @property
    def busy(self) -> bool:
        return self.state in _CLIENT_ACTIVE

    @property
    def next_deadline_s(self) -> float | None:
        """When `poll` next has work to do (None when idle or finished)."""
        return self._deadline_s if self.busy else None

    def upload(self, items: Sequence[MissionItem], now_s: float, *, mission_type: int = MISSION_TYPE_MISSION) -> list[Message]:
        return self._process(Upload(items=tuple(items), mission_type=mission_type), now_s)

    def download(self, now_s: float, *, mission_type: int = MISSION_TYPE_MISSION) -> list[Message]:
        return self._process(Download(mission_type=mission_type), now_s)

    def clear(self, now_s: float, *, mission_type: int = MISSION_TYPE_MISSION) -> list[Message]:
        return self._process(Clear(mission_type=mission_type), now_s)

    def cancel(self, now_s: float) -> list[Message]:
        return self._process(Cancel(), now_s) if self.busy else []

    def receive(self, msg: Message, now_s: float) -> list[Message]:
        event = decode(msg, own_system=self.own_system, own_component=self.own_component)
        if event is None or not self._from_target(event.peer):
            return []
        return self._process(event, now_s)

    def poll(self, now_s: float) -> list[Message]:
        if self.busy and self._deadline_s is not None and now_s >= self._deadline_s:
            return self._process(Timer(), now_s)
        return []

    def result(self) -> TransferResult:
        if self.state is ClientState.FAILED:
            assert self.error is not None
            raise self.error
        if self._result is None:
            raise LocalProtocolError(f"no finished operation (state: {self.state.value})")
        return self._result

    # -- machinery ---------------------------------------------------------------------------

    def _from_target(self, peer: Peer) -> bool:
        return peer.system == self.target.system and self.target.component in (0, peer.component)

    def _process(self, event: Any, now_s: float) -> list[Message]:
        entry = self.TRANSITIONS.get((self.state, type(event)))
        if entry is None:
            if isinstance(event, _LOCAL_EVENTS):
                raise LocalProtocolError(f"cannot {type(event).__name__.lower()} while {self.state.value}")
            log.debug("client %s: ignored %s while %s", self.target, type(event).__name__, self.state.value)
            return []
        if isinstance(event, Event) and event.mission_type != self._mission_type:
            log.debug("client %s: ignored %s for mission type %d", self.target, type(event).__name__, event.mission_type)
            return []
        return self._take(entry, event, now_s)

    def _fail(self, exc: Exception) -> ClientState:
        self.error = exc
        self._deadline_s = None
        log.info("client %s: %s failed: %s", self.target, self._operation, exc)
        return ClientState.FAILED

    def _finish(self, items: tuple[MissionItem, ...], now_s: float) -> ClientState:
        self._result = TransferResult(
            operation=self._operation,
            mission_type=self._mission_type,
            items=items,
            retries=self.retries,
            duration_s=now_s - self._started_s,
            rtt_s=self.rtt.srtt_s,
        )
        self._deadline_s = None
        return ClientState.DONE

    def _begin(self, operation: str, mission_type: int, now_s: float) -> None:
        self._operation = operation
        self._mission_type = mission_type
        self.error = None
        self._result = None
        self.retries = 0
        self._started_s = self._progress_s = now_s
        self._attempt = 0

    def _arm_timer(self, now_s: float, *, factor: float = 1.0) -> None:
        deadline = now_s + min(self.config.timeout_s, factor * self.rtt.timeout_s(self._attempt))
        # never later than the moment the step must be given up
        self._deadline_s = min(deadline, self._progress_s + self.config.give_up_s)

    def _give_up_due(self, now_s: float) -> bool:
        return now_s - self._progress_s >= self.config.give_up_s - 1e-9

    def _timeout(self, step: str) -> TransferTimeout:
        return TransferTimeout(
            f"{self._operation}: no {step} within {self.config.give_up_s:.1f} s "
            f"({self.config.retries} retries of {self.config.timeout_s * 1000:.0f} ms; {self.retries} re-sends)"
        )

    def _report(self, step: int, total: int) -> None:
        self.progress(Progress(stage=self._operation, step=step, total=total, message=f"{self._operation} {step}/{total}"))

    # -- upload ------------------------------------------------------------------------------

    def _start_upload(self, ev: Upload, now_s: float) -> ClientState:
        if len(ev.items) > _MAX_COUNT:
            raise LocalProtocolError(f"a mission holds at most {_MAX_COUNT} items, got {len(ev.items)}")
        for index, item in enumerate(ev.items):
            if item.seq != index:
                raise LocalProtocolError(f"item {index} has seq {item.seq}: items must be numbered 0..n-1 in order")
            if not all(abs(v) <= _FLOAT32_MAX or not math.isfinite(v) for v in (item.param1, item.param2, item.param3, item.param4, item.z)):
                to_wire(item)  # raises, naming the item
        self._begin("upload", ev.mission_type, now_s)
        self._items = tuple(i if i.mission_type == ev.mission_type else replace(i, mission_type=ev.mission_type) for i in ev.items)
        self._highest = -1
        self._last_sent_seq = -1
        self._duplicates = 0
        self._send_count(now_s)
        self._arm_timer(now_s)
        self._report(0, len(self._items))
        return ClientState.SENT_COUNT

    def _send_count(self, now_s: float, *, resend: bool = False) -> None:
        self._send(mavlink.MAVLink_mission_count_message(self.target.system, self.target.component, len(self._items), self._mission_type))
        self._note_send(now_s, resend)

    def _note_send(self, now_s: float, resend: bool) -> None:
        if resend:
            self._last_send_once = False
        else:
            self._last_send_s, self._last_send_once = now_s, True

    def _upload_request(self, ev: Request, now_s: float) -> ClientState:
        count = len(self._items)
        if not 0 <= ev.seq < count:
            self._send(_ack(self.target, INVALID_SEQUENCE, self._mission_type))
            return self._fail(RemoteProtocolError(f"upload: vehicle requested item {ev.seq} of a {count}-item mission"))
        if ev.seq == self._highest + 1:
            # the answer to what we sent last: an RTT sample if that went out once (Karn)
            if self._last_send_once:
                self.rtt.sample(now_s - self._last_send_s)
            self._highest = ev.seq
            self._progress_s = now_s
            self._attempt = 0
            self._report(ev.seq, count)
            resend = False
        else:
            resend = ev.seq <= self._last_sent_seq  # a re-request: the vehicle lost our item
            self._duplicates += resend
        self._send(self._items[ev.seq].to_mavlink(self.target.system, self.target.component))
        if ev.seq >= self._last_sent_seq:
            self._last_sent_seq = ev.seq
            self._note_send(now_s, resend)
        # The vehicle drives an upload and re-requests on its own timer; ours, twice as long,
        # only matters when the vehicle's answer (the next request or the final ACK) is lost.
        self._arm_timer(now_s, factor=2.0)
        return ClientState.UPLOADING

    def _upload_ack(self, ev: Ack, now_s: float) -> ClientState:
        count = len(self._items)
        if ev.result == ACCEPTED:
            if count == 0 or self._highest == count - 1:
                self._report(count, count)
                return self._finish(self._items, now_s)
            # An ACCEPTED before the vehicle asked for every item can only be a stale ACK from an
            # earlier operation: taking it would report a partial mission as uploaded.
            log.debug("client %s: ignored ACCEPTED after item %d of %d", self.target, self._highest, count)
            return self.state
        if ev.result == INVALID_SEQUENCE and self._duplicates > 0:
            # ArduPilot answers an item it did not ask for (our re-send crossing its next request)
            # with INVALID_SEQUENCE and goes on waiting for the one it asked for: one such answer
            # per duplicate sent is not a refusal.
            self._duplicates -= 1
            log.debug("client %s: ignored INVALID_SEQUENCE after a re-sent item", self.target)
            return self.state
        where = "after MISSION_COUNT" if self._highest < 0 else f"at item {self._highest} of {count}"
        return self._fail(RemoteProtocolError(f"upload: vehicle answered {result_name(ev.result)} {where}"))

    # -- download ----------------------------------------------------------------------------

    def _start_download(self, ev: Download, now_s: float) -> ClientState:
        self._begin("download", ev.mission_type, now_s)
        self._received = {}
        self._outstanding = {}
        self._next_seq = 0
        self._count = 0
        self._send_list(now_s)
        self._arm_timer(now_s)
        return ClientState.SENT_LIST

    def _send_list(self, now_s: float, *, resend: bool = False) -> None:
        self._send(mavlink.MAVLink_mission_request_list_message(self.target.system, self.target.component, self._mission_type))
        self._note_send(now_s, resend)

    def _download_count(self, ev: Count, now_s: float) -> ClientState:
        if self._last_send_once:
            self.rtt.sample(now_s - self._last_send_s)
        self._count = ev.count
        self._progress_s = now_s
        self._attempt = 0
        if ev.count == 0:
            self._send(_ack(self.target, ACCEPTED, self._mission_type))
            return self._finish((), now_s)
        self._report(0, ev.count)
        self._fill_window(now_s)
        self._arm_download_timer()
        return ClientState.DOWNLOADING

    def _fill_window(self, now_s: float) -> None:
        window = self.config.window
        while len(self._outstanding) < window and self._next_seq < self._count:
            seq = self._next_seq
            self._send(_request(self.target, seq, self._mission_type))
            self._outstanding[seq] = [now_s, now_s, 1.0]
            self._next_seq += 1

    def _arm_download_timer(self) -> None:
        deadlines = [last + self.rtt.timeout_s(int(sends) - 1) for _, last, sends in self._outstanding.values()]
        give_up = self._progress_s + self.config.give_up_s
        self._deadline_s = min([give_up, *deadlines])

    def _download_item(self, ev: Item, now_s: float) -> ClientState:
        seq = ev.item.seq
        record = self._outstanding.pop(seq, None)
        if record is None:  # a duplicate, or not ours to take: only requested items count
            return ClientState.DOWNLOADING
        first_s, _, sends = record
        if sends == 1:
            self.rtt.sample(now_s - first_s)
        self._received[seq] = ev.item
        self._progress_s = now_s
        self._report(len(self._received), self._count)
        if len(self._received) == self._count:
            self._send(_ack(self.target, ACCEPTED, self._mission_type))
            items = tuple(self._received[i] for i in range(self._count))
            return self._finish(items, now_s)
        self._fill_window(now_s)
        self._arm_download_timer()
        return ClientState.DOWNLOADING

    def _download_ack(self, ev: Ack, now_s: float) -> ClientState:
        if ev.result == ACCEPTED:  # vehicles do not send this during a download; stale
            return self.state
        where = "to MISSION_REQUEST_LIST" if self.state is ClientState.SENT_LIST else f"after {len(self._received)} of {self._count} items"
        return self._fail(RemoteProtocolError(f"download: vehicle answered {result_name(ev.result)} {where}"))

    # -- clear -------------------------------------------------------------------------------

    def _start_clear(self, ev: Clear, now_s: float) -> ClientState:
        self._begin("clear", ev.mission_type, now_s)
        self._send_clear(now_s)
        self._arm_timer(now_s)
        return ClientState.CLEARING

    def _send_clear(self, now_s: float, *, resend: bool = False) -> None:
        self._send(mavlink.MAVLink_mission_clear_all_message(self.target.system, self.target.component, self._mission_type))
        self._note_send(now_s, resend)

    def _clear_ack(self, ev: Ack, now_s: float) -> ClientState:
        if self._last_send_once:
            self.rtt.sample(now_s - self._last_send_s)
        if ev.result == ACCEPTED:
            return self._finish((), now_s)
        return self._fail(RemoteProtocolError(f"clear: vehicle answered {result_name(ev.result)}"))

    # -- timers and cancel -------------------------------------------------------------------

    def _on_timer(self, ev: Timer, now_s: float) -> ClientState:
        state = self.state
        if state is ClientState.DOWNLOADING:
            return self._download_timer(now_s)
        if self._give_up_due(now_s):
            if state is ClientState.SENT_COUNT:
                step = "MISSION_REQUEST for item 0 after MISSION_COUNT"
            elif state is ClientState.UPLOADING:
                count = len(self._items)
                step = "MISSION_ACK after the last item" if self._highest == count - 1 else f"MISSION_REQUEST for item {self._highest + 1} of {count}"
            elif state is ClientState.SENT_LIST:
                step = "MISSION_COUNT after MISSION_REQUEST_LIST"
            else:
                step = "MISSION_ACK after MISSION_CLEAR_ALL"
            return self._fail(self._timeout(step))
        self.retries += 1
        self._attempt += 1
        if state is ClientState.SENT_COUNT:
            self._send_count(now_s, resend=True)
        elif state is ClientState.UPLOADING:
            self._send(self._items[self._last_sent_seq].to_mavlink(self.target.system, self.target.component))
            self._duplicates += 1
            self._note_send(now_s, True)
            self._arm_timer(now_s, factor=2.0)
            return state
        elif state is ClientState.SENT_LIST:
            self._send_list(now_s, resend=True)
        else:
            self._send_clear(now_s, resend=True)
        self._arm_timer(now_s)
        return state

    def _download_timer(self, now_s: float) -> ClientState:
        if self._give_up_due(now_s):
            missing = min(self._outstanding) if self._outstanding else self._next_seq
            return self._fail(self._timeout(f"MISSION_ITEM_INT for item {missing} of {self._count}"))
        for seq, record in self._outstanding.items():
            _, last_s, sends = record
            if now_s >= last_s + self.rtt.timeout_s(int(sends) - 1):
                self._send(_request(self.target, seq, self._mission_type))
                record[1], record[2] = now_s, sends + 1
                self.retries += 1
        self._arm_download_timer()
        return ClientState.DOWNLOADING

    def _cancel(self, ev: Cancel, now_s: float) -> ClientState:
        self._send(_ack(self.target, OPERATION_CANCELLED, self._mission_type))
        return self._fail(LocalProtocolError(f"{self._operation} cancelled"))


# --------------------------------------------------------------------------------------------
# Vehicle role


class ServerState(Enum):
    IDLE = "idle"
    RECEIVING = "receiving an upload"


@dataclass(kw_only=True)
class _Session:
    """The upload in progress (mutable, private to MissionServer)."""

    peer: Peer
    mission_type: int
    count: int
    items: list[MissionItem]
    last_request_s: float
    sends: int
    progress_s: float

    @property
    def expected(self) -> int:
        return len(self.items)


@dataclass(frozen=True, kw_only=True)
class ServerStats:
    """What a vehicle's mission protocol has done, for logs and tests."""

    uploads_accepted: int
    uploads_failed: int
    denied: int
    downloads_served: int
    retries: int


_S = ServerState


def _server_table() -> dict[tuple[ServerState, type], Handler]:
    both = frozenset({_S.IDLE, _S.RECEIVING})
    idle = frozenset({_S.IDLE})
    receiving = frozenset({_S.RECEIVING})
    return {
        (_S.IDLE, Count): ("_begin_upload", both),
        (_S.RECEIVING, Count): ("_count_while_receiving", both),
        (_S.RECEIVING, Item): ("_upload_item", both),
        (_S.IDLE, Item): ("_stray_item", idle),
        (_S.RECEIVING, Ack): ("_ack_while_receiving", both),
        (_S.IDLE, Ack): ("_download_ack", idle),
        (_S.IDLE, RequestList): ("_serve_list", idle),
        (_S.RECEIVING, RequestList): ("_list_while_receiving", both),
        (_S.IDLE, Request): ("_serve_item", idle),
        (_S.RECEIVING, Request): ("_serve_item", receiving),
        (_S.IDLE, ClearAll): ("_clear", idle),
        (_S.RECEIVING, ClearAll): ("_clear_while_receiving", both),
        (_S.RECEIVING, Timer): ("_upload_timer", both),
    }


MissionChanged = Callable[[int, tuple[MissionItem, ...], float], None]


class MissionServer(_TableMachine):
    """The vehicle side: stores one mission per mission type, receives uploads, serves downloads.

    - An upload is staged and replaces the stored mission only once every item has arrived and
      passed `check_item`; any failure (error ACK, timeout, cancel) leaves the old one.
    - One upload at a time: another GCS's MISSION_COUNT, items or MISSION_CLEAR_ALL meanwhile
      get MISSION_ACK DENIED.
    - A download is served from a snapshot taken at MISSION_REQUEST_LIST, so a GCS reading back
      never sees a mix of an old and a new mission. Requests are answered one by one, whatever
      their order (pipelined readback), and the deprecated MISSION_REQUEST gets MISSION_ITEM_INT.
    - Every answer is addressed to the sender's system/component.
    - While `booting` is set, MISSION_COUNT gets NO_SPACE, as ArduPilot answers in BOOT.
    - `legacy_requests` asks for items with the deprecated MISSION_REQUEST, as ArduPilot does.
    - `on_change(mission_type, items, now_s)` runs whenever a stored mission is replaced.
    - `keep(items)` is what the vehicle makes of an accepted mission before storing it (and so
      serving it back): identity by default; ArduPilot's is `mission.readback.ardupilot_readback`.
      Only missions (MISSION_TYPE_MISSION) go through it.
    """

    TRANSITIONS = _server_table()

    def __init__(
        self,
        *,
        system: int,
        component: int = AUTOPILOT_COMPONENT,
        config: TransferConfig = TransferConfig(),
        capacity: int = _MAX_COUNT,
        mission_types: frozenset[int] = frozenset({MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY}),
        check_item: Callable[[MissionItem], int] = default_item_check,
        legacy_requests: bool = False,
        on_change: MissionChanged | None = None,
        keep: Callable[[tuple[MissionItem, ...]], tuple[MissionItem, ...]] | None = None,
    ) -> None:
        self.system, self.component = system, component
        self.config = config
        self.capacity = capacity
        self.mission_types = mission_types
        self.check_item = check_item
        self.legacy_requests = legacy_requests
        self.on_change = on_change
        self.keep = keep
        self.booting = False
        self.current_seq = 0  # reported as `current` on download; the flight model moves it
        self.state = ServerState.IDLE
        self._missions: dict[int, tuple[MissionItem, ...]] = {t: () for t in mission_types}
        self._session: _Session | None = None
        self._rtt: dict[Peer, RttEstimator] = {}
        self._snapshots: dict[tuple[Peer, int], tuple[MissionItem, ...]] = {}
        self._completed: dict[Peer, tuple[int, tuple[MissionItem, ...]]] = {}
        self._out: list[Message] = []
        self._accepted = self._failed = self._denied = self._served = self._retries = 0

    # -- public API --------------------------------------------------------------------------

    def mission(self, mission_type: int = MISSION_TYPE_MISSION) -> tuple[MissionItem, ...]:
        """The stored (accepted) mission of a type."""
        return self._missions.get(mission_type, ())

    def set_mission(self, items: Sequence[MissionItem], *, mission_type: int = MISSION_TYPE_MISSION) -> None:
        """Load a mission directly (a vehicle that boots with one stored)."""
        self._missions[mission_type] = self._kept(mission_type, tuple(items))

    @property
    def stats(self) -> ServerStats:
        return ServerStats(
            uploads_accepted=self._accepted,
            uploads_failed=self._failed,
            denied=self._denied,
            downloads_served=self._served,
            retries=self._retries,
        )

    @property
    def next_deadline_s(self) -> float | None:
        session = self._session
        if session is None:
            return None
        rtt = self._estimator(session.peer)
        deadline = session.last_request_s + rtt.timeout_s(session.sends - 1)
        return min(deadline, session.progress_s + self.config.give_up_s)

    def receive(self, msg: Message, now_s: float) -> list[Message]:
        event = decode(msg, own_system=self.system, own_component=self.component)
        if event is None:
            return []
        return self._process(event, now_s)

    def poll(self, now_s: float) -> list[Message]:
        deadline = self.next_deadline_s
        if deadline is not None and now_s >= deadline:
            return self._process(Timer(), now_s)
        return []

    # -- machinery ---------------------------------------------------------------------------

    def _process(self, event: Any, now_s: float) -> list[Message]:
        entry = self.TRANSITIONS.get((self.state, type(event)))
        if entry is None:
            log.debug("server %d: ignored %s while %s", self.system, type(event).__name__, self.state.value)
            return []
        return self._take(entry, event, now_s)

    def _estimator(self, peer: Peer) -> RttEstimator:
        rtt = self._rtt.get(peer)
        if rtt is None:
            rtt = self._rtt[peer] = RttEstimator(self.config)
        return rtt

    def _deny(self, ev: Event) -> ServerState:
        self._denied += 1
        self._send(_ack(ev.peer, DENIED, ev.mission_type))
        return self.state

    def _end_session(self, *, failed: bool) -> ServerState:
        if failed:
            self._failed += 1
        self._session = None
        return ServerState.IDLE

    def _request_next(self, session: _Session, now_s: float, *, resend: bool) -> None:
        self._send(_request(session.peer, session.expected, session.mission_type, legacy=self.legacy_requests))
        session.last_request_s = now_s
        session.sends = session.sends + 1 if resend else 1

    # -- upload ------------------------------------------------------------------------------

    def _begin_upload(self, ev: Count, now_s: float) -> ServerState:
        self._completed.pop(ev.peer, None)
        if ev.mission_type not in self.mission_types:
            self._send(_ack(ev.peer, UNSUPPORTED, ev.mission_type))
            return ServerState.IDLE
        if self.booting or ev.count > self.capacity:
            self._send(_ack(ev.peer, NO_SPACE, ev.mission_type))
            return ServerState.IDLE
        if ev.count == 0:  # the spec: uploading an empty mission clears it
            self._replace(ev.mission_type, (), now_s)
            self._send(_ack(ev.peer, ACCEPTED, ev.mission_type))
            return ServerState.IDLE
        session = _Session(
            peer=ev.peer, mission_type=ev.mission_type, count=ev.count, items=[], last_request_s=now_s, sends=0, progress_s=now_s
        )
        self._session = session
        self._request_next(session, now_s, resend=False)
        return ServerState.RECEIVING

    def _count_while_receiving(self, ev: Count, now_s: float) -> ServerState:
        session = self._session
        assert session is not None
        if ev.peer != session.peer:
            return self._deny(ev)
        if ev.count == session.count and ev.mission_type == session.mission_type:
            # The same MISSION_COUNT again: the GCS re-sent it because our first request got
            # lost (answer it), or a late duplicate arrived (ignore it).
            if session.expected == 0:
                self._request_next(session, now_s, resend=True)
            return ServerState.RECEIVING
        self._end_session(failed=True)  # the GCS started over
        return self._begin_upload(ev, now_s)

    def _upload_item(self, ev: Item, now_s: float) -> ServerState:
        session = self._session
        assert session is not None
        if ev.peer != session.peer:
            return self._deny(ev)
        if ev.mission_type != session.mission_type:
            return ServerState.RECEIVING
        seq = ev.item.seq
        if seq != session.expected:
            # Out of sequence: re-request the expected item (spec), but at most once per half
            # timeout, so a burst of duplicates cannot multiply requests (and items) on the link.
            rtt = self._estimator(session.peer)
            if now_s - session.last_request_s >= rtt.timeout_s(0) / 2:
                self._retries += 1
                self._request_next(session, now_s, resend=True)
            return ServerState.RECEIVING
        if session.sends == 1:  # Karn: only an answer to a request sent once is an RTT sample
            self._estimator(session.peer).sample(now_s - session.last_request_s)
        result = self.check_item(ev.item)
        if result != ACCEPTED:
            self._send(_ack(session.peer, result, session.mission_type))
            return self._end_session(failed=True)
        session.items.append(ev.item)
        session.progress_s = now_s
        if session.expected < session.count:
            self._request_next(session, now_s, resend=False)
            return ServerState.RECEIVING
        items = tuple(session.items)
        self._replace(session.mission_type, self._kept(session.mission_type, items), now_s)
        self._completed[session.peer] = (session.mission_type, items)  # as received: re-sent items match it
        self._accepted += 1
        self._send(_ack(session.peer, ACCEPTED, session.mission_type))
        return self._end_session(failed=False)

    def _stray_item(self, ev: Item, now_s: float) -> ServerState:
        completed = self._completed.get(ev.peer)
        if completed is not None:
            mission_type, items = completed
            seq = ev.item.seq
            if ev.mission_type == mission_type and 0 <= seq < len(items) and first_difference([items[seq]], [ev.item]) is None:
                # The GCS re-sent an item of the upload we accepted: our ACK got lost. Repeat it.
                self._send(_ack(ev.peer, ACCEPTED, mission_type))
                return ServerState.IDLE
        # Items with no upload under way: the GCS thinks it is uploading (our cancel got lost).
        self._send(_ack(ev.peer, ERROR, ev.mission_type))
        return ServerState.IDLE

    def _ack_while_receiving(self, ev: Ack, now_s: float) -> ServerState:
        session = self._session
        assert session is not None
        if ev.peer == session.peer and ev.mission_type == session.mission_type and ev.result != ACCEPTED:
            log.info("server %d: upload from %s cancelled by the GCS (%s)", self.system, ev.peer, result_name(ev.result))
            return self._end_session(failed=True)
        self._download_ack(ev, now_s)
        return ServerState.RECEIVING

    def _upload_timer(self, ev: Timer, now_s: float) -> ServerState:
        session = self._session
        assert session is not None
        if now_s - session.progress_s >= self.config.give_up_s - 1e-9:
            log.info("server %d: upload from %s timed out at item %d of %d", self.system, session.peer, session.expected, session.count)
            self._send(_ack(session.peer, OPERATION_CANCELLED, session.mission_type))
            return self._end_session(failed=True)
        self._retries += 1
        self._request_next(session, now_s, resend=True)
        return ServerState.RECEIVING

    def _kept(self, mission_type: int, items: tuple[MissionItem, ...]) -> tuple[MissionItem, ...]:
        if self.keep is None or mission_type != MISSION_TYPE_MISSION or not items:
            return items
        return tuple(self.keep(items))

    def _replace(self, mission_type: int, items: tuple[MissionItem, ...], now_s: float) -> None:
        self._missions[mission_type] = items
        if mission_type == MISSION_TYPE_MISSION:
            self.current_seq = 0
        if self.on_change is not None:
            self.on_change(mission_type, items, now_s)

    # -- download ----------------------------------------------------------------------------

    def _serve_list(self, ev: RequestList, now_s: float) -> ServerState:
        if ev.mission_type not in self.mission_types:
            self._send(_ack(ev.peer, UNSUPPORTED, ev.mission_type))
            return self.state
        snapshot = self._missions[ev.mission_type]
        self._snapshots[(ev.peer, ev.mission_type)] = snapshot
        self._send(mavlink.MAVLink_mission_count_message(ev.peer.system, ev.peer.component, len(snapshot), ev.mission_type))
        return self.state

    def _list_while_receiving(self, ev: RequestList, now_s: float) -> ServerState:
        session = self._session
        assert session is not None
        if ev.peer == session.peer:
            # The uploading GCS has moved on (a GCS does one operation at a time): drop its
            # upload rather than keep other GCSs denied until it times out.
            self._end_session(failed=True)
            self._serve_list(ev, now_s)
            return ServerState.IDLE
        self._serve_list(ev, now_s)
        return ServerState.RECEIVING

    def _serve_item(self, ev: Request, now_s: float) -> ServerState:
        snapshot = self._snapshots.get((ev.peer, ev.mission_type))
        if snapshot is None:
            if ev.mission_type not in self.mission_types:
                self._send(_ack(ev.peer, UNSUPPORTED, ev.mission_type))
                return self.state
            snapshot = self._missions[ev.mission_type]
        if not 0 <= ev.seq < len(snapshot):
            self._send(_ack(ev.peer, INVALID_SEQUENCE, ev.mission_type))
            return self.state
        item = snapshot[ev.seq]
        current = int(ev.mission_type == MISSION_TYPE_MISSION and ev.seq == self.current_seq)
        if item.current != current:
            item = replace(item, current=current)
        # MISSION_ITEM_INT whatever was asked: the spec's answer to the deprecated MISSION_REQUEST
        self._send(item.to_mavlink(ev.peer.system, ev.peer.component))
        return self.state

    def _download_ack(self, ev: Ack, now_s: float) -> ServerState:
        if self._snapshots.pop((ev.peer, ev.mission_type), None) is not None and ev.result == ACCEPTED:
            self._served += 1
        return self.state

    # -- clear -------------------------------------------------------------------------------

    def _clear(self, ev: ClearAll, now_s: float) -> ServerState:
        if ev.mission_type == MISSION_TYPE_ALL:
            for mission_type in self.mission_types:
                self._replace(mission_type, (), now_s)
        elif ev.mission_type in self.mission_types:
            self._replace(ev.mission_type, (), now_s)
        else:
            self._send(_ack(ev.peer, UNSUPPORTED, ev.mission_type))
            return ServerState.IDLE
        self._completed.pop(ev.peer, None)
        self._send(_ack(ev.peer, ACCEPTED, ev.mission_type))
        return ServerState.IDLE

    def _clear_while_receiving(self, ev: ClearAll, now_s: float) -> ServerState:
        session = self._session
        assert session is not None
        if ev.peer != session.peer:
            return self._deny(ev)
        self._end_session(failed=True)
        return self._clear(ev, now_s)
