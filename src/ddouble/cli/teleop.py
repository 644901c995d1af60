"""``ddouble teleop``: drive the real robot from the keyboard or a gamepad (the
multiplexer's operator)."""

from __future__ import annotations

import argparse
import json

from ddouble.cli._common import CliError, add_token_arg, positive_float, token_from_args

NAME = "teleop"


def add_parser(sub) -> argparse.ArgumentParser:
    tel = sub.add_parser(
        NAME,
        help="drive the real robot from the keyboard or a gamepad (operator commands to a "
        "synchronizer)",
        description="Keys: w/s forward/back, a/d left/right, q/e turn, r/f body up/down, "
        "space stop, x quit. Gamepad (--gamepad): hold LB to drive, left stick "
        "forward/back and sideways, right stick turn, d-pad body height, A stop, Start quit. "
        "The reflex and the safe stop outrank the operator; the robot stops 0.5 s after the "
        "last operator command.",
    )
    tel.add_argument("--connect", required=True, metavar="HOST:PORT", help="the synchronizer")
    add_token_arg(tel, "(to join as the operator)")
    tel.add_argument(
        "--max-vx",
        type=positive_float,
        default=1.0,
        metavar="M_S",
        help="forward/backward speed limit, m/s (default 1.0)",
    )
    tel.add_argument(
        "--max-vy",
        type=positive_float,
        default=0.5,
        metavar="M_S",
        help="sideways speed limit, m/s (default 0.5)",
    )
    tel.add_argument(
        "--max-yaw-rate",
        type=positive_float,
        default=1.0,
        metavar="RAD_S",
        help="turn rate limit, rad/s (default 1.0)",
    )
    tel.add_argument(
        "--gamepad",
        nargs="?",
        const="auto",
        metavar="DEVICE",
        help="drive with a gamepad instead of the keyboard: /dev/input/eventN, or the first "
        "one found (needs the gamepad extra; hold LB to drive)",
    )
    tel.add_argument("--json", action="store_true", help="no live view; print the figures as JSON")
    return tel


def _view(state):
    from rich.table import Table

    from ddouble.runs.gamepad import PAD_HELP
    from ddouble.runs.teleop import KEY_HELP

    help_line = PAD_HELP if state.pad else KEY_HELP
    t = Table(title="ddouble teleop — " + help_line, show_header=True)
    for col in ("", "vx m/s", "vy m/s", "yaw rad/s", "height m", "source"):
        t.add_column(col, justify="right")
    c = state.command
    t.add_row(
        "sent",
        f"{c.vx_m_s:+.2f}",
        f"{c.vy_m_s:+.2f}",
        f"{c.yaw_rate_rad_s:+.2f}",
        f"{c.body_height_m:.2f}",
        "operator",
    )
    e = state.executed
    if e is not None:
        t.add_row(
            "executed",
            f"{e.vx_m_s:+.2f}",
            f"{e.vy_m_s:+.2f}",
            f"{e.yaw_rate_rad_s:+.2f}",
            f"{e.body_height_m:.2f}",
            e.source.name.lower(),
        )
    if state.c_hat is not None:
        from ddouble.robot.a1_constants import PAPER_LEG_NAMES

        pairs = zip(PAPER_LEG_NAMES, state.c_hat, strict=False)
        feet = " ".join(f"{leg} {v:.2f}" for leg, v in pairs)
        t.caption = f"Ĉ per foot: {feet}"
    return t


def run(args: argparse.Namespace) -> int:
    from ddouble.runs.gamepad import GamepadLost
    from ddouble.runs.teleop import TeleopConfig, TerminalKeys, run_teleop
    from ddouble.sync import protocol as P
    from ddouble.sync.client import ObserverLink, parse_address

    try:
        cfg = TeleopConfig(
            max_vx_m_s=args.max_vx, max_vy_m_s=args.max_vy, max_yaw_rate_rad_s=args.max_yaw_rate
        )
        host, port = parse_address(args.connect)
        token = token_from_args(args)  # before the terminal goes raw: an error leaves it as it was
        if args.gamepad:
            from ddouble.runs.gamepad import EvdevGamepad

            keys = EvdevGamepad(None if args.gamepad == "auto" else args.gamepad)
        else:
            keys = TerminalKeys()
    except (ValueError, OSError) as exc:
        raise CliError(exc) from None
    try:
        link = ObserverLink(host, port, token, role=P.Role.OPERATOR)
    except (ConnectionError, OSError) as exc:
        keys.close()
        raise CliError(exc) from None
    try:
        if args.json:
            figures = run_teleop(link, keys, cfg)
        else:
            from rich.live import Live

            from ddouble.runs.teleop import TeleopState

            with Live(
                _view(TeleopState(cfg, pad=bool(args.gamepad))), refresh_per_second=10
            ) as live:
                figures = run_teleop(link, keys, cfg, on_update=lambda s: live.update(_view(s)))
    except ConnectionError as exc:
        raise CliError(f"synchronizer link lost ({exc}); the robot stops within 0.5 s") from None
    except GamepadLost as exc:  # run_teleop sent a stop on the way out
        raise CliError(f"{exc}; a stop was sent, and the robot stops within 0.5 s") from None
    print(json.dumps(figures))
    return 0
