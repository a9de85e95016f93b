"""mission.optimise.beside: a computation in a forked process, its reports replayed in order."""

from __future__ import annotations

import os
import pickle
import time

import pytest

from mission.errors import InfeasibleError
from mission.optimise import beside
from mission.optimise.positioning import _Unflyable
from mission.progress import Progress

pytestmark = pytest.mark.skipif(not beside.available(), reason="needs Linux's fork and two cores")
REAL_CORE_FREE, REAL_CPU_TIMES = beside._core_free, beside._cpu_times


@pytest.fixture(autouse=True)
def a_core_free(monkeypatch: pytest.MonkeyPatch) -> None:
    """Beside the test suite's other worker no core is free: these tests start the work anyway."""
    monkeypatch.setattr(beside, "_core_free", lambda probe=None: True)


def test_on_a_busy_machine_nothing_starts_beside(monkeypatch: pytest.MonkeyPatch) -> None:
    """With every core busy (a suite on two workers), no core is free: start gives None and the
    caller computes itself; with a core idle, it starts."""
    monkeypatch.setattr(beside, "_core_free", REAL_CORE_FREE)
    cores = len(os.sched_getaffinity(0))
    ticks = iter([(0, 0), (0, 100 * cores)])  # no idle tick in the window
    monkeypatch.setattr(beside, "_cpu_times", lambda: next(ticks))
    assert beside.Beside.start(counting) is None
    ticks = iter([(0, 0), (100, 100 * cores)])  # one core's worth idle
    run = beside.Beside.start(counting)
    assert run is not None
    run.cancel()
    idle, total = REAL_CPU_TIMES()  # /proc/stat as it is read for real
    assert 0 <= idle <= total and total > 0


def test_a_probe_made_before_the_callers_own_work_spares_the_wait(monkeypatch: pytest.MonkeyPatch) -> None:
    """Watched for WINDOW_S already, the cores are judged at once from the probe's sample; a
    probe made just now sleeps the rest of the window first. Idle time from before the probe
    does not count."""
    monkeypatch.setattr(beside, "_core_free", REAL_CORE_FREE)
    cores = len(os.sched_getaffinity(0))
    ticks = iter([(500, 1000), (500, 1000 + 100 * cores)])  # idle before the probe, none since
    monkeypatch.setattr(beside, "_cpu_times", lambda: next(ticks))
    probe = beside.Probe()
    time.sleep(beside.WINDOW_S)
    t0 = time.perf_counter()
    assert beside._core_free(probe) is False
    assert time.perf_counter() - t0 < 0.5 * beside.WINDOW_S
    ticks = iter([(0, 0), (100, 100 * cores)])
    probe = beside.Probe()
    t0 = time.perf_counter()
    assert beside._core_free(probe) is True
    assert time.perf_counter() - t0 >= 0.9 * beside.WINDOW_S


def counting(progress) -> int:  # noqa: ANN001
    for k in range(3):
        progress(Progress(stage="count", step=k + 1, total=3, message=f"pid {os.getpid()}"))
    return os.getpid()


def test_the_answer_comes_from_another_process_after_its_reports_in_order() -> None:
    run = beside.Beside.start(counting)
    assert run is not None
    seen: list[Progress] = []
    pid = run.result(seen.append)
    assert pid != os.getpid()
    assert [p.step for p in seen] == [1, 2, 3] and all(p.message == f"pid {pid}" for p in seen)


def test_the_fork_sees_the_callers_state_at_the_fork_and_not_after() -> None:
    state = {"x": 1}

    def read(progress) -> int:  # noqa: ANN001
        time.sleep(0.2)
        return state["x"]

    run = beside.Beside.start(read)
    state["x"] = 2
    assert run is not None and run.result(lambda p: None) == 1


def test_an_exception_is_raised_again_in_the_caller() -> None:
    def infeasible(progress) -> None:  # noqa: ANN001
        raise InfeasibleError("positioning: no POP set found")

    def unflyable(progress) -> None:  # noqa: ANN001
        raise _Unflyable("positioning: speed", 3)

    class Odd(Exception):
        def __init__(self, a: int, b: int) -> None:
            super().__init__(f"{a} {b}")

    def odd(progress) -> None:  # noqa: ANN001
        raise Odd(1, 2)

    for fn, kind, text in ((infeasible, InfeasibleError, "no POP set"), (unflyable, _Unflyable, "speed"), (odd, beside.Failed, "Odd: 1 2")):
        run = beside.Beside.start(fn)
        assert run is not None
        with pytest.raises(kind, match=text) as got:
            run.result(lambda p: None)
    assert got.type is beside.Failed
    assert pickle.loads(pickle.dumps(_Unflyable("m", 3))).leg_repairs == 3


def test_a_cancelled_computation_stops() -> None:
    def forever(progress) -> None:  # noqa: ANN001
        while True:
            time.sleep(0.01)

    run = beside.Beside.start(forever)
    assert run is not None
    t0 = time.monotonic()
    run.cancel()
    assert time.monotonic() - t0 < 5.0
    assert not run._proc.is_alive() and run._proc.exitcode is not None


def test_a_process_that_dies_without_an_answer_is_named() -> None:
    def dies(progress) -> None:  # noqa: ANN001
        os._exit(7)

    run = beside.Beside.start(dies)
    assert run is not None
    with pytest.raises(beside.Failed, match="exit code 7"):
        run.result(lambda p: None)


def test_ctrl_c_is_left_to_the_caller() -> None:
    """Ctrl-C reaches the whole process group; the process beside ignores it (the caller stops
    and cancels it), so it prints no traceback of its own."""
    import signal

    def forever(progress) -> None:  # noqa: ANN001
        while True:
            time.sleep(0.01)

    run = beside.Beside.start(forever)
    assert run is not None
    try:
        time.sleep(0.3)  # past the fork, into forever
        os.kill(run._proc.pid, signal.SIGINT)
        time.sleep(0.3)
        assert run._proc.is_alive()
    finally:
        run.cancel()


def test_nothing_runs_beside_in_a_pools_worker() -> None:
    """A sweep's dask workers are daemonic processes, which may not have children (planning
    there failed with "daemonic processes are not allowed to have children"): in any process
    multiprocessing started, the work runs in the process itself."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        assert pool.apply(beside.available) is False
    assert beside.available() is True
