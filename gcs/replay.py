"""`gcs replay DIR`: fly a planned mission on simulated vehicles and check every limit of the plan.

The vehicles: one `python -m sitl_mock` process per UAV on loopback (the default; each on a free
UDP port the OS gives it, or UAV i on base_port + 10 (i - 1) when the port is pinned), or, with
`vehicle="ardupilot-sitl"`, one ArduCopter SITL per UAV (`gcs.sitl`: no fixed ports either).
Each is booted at its UAV's launch point with sysid i, and then flown by the same driver as
`gcs fly` (`gcs.flight`): missions uploaded and read back (for SITL, the uav<N>.parm first,
as boot defaults; DIR/fence.waypoints, when there is one, goes up and is read back before each
vehicle's mission), pre-flight, GUIDED, arm, take-off, MISSION_START to all in one pass (t = 0 of the plan), the
status and fault watch, every link recorded as a .tlog. When every UAV has reached its landing
point (or has landed and disarmed, with `wait_landing`) the vehicles are stopped and the flight
is checked (`gcs.checks`): the mock's own truth logs for the mock, the recorded tlogs for SITL
(as `gcs check` reads a real fleet's).

Inputs in DIR: plan.json, uav<N>.waypoints (from `gcs export`), wakeup.csv (optional; the
authoritative wake-up schedule, else the plan's), for SITL uav<N>.parm and scripts/. Outputs:
DIR/replay.json (every check: value, limit, pass), DIR/replay.png (planned vs flown paths),
DIR/replay/ (per UAV: the tlog, the mock's flight log and stderr, or SITL's folder). Progress
goes to the `progress` callback (stderr in the CLI).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mission.errors import LinkError, PlanFileError, PlannerError
from mission.export.wakeup import wake_windows_in
from mission.export.waypoints import read_waypoints
from mission.fileio import atomic_output, write_atomic
from mission.geo import LocalFrame
from mission.items import MAV_CMD_DO_SEND_SCRIPT_MESSAGE, MissionItem
from mission.plan import Plan, WakeWindow
from mission.scenario import Propulsion
from sitl_mock.frame import GeoFrame
from sitl_mock.log import read_flight_log
from gcs.checks import Check, FlownUav, Options, failed, flown_from_log, validate

from gcs.flight import Fleet, FleetVehicle, FlightError, FlightOutcome, FlyOptions, PreflightLimits, fly
from gcs.params import ParamJob, run_param_jobs
from gcs.transfer import Job, TransferOptions, fence_summary, read_fence, run_job_chains
from mission.export.fence import FENCE_FILE, MISSION_TYPE_FENCE

REPLAY_FORMAT = "wsn-mission-replay"
REPLAY_VERSION = 1
#: With a pinned base port, UAV i listens on base + 10 (i - 1), ArduPilot SITL's -I spacing.
PORT_STEP = 10
#: The vehicles' bound for a plan without an acceleration limit: none, the speeds step at the
#: waypoints where the DO_CHANGE_SPEEDs run (the exporter's timing model). A large finite bound
#: is not "as written": each speed change dv at speed v costs dv^2 / (2 a v) of time, and at
#: 1000 m/s^2 the paper plan's stops and starts added up to 0.15 s for UAV 1 against 0.07 s for
#: UAV 2, 2-3 m of range where UAV 1 stops while UAV 2 flies on at 26 m/s.
AS_WRITTEN_ACCEL_MPS2 = math.inf
#: The bound of the arducopter leg model when neither the plan nor --accel-mps2 gives one: WPNAV_ACCEL.
ARDUCOPTER_ACCEL_MPS2 = 2.5

Progress = Callable[[str], None]


class ReplayError(PlannerError):
    """The replay could not be flown (a vehicle refused a command, did not start, timed out).
    A flight that did not happen is a failed check of the plan: exit status 1."""

    exit_status = 1


@dataclass(frozen=True, kw_only=True)
class ReplayConfig:
    speedup: float = 100.0
    # None: every vehicle takes a free port from the OS (two replays on one machine never meet);
    # a number pins UAV i to base_port + PORT_STEP (i - 1), and a port held elsewhere is an error.
    base_port: int | None = None
    host: str = "127.0.0.1"
    # The vehicles' acceleration bound (inf: none); None: the plan's own (scenario
    # uavs.max_accel_mps2), or, when the plan has none (the paper's), AS_WRITTEN_ACCEL_MPS2:
    # the missions flown as written.
    accel_mps2: float | None = None
    # How the vehicles fly the along-track speed (sitl-mock --leg-model): "as-written" (the
    # mission's speeds, bounded acceleration) or "arducopter" (like ArduCopter SITL).
    leg_model: str | None = None  # None: the plan's vehicle profile's (mission.profile)
    wait_landing: bool = False  # fly to touchdown (adds the descent: ~80 s simulated at 100 m)
    options: Options = field(default_factory=Options)
    plot: bool = True
    # Wall time for a COMMAND_ACK (three sends). Simulated vehicles share the machine with what
    # else runs there: with three ArduCopter SITLs beside them a mock once took over 3 s to answer.
    command_timeout_s: float = 10.0
    vehicle_module: str = "sitl_mock"
    # "mock" (sitl_mock processes) or "ardupilot-sitl" (ArduPilot's own SITL, `sitl` the
    # binary and `sitl_defaults` its copter.parm; their environment variables when None).
    vehicle: str = "mock"
    sitl: str | None = None
    sitl_defaults: str | None = None
    # A steady wind on every vehicle (m/s, and the direction it blows from, degrees from north):
    # the mock's --wind-mps/--wind-dir-deg, ArduPilot SITL's SIM_WIND_SPD/SIM_WIND_DIR.
    wind_mps: float = 0.0
    wind_dir_deg: float = 180.0


@dataclass(frozen=True, kw_only=True)
class ReplayResult:
    checks: tuple[Check, ...]
    wall_s: float  # whole replay: process start to flight logs read
    start_wall_s: float  # process start until every vehicle answered
    flight_wall_s: float  # mission start until every UAV was done
    upload_wall_s: float  # concurrent upload and readback of every mission
    takeoff_wall_s: float  # GUIDED, arm, take-off, climb to altitude
    validate_wall_s: float  # stopping the vehicles, reading the logs, the checks (and the plot)
    flown_sim_s: float  # simulated seconds from mission start to the last log line, longest UAV
    achieved_speedup: float  # simulated mission period (start to the last UAV at its landing point) / flight_wall_s
    start_spread_s: float  # largest difference between the UAVs' mission-start instants, simulated s
    ports: tuple[int, ...]  # the UDP port each UAV's vehicle listened on, UAV 1 first
    files: tuple[Path, ...]

    @property
    def passed(self) -> bool:
        return not failed(self.checks)


# --- vehicles ------------------------------------------------------------------------------


@dataclass
class _Vehicle:
    """One mock vehicle process."""

    uav_id: int
    sysid: int
    port: int
    mission: list[MissionItem]
    home: tuple[float, float, float]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None
    stderr_path: Path | None = None


def _read_missions(out: Path, plan: Plan) -> list[list[MissionItem]]:
    missions = []
    for u in plan.uavs:
        path = out / f"uav{u.id}.waypoints"
        if not path.exists():
            raise PlanFileError(f"{path}: no such mission file (write the missions with `gcs export {out / 'plan.json'} -o {out}`)")
        items = read_waypoints(path)
        if len(items) < 2:
            raise PlanFileError(f"{path}: the mission has no items beyond home")
        missions.append(items)
    return missions


def _propulsion_args(p: Propulsion) -> list[str]:
    out = []
    for name in ("blade_profile_w", "induced_w", "tip_speed_mps", "induced_velocity_mps", "fuselage_drag_ratio", "air_density_kgpm3", "rotor_solidity", "rotor_area_m2"):
        out.append(f"--propulsion={name}={getattr(p, name)!r}")
    return out


def _accel_mps2(cfg: ReplayConfig, plan: Plan) -> float:
    a = cfg.accel_mps2 if cfg.accel_mps2 is not None else plan.scenario.uavs.max_accel_mps2
    if not math.isfinite(a):
        # ArduCopter always has an acceleration limit: with no bound it flies its stock one.
        return ARDUCOPTER_ACCEL_MPS2 if leg_model_of(cfg, plan) == "arducopter" else AS_WRITTEN_ACCEL_MPS2
    return a


def _accel_text(a: float) -> str:
    return "no acceleration limit (speeds as written)" if math.isinf(a) else f"acceleration bound {a:g} m/s^2"


def _start(v: _Vehicle, cfg: ReplayConfig, plan: Plan, work: Path, clock_origin_s: float) -> None:
    v.stderr_path = work / f"uav{v.uav_id}.stderr"
    argv = [
        sys.executable,
        "-m",
        cfg.vehicle_module,
        "--listen",
        f"udpin:{cfg.host}:{v.port}",  # port 0: the vehicle binds a free one and prints it
        "--sysid",
        str(v.sysid),
        "--speedup",
        repr(cfg.speedup),
        "--log",
        str(v.log_path),
        f"--home={v.home[0]!r},{v.home[1]!r},{v.home[2]!r}",  # "=": a negative latitude is not an option
        "--accel-mps2",
        repr(_accel_mps2(cfg, plan)),
        # Only when chosen: the default command line stays what every vehicle module accepts.
        *(["--leg-model", leg_model_of(cfg, plan)] if leg_model_of(cfg, plan) != "as-written" else []),
        f"--clock-origin={clock_origin_s!r}",
        *(["--wind-mps", repr(cfg.wind_mps), "--wind-dir-deg", repr(cfg.wind_dir_deg)] if cfg.wind_mps > 0 else []),
        *_propulsion_args(plan.scenario.propulsion),
        *_script_args(v, work.parent / "scripts"),
    ]
    with v.stderr_path.open("wb") as err:
        v.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)


def _script_args(v: _Vehicle, scripts: Path) -> list[str]:
    """A vehicle whose mission has script wake-ups (UAV 1's) boots as its uav<N>.parm and the
    exported scripts/ set up a real one: the folder as its scripts, SCR_ENABLE 1. Only then, so
    the other vehicles' command lines stay what every vehicle module accepts."""
    if not scripts.is_dir() or not any(it.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE for it in v.mission):
        return []
    return [f"--scripts={scripts}", "--param=SCR_ENABLE=1"]


_LISTENING = re.compile(r"listening on udpin:[^\s:]+:(\d+)")


def _wait_listening(vehicles: Sequence[_Vehicle], timeout_s: float) -> None:
    """Each vehicle prints `... listening on udpin:HOST:PORT` on stderr once its socket is bound;
    the port it names is the one to talk to (the one the OS chose, when it was asked for 0)."""
    end = time.monotonic() + timeout_s
    pending = list(vehicles)
    while pending:
        for v in list(pending):
            assert v.proc is not None and v.stderr_path is not None
            text = v.stderr_path.read_text(encoding="utf-8", errors="replace")
            match = _LISTENING.search(text)
            if match is not None:
                v.port = int(match.group(1))
                pending.remove(v)
            elif v.proc.poll() is not None:
                last = text.strip().splitlines()[-1] if text.strip() else "no message"
                if "already in use" in text:  # a pinned port someone else holds: the user's to change
                    raise LinkError(f"uav {v.uav_id}: {last.removeprefix('sitl-mock: error: ')} (pick another --base-port, or leave it out for free ports)")
                raise ReplayError(f"uav {v.uav_id}: the vehicle process exited with status {v.proc.returncode}: {last[-300:]}")
        if pending and time.monotonic() > end:
            raise ReplayError(f"uav {pending[0].uav_id}: the vehicle did not start within {timeout_s:g} s")
        if pending:
            time.sleep(0.01)


def _stop(vehicles: Sequence[_Vehicle]) -> None:
    for v in vehicles:
        if v.proc is not None and v.proc.poll() is None:
            v.proc.send_signal(signal.SIGTERM)
    for v in vehicles:
        if v.proc is not None:
            try:
                v.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                v.proc.kill()
                v.proc.wait()


# --- the flight, as `gcs fly` flies it ----------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class _Flown:
    """Wall instants of the flight's phases (monotonic s) and its outcome."""

    t_ready: float
    t_upload: float
    t_armed: float
    t_start: float
    t_end: float
    outcome: FlightOutcome


#: Wall time the replay waits for each vehicle's heartbeat, at the start and in every transfer.
HEARTBEAT_WAIT_S = 30.0


def _fly_fleet(fleet: Fleet, plan: Plan, config: ReplayConfig, progress: Progress, *, params: Sequence[ParamJob] = (), fence: Sequence[MissionItem] = ()) -> _Flown:
    """Heartbeats, parameters (when given), the fence (when given) and missions with readback,
    each vehicle's fence before its mission, then `gcs.flight.fly`."""
    fleet.open()
    fleet.wait_heartbeats(HEARTBEAT_WAIT_S)
    t_ready = time.monotonic()
    links = [v.link for v in fleet.vehicles]
    # Every vehicle has been heard: a transfer waits for the next heartbeat as long as the fleet
    # did, since a simulated vehicle sharing a loaded machine can go quiet for over 5 s (a mock
    # beside three ArduCopter SITLs and another replay once did).
    link_options = TransferOptions(heartbeat_timeout_s=HEARTBEAT_WAIT_S)
    if params:
        for v, o in zip(fleet.vehicles, run_param_jobs(params, link_options, links=links)):  # type: ignore[arg-type]
            if o.error is not None:
                raise ReplayError(f"uav {v.uav_id}: parameters not set: {o.error}")
            progress(f"uav {v.uav_id}: {len(o.results)} parameters set and verified")
    t_up = time.monotonic()
    chains = []
    for v in fleet.vehicles:
        fenced = [Job(label=f"uav {v.uav_id}", url=v.url, operation="upload", items=tuple(fence), mission_type=MISSION_TYPE_FENCE, target_system=v.sysid)] if fence else []
        chains.append(fenced + [Job(label=f"uav {v.uav_id}", url=v.url, operation="upload", items=tuple(v.mission), target_system=v.sysid)])
    for v, done in zip(fleet.vehicles, run_job_chains(chains, link_options, links=links)):  # type: ignore[arg-type]
        if fence:
            f = done[0]
            if f.error is not None:
                raise ReplayError(f"uav {v.uav_id}: fence upload failed: {f.error}")
            progress(f"uav {v.uav_id}: fence: {fence_summary(fence)} uploaded and read back in {f.transfer_s:.2f} s ({f.retries} re-sends)")
        o = done[-1]
        if o.error is not None:
            raise ReplayError(f"uav {v.uav_id}: upload failed: {o.error}")
        progress(f"uav {v.uav_id}: {len(v.mission)} items uploaded and read back in {o.duration_s:.2f} s ({o.retries} re-sends)")
    fleet.announce()
    t_armed = time.monotonic()
    alt = float(plan.uavs[0].altitude_m)
    period = plan.slots * plan.slot_s
    landing_sim = (alt / 1.5 + 30.0) if config.wait_landing else 0.0
    options = FlyOptions(
        speedup=config.speedup,
        wait_landing=config.wait_landing,
        # a vehicle's GPS and home come within seconds of simulated time
        limits=PreflightLimits(wait_s=10.0 + 60.0 / config.speedup),
        climb_timeout_s=10.0 + 3.0 * alt / 2.5 / config.speedup,
        command_timeout_s=config.command_timeout_s,
        mission_timeout_s=10.0 + 3.0 * (period + 30.0 + landing_sim) / config.speedup,
        # a little more simulated time after a fault, so the log shows what the abort did
        after_abort_s=2.0 / config.speedup + 0.05,
        status_period_s=math.inf,
    )
    outcome = fly(fleet, plan, options)
    if not outcome.preflight_passed:
        bad = "; ".join(f"uav {c.uav_id} {c.name}: {c.detail}" for c in outcome.preflight if not c.passed)
        raise ReplayError(f"pre-flight failed: {bad}")
    t_start = fleet.mission_origin_s()
    for f in outcome.faults:
        progress(f"warning: {f.detail}; checking what was flown")
    t_end = t_start + outcome.flight_wall_s
    # A little more simulated time so the arrival's own log lines (NAV_LAND's) are written.
    settle = time.monotonic() + 2.0 / config.speedup + 0.05
    while time.monotonic() < settle:
        fleet.pump(0.005)
    return _Flown(t_ready=t_ready, t_upload=t_up, t_armed=t_armed, t_start=t_start, t_end=t_end, outcome=outcome)


# --- the replay ----------------------------------------------------------------------------


def replay(out_dir: str | os.PathLike[str], config: ReplayConfig = ReplayConfig(), *, progress: Progress = lambda _m: None) -> ReplayResult:
    """Fly DIR's plan on mock vehicles and validate it; raises PlanFileError for bad input and
    ReplayError when the flight could not be flown. Writes replay.json and replay.png; when the
    plan was read but the flight could not be flown, replay.json still says so (every check
    "not flown", with the reason), so a caller never meets a missing or stale report."""
    out = Path(out_dir)
    plan = Plan.load(out / "plan.json")
    if config.base_port is not None:
        top = config.base_port + PORT_STEP * (len(plan.uavs) - 1)
        if not (0 < config.base_port and top < 65536):
            raise PlanFileError(f"--base-port {config.base_port}: ports {config.base_port}..{top} are not all valid UDP ports (1-65535)")
    missions = _read_missions(out, plan)
    # The geofence goes up before each mission: read and checked before any vehicle starts.
    fence = read_fence(out / FENCE_FILE) if (out / FENCE_FILE).is_file() else ()
    windows = wake_windows_in(out, plan)
    if not (config.speedup > 0 and math.isfinite(config.speedup)):
        raise PlanFileError(f"speedup must be a positive number, got {config.speedup}")
    try:
        if config.vehicle == "ardupilot-sitl":
            return _replay_sitl(out, plan, missions, windows, config, progress, fence=fence)
        return _replay(out, plan, missions, windows, config, progress, fence=fence)
    except (ReplayError, LinkError) as exc:
        write_atomic(out / "replay.json", _not_flown_json(plan, config, str(exc)))
        raise


#: The checks a flown replay reports (gcs.checks, which reports the fence's rows whether or not
#: the plan has no-fly zones): a flight that did not happen fails each.
CHECK_NAMES = ("timing", "speed", "energy", "range", "separation", "wake-up", "data", "positioning", "fence")


def not_flown_checks(reason: str) -> list[Check]:
    return [Check(name=n, subject="all", value=None, limit=math.nan, unit="", passed=False, detail=f"not flown: {reason}") for n in CHECK_NAMES]


def _not_flown_json(plan: Plan, config: ReplayConfig, reason: str) -> str:
    checks = not_flown_checks(reason)
    data = {
        "format": REPLAY_FORMAT,
        "version": REPLAY_VERSION,
        "passed": False,
        "flown": False,
        "error": reason,
        "failed": [f"{c.name} ({c.subject})" for c in checks],
        "speedup": config.speedup,
        "checks": [{**c.to_dict(), "limit": None} for c in checks],
    }
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


def _replay(
    out: Path, plan: Plan, missions: list[list[MissionItem]], windows: list[WakeWindow], config: ReplayConfig, progress: Progress, *, fence: Sequence[MissionItem] = ()
) -> ReplayResult:
    top_port = None if config.base_port is None else config.base_port + PORT_STEP * (len(plan.uavs) - 1)
    stale = out / "replay.json"
    if stale.exists():
        stale.unlink()  # a previous run's verdict must not stand for this one
    work = out / "replay"
    work.mkdir(parents=True, exist_ok=True)
    home = plan.scenario.area.home
    plan_frame = LocalFrame.at(home)
    vehicles = []
    for i, (u, items) in enumerate(zip(plan.uavs, missions)):
        lat, lon = (float(v) for v in plan_frame.to_wgs84(u.launch_m))
        log_path = work / f"uav{u.id}.jsonl"
        if log_path.exists():
            log_path.unlink()  # never validate a previous run's log
        vehicles.append(
            _Vehicle(
                uav_id=u.id,
                sysid=i + 1,
                port=0 if config.base_port is None else config.base_port + PORT_STEP * i,
                mission=items,
                home=(lat, lon, home.alt_m),
                log_path=log_path,
            )
        )
    t0 = time.monotonic()
    where = "free ports" if config.base_port is None else f"ports {config.base_port}..{top_port}"
    progress(
        f"starting {len(vehicles)} vehicles on {config.host} {where} at speedup "
        f"{config.speedup:g}, {_accel_text(_accel_mps2(config, plan))}, {leg_model_of(config, plan)} leg model"
    )
    fleet = Fleet(
        [FleetVehicle(uav_id=v.uav_id, sysid=v.sysid, url="", mission=v.mission, launch_deg=v.home[:2]) for v in vehicles],
        record_dir=work,
        progress=progress,
    )
    try:
        for v in vehicles:
            _start(v, config, plan, work, t0)
        _wait_listening(vehicles, timeout_s=30.0)
        progress("vehicles listening on " + ", ".join(f"uav {v.uav_id} udp {config.host}:{v.port}" for v in vehicles))
        for v, fv in zip(vehicles, fleet.vehicles):
            fv.url = f"udpout:{config.host}:{v.port}"
        try:
            flight = _fly_fleet(fleet, plan, config, progress, fence=fence)
        except FlightError as exc:
            raise ReplayError(str(exc)) from None
    finally:
        fleet.close()
        _stop(vehicles)
    t_ready, t_up, t_armed, t_start, t_end = flight.t_ready, flight.t_upload, flight.t_armed, flight.t_start, flight.t_end
    progress(f"flown in {t_end - t_start:.2f} s wall; validating")
    frame = GeoFrame(lat0_deg=home.lat_deg, lon0_deg=home.lon_deg)
    flown: list[FlownUav] = []
    logs = []
    # Every vehicle's simulated clock started at t0, so the logs share one time base. Each log
    # is still read from its own mission start: a vehicle process scheduled a few milliseconds
    # late handles MISSION_START late, and at --speedup 100 that is seconds of simulated time, an
    # artefact of the mock (a real copter's link latency is milliseconds of real time). The
    # spread of the starts is measured and reported instead (start_spread_s, start_delays_s).
    t_zero = (t_start - t0) * config.speedup
    for v in vehicles:
        log = read_flight_log(v.log_path)
        logs.append(log)
        try:
            flown.append(flown_from_log(log, uav_id=v.uav_id, frame=frame))
        except ValueError as exc:
            raise ReplayError(str(exc)) from None
    starts = [lg.mission_start_s for lg in logs]
    checks = validate(plan, flown, frame=frame, windows=windows, options=config.options)
    spread = _start_spread_s(starts)
    wall = time.monotonic() - t0
    sim = max(float(lg.t_s[-1]) - t_zero for lg in logs if lg.t_s.size)
    delays = [None if st is None else st - t_zero for st in starts]
    # The mission as flown (start to the last UAV at its landing point) per wall second of flight,
    # the end seen through telemetry: what a user waits for, not the clock's nominal rate.
    ends = [f.end_s for f in flown if f.end_s is not None]
    mission_sim = max(ends) if ends else sim
    achieved = mission_sim / (t_end - t_start) if t_end > t_start else float("nan")
    files = [write_atomic(out / "replay.json", _report_json(plan, checks, config, wall, sim, t_ready - t0, t_end - t_start, spread, achieved, delays, [_uav_row(v.uav_id, v.sysid, v.port, v.mission, v.log_path) for v in vehicles]))]
    if config.plot:
        files.append(plot_paths(plan, flown, out / "replay.png", checks=checks))
    return ReplayResult(
        checks=tuple(checks),
        wall_s=wall,
        start_wall_s=t_ready - t0,
        flight_wall_s=t_end - t_start,
        upload_wall_s=t_armed - t_up,
        takeoff_wall_s=t_start - t_armed,
        validate_wall_s=time.monotonic() - t_end,
        flown_sim_s=sim,
        achieved_speedup=achieved,
        start_spread_s=spread,
        ports=tuple(v.port for v in vehicles),
        files=tuple(files),
    )


#: How to get an ArduCopter SITL binary, for the errors that need one.
HOW_TO_GET_SITL = (
    "build ArduPilot's SITL (./waf configure --board sitl && ./waf copter: build/sitl/bin/arducopter, "
    "defaults Tools/autotest/default_params/copter.parm) and give --sitl PATH --sitl-defaults FILE, "
    "or set ARDUCOPTER_SITL and ARDUCOPTER_DEFAULTS"
)


def sitl_paths(config: ReplayConfig) -> tuple[str, str]:
    """The SITL binary and its defaults file: the config's, else the environment's."""
    binary = config.sitl or os.environ.get("ARDUCOPTER_SITL")
    defaults = config.sitl_defaults or os.environ.get("ARDUCOPTER_DEFAULTS")
    if not binary or not defaults:
        raise PlanFileError(f"--vehicle ardupilot-sitl needs an ArduCopter SITL binary and its copter.parm: {HOW_TO_GET_SITL}")
    return binary, defaults


def _replay_sitl(
    out: Path, plan: Plan, missions: list[list[MissionItem]], windows: list[WakeWindow], config: ReplayConfig, progress: Progress, *, fence: Sequence[MissionItem] = ()
) -> ReplayResult:
    """The replay on ArduPilot's own SITL, checked from the recorded tlogs as a real fleet's."""
    from gcs.checks import PlanFrame, flown_from_record
    from gcs.commands.check import load_records
    from gcs.sitl import ArduCopterSitl

    binary, defaults = sitl_paths(config)
    stale = out / "replay.json"
    if stale.exists():
        stale.unlink()
    work = out / "replay"
    work.mkdir(parents=True, exist_ok=True)
    home = plan.scenario.area.home
    plan_frame = LocalFrame.at(home)
    launches = [tuple(float(x) for x in plan_frame.to_wgs84(u.launch_m)) for u in plan.uavs]
    parms = []
    for u in plan.uavs:
        parm = out / f"uav{u.id}.parm"
        if not parm.is_file():
            raise PlanFileError(f"{parm}: no such parameter file (ArduCopter flies the plan with it: `gcs export {out / 'plan.json'} -o {out}` writes it)")
        parms.append([parm])
    if config.wind_mps > 0:
        wind = work / "wind.parm"
        write_atomic(wind, f"SIM_WIND_SPD {config.wind_mps:g}\nSIM_WIND_DIR {config.wind_dir_deg:g}\n")
        parms = [p + [wind] for p in parms]
    scripts = out / "scripts"
    t0 = time.monotonic()
    progress(f"starting {len(plan.uavs)} ArduCopter SITL instances at speedup {config.speedup:g}")
    sitl_dir = work / "sitl"
    if sitl_dir.exists():
        shutil.rmtree(sitl_dir)  # never check a previous run's logs
    sitl_dir.mkdir()
    with ArduCopterSitl.start(
        binary,
        defaults,
        homes=[(lat, lon, home.alt_m) for lat, lon in launches],
        speedup=config.speedup,
        workdir=sitl_dir,
        instance_defaults=parms,
        scripts=scripts if scripts.is_dir() else None,
    ) as sitl:
        fleet = Fleet(
            [FleetVehicle(uav_id=u.id, sysid=inst.sysid, url=inst.url, mission=items, launch_deg=(lat, lon)) for u, items, inst, (lat, lon) in zip(plan.uavs, missions, sitl.instances, launches)],
            record_dir=work,
            progress=progress,
        )
        try:
            flight = _fly_fleet(fleet, plan, config, progress, fence=fence)
        except FlightError as exc:
            raise ReplayError(str(exc)) from None
        finally:
            fleet.close()
    progress(f"flown in {flight.t_end - flight.t_start:.2f} s wall; checking the flight logs")
    records = load_records(out, plan, {u.id: _flight_log(work, u.id, inst.workdir) for u, inst in zip(plan.uavs, sitl.instances)})
    frame = PlanFrame.of(plan)
    opts = config.options
    flown = [flown_from_record(r, frame=frame, propulsion=plan.scenario.propulsion, radius_m=opts.match_radius_m) for r, _ in records]
    checks = validate(plan, flown, frame=frame, windows=windows, options=opts)
    spread_sim = flight.outcome.start_spread_s * config.speedup if flight.outcome.start_spread_s is not None else 0.0
    wall = time.monotonic() - t0
    ends = [f.end_s for f in flown if f.end_s is not None]
    sim = max(float(r.t_s[-1]) for r, _ in records)
    achieved = (max(ends) if ends else sim) / (flight.t_end - flight.t_start) if flight.t_end > flight.t_start else float("nan")
    rows = [_uav_row(u.id, inst.sysid, int(inst.url.rsplit(":", 1)[1]), items, work / f"uav{u.id}.tlog") for u, items, inst in zip(plan.uavs, missions, sitl.instances)]
    files = [write_atomic(out / "replay.json", _report_json(plan, checks, config, wall, sim, flight.t_ready - t0, flight.t_end - flight.t_start, spread_sim, achieved, [None] * len(rows), rows))]
    if config.plot:
        files.append(plot_paths(plan, flown, out / "replay.png", checks=checks))
    return ReplayResult(
        checks=tuple(checks),
        wall_s=wall,
        start_wall_s=flight.t_ready - t0,
        flight_wall_s=flight.t_end - flight.t_start,
        upload_wall_s=flight.t_armed - flight.t_upload,
        takeoff_wall_s=flight.t_start - flight.t_armed,
        validate_wall_s=time.monotonic() - flight.t_end,
        flown_sim_s=sim,
        achieved_speedup=achieved,
        start_spread_s=spread_sim,
        ports=tuple(int(r["port"]) for r in rows),
        files=tuple(files),
    )


def leg_model_of(cfg: ReplayConfig, plan: Plan) -> str:
    """The mock's leg model: the one asked for, else the plan's vehicle profile's."""
    return cfg.leg_model if cfg.leg_model is not None else plan.scenario.vehicle.leg_model


def _flight_log(work: Path, uav: int, sitl_dir: Path) -> Path:
    """The log a SITL flight is judged from: the vehicle's own DataFlash log when it wrote one,
    copied to work/uav<N>.BIN (its clock is the vehicle's: a tlog stamps events with the ground
    station's receive time, and at a speed-up of 10 the link's 20 ms are 0.2 s of flight, a
    couple of metres at cruise), else the tlog the ground station recorded."""
    logs = sorted((sitl_dir / "logs").glob("*.BIN"), key=lambda p: p.stat().st_mtime)
    if not logs:
        return work / f"uav{uav}.tlog"
    dest = work / f"uav{uav}.BIN"
    shutil.copyfile(logs[-1], dest)
    return dest


def _start_spread_s(starts: Sequence[float | None]) -> float:
    """How far apart the UAVs' mission starts were, simulated seconds (the logs share a clock)."""
    known = [s for s in starts if s is not None]
    return max(known) - min(known) if len(known) > 1 else 0.0


def _uav_row(uav_id: int, sysid: int, port: int, mission: Sequence[MissionItem], log: Path) -> dict[str, Any]:
    """One UAV's line of replay.json: who it was, where it listened, what it flew and logged."""
    return {"id": uav_id, "sysid": sysid, "port": port, "items": len(mission), "flight_log": log.name}


def _report_json(
    plan: Plan,
    checks: Sequence[Check],
    config: ReplayConfig,
    wall_s: float,
    sim_s: float,
    start_s: float,
    flight_s: float,
    spread_s: float,
    achieved: float,
    delays_s: Sequence[float | None],
    uavs: Sequence[dict[str, Any]],
) -> str:
    data = {
        "format": REPLAY_FORMAT,
        "version": REPLAY_VERSION,
        "passed": not failed(checks),
        "failed": [f"{c.name} ({c.subject})" for c in failed(checks)],
        "speedup": config.speedup,
        "accel_mps2": None if math.isinf(_accel_mps2(config, plan)) else _accel_mps2(config, plan),  # null: no limit
        "wall_s": round(wall_s, 4),
        "start_wall_s": round(start_s, 4),
        "flight_wall_s": round(flight_s, 4),
        "flown_sim_s": round(sim_s, 3),
        "achieved_speedup": round(achieved, 2) if math.isfinite(achieved) else None,
        "start_spread_s": round(spread_s, 4),
        "start_delays_s": [None if d is None else round(d, 4) for d in delays_s],
        "flown": True,
        "ports": {"host": config.host, "pinned": config.base_port is not None},
        "uavs": list(uavs),
        "checks": [c.to_dict() for c in checks],
    }
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


def plot_paths(plan: Plan, flown: Sequence[FlownUav], path: Path, *, checks: Sequence[Check] | None = None) -> Path:
    """Planned (dashed, slot boundaries) vs flown (solid) paths, starts and ends, sensors and
    POPs, as PNG; with `checks`, the verdict and the failed checks in the title."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    period = plan.slots * plan.slot_s
    tracks = []
    for u, f in zip(plan.uavs, flown):
        span = (f.t_s >= 0) & (f.t_s <= (f.end_s if f.end_s is not None else period) + 1e-9)
        tracks.append(f.xy_m[span])
    centres = np.array([s.estimate_m for s in plan.sensors]).reshape(-1, 2)
    pops = [s.pop.positions_m for s in plan.sensors if s.pop is not None]
    pts = np.vstack([*(u.positions_m for u in plan.uavs), *tracks, centres, *pops]).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = (pts.min(axis=0), pts.max(axis=0)) if pts.size else (np.zeros(2), np.ones(2))
    span_xy = np.maximum(hi - lo, 1.0)
    # Limits hug the data (equal scale, the box shaped to them): a fixed 8 x 6 box left a flat
    # survey area with 40% of the height empty. A near-straight flight still gets some height.
    span_xy = np.maximum(span_xy, 0.2 * span_xy.max())
    mid = (lo + hi) / 2
    half = 0.53 * span_xy + 0.01 * span_xy.max()  # room for the markers, little more
    ratio = half[1] / half[0]
    box = (7.5, max(7.5 * ratio, 1.5)) if ratio <= 1 else (max(7.5 / ratio, 1.5), 7.5)

    fig, ax = plt.subplots(figsize=(box[0] + 3.0, box[1] + 1.8), dpi=110)
    for k, (u, xy) in enumerate(zip(plan.uavs, tracks)):
        c = colours[k % len(colours)]
        # flown wide and pale underneath, planned thin and dashed on top: where they agree both show
        ax.plot(xy[:, 0], xy[:, 1], "-", color=c, lw=4, alpha=0.35, label=f"uav {u.id} flown")
        ax.plot(u.positions_m[:, 0], u.positions_m[:, 1], "--", color=c, lw=1, zorder=3, label=f"uav {u.id} planned")
    uc = [colours[k % len(colours)] for k in range(len(plan.uavs))]
    for i, marker, name in ((0, "o", "start"), (-1, "s", "end")):
        ends = np.array([u.positions_m[i] for u in plan.uavs]).reshape(-1, 2)
        ax.scatter(ends[:, 0], ends[:, 1], marker=marker, s=40, c=uc, edgecolors="k", linewidths=0.8, zorder=5, label=f"planned {name}")
    ax.scatter(centres[:, 0], centres[:, 1], marker="^", color="k", zorder=3, label="sensors")
    for j, p in enumerate(pops):
        ax.scatter(p[:, 0], p[:, 1], marker="o", facecolors="none", edgecolors="r", zorder=4, label="POPs" if j == 0 else None)
    ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
    ax.set_ylim(mid[1] - half[1], mid[1] + half[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    title, colour = "planned vs flown paths", "k"
    if checks is not None:
        bad = [c for c in checks if not c.passed]
        if not checks:
            verdict = "no checks"
        elif not bad:
            verdict, colour = f"PASS: all {len(checks)} checks", "tab:green"
        else:
            subjects: dict[str, list[str]] = {}
            for c in bad:
                subjects.setdefault(c.name, []).append(c.subject.replace(" ", "\u00a0"))  # wrapped between subjects, never inside one
            named = "; ".join(f"{n} ({', '.join(s[:3])}{f' +{len(s) - 3} more' if len(s) > 3 else ''})" for n, s in subjects.items())
            verdict, colour = f"FAIL: {len(bad)} of {len(checks)} checks: {named}", "tab:red"
        lines = textwrap.wrap(verdict, width=int(12 * (box[0] + 3.0)))
        title = "\n".join(lines[:4] + (["…"] if len(lines) > 4 else [])) + f"\n{title}"
    ax.set_title(title, color=colour, fontsize=10)
    legend = ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for handle, text in zip(legend.legend_handles, legend.get_texts()):
        if text.get_text() in ("planned start", "planned end"):
            handle.set_facecolor("0.85")  # drawn in every UAV's colour: a grey key, not UAV 1's
    with atomic_output(path) as fh:
        fig.savefig(fh, format="png", bbox_inches="tight")
    plt.close(fig)
    return path


def format_table(checks: Sequence[Check]) -> str:
    """The checks as a plain-text table (stdout)."""

    def num(v: float | None) -> str:
        if v is None or not math.isfinite(v):
            return "-"
        return f"{v:.6g}"

    rows = [("check", "subject", "value", "limit", "unit", "result")]
    for c in checks:
        rows.append((c.name, c.subject, num(c.value), ("≥ " if c.lower else "≤ ") + num(c.limit), c.unit, "pass" if c.passed else "FAIL"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines) + "\n"
