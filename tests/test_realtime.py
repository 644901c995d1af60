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


def test_a_refusal_is_one_actionable_line_and_leaves_the_class_alone(monkeypatch) -> None:
    before = os.sched_getscheduler(0)
    monkeypatch.setattr(realtime.os, "sched_setscheduler", _refuse)
    with pytest.raises(RealtimeUnavailable) as err:
        realtime.check(20)
    message = str(err.value)
    assert "priority 20" in message and "RLIMIT_RTPRIO" in message and "\n" not in message
    assert os.sched_getscheduler(0) == before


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


def test_the_real_side_asks_for_the_class_before_it_connects(monkeypatch, capsys) -> None:
    from ddouble.cli import main

    monkeypatch.setattr(realtime.os, "sched_setscheduler", _refuse)
    # Nothing listens on the synchronizer's port: had it connected first, the error would
    # be the connection's.
    code = main(["real-side", "--connect", "127.0.0.1:9", "--rt-priority", "50"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "refused SCHED_FIFO at priority 50" in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_a_real_side_runs_its_loop_in_the_real_time_class_and_says_so() -> None:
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
    box: dict = {}
    classes: list[int] = []
    real_step = None

    def run() -> None:
        box["f"] = run_real_side(cfg)
        classes.append(os.sched_getscheduler(0))  # this thread's class, after the run

    th = threading.Thread(target=run, daemon=True)
    try:
        th.start()
        real_step = obs.expect(P.CommandMsg, 20.0)
        th.join(30)
        double.close()
    finally:
        srv.stop()
    assert real_step is not None and box["f"]["steps"] == 500 and not box["f"]["fell"]
    assert box["f"]["realtime_priority"] == 5
    assert classes == [os.SCHED_OTHER]
