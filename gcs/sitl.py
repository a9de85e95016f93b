"""Start ArduCopter SITL (ArduPilot's own software-in-the-loop copter) for the GCS, on ports no
other run can collide with.

    with ArduCopterSitl.start(binary, defaults, homes=[(lat, lon, alt_m, heading_deg)], speedup=10) as fleet:
        gcs.transfer.upload(fleet.instances[0].url, items)

Each instance runs in its own working folder (SITL writes eeprom.bin, logs/ and terrain/ into
its current directory) and its own process group, homed where asked, `--model +`.

Ports. Left to its defaults, instance `-I N` listens on TCP 5760/5762/5763 + 10 N (SERIAL0-2)
and UDP 5501 + 10 N (RC input), so two runs that pick the same N steal each other's
connections. Here nothing is fixed:

- SERIAL0 (MAVLink) is `udpclient:127.0.0.1:P`: SITL connects out to a UDP socket the GCS bound
  on port 0 beforehand and keeps bound (`gcs.link.adopt_udp_socket`), so P is the OS's choice
  and stays ours; the instance's `url` (`udpin:127.0.0.1:P`) opens a `gcs.link.Link` on it.
- SERIAL1 is a second such socket when `recorder` is asked for (telemetry to log), else `none`,
  like SERIAL2: a `none` port opens nothing.
- The RC input port, the external-simulator ports and the IRLock port are given as 0: the RC
  input binds a port the OS chooses; the others are unused by the built-in `+` model.

No instance listens on TCP at all. SITL exits by itself when its parent process dies; on
`close()` (or leaving the `with` block, an exception or Ctrl-C included) every process group is
terminated and then killed, and the temporary folders are removed.
"""

from __future__ import annotations

import atexit
import math
import os
import select
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link import Link, adopt_udp_socket, release_udp_socket
from mission.errors import LinkError
from mission.items import deg_to_e7

#: Wall seconds to wait for every instance to heartbeat out of MAV_STATE_BOOT (a few at speedup 1).
DEFAULT_READY_TIMEOUT_S = 60.0
#: Wall seconds between SIGTERM and SIGKILL on close.
TERMINATE_GRACE_S = 3.0
#: The simulation model: ArduPilot's own "+" quadcopter, as its autotest flies.
DEFAULT_MODEL = "+"

#: (lat_deg, lon_deg, alt_m AMSL, heading_deg); the heading may be left out (0: north).
Home = tuple[float, float, float] | tuple[float, float, float, float]


@dataclass(frozen=True, kw_only=True)
class SitlInstance:
    """One running ArduCopter. `url` is its MAVLink link (SERIAL0) for `gcs.link.Link` or any
    `--connect`; `recorder_url` a second one (SERIAL1) when asked for."""

    index: int  # 1-based position in the fleet
    sysid: int
    home: tuple[float, float, float, float]
    url: str
    recorder_url: str | None
    workdir: Path
    log_path: Path  # SITL's stdout and stderr
    pid: int


def _home_text(home: Home, index: int) -> tuple[tuple[float, float, float, float], str]:
    """The validated home and SITL's --home value for it.

    SITL truncates --home to 1e-7 degrees and whole centimetres, so each value is given half a
    unit away from zero: the vehicle's home is then the caller's rounded to the wire's
    resolution, as mission.items rounds, rather than one unit short."""
    if len(home) not in (3, 4):
        raise LinkError(f"homes[{index}]: expected (lat_deg, lon_deg, alt_m[, heading_deg]), got {home!r}")
    lat, lon, alt = (float(v) for v in home[:3])
    heading = float(home[3]) if len(home) == 4 else 0.0
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and all(math.isfinite(v) for v in (alt, heading))):
        raise LinkError(f"homes[{index}]: {home!r} is not a location: latitude in [-90, 90], longitude in [-180, 180], finite altitude and heading")

    def nudged(units: int, scale: float) -> float:
        return (units + math.copysign(0.5, units)) / scale if units else 0.0

    text = f"{nudged(deg_to_e7(lat), 1e7):.9f},{nudged(deg_to_e7(lon), 1e7):.9f},{nudged(round(alt * 100), 100):.3f},{heading:g}"
    return (lat, lon, alt, heading), text


def _checked_file(path: str | os.PathLike[str], what: str) -> Path:
    p = Path(path)
    if not p.is_file():
        raise LinkError(f"{what} {str(p)!r} is not a file (give the path of an existing file)")
    return p.resolve()


def _bound_udp_socket() -> tuple[socket.socket, str]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", 0))
    except OSError:
        sock.close()
        raise
    return sock, adopt_udp_socket(sock)


def _udp_port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def _last_lines(path: Path, n: int = 3) -> str:
    try:
        lines = [line.strip() for line in path.read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


class ArduCopterSitl:
    """Running ArduCopter SITL instances (`instances`), from `start`; a context manager, and
    `close()` stops them all."""

    def __init__(self) -> None:
        self.instances: tuple[SitlInstance, ...] = ()
        self._processes: list[subprocess.Popen[bytes]] = []
        self._sockets: dict[str, socket.socket] = {}
        self._logs: list[BinaryIO] = []
        self._temp_dirs: list[Path] = []
        self._closed = False

    @classmethod
    def start(
        cls,
        binary: str | os.PathLike[str],
        defaults: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
        *,
        homes: Sequence[Home],
        speedup: float = 1.0,
        sysids: Sequence[int] | None = None,
        workdir: str | os.PathLike[str] | None = None,
        recorder: bool = False,
        model: str = DEFAULT_MODEL,
        ready_timeout_s: float = DEFAULT_READY_TIMEOUT_S,
        instance_defaults: Sequence[Sequence[str | os.PathLike[str]]] | None = None,
        scripts: str | os.PathLike[str] | None = None,
    ) -> ArduCopterSitl:
        """Start one instance per home and return once every one heartbeats out of
        MAV_STATE_BOOT (ArduCopter answers mission uploads with NO_SPACE before that).

        `defaults` is ArduPilot's copter.parm, optionally followed by more .parm files (SITL's
        `--defaults A,B`: later files win). `sysids` default to 1..N. Instance folders are made
        inside `workdir` and kept (logs, eeprom), or in a temporary folder removed on close.
        GPS lock and the EKF origin come 20-30 simulated seconds after boot: arming waits for
        them, uploads do not. `instance_defaults`: per instance, more .parm files after
        `defaults` (a UAV's own uav<N>.parm: SCR_ENABLE and the like take effect at boot, with
        no reboot). `scripts`: a folder of Lua scripts copied into every instance's scripts/
        before it boots, as a user installs them on a vehicle. A bad argument, a SITL that exits or never leaves BOOT within
        `ready_timeout_s` raise LinkError with everything started stopped again."""
        exe = _checked_file(binary, "ArduCopter SITL binary")
        if not os.access(exe, os.X_OK):
            raise LinkError(f"ArduCopter SITL binary {str(exe)!r} is not executable (chmod +x it)")
        parm_files = [defaults] if isinstance(defaults, (str, os.PathLike)) else list(defaults)
        if not parm_files:
            raise LinkError("defaults: give at least ArduPilot's copter.parm")
        parms = [_checked_file(p, "defaults file") for p in parm_files]
        extra = [[_checked_file(p, "defaults file") for p in files] for files in (instance_defaults or [[] for _ in homes])]
        if len(extra) != len(homes):
            raise LinkError(f"instance_defaults: {len(extra)} given for {len(homes)} homes; give one list per home")
        every = parms + [p for files in extra for p in files]
        if any("," in str(p) for p in every):
            raise LinkError(f"defaults: SITL separates --defaults files with commas, so a path cannot hold one: {next(str(p) for p in every if ',' in str(p))!r}")
        script_dir = None if scripts is None else Path(scripts)
        if script_dir is not None and not script_dir.is_dir():
            raise LinkError(f"scripts {str(script_dir)!r} is not a directory of Lua scripts")
        if not (math.isfinite(speedup) and speedup > 0):
            raise LinkError(f"speedup: expected a number > 0, got {speedup!r}")
        if not homes:
            raise LinkError("homes: give one home per instance (at least one)")
        checked_homes = [_home_text(h, i) for i, h in enumerate(homes)]
        ids = list(range(1, len(homes) + 1)) if sysids is None else [int(s) for s in sysids]
        if len(ids) != len(homes):
            raise LinkError(f"sysids: {len(ids)} given for {len(homes)} homes; give one per home")
        if any(not 1 <= s <= 255 for s in ids) or len(set(ids)) != len(ids):
            raise LinkError(f"sysids: {ids} must be distinct whole numbers in 1..255")
        if workdir is not None and not Path(workdir).is_dir():
            raise LinkError(f"workdir {str(workdir)!r} is not a directory (create it, or leave it out for a temporary one)")

        fleet = cls()
        try:
            fleet._launch(exe, parms, checked_homes, ids, speedup, workdir, recorder, model, extra, script_dir)
            fleet._wait_ready(ready_timeout_s)
        except BaseException:
            fleet.close()
            raise
        return fleet

    def _launch(
        self,
        exe: Path,
        parms: list[Path],
        homes: list[tuple[tuple[float, float, float, float], str]],
        sysids: list[int],
        speedup: float,
        workdir: str | os.PathLike[str] | None,
        recorder: bool,
        model: str,
        extra: list[list[Path]],
        script_dir: Path | None,
    ) -> None:
        if workdir is None:
            base = Path(tempfile.mkdtemp(prefix="arducopter-sitl-"))
            self._temp_dirs.append(base)
        else:
            base = Path(workdir)
        atexit.register(self.close)  # a fleet never closed still dies with the interpreter
        instances = []
        for index, ((home, home_text), sysid, own) in enumerate(zip(homes, sysids, extra), start=1):
            folder = Path(tempfile.mkdtemp(prefix=f"sitl{index}-", dir=base))
            if script_dir is not None:
                shutil.copytree(script_dir, folder / "scripts")
            sock, url = _bound_udp_socket()
            self._sockets[url] = sock
            recorder_url = None
            serial1 = "none"
            if recorder:
                rsock, recorder_url = _bound_udp_socket()
                self._sockets[recorder_url] = rsock
                serial1 = f"udpclient:127.0.0.1:{_udp_port(recorder_url)}"
            argv = [
                str(exe),
                "--model", model,
                "--speedup", f"{speedup:g}",
                "--defaults", ",".join(str(p) for p in parms + own),
                "--home", home_text,
                "--sysid", str(sysid),
                "--serial0", f"udpclient:127.0.0.1:{_udp_port(url)}",
                "--serial1", serial1,
                "--serial2", "none",
                "--rc-in-port", "0",
                "--sim-port-in", "0",
                "--sim-port-out", "0",
                "--irlock-port", "0",
            ]  # fmt: skip
            log_path = folder / "sitl.log"
            log = open(log_path, "wb")
            self._logs.append(log)
            try:
                # Its own session: Ctrl-C at a terminal reaches us, not SITL, so we stop it in
                # order; and one killpg takes SITL and anything it spawned.
                proc = subprocess.Popen(argv, cwd=folder, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            except OSError as exc:
                raise LinkError(f"cannot start ArduCopter SITL {str(exe)!r}: {exc.strerror or exc}") from None
            self._processes.append(proc)
            instances.append(
                SitlInstance(index=index, sysid=sysid, home=home, url=url, recorder_url=recorder_url, workdir=folder, log_path=log_path, pid=proc.pid)
            )
        self.instances = tuple(instances)

    def _wait_ready(self, timeout_s: float) -> None:
        links = [Link(inst.url) for inst in self.instances]
        try:
            deadline = time.monotonic() + timeout_s
            pending = {i for i in range(len(links))}
            booting: set[int] = set()
            while pending:
                for i in sorted(pending):
                    code = self._processes[i].poll()
                    if code is not None:
                        inst = self.instances[i]
                        tail = _last_lines(inst.log_path)
                        raise LinkError(f"ArduCopter SITL instance {inst.index} exited with status {code} before it was ready" + (f": {tail}" if tail else f" (see {inst.log_path})"))
                now = time.monotonic()
                if now >= deadline:
                    inst = self.instances[min(pending)]
                    state = "still in MAV_STATE_BOOT" if min(pending) in booting else "no heartbeat"
                    raise LinkError(
                        f"ArduCopter SITL instance {inst.index} not ready within {timeout_s:g} s ({state} on {inst.url}); see {inst.log_path}, or allow a longer ready_timeout_s"
                    )
                readable, _, _ = select.select([links[i].fileno() for i in pending], [], [], min(0.2, deadline - now))
                for i in sorted(pending):
                    if links[i].fileno() not in readable:
                        continue
                    for msg in links[i].receive():
                        if msg.get_type() != "HEARTBEAT" or msg.get_srcSystem() != self.instances[i].sysid or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                            continue
                        if msg.system_status == mavlink.MAV_STATE_BOOT:
                            booting.add(i)
                        else:
                            pending.discard(i)
                            break
        finally:
            for link in links:
                link.close()

    @property
    def urls(self) -> list[str]:
        """Every instance's MAVLink URL, in order (for `--connect`)."""
        return [inst.url for inst in self.instances]

    def close(self) -> None:
        """Stop every instance (SIGTERM to its process group, SIGKILL after TERMINATE_GRACE_S),
        release the sockets and remove temporary folders. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        for proc in self._processes:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + TERMINATE_GRACE_S
        for proc in self._processes:
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                # Not yet reaped, so the group id is still this one: nothing else can hold it.
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()
        for url, sock in self._sockets.items():
            release_udp_socket(url)
            sock.close()
        for log in self._logs:
            log.close()
        for folder in self._temp_dirs:
            shutil.rmtree(folder, ignore_errors=True)

    def __enter__(self) -> ArduCopterSitl:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
