"""``ddouble run``: synchronizer, real side and double as separate processes on localhost.

The session process itself is the recorder (an observer): it logs every published pair
(both states, discrepancy, the executed command, ground truth, loop times) and the sync
events, and stops the children cleanly at the end or on Ctrl-C.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ddouble.data.table_log import TableLog
from ddouble.double.record import CommandHistory, pair_row
from ddouble.double.sides import DOUBLE_EXTRAS, REAL_EXTRAS
from ddouble.sync import protocol as P
from ddouble.sync.client import ObserverLink


@dataclass
class SessionConfig:
    """A networked run.

    Attributes:
        scenario: scenario name or TOML path.
        overrides: scenario overrides (``key=value``).
        real: ``sim``, ``mujoco`` or ``replay:PATH``.
        sync: pace the double by the real robot.
        duration_s: simulated time (None: the scenario's).
        seed: seed of the real robot's imperfections.
        imperfect: give the simulated real robot its imperfections.
        real_loop_period_ms: wall-clock period of the real control loop (None: nominal).
        pair_every: log every k-th step.
    """

    scenario: str
    overrides: list[str] = field(default_factory=list)
    real: str = "sim"
    sync: bool = True
    duration_s: float | None = None
    seed: int = 0
    imperfect: bool = True
    real_loop_period_ms: float | None = None
    pair_every: int = 10


@dataclass
class SessionResult:
    log: TableLog
    events: list[tuple[int, float, str]]
    exit_codes: dict[str, int | None]
    wall_s: float


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ddouble.cli", *args]


class Recorder(threading.Thread):
    """Observer thread turning published pairs into log rows."""

    def __init__(self, host: str, port: int, pair_every: int = 10) -> None:
        super().__init__(daemon=True)
        self.pair_every = pair_every
        self.link = ObserverLink(host, port)
        self.log = TableLog()
        self.events: list[tuple[int, float, str]] = []
        self.commands = CommandHistory()
        self.pairs = 0
        self._halt = threading.Event()
        self._last_step: int | None = None

    def run(self) -> None:
        while not self._halt.is_set():
            try:
                msg = self.link.recv(0.2)
            except ConnectionError:
                return
            if isinstance(msg, P.Pair):
                gap = self._last_step is not None and (
                    msg.step - self._last_step > 1.5 * self.pair_every
                )
                row = pair_row(
                    msg.real,
                    msg.double,
                    REAL_EXTRAS,
                    DOUBLE_EXTRAS,
                    self.commands.at(msg.step),
                    gap_before=gap,
                )
                self._last_step = msg.step
                self.log.append(row)
                self.pairs += 1
            elif isinstance(msg, P.CommandMsg):
                self.commands.add(msg)
            elif isinstance(msg, P.Event):
                self.events.append((msg.step, time.monotonic(), msg.text))
            elif isinstance(msg, P.Bye):
                return

    def stop(self) -> None:
        self._halt.set()
        with contextlib.suppress(Exception):
            self.link.close()


def run_session(
    cfg: SessionConfig, on_progress: Callable[[dict[str, Any]], None] | None = None
) -> SessionResult:
    """Start the synchronizer, the double, the real side and the recorder; run; stop."""
    t_start = time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix="ddouble-run-"))
    port_file = tmp / "port"
    server_args = [
        "sync-server",
        "--port",
        "0",
        "--port-file",
        str(port_file),
        "--exit-when-done",
        "--pair-every",
        str(cfg.pair_every),
    ]
    if not cfg.sync:
        server_args.append("--no-sync")
    procs: dict[str, subprocess.Popen] = {}
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    logs = {name: open(tmp / f"{name}.log", "w") for name in ("server", "double", "real")}
    recorder: Recorder | None = None
    try:
        procs["server"] = subprocess.Popen(
            _cli(*server_args), env=env, stdout=logs["server"], stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + 30
        while not port_file.exists() or not port_file.read_text().strip():
            if procs["server"].poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"synchronizer did not start: {(tmp / 'server.log').read_text()}"
                )
            time.sleep(0.02)
        port = int(port_file.read_text())
        address = f"127.0.0.1:{port}"
        recorder = Recorder("127.0.0.1", port, cfg.pair_every)
        recorder.start()
        scen = ["--scenario", cfg.scenario]
        for o in cfg.overrides:
            scen += ["--set", o]
        double_args = ["double", "--connect", address, *scen]
        if not cfg.sync:
            double_args.append("--no-sync")
        procs["double"] = subprocess.Popen(
            _cli(*double_args), env=env, stdout=logs["double"], stderr=subprocess.STDOUT
        )
        real_args = [
            "real-side",
            "--connect",
            address,
            "--real",
            cfg.real,
            *scen,
            "--seed",
            str(cfg.seed),
        ]
        if cfg.duration_s is not None:
            real_args += ["--duration", str(cfg.duration_s)]
        if not cfg.imperfect:
            real_args.append("--no-imperfections")
        if cfg.real_loop_period_ms is not None:
            real_args += ["--loop-period-ms", str(cfg.real_loop_period_ms)]
        procs["real"] = subprocess.Popen(
            _cli(*real_args), env=env, stdout=logs["real"], stderr=subprocess.STDOUT
        )
        while procs["real"].poll() is None:
            time.sleep(0.1)
            if on_progress is not None:
                on_progress(
                    {
                        "pairs": recorder.pairs,
                        "sim_time_s": recorder.log.column("time_s")[-1]
                        if len(recorder.log)
                        else 0.0,
                    }
                )
            if procs["double"].poll() is not None and procs["double"].returncode not in (0, None):
                # The double died: the real side carries on (the log marks the gap).
                pass
        for name in ("double", "server"):
            with contextlib.suppress(subprocess.TimeoutExpired):
                procs[name].wait(timeout=10)
    except KeyboardInterrupt:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=5)
            if proc.poll() is None:
                proc.kill()
        for f in logs.values():
            f.close()
        if recorder is not None:
            recorder.stop()
            recorder.join(timeout=2)
    codes = {name: p.returncode for name, p in procs.items()}
    failed = {n: c for n, c in codes.items() if c not in (0, None, -signal.SIGTERM)}
    if failed and recorder is not None and len(recorder.log) == 0:
        details = "\n".join(
            f"--- {n} ---\n{(tmp / f'{n}.log').read_text()[-2000:]}" for n in failed
        )
        raise RuntimeError(f"run failed ({failed}):\n{details}")
    assert recorder is not None
    return SessionResult(recorder.log, recorder.events, codes, time.monotonic() - t_start)
