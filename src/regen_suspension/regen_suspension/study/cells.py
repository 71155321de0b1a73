"""Running a design study's cells: on the engine, through the journal, with a progress bar.

Shared by ``study sweep`` and ``study optimise``: the cells a study needs are looked up in
its journal first; only the missing ones go to the engine (which starts only then, so a
finished study re-runs in a moment), each recorded in the journal as it comes back.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from regen_suspension.study.engine import LazyEngine
from regen_suspension.study.evaluate import CellOutcome, evaluate
from regen_suspension.study.progress import Progress
from regen_suspension.study.results import Journal, lost_outcome
from regen_suspension.study.spec import Cell


@dataclass
class RunStats:
    """What one invocation computed.

    Attributes:
        computed: Cells computed now.
        failed: Of those, the failed ones.
        wall_s: Wall time of the computation (s).
        compute_s: The workers' time in those cells (s).
        engine: The engine's description ("" when nothing ran).
    """

    computed: int = 0
    failed: int = 0
    wall_s: float = 0.0
    compute_s: float = 0.0
    engine: str = ""

    @property
    def rate(self) -> float:
        """Cells per second of wall time (0 when nothing ran)."""
        return self.computed / self.wall_s if self.wall_s > 0.0 else 0.0


def compute(
    cells: Sequence[Cell],
    journal: Journal,
    engine: LazyEngine,
    stats: RunStats,
    label: str,
    progress: bool = True,
    bar: Progress | None = None,
) -> None:
    """Compute the cells the journal lacks (each once), recording each as it returns.

    Args:
        cells: The cells the study needs.
        journal: The study's journal (the cells it has are not run again).
        engine: The engine, started on the first cell to compute.
        stats: Counts and times, added to.
        label: The progress bar's label.
        progress: Show a progress bar (one of its own unless ``bar`` is given).
        bar: A progress bar to step, one step per computed cell.
    """
    todo: dict[str, Cell] = {}
    for c in cells:
        if c.cell_id not in journal.done:
            todo.setdefault(c.cell_id, c)
    if not todo:
        return
    eng = engine.get()
    stats.engine = eng.describe()
    jobs = list(todo.values())
    if bar is None:
        bar = Progress(len(jobs), label, progress, unit="cells")
    bar.begin()
    start = time.perf_counter()
    try:
        for i, result in eng.stream(evaluate, jobs, "cell"):
            cell = jobs[i]
            outcome = (
                result if isinstance(result, CellOutcome) else lost_outcome(cell, result.error)
            )
            journal.add(outcome)
            stats.computed += 1
            stats.failed += int(not outcome.ok)
            if outcome.compute_s == outcome.compute_s:  # not NaN
                stats.compute_s += outcome.compute_s
            bar.step(f"{cell.road_class}@{cell.speed_kmh:g} km/h", failed=not outcome.ok)
    finally:
        stats.wall_s += time.perf_counter() - start


def write_study_json(path: Path, payload: dict[str, Any]) -> Path:
    """The study's settings, spec and versions as JSON (beside the rows)."""
    path.write_text(json.dumps(payload, indent=2, sort_keys=True, default=str) + "\n")
    return path


def engine_lines(stats: RunStats, reused: int, total: int, duration_s: float) -> list[str]:
    """The summary's lines on what ran where and how fast."""
    lines = [
        f"- Cells: {total}; {stats.computed} computed in this run, {reused} taken from the "
        "journal of an earlier run.",
    ]
    if stats.computed:
        per_cell = stats.compute_s / stats.computed
        lines += [
            f"- Engine: {stats.engine}.",
            f"- This run: {stats.wall_s:.1f} s wall, {stats.rate:.3g} cells/s; a cell took "
            f"{per_cell:.3f} s in its worker ({duration_s / per_cell:.0f}× real time) "
            "(the machine may have been shared).",
        ]
    return lines
