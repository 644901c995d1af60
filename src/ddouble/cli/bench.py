"""``ddouble bench``: measure speed against the reference figures."""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble.cli._common import CliError, add_real_loop_arg, emit, out_dir, positive_float

NAME = "bench"


def add_parser(sub) -> argparse.ArgumentParser:
    bench = sub.add_parser(NAME, help="measure speed against the reference figures")
    bench.add_argument(
        "what",
        choices=["controller", "qp", "sync", "perception", "a1-link", "faults", "interop"],
        help="what to measure",
    )
    bench.add_argument(
        "--model",
        action="append",
        metavar="PATH",
        help="`perception`: a checkpoint to time (repeatable; default: every model, untrained)",
    )
    bench.add_argument(
        "--duration",
        type=positive_float,
        default=8.0,
        metavar="S",
        help="simulated seconds for `controller` and each run of `faults` (default 8)",
    )
    bench.add_argument(
        "--cpu",
        type=int,
        metavar="K",
        help="`controller`: pin the run to CPU K (default: unpinned; with --load, the last CPU)",
    )
    bench.add_argument(
        "--load",
        type=int,
        default=0,
        metavar="N",
        help="`controller`: N busy processes share the run's CPU (a stand-in for the robot's "
        "own computer); an unloaded run on that CPU comes first, for the ratios (default 0)",
    )
    bench.add_argument(
        "--paced",
        action="store_true",
        help="`controller`: each tick waits for its time (500 Hz), as on the robot; reports "
        "how late ticks woke and when their commands were ready",
    )
    bench.add_argument(
        "--rt-priority",
        type=int,
        metavar="P",
        help="`controller --paced`: run the loop as SCHED_FIFO at priority P (1-99; Linux, "
        "root or CAP_SYS_NICE)",
    )
    bench.add_argument("--out", type=out_dir, metavar="DIR", help="write summary.json")
    add_real_loop_arg(bench)
    bench.add_argument("--json", action="store_true", help="print the summary as JSON")
    return bench


def _print_faults(summary: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(
        title="ddouble bench faults: SIGKILL of one piece of a run (semi_fr, --model default)"
    )
    cols = ("fault", "killed at s", "stop after kill ms", "after last estimate ms", "robot",
            "exit", "rows kept")  # fmt: skip
    for col in cols:
        t.add_column(col, justify="left" if col in ("fault", "robot") else "right")

    def f(v, fmt):
        return "–" if v is None else format(v, fmt)

    for r in summary["faults"]:
        if r["fault"] == "run":
            robot = f"children gone after {r['children_gone_after_s']:.2f} s"
            detected = after = None
        else:
            robot = r["robot_state"]
            detected, after = r["detected_after_ms"], r["stopped_after_last_estimate_ms"]
        t.add_row(r["fault"], f(r["killed_at_s"], ".2f"), f(detected, ".0f"), f(after, ".0f"),
                  robot, str(r["exit_code"]), str(r["rows_kept"]))  # fmt: skip
    Console().print(t)
    for r in summary["faults"]:
        if r.get("safe_stop_reason"):
            Console().print(f"{r['fault']}: {r['safe_stop_reason']}")
    Console().print(
        "stop after kill: from the newest row recorded at the kill (the recorder trails the "
        "real side: an upper bound); after last estimate: from the newest estimate the real "
        "side had (the watchdog's bound: 100 ms)"
    )


def run(args: argparse.Namespace) -> int:
    if args.what == "faults":
        from ddouble.bench.faults_bench import run_faults_bench
        from ddouble.io.summary import summary_text, write_summary

        summary = run_faults_bench(duration_s=args.duration, real_loop_ms=args.real_loop_ms)
        if args.out:
            write_summary(args.out, summary)
        if args.json:
            print(summary_text(summary))
        else:
            _print_faults(summary)
        ok = summary["all_stopped_within_bound"] and summary["no_orphans"]
        return 0 if ok else 1
    if args.what == "controller":
        from ddouble.bench.controller_bench import (
            BenchFailed,
            ControllerBenchConfig,
            run_controller_bench,
        )
        from ddouble.io.config import ConfigError
        from ddouble.io.realtime import RealtimeUnavailable

        if args.rt_priority is not None and not args.paced:
            raise CliError(
                "--rt-priority needs --paced (a real-time loop that never sleeps would take "
                "its CPU from everything else)"
            )
        try:
            cfg = ControllerBenchConfig(
                duration_s=args.duration,
                cpu=args.cpu,
                competing_load=args.load,
                paced=args.paced,
                realtime_priority=args.rt_priority,
            )
        except ConfigError as exc:
            raise CliError(f"{exc} (set by --duration, --cpu, --load and --rt-priority)") from None
        try:
            summary = run_controller_bench(cfg)
        except (RealtimeUnavailable, BenchFailed) as exc:
            raise CliError(exc) from None
        parts = []
        if args.load:
            parts.append(f"CPU {summary['cpu']} shared with {args.load} busy process(es)")
        if args.paced:
            parts.append("paced at 500 Hz")
        if args.rt_priority:
            parts.append(f"SCHED_FIFO {args.rt_priority}")
        if args.load:
            parts.append("unloaded_*: the same CPU alone")
        title = f"ddouble bench controller ({'; '.join(parts) or 'one run, one core'})"
    elif args.what == "sync":
        from ddouble.bench.sync_bench import run_sync_bench

        summary, title = run_sync_bench(), "ddouble bench sync (loopback synchronizer)"
    elif args.what == "interop":
        from ddouble.bench.interop_bench import run_interop_bench

        summary = run_interop_bench(real_loop_ms=args.real_loop_ms)
        title = "ddouble bench interop (teleop latency, ROS 2 bridge at 500 Hz, video render)"
    elif args.what == "a1-link":
        from ddouble.bench.a1_link_bench import run_a1_link_bench

        summary = run_a1_link_bench()
        title = "ddouble bench a1-link (LowCmd → LowState round trip on loopback)"
    elif args.what == "perception":
        from ddouble.bench.perception_bench import PerceptionBenchConfig, run_perception_bench
        from ddouble.perception.checkpoint import ModelLoadError

        try:
            summary = run_perception_bench(PerceptionBenchConfig(models=args.model or []))
        except ModelLoadError as exc:
            raise CliError(exc) from None
        title = "ddouble bench perception (one estimate, all four feet, one thread)"
    else:
        from ddouble.bench.qp_bench import run_qp_bench

        summary = run_qp_bench()
        title = "ddouble bench qp (the MPC's reduced QP)"
    emit(summary, Path(args.out) if args.out else None, args.json, title)
    return 0
