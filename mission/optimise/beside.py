"""A computation run beside the caller's, on the machine's other core, in a forked process.

It is started before the caller knows whether it will need the answer: the caller then asks for
the answer, which replays the computation's progress reports in order and waits for the rest,
or cancels it. A fork sees the caller's state as it was at the fork, so a deterministic
computation ends with the answer it would have given had the caller run it itself at that
moment; nothing the caller changes after the fork reaches it.

Where no fork is available (not Linux), the process has one core or the machine's load leaves
none free, `start` returns None and the caller runs the computation itself when it needs it.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import queue as queues
import signal
import sys
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from mission.progress import ProgressCallback

T = TypeVar("T")


class Failed(Exception):
    """The computation beside failed in a way that cannot cross to the caller as itself."""


def available() -> bool:
    """Whether a computation can run beside: Linux's fork, a second core for it, and not in a
    process that multiprocessing started. A pool's worker (a sweep's, under dask) is daemonic,
    and a daemonic process may not have children; the pool keeps the cores busy anyway."""
    if not sys.platform.startswith("linux") or "fork" not in multiprocessing.get_all_start_methods():
        return False
    if multiprocessing.parent_process() is not None or multiprocessing.current_process().daemon:
        return False
    return _cores() >= 2


def _cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _cpu_times() -> tuple[int, int]:
    """(idle, total) clock ticks of every core since boot, from /proc/stat."""
    with open("/proc/stat") as f:
        ticks = [int(v) for v in f.readline().split()[1:]]
    return ticks[3] + ticks[4], sum(ticks)  # idle + iowait


def _cpu_times_read() -> tuple[int, int] | None:
    """_cpu_times, or None where /proc/stat cannot be read."""
    try:
        return _cpu_times()
    except (OSError, ValueError, IndexError):
        return None


#: How long the cores are watched before work starts beside them (s).
WINDOW_S = 0.05


class Probe:
    """The cores watched from its making on: `Beside.start(fn, probe)` asks whether a core stayed
    idle since then, and sleeps only what is left of WINDOW_S. Made before work of the caller's
    own (the command line's parsing, a swarm's first iterations), the watching costs nothing."""

    def __init__(self) -> None:
        self.t_s = time.perf_counter()
        self.sample = _cpu_times_read()

    def watched_s(self) -> float:
        return time.perf_counter() - self.t_s


def _core_free(probe: Probe | None = None) -> bool:
    """Whether a core was idle since `probe` was made (now, without one), over WINDOW_S at least,
    sleeping what is left of it: a test suite on two workers or a SITL fleet keeps both busy, and
    work beside would only slow them (and itself) down. Not the load average: it still counts
    the minute before, and planning twice in a row saw its own first run there."""
    probe = probe or Probe()
    if probe.sample is None:  # no /proc/stat to watch
        return True
    left = WINDOW_S - probe.watched_s()
    if left > 0:
        time.sleep(left)
    now = _cpu_times_read()
    if now is None:
        return True
    (idle0, total0), (idle1, total1) = probe.sample, now
    return total1 > total0 and (idle1 - idle0) / (total1 - total0) * _cores() >= 0.6


def _child(fn: Callable[[ProgressCallback], Any], queue: Any) -> None:
    # Ctrl-C reaches the whole process group: the caller stops its work and cancels this one,
    # which would otherwise print its own traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        answer: tuple[str, Any] = ("done", fn(lambda p: queue.put(("progress", p))))
    except Exception as exc:  # every failure goes back to the caller, who raises it
        try:
            pickle.loads(pickle.dumps(exc))
            answer = ("raised", exc)
        except Exception:  # an exception pickling cannot rebuild
            answer = ("raised", Failed(f"{type(exc).__name__}: {exc}"))
    queue.put(answer)


class Beside(Generic[T]):
    """fn(progress) running in a forked process; see the module note."""

    def __init__(self, proc: Any, queue: Any) -> None:
        self._proc, self._queue = proc, queue

    @classmethod
    def start(cls, fn: Callable[[ProgressCallback], T], probe: Probe | None = None) -> Beside[T] | None:
        """fn started in a fork, or None when `available()` is not or no core is free (watched since
        `probe` was made, else for WINDOW_S from now). An exception fn raises is raised again by
        `result`: as itself when pickling can rebuild it, else as a Failed."""
        if not available() or not _core_free(probe):
            return None
        ctx = multiprocessing.get_context("fork")
        # A queue, not a bare pipe: the child's reports never block on a full pipe while the
        # caller is busy with its own work.
        queue = ctx.Queue()
        proc = ctx.Process(target=_child, args=(fn, queue), daemon=True)
        proc.start()
        return cls(proc, queue)

    def result(self, progress: ProgressCallback) -> T:
        """fn's answer, or its exception raised here; its progress replayed to `progress` first."""
        try:
            while True:
                try:
                    kind, got = self._queue.get(timeout=1.0)
                except queues.Empty:  # still running, unless it died
                    if not self._proc.is_alive() and self._queue.empty():
                        raise Failed(f"the process beside ended with exit code {self._proc.exitcode} and no answer") from None
                    continue
                if kind == "progress":
                    progress(got)
                elif kind == "done":
                    return got
                else:
                    raise got
        finally:
            self.cancel()

    def cancel(self) -> None:
        """Stop fn if it still runs, and release the process."""
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join()
        self._queue.close()
        self._queue.join_thread()


__all__ = ["Beside", "Failed", "Probe", "available"]
