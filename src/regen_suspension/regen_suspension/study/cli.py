"""``ros2 run regen_suspension study {harvest,circuits,control,sweep,optimise}``: the studies.

``harvest``, ``control``, ``sweep`` and ``optimise`` run on the Dask engine
(:mod:`regen_suspension.study.engine`): an embedded cluster on this machine, listening on
127.0.0.1 only, or an existing one with ``--scheduler tcp://HOST:8786``.
"""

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
    from regen_suspension.study.sweep import add_spec_arguments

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
    add_spec_arguments(
        sub.add_parser(
            "sweep",
            help="a design sweep over node parameters, on a mix of roads and speeds",
            description="Design sweep: every design of the spec on every road of its mix "
            "with every seed, one closed-loop run per cell, on the Dask engine (resumable).",
        ),
        "the sweep's spec (YAML; see config/sweep_example.yaml)",
    )
    add_spec_arguments(
        sub.add_parser(
            "optimise",
            help="multi-objective design optimisation (harvest, comfort, road holding)",
            description="Design optimisation with Optuna: maximise the net harvested power, "
            "minimise the W_k body acceleration and the tyre-load RMS, under a peak-travel "
            "constraint; the Pareto front and its chosen designs' params files.",
        ),
        "the optimisation's spec (YAML; see config/optimise_example.yaml)",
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
        if args.study == "sweep":
            from regen_suspension.study.sweep import main_sweep

            return main_sweep(args)
        if args.study == "optimise":
            from regen_suspension.study.optimise import main_optimise

            return main_optimise(args)
        from regen_suspension.study.control import main_control

        return main_control(args)
    except OSError as exc:  # an --out that cannot be made or written, a full disk
        print(f"study {args.study}: error: {os_error_text(exc)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
