"""A design study's results: the journal it resumes from, its rows, their aggregation.

* The **journal** (``cells.jsonl`` in the study directory) gets one line per finished
  cell, written and flushed as the cell comes back, so a study that is killed loses only
  the cells in flight; a re-run reads it and runs only the cells it lacks. Its first line
  records the versions and a fingerprint of the code that computes a cell; a journal from
  other code is refused (``--fresh`` starts over), so old and new numbers never mix.
* The **rows** are written at the end, in the study's order whatever order the cells ran
  in, as Parquet (the spec, the versions and the study's settings in the file's
  metadata, under ``regen_suspension.*`` keys) and as CSV (floats to the last bit, as
  Python's ``repr`` writes them).
* A **design**'s figures over the mix: the time-weighted mean of the net power, the
  time-weighted RMS of the RMS figures (ISO 2631-1's energy-equivalent value of an
  exposure in parts), the largest peak travel.
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import importlib.metadata
import json
import math
import os
import platform
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from regen_suspension.study.evaluate import METRICS, STATUS_FAILED, STATUS_OK, CellOutcome
from regen_suspension.study.spec import Cell

JOURNAL_FORMAT = 1
JOURNAL_NAME = "cells.jsonl"
META_PREFIX = "regen_suspension."

NUMERIC_PACKAGES: tuple[str, ...] = ("numpy", "scipy", "numba", "llvmlite")
"""Packages whose versions change a cell's numbers."""
TOOL_PACKAGES: tuple[str, ...] = ("dask", "distributed", "optuna", "pyarrow")
CODE_PACKAGES: tuple[str, ...] = (
    "regen_graph",
    "road_profile_node",
    "quarter_car_node",
    "harvest_controller",
    "boost_converter_node",
)
"""Packages whose every module may take part in a cell (with the modules below)."""
CODE_MODULES: tuple[str, ...] = (
    "regen_suspension.closed_loop",
    "regen_suspension.study.evaluate",
    "regen_suspension.study.spec",
)

_MEAN = ("net_power_w", "damper_power_w", "active_fraction")
_RMS = ("aw_rms_mps2", "tyre_load_rms_rel", "travel_rms_m")
_PEAK = ("travel_peak_m",)
DESIGN_METRICS: tuple[str, ...] = tuple(m for m in METRICS if m in (*_MEAN, *_RMS, *_PEAK))
"""A design's figures over the mix (see the module notes), in the cells' order."""


class JournalError(ValueError):
    """A journal that cannot be resumed (other code, another kind of study, unreadable)."""


# --------------------------------------------------------------------------- versions


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def code_fingerprint() -> str:
    """SHA-256 of the sources that compute a cell (the core packages, the loop, the cell)."""
    files: list[Path] = []
    for name in CODE_PACKAGES:
        pkg = importlib.import_module(name)
        files += sorted(Path(next(iter(pkg.__path__))).rglob("*.py"))
    files += [Path(str(importlib.import_module(m).__file__)) for m in CODE_MODULES]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def versions() -> dict[str, str]:
    """Python, the packages a cell's numbers depend on, the tools, the code's fingerprint."""
    out = {"python": platform.python_version(), "code": code_fingerprint()}
    out.update({p: _version(p) for p in ("regen_suspension", *NUMERIC_PACKAGES, *TOOL_PACKAGES)})
    return out


def numeric_versions(v: Mapping[str, str]) -> dict[str, str]:
    """The entries of :func:`versions` that change a cell's numbers."""
    keys = ("python", "code", "regen_suspension", *NUMERIC_PACKAGES)
    return {k: str(v.get(k)) for k in keys}


# --------------------------------------------------------------------------- the journal


class Journal:
    """The append-only record of a study's finished cells (``cells.jsonl``).

    Args:
        path: The journal file.
        kind: ``sweep`` or ``optimise``.
        fresh: Discard an existing journal instead of resuming it.

    Raises:
        JournalError: an existing journal of another kind or from other code.
    """

    def __init__(self, path: Path, kind: str, fresh: bool = False) -> None:
        self.path = path
        self.kind = kind
        self.versions = versions()
        self.done: dict[str, CellOutcome] = {}
        if fresh and path.exists():
            path.unlink()
        if path.exists():
            self._load()
        self._fh: TextIO = path.open("a", encoding="utf-8")
        if not self.done and path.stat().st_size == 0:
            head = {"journal": JOURNAL_FORMAT, "kind": kind, "versions": self.versions}
            self._write(head)

    def _load(self) -> None:
        raw = self.path.read_bytes()
        end = raw.rfind(b"\n") + 1  # a line cut off by a kill is dropped
        if end < len(raw):
            with self.path.open("r+b") as fh:
                fh.truncate(end)
        lines = raw[:end].decode("utf-8").splitlines()
        if not lines:
            return
        try:
            head = json.loads(lines[0])
        except json.JSONDecodeError:
            head = {}
        if head.get("journal") != JOURNAL_FORMAT or head.get("kind") != self.kind:
            raise JournalError(
                f"{self.path} is not the journal of {_article(self.kind)} {self.kind} study; use "
                "another --out or --fresh to discard it"
            )
        theirs, ours = numeric_versions(head.get("versions", {})), numeric_versions(self.versions)
        changed = [f"{k} {theirs[k]} -> {ours[k]}" for k in ours if theirs[k] != ours[k]]
        if changed:
            raise JournalError(
                f"{self.path} holds cells computed by other code ({', '.join(changed)}); "
                "rerun with --fresh to recompute them, or use another --out"
            )
        for line in lines[1:]:
            outcome = CellOutcome.from_record(json.loads(line))
            self.done[outcome.cell_id] = outcome

    def _write(self, record: Mapping[str, Any]) -> None:
        self._fh.write(json.dumps(record, allow_nan=True) + "\n")
        self._fh.flush()

    def add(self, outcome: CellOutcome) -> None:
        """Record a finished cell (written through before this returns)."""
        self.done[outcome.cell_id] = outcome
        self._write(outcome.as_record())

    def close(self) -> None:
        """Flush the journal to disk and close it."""
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def lost_outcome(cell: Cell, error: str) -> CellOutcome:
    """The outcome of a cell whose worker died."""
    from regen_suspension.study.evaluate import failed_metrics

    return CellOutcome(cell.cell_id, STATUS_FAILED, error, failed_metrics())


# --------------------------------------------------------------------------- rows

CELL_HEAD: tuple[str, ...] = ("cell_id", "design_id", "design_index")
CELL_ROAD: tuple[str, ...] = (
    "road_class",
    "speed_kmh",
    "weight",
    "seed_index",
    "road_seed",
    "duration_s",
    "status",
    "error",
)


def cell_columns(varied: Sequence[str], metrics: Sequence[str]) -> tuple[str, ...]:
    """The columns of the cell rows."""
    return (*CELL_HEAD, *varied, *CELL_ROAD, *metrics)


def cell_row(cell: Cell, outcome: CellOutcome) -> dict[str, Any]:
    """One cell's row: its parameters, its road, its status and its figures."""
    return {
        "cell_id": cell.cell_id,
        "design_id": cell.design_id,
        "design_index": cell.design_index,
        **dict(cell.design),
        "road_class": cell.road_class,
        "speed_kmh": cell.speed_kmh,
        "weight": cell.weight,
        "seed_index": cell.seed_index,
        "road_seed": cell.road_seed,
        "duration_s": cell.duration_s,
        "status": outcome.status,
        "error": outcome.error,
        **outcome.metrics,
    }


@dataclass(frozen=True)
class DesignFigures:
    """A design's figures over the mix, or why it has none.

    Attributes:
        status: ``ok`` when every cell of the design ran, else ``failed``.
        error: The first failed cell's error ("" when ok).
        failed_cells: How many of its cells failed.
        metrics: :data:`DESIGN_METRICS` (NaN when failed).
    """

    status: str
    error: str
    failed_cells: int
    metrics: dict[str, float]


def aggregate(cells: Sequence[Cell], outcomes: Mapping[str, CellOutcome]) -> DesignFigures:
    """One design's figures from its cells (see the module notes)."""
    failed = [outcomes[c.cell_id] for c in cells if not outcomes[c.cell_id].ok]
    if failed:
        return DesignFigures(
            STATUS_FAILED, failed[0].error, len(failed), dict.fromkeys(DESIGN_METRICS, math.nan)
        )
    total = sum(c.weight for c in cells)
    out: dict[str, float] = {}
    for key in _MEAN:
        out[key] = sum(c.weight * outcomes[c.cell_id].metrics[key] for c in cells) / total
    for key in _RMS:
        out[key] = math.sqrt(
            sum(c.weight * outcomes[c.cell_id].metrics[key] ** 2 for c in cells) / total
        )
    for key in _PEAK:
        out[key] = max(outcomes[c.cell_id].metrics[key] for c in cells)
    return DesignFigures(STATUS_OK, "", 0, {k: out[k] for k in DESIGN_METRICS})


def by_design(cells: Iterable[Cell]) -> dict[int, list[Cell]]:
    """Cells grouped by design index, in order."""
    groups: dict[int, list[Cell]] = {}
    for c in cells:
        groups.setdefault(c.design_index, []).append(c)
    return groups


def design_columns(varied: Sequence[str]) -> tuple[str, ...]:
    """The columns of the design rows."""
    return (
        "design_id",
        "design_index",
        *varied,
        "status",
        "failed_cells",
        "error",
        *DESIGN_METRICS,
    )


def design_row(cells: Sequence[Cell], figures: DesignFigures) -> dict[str, Any]:
    """One design's row."""
    first = cells[0]
    return {
        "design_id": first.design_id,
        "design_index": first.design_index,
        **dict(first.design),
        "status": figures.status,
        "failed_cells": figures.failed_cells,
        "error": figures.error,
        **figures.metrics,
    }


# --------------------------------------------------------------------------- files


def _cell_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return "" if value is None else str(value)


def write_rows(
    stem: Path,
    columns: Sequence[str],
    rows: Sequence[Mapping[str, Any]],
    metadata: Mapping[str, Any],
) -> tuple[Path, Path]:
    """Write rows as ``stem.parquet`` (with ``metadata``) and ``stem.csv``; return both paths.

    Each value of ``metadata`` is stored as JSON (text as itself) under
    ``regen_suspension.<key>`` in the Parquet schema's metadata.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = [pa.array([r.get(c) for r in rows]) for c in columns]
    meta = {
        f"{META_PREFIX}{k}": v if isinstance(v, str) else json.dumps(v, sort_keys=True)
        for k, v in metadata.items()
    }
    table = pa.Table.from_arrays(arrays, names=list(columns)).replace_schema_metadata(meta)
    parquet = stem.with_suffix(".parquet")
    pq.write_table(table, parquet)
    csv_path = stem.with_suffix(".csv")
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell_text(r.get(c)) for c in columns])
    return parquet, csv_path


def read_metadata(path: Path) -> dict[str, str]:
    """The ``regen_suspension.*`` metadata of a Parquet file written by :func:`write_rows`."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    return {
        k.decode()[len(META_PREFIX) :]: v.decode()
        for k, v in meta.items()
        if k.decode().startswith(META_PREFIX)
    }
