"""``ddouble assess-anchor``: drift and step alignment with and without re-anchoring."""

from __future__ import annotations

import argparse
from pathlib import Path

from ddouble.cli._common import CliError, emit, out_dir, positive_float, with_progress

NAME = "assess-anchor"


def add_parser(sub) -> argparse.ArgumentParser:
    anc = sub.add_parser(NAME, help="drift and step alignment with and without re-anchoring")
    anc.add_argument("--flat-duration", type=positive_float, default=30.0, metavar="S")
    anc.add_argument(
        "--step-at", type=positive_float, default=8.0, metavar="M", help="the late step's x"
    )
    anc.add_argument("--every", type=positive_float, default=1.0, metavar="S")
    anc.add_argument("--seed", type=int, default=0)
    anc.add_argument("--out", type=out_dir, metavar="DIR")
    anc.add_argument("--json", action="store_true")
    return anc


def run(args: argparse.Namespace) -> int:
    from ddouble.runs.assess_anchor import AnchorAssessConfig, run_anchor_assessment

    try:
        cfg = AnchorAssessConfig(
            flat_duration_s=args.flat_duration,
            step_x_m=args.step_at,
            every_s=args.every,
            seed=args.seed,
        )
    except ValueError as exc:
        raise CliError(exc) from None
    total = 2 * (cfg.flat_duration_s + cfg.step_duration_s)
    done = {"flat_off": 0.0, "flat_on": 0.0, "step_off": 0.0, "step_on": 0.0}

    def run(cb):
        def on_progress(name: str, sim_s: float) -> None:
            done[name] = sim_s
            cb(sum(done.values()))

        return run_anchor_assessment(cfg, None if cb is None else on_progress)

    summary, logs = with_progress(run, total, args.json)
    out = Path(args.out) if args.out else None
    if out is not None:
        from ddouble.report.anchor_plots import plot_anchor_assessment

        for name, log in logs.items():
            log.write(out / f"log_{name}.parquet")
        plot_anchor_assessment(logs, cfg.step_x_m, out)
    emit(summary, out, args.json, "ddouble assess-anchor (re-anchoring the double, lockstep)")
    return 0
