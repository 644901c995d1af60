"""``ddouble run``: synchronizer, real side and double as separate processes on localhost.

The session process itself is the recorder (an observer): it logs every published pair
(both states, discrepancy, the executed command, ground truth, loop times) and the sync
events, and stops the children cleanly at the end or on Ctrl-C.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ddouble.double.record import CommandHistory, pair_row
from ddouble.double.sides import DOUBLE_EXTRAS, REAL_EXTRAS
from ddouble.io.config import check, freeze_tuple, positive, positive_int
from ddouble.io.table_log import PARTIAL_LOG_NAME, PartialLogWriter, TableLog
from ddouble.robot import a1_constants as a1
from ddouble.runs.children import (
    ChildConfig,
    DoubleChild,
    EstimatorChild,
    RealSideChild,
    SyncServerChild,
    write_child,
)
from ddouble.sync import protocol as P
from ddouble.sync import token as sync_token
from ddouble.sync.client import ObserverLink
from ddouble.sync.grant_wait import GRANT_WAITS

#: The real control loop's nominal period (500 Hz), ms.
NOMINAL_LOOP_PERIOD_MS = 2.0


@dataclass(frozen=True, kw_only=True)
class SessionConfig:
    """A networked run.

    Attributes:
        scenario: scenario name or TOML path.
        overrides: scenario overrides (``key=value``).
        real: a real-side backend (``sim``, ``mujoco``, ``a1``, ``replay:PATH``; see
            :mod:`ddouble.backends`).
        sync: pace the double by the real robot.
        duration_s: simulated time (None: the scenario's).
        seed: seed of the real robot's imperfections.
        imperfect: give the simulated real robot its imperfections.
        real_loop_period_ms: wall-clock period of the real control loop (None: nominal).
        pair_every: log every k-th step.
        model: path of the collapsibility model; runs the online estimator (None: no
            estimator).
        reflex: let the real side act on the estimates (the collapsibility reflex).
        snapshots_s: simulated times of pictures of both sides.
        real_options: the real side's backend options (e.g. the A1's ``address`` and
            ``confirm``; see :mod:`ddouble.backends`).
        grant_wait: how the double waits for its grants (``poll`` or ``block``, see
            :mod:`ddouble.sync.grant_wait`).
        anchor_every_s: re-anchor the double to the real robot's estimate this often
            (simulated s; None: never), see :mod:`ddouble.double.anchor`.
        partial_log_dir: the run folder: the recorder appends its rows to
            ``DIR/log.partial.arrows`` (an Arrow IPC stream, flushed every second) so that
            a killed run keeps all but its last second (None: the log stays in memory).
        gui: each simulated side (the real robot, the double) opens its engine's viewer,
            paced to the wall clock (needs a display).
        reflex_gain: the velocity reflex's speed as a multiple of the motion it reverses
            (None: the multiplexer's default, 1.0; 2.5 is the paper's "2–3 times").
        support_reflex: the real robot's controller runs the support-loss reflex
            (experimental), fed the estimator's Ĉ.

    Raises:
        ConfigError: a field with a value it cannot have (the message names it).
    """

    scenario: str
    overrides: tuple[str, ...] = ()
    real: str = "sim"
    sync: bool = True
    duration_s: float | None = None
    seed: int = 0
    imperfect: bool = True
    real_loop_period_ms: float | None = None
    pair_every: int = 10
    model: str | None = None
    reflex: bool = True
    snapshots_s: tuple[float, ...] = ()
    real_options: dict[str, Any] = field(default_factory=dict)
    grant_wait: str = "block"
    anchor_every_s: float | None = None
    partial_log_dir: str | None = None
    gui: bool = False
    support_reflex: bool = False
    reflex_gain: float | None = None

    def __post_init__(self) -> None:
        freeze_tuple(self, "overrides", "snapshots_s")
        positive(self, "reflex_gain", optional=True)
        check(
            isinstance(self.scenario, str) and bool(self.scenario),
            self,
            "scenario",
            "a scenario name or TOML path",
            self.scenario,
        )
        check(
            all(isinstance(o, str) and "=" in o for o in self.overrides),
            self,
            "overrides",
            "KEY=VALUE texts",
            self.overrides,
        )
        check(isinstance(self.real, str) and bool(self.real), self, "real", "a backend", self.real)
        positive(self, "duration_s", optional=True)
        positive(self, "real_loop_period_ms", optional=True)
        positive_int(self, "pair_every")
        check(
            all(
                isinstance(t, int | float) and math.isfinite(t) and t >= 0 for t in self.snapshots_s
            ),
            self,
            "snapshots_s",
            "finite times ≥ 0",
            self.snapshots_s,
        )
        check(
            self.grant_wait in GRANT_WAITS,
            self,
            "grant_wait",
            f"one of {', '.join(GRANT_WAITS)}",
            self.grant_wait,
        )
        positive(self, "anchor_every_s", optional=True)
        check(
            self.partial_log_dir is None
            or (isinstance(self.partial_log_dir, str) and bool(self.partial_log_dir)),
            self,
            "partial_log_dir",
            "a folder path or None",
            self.partial_log_dir,
        )

    @property
    def real_loop_target_ms(self) -> float:
        """The real loop's target period, ms (``real_loop_period_ms``, else the nominal 2 ms
        of the 500 Hz control loop)."""
        return self.real_loop_period_ms or NOMINAL_LOOP_PERIOD_MS


@dataclass
class SessionResult:
    """A finished networked run.

    Attributes:
        log: one row per recorded pair (with ``c_hat_*`` / ``estimate_latency_ms``
            columns when the estimator ran; NaN where a pair got no estimate).
        events: (step, monotonic time, text) sync events.
        exit_codes: per process.
        wall_s: wall time of the run.
        side_figures: the last JSON line each child printed (its figures), by name.
        snapshots: the sides' ``real_*.png`` / ``double_*.png`` pictures (name → bytes;
            the session's temporary folder is gone when it returns).
        interrupted: the run was cut short by Ctrl-C (SIGINT) or SIGTERM.
        interrupted_at_s: simulated time of the last recorded pair when it was cut short.
        errors: per process that exited with an error, the last ``error:`` line it wrote.
    """

    log: TableLog
    events: list[tuple[int, float, str]]
    exit_codes: dict[str, int | None]
    wall_s: float
    side_figures: dict[str, dict[str, Any]] = field(default_factory=dict)
    snapshots: dict[str, bytes] = field(default_factory=dict)
    interrupted: bool = False
    interrupted_at_s: float | None = None
    errors: dict[str, str] = field(default_factory=dict)


#: prctl(2) option: the signal a process gets when its parent (thread) dies.
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # pragma: no cover - runs in the forked child
    """``preexec_fn`` of the children (Linux): SIGTERM when the session dies, even by
    SIGKILL, so a killed run leaves no orphans.  Elsewhere a no-op (the session still
    stops its children on any exit it survives)."""
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the session died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


#: ``preexec_fn`` of the children: None off Linux.
_PREEXEC = _die_with_parent if sys.platform.startswith("linux") else None


def _child(config: ChildConfig, path: Path) -> list[str]:
    """The command line of a child process that reads ``config`` from ``path``."""
    write_child(config, path)
    return [sys.executable, "-m", "ddouble.cli", "child", str(path)]


#: The columns an estimate adds to the row of the step it estimates.
ESTIMATE_COLUMNS = (*(f"c_hat_{leg}" for leg in a1.LEGS), "estimate_latency_ms")


def estimate_columns(est: P.Estimate) -> dict[str, float]:
    """An estimate as the log's columns (:data:`ESTIMATE_COLUMNS`): Ĉ per foot and the
    estimator's latency in ms."""
    out = {f"c_hat_{leg}": float(est.c_hat[i]) for i, leg in enumerate(a1.LEGS)}
    out["estimate_latency_ms"] = est.latency_s * 1e3
    return out


class Recorder(threading.Thread):
    """Observer thread turning published pairs into log rows.

    ``listeners`` (e.g. a live Foxglove stream) see the run as it
    is recorded: ``on_row(row)`` with every log row (a :func:`pair_row` dict),
    ``on_estimate(est)`` with every ``P.Estimate``, ``on_command(msg)`` with every command
    the real side executed (``P.CommandMsg``, sent when it changes) and, first,
    ``on_session((host, port))`` with the synchronizer's address, on this thread; any method
    may be absent.  A listener that raises is dropped (with a warning): it never stops the
    log."""

    def __init__(
        self,
        host: str,
        port: int,
        pair_every: int = 10,
        listeners: list[Any] | None = None,
        partial_log: Path | None = None,
    ) -> None:
        super().__init__(daemon=True)
        self.pair_every = pair_every
        self.listeners: list[Any] = list(listeners or [])
        self.link = ObserverLink(host, port)
        self.address = (host, port)
        self.log = TableLog()
        self.events: list[tuple[int, float, str]] = []
        self.commands = CommandHistory()
        self.estimates: dict[int, P.Estimate] = {}
        self.last_row: dict[str, Any] | None = None
        self.latest_estimate: P.Estimate | None = None
        self.latest_source = P.CommandSource.SCRIPT
        self.pairs = 0
        #: The synchronizer ended the session (a BYE), as opposed to the link breaking.
        self.said_bye = False
        #: Why the link broke ("" while it holds, or after a BYE).
        self.error = ""
        self._halt = threading.Event()
        self._last_step: int | None = None
        self.partial = PartialLogWriter(partial_log) if partial_log is not None else None

    def run(self) -> None:
        try:
            self._notify("on_session", self.address)
            self._receive()
        finally:
            if self.partial is not None:
                self.partial.close()

    def _receive(self) -> None:
        while not self._halt.is_set():
            if self.partial is not None:
                self.partial.maybe_flush()
            try:
                msg = self.link.recv(0.2)
            except ConnectionError as exc:
                if not self._halt.is_set():  # not the close of our own stop()
                    self.error = str(exc)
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
                if self.partial is not None:
                    self.partial.append(row)
                self.last_row = row
                self.pairs += 1
                self._notify("on_row", row)
            elif isinstance(msg, P.CommandMsg):
                self.commands.add(msg)
                self.latest_source = msg.source
                self._notify("on_command", msg)
            elif isinstance(msg, P.Estimate):
                self.estimates[msg.step] = msg
                self.latest_estimate = msg
                if self.partial is not None:
                    self.partial.add_columns(msg.step, estimate_columns(msg))
                self._notify("on_estimate", msg)
            elif isinstance(msg, P.Event):
                self.events.append((msg.step, time.monotonic(), msg.text))
                if self.partial is not None:
                    self.partial.add_event(self.events[-1])
            elif isinstance(msg, P.Bye):
                self.said_bye = True
                return

    def _notify(self, method: str, arg: Any) -> None:
        for listener in list(self.listeners):
            fn = getattr(listener, method, None)
            if fn is None:
                continue
            try:
                fn(arg)
            except Exception as exc:
                self.listeners.remove(listener)
                warnings.warn(f"dropped recorder listener {listener!r}: {exc}", stacklevel=1)

    def merge_estimates(self) -> None:
        """Add the estimates to the rows of the pairs they were computed from (when an
        estimator ran: without one the log keeps the one row format of lockstep runs)."""
        if not len(self.log) or not self.estimates:
            return
        per_step = {step: estimate_columns(e) for step, e in self.estimates.items()}
        steps = [int(s) for s in self.log.column("step")]
        for name in ESTIMATE_COLUMNS:
            self.log.add_column(
                name, [c[name] if (c := per_step.get(s)) else np.nan for s in steps]
            )

    def progress(self) -> dict[str, Any]:
        """What a live view shows: simulated time, pairs, latest Ĉ, command source, lag."""
        row = self.last_row  # not the log's columns: those are whole-run arrays
        est = self.latest_estimate
        return {
            "pairs": self.pairs,
            "sim_time_s": float(row["time_s"]) if row else 0.0,
            "step_lag": int(row["step"] - row["double_step"]) if row else 0,
            "c_hat": est.c_hat.tolist() if est is not None else None,
            "estimate_latency_ms": est.latency_s * 1e3 if est is not None else None,
            "source": self.latest_source.name.lower(),
        }

    def stop(self) -> None:
        self._halt.set()
        with contextlib.suppress(Exception):
            self.link.close()


class SessionError(RuntimeError):
    """A child process failed before anything was recorded.

    Its message is the children's own error lines (one per failed child); ``details`` holds
    the tail of each failed child's log."""

    def __init__(self, failed: dict[str, int | None], details: str) -> None:
        lines = [ln for ln in details.splitlines() if ln.startswith("ddouble ") and "error:" in ln]
        # A lost synchronizer link is a consequence: the other children's reasons come first.
        lines.sort(key=lambda ln: "synchronizer" in ln)
        super().__init__("; ".join(lines) or f"run failed ({failed}): {details[-300:]}")
        self.failed, self.details = failed, details


def run_session(
    cfg: SessionConfig,
    on_progress: Callable[[dict[str, Any]], None] | None = None,
    listeners: tuple[Any, ...] = (),
) -> SessionResult:
    """Start the synchronizer, the double, the real side and the recorder; run; stop.

    ``listeners`` see every recorded row and estimate as it comes (see :class:`Recorder`;
    e.g. a live stream to Foxglove); the caller owns them and closes them.

    Its temporary folder (ports, child configs and logs, pictures) is removed when it
    returns or raises; the children get SIGTERM if the session dies (Linux: parent-death
    signal).  Ctrl-C stops the children and returns what was recorded, marked
    ``interrupted``.  With ``cfg.partial_log_dir`` the rows are also appended to
    ``DIR/log.partial.arrows`` as they come (the caller removes it once it has written
    ``log.parquet``).

    (``cfg`` has checked itself: a bad value never starts a process.)
    """
    tmp = Path(tempfile.mkdtemp(prefix="ddouble-run-"))
    try:
        return _run_session(cfg, tmp, on_progress, listeners)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _run_session(
    cfg: SessionConfig,
    tmp: Path,
    on_progress: Callable[[dict[str, Any]], None] | None,
    listeners: tuple[Any, ...],
) -> SessionResult:
    t_start = time.monotonic()
    port_file = tmp / "port"
    server = SyncServerChild(
        port=0,
        port_file=str(port_file),
        exit_when_done=True,
        pair_every=cfg.pair_every,
        sync=cfg.sync,
    )
    procs: dict[str, subprocess.Popen] = {}
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    # The session token, in the children's environment only (never on a command line).
    env[sync_token.ENV_TOKEN] = sync_token.from_env() or sync_token.generate()
    names = ("server", "double", "real") + (("estimator",) if cfg.model else ())
    logs = {name: open(tmp / f"{name}.log", "w") for name in names}
    recorder: Recorder | None = None
    interrupted = False

    def start(name: str, child: Any) -> subprocess.Popen:
        """Start child ``name`` from its config (a JSON file), logging to its own file."""
        return subprocess.Popen(
            _child(child, tmp / f"{name}.json"),
            env=env,
            stdout=logs[name],
            stderr=subprocess.STDOUT,
            preexec_fn=_PREEXEC,
        )

    try:
        procs["server"] = start("server", server)
        deadline = time.monotonic() + 30
        while not port_file.exists() or not port_file.read_text().strip():
            if procs["server"].poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"synchronizer did not start: {(tmp / 'server.log').read_text()}"
                )
            time.sleep(0.02)
        port = int(port_file.read_text())
        address = f"127.0.0.1:{port}"
        partial = Path(cfg.partial_log_dir) / PARTIAL_LOG_NAME if cfg.partial_log_dir else None
        recorder = Recorder("127.0.0.1", port, cfg.pair_every, list(listeners), partial)
        recorder.start()
        if cfg.model:
            ready = tmp / "estimator.ready"
            estimator = EstimatorChild(
                connect=address, model=cfg.model, pair_every=cfg.pair_every, ready_file=str(ready)
            )
            procs["estimator"] = start("estimator", estimator)
            _wait_for(ready, procs["estimator"], tmp / "estimator.log", "the estimator")
        snapshot_dir = str(tmp) if cfg.snapshots_s else None
        double = DoubleChild(
            connect=address,
            scenario=cfg.scenario,
            overrides=cfg.overrides,
            sync=cfg.sync,
            snapshots_s=cfg.snapshots_s,
            snapshot_dir=snapshot_dir,
            grant_wait=cfg.grant_wait,
            anchor_every_s=cfg.anchor_every_s,
            gui=cfg.gui,
        )
        procs["double"] = start("double", double)
        real = RealSideChild(
            connect=address,
            real=cfg.real,
            real_options=cfg.real_options,
            scenario=cfg.scenario,
            overrides=cfg.overrides,
            duration_s=cfg.duration_s,
            seed=cfg.seed,
            imperfect=cfg.imperfect,
            loop_period_ms=cfg.real_loop_period_ms,
            reflex=cfg.reflex,
            # With an estimator in the run, the real side's perception watchdog runs from
            # the start (after its grace period): an estimator that never speaks stops it.
            expect_estimates=True if cfg.model else False,
            snapshots_s=cfg.snapshots_s,
            snapshot_dir=snapshot_dir,
            gui=cfg.gui,
            support_reflex=cfg.support_reflex,
            reflex_gain=cfg.reflex_gain,
        )
        procs["real"] = start("real", real)
        while procs["real"].poll() is None:
            time.sleep(0.1)
            if on_progress is not None:
                on_progress(recorder.progress())
            if procs["double"].poll() is not None and procs["double"].returncode not in (0, None):
                # The double died: the real side carries on (the log marks the gap).
                pass
        for name in ("double", "server", "estimator"):
            if name in procs:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    procs[name].wait(timeout=10)
    except KeyboardInterrupt:
        interrupted = True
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
    if interrupted and (recorder is None or len(recorder.log) == 0):
        raise KeyboardInterrupt  # nothing recorded: nothing to write
    codes = {name: p.returncode for name, p in procs.items()}
    failed = {n: c for n, c in codes.items() if c not in (0, None, -signal.SIGTERM)}
    if failed and not interrupted and recorder is not None and len(recorder.log) == 0:
        details = "\n".join(
            f"--- {n} ---\n{(tmp / f'{n}.log').read_text()[-2000:]}" for n in failed
        )
        raise SessionError(failed, details)
    assert recorder is not None
    recorder.merge_estimates()
    figures = {name: _last_json(tmp / f"{name}.log") for name in procs}
    snapshots = {p.name: p.read_bytes() for p in sorted(tmp.glob("*.png"))}
    last = recorder.last_row
    return SessionResult(
        recorder.log,
        recorder.events,
        codes,
        time.monotonic() - t_start,
        figures,
        snapshots,
        interrupted=interrupted,
        interrupted_at_s=(float(last["time_s"]) if last else 0.0) if interrupted else None,
        errors={n: _last_error(tmp / f"{n}.log") for n, c in codes.items() if c not in (0, None)},
    )


def _wait_for(path: Path, proc: subprocess.Popen, log_path: Path, what: str) -> None:
    """Wait for a child's ready file; a child that exits or takes over 60 s first is a
    :class:`SessionError` carrying its own error line."""
    deadline = time.monotonic() + 60
    while not path.exists():
        exited = proc.poll() is not None
        if exited or time.monotonic() > deadline:
            details = ""
            with contextlib.suppress(OSError):
                details = log_path.read_text()[-2000:]
            name = log_path.stem
            if not _last_error(log_path):
                why = "exited" if exited else "took over 60 s"
                details += f"\nddouble {name}: error: {what} {why} before it was ready"
            raise SessionError({name: proc.returncode}, details)
        time.sleep(0.02)


def _last_error(path: Path) -> str:
    """The last line of a child's output that reports an error ("" when none)."""
    with contextlib.suppress(OSError):
        for line in reversed(path.read_text().splitlines()):
            if "error:" in line.lower():
                return line.strip()
    return ""


def _last_json(path: Path) -> dict[str, Any]:
    """The last line of a child's output that is a JSON object (its figures)."""
    import json

    with contextlib.suppress(OSError):
        for line in reversed(path.read_text().splitlines()):
            if line.startswith("{"):
                with contextlib.suppress(ValueError):
                    return json.loads(line)
    return {}
