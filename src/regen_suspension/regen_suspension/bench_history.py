"""The benchmark history, ``docs/results/benchmarks.md``: written by the benchmarks only.

The file holds one section per benchmark (``## core``, ``## graph``, ...), each a table
whose rows are the runs of that benchmark: the date, the code (the commit of the
directory it ran in), the machine, the load at the start and the benchmark's medians and
spreads. A run appends its rows to the end of its section's table (creating the file or
the section when missing); nothing else in the file is touched, and nothing in it is
written by hand.
"""

from __future__ import annotations

import os
import platform
import subprocess
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

DEFAULT_HISTORY = Path("docs/results/benchmarks.md")
"""Where ``benchmark`` appends its medians unless told otherwise (``--history -``: nowhere)."""

TITLE = (
    "# Benchmark history\n\n"
    "Written by `benchmark` itself (`ros2 run regen_suspension benchmark {core,graph,bag,"
    "sweep,road,integrator}`), one row per case and run; every benchmark runs its baseline "
    "and the project's method in the same process, so the ratios compare like with like. "
    "*code* is the commit of the directory it ran in, *load* the 1/5/15-minute load average "
    "at its start (the machines are shared: read speeds against the load).\n"
)

STAMP_COLUMNS = ("date (UTC)", "code", "machine", "load")


def machine() -> str:
    """CPU model and usable cores."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:  # pragma: no cover - not Linux
        pass
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return f"{model}, {cores} cores"


def code_version() -> str:
    """The git commit of the working directory, if it is a checkout ("n/a" if not)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "n/a"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "n/a"


def load() -> str:
    """The 1/5/15-minute load average."""
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def _row(cells: Sequence[object]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |\n"


def append(
    path: Path,
    section: str,
    description: str,
    columns: Sequence[str],
    rows: Sequence[Sequence[object]],
    start_load: str | None = None,
) -> None:
    """Append ``rows`` (one per case) to the table of ``section``, stamped.

    Args:
        path: The history file (created with its title when missing).
        section: The benchmark's name (the section ``## section``).
        description: What the section's columns mean (written when the section is new).
        columns: The benchmark's own columns (after date, code, machine and load).
        rows: The cells of each new row, in ``columns`` order.
        start_load: The load average at the benchmark's start (now, if not given).
    """
    stamp = (
        datetime.now(UTC).strftime("%Y-%m-%d %H:%M"),
        code_version(),
        machine(),
        start_load or load(),
    )
    new_rows = [_row((*stamp, *r)) for r in rows]
    text = path.read_text(encoding="utf-8") if path.exists() else TITLE
    lines = text.splitlines(keepends=True)
    head = f"## {section}\n"
    if head not in lines:
        if lines and lines[-1].strip():
            lines.append("\n")
        lines += [head, "\n", description.strip() + "\n", "\n"]
        lines += [_row((*STAMP_COLUMNS, *columns)), "|" + "---|" * (4 + len(columns)) + "\n"]
        lines += new_rows
    else:
        at = lines.index(head) + 1
        while at < len(lines) and not lines[at].startswith("## "):
            at += 1
        while at > 0 and not lines[at - 1].startswith("|"):  # after the table's last row
            at -= 1
        lines[at:at] = new_rows
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(lines), encoding="utf-8")


def latest(path: Path, section: str) -> list[dict[str, str]]:
    """The rows of ``section``'s last run (those with its last date and code), by column."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError:
        return []
    head = f"## {section}"
    if head not in lines:
        return []
    body = []
    for line in lines[lines.index(head) + 1 :]:
        if line.startswith("## "):
            break
        if line.startswith("|") and not line.startswith("|---"):
            body.append([c.strip() for c in line.strip().strip("|").split("|")])
    if len(body) < 2:
        return []
    columns, data = body[0], body[1:]
    last = data[-1][:2]
    run = [r for r in data if r[:2] == last]
    return [dict(zip(columns, r, strict=False)) for r in run]
