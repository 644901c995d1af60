"""What the commands share: argument types, flag groups, the one-line error, printing the
figures, progress bars and the live views."""

from __future__ import annotations

import argparse
import contextlib
import functools
import math
import signal
import sys
from pathlib import Path
from typing import Any

from ddouble import backends


class CliError(Exception):
    """A one-line error: ``main`` prints ``PROG: error: MESSAGE`` on stderr and exits 2.

    ``prog`` defaults to ``ddouble COMMAND`` (the command that ran)."""

    def __init__(self, message: object, prog: str | None = None) -> None:
        super().__init__(str(message))
        self.prog = prog


# --- argument types ---


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a TCP port, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port (0-65535), got {text!r}")
    return value


def out_dir(text: str) -> str:
    """An output folder: one, or a path where one can be made (no file in the way).

    Checked when the flags are read, so that a run of minutes does not end in a failed
    write; nothing is created here."""
    path = Path(text)
    for where in (path, *path.parents):
        if where.exists():
            if not where.is_dir():
                what = "is a file" if where == path else f"is under {where}, a file"
                raise argparse.ArgumentTypeError(f"{text} {what}, not a folder")
            break
    return text


def parse_times(text: str) -> list[float]:
    try:
        times = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--snapshots takes comma-separated seconds, got {text!r}") from None
    if any(not math.isfinite(t) or t < 0 for t in times):
        raise ValueError(f"--snapshots times must be finite and ≥ 0, got {text!r}")
    return times


# --- flag groups ---


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        default="flat",
        metavar="NAME",
        help="scenario name or TOML path (default flat)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value",
    )


def add_real_args(p: argparse.ArgumentParser) -> None:
    """``--real NAME`` with the backends' choices and each backend's own options."""
    p.add_argument(
        "--real", default="sim", metavar="NAME", help=f"{backends.real_help()} (default: sim)"
    )
    for name in backends.names():
        backends.get(name).add_arguments(p)


def add_real_loop_arg(p: argparse.ArgumentParser, default: float | None = None) -> None:
    what = "the nominal 2.0" if default is None else str(default)
    p.add_argument(
        "--real-loop-ms",
        type=positive_float,
        default=default,
        metavar="MS",
        help=f"wall-clock loop period of the simulated real robot (default {what}; "
        "2.5 is the paper's measured A1 loop)",
    )


def add_grant_wait_arg(p: argparse.ArgumentParser, default: str) -> None:
    from ddouble.sync.grant_wait import GRANT_WAITS

    p.add_argument(
        "--grant-wait",
        choices=tuple(GRANT_WAITS),
        default=default,
        help="how the double waits for its grants: poll its socket in a short window around "
        "the predicted arrival (a third to half less round trip, for about 5%% of a CPU; "
        "for a host whose real robot runs elsewhere) or block (leaves the CPUs to a real "
        f"robot's loop on the same machine) (default {default})",
    )


def add_anchor_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--anchor-every",
        type=positive_float,
        default=None,
        metavar="S",
        help="re-anchor the double's horizontal position to the real robot's estimate every "
        "S simulated seconds (a digital-shadow update against drift; default: never)",
    )


def add_camera_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--snapshots", metavar="T1,T2,...", help="pictures at these simulated times")
    p.add_argument("--snapshot-dir", default=None, metavar="DIR", help="where (default .)")


def add_live_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--live",
        nargs="?",
        type=port,
        const=8765,
        default=None,
        metavar="PORT",
        help="stream states, Ĉ and commands to Foxglove (WebSocket on 127.0.0.1, "
        "default port 8765); needs the live extra",
    )


def dds_domain(text: str) -> int:
    """argparse type of a DDS domain id (ROS 2's ``ROS_DOMAIN_ID``: 0–232)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a DDS domain id (0–232)") from None
    if not 0 <= value <= 232:
        raise argparse.ArgumentTypeError(f"{value} is not a DDS domain id (0–232)")
    return value


def add_ros2_arg(p: argparse.ArgumentParser) -> None:
    """``--ros2 [DOMAIN]``: publish the run on ROS 2 topics (:mod:`ddouble.report.ros2`)."""
    p.add_argument(
        "--ros2",
        nargs="?",
        type=dds_domain,
        const=0,
        default=None,
        metavar="DOMAIN",
        help="publish both robots on ROS 2 topics over DDS (joint states, odometry, /tf, "
        "Ĉ, the reflex; DDS domain = ROS_DOMAIN_ID, default 0); needs the ros2 extra",
    )


@contextlib.contextmanager
def ros2_bridge(domain: int | None, network: bool = False):
    """The ROS 2 bridge of a networked run (None without ``--ros2``), closed after; on this
    machine's loopback only unless ``network``."""
    if domain is None:
        yield None
        return
    from ddouble.report.ros2 import Ros2Bridge, Ros2Unavailable

    try:
        bridge = Ros2Bridge(domain, network=network)
    except Ros2Unavailable as exc:
        raise CliError(exc) from None
    try:
        yield bridge
    finally:
        bridge.close()


# --- building from flags ---


def scenario_or_error(args: argparse.Namespace):
    """The scenario named by ``--scenario``/``--set`` (a :class:`CliError` if bad)."""
    return load_scenario_or_error(args.scenario, args.set)


def load_scenario_or_error(name: str, overrides):
    """The scenario ``name`` with ``overrides`` (a :class:`CliError` if bad, also for a
    scenario file that is not text)."""
    from ddouble.sim.scenario import ScenarioError, load_scenario

    try:
        return load_scenario(name, list(overrides))
    except ScenarioError as exc:
        message = str(exc)
        if Path(name).suffix and name not in message:  # a file's content: say which file
            message = f"{name}: {message}"
        raise CliError(message) from None
    except UnicodeDecodeError as exc:
        raise CliError(f"{name}: not a TOML scenario file (not UTF-8 text: {exc.reason})") from None


def check_backend_flags(args: argparse.Namespace, real: str) -> None:
    """Refuse the flags of a backend other than ``real``'s (``--a1-address`` without
    ``--real a1``): given to another real side they would be ignored (a :class:`CliError`)."""
    chosen = real.partition(":")[0]
    for name in backends.names():
        if name == chosen:
            continue
        own = argparse.ArgumentParser(add_help=False)
        backends.get(name).add_arguments(own)
        for dest, default in vars(own.parse_args([])).items():
            if getattr(args, dest, default) != default:
                flag = "--" + dest.replace("_", "-")
                raise CliError(f"{flag} is an option of --real {name}, not of --real {real}")


def snapshot_times(args: argparse.Namespace) -> tuple[float, ...]:
    return tuple(parse_times(args.snapshots)) if args.snapshots else ()


# --- output ---


def emit(
    summary: dict[str, Any],
    out: Path | None,
    as_json: bool,
    title: str,
    keys: list[str] | None = None,
) -> None:
    """Print figures for a person (or JSON) and write summary.json into ``out``.

    ``keys`` limits what the person sees (summary.json and --json always get everything);
    non-finite numbers are written as null."""
    from ddouble.io.summary import jsonable, summary_text, write_summary

    summary = jsonable(summary)
    if out is not None:
        write_summary(out, summary)
    if as_json:
        print(summary_text(summary))
        return
    warnings = list(summary.get("warnings", []))
    if keys is not None:
        summary = {k: summary[k] for k in keys if k in summary}
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_header=True, header_style="bold")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for key, value in summary.items():
        if isinstance(value, float):
            text = f"{value:.4g}"
        else:
            text = str(value)
        table.add_row(key, text)
    Console().print(table)
    for line in warnings:
        Console(stderr=True).print(f"[yellow]warning:[/yellow] {line}")
    if out is not None:
        Console().print(f"wrote {out / 'summary.json'}")


def with_progress(fn, total_s: float, quiet: bool):
    """``fn(on_progress)`` under a progress bar of simulated seconds (none when ``quiet``)."""
    if quiet:
        return fn(None)
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(
        TextColumn("[bold]simulating"),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.0f} s"),
        TimeRemainingColumn(),
        transient=True,
    ) as progress:
        task = progress.add_task("sim", total=total_s)
        return fn(lambda t: progress.update(task, completed=t))


def live_view(fn, title: str, total_s: float | None = None):
    """Run ``fn(on_progress)`` with a live terminal view (per-foot Ĉ, source, sync lag, and
    with ``total_s``, the run's simulated length, how long is left: the ETA)."""
    import time

    from rich.live import Live
    from rich.table import Table

    from ddouble.robot import a1_constants as a1

    start = time.monotonic()

    def eta(sim_s: float) -> str:
        if not total_s or sim_s <= 0:
            return "-"
        left = (time.monotonic() - start) / sim_s * max(total_s - sim_s, 0.0)
        return f"{left:.0f} s"

    def view(p: dict | None) -> Table:
        table = Table(title=title, show_header=True)
        for name in ("sim time", *a1.PAPER_LEG_NAMES, "command", "lag", "est. latency", "ETA"):
            table.add_column(name, justify="right")
        if p:
            c = p.get("c_hat") or [float("nan")] * 4
            cells = [f"[bold red]{v:.2f}[/]" if v >= 0.2 else f"{v:.2f}" for v in c]
            lat = p.get("estimate_latency_ms")
            table.add_row(
                f"{p['sim_time_s']:.1f} s",
                *cells,
                p.get("source", ""),
                f"{p.get('step_lag', 0)} steps",
                f"{lat:.1f} ms" if lat is not None else "-",
                eta(float(p["sim_time_s"])),
            )
        return table

    with Live(view(None), refresh_per_second=8, transient=False) as live:
        return fn(lambda p: live.update(view(p)))


def live_ready(port: int | None, prog: str) -> None:
    """With ``--live``: check the Foxglove extra (a :class:`CliError` if missing) and say
    where to connect (on stderr, so ``--json`` stays clean)."""
    if port is None:
        return
    from ddouble.report.foxglove_io import LIVE_HOST, FoxgloveUnavailable, require_foxglove

    try:
        require_foxglove("--live")
    except FoxgloveUnavailable as exc:
        raise CliError(exc, prog) from None
    where = f"ws://{LIVE_HOST}:{port}" if port else f"{LIVE_HOST} (a free port)"
    print(
        f"streaming live to Foxglove: open connection → Foxglove WebSocket {where}", file=sys.stderr
    )


@contextlib.contextmanager
def live_stream(port: int | None, estimates: bool, scenario: str = "", overrides=()):
    """The live Foxglove stream of a networked run (None without ``--live``), closed after;
    with the scenario's terrain on ``/terrain`` when ``scenario`` loads."""
    if port is None:
        yield None
        return
    from ddouble.report.foxglove_io import LiveStream
    from ddouble.sim.scenario import ScenarioError, load_scenario

    terrain = None
    if scenario:
        with contextlib.suppress(ScenarioError, FileNotFoundError, ValueError):
            terrain = load_scenario(scenario, list(overrides)).terrain
    # Before any process starts: a port already taken fails the run at once.
    stream = LiveStream(port, estimates=estimates, terrain=terrain)
    try:
        yield stream
    finally:
        stream.close()


#: Exit code of a run whose real side lost its perception (the watchdog's safe stop).
PERCEPTION_LOST_EXIT = 3


def add_perception_loss_arg(parser: argparse.ArgumentParser) -> None:
    """``--allow-perception-loss`` of the commands that run the estimator."""
    parser.add_argument(
        "--allow-perception-loss",
        action="store_true",
        help="exit 0 even when the real side lost its perception (newest estimate older "
        "than the 100 ms default bound, or the synchronizer gone: it stopped and stood; "
        f"default: exit {PERCEPTION_LOST_EXIT})",
    )


#: Exit code of a run in which a piece (the double, the synchronizer, the estimator, the real
#: side's process) ended with an error.
PIECE_LOST_EXIT = 4


def perception_exit(summary: dict, allow: bool) -> int:
    """The exit code a run's perception loss or a lost piece asks for (0 when none).

    A perception loss gives :data:`PERCEPTION_LOST_EXIT` unless ``allow``; a child process
    that exited with an error (``summary["exit_codes"]``; with ``allow``, the estimator's is
    forgiven) gives :data:`PIECE_LOST_EXIT`, with one line per piece on stderr.
    """
    lost = summary.get("perception_lost_s") is not None
    if lost and not allow:
        return PERCEPTION_LOST_EXIT
    failed = {
        name: code
        for name, code in (summary.get("exit_codes") or {}).items()
        if code not in (0, None)
        and not (allow and name == "estimator")
        # The real side's own "perception lost" exit, asked to be forgiven.
        and not (allow and name == "real" and code == PERCEPTION_LOST_EXIT)
    }
    errors = summary.get("errors") or {}
    for name, code in failed.items():
        why = errors.get(name) or "no error line"
        print(f"ddouble: the {name} process exited with code {code}: {why}", file=sys.stderr)
    return PIECE_LOST_EXIT if failed else 0


def stops_on_sigterm(run):
    """Decorate a command's ``run``: SIGTERM stops it like Ctrl-C (what was recorded is
    written, marked ``interrupted``, exit 130) instead of killing it with nothing written."""

    @functools.wraps(run)
    def wrapper(args: argparse.Namespace) -> int:
        def interrupt(signum, frame):
            raise KeyboardInterrupt

        try:
            previous = signal.signal(signal.SIGTERM, interrupt)
        except ValueError:  # not the main thread (a test calling run directly)
            return run(args)
        try:
            return run(args)
        finally:
            signal.signal(signal.SIGTERM, previous)

    return wrapper


class _TokenOnCommandLine(argparse.Action):
    """``--token VALUE``: refused, with the two private ways to hand a token over."""

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(
            "--token on the command line is readable by every user of the host "
            "(/proc/PID/cmdline): put the token in DDOUBLE_TOKEN, or in a file only you can "
            "read (chmod 600) given as --token-file PATH or DDOUBLE_TOKEN_FILE"
        )


def add_token_arg(parser: argparse.ArgumentParser, what: str) -> None:
    """``--token-file PATH`` (and a refused ``--token``) of the commands that authenticate."""
    parser.add_argument(
        "--token-file",
        metavar="PATH",
        default=None,
        help=f"private file (mode 0600) holding the session token {what}; default: the "
        "token in $DDOUBLE_TOKEN, else in the file named by $DDOUBLE_TOKEN_FILE",
    )
    parser.add_argument("--token", action=_TokenOnCommandLine, help=argparse.SUPPRESS)


def token_from_args(args: argparse.Namespace) -> str:
    """The token of ``--token-file`` ("" without one: the process falls back to the
    environment, which is checked here, so that a bad ``$DDOUBLE_TOKEN_FILE`` fails before
    anything connects).  Raises :class:`CliError` for a missing, empty or shared file."""
    from ddouble.sync.token import TokenError, from_env, read_token_file

    try:
        if not args.token_file:
            from_env()  # (not returned: the token stays out of configs a session writes)
            return ""
        return read_token_file(args.token_file)
    except TokenError as exc:
        raise CliError(exc) from None


def video_file(text: str) -> str:
    """argparse type of ``--video``: a ``.gif`` or ``.mp4`` path (MP4 only with PyAV)."""
    from ddouble.report.video import check_video_path

    try:
        check_video_path(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_support_reflex_arg(parser: argparse.ArgumentParser) -> None:
    """``--support-reflex``: the controller's experimental support-loss reflex."""
    parser.add_argument(
        "--support-reflex",
        action="store_true",
        help="turn on the controller's support-loss reflex (experimental, off by default: "
        "it does not yet keep the robot out of a pit; docs/withstand.md)",
    )


def add_reflex_gain_arg(parser: argparse.ArgumentParser) -> None:
    """``--reflex-gain``: the velocity reflex's speed as a multiple of the motion."""
    parser.add_argument(
        "--reflex-gain",
        type=positive_float,
        default=None,
        metavar="X",
        help="the velocity reflex backs out at X times the speed it had (default 1.0; the "
        "paper's 2-3 times is 2.5; at least 0.3 m/s; clamped like every command)",
    )


def add_gui_arg(parser: argparse.ArgumentParser, what: str) -> None:
    """``--gui``: watch the simulated robot(s) live in the engine's viewer."""
    parser.add_argument(
        "--gui",
        action="store_true",
        help=f"show {what} live in the physics engine's viewer (PyBullet's window, MuJoCo's "
        "viewer), paced to the wall clock; needs a display (headless: --video)",
    )


def check_gui(args: argparse.Namespace) -> None:
    """With ``--gui``, a display must exist: one line saying what to do instead."""
    if getattr(args, "gui", False):
        from ddouble.sim.viewer import ViewerUnavailable, require_display

        try:
            require_display()
        except ViewerUnavailable as exc:
            raise CliError(exc) from None


def add_video_arg(parser: argparse.ArgumentParser) -> None:
    """``--video FILE.gif|FILE.mp4``: render the run after it ends (see ``ddouble export
    --video``)."""
    parser.add_argument(
        "--video",
        type=video_file,
        metavar="FILE.gif|FILE.mp4",
        help="after the run, render it as an animated GIF or an H.264 MP4 (10 frames per "
        "simulated second; a run: the real robot and its double side by side, with C per "
        "foot; MP4 needs the video extra)",
    )


def write_video(source, path: str | None, as_json: bool, title: str, config=None) -> None:
    """Render ``source`` (a run folder, or a log table in memory) to the video ``path``
    (None: the run folder's ``run.gif``), with a progress bar (none with ``--json``) and a
    :class:`~ddouble.report.video.VideoConfig`; a failure is one line."""
    from ddouble.io.progress import count_progress
    from ddouble.report.video import export_video, video_of_log

    if path is not None:  # before rendering: a folder that cannot be made fails at once
        parent = Path(path).parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise CliError(
                f"cannot write {path}: {parent} is a file, not a folder", title
            ) from None
        except OSError as exc:
            raise CliError(f"cannot write {path}: {exc.strerror or exc}", title) from None
    with count_progress("rendering", as_json) as update:

        def progress(k: int, n: int) -> None:
            update(k + 1, n, "frames")

        try:
            if isinstance(source, (str, Path)):
                written = export_video(source, path, config, on_frame=progress)
            else:
                written = video_of_log(
                    source, path, config, on_frame=progress, name="the run's log"
                )
        except (FileNotFoundError, ValueError) as exc:
            raise CliError(exc, title) from None
        except OSError as exc:  # the output cannot be written (a read-only folder, a full disk)
            where = exc.filename or path or "the video"
            raise CliError(f"cannot write {where}: {exc.strerror or exc}", title) from None
    if not as_json:
        print(f"wrote {written}")
