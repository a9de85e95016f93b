"""Mission transfer over real links: a thin select() loop driving `mission.protocol.MissionClient`.

One loop serves every vehicle at once (one thread; the machine has 2 cores and the work is I/O
bound). Per vehicle: announce ourselves with a GCS heartbeat (a vehicle listening with udpin
learns our address from it), wait for the vehicle's HEARTBEAT (not in MAV_STATE_BOOT, where
ArduPilot answers uploads with NO_SPACE), then run the operation. An upload is followed by a
download and a comparison of what the mission means (readback, `mission.readback`: an autopilot
stores items its own way); it counts as done only after MISSION_ACK ACCEPTED and a readback
that means the mission sent.

Nothing here prints: progress goes to a callback, results and errors come back per vehicle, so
one vehicle failing does not stop the others.
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import GCS_HEARTBEAT_PERIOD_S, Link
from mission.errors import LinkError, PlannerError, ValidationFailed
from mission.items import MISSION_TYPE_MISSION, MissionItem
from mission.progress import Progress
from mission.protocol import GCS_COMPONENT, MissionClient, TransferConfig, TransferResult
from mission.readback import differences

#: How long to wait for a vehicle's first heartbeat (ArduPilot sends 1 Hz).
DEFAULT_HEARTBEAT_TIMEOUT_S = 5.0

ProgressReport = Callable[[str, Progress], None]


def _no_report(label: str, progress: Progress) -> None:
    pass


@dataclass(frozen=True, kw_only=True)
class Job:
    """One vehicle's work: `operation` is "upload" (with `items`), "download" or "clear"."""

    label: str
    url: str
    operation: str
    items: tuple[MissionItem, ...] = ()
    verify: bool = True
    mission_type: int = MISSION_TYPE_MISSION
    target_system: int | None = None  # None: the first vehicle heard on the link
    compare_home: bool = False  # readback of seq 0's position: ArduPilot puts its own home there


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """What happened to one job. `error` is set on failure; `items` are the uploaded (verified)
    or downloaded items; retries add up both directions of upload and readback."""

    job: Job
    error: PlannerError | None
    items: tuple[MissionItem, ...] = ()
    duration_s: float = 0.0
    retries: int = 0
    rtt_s: float | None = None
    verified: bool = False
    system: int | None = None
    transfer_s: float = 0.0  # from the vehicle's heartbeat to the end (duration_s includes the wait)

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass(frozen=True, kw_only=True)
class TransferOptions:
    """Link-level settings shared by all vehicles of one run."""

    config: TransferConfig = field(default_factory=TransferConfig)
    heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S
    signing_key: bytes | None = None
    source_system: int = 255
    source_component: int = GCS_COMPONENT


class _VehicleJob(Protocol):
    @property
    def url(self) -> str: ...
    @property
    def target_system(self) -> int | None: ...


class VehicleTask:
    """What every vehicle of the drive loop shares, missions and parameters alike: its link, our
    own heartbeat to it (a vehicle listening with udpin learns our address from it), the wait
    for its heartbeat, and the protocol client that heartbeat starts (`client`, None until
    then). Subclasses add the client and the outcome (mutable)."""

    def __init__(self, job: _VehicleJob, link: Link, options: TransferOptions, now_s: float) -> None:
        self.link = link
        self.options = options
        self.started_s = now_s
        self.heartbeat_deadline_s = now_s + options.heartbeat_timeout_s
        self.next_own_heartbeat_s = now_s
        self._vehicle_job = job
        self.client: Any = None
        self.outcome: Any = None

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def deadline_s(self) -> float:
        deadlines = [self.next_own_heartbeat_s]
        if self.client is None:
            deadlines.append(self.heartbeat_deadline_s)
        elif self.client.next_deadline_s is not None:
            deadlines.append(self.client.next_deadline_s)
        return min(deadlines)

    def _send_all(self, messages: list[Any]) -> None:
        for msg in messages:
            self.link.send(msg)

    def _beat(self, now_s: float) -> None:
        if now_s >= self.next_own_heartbeat_s:
            self.link.heartbeat()
            self.next_own_heartbeat_s = now_s + GCS_HEARTBEAT_PERIOD_S

    def _is_vehicle_heartbeat(self, msg: Any) -> bool:
        """A heartbeat of a vehicle (not a GCS, not a component without an autopilot), of the
        job's target system when it names one."""
        if msg.get_type() != "HEARTBEAT" or msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return False
        target = self._vehicle_job.target_system
        return target is None or msg.get_srcSystem() == target

    def _no_heartbeat(self, *, booting: bool = False) -> LinkError:
        text = f"no heartbeat from {self._vehicle_job.url} within {self.options.heartbeat_timeout_s:g} s"
        if booting:
            text += " (the vehicle is still in MAV_STATE_BOOT)"
        if self.link.signature_rejects:
            text += f" ({self.link.signature_rejects} frames rejected for a missing or wrong signature: check --signing-key)"
        return LinkError(text)

    # What `drive` calls, besides deadline_s and done:
    def on_message(self, msg: Any, now_s: float) -> None:
        raise NotImplementedError

    def poll(self, now_s: float) -> None:
        raise NotImplementedError

    def finish(self, error: PlannerError | None, now_s: float) -> None:
        raise NotImplementedError


class _Task(VehicleTask):
    """One vehicle's mission transfer in the loop (mutable; private)."""

    def __init__(self, job: Job, link: Link, options: TransferOptions, report: ProgressReport, now_s: float) -> None:
        super().__init__(job, link, options, now_s)
        self.job = job
        self.report = report
        self.client: MissionClient | None = None
        self.phase = "heartbeat"  # heartbeat -> operation -> readback -> done
        self.saw_boot = False
        self.first: TransferResult | None = None
        self.operation_started_s: float | None = None
        self.outcome: Outcome | None = None

    def finish(self, error: PlannerError | None, now_s: float, items: tuple[MissionItem, ...] = (), verified: bool = False) -> None:
        client = self.client
        if self.phase == "readback" and self.first is not None and client is not None:
            retries = self.first.retries + client.retries
        else:
            retries = client.retries if client is not None else 0
        self.outcome = Outcome(
            job=self.job,
            error=error,
            items=items,
            duration_s=now_s - self.started_s,
            retries=retries,
            rtt_s=client.rtt.srtt_s if client else None,
            verified=verified,
            system=client.target.system if client else None,
            transfer_s=now_s - self.operation_started_s if self.operation_started_s is not None else 0.0,
        )
        self.phase = "done"

    def on_message(self, msg: Any, now_s: float) -> None:
        if self.phase == "heartbeat":
            self._on_heartbeat(msg, now_s)
        elif self.client is not None and self.phase in ("operation", "readback"):
            self._send_all(self.client.receive(msg, now_s))
            self._check(now_s)

    def _on_heartbeat(self, msg: Any, now_s: float) -> None:
        if not self._is_vehicle_heartbeat(msg):
            return
        system = msg.get_srcSystem()
        if msg.system_status == mavlink.MAV_STATE_BOOT:
            self.saw_boot = True  # ArduPilot answers MISSION_COUNT with NO_SPACE while booting
            return
        self.client = MissionClient(
            target_system=system,
            target_component=msg.get_srcComponent(),
            own_system=self.options.source_system,
            own_component=self.options.source_component,
            config=self.options.config,
            progress=lambda p: self.report(self.job.label, p),
        )
        self.phase = "operation"
        self.operation_started_s = now_s
        job = self.job
        if job.operation == "upload":
            self._send_all(self.client.upload(job.items, now_s, mission_type=job.mission_type))
        elif job.operation == "download":
            self._send_all(self.client.download(now_s, mission_type=job.mission_type))
        else:
            self._send_all(self.client.clear(now_s, mission_type=job.mission_type))

    def poll(self, now_s: float) -> None:
        self._beat(now_s)
        if self.phase == "heartbeat":
            if now_s >= self.heartbeat_deadline_s:
                self.finish(self._no_heartbeat(booting=self.saw_boot), now_s)
            return
        if self.client is not None:
            self._send_all(self.client.poll(now_s))
            self._check(now_s)

    def _check(self, now_s: float) -> None:
        client = self.client
        if client is None or not client.done:
            return
        if client.error is not None:
            error = client.error
            if not isinstance(error, PlannerError):  # pragma: no cover - the machine only raises ours
                raise error
            if self.link.signed_frames_seen and not self.link.signed:
                error = type(error)(f"{error} (the vehicle signs its messages: it may need --signing-key)")
            self.finish(error, now_s)
            return
        result = client.result()
        if self.phase == "operation":
            self.first = result
            if self.job.operation == "upload" and self.job.verify:
                self.phase = "readback"
                self._send_all(client.download(now_s, mission_type=self.job.mission_type))
                return
            self.finish(None, now_s, items=result.items)
            return
        # readback: the vehicle must hold what the mission means (it may store it its own way)
        found = differences(self.job.items, result.items, compare_home=self.job.compare_home)
        if found:
            more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
            self.finish(ValidationFailed(f"readback from {self.job.url} differs: {found[0]}{more}"), now_s)
            return
        self.finish(None, now_s, items=self.job.items, verified=True)

    def cancel(self) -> None:
        if self.client is not None and self.client.busy:
            self._send_all(self.client.cancel(time.monotonic()))


def run_jobs(jobs: Sequence[Job], options: TransferOptions = TransferOptions(), *, report: ProgressReport = _no_report, links: Sequence[Link] | None = None) -> list[Outcome]:
    """Run every job concurrently; one Outcome per job, in order. Opening a link can raise
    LinkError (a bad connection string is bad input for the whole command). `links`: run on
    these open links (one per job, left open) instead of opening one per job's URL: a link
    that only one socket can hold (a vehicle that sends to our port) is shared so."""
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
        try:
            drive(tasks)
        except KeyboardInterrupt:
            for task in tasks:
                task.cancel()  # tell the vehicles (OPERATION_CANCELLED) rather than leave them waiting
            raise
        return [t.outcome for t in tasks if t.outcome is not None]
    finally:
        for link in links:
            link.close()


def drive(tasks: Sequence[VehicleTask]) -> None:
    """The one select loop that serves every vehicle at once (missions and parameters alike):
    messages as they arrive, polls at each task's deadline, until every task is done."""
    while True:
        active = [t for t in tasks if not t.done]
        if not active:
            return
        now = time.monotonic()
        wait_s = max(0.0, min(t.deadline_s() for t in active) - now)
        by_fd = {t.link.fileno(): t for t in active}
        readable, _, _ = select.select(list(by_fd), [], [], min(wait_s, 0.25))
        now = time.monotonic()
        for fd in readable:
            task = by_fd[fd]
            try:
                messages = task.link.receive()
            except LinkError as exc:
                task.finish(exc, now)
                continue
            for msg in messages:
                if task.done:
                    break
                task.on_message(msg, now)
        for task in active:
            if not task.done:
                task.poll(now)


def upload(url: str, items: Sequence[MissionItem], options: TransferOptions = TransferOptions(), *, verify: bool = True) -> Outcome:
    """Upload one mission to one vehicle; raises the failure's PlannerError."""
    [outcome] = run_jobs([Job(label=url, url=url, operation="upload", items=tuple(items), verify=verify)], options)
    if outcome.error is not None:
        raise outcome.error
    return outcome


def download(url: str, options: TransferOptions = TransferOptions()) -> Outcome:
    """Download the mission of one vehicle; raises the failure's PlannerError."""
    [outcome] = run_jobs([Job(label=url, url=url, operation="download")], options)
    if outcome.error is not None:
        raise outcome.error
    return outcome
