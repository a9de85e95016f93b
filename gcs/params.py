"""Setting ArduPilot parameters before a mission goes up: `gcs upload --params`.

`ParamClient` is the exchange for one vehicle without I/O (as mission.protocol's MissionClient:
`start`, `receive(msg, now_s)`, `poll(now_s)` return the messages to send). Per parameter:

1. PARAM_REQUEST_READ by name: the vehicle's PARAM_VALUE says it knows the parameter and gives
   its type (a .parm file has none) and current value.
2. PARAM_SET with that type; confirmed by a PARAM_VALUE of that name whose value equals what
   was sent within float32 rounding (the wire carries float32) and whose type is the one read.

Lost messages are re-sent on a timeout that follows the measured round-trip time
(mission.protocol.RttEstimator, the same TransferConfig as the mission transfer); a step is
given up after (1 + retries) sends. An echo with another value is re-sent at once (it may be a
late answer to the read, or a duplicate); the same refusal on every send is a rejection. Up to
WINDOW parameters are in flight at once.

Errors (mission.errors): a rejection (the vehicle keeps another value; its STATUSTEXT, if any,
is quoted) is a RemoteProtocolError, a parameter never answered a TransferTimeout (the name may be
unknown to the firmware: ArduPilot ignores unknown names), both exit 2; an echo of another type
than the vehicle reported is a ValidationFailed (exit 1).

`run_param_jobs` drives a ParamClient per vehicle over real links (gcs.link.Link, our heartbeat
as gcs.transfer sends it, the same TransferOptions), all vehicles in one select loop. It is a
phase of its own, before gcs.transfer.run_jobs uploads the missions: parameters must be confirmed
before a mission goes up, so nothing is lost by not interleaving the two.

`set_parameters` (the `gcs upload --params [--reboot]` step) runs in up to three passes, because
SCR_ENABLE takes effect only at boot and the wake-up script's WSN_* parameters exist only once
the script runs: everything but the script's parameters; a reboot (gcs.reboot) of the vehicles
whose SCR_ENABLE changed, with --reboot; then the script's parameters.
"""

from __future__ import annotations

import math
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import Link
from gcs.reboot import REBOOT_PARAMS, RebootJob, run_reboot_jobs
from gcs.transfer import TransferOptions, VehicleTask, drive
from mission.ardupilot import SCRIPT_NAME, is_script_param
from mission.errors import PlanFileError, PlannerError, RemoteProtocolError, TransferTimeout, ValidationFailed
from mission.export.params import parse_parm
from mission.protocol import RttEstimator, TransferConfig

Message = Any

#: Parameters in flight at once per vehicle (ArduPilot queues its parameter replies).
WINDOW = 8

#: Reported after each confirmed parameter: (vehicle label, name, old value, new value).
ParamReport = Callable[[str, str, float, float], None]


def _no_report(label: str, name: str, old: float, new: float) -> None:
    pass


def float32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def same_on_wire(a: float, b: float) -> bool:
    """Equal within float32 rounding: both as float32, then at most one float32 step apart."""
    fa, fb = float32(a), float32(b)
    return fa == fb or abs(fa - fb) <= 2.0**-23 * max(abs(fa), abs(fb))


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


@dataclass(frozen=True, kw_only=True)
class ParamResult:
    """One parameter as confirmed: the value before and after, and its MAV_PARAM_TYPE."""

    name: str
    old_value: float
    value: float
    param_type: int


class _Param:
    """One parameter's progress (mutable; private)."""

    def __init__(self, name: str, value: float) -> None:
        self.name = name
        self.value = value
        self.phase = "queued"  # queued -> read -> set -> done
        self.sends = 0
        self.sent_s = 0.0
        self.deadline_s = math.inf
        self.param_type: int | None = None
        self.old_value = math.nan
        self.last_echo: float | None = None
        self.refusals = 0


class ParamClient:
    """Set `params` (name -> value, in order) on one vehicle and confirm each; see the module
    docstring. `done` once all are confirmed or one failed (`error`); `results` in order."""

    def __init__(
        self,
        params: Sequence[tuple[str, float]],
        *,
        target_system: int,
        target_component: int,
        config: TransferConfig = TransferConfig(),
        report: Callable[[str, float, float], None] | None = None,
        read_only: bool = False,
    ) -> None:
        self.read_only = read_only  # compare the vehicle's values with `params`, set nothing
        self.target_system = target_system
        self.target_component = target_component
        self.config = config
        self.rtt = RttEstimator(config)
        self.params = [_Param(name, float(value)) for name, value in params]
        self.error: PlannerError | None = None
        self.retries = 0
        self.report = report
        self._texts: list[str] = []

    # --- state ----------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self.error is not None or all(p.phase == "done" for p in self.params)

    @property
    def next_deadline_s(self) -> float | None:
        if self.done:
            return None
        deadlines = [p.deadline_s for p in self.params if p.phase in ("read", "set")]
        return min(deadlines) if deadlines else None

    @property
    def results(self) -> tuple[ParamResult, ...]:
        return tuple(
            ParamResult(name=p.name, old_value=p.old_value, value=p.last_echo if p.last_echo is not None else p.value, param_type=p.param_type or 0)
            for p in self.params
            if p.phase == "done"
        )

    # --- messages -------------------------------------------------------------------------

    def _message(self, p: _Param) -> Message:
        if p.phase == "read":
            return mavlink.MAVLink_param_request_read_message(self.target_system, self.target_component, p.name.encode("ascii"), -1)
        assert p.param_type is not None
        return mavlink.MAVLink_param_set_message(self.target_system, self.target_component, p.name.encode("ascii"), p.value, p.param_type)

    def _send(self, p: _Param, now_s: float) -> Message:
        if p.sends > 0:
            self.retries += 1
        p.sends += 1
        p.sent_s = now_s
        p.deadline_s = now_s + self.rtt.timeout_s(p.sends - 1)
        return self._message(p)

    def _enter(self, p: _Param, phase: str, now_s: float) -> Message:
        p.phase = phase
        p.sends = 0
        p.refusals = 0
        return self._send(p, now_s)

    def _fill_window(self, now_s: float) -> list[Message]:
        out = []
        in_flight = sum(1 for p in self.params if p.phase in ("read", "set"))
        for p in self.params:
            if in_flight >= WINDOW:
                break
            if p.phase == "queued":
                out.append(self._enter(p, "read", now_s))
                in_flight += 1
        return out

    def start(self, now_s: float) -> list[Message]:
        return self._fill_window(now_s)

    def _fail(self, error: PlannerError) -> list[Message]:
        if self.error is None:
            self.error = error
        return []

    def _vehicle_says(self, name: str) -> str:
        said = [t for t in self._texts if name in t]
        return f" (vehicle: {said[-1]!r})" if said else ""

    def receive(self, msg: Message, now_s: float) -> list[Message]:
        if self.done or msg.get_srcSystem() != self.target_system:
            return []
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            self._texts = (self._texts + [_name(msg.text)])[-16:]
            return []
        if kind != "PARAM_VALUE":
            return []
        name = _name(msg.param_id)
        p = next((q for q in self.params if q.name == name and q.phase in ("read", "set")), None)
        if p is None:
            return []  # not ours, already confirmed, or a broadcast of another GCS's change
        if p.sends == 1:
            self.rtt.sample(now_s - p.sent_s)  # Karn: only answers to a single send
        value, param_type = float(msg.param_value), int(msg.param_type)
        if p.phase == "read":
            p.param_type, p.old_value = param_type, value
            if self.read_only:
                if not same_on_wire(value, p.value):
                    return self._fail(ValidationFailed(f"{name} is {value:g} on the vehicle but {p.value:g} in the file (set it with --params)"))
                p.phase, p.last_echo = "done", value
                return self._fill_window(now_s)
            return [self._enter(p, "set", now_s)]
        # ArduCopter 4.7 (SITL, measured) answers some PARAM_SETs with a REAL32 echo although the
        # parameter reads back as another type (SCR_ENABLE: read as INT8, echoed as REAL32), so
        # a REAL32 echo confirms the value; any other change of type is not an echo of ours.
        if param_type != p.param_type and param_type != mavlink.MAV_PARAM_TYPE_REAL32:
            return self._fail(ValidationFailed(f"{name}: PARAM_VALUE echo is type {param_type}, the vehicle reported type {p.param_type}"))
        p.last_echo = value
        if same_on_wire(value, p.value):
            p.phase = "done"
            p.deadline_s = math.inf
            if self.report is not None:
                self.report(name, p.old_value, value)
            return self._fill_window(now_s)
        p.refusals += 1
        if p.refusals > self.config.retries:
            return self._fail(
                RemoteProtocolError(f"vehicle rejected {name} = {p.value:g}: it kept {value:g} after {p.refusals} PARAM_SET{self._vehicle_says(name)}")
            )
        return [self._send(p, now_s)]

    def poll(self, now_s: float) -> list[Message]:
        out: list[Message] = []
        if self.done:
            return out
        for p in self.params:
            if p.phase not in ("read", "set") or now_s < p.deadline_s:
                continue
            if p.sends > self.config.retries:
                what = "PARAM_REQUEST_READ (unknown to the vehicle?)" if p.phase == "read" else "PARAM_SET"
                if p.phase == "read" and is_script_param(p.name):
                    what += f" ({SCRIPT_NAME} declares it: is the script in the vehicle's scripts/ folder, and was SCR_ENABLE 1 at boot?)"
                return self._fail(TransferTimeout(f"{p.name}: no PARAM_VALUE after {p.sends} x {what}{self._vehicle_says(p.name)}"))
            out.append(self._send(p, now_s))
        return out


# --- over real links -------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ParamJob:
    """One vehicle's parameters: `source` names where they came from (a .parm file)."""

    label: str
    url: str
    params: tuple[tuple[str, float], ...]
    source: str = ""
    target_system: int | None = None
    read_only: bool = False  # read back and compare only


@dataclass(frozen=True, kw_only=True)
class ParamOutcome:
    job: ParamJob
    error: PlannerError | None
    results: tuple[ParamResult, ...] = ()
    retries: int = 0
    transfer_s: float = 0.0  # from the vehicle's heartbeat to the last confirmation

    @property
    def ok(self) -> bool:
        return self.error is None


class _Task(VehicleTask):
    """One vehicle in the loop: heartbeat, then the ParamClient (mutable; private)."""

    def __init__(self, job: ParamJob, link: Link, options: TransferOptions, report: ParamReport, now_s: float) -> None:
        super().__init__(job, link, options, now_s)
        self.job = job
        self.report = report
        self.client: ParamClient | None = None
        self.outcome: ParamOutcome | None = None

    def finish(self, error: PlannerError | None, now_s: float) -> None:
        c = self.client
        self.outcome = ParamOutcome(
            job=self.job,
            error=error,
            results=c.results if c else (),
            retries=c.retries if c else 0,
            transfer_s=now_s - self.started_s if c else 0.0,
        )

    def on_message(self, msg: Message, now_s: float) -> None:
        if self.client is None:
            # The vehicle's heartbeat, as gcs.transfer accepts it (parameters can be set while it
            # boots, so MAV_STATE_BOOT does not matter here).
            if not self._is_vehicle_heartbeat(msg):
                return
            self.client = ParamClient(
                self.job.params,
                target_system=msg.get_srcSystem(),
                target_component=msg.get_srcComponent(),
                config=self.options.config,
                report=lambda name, old, new: self.report(self.job.label, name, old, new),
                read_only=self.job.read_only,
            )
            self.started_s = now_s
            self._send_all(self.client.start(now_s))
        else:
            self._send_all(self.client.receive(msg, now_s))
        self._check(now_s)

    def poll(self, now_s: float) -> None:
        self._beat(now_s)
        if self.client is None:
            if now_s >= self.heartbeat_deadline_s:
                self.finish(self._no_heartbeat(), now_s)
            return
        self._send_all(self.client.poll(now_s))
        self._check(now_s)

    def _check(self, now_s: float) -> None:
        c = self.client
        if c is not None and c.done and not self.done:
            error = c.error
            if error is not None and self.job.source:
                error = type(error)(f"{error} (from {self.job.source})")
            self.finish(error, now_s)


def run_param_jobs(jobs: Sequence[ParamJob], options: TransferOptions = TransferOptions(), *, report: ParamReport = _no_report, links: Sequence[Link] | None = None) -> list[ParamOutcome]:
    """Set and confirm every job's parameters, all vehicles at once; one ParamOutcome per job.
    `links`: run on these open links (one per job, left open) instead of opening new ones."""
    if links is not None:
        now = time.monotonic()
        shared = [_Task(job, link, options, report, now) for job, link in zip(jobs, links, strict=True)]
        drive(shared)
        return [t.outcome for t in shared if t.outcome is not None]
    links = []
    try:
        for job in jobs:
            links.append(Link(job.url, source_system=options.source_system, source_component=options.source_component, signing_key=options.signing_key))
        now = time.monotonic()
        tasks = [_Task(job, link, options, report, now) for job, link in zip(jobs, links)]
        drive(tasks)
        return [t.outcome for t in tasks if t.outcome is not None]
    finally:
        for link in links:
            link.close()


# --- the `gcs upload --params` step -----------------------------------------------------------


def param_jobs(path: Path, missions: Sequence[tuple[str, Path]], urls: Sequence[str], params_arg: str, *, target_system: int | None = None) -> list[ParamJob]:
    """One ParamJob per vehicle of an upload, read before anything is sent (bad input is exit 2
    with no traffic). A directory upload reads DIR/uav<N>.parm (`params_arg` must be empty); a
    single file reads `params_arg`, or FILE.parm beside the mission when it is empty."""
    if path.is_dir():
        if params_arg:
            raise PlanFileError(f"--params {params_arg}: with a directory the parameters are its uav<N>.parm files; give --params alone")
        files = [path / f"{label}.parm" for label, _ in missions]
    else:
        files = [Path(params_arg) if params_arg else missions[0][1].with_suffix(".parm")]
    jobs = []
    for (label, _), url, file in zip(missions, urls, files):
        try:
            text = file.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise PlanFileError(f"--params: no {file} for {label} (gcs export writes uav<N>.parm)") from None
        values = parse_parm(text, source=str(file))
        if not values:
            raise PlanFileError(f"--params: {file} sets no parameter")
        jobs.append(ParamJob(label=label, url=url, params=tuple(values.items()), source=str(file), target_system=target_system))
    return jobs


def set_parameters(
    jobs: Sequence[ParamJob], options: TransferOptions, *, quiet: bool, command: str = "upload", reboot: bool = False
) -> tuple[int, set[str]]:
    """Run the parameter step: progress on stderr, one result line per vehicle on stdout, one
    error line per failure on stderr. Returns the first failure's exit status (0 if none) and the
    labels of the vehicles that failed (their missions must not go up).

    A parameter ArduPilot reads only at boot (gcs.reboot.REBOOT_PARAMS: SCR_ENABLE) that changed
    is said on stderr; with `reboot` the vehicle is then rebooted and waited for (out of
    MAV_STATE_BOOT). A file that sets SCR_ENABLE has its script parameters (WSN_*, which exist only
    once the script runs) set after that: at once when SCR_ENABLE was already as asked, after the
    reboot otherwise, and without `reboot` not at all (named on stderr: the next run sets them)."""

    def progress(label: str, name: str, old: float, new: float) -> None:
        if not quiet:
            print(f"gcs {command}: {label}: {name} = {new:g} (was {old:g})", file=sys.stderr, flush=True)

    status, failed = 0, set()

    def fail(job: ParamJob, error: PlannerError) -> None:
        nonlocal status
        print(f"gcs {command}: error: {job.label} ({job.url}): {error}", file=sys.stderr)
        failed.add(job.label)
        status = status or error.exit_status

    # Per vehicle: the parameters of the first pass, and the script's, held back while they may not exist yet.
    later: dict[str, tuple[tuple[str, float], ...]] = {}
    first: list[ParamJob] = []
    for job in jobs:
        held = tuple((n, v) for n, v in job.params if is_script_param(n)) if any(n in REBOOT_PARAMS for n, _ in job.params) else ()
        later[job.label] = held
        first.append(replace(job, params=tuple(p for p in job.params if p not in held)))
    done: dict[str, list[ParamOutcome]] = {job.label: [] for job in jobs}
    for o in run_param_jobs([j for j in first if j.params], options, report=progress):
        done[o.job.label].append(o)
        if o.error is not None:
            fail(o.job, o.error)

    to_reboot: list[ParamJob] = []
    rebooted: dict[str, float] = {}
    skipped: dict[str, int] = {}
    for job in jobs:
        if job.label in failed:
            continue
        changed = [r.name for o in done[job.label] for r in o.results if r.name in REBOOT_PARAMS and not same_on_wire(r.old_value, r.value)]
        if not changed:
            continue
        names = ", ".join(changed)
        if reboot:
            to_reboot.append(job)
            print(f"gcs {command}: {job.label}: {names} changed: takes effect after a reboot; rebooting", file=sys.stderr, flush=True)
            continue
        print(f"gcs {command}: {job.label}: {names} changed: takes effect only after a reboot (reboot the vehicle, or use --reboot)", file=sys.stderr)
        if later[job.label]:
            print(
                f"gcs {command}: {job.label}: not set, as they exist only once the script runs after that reboot: "
                f"{', '.join(n for n, _ in later[job.label])}",
                file=sys.stderr,
            )
            skipped[job.label] = len(later[job.label])
            later[job.label] = ()
    if to_reboot:
        reboot_jobs = [RebootJob(label=j.label, url=j.url, target_system=j.target_system) for j in to_reboot]
        for job, r in zip(to_reboot, run_reboot_jobs(reboot_jobs, options)):
            if r.error is not None:
                fail(job, r.error)
                continue
            rebooted[job.label] = r.down_s
            if not quiet:
                print(f"gcs {command}: {job.label}: rebooted, out of MAV_STATE_BOOT {r.down_s:.1f} s after the ACK", file=sys.stderr, flush=True)

    second = [replace(j, params=later[j.label]) for j in jobs if j.label not in failed and later[j.label]]
    for o in run_param_jobs(second, options, report=progress) if second else []:
        done[o.job.label].append(o)
        if o.error is not None:
            fail(o.job, o.error)

    for job in jobs:
        if job.label in failed:
            continue
        outcomes = done[job.label]
        count = sum(len(o.results) for o in outcomes)
        line = (
            f"{job.label} {job.url}: set and verified {count} parameters in {sum(o.transfer_s for o in outcomes):.2f} s, "
            f"{sum(o.retries for o in outcomes)} retries"
        )
        if job.label in rebooted:
            line += f", rebooted ({rebooted[job.label]:.1f} s)"
        if job.label in skipped:
            line += f"; {skipped[job.label]} left until the vehicle reboots"
        print(line)
    return status, failed
