"""``ddouble collect``: collect a lockstep dataset (parallel, resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble.cli._common import CliError, emit, out_dir
from ddouble.data import TRAINING_PROTOCOLS
from ddouble.io.progress import count_progress

NAME = "collect"


def add_parser(sub) -> argparse.ArgumentParser:
    col = sub.add_parser(NAME, help="collect a lockstep dataset (parallel, resumable)")
    col.add_argument(
        "--protocol",
        choices=[*TRAINING_PROTOCOLS, "benchmark"],
        default="paper",
        help="paper, randomized, rigid (unmapped rigid negatives): training data; or "
        "benchmark: the frozen held-out suite (`ddouble benchmark perception` collects and "
        "scores it)",
    )
    col.add_argument(
        "--randomize-dynamics",
        action="store_true",
        help="draw the simulated real robot's dynamics per trial (payload, friction, motor "
        "strength and gains, delay, foot-contact compliance, sensor noise; training "
        "protocols only)",
    )
    col.add_argument(
        "--real",
        default="sim",
        choices=["sim", "mujoco"],
        help="real side of the trials: sim (PyBullet) or mujoco (benchmark only: MuJoCo is "
        "never trained on)",
    )
    col.add_argument("--out", required=True, type=out_dir, metavar="DIR")
    col.add_argument(
        "--trials",
        type=int,
        default=None,
        metavar="N",
        help="number of trials (randomized default 200, rigid 60; paper: first N of 40)",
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
        help="run the trials on the Ray cluster at ADDRESS ('auto' starts a local one of "
        "--workers CPUs); needs the ray extra",
    )
    col.add_argument("--json", action="store_true")
    return col


def run(args: argparse.Namespace) -> int:
    from ddouble.runs.collect import CollectConfig, DatasetError, collect

    try:
        cfg = CollectConfig(
            protocol=args.protocol,
            out_dir=args.out,
            trials=args.trials,
            workers=args.workers,
            seed=args.seed,
            ray_address=args.ray,
            real_backend=args.real,
            randomize_dynamics=args.randomize_dynamics,
        )
        with count_progress("collecting", args.json) as update:
            manifest = collect(cfg, update)
    except (DatasetError, ValueError, ImportError) as exc:
        raise CliError(exc) from None
    ok = [e for e in manifest["trials"] if e["status"] == "ok"]
    summary = {
        "protocol": args.protocol,
        "trials_ok": len(ok),
        "trials_failed": len(manifest["failed"]),
        "trials_found": manifest["trials_found"],
        "trials_run": manifest["trials_run"],
        "failed": manifest["failed"],
        "rows": int(sum(e["rows"] for e in ok)),
        "collect_wall_s": manifest["collect_wall_s"],
        "dataset": str(Path(args.out) / "manifest.json"),
    }
    emit(summary, Path(args.out), args.json, "ddouble collect")
    if not args.json and not manifest["trials_run"]:
        print(f"nothing to do: all {manifest['trials_found']} trials were already in {args.out}")
    return 0 if not manifest["failed"] else 1
