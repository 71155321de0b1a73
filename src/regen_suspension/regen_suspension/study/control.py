"""``study control``: passive, regenerative, active and adaptive control compared.

Every strategy drives the same road realisation for each class and speed (common random
numbers, so the differences between strategies are not road scatter), through the
reference closed loop (:mod:`regen_suspension.closed_loop`: road, car, controller and power
chain in the graph's order). Per run:

* ``net_energy_j_per_km``: energy into the battery's open-circuit voltage per km driven
  (J/km, > 0 harvested, < 0 drawn), after every loss of the chain;
* ``aw_rms_mps2``: ISO 2631-1 W_k-weighted RMS body acceleration (m/s²);
* ``tyre_load_rms_rel``: RMS dynamic tyre load k2·(y2 − y0) over the static load;
* ``travel_rms_m``, ``travel_peak_m``: RMS and peak |y1 − y2| (m).

The first ``--settle`` seconds are left out of the ride figures (the car starts at rest);
energy counts from the start. The adaptive strategy starts regenerative and decides once
the roughness window is full.

Outputs in ``--out``: ``control.csv`` (one row per strategy, class and speed),
``control.md`` (the table and the settings) and ``control_comfort_vs_power.png`` (comfort
against net power, one point per strategy and road).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from harvest_controller.decision import Preference
from regen_suspension.closed_loop import (
    DEFAULT_MECHANICAL_DAMPING_NS_PER_M,
    ClosedLoopResult,
    ClosedLoopScenario,
    run_many,
)
from road_profile_node.iso8608 import CLASS_LETTERS

CSV_COLUMNS: tuple[str, ...] = (
    "strategy",
    "class",
    "speed_kmh",
    "net_energy_j_per_km",
    "aw_rms_mps2",
    "tyre_load_rms_rel",
    "travel_rms_m",
    "travel_peak_m",
)
STRATEGIES: tuple[str, ...] = ("passive", "regen", "active", "adaptive")
DEFAULT_CLASSES = "A,B,C,D,E"
DEFAULT_SPEEDS = "30,60,100"
DEFAULT_DURATION_S = 60.0
"""Run length per case: 60 runs of 60 s take about a minute on two cores."""


class StudyArgumentError(ValueError):
    """A study argument outside what it allows."""


@dataclass(frozen=True)
class ControlRow:
    """One row of ``control.csv`` plus what the markdown adds."""

    strategy: str
    road_class: str
    speed_kmh: float
    net_energy_j_per_km: float
    aw_rms_mps2: float
    tyre_load_rms_rel: float
    travel_rms_m: float
    travel_peak_m: float
    net_power_w: float
    active_fraction: float
    mode_switches: int

    def csv_values(self) -> list[str]:
        """The CSV cells, in the order of :data:`CSV_COLUMNS`."""
        return [
            self.strategy,
            self.road_class,
            f"{self.speed_kmh:g}",
            f"{self.net_energy_j_per_km:.6g}",
            f"{self.aw_rms_mps2:.6g}",
            f"{self.tyre_load_rms_rel:.6g}",
            f"{self.travel_rms_m:.6g}",
            f"{self.travel_peak_m:.6g}",
        ]


def add_control_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``study control``."""
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION_S,
        help=f"simulated time per run (s, default {DEFAULT_DURATION_S:g})",
    )
    parser.add_argument(
        "--classes", default=DEFAULT_CLASSES, help=f"road classes (default {DEFAULT_CLASSES})"
    )
    parser.add_argument(
        "--speeds", default=DEFAULT_SPEEDS, help=f"speeds in km/h (default {DEFAULT_SPEEDS})"
    )
    parser.add_argument(
        "--strategies",
        default=",".join(STRATEGIES),
        help=f"strategies (default {','.join(STRATEGIES)})",
    )
    parser.add_argument(
        "--preference",
        default=Preference.COMFORT.value,
        choices=[p.value for p in Preference],
        help="the controller's preference",
    )
    parser.add_argument("--seed", type=int, default=1, help="first road seed")
    parser.add_argument(
        "--mechanical-damping",
        type=float,
        default=DEFAULT_MECHANICAL_DAMPING_NS_PER_M,
        help="mechanical damper in parallel with the machine (N·s/m, default "
        f"{DEFAULT_MECHANICAL_DAMPING_NS_PER_M:g})",
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=2.0,
        help="start-up left out of the ride figures (s, default 2)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=min(os.cpu_count() or 1, 4),
        help="parallel processes (default: the CPU count, at most 4)",
    )
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG")


def _parse_list(text: str, name: str) -> list[str]:
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise StudyArgumentError(f"--{name} needs at least one value, got {text!r}")
    return items


def _cases(args: argparse.Namespace) -> tuple[list[str], list[float], list[str]]:
    classes = [c.upper() for c in _parse_list(args.classes, "classes")]
    for c in classes:
        if c not in CLASS_LETTERS:
            raise StudyArgumentError(
                f"unknown road class {c!r} in --classes: allowed are {', '.join(CLASS_LETTERS)}"
            )
    try:
        speeds = [float(s) for s in _parse_list(args.speeds, "speeds")]
    except ValueError:
        raise StudyArgumentError(
            f"--speeds must be numbers in km/h, got {args.speeds!r}"
        ) from None
    for v in speeds:
        if not (math.isfinite(v) and v > 0.0):
            raise StudyArgumentError(f"speeds must be > 0 km/h, got {v!r}")
    strategies = [s.lower() for s in _parse_list(args.strategies, "strategies")]
    for name in strategies:
        if name not in STRATEGIES:
            raise StudyArgumentError(
                f"unknown strategy {name!r} in --strategies: allowed are {', '.join(STRATEGIES)}"
            )
    if not (math.isfinite(args.duration) and args.duration > 0.0):
        raise StudyArgumentError(f"--duration must be > 0 s, got {args.duration!r}")
    if not (math.isfinite(args.settle) and 0.0 <= args.settle < args.duration):
        raise StudyArgumentError(f"--settle must be in [0, duration) s, got {args.settle!r}")
    if args.workers < 1:
        raise StudyArgumentError(f"--workers must be >= 1, got {args.workers!r}")
    if not (math.isfinite(args.mechanical_damping) and args.mechanical_damping >= 0.0):
        raise StudyArgumentError(
            f"--mechanical-damping must be a finite damping >= 0 N·s/m, got "
            f"{args.mechanical_damping!r}"
        )
    if not 0 <= args.seed < 2**32:
        raise StudyArgumentError(f"--seed must be an integer in [0, 2³²), got {args.seed!r}")
    return classes, speeds, strategies


def _row(res: ClosedLoopResult, settle_s: float) -> ControlRow:
    sc = res.scenario
    assert sc.road_class is not None
    return ControlRow(
        strategy=sc.strategy,
        road_class=sc.road_class,
        speed_kmh=sc.speed_kmh,
        net_energy_j_per_km=res.net_energy_j_per_km,
        aw_rms_mps2=res.aw_rms_mps2(settle_s),
        tyre_load_rms_rel=res.tyre_load_rms_rel(settle_s),
        travel_rms_m=res.travel_rms_m(settle_s),
        travel_peak_m=res.travel_peak_m(settle_s),
        net_power_w=res.mean_harvested_power_w,
        active_fraction=res.mode_fractions()["active"],
        mode_switches=res.mode_switches,
    )


def run_study(args: argparse.Namespace) -> list[ControlRow]:
    """Run every strategy on every class and speed; rows in strategy, class, speed order."""
    classes, speeds, strategies = _cases(args)
    scenarios = []
    for strategy in strategies:
        for ci, letter in enumerate(classes):
            for si, speed in enumerate(speeds):
                scenarios.append(
                    ClosedLoopScenario(
                        road_class=letter,
                        seed=args.seed + 100 * ci + si,  # the same road for every strategy
                        speed_kmh=speed,
                        duration_s=args.duration,
                        strategy=strategy,
                        preference=args.preference,
                        mechanical_damping_ns_per_m=args.mechanical_damping,
                    )
                )
    results = run_many(scenarios, workers=args.workers)
    return [_row(r, args.settle) for r in results]


def write_csv(rows: Sequence[ControlRow], path: Path) -> None:
    """``control.csv`` with exactly :data:`CSV_COLUMNS`."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_COLUMNS)
        for row in rows:
            writer.writerow(row.csv_values())


def write_markdown(
    rows: Sequence[ControlRow], path: Path, args: argparse.Namespace, wall_s: float
) -> None:
    """``control.md``: settings, the full table and what to read from it."""
    lines = [
        "# Controller comparison",
        "",
        f"Each run: {args.duration:g} s at constant speed on one ISO 8608 realisation per "
        f"class and speed (the same road for every strategy), physics at 1 kHz, 20-sample "
        f"exchange blocks, preference `{args.preference}`, mechanical damper "
        f"{args.mechanical_damping:g} N·s/m in parallel with the machine, the power chain's "
        f"defaults (12 V battery). Ride figures after the first {args.settle:g} s. "
        f"{len(rows)} runs in {wall_s:.0f} s on {args.workers} worker(s).",
        "",
        "Strategies: `passive` the machine open (the mechanical damper alone); `regen` the "
        "machine emulates the preference's damping and charges the battery; `active` the "
        "LQR law of the preference, powered by the battery and limited by the machine's "
        "force and the battery's current; `adaptive` the decision table on the online "
        "roughness estimate (regenerative until its window is full).",
        "",
        "| strategy | class | speed (km/h) | net energy (J/km) | net power (W) | a_w RMS "
        "(m/s²) | tyre load RMS / static | travel RMS (mm) | travel peak (mm) | "
        "active share | switches |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.strategy} | {r.road_class} | {r.speed_kmh:g} | {r.net_energy_j_per_km:.0f} | "
            f"{r.net_power_w:.2f} | {r.aw_rms_mps2:.3f} | {r.tyre_load_rms_rel:.3f} | "
            f"{1e3 * r.travel_rms_m:.1f} | {1e3 * r.travel_peak_m:.1f} | "
            f"{r.active_fraction:.2f} | {r.mode_switches} |"
        )
    lines += ["", *_highlights(rows)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _highlights(rows: Sequence[ControlRow]) -> list[str]:
    """Comfort and road holding of each strategy relative to passive, per class.

    Means over the speeds, and where the linear model stops being physical.
    """
    by = {(r.strategy, r.road_class, r.speed_kmh): r for r in rows}
    strategies = list(dict.fromkeys(r.strategy for r in rows))
    classes = list(dict.fromkeys(r.road_class for r in rows))
    speeds = list(dict.fromkeys(r.speed_kmh for r in rows))
    out = ["## Against passive, mean over the speeds", ""]
    if "passive" not in strategies:
        return out[:0]
    others = [s for s in strategies if s != "passive"]
    out.append("| class | " + " | ".join(f"{s}: a_w, tyre load" for s in others) + " |")
    out.append("|---|" + "---|" * len(others))
    for c in classes:
        cells = []
        for s in others:
            aw = [by[(s, c, v)].aw_rms_mps2 / by[("passive", c, v)].aw_rms_mps2 for v in speeds]
            tl = [
                by[(s, c, v)].tyre_load_rms_rel / by[("passive", c, v)].tyre_load_rms_rel
                for v in speeds
            ]
            cells.append(f"{sum(aw) / len(aw):.2f}, {sum(tl) / len(tl):.2f}")
        out.append(f"| {c} | " + " | ".join(cells) + " |")
    lifted = sorted({(r.road_class, r.speed_kmh) for r in rows if r.tyre_load_rms_rel > 1 / 3})
    out += [
        "",
        "Ratios below 1 are better than passive. Where the RMS dynamic tyre load exceeds a "
        "third of the static load the wheel leaves the road at times (three standard "
        "deviations); the linear tyre of the model then no longer holds, and the travel "
        "peaks exceed what a car's suspension allows: "
        + (", ".join(f"{c} at {v:g} km/h" for c, v in lifted) or "none")
        + ".",
    ]
    return out


def write_plot(rows: Sequence[ControlRow], path: Path) -> None:
    """Comfort (a_w) against net power, one point per strategy and road."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    markers = {"passive": "o", "regen": "s", "active": "^", "adaptive": "D"}
    fig, ax = plt.subplots(figsize=(8.0, 5.5))
    for strategy in dict.fromkeys(r.strategy for r in rows):
        pts = [r for r in rows if r.strategy == strategy]
        ax.scatter(
            [r.net_power_w for r in pts],
            [r.aw_rms_mps2 for r in pts],
            marker=markers.get(strategy, "x"),
            label=strategy,
            alpha=0.8,
        )
        for r in pts:
            ax.annotate(
                f"{r.road_class}{r.speed_kmh:g}",
                (r.net_power_w, r.aw_rms_mps2),
                fontsize=6,
                alpha=0.6,
                xytext=(2, 2),
                textcoords="offset points",
            )
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_yscale("log")
    ax.set_xlabel("net power into the battery (W, > 0 harvested)")
    ax.set_ylabel("ISO 2631-1 W_k-weighted RMS body acceleration (m/s²)")
    ax.set_title("Comfort against net power (label: class and speed in km/h)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main_control(args: argparse.Namespace) -> int:
    """Run ``study control``; returns the exit code (2 on a bad argument)."""
    try:
        _cases(args)
    except StudyArgumentError as exc:
        print(f"error: {exc}")
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    rows = run_study(args)
    wall = time.perf_counter() - start
    write_csv(rows, out / "control.csv")
    write_markdown(rows, out / "control.md", args, wall)
    if not args.no_plot:
        write_plot(rows, out / "control_comfort_vs_power.png")
    print(f"{len(rows)} runs in {wall:.1f} s; results in {out}")
    return 0
