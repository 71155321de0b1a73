"""``ros2 run regen_suspension study {harvest,circuits,control}``: the batch studies."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from regen_suspension.cli import os_error_text


def build_parser() -> argparse.ArgumentParser:
    """The study command line: one subcommand per study."""
    from regen_suspension.study.circuits import add_circuit_arguments
    from regen_suspension.study.control import add_control_arguments
    from regen_suspension.study.harvest import add_harvest_arguments

    parser = argparse.ArgumentParser(
        prog="study",
        description="Batch studies of the regenerative suspension (results as CSV, "
        "markdown tables and PNG figures in --out).",
    )
    sub = parser.add_subparsers(dest="study", required=True, metavar="STUDY")
    add_harvest_arguments(
        sub.add_parser(
            "harvest",
            help="power the suspension can give, by road class and speed, against the oracle",
            description="Harvest potential: time-domain Monte-Carlo against the analytic oracle.",
        )
    )
    add_circuit_arguments(
        sub.add_parser(
            "circuits",
            help="the four reference circuits (calibrated to the thesis with --calibrate), "
            "the dead zone and component sensitivity",
            description="Power chain: reference circuits A, B, A-battery, B-battery, their "
            "calibration to the thesis's PSpice results, the dead zone and the sensitivity.",
        )
    )
    add_control_arguments(
        sub.add_parser(
            "control",
            help="passive, regen, active and adaptive control compared",
            description="Controller comparison: energy against comfort and road holding.",
        )
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one study; returns the process exit code."""
    args = build_parser().parse_args(argv)
    try:
        if args.study == "harvest":
            from regen_suspension.study.harvest import main_harvest

            return main_harvest(args)
        if args.study == "circuits":
            from regen_suspension.study.circuits import main_circuits

            return main_circuits(args)
        from regen_suspension.study.control import main_control

        return main_control(args)
    except OSError as exc:  # an --out that cannot be made or written, a full disk
        print(f"study {args.study}: error: {os_error_text(exc)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
