"""``benchmark core``: both kernels in one process, the goals, and the history it appends."""

from __future__ import annotations

from pathlib import Path

import pytest

from regen_suspension import bench_core, warm_kernels


def test_core_benchmark_reports_both_kernels_and_appends_its_history(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    history = tmp_path / "benchmarks.md"
    for _ in range(2):
        out = bench_core.run(repeats=1, duration_s=3.0, history=history)
    text = capsys.readouterr().out
    assert "default scenario (3 s, 50-sample blocks)" in text and "ratio" in text
    assert "Goal on the default scenario: >= 1040x real time" in text
    for key in ("default", "switching", "control_cell"):
        row = out[key]
        assert row["compiled_rtf"] > 0.0 and row["reference_rtf"] > 0.0  # (no speed asserted)
        assert row["max_rel_difference"] < 1e-12
    lines = history.read_text().splitlines()
    assert lines[0] == "# Benchmark history"
    rows = [line for line in lines if line.startswith("| 20")]
    assert len(rows) == 6  # three cases, twice
    assert all(line.count("|") == 11 for line in rows)


def test_the_warm_up_calls_every_kernel(capsys: pytest.CaptureFixture[str]) -> None:
    assert warm_kernels.main([]) == 0
