"""`gcs upload`: upload missions over MAVLink, verify each by reading it back.

    gcs upload FILE.waypoints --connect URL
    gcs upload DIR --connect URL1 --connect URL2 ...     (DIR/uav1.waypoints to URL1, ...)
    gcs upload DIR --only uav2,uav3 --connect URL1 --connect URL2    (uav2 to URL1, uav3 to URL2)
    gcs upload DIR --params [--reboot] --connect URL ...   (DIR/uav<N>.parm first; gcs.params)
    gcs upload fence.waypoints --connect URL             (a file of fence items: the FENCE type)

A directory with a `fence.waypoints` (mission.export.fence.FENCE_FILE) sends that fence to every
vehicle as MAV_MISSION_TYPE_FENCE before the vehicle's mission, read back and verified as the
mission is (`--no-fence` leaves the vehicles' fences alone); a vehicle whose fence fails gets no
mission. The fence file is checked before anything is sent (every item a fence command, every
polygon's vertex count right).

A directory's missions are all uploaded or the command refuses (exit 2, nothing sent): fewer
--connect than missions names the ones left out, so a forgotten URL is not a silent half upload.

All vehicles are served at once. Success is reported per vehicle only after MISSION_ACK
ACCEPTED and a readback that means the mission sent (mission.readback); a failure is one line
on stderr naming the vehicle and what went wrong (exit 2 for a link, protocol or timeout error,
1 for a readback mismatch).
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from dataclasses import replace
from pathlib import Path

from gcs import params as gcs_params
from gcs.transfer import DEFAULT_HEARTBEAT_TIMEOUT_S, Job, Outcome, TransferOptions, check_fence, fence_summary, is_fence, is_fence_job, read_fence, run_job_chains
from mission.argtypes import number_arg
from mission.errors import PlanFileError
from mission.export.fence import FENCE_FILE, MISSION_TYPE_FENCE
from mission.export.waypoints import read_waypoints
from mission.items import MissionItem
from mission.mavlink2 import signing_key
from mission.progress import Progress
from mission.protocol import SPEC_RETRIES, SPEC_TIMEOUT_S, TransferConfig

#: Missions at least this long get progress lines on stderr.
PROGRESS_MIN_ITEMS = 100
PROGRESS_PERIOD_S = 0.5


_positive = number_arg(what="seconds", gt=0.0)
_count = number_arg(int, what="a whole number", ge=0)


def add_transfer_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by upload and download."""
    p.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing: 64 hex digits, or a passphrase (SHA-256, as MAVProxy)")
    p.add_argument("--timeout", type=_positive, default=SPEC_TIMEOUT_S, metavar="S", help="per-step timeout and ceiling of the adaptive one (default %(default)s s, the spec's)")
    p.add_argument("--retries", type=_count, default=SPEC_RETRIES, metavar="N", help="give up a step after (1 + N) x timeout without progress (default %(default)s)")
    p.add_argument("--spec-timing", action="store_true", help="the spec's fixed timeouts and one request at a time (no adaptive timing, no pipelining)")
    p.add_argument("--heartbeat-timeout", type=_positive, default=DEFAULT_HEARTBEAT_TIMEOUT_S, metavar="S", help="wait this long for a vehicle's heartbeat (default %(default)s s)")
    p.add_argument("--target-system", type=int, metavar="ID", help="talk to this system id (default: the first vehicle heard)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def transfer_options(args: argparse.Namespace) -> TransferOptions:
    config = TransferConfig(timeout_s=args.timeout, retries=args.retries, adaptive=not args.spec_timing, window=1 if args.spec_timing else TransferConfig().window)
    key = signing_key(args.signing_key) if args.signing_key is not None else None
    return TransferOptions(config=config, heartbeat_timeout_s=args.heartbeat_timeout, signing_key=key)


class ProgressPrinter:
    """Progress per vehicle on stderr: large missions only, at most every PROGRESS_PERIOD_S."""

    def __init__(self, *, quiet: bool, command: str) -> None:
        self.quiet = quiet
        self.command = command
        self.last: dict[tuple[str, str], float] = {}

    def __call__(self, label: str, progress: Progress) -> None:
        if self.quiet or progress.total < PROGRESS_MIN_ITEMS:
            return
        key = (label, progress.stage)
        now = time.monotonic()
        final = progress.step >= progress.total
        if not final and now - self.last.get(key, -1e9) < PROGRESS_PERIOD_S:
            return
        self.last[key] = now
        print(f"gcs {self.command}: {label}: {progress.stage} {progress.step}/{progress.total}", file=sys.stderr, flush=True)


def report_outcomes(command: str, outcomes: list[Outcome], *, not_run: dict[int, str] | None = None) -> int:
    """One result line per job on stdout, one error line per failure on stderr; the exit
    status of the first failure (0 when all succeeded). A fence's line says
    `fence: N vertices in K polygons verified`. `not_run`: per index into `outcomes`, what was not
    done because that job failed (said at the end of its error line)."""
    status = 0
    for k, o in enumerate(outcomes):
        if o.error is None:
            rtt = f", rtt {o.rtt_s * 1000:.1f} ms" if o.rtt_s is not None else ""
            if is_fence_job(o.job):
                what = "verified" if o.verified else ("uploaded" if o.job.operation == "upload" else "downloaded")
                print(f"{o.job.label} {o.job.url}: fence: {fence_summary(o.items)} {what} in {o.transfer_s:.2f} s, {o.retries} retries{rtt}")
                continue
            what = "uploaded and verified" if o.verified else ("uploaded" if o.job.operation == "upload" else "downloaded")
            print(f"{o.job.label} {o.job.url}: {what} {len(o.items)} items in {o.transfer_s:.2f} s, {o.retries} retries{rtt}")
        else:
            # "fence: " once the vehicle was heard: a missing heartbeat is no fault of the fence
            what = "fence: " if is_fence_job(o.job) and o.system is not None else ""
            left = f"; {not_run[k]}" if not_run and k in not_run else ""
            print(f"gcs {command}: error: {o.job.label} ({o.job.url}): {what}{o.error}{left}", file=sys.stderr)
            if status == 0:
                status = o.error.exit_status
    return status


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("upload", help="upload .waypoints missions over MAVLink (with readback verification)")
    p.add_argument(
        "path",
        metavar="PATH",
        help=f"a .waypoints file (one vehicle: a mission, or a fence when every item is a fence command) or a directory with "
        f"uav1.waypoints, uav2.waypoints, ... (and {FENCE_FILE}, every vehicle's fence)",
    )
    p.add_argument("--connect", action="append", required=True, metavar="URL", help="vehicle connection (pymavlink syntax, e.g. udpout:127.0.0.1:14550); repeat per vehicle")
    p.add_argument(
        "--only",
        type=_mission_list,
        metavar="LIST",
        help="a directory's missions to upload, comma-separated (e.g. uav1,uav3); the Nth --connect goes to the Nth named (default: all, uav1 to the first)",
    )
    p.add_argument("--no-verify", action="store_true", help="skip the readback (success after MISSION_ACK ACCEPTED alone)")
    p.add_argument(
        "--compare-home",
        action="store_true",
        help="readback compares item 0's position too (ArduPilot replaces it with its own home, so off by default)",
    )
    p.add_argument(
        "--params",
        nargs="?",
        const="",
        default=None,
        metavar="FILE",
        help="before the missions, set and verify ArduPilot parameters: DIR/uav<N>.parm, or FILE (default NAME.parm beside the mission) for one file",
    )
    p.add_argument(
        "--reboot",
        action="store_true",
        help="with --params: reboot a vehicle whose SCR_ENABLE changed (it takes effect only at boot), wait until it is out of BOOT, "
        "then set the script's WSN_* parameters and upload its mission",
    )
    p.add_argument(
        "--no-fence",
        action="store_true",
        help=f"do not upload DIR/{FENCE_FILE} (by default it goes to every vehicle as its geofence, read back and verified, before its mission)",
    )
    add_transfer_arguments(p)
    p.set_defaults(func=run)


_MISSION_LABEL = re.compile(r"uav[1-9][0-9]*")


def _mission_list(text: str) -> tuple[str, ...]:
    """--only's value: uav<N> labels, comma-separated, each once."""
    labels = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in labels if not _MISSION_LABEL.fullmatch(t)]
    if bad or not labels:
        raise argparse.ArgumentTypeError(f"{bad[0] if bad else text!r} is not a mission: expected uav<N>[,uav<M>...], e.g. uav1,uav3")
    if len(set(labels)) != len(labels):
        raise argparse.ArgumentTypeError(f"{text!r} names a mission twice")
    return labels


def _directory_missions(path: Path) -> list[str]:
    """The uav<N> labels of path's uav<N>.waypoints files, in N order."""
    labels = [f.stem for f in path.glob("uav*.waypoints") if _MISSION_LABEL.fullmatch(f.stem) and f.is_file()]
    return sorted(labels, key=lambda label: int(label[3:]))


def missions_for(path: Path, urls: list[str], only: tuple[str, ...] | None = None) -> list[tuple[str, Path]]:
    """(label, file) per URL: a file goes to the one URL; a directory's uavN.waypoints to URL N,
    or with `only` the Nth named mission to URL N. Every mission of the directory must have a
    URL unless `only` leaves it out."""
    if path.is_dir():
        if only is not None:
            labels = list(only)
            if len(urls) != len(labels):
                raise PlanFileError(f"--only names {len(labels)} mission(s) ({', '.join(labels)}) but {len(urls)} --connect given; give one --connect per mission named")
        else:
            labels = [f"uav{i}" for i in range(1, len(urls) + 1)]
        pairs = [(label, path / f"{label}.waypoints") for label in labels]
        missing = [str(f) for _, f in pairs if not f.is_file()]
        if missing:
            if only is not None:
                raise PlanFileError(f"--only {','.join(only)}: no {missing[0]}")
            raise PlanFileError(f"{len(urls)} vehicles given but no {missing[0]} (expected uav1.waypoints .. uav{len(urls)}.waypoints in {path})")
        left_out = [label for label in _directory_missions(path) if label not in labels]
        if left_out and only is None:
            raise PlanFileError(
                f"{path} has {len(left_out) + len(labels)} missions but {len(urls)} --connect given: {', '.join(left_out)} would not be uploaded; "
                f"give one --connect per mission, or choose with --only {','.join(labels)}"
            )
        return pairs
    if not path.exists():
        raise PlanFileError(f"{path}: no such mission file or directory")
    if only is not None:
        raise PlanFileError(f"--only chooses among a directory's missions; {path} is one mission file")
    if len(urls) != 1:
        raise PlanFileError(f"one mission file goes to one vehicle, got {len(urls)} --connect; give a directory of uavN.waypoints for several")
    return [(path.stem, path)]


def run(args: argparse.Namespace) -> int:
    options = transfer_options(args)
    if args.reboot and args.params is None:
        raise PlanFileError("--reboot goes with --params (it reboots a vehicle whose SCR_ENABLE the parameters changed)")
    path = Path(args.path)
    pairs = missions_for(path, args.connect, args.only)
    # Everything is read and checked before anything is sent: a bad file is exit 2 with no traffic.
    fence: tuple[MissionItem, ...] = ()
    if path.is_dir() and not args.no_fence and (path / FENCE_FILE).is_file():
        fence = read_fence(path / FENCE_FILE)
    chains: list[list[Job]] = []
    for (label, file), url in zip(pairs, args.connect):
        items = read_waypoints(file)
        base = Job(label=label, url=url, operation="upload", verify=not args.no_verify, target_system=args.target_system)
        if not path.is_dir() and is_fence(items):  # a fence file on its own: the FENCE type
            if args.no_fence:
                raise PlanFileError(f"{file} is a fence (every item a fence command) and --no-fence says not to upload one")
            chains.append([replace(base, items=check_fence(items, str(file)), mission_type=MISSION_TYPE_FENCE)])
            continue
        chain = [replace(base, items=fence, mission_type=MISSION_TYPE_FENCE)] if fence else []
        chain.append(replace(base, items=tuple(items), compare_home=args.compare_home))
        chains.append(chain)
    params_status = 0
    if args.params is not None:  # gcs.params: every vehicle's parameters confirmed before its fence and mission go up
        param_jobs = gcs_params.param_jobs(path, pairs, args.connect, args.params, target_system=args.target_system)
        params_status, failed = gcs_params.set_parameters(param_jobs, options, quiet=args.quiet, reboot=args.reboot)
        chains = [c for c in chains if c[0].label not in failed]
    results = run_job_chains(chains, options, report=ProgressPrinter(quiet=args.quiet, command="upload")) if chains else []
    outcomes: list[Outcome] = []
    not_run: dict[int, str] = {}
    for chain, done in zip(chains, results):
        outcomes.extend(done)
        if len(done) < len(chain):  # the fence failed: the mission was held back
            not_run[len(outcomes) - 1] = "its mission was not uploaded"
    mission_status = report_outcomes("upload", outcomes, not_run=not_run)
    return params_status or mission_status



