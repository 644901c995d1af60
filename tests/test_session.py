"""Networked sessions end to end (subprocesses on loopback) and the in-process lockstep.

Each networked run is a few simulated seconds; these tests spawn ``python -m ddouble.cli``
processes and take a few seconds of wall time each.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from ddouble.double.discrepancy import STATE_NAMES
from ddouble.double.lockstep import LockstepConfig, LockstepResult, run_lockstep
from ddouble.double.runtime import RealSideConfig, run_real_side
from ddouble.double.sides import SideSpec
from ddouble.double.summary import position_gaps
from ddouble.runs.session import Recorder, SessionConfig, SessionResult, run_session
from ddouble.sim.scenario import load_scenario
from ddouble.sync import protocol as P
from ddouble.sync.server import ServerConfig, run_server
from sync_fakes import RawPeer, ServerThread, wait_until

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
DISC = [f"disc_{n}" for n in STATE_NAMES]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ddouble.cli", *args]


def last_json(text: str) -> dict:
    return json.loads(next(line for line in reversed(text.splitlines()) if line.startswith("{")))


@pytest.fixture(scope="module")
def session() -> SessionResult:
    return run_session(SessionConfig(scenario="flat", duration_s=2.0))


@pytest.fixture(scope="module")
def lockstep() -> LockstepResult:
    return run_lockstep(LockstepConfig(scenario=load_scenario("flat"), seed=3, duration_s=2.0))


# -- networked session -----------------------------------------------------------------------
@pytest.mark.slow
def test_session_log_is_paired_in_step(session: SessionResult) -> None:
    log = session.log
    assert len(log) >= 0.9 * 2.0 * 500 / 10
    steps, double_steps = log.column("step"), log.column("double_step")
    assert np.array_equal(steps, double_steps), "step lag must be 0 with sync"
    assert not np.any(double_steps > steps), "a pair where the double is ahead"
    assert np.all(steps % 10 == 0) and np.all(np.diff(steps) > 0)
    assert log.column("time_s")[-1] >= 1.8
    assert not log.column("gap_before").any()
    assert session.exit_codes == {"server": 0, "double": 0, "real": 0}
    # The default double blocks for its grants (it shares the CPUs with the real robot).
    assert session.side_figures["double"]["spin_s"] == 0.0
    assert session.side_figures["double"]["wait_s"] > 0.0
    assert "anchors" not in session.side_figures["double"]  # re-anchoring is off
    texts = [e[2] for e in session.events]
    assert "start" in texts and "real side left" in texts


@pytest.mark.slow
def test_session_double_follows_the_real_robot(session: SessionResult) -> None:
    log = session.log
    # The double computes step n only after the real robot has published it (how long
    # after depends on the machine: that is measured by assess-sync and bench sync).
    behind_ms = log.column("double_minus_real_wall_ms")
    assert (behind_ms > 0).all()
    for col in ("cmd_vx_m_s", "real_roll_rad", "double_roll_rad", "disc_yaw_rad"):
        assert np.isfinite(log.column(col)).all(), col
    # The same scripted command reached the double: it trots forward from t = 0.5 s too.
    assert log.column("cmd_vx_m_s")[log.column("time_s") > 0.6].min() == pytest.approx(0.5)


@pytest.mark.slow
def test_a_re_anchored_double_stays_closer_to_the_real_robot(session: SessionResult) -> None:
    # The same 2 s run re-anchored every 0.5 s (the double reads the pairs over its own
    # observer link); drift of the plain run is the yardstick.
    anchored = run_session(SessionConfig(scenario="flat", duration_s=2.0, anchor_every_s=0.5))
    assert anchored.exit_codes == {"server": 0, "double": 0, "real": 0}
    figures = anchored.side_figures["double"]
    assert figures["anchors"] >= 2 and figures["anchor_put_off"] == 0
    free, held = position_gaps(session.log), position_gaps(anchored.log)
    assert held["true_xy_gap_end_m"] < 0.6 * free["true_xy_gap_end_m"]
    assert held["est_xy_gap_end_m"] < 0.6 * free["est_xy_gap_end_m"]


@pytest.mark.slow
def test_killing_the_double_stops_the_real_side_safely_and_it_says_why() -> None:
    box: dict = {}
    ready = threading.Event()

    def on_ready(port: int, server) -> None:
        box["port"] = port
        ready.set()

    def serve() -> None:
        box["stats"] = run_server(ServerConfig(exit_when_done=True, linger_s=1.0), on_ready)

    server = threading.Thread(target=serve, daemon=True)
    server.start()
    assert ready.wait(10)
    address = f"127.0.0.1:{box['port']}"
    rec = Recorder("127.0.0.1", box["port"])
    rec.start()
    scen = ["--scenario", "flat"]
    double = subprocess.Popen(
        cli("double", "--connect", address, *scen),
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    real = subprocess.Popen(
        cli("real-side", "--connect", address, *scen, "--duration", "3"),
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until(
            lambda: len(rec.log) > 0 and rec.log.column("time_s")[-1] >= 1.0,
            60,
            "a second of paired states",
        )
        double.kill()
        out, err = real.communicate(timeout=60)
    finally:
        for p in (double, real):
            if p.poll() is None:
                p.kill()
            p.wait(10)
    server.join(15)
    rec.join(5)
    rec.stop()
    # It stopped and stood (it kept its loop: every step still went out), and says why.
    assert real.returncode == 3, err
    figures = last_json(out)
    assert figures["steps"] == 1500, figures
    assert figures["sync_lost_at_step"] is None and figures["sync_error"] == ""
    assert "double left" in figures["safe_stop_reason"]
    assert 1.0 <= figures["perception_lost_s"] < 2.5
    assert not server.is_alive(), "the server should exit once both sides are gone"
    stats = box["stats"]
    assert stats.real_states == 1500, "the server kept receiving the real side's frames"
    assert stats.double_ahead_violations == 0
    # The log shows the gap: paired rows stop soon after the kill, and an event says why.
    t = rec.log.column("time_s")
    assert 1.0 <= t[-1] < 2.5
    texts = [e[2] for e in rec.events]
    assert "double left" in texts
    assert texts.index("double left") < texts.index("real side left")
    lag = rec.log.column("step") - rec.log.column("double_step")
    assert (lag == 0).all()


# -- lockstep ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_lockstep_is_deterministic_for_a_seed(lockstep: LockstepResult) -> None:
    again = run_lockstep(LockstepConfig(scenario=load_scenario("flat"), seed=3, duration_s=2.0))
    assert len(again.log) == len(lockstep.log) == 100
    for col in DISC:
        a, b = lockstep.log.column(col), again.log.column(col)
        assert a.tobytes() == b.tobytes(), col
    assert not lockstep.real_fell


@pytest.mark.slow
def test_lockstep_and_networked_logs_have_exactly_the_same_columns(
    session: SessionResult, lockstep: LockstepResult
) -> None:
    assert session.log.columns() == lockstep.log.columns()


# -- a refused real side ------------------------------------------------------------------------
@pytest.fixture
def occupied() -> Iterator[ServerThread]:
    s = ServerThread()
    real = RawPeer(s.port, P.Role.REAL)
    double = RawPeer(s.port, P.Role.DOUBLE)
    real.expect(P.Start)
    double.expect(P.Start)
    yield s
    s.stop()


def test_a_refused_real_side_reports_the_refusal(occupied: ServerThread) -> None:
    spec = SideSpec(scenario=load_scenario("flat"), backend="sim", imperfect=False)
    with pytest.raises(ConnectionError, match="already connected"):
        run_real_side(
            RealSideConfig(spec=spec, host="127.0.0.1", port=occupied.port, duration_s=0.1)
        )
