"""Writing a study's tables and figures: CSV files, markdown tables, PNG figures."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

FIGURE_DPI = 110


def fmt(x: Any) -> str:
    """A table cell: floats to 6 significant digits, rounding noise below 1e-9 as 0."""
    if isinstance(x, float):
        # Rounding noise of a circuit that carries nothing (A-battery) prints as 0.
        return "0" if abs(x) < 1e-9 else f"{x:.6g}"
    return str(x)


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> Path:
    """Write rows (mappings with at least ``columns``) as a CSV file; returns the path."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([fmt(r[c]) for c in columns])
    return path


def md_table(columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(x) for x in r) + " |")
    return "\n".join(lines)


def save_figure(fig: Figure, path: Path) -> Path:
    """Draw a figure on an Agg canvas (no pyplot state) into a PNG file; returns the path."""
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=FIGURE_DPI)
    return path
