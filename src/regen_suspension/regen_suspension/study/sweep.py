"""``study sweep --spec FILE.yaml --out DIR``: a design sweep on the Dask engine.

The spec (:mod:`regen_suspension.study.spec`) names the node parameters to vary, the
road and speed mix, the controller, the seeds and the duration; every design runs on
every road of the mix with every seed, one cell per run of the pure closed loop
(:mod:`regen_suspension.study.evaluate`), on the engine
(:mod:`regen_suspension.study.engine`: an embedded loopback cluster, or ``--scheduler``).
Files in ``--out``:

* ``cells.parquet`` / ``cells.csv``: one row per cell (its parameters, road, speed,
  weight, seed, status, error and figures);
* ``designs.parquet`` / ``designs.csv``: one row per design, its figures over the mix
  (:mod:`regen_suspension.study.results`);
* ``summary.md`` with ``designs_harvest_vs_comfort.png`` and ``parameter_effects.png``;
* ``study.json``: the spec, the versions, the counts;
* ``cells.jsonl``: the journal a re-run resumes from (the same command skips every
  finished cell; a killed study loses only the cells in flight).

A bad spec fails before any work, with one line naming the parameter and its allowed
range; a cell that fails is recorded with its error and the study goes on.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from regen_suspension.study.cells import RunStats, compute, engine_lines
from regen_suspension.study.cells import write_study_json as _write_json
from regen_suspension.study.design_figures import harvest_vs_comfort, parameter_effects
from regen_suspension.study.engine import Engine, EngineError, LazyEngine, engine_arguments
from regen_suspension.study.evaluate import METRICS, STATUS_OK, CellOutcome
from regen_suspension.study.report import md_table
from regen_suspension.study.results import (
    Journal,
    JournalError,
    aggregate,
    by_design,
    cell_columns,
    cell_row,
    design_columns,
    design_row,
    versions,
    write_rows,
)
from regen_suspension.study.spec import Cell, Runs, SpecError, SweepSpec, load_sweep

TOP_DESIGNS = 10
"""Designs listed in the summary (by net power)."""
FAILED_LISTED = 20


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` produced.

    Attributes:
        spec: The sweep.
        out_dir: The study directory.
        cell_rows: One row per cell, in the study's order.
        design_rows: One row per design.
        outcomes: {cell id: outcome}.
        stats: What this invocation computed.
        reused: Cells taken from the journal.
        files: Everything written.
    """

    spec: SweepSpec
    out_dir: Path
    cell_rows: list[dict[str, Any]]
    design_rows: list[dict[str, Any]]
    outcomes: dict[str, CellOutcome]
    stats: RunStats
    reused: int
    files: tuple[Path, ...]

    @property
    def failed_cells(self) -> int:
        """Cells of the study that failed."""
        return sum(r["status"] != STATUS_OK for r in self.cell_rows)


def run_sweep(
    spec: SweepSpec | str | Path,
    out_dir: str | Path,
    engine: Engine | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    fresh: bool = False,
    echo: bool = True,
) -> SweepResult:
    """Run a sweep (resuming from ``out_dir``'s journal) and write its files.

    Args:
        spec: The sweep, or its spec file.
        out_dir: The study directory (created).
        engine: A started engine to use; None starts one if any cell needs computing.
        scheduler: For an engine started here: an existing scheduler's address.
        workers: For an engine started here: its local worker processes.
        progress: Show the progress bar on stderr.
        fresh: Discard the journal of an earlier run.
        echo: Say on stderr what runs.

    Raises:
        SpecError: a bad spec (before any work).
        JournalError: ``out_dir`` holds the journal of other code or another study.
        EngineError: the engine did not start.
    """
    sp = spec if isinstance(spec, SweepSpec) else load_sweep(spec)
    cells = sp.cells()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    journal = Journal(out / "cells.jsonl", "sweep", fresh=fresh)
    stats = RunStats()
    try:
        reused = len({c.cell_id for c in cells} & set(journal.done))
        if echo:
            n_designs = len({c.design_index for c in cells})
            print(
                f"sweep: {n_designs} design(s) × {len(sp.runs.mix)} road(s) × "
                f"{sp.runs.seeds} seed(s) = {len(cells)} cells of {sp.runs.duration_s:g} s; "
                f"{reused} done before, {len({c.cell_id for c in cells}) - reused} to run",
                file=sys.stderr,
            )
        with LazyEngine(engine, scheduler, workers) as lazy:
            compute(cells, journal, lazy, stats, "sweep", progress)
    finally:
        journal.close()
    outcomes = {c.cell_id: journal.done[c.cell_id] for c in cells}
    return _write(sp, out, cells, outcomes, stats, reused)


def _write(
    sp: SweepSpec,
    out: Path,
    cells: Sequence[Cell],
    outcomes: dict[str, CellOutcome],
    stats: RunStats,
    reused: int,
) -> SweepResult:
    varied = sp.varied
    cell_rows = [cell_row(c, outcomes[c.cell_id]) for c in cells]
    groups = by_design(cells)
    design_rows = [design_row(g, aggregate(g, outcomes)) for g in groups.values()]
    meta = {
        "study": "sweep",
        "spec": sp.text,
        "spec_path": sp.path,
        "versions": versions(),
        "runs": sp.runs.as_dict(),
        "varied": list(varied),
    }
    files: list[Path] = []
    files += write_rows(out / "cells", cell_columns(varied, METRICS), cell_rows, meta)
    files += write_rows(out / "designs", design_columns(varied), design_rows, meta)
    files.append(
        harvest_vs_comfort(
            out / "designs_harvest_vs_comfort.png",
            [r for r in design_rows if r["status"] == STATUS_OK],
            f"Sweep {Path(sp.path).name}: {len(design_rows)} designs over the mix",
        )
    )
    effects = parameter_effects(out / "parameter_effects.png", design_rows, varied)
    if effects is not None:
        files.append(effects)
    counts = {
        "cells": len(cells),
        "designs": len(design_rows),
        "failed_cells": sum(r["status"] != STATUS_OK for r in cell_rows),
        "computed_now": stats.computed,
        "reused": reused,
        "wall_s": stats.wall_s,
    }
    files.append(_write_json(out / "study.json", {**meta, "counts": counts}))
    files.append(
        write_summary(out / "summary.md", sp, cell_rows, design_rows, stats, reused, files)
    )
    return SweepResult(sp, out, cell_rows, design_rows, outcomes, stats, reused, tuple(files))


def _short(name: str) -> str:
    return name.partition(".")[2] or name


def designs_table(
    rows: Sequence[dict[str, Any]], varied: Sequence[str], limit: int = TOP_DESIGNS
) -> str:
    """The best designs by net power, as a markdown table."""
    ok = sorted(
        (r for r in rows if r["status"] == STATUS_OK), key=lambda r: -float(r["net_power_w"])
    )[:limit]
    columns = [
        "design",
        *(_short(v) for v in varied),
        "net power (W)",
        "a_w RMS (m/s²)",
        "tyre load RMS / static",
        "travel RMS (mm)",
        "travel peak (mm)",
    ]
    body = [
        [
            r["design_index"],
            *(r[v] for v in varied),
            f"{r['net_power_w']:.3f}",
            f"{r['aw_rms_mps2']:.3f}",
            f"{r['tyre_load_rms_rel']:.3f}",
            f"{1e3 * r['travel_rms_m']:.1f}",
            f"{1e3 * r['travel_peak_m']:.1f}",
        ]
        for r in ok
    ]
    return md_table(columns, body)


def mix_lines(runs: Runs) -> list[str]:
    """The mix as a markdown table (shared by the sweep's and the optimisation's summaries)."""
    body = [[m.road_class, f"{m.speed_kmh:g}", f"{100 * m.weight:.1f} %"] for m in runs.mix]
    fixed = ", ".join(f"`{k}` = {v!r}" for k, v in runs.fixed) or "none"
    return [
        md_table(["road class", "speed (km/h)", "share of driving time"], body),
        "",
        f"Each road: {runs.seeds} realisation(s) of {runs.duration_s:g} s (the same "
        f"roads for every design: {'yes' if runs.common_roads else 'no'}); ride figures "
        f"after the first {runs.settle_s:g} s. Held for every design: {fixed}; every other "
        "parameter is the node's default.",
    ]


def failed_lines(cell_rows: Sequence[dict[str, Any]], varied: Sequence[str]) -> list[str]:
    """The failed cells (at most :data:`FAILED_LISTED`) as a markdown table."""
    failed = [r for r in cell_rows if r["status"] != STATUS_OK]
    if not failed:
        return []
    body = [
        [
            r["design_index"],
            *(r[v] for v in varied),
            f"{r['road_class']}@{r['speed_kmh']:g}",
            r["error"],
        ]
        for r in failed[:FAILED_LISTED]
    ]
    more = len(failed) - FAILED_LISTED
    return [
        "## Failed cells",
        "",
        f"{len(failed)} cell(s) failed; their designs have no figures. "
        + (f"The first {FAILED_LISTED}:" if more > 0 else ""),
        "",
        md_table(["design", *(_short(v) for v in varied), "road", "error"], body),
        "",
    ]


def write_summary(
    path: Path,
    sp: SweepSpec,
    cell_rows: Sequence[dict[str, Any]],
    design_rows: Sequence[dict[str, Any]],
    stats: RunStats,
    reused: int,
    files: Sequence[Path],
) -> Path:
    """``summary.md``: what ran, the mix, the best designs, the figures, the failures."""
    varied = sp.varied
    ok = [r for r in design_rows if r["status"] == STATUS_OK]
    lines = [
        f"# Design sweep: {Path(sp.path).name}",
        "",
        f"- Designs: {len(design_rows)} ({len(ok)} with every cell run); varied: "
        + (", ".join(f"`{v}`" for v in varied) or "nothing (one design)")
        + ".",
        *engine_lines(stats, reused, len(cell_rows), sp.runs.duration_s),
        "",
        "## Roads and speeds",
        "",
        *mix_lines(sp.runs),
        "",
        "## Best designs by net harvested power",
        "",
        "Mix-weighted: the mean net power into the battery, the RMS of a_w, tyre load and "
        "travel over the driving time, the largest peak travel.",
        "",
        designs_table(design_rows, varied),
        "",
        "## Figures",
        "",
        "![harvest against comfort](designs_harvest_vs_comfort.png)",
        "",
    ]
    if any(p.name == "parameter_effects.png" for p in files):
        lines += ["![parameter effects](parameter_effects.png)", ""]
    lines += failed_lines(cell_rows, varied)
    lines += [
        "## Files",
        "",
        "`cells.parquet` / `cells.csv` (one row per cell), `designs.parquet` / `designs.csv` "
        "(one row per design), `study.json` (spec, versions, counts), `cells.jsonl` (the "
        "journal a re-run resumes from). The Parquet files carry the spec and the versions "
        "in their metadata (`regen_suspension.spec`, `regen_suspension.versions`).",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


# --------------------------------------------------------------------------- command line


def add_spec_arguments(parser: argparse.ArgumentParser, spec_help: str) -> None:
    """The options ``study sweep`` and ``study optimise`` share: spec, out, engine, run."""
    parser.add_argument("--spec", required=True, type=Path, help=spec_help)
    parser.add_argument("--out", required=True, type=Path, help="the study directory")
    engine_arguments(parser)
    parser.add_argument(
        "--fresh", action="store_true", help="discard the journal of an earlier run in --out"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_command(
    name: str,
    args: argparse.Namespace,
    run: Callable[..., Any],
    report: Callable[[Any, float], None],
) -> int:
    """Run ``study NAME`` from its options; its known errors become one line and exit 2.

    Args:
        name: ``sweep`` or ``optimise``.
        args: The options of :func:`add_spec_arguments`.
        run: :func:`run_sweep` or ``run_optimise``.
        report: Prints the result to stdout, given it and the wall time (s).
    """
    start = time.perf_counter()
    try:
        result = run(
            args.spec,
            args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress,
            fresh=args.fresh,
        )
    except (SpecError, JournalError, EngineError) as exc:
        print(f"study {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"study {name}: interrupted; the finished cells are in the journal and the same "
            "command resumes",
            file=sys.stderr,
        )
        return 130
    report(result, time.perf_counter() - start)
    return 0


def _report(result: SweepResult, wall_s: float) -> None:
    print(designs_table(result.design_rows, result.spec.varied))
    failed = result.failed_cells
    note = f"; {failed} cell(s) failed (see summary.md)" if failed else ""
    print(
        f"\n{len(result.cell_rows)} cells, {len(result.design_rows)} designs in "
        f"{wall_s:.1f} s{note}; results in {result.out_dir}"
    )


def main_sweep(args: argparse.Namespace) -> int:
    """Run ``study sweep``; print the best designs; return the exit code."""
    return run_command("sweep", args, run_sweep, _report)
