"""Mission transfer over real links: a thin select() loop driving `mission.protocol.MissionClient`.

One loop serves every vehicle at once (one thread; the machine has 2 cores and the work is I/O
bound). Per vehicle: announce ourselves with a GCS heartbeat (a vehicle listening with udpin
learns our address from it), wait for the vehicle's HEARTBEAT (not in MAV_STATE_BOOT, where
ArduPilot answers uploads with NO_SPACE), then run the operation. An upload is followed by a
download and a comparison of what the mission means (readback, `mission.readback`: an autopilot
stores items its own way); it counts as done only after MISSION_ACK ACCEPTED and a readback
that means the mission sent.

A vehicle may have several jobs in a row on its one link (`run_job_chains`): the geofence
(MAV_MISSION_TYPE_FENCE) before the mission. The heartbeat is waited for once; the next job
starts when the previous one has succeeded (readback included), and a failure ends the chain,
so a mission never goes up to a vehicle whose fence did not. A fence reads back by what its
items mean (`fence_differences`: command, vertex count or radius, latitude and longitude):
ArduCopter answers with autocontinue 0, frame GLOBAL and no altitude whatever was sent.

Nothing here prints: progress goes to a callback, results and errors come back per vehicle, so
one vehicle failing does not stop the others.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import GCS_HEARTBEAT_PERIOD_S, Link
from mission.errors import LinkError, PlanFileError, PlannerError, ValidationFailed
from mission.export.fence import FENCE_VERTEX_COMMANDS, MISSION_TYPE_FENCE, polygons_of_items
from mission.export.waypoints import read_waypoints
from mission.items import MISSION_TYPE_MISSION, MissionItem
from mission.progress import Progress
from mission.protocol import GCS_COMPONENT, UNSUPPORTED, MissionClient, TransferConfig, TransferResult, result_name, to_wire
from mission.readback import command_name, differences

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


# --- the geofence --------------------------------------------------------------------------

MAV_CMD_NAV_FENCE_RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT  # 5000
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION  # 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION  # 5004
_CIRCLE = frozenset({MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
#: The commands a FENCE mission type holds (common.xml, MAV_CMD 5000-5004).
FENCE_COMMANDS = FENCE_VERTEX_COMMANDS | _CIRCLE | {MAV_CMD_NAV_FENCE_RETURN_POINT}


def is_fence(items: Sequence[MissionItem]) -> bool:
    """Whether a .waypoints file's items are a fence: there are some, and all are fence commands."""
    return bool(items) and all(it.command in FENCE_COMMANDS for it in items)


def check_fence(items: Sequence[MissionItem], source: str) -> tuple[MissionItem, ...]:
    """The fence items of `source` (a file name, for the message), or PlanFileError naming the
    file and the item: none at all, an item that is no fence command, a polygon whose vertex
    count (param1) does not match its vertices."""
    if not items:
        raise PlanFileError(f"{source}: no fence items (a fence has at least the site polygon; gcs export writes it)")
    for it in items:
        if it.command not in FENCE_COMMANDS:
            raise PlanFileError(
                f"{source}: fence item {it.seq} is {command_name(it.command)} ({it.command}), not a fence command "
                f"(5000-5004): a fence file holds fence items only"
            )
    try:
        polygons_of_items(list(items))
    except ValueError as exc:
        raise PlanFileError(f"{source}: {exc}; give each vertex of a polygon param1 = its number of vertices") from None
    return tuple(items)


def read_fence(path: str | Path) -> tuple[MissionItem, ...]:
    """A fence file (QGC WPL 110 with fence items, `mission.export.fence.FENCE_FILE`), checked
    as `check_fence` does, before anything is sent."""
    return check_fence(read_waypoints(path), str(path))


def fence_summary(items: Sequence[MissionItem]) -> str:
    """`12 vertices in 2 polygons` (and the circles and return point when there are any)."""

    def count(n: int | None, one: str, many: str) -> str:
        return f"{'?' if n is None else n} {one if n == 1 else many}"

    vertices = sum(1 for it in items if it.command in FENCE_VERTEX_COMMANDS)
    try:
        polygons: int | None = len(polygons_of_items(list(items)))
    except ValueError:
        polygons = None  # a vehicle's fence that does not add up: said as it is
    text = f"{count(vertices, 'vertex', 'vertices')} in {count(polygons, 'polygon', 'polygons')}"
    circles = sum(1 for it in items if it.command in _CIRCLE)
    if circles:
        text += f", {count(circles, 'circle', 'circles')}"
    if any(it.command == MAV_CMD_NAV_FENCE_RETURN_POINT for it in items):
        text += ", a return point"
    return text


def fence_differences(sent: Sequence[MissionItem], read_back: Sequence[MissionItem]) -> list[str]:
    """What `read_back` changes in the meaning of the fence `sent`, one sentence per field: each
    item's command, its vertex count (polygons) or radius (circles) as param1, its latitude and
    longitude to the wire's 1e-7 degree. Frame, altitude, autocontinue and the other params
    mean nothing to a fence vertex: ArduCopter (SITL, measured on polygons) reads back
    autocontinue 0, frame GLOBAL and altitude 0 whatever was sent, and keeps latitude, longitude
    and the vertex count exactly. (Circles and return points were not measured: a radius is
    compared as the float32 sent.)"""
    if len(sent) != len(read_back):
        return [f"fence item count differs: {len(sent)} sent, {len(read_back)} read back"]
    out: list[str] = []
    for a, b in zip(sent, read_back):
        where = f"fence item {a.seq} ({command_name(a.command)})"
        if a.command != b.command:
            out.append(f"fence item {a.seq}: command {command_name(a.command)} ({a.command}) sent, {command_name(b.command)} ({b.command}) read back")
            continue
        if a.command in FENCE_VERTEX_COMMANDS | _CIRCLE:
            name = "vertex count" if a.command in FENCE_VERTEX_COMMANDS else "radius"
            p1 = to_wire(a).param1
            if not (p1 == b.param1 or (math.isnan(p1) and math.isnan(b.param1))):
                out.append(f"{where}: {name} (param1) {p1:.7g} sent, {b.param1:.7g} read back")
        if a.x != b.x:
            out.append(f"{where}: latitude {a.x / 1e7:.7f} sent, {b.x / 1e7:.7f} read back")
        if a.y != b.y:
            out.append(f"{where}: longitude {a.y / 1e7:.7f} sent, {b.y / 1e7:.7f} read back")
    return out


def is_fence_job(job: Job) -> bool:
    return job.mission_type == MISSION_TYPE_FENCE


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
    """One vehicle's mission transfers in the loop, its chain of jobs one after the other on its
    link (mutable; private)."""

    def __init__(self, jobs: Sequence[Job], link: Link, options: TransferOptions, report: ProgressReport, now_s: float) -> None:
        if not jobs:
            raise ValueError("a vehicle's chain needs at least one job")
        super().__init__(jobs[0], link, options, now_s)
        self.jobs = tuple(jobs)
        self.index = 0  # the job under way
        self.outcomes: list[Outcome] = []
        self.report = report
        self.client: MissionClient | None = None
        self.phase = "heartbeat"  # heartbeat -> operation -> readback -> (the next job's operation ...) -> done
        self.saw_boot = False
        self.first: TransferResult | None = None
        self.operation_started_s: float | None = None
        self.outcome: Outcome | None = None  # the last job's, once the chain has ended

    @property
    def job(self) -> Job:
        return self.jobs[self.index]

    @property
    def done(self) -> bool:
        return self.phase == "done"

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
        self.outcomes.append(self.outcome)
        if error is None and self.index + 1 < len(self.jobs) and client is not None:
            self.index += 1  # the next job, on the same client: its RTT estimate carries over
            self.started_s = now_s
            self._start_operation(now_s)
            return
        self.phase = "done"

    def on_message(self, msg: Any, now_s: float) -> None:
        if self.phase == "heartbeat":
            self._on_heartbeat(msg, now_s)
        elif self.client is not None and self.phase in ("operation", "readback"):
            self._send_all(self.client.receive(msg, now_s))
            self._check(now_s)

    def _progress(self, progress: Progress) -> None:
        if is_fence_job(self.job):
            progress = replace(progress, stage=f"fence {progress.stage}", message=f"fence {progress.message}")
        self.report(self.job.label, progress)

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
            progress=self._progress,
        )
        self._start_operation(now_s)

    def _start_operation(self, now_s: float) -> None:
        assert self.client is not None
        self.phase = "operation"
        self.operation_started_s = now_s
        self.first = None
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
        if client is None or not client.done or self.done:
            return
        if client.error is not None:
            error = client.error
            if not isinstance(error, PlannerError):  # pragma: no cover - the machine only raises ours
                raise error
            if is_fence_job(self.job) and result_name(UNSUPPORTED) in str(error):
                error = type(error)(f"{error} (the vehicle keeps no geofence)")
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
        if is_fence_job(self.job):
            found = fence_differences(self.job.items, result.items)
        else:
            found = differences(self.job.items, result.items, compare_home=self.job.compare_home)
        if found:
            more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
            self.finish(ValidationFailed(f"readback from {self.job.url} differs: {found[0]}{more}"), now_s)
            return
        self.finish(None, now_s, items=self.job.items, verified=True)

    def cancel(self) -> None:
        if self.client is not None and self.client.busy:
            self._send_all(self.client.cancel(time.monotonic()))


def run_job_chains(
    chains: Sequence[Sequence[Job]], options: TransferOptions = TransferOptions(), *, report: ProgressReport = _no_report, links: Sequence[Link] | None = None
) -> list[list[Outcome]]:
    """Run every vehicle's chain of jobs, all vehicles concurrently, each chain's jobs in order on
    one link (its first job's URL: every job of a chain must name the same vehicle). A chain
    ends at its first failure, so its list of outcomes holds the jobs done and the one that
    failed, and the jobs after it are not run (a mission does not go up after its fence
    failed). Opening a link can raise LinkError; `links`: as for `run_jobs`."""
    for chain in chains:
        if not chain:
            raise ValueError("every vehicle's chain needs at least one job")
        if any(j.url != chain[0].url or j.target_system != chain[0].target_system for j in chain):
            raise ValueError(f"a chain's jobs must all go to one vehicle: {chain[0].url}")
    if links is not None:
        now = time.monotonic()
        shared = [_Task(chain, link, options, report, now) for chain, link in zip(chains, links, strict=True)]
        drive(shared)
        return [t.outcomes for t in shared]
    opened: list[Link] = []
    try:
        for chain in chains:
            opened.append(Link(chain[0].url, source_system=options.source_system, source_component=options.source_component, signing_key=options.signing_key))
        now = time.monotonic()
        tasks = [_Task(chain, link, options, report, now) for chain, link in zip(chains, opened)]
        try:
            drive(tasks)
        except KeyboardInterrupt:
            for task in tasks:
                task.cancel()  # tell the vehicles (OPERATION_CANCELLED) rather than leave them waiting
            raise
        return [t.outcomes for t in tasks]
    finally:
        for link in opened:
            link.close()


def run_jobs(jobs: Sequence[Job], options: TransferOptions = TransferOptions(), *, report: ProgressReport = _no_report, links: Sequence[Link] | None = None) -> list[Outcome]:
    """Run every job concurrently; one Outcome per job, in order. Opening a link can raise
    LinkError (a bad connection string is bad input for the whole command). `links`: run on
    these open links (one per job, left open) instead of opening one per job's URL: a link
    that only one socket can hold (a vehicle that sends to our port) is shared so."""
    return [chain[0] for chain in run_job_chains([[job] for job in jobs], options, report=report, links=links)]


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


def upload(url: str, items: Sequence[MissionItem], options: TransferOptions = TransferOptions(), *, verify: bool = True, mission_type: int = MISSION_TYPE_MISSION) -> Outcome:
    """Upload one mission (or with `mission_type` MISSION_TYPE_FENCE, a fence) to one vehicle;
    raises the failure's PlannerError."""
    [outcome] = run_jobs([Job(label=url, url=url, operation="upload", items=tuple(items), verify=verify, mission_type=mission_type)], options)
    if outcome.error is not None:
        raise outcome.error
    return outcome


def download(url: str, options: TransferOptions = TransferOptions(), *, mission_type: int = MISSION_TYPE_MISSION) -> Outcome:
    """Download the mission (or with `mission_type` MISSION_TYPE_FENCE, the fence) of one
    vehicle; raises the failure's PlannerError."""
    [outcome] = run_jobs([Job(label=url, url=url, operation="download", mission_type=mission_type)], options)
    if outcome.error is not None:
        raise outcome.error
    return outcome
