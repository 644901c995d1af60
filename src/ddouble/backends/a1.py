"""The Unitree A1 (``a1``): the real robot over its UDP low-level link, or its emulator.

Its options are the robot's address and the confirmation that torque may go to a robot
that is not on loopback (``--a1-address HOST:PORT``, ``--a1-confirm``).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ddouble.backends import Backend, BackendError, RobotSetup


@dataclass(frozen=True, kw_only=True)
class A1Options:
    """Attributes:
    address: ``HOST:PORT`` of the A1 (``192.168.123.10:8007``) or of ``ddouble a1-emulator``.
    confirm: allow torque to a non-loopback A1 (a real robot).
    remote: the handheld remote's sticks drive the robot (the operator source; its byte
        layout is not yet verified on a physical A1).
    """

    address: str = ""
    confirm: bool = False
    remote: bool = False

    def __post_init__(self) -> None:
        if not self.address:
            raise BackendError("backend a1 needs an address: --a1-address HOST:PORT")


class A1Hardware(Backend):
    name = "a1"
    summary = "a Unitree A1 over UDP (--a1-address), or `ddouble a1-emulator`; networked only"
    lockstep = False
    verbose_log = True
    Options = A1Options

    def check(
        self, setup_options: Mapping[str, Any], *, lockstep: bool, argument: str = ""
    ) -> None:
        """Also refuse, before any process starts, a malformed address and a non-loopback A1
        without ``confirm`` (the link refuses it too, but only once the run is up)."""
        super().check(setup_options, lockstep=lockstep, argument=argument)
        from ddouble.hardware.a1_link import parse_a1_address
        from ddouble.hardware.udp_transport import is_loopback

        opts = self.options(setup_options)
        try:
            host, _ = parse_a1_address(opts.address)
        except ValueError as exc:
            raise BackendError(f"--a1-address: {exc}") from None
        if not opts.confirm and not is_loopback(host):
            raise BackendError(
                f"{host} is not a loopback address: commanding the real A1 needs an "
                "explicit confirmation (--a1-confirm)"
            )

    def make_robot(self, setup: RobotSetup):
        from ddouble.hardware.a1_link import A1LinkConfig, A1Robot

        opts = self.options(setup.options)
        if setup.robot.name != "a1":
            raise BackendError(f"the A1 link drives only the A1, not {setup.robot.name!r}")
        return A1Robot(
            A1LinkConfig.from_address(
                opts.address,
                confirm_hardware=opts.confirm,
                control_rate_hz=setup.control_rate_hz,
                use_remote=opts.remote,
            ),
            robot=setup.robot,
        )

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--a1-address",
            default="",
            metavar="HOST:PORT",
            help="with --real a1: the A1 (192.168.123.10:8007) or `ddouble a1-emulator`",
        )
        parser.add_argument(
            "--a1-confirm",
            action="store_true",
            help="with --real a1: allow torque to a non-loopback (real) A1",
        )

        parser.add_argument(
            "--a1-remote",
            action="store_true",
            help="with --real a1: the A1's handheld remote drives it (left stick walks, right "
            "stick turns, select/B stops; layout unverified on a physical A1)",
        )

    def options_from_args(self, args: argparse.Namespace) -> dict[str, Any]:
        return {"address": args.a1_address, "confirm": args.a1_confirm, "remote": args.a1_remote}

    def to_argv(self, options: Mapping[str, Any]) -> list[str]:
        argv = ["--a1-address", str(options.get("address", ""))]
        if options.get("confirm"):
            argv.append("--a1-confirm")
        return [*argv, "--a1-remote"] if options.get("remote") else argv
