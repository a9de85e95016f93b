"""`gcs fly DIR --connect URL ...`: fly a plan's missions on real vehicles (or a SITL), one URL
per UAV in id order.

Pre-flight per vehicle, each check named (heartbeat, GPS, the autopilot's pre-arm state, battery,
home at the launch point, the mission on the vehicle equal to DIR/uav<N>.waypoints: uploaded
with readback by `--upload` (after DIR/fence.waypoints, the geofence, when there is one: each
vehicle's fence uploaded and read back before its mission), else read back only; the parameters equal to DIR/uav<N>.parm: set
and confirmed by `--params`, else read back only). Then,
after `--yes` or a typed confirmation: GUIDED, arm, take off, and MISSION_START to all at once.
While flying, a status line per second on stderr; every vehicle's telemetry goes to
DIR/flight/uav<N>.tlog. A silent vehicle, a mode change not ours, a failsafe or Ctrl-C sends the
others the `--abort` action and the recording goes on. When the missions end (or after an abort)
the records are checked as `gcs check` does.

Exit status: 0 flown and every check passes; 1 a pre-flight check, a fault or a flight check
failed, or the flight was not confirmed; 2 bad input (no plan, wrong number of URLs, no confirmation possible).
"""

from __future__ import annotations

import argparse
import signal
from collections.abc import Sequence
from dataclasses import replace
import sys
from pathlib import Path

from gcs import params as gcs_params
from gcs.flight import ABORT_MODES, Fleet, FleetVehicle, FlyOptions, PreflightCheck, PreflightLimits, fly, format_preflight
from gcs.transfer import Job, TransferOptions, fence_summary, read_fence, run_job_chains
from mission.argtypes import number_arg
from mission.errors import PlanFileError
from mission.export.fence import FENCE_FILE, MISSION_TYPE_FENCE
from mission.items import MissionItem
from mission.export.waypoints import read_waypoints
from mission.geo import LocalFrame
from mission.readback import differences
from mission.mavlink2 import signing_key
from mission.plan import Plan
from mission.protocol import to_wire

_seconds = number_arg(what="seconds", gt=0.0)
_metres = number_arg(what="metres", gt=0.0)
_percent = number_arg(int, what="a percentage", ge=0, le=100)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a plan on real vehicles: pre-flight, synchronised start, live status, records, checks")
    p.add_argument("dir", metavar="DIR", help="folder with plan.json and uav<N>.waypoints (gcs plan / gcs export)")
    p.add_argument("--connect", action="append", required=True, metavar="URL", help="vehicle connection, one per UAV in id order (e.g. udpout:10.0.0.11:14550, tcp:127.0.0.1:5760)")
    p.add_argument(
        "--upload",
        action="store_true",
        help=f"upload the missions (with readback) before the pre-flight, each after DIR/{FENCE_FILE} when there is one; default: read back and compare only",
    )
    p.add_argument("--params", action="store_true", help="set and verify DIR/uav<N>.parm on each vehicle first")
    p.add_argument("--yes", action="store_true", help="arm and fly without asking (needed when there is no terminal to ask on)")
    p.add_argument("--dry-run", action="store_true", help="the pre-flight only: nothing is armed")
    p.add_argument("--abort", choices=sorted(ABORT_MODES), default="loiter", metavar="MODE", help=f"what the others are sent when a vehicle fails or on Ctrl-C: {', '.join(sorted(ABORT_MODES))} (default %(default)s)")
    p.add_argument("--link-timeout", type=_seconds, default=5.0, metavar="S", help="a vehicle silent this long is a fault (default %(default)g s)")
    p.add_argument("--home-tolerance", type=_metres, default=5.0, metavar="M", help="home this far from the launch point at most (default %(default)g m)")
    p.add_argument("--min-battery", type=_percent, default=30, metavar="PCT", help="battery remaining at least (default %(default)s %%)")
    p.add_argument("--preflight-wait", type=_seconds, default=60.0, metavar="S", help="wait this long for GPS fixes, homes and pre-arm (default %(default)g s)")
    p.add_argument("--heartbeat-timeout", type=_seconds, default=10.0, metavar="S", help="wait this long for every vehicle's heartbeat (default %(default)g s)")
    p.add_argument("--speedup", type=_seconds, default=1.0, metavar="X", help="simulated seconds per wall second, for a SITL or mock (default %(default)g: real time)")
    p.add_argument("--wait-landing", action="store_true", help="fly on until every UAV has landed and disarmed")
    p.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing: 64 hex digits, or a passphrase (SHA-256, as MAVProxy)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or status lines on stderr")
    p.set_defaults(func=run)


def fleet_for(out: Path, plan: Plan, urls: list[str]) -> list[FleetVehicle]:
    """One FleetVehicle per plan UAV, URL i to UAV i; bad input before anything is sent."""
    if len(urls) != len(plan.uavs):
        raise PlanFileError(f"the plan has {len(plan.uavs)} UAVs but {len(urls)} --connect given: give one per UAV, in id order")
    frame = LocalFrame.at(plan.scenario.area.home)
    vehicles = []
    for u, url in zip(plan.uavs, urls):
        path = out / f"uav{u.id}.waypoints"
        if not path.is_file():
            raise PlanFileError(f"{path}: no such mission file (write the missions with `gcs export {out / 'plan.json'} -o {out}`)")
        lat, lon = (float(x) for x in frame.to_wgs84(u.launch_m))
        vehicles.append(FleetVehicle(uav_id=u.id, sysid=0, url=url, mission=read_waypoints(path), launch_deg=(lat, lon)))
    return vehicles


def mission_checks(fleet: Fleet, args: argparse.Namespace, *, fence: Sequence[MissionItem] = ()) -> list[PreflightCheck]:
    """Parameters (with --params) and missions onto the vehicles, or the missions read back.
    With --upload and a `fence`, each vehicle's fence goes up (and is read back) before its
    mission: a `fence` check, and no mission for a vehicle whose fence failed."""
    key = signing_key(args.signing_key) if args.signing_key is not None else None
    options = TransferOptions(heartbeat_timeout_s=args.heartbeat_timeout, signing_key=key)
    links = [v.link for v in fleet.vehicles]
    assert all(link is not None for link in links)
    checks: list[PreflightCheck] = []
    failed: set[int] = set()
    have_parm = all((Path(args.dir) / f"uav{v.uav_id}.parm").is_file() for v in fleet.vehicles)
    if args.params or have_parm:
        # With --params: set and confirm; without: read back and compare, so a vehicle flying
        # other speeds or limits than the plan was exported for is caught before it arms.
        pairs = [(f"uav{v.uav_id}", Path(args.dir) / f"uav{v.uav_id}.waypoints") for v in fleet.vehicles]
        jobs = gcs_params.param_jobs(Path(args.dir), pairs, [v.url for v in fleet.vehicles], "")
        jobs = [replace(j, target_system=v.sysid, read_only=not args.params) for j, v in zip(jobs, fleet.vehicles)]
        for v, o in zip(fleet.vehicles, gcs_params.run_param_jobs(jobs, options, links=links)):  # type: ignore[arg-type]
            ok = o.error is None
            done = "set and verified" if args.params else f"as in uav{v.uav_id}.parm"
            checks.append(PreflightCheck(uav_id=v.uav_id, name="parameters", passed=ok, detail=f"{len(o.results)} {done}" if ok else str(o.error)))
            if not ok:
                failed.add(v.uav_id)
    op = "upload" if args.upload else "download"
    todo = [v for v in fleet.vehicles if v.uav_id not in failed]
    chains = []
    for v in todo:
        mission = Job(label=f"uav {v.uav_id}", url=v.url, operation=op, items=tuple(v.mission), target_system=v.sysid)
        fenced = [Job(label=mission.label, url=v.url, operation="upload", items=tuple(fence), mission_type=MISSION_TYPE_FENCE, target_system=v.sysid)] if args.upload and fence else []
        chains.append(fenced + [mission])
    for v, chain, done in zip(todo, chains, run_job_chains(chains, options, links=[v.link for v in todo])):  # type: ignore[misc]
        if len(chain) == 2:
            f = done[0]
            ok = f.error is None
            checks.append(PreflightCheck(uav_id=v.uav_id, name="fence", passed=ok, detail=f"{fence_summary(fence)} uploaded and read back" if ok else str(f.error)))
            if not ok:
                checks.append(PreflightCheck(uav_id=v.uav_id, name="mission", passed=False, detail=f"not uploaded: the fence did not go up ({FENCE_FILE})"))
                continue
        o = done[-1]
        if o.error is not None:
            checks.append(PreflightCheck(uav_id=v.uav_id, name="mission", passed=False, detail=str(o.error)))
            continue
        if args.upload:
            checks.append(PreflightCheck(uav_id=v.uav_id, name="mission", passed=True, detail=f"{len(v.mission)} items uploaded and read back"))
            continue
        # What the mission means, as the upload's readback compares it: ArduPilot stores its own
        # home as item 0, frame 0 for commands without a position, whole centimetres.
        diffs = differences([to_wire(i) for i in v.mission], list(o.items))
        detail = f"{len(v.mission)} items on the vehicle as in uav{v.uav_id}.waypoints" if not diffs else f"the vehicle's mission differs from uav{v.uav_id}.waypoints: {diffs[0]} (use --upload)"
        checks.append(PreflightCheck(uav_id=v.uav_id, name="mission", passed=not diffs, detail=detail))
    fleet.announce()
    return checks


def _confirm(args: argparse.Namespace, n: int) -> bool:
    if args.yes:
        return True
    if not sys.stdin.isatty():
        raise PlanFileError("nothing armed: there is no terminal to confirm on; pass --yes to arm and fly")
    answer = input(f"arm {n} vehicles and fly the mission? type 'fly' to go: ")
    return answer.strip().lower() == "fly"


def run(args: argparse.Namespace) -> int:
    # SIGINT is the operator's abort (the fleet goes to --abort). A process started in the
    # background of a shell script inherits SIGINT ignored, and Python then leaves it so: a
    # `kill -INT` from a supervisor would be lost in flight.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    out = Path(args.dir)
    plan = Plan.load(out / "plan.json")
    vehicles = fleet_for(out, plan, args.connect)
    # The geofence goes up with the missions (before each): read and checked before anything is sent.
    fence = read_fence(out / FENCE_FILE) if args.upload and (out / FENCE_FILE).is_file() else ()
    if args.params:
        for v in vehicles:
            if not (out / f"uav{v.uav_id}.parm").is_file():
                raise PlanFileError(f"--params: no {out / f'uav{v.uav_id}.parm'} (gcs export writes it)")

    def progress(message: str) -> None:
        if not args.quiet:
            print(f"[fly] {message}", file=sys.stderr, flush=True)

    record = out / "flight"
    fleet = Fleet(vehicles, record_dir=record, progress=progress)
    options = FlyOptions(
        abort=args.abort,
        link_timeout_s=args.link_timeout,
        limits=PreflightLimits(min_battery_pct=args.min_battery, home_tolerance_m=args.home_tolerance, wait_s=args.preflight_wait),
        dry_run=args.dry_run,
        wait_landing=args.wait_landing,
        speedup=args.speedup,
        # ten seconds of the vehicles' time, so a sped-up SITL or mock is not waited on for long
        after_abort_s=10.0 / args.speedup,
    )
    key = signing_key(args.signing_key) if args.signing_key is not None else None
    try:
        fleet.open(signing_key=key)
        fleet.wait_heartbeats(args.heartbeat_timeout)
        progress("every vehicle heard: " + ", ".join(f"uav {v.uav_id} = sysid {v.sysid}" for v in vehicles))
        transfer = mission_checks(fleet, args, fence=fence)
        shown = []

        def confirm(preflight: Sequence[PreflightCheck]) -> bool:
            # The operator sees every check before being asked to arm.
            print(format_preflight(transfer + list(preflight)), end="", flush=True)
            shown.append(True)
            return all(c.passed for c in transfer) and _confirm(args, len(vehicles))

        outcome = fly(fleet, plan, options, confirm=confirm, status=lambda line: None if args.quiet else print(line, file=sys.stderr, flush=True))
    finally:
        fleet.close()
    checks = transfer + list(outcome.preflight)
    if not shown:
        print(format_preflight(checks), end="")
    if not all(c.passed for c in checks):
        bad = ", ".join(f"{c.name} (uav {c.uav_id})" for c in checks if not c.passed)
        print(f"gcs fly: pre-flight failed: {bad}; nothing was armed", file=sys.stderr)
        return 1
    if not outcome.flown:
        if args.dry_run:
            print("dry run: pre-flight passed, nothing armed")
            return 0
        print("gcs fly: not confirmed: nothing was armed", file=sys.stderr)
        return 1
    print(f"mission starts within {outcome.start_spread_s * 1000:.0f} ms wall; flown for {outcome.flight_wall_s:.1f} s wall")
    print(f"recorded {', '.join(str(record / f'uav{v.uav_id}.tlog') for v in vehicles)}")
    for f in outcome.faults:
        print(f"gcs fly: fault: {f.detail}", file=sys.stderr)
    from gcs.commands.check import check_records  # the flight checks read the records just written

    status = check_records(out, plan, {v.uav_id: record / f"uav{v.uav_id}.tlog" for v in vehicles}, quiet=args.quiet)
    if outcome.faults:
        return 1
    return status
