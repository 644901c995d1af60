"""The real-time scheduling class for control loops (ddouble.io.realtime)."""

from __future__ import annotations

import os

import pytest

from ddouble.io import realtime
from ddouble.io.realtime import RealtimePriority, RealtimeUnavailable


def _refuse(*args) -> None:
    raise PermissionError(1, "Operation not permitted")


def test_no_priority_changes_nothing() -> None:
    before = os.sched_getscheduler(0)
    with RealtimePriority(None):
        assert os.sched_getscheduler(0) == before
    realtime.check(None)


def test_a_refusal_is_one_actionable_line(monkeypatch) -> None:
    monkeypatch.setattr(realtime.os, "sched_setscheduler", _refuse)
    with pytest.raises(RealtimeUnavailable) as err:
        realtime.check(20)
    message = str(err.value)
    assert "priority 20" in message and "RLIMIT_RTPRIO" in message and "\n" not in message

    def missing(*args) -> None:
        raise OSError(38, "Function not implemented")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", missing)
    with pytest.raises(RealtimeUnavailable, match=r"not available here \(Function not impl"):
        realtime.check(20)


def test_inside_the_block_the_thread_is_fifo_and_afterwards_what_it_was() -> None:
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        with RealtimePriority(7):
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 7
    except RealtimeUnavailable as exc:  # a machine that refuses the class
        pytest.skip(str(exc))
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_priorities_outside_1_to_99_and_bools_are_not_priorities() -> None:
    assert [realtime.valid_priority(p) for p in (1, 99, 0, 100, True, 5.0)] == [
        True,
        True,
        False,
        False,
        False,
        False,
    ]


def test_the_real_side_asks_for_the_class_before_the_robot_or_the_link(monkeypatch, capsys):
    import ddouble.double.runtime as runtime
    from ddouble.cli import main

    def no_robot(*args, **kwargs):
        raise AssertionError("the robot was made before the real-time class was asked for")

    monkeypatch.setattr(runtime, "make_robot", no_robot)
    monkeypatch.setattr(realtime.os, "sched_setscheduler", _refuse)
    # Nothing listens on the synchronizer's port: had it connected first, the error would
    # be the connection's.
    code = main(["real-side", "--connect", "127.0.0.1:9", "--rt-priority", "50"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "refused SCHED_FIFO at priority 50" in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_a_real_side_runs_its_loop_in_the_real_time_class_and_says_so(monkeypatch) -> None:
    import threading

    from ddouble.double.runtime import RealSideConfig, run_real_side
    from ddouble.double.sides import SideSpec
    from ddouble.sim.scenario import load_scenario
    from ddouble.sync import protocol as P
    from sync_fakes import RawPeer, ServerThread, wait_until

    try:
        realtime.check(5)
    except RealtimeUnavailable as exc:
        pytest.skip(str(exc))
    srv = ServerThread()
    double = RawPeer(srv.port, P.Role.DOUBLE)  # kept open: START needs a double
    obs = RawPeer(srv.port, P.Role.ESTIMATOR)
    wait_until(lambda: len(srv.server.observers) == 1)
    spec = SideSpec(scenario=load_scenario("flat"), backend="sim", imperfect=False)
    cfg = RealSideConfig(
        spec=spec, host="127.0.0.1", port=srv.port, duration_s=1.0, realtime_priority=5
    )
    import ddouble.double.runtime as runtime

    box: dict = {}
    ticks: list[tuple[int, int]] = []  # the loop thread's class and priority, every tick
    others: set[int] = set()  # the classes of the process's other threads meanwhile
    sleep_until = runtime.sleep_until

    def recording_sleep(t: float) -> None:
        ticks.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))
        if len(ticks) == 100:
            me = threading.get_native_id()
            for th in threading.enumerate():
                if th.native_id not in (None, me):
                    others.add(os.sched_getscheduler(th.native_id))
        sleep_until(t)

    def run() -> None:
        box["before"] = os.sched_getscheduler(0)
        box["f"] = run_real_side(cfg)
        box["after"] = os.sched_getscheduler(0)

    th = threading.Thread(target=run, daemon=True)
    monkeypatch.setattr(runtime, "sleep_until", recording_sleep)
    try:
        th.start()
        real_step = obs.expect(P.CommandMsg, 20.0)
        th.join(30)
        double.close()
    finally:
        srv.stop()
    assert real_step is not None and box["f"]["steps"] == 500 and not box["f"]["fell"]
    assert len(ticks) == 500 and set(ticks) == {(os.SCHED_FIFO, 5)}
    assert box["f"]["realtime_priority"] == 5 and box["f"]["loop_sched_class"] == "SCHED_FIFO 5"
    # The link's threads stayed in the class the thread started in; so does the thread.
    assert others == {box["before"]} and box["after"] == box["before"] != os.SCHED_FIFO
