"""The ``ddouble`` command (argument parsing only; the work lives in the packages)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    value = _finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _emit(summary: dict[str, Any], out: Path | None, as_json: bool, title: str) -> None:
    """Print figures for a person (or JSON) and write summary.json into ``out``."""
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if as_json:
        print(json.dumps(summary, indent=2))
        return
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
    if out is not None:
        Console().print(f"wrote {out / 'summary.json'}")


def _cmd_walk(args: argparse.Namespace) -> int:
    from ddouble.runs.walk import WalkConfig, config_dict, run_walk
    from ddouble.sim.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario, args.set) if args.scenario else None
        if args.set and not args.scenario:
            raise ScenarioError("--set needs --scenario NAME")
        snapshots = tuple(_parse_times(args.snapshots)) if args.snapshots else ()
        config = WalkConfig(
            vx_m_s=args.vx,
            vy_m_s=args.vy,
            yaw_rate_rad_s=args.yaw_rate,
            body_height_m=args.body_height,
            duration_s=args.duration if args.duration is not None else 20.0,
            seed=args.seed,
            scenario=scenario,
            use_scenario_duration=args.duration is None,
            snapshots_s=snapshots,
        )
        config.validate()
    except ValueError as exc:
        print(f"ddouble walk: error: {exc}", file=sys.stderr)
        return 2
    result = _with_progress(lambda cb: run_walk(config, cb), config.duration_s, args.json)
    out = Path(args.out) if args.out else None
    if out is not None:
        from ddouble.report.walk_plots import plot_walk
        from ddouble.sim.snapshot import save_png

        result.log.write(out / "log.parquet", {"config": json.dumps(config_dict(config))})
        plot_walk(result.log, out)
        for t, image in sorted(result.snapshots.items()):
            save_png(image, out / f"snapshot_{t:05.2f}s.png")
    _emit(result.summary, out, args.json, "ddouble walk")
    return 0 if not result.summary["fell"] else 1


def _with_progress(fn, total_s: float, quiet: bool):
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


def _parse_times(text: str) -> list[float]:
    try:
        times = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--snapshots takes comma-separated seconds, got {text!r}") from None
    if any(not math.isfinite(t) or t < 0 for t in times):
        raise ValueError(f"--snapshots times must be finite and ≥ 0, got {text!r}")
    return times


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from ddouble.sim.scenario import list_scenarios

    rows = list_scenarios()
    if args.json:
        print(json.dumps([{"name": n, "description": d} for n, d in rows], indent=2))
        return 0
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return 0


def _scenario_or_exit(args: argparse.Namespace, prog: str):
    from ddouble.sim.scenario import ScenarioError, load_scenario

    try:
        return load_scenario(args.scenario, args.set)
    except ScenarioError as exc:
        print(f"ddouble {prog}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def _cmd_sync_server(args: argparse.Namespace) -> int:
    from ddouble.sync.server import ServerConfig, run_server

    cfg = ServerConfig(
        host=args.host,
        port=args.port,
        token=args.token,
        pair_every=args.pair_every,
        sync=not args.no_sync,
        exit_when_done=args.exit_when_done,
    )
    try:
        cfg.validate()
    except ValueError as exc:
        print(f"ddouble sync-server: error: {exc}", file=sys.stderr)
        return 2

    def ready(port: int, _server) -> None:
        print(f"synchronizer listening on {args.host}:{port}", flush=True)
        if args.port_file:
            Path(args.port_file).write_text(str(port))

    stats = run_server(cfg, ready)
    print(json.dumps({k: v for k, v in vars(stats).items() if k != "lags"}), flush=True)
    return 0


def _cmd_double(args: argparse.Namespace) -> int:
    from ddouble.double.runtime import DoubleSideConfig, run_double_side
    from ddouble.double.sides import SideSpec
    from ddouble.sync.client import parse_address

    scenario = _scenario_or_exit(args, "double")
    try:
        host, port = parse_address(args.connect)
        out = run_double_side(
            DoubleSideConfig(
                SideSpec(scenario, "double", False), host, port, args.token, sync=not args.no_sync
            )
        )
    except (ValueError, ConnectionError, TimeoutError) as exc:
        print(f"ddouble double: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(out), flush=True)
    return 0


def _cmd_real_side(args: argparse.Namespace) -> int:
    from ddouble.double.runtime import RealSideConfig, run_real_side
    from ddouble.double.sides import SideSpec
    from ddouble.sync.client import parse_address

    try:
        host, port = parse_address(args.connect)
    except ValueError as exc:
        print(f"ddouble real-side: error: {exc}", file=sys.stderr)
        return 2
    if args.real.startswith("replay:"):
        from ddouble.double.replay import run_replay_side

        try:
            out = run_replay_side(args.real.removeprefix("replay:"), host, port, args.token)
        except (ValueError, FileNotFoundError, ConnectionError, TimeoutError) as exc:
            print(f"ddouble real-side: error: {exc}", file=sys.stderr)
            return 2
        print(json.dumps(out), flush=True)
        return 0
    if args.real == "a1":
        print(
            "ddouble real-side: error: the A1 hardware link is not implemented yet "
            "(use --real sim, mujoco or replay:PATH)",
            file=sys.stderr,
        )
        return 2
    scenario = _scenario_or_exit(args, "real-side")
    duration = args.duration if args.duration is not None else scenario.duration_s
    spec = SideSpec(scenario, args.real, not args.no_imperfections, args.seed)
    period = args.loop_period_ms / 1e3 if args.loop_period_ms else None
    try:
        out = run_real_side(RealSideConfig(spec, host, port, args.token, duration, period))
    except (ValueError, ImportError, ConnectionError, TimeoutError) as exc:
        print(f"ddouble real-side: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(out), flush=True)
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from ddouble.double.session import SessionConfig, run_session

    _scenario_or_exit(args, "run")  # validate before starting processes
    if args.real not in ("sim", "mujoco") and not args.real.startswith("replay:"):
        print(
            f"ddouble run: error: --real must be sim, mujoco or replay:PATH, got {args.real!r}",
            file=sys.stderr,
        )
        return 2
    if args.real == "mujoco":
        try:
            import mujoco  # noqa: F401
        except ImportError:
            print(
                "ddouble run: error: --real mujoco needs the MuJoCo extra: "
                "pip install 'ddouble[mujoco]'",
                file=sys.stderr,
            )
            return 2
    out = Path(args.out) if args.out else None
    if args.lockstep:
        from ddouble.double.lockstep import LockstepConfig, run_lockstep

        scenario = _scenario_or_exit(args, "run")
        res = _with_progress(
            lambda cb: run_lockstep(
                LockstepConfig(
                    scenario, args.real, not args.no_imperfections, args.seed, args.duration
                ),
                cb,
            ),
            args.duration or scenario.duration_s,
            args.json,
        )
        log, events = res.log, []
    else:
        cfg = SessionConfig(
            args.scenario,
            args.set,
            args.real,
            not args.no_sync,
            args.duration,
            args.seed,
            not args.no_imperfections,
        )
        res = run_session(cfg)
        log, events = res.log, res.events
    from ddouble.double.summary import summarize_run

    summary = summarize_run(log, events, sync=not args.no_sync, lockstep=args.lockstep)
    if out is not None:
        log.write(out / "log.parquet", {"events": json.dumps(events)})
        from ddouble.report.run_plots import plot_run

        plot_run(log, out)
    _emit(summary, out, args.json, f"ddouble run {args.scenario}")
    return 0


def _cmd_assess_sync(args: argparse.Namespace) -> int:
    from ddouble.double.assess import AssessConfig, run_assessment
    from ddouble.report.sync_plots import plot_assessment

    cfg = AssessConfig(
        duration_s=args.duration, real_loop_period_ms=args.real_loop_ms, seed=args.seed
    )
    summary, logs = run_assessment(cfg)
    out = Path(args.out) if args.out else None
    if out is not None:
        for mode, log in logs.items():
            log.write(out / f"log_{mode}.parquet")
        plot_assessment(logs, out, cfg.window_s)
    _emit(summary, out, args.json, "ddouble assess-sync (flat, imperfect real robot)")
    return 0


def _cmd_collect(args: argparse.Namespace) -> int:
    from ddouble.data.collect import CollectConfig, DatasetError, collect

    cfg = CollectConfig(args.protocol, args.out, args.trials, args.workers, args.seed, args.ray)
    try:
        if args.json:
            manifest = collect(cfg)
        else:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            with Progress(
                TextColumn("[bold]collecting"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("{task.description}"),
            ) as progress:
                task = progress.add_task("", total=None)

                def update(done: int, total: int, text: str) -> None:
                    progress.update(task, completed=done, total=total, description=text)

                manifest = collect(cfg, update)
    except (DatasetError, ValueError, ImportError) as exc:
        print(f"ddouble collect: error: {exc}", file=sys.stderr)
        return 2
    ok = [e for e in manifest["trials"] if e["status"] == "ok"]
    summary = {
        "protocol": args.protocol,
        "trials_ok": len(ok),
        "trials_failed": len(manifest["failed"]),
        "failed": manifest["failed"],
        "rows": int(sum(e["rows"] for e in ok)),
        "collect_wall_s": manifest["collect_wall_s"],
        "dataset": str(Path(args.out) / "manifest.json"),
    }
    _emit(summary, Path(args.out), args.json, "ddouble collect")
    return 0 if not manifest["failed"] else 1


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "controller":
        from ddouble.bench.controller_bench import ControllerBenchConfig, run_controller_bench

        summary = run_controller_bench(ControllerBenchConfig(duration_s=args.duration))
        title = "ddouble bench controller (one run, one core)"
    elif args.what == "sync":
        from ddouble.bench.sync_bench import run_sync_bench

        summary, title = run_sync_bench(), "ddouble bench sync (loopback synchronizer)"
    else:
        from ddouble.bench.qp_bench import run_qp_bench

        summary = run_qp_bench()
        title = "ddouble bench qp (the MPC's reduced QP)"
    _emit(summary, Path(args.out) if args.out else None, args.json, title)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    # Until the full digital-double demo lands, the demo is the A1 trotting.
    ns = argparse.Namespace(
        scenario=None,
        set=[],
        snapshots=None,
        vx=1.0,
        vy=0.0,
        yaw_rate=0.0,
        body_height=0.28,
        duration=10.0,
        seed=0,
        out=args.out or "runs/demo",
        json=args.json,
    )
    return _cmd_walk(ns)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ddouble",
        description="A real-time digital double that lets a legged robot feel the ground.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    walk = sub.add_parser("walk", help="trot the A1 in PyBullet under the shared controller")
    walk.add_argument(
        "--vx",
        type=_finite_float,
        default=0.5,
        metavar="M_S",
        help="forward velocity (default 0.5)",
    )
    walk.add_argument(
        "--vy",
        type=_finite_float,
        default=0.0,
        metavar="M_S",
        help="lateral velocity, left positive (default 0)",
    )
    walk.add_argument(
        "--yaw-rate",
        type=_finite_float,
        default=0.0,
        metavar="RAD_S",
        help="turning rate, counter-clockwise positive (default 0)",
    )
    walk.add_argument(
        "--body-height",
        type=_finite_float,
        default=0.28,
        metavar="M",
        help="trunk height above the ground (default 0.28)",
    )
    walk.add_argument(
        "--duration",
        type=_positive_float,
        default=None,
        metavar="S",
        help="simulated seconds (default 20, or the scenario's)",
    )
    walk.add_argument(
        "--scenario",
        metavar="NAME",
        help="run a scenario (`ddouble scenarios` lists them) instead of --vx/...",
    )
    walk.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. terrain.tile.stiffness_n_m=3000",
    )
    walk.add_argument(
        "--snapshots",
        metavar="T1,T2,...",
        help="save PNG pictures of the scene at these simulated times",
    )
    walk.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the start-pose perturbation (default 0)",
    )
    walk.add_argument("--out", metavar="DIR", help="write log.parquet, plots and summary.json")
    walk.add_argument("--json", action="store_true", help="print the summary as JSON")
    walk.set_defaults(func=_cmd_walk)

    scen = sub.add_parser("scenarios", help="list the shipped scenarios")
    scen.add_argument("--json", action="store_true", help="print as JSON")
    scen.set_defaults(func=_cmd_scenarios)

    bench = sub.add_parser("bench", help="measure speed against the reference figures")
    bench.add_argument("what", choices=["controller", "qp", "sync"], help="what to measure")
    bench.add_argument(
        "--duration",
        type=_positive_float,
        default=8.0,
        metavar="S",
        help="simulated seconds for `controller` (default 8)",
    )
    bench.add_argument("--out", metavar="DIR", help="write summary.json")
    bench.add_argument("--json", action="store_true", help="print the summary as JSON")
    bench.set_defaults(func=_cmd_bench)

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

    srv = sub.add_parser("sync-server", help="the time synchronizer (localhost by default)")
    srv.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    srv.add_argument("--port", type=int, default=7700, help="TCP port (default 7700; 0: any)")
    srv.add_argument("--token", default="", help="auth token (required off loopback)")
    srv.add_argument(
        "--pair-every",
        type=int,
        default=10,
        metavar="K",
        help="publish every K-th paired step to observers (default 10: 50 Hz)",
    )
    srv.add_argument("--no-sync", action="store_true", help="let the double run free")
    srv.add_argument("--port-file", help=argparse.SUPPRESS)
    srv.add_argument(
        "--exit-when-done",
        action="store_true",
        help="exit when the session's real side and double have left",
    )
    srv.set_defaults(func=_cmd_sync_server)

    dbl = sub.add_parser("double", help="the digital double (connects to a synchronizer)")
    dbl.add_argument("--connect", required=True, metavar="HOST:PORT")
    dbl.add_argument("--token", default="")
    dbl.add_argument("--no-sync", action="store_true", help="run free, not paced by the real")
    add_scenario_args(dbl)
    dbl.set_defaults(func=_cmd_double)

    real = sub.add_parser("real-side", help="the real side (simulated, MuJoCo or a replay)")
    real.add_argument("--connect", required=True, metavar="HOST:PORT")
    real.add_argument("--token", default="")
    real.add_argument("--real", default="sim", help="sim | mujoco | replay:PATH | a1")
    real.add_argument("--duration", type=_positive_float, default=None, metavar="S")
    real.add_argument("--seed", type=int, default=0)
    real.add_argument(
        "--no-imperfections",
        action="store_true",
        help="an ideal simulated real robot (no noise, delay, mismatch)",
    )
    real.add_argument(
        "--loop-period-ms",
        type=_positive_float,
        default=None,
        help="wall-clock control period (default: 1000 / control rate)",
    )
    add_scenario_args(real)
    real.set_defaults(func=_cmd_real_side)

    run = sub.add_parser("run", help="real side + double + synchronizer on localhost")
    run.add_argument("--real", default="sim", help="sim | mujoco | replay:PATH (default sim)")
    run.add_argument("--no-sync", action="store_true", help="do not pace the double")
    run.add_argument(
        "--lockstep",
        action="store_true",
        help="both robots in this process, stepped alternately (no sockets)",
    )
    run.add_argument("--duration", type=_positive_float, default=None, metavar="S")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--no-imperfections", action="store_true")
    run.add_argument("--out", metavar="DIR", help="write log.parquet, plots, summary.json")
    run.add_argument("--json", action="store_true")
    add_scenario_args(run)
    run.set_defaults(func=_cmd_run)

    assess = sub.add_parser("assess-sync", help="sync quality with and without sync (Figs. 5-6)")
    assess.add_argument("--duration", type=_positive_float, default=6.0, metavar="S")
    assess.add_argument(
        "--real-loop-ms",
        type=_positive_float,
        default=2.5,
        help="wall-clock loop period of the simulated real robot (default 2.5)",
    )
    assess.add_argument("--seed", type=int, default=0)
    assess.add_argument("--out", metavar="DIR")
    assess.add_argument("--json", action="store_true")
    assess.set_defaults(func=_cmd_assess_sync)

    col = sub.add_parser("collect", help="collect a lockstep dataset (parallel, resumable)")
    col.add_argument("--protocol", choices=["paper", "randomized"], default="paper")
    col.add_argument("--out", required=True, metavar="DIR")
    col.add_argument(
        "--trials",
        type=int,
        default=None,
        metavar="N",
        help="number of trials (randomized default 200; paper: first N of 40)",
    )
    col.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help="worker processes (default: one per core)",
    )
    col.add_argument("--seed", type=int, default=0)
    col.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run the trials on a Ray cluster ('auto' starts a local one)",
    )
    col.add_argument("--json", action="store_true")
    col.set_defaults(func=_cmd_collect)

    demo = sub.add_parser("demo", help="the main job on its built-in default")
    demo.add_argument("--out", metavar="DIR", help="run folder (default runs/demo)")
    demo.add_argument("--json", action="store_true", help="print the summary as JSON")
    demo.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ddouble`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except FileNotFoundError as exc:
        print(f"ddouble {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:
        return int(exc.code or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
